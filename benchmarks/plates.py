"""Whole-process wall time and peak memory of `demfat run` on the paper's plates.

Each case runs in a fresh process (numba caches warm: one untimed warm-up run first). The
baseline, measured in the same command, is a process that only imports demfat's run path;
results are printed as absolute figures and as ratios to that baseline.

    python benchmarks/plates.py [--repeat 3] [CASE ...]
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = [sys.executable, "-c", "import demfat.simulation, demfat.cli"]


def measure(cmd):
    """Wall time (s) and peak resident memory (MiB) of one child process."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{proc.stderr.read().decode()}")
    return wall, usage.ru_maxrss / 1024


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", default=["plate_d4", "plate_d2", "plate_d1"])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = {name: [sys.executable, "-m", "demfat", "run", ROOT / "cases" / f"{name}.toml",
                       "-o", Path(tmp) / f"{name}.h5", "--force", "--quiet"]
                for name in args.cases}
        for cmd in runs.values():  # warm the numba caches
            measure(cmd)
        base = [measure(BASELINE) for _ in range(args.repeat)]
        base_wall = statistics.median(w for w, _ in base)
        base_mem = max(m for _, m in base)
        print(f"{'case':<12}{'wall s':>9}{'peak MiB':>10}{'wall/base':>11}{'mem/base':>10}")
        print(f"{'baseline':<12}{base_wall:9.2f}{base_mem:10.0f}{1:11.2f}{1:10.2f}")
        for name, cmd in runs.items():
            res = [measure(cmd) for _ in range(args.repeat)]
            wall = statistics.median(w for w, _ in res)
            mem = max(m for _, m in res)
            print(f"{name:<12}{wall:9.2f}{mem:10.0f}{wall / base_wall:11.2f}"
                  f"{mem / base_mem:10.2f}")


if __name__ == "__main__":
    main()
