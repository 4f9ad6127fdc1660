"""Wall time of a sweep on the embedded dask cluster against the same runs one after another.

The sweep varies one key of a case over --runs values (default: [paris] C of plate_d1 over
16 values, from 1e-12 up by 1 % each). Each repeat times, in this order and on this machine:

- ``sequential``: one `demfat run` process per run case, one after another;
- ``one worker``: `demfat sweep --workers 1` (the runs one after another in one worker);
- ``sweep``: `demfat sweep` (the default: one worker process per core).

It prints the medians and the ratios sweep / sequential and sweep / one worker, and checks
that the three give the same N of every run bit for bit. Numba caches are warmed first.

    python benchmarks/sweep.py [--case plate_d1] [--key paris.C] [--runs 16] [--repeat 3]
"""

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from demfat.results import open_result  # noqa: E402
from demfat.sweep import load_sweep  # noqa: E402


def timed(cmd, ok=(0,)):
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "demfat", *map(str, cmd)],
                          capture_output=True, text=True)
    if proc.returncode not in ok:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{proc.stderr}")
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="plate_d1")
    parser.add_argument("--key", default="paris.C")
    parser.add_argument("--runs", type=int, default=16)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sweep = tmp / "sweep.toml"
        sweep.write_text(f'base = "{ROOT / "cases" / args.case}.toml"\n[vary]\n{args.key} = '
                         f'{{start = 1e-12, stop = {1e-12 * 1.01 ** (args.runs - 1)!r}, '
                         f'num = {args.runs}}}\n')
        plan = load_sweep(sweep, tmp / "plan")
        cases = []
        for run in plan.runs:
            path = tmp / f"run{run.index}.toml"
            path.write_text(run.text)
            cases.append(path)
        timed(["run", cases[0], "-o", tmp / "warm.h5", "--force", "--quiet"])
        times = {"sequential": [], "one worker": [], "sweep": []}
        lives = {}
        for k in range(args.repeat):
            start = time.perf_counter()
            for i, case in enumerate(cases):
                timed(["run", case, "-o", tmp / f"seq{i}.h5", "--force", "--quiet"])
            times["sequential"].append(time.perf_counter() - start)
            lives["sequential"] = [open_result(tmp / f"seq{i}.h5").history["N"][-1]
                                   for i in range(len(cases))]
            for label, extra in (("one worker", ["--workers", "1"]), ("sweep", [])):
                out = tmp / f"{label.replace(' ', '_')}{k}"
                times[label].append(timed(["sweep", sweep, "-o", out, "--quiet", *extra]))
                lives[label] = [open_result(out / "runs" / r.path.name).history["N"][-1]
                                for r in plan.runs]
            print(f"repeat {k}: " + ", ".join(f"{n} {t[-1]:.2f} s" for n, t in times.items()),
                  flush=True)
        same = all(np.array_equal(lives["sequential"], v) for v in lives.values())
        med = {n: statistics.median(t) for n, t in times.items()}
        print(f"{len(cases)} runs of {args.case} over {args.key}, medians of {args.repeat}: "
              + ", ".join(f"{n} {t:.2f} s" for n, t in med.items()))
        print(f"sweep / sequential = {med['sweep'] / med['sequential']:.3f}, "
              f"sweep / one worker = {med['sweep'] / med['one worker']:.3f}; "
              f"final N identical in all three: {same}")


if __name__ == "__main__":
    main()
