"""First run after installation: whole-process time of a ``demfat run`` with an empty numba
cache (every kernel it uses compiled) and with a warm one, this tree against a baseline
revision checked out in a temporary git worktree.

Runs are interleaved (baseline, tree, baseline, ...). A cold run gets a fresh empty
NUMBA_CACHE_DIR; the warm runs reuse the cache of the variant's last cold run. Printed per
variant: median wall time and median CPU time (user + sys of the child) of the cold and warm
runs, the load average before and after, and whether the HDF5 history datasets of the two
variants' results are equal bit for bit (else their largest relative difference).

With ``--installed`` each variant is first installed (``pip install --no-deps --target``) into
a folder of its own and run from there with the checkout's root as the working folder, as
the README's command runs after ``pip install .``: ``python -P`` keeps the working folder,
which holds another copy of the package, off the run's path. Without it, each variant runs
from its own source folder.

    python benchmarks/coldstart.py [--baseline main] [--case cases/plate_d2.toml]
                                   [--cold 3] [--warm 5] [--installed]
"""

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def timed_run(source, case, out, cache, cwd=None):
    """One ``python -m demfat run`` of ``case`` with the package at ``source``, from ``cwd``
    (default ``source``; another folder with ``python -P``); returns (wall s, user + sys s
    of the child)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(source))
    python = [sys.executable] if cwd is None else [sys.executable, "-P"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(python + ["-m", "demfat", "run", str(case), "-o", str(out), "--force",
                             "--quiet"], env=env, cwd=source if cwd is None else cwd,
                   check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def install(source, target):
    """The package at ``source`` installed, without its dependencies, into ``target``."""
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--target", str(target), str(source)], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return target


def history_difference(first, second):
    """0.0 if every history dataset of the two result files is equal bit for bit, else the
    largest relative difference over them."""
    import h5py

    worst = 0.0
    with h5py.File(first, "r") as a, h5py.File(second, "r") as b:
        if set(a["history"]) != set(b["history"]):
            return float("inf")
        for name in a["history"]:
            x, y = a["history"][name][()], b["history"][name][()]
            if x.shape != y.shape:
                return float("inf")
            if np.array_equal(x, y):
                continue
            scale = np.maximum(np.abs(x), np.abs(y)).astype(float)
            diff = np.abs(x.astype(float) - y.astype(float))
            worst = max(worst, float(np.max(diff / np.where(scale > 0, scale, 1.0))))
    return worst


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="main", help="git revision to compare with")
    parser.add_argument("--case", default="cases/plate_d2.toml")
    parser.add_argument("--cold", type=int, default=3, help="cold runs per variant")
    parser.add_argument("--warm", type=int, default=5, help="warm runs per variant")
    parser.add_argument("--installed", action="store_true",
                        help="install each variant and run it from the checkout's root")
    args = parser.parse_args()
    case = (ROOT / args.case).resolve()
    with tempfile.TemporaryDirectory(prefix="coldstart-") as tmp:
        tmp = Path(tmp)
        base = tmp / "baseline"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base),
                        args.baseline], check=True)
        try:
            variants = {"baseline": base, "tree": ROOT}
            cwd = None
            if args.installed:
                variants = {v: install(source, tmp / f"site-{v}") for v, source in
                            variants.items()}
                cwd = ROOT
            times = {(v, kind): [] for v in variants for kind in ("cold", "warm")}
            caches = {}
            load = os.getloadavg()
            for i in range(args.cold):
                for v, source in variants.items():
                    caches[v] = tmp / f"cache-{v}-{i}"
                    times[v, "cold"].append(timed_run(source, case, tmp / f"{v}.h5", caches[v],
                                                      cwd))
            for _ in range(args.warm):
                for v, source in variants.items():
                    times[v, "warm"].append(timed_run(source, case, tmp / f"{v}.h5", caches[v],
                                                      cwd))
            load_after = os.getloadavg()
            print(f"{args.case}: baseline {args.baseline}, load average "
                  f"{load[0]:.2f} before, {load_after[0]:.2f} after")
            for v in variants:
                for kind in ("cold", "warm"):
                    runs = times[v, kind]
                    wall = statistics.median(r[0] for r in runs)
                    cpu = statistics.median(r[1] for r in runs)
                    print(f"  {v:8s} {kind}: median wall {wall:6.2f} s, median CPU {cpu:6.2f} s"
                          f"  (wall {', '.join(f'{r[0]:.2f}' for r in runs)})")
            diff = history_difference(tmp / "baseline.h5", tmp / "tree.h5")
            print("  histories " + ("equal bit for bit" if diff == 0.0
                                    else f"differ: largest relative difference {diff:.3g}"))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                           check=True)


if __name__ == "__main__":
    main()
