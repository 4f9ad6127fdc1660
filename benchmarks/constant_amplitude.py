"""Constant-amplitude runs of two revisions side by side: is a case with no spectrum slower?

Each revision's tree is taken from git (``git archive``) into a temporary folder and run with
this interpreter (``PYTHONPATH`` = that tree, its own numba cache), so both revisions see the
same installed libraries. Every case is first run once per revision to fill the caches; then
``--repeat`` rounds run each case under each revision, the order of the revisions alternating
between rounds. Per run: whole-process wall time, CPU time (user + system) and peak RSS of the
child (``os.wait4``). The table gives medians and the ratios of the medians to the baseline's;
the histories (N per row) of the two revisions are compared too (they must not differ).

    python benchmarks/constant_amplitude.py [--baseline b08df59] [--revision WORKTREE]
        [--cases plate_d2 plate_d1 beam_bazant_xu] [--repeat 5]

``--revision WORKTREE`` (the default) is the checkout this script lies in, uncommitted changes
included. b08df59 is the tree just before the loading spectra were merged (5401f3d).
"""

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def tree_of(revision, folder):
    """A folder holding ``revision``'s files (the checkout itself for WORKTREE)."""
    if revision == "WORKTREE":
        return ROOT
    target = Path(folder) / revision
    target.mkdir()
    archive = target / "tree.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), revision],
                   check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(target, filter="data")
    archive.unlink()
    return target


def run_once(tree, case, out, cache):
    """(wall s, CPU s, peak RSS MiB) of one `demfat run` of ``tree``'s case."""
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(cache))
    command = [sys.executable, "-m", "demfat", "run", str(tree / "cases" / f"{case}.toml"),
               "-o", str(out), "--force", "--quiet"]
    start = time.perf_counter()
    child = subprocess.Popen(command, env=env, cwd=tree, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(command)} failed (exit {status})")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def cycles(path):
    with h5py.File(path, "r") as f:
        return np.asarray(f["history/N"])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="b08df59")
    parser.add_argument("--revision", default="WORKTREE")
    parser.add_argument("--cases", nargs="+", default=["plate_d2", "plate_d1", "beam_bazant_xu"])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    revisions = [args.baseline, args.revision]
    with tempfile.TemporaryDirectory(prefix="demfat-ca-") as folder:
        trees = {rev: tree_of(rev, folder) for rev in revisions}
        caches = {rev: Path(folder) / f"numba-{i}" for i, rev in enumerate(revisions)}
        out = {(rev, case): Path(folder) / f"{i}-{case}.h5"
               for i, rev in enumerate(revisions) for case in args.cases}
        times = {key: [] for key in out}
        for rev in revisions:  # warm-up: compile and fill each revision's numba cache
            for case in args.cases:
                run_once(trees[rev], case, out[rev, case], caches[rev])
        for round_ in range(args.repeat):
            order = revisions if round_ % 2 == 0 else revisions[::-1]
            for case in args.cases:
                for rev in order:
                    times[rev, case].append(run_once(trees[rev], case, out[rev, case],
                                                     caches[rev]))
        print(f"load average {os.getloadavg()[0]:.2f} at the end; medians of {args.repeat}")
        print(f"{'case':16s} {'revision':10s} {'wall s':>8s} {'CPU s':>8s} {'RSS MiB':>8s} "
              f"{'wall/base':>9s} {'CPU/base':>9s} {'max |dN|/N':>10s}")
        for case in args.cases:
            base = [statistics.median(x) for x in zip(*times[args.baseline, case])]
            n_base = cycles(out[args.baseline, case])
            for rev in revisions:
                med = [statistics.median(x) for x in zip(*times[rev, case])]
                n = cycles(out[rev, case])
                diff = (np.max(np.abs(n - n_base) / np.maximum(np.abs(n_base), 1e-300))
                        if n.shape == n_base.shape else float("nan"))
                print(f"{case:16s} {rev[:10]:10s} {med[0]:8.2f} {med[1]:8.2f} {med[2]:8.0f} "
                      f"{med[0] / base[0]:9.3f} {med[1] / base[1]:9.3f} {diff:10.1e}")


if __name__ == "__main__":
    main()
