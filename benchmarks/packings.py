"""Whole-process wall time and peak memory of generating random packings (and a hex one).

Each generation runs in a fresh process (numba caches warm: one untimed warm-up run first),
the median of ``--repeat`` runs is printed with the packing's figures. The baseline, in the
same command, is a process that only imports the generator.

    python benchmarks/packings.py [--repeat 3] [--particles 100000]
"""

import argparse
import math
import resource
import statistics
import sys

from plates import measure  # wall time and peak RSS of a child process

BASELINE = [sys.executable, "-c", "import demfat.random_packing, demfat.hexagonal"]
#: Box area per disc at d = 1 mm, d_max/d_min = 1.5, m^2: measured, 99,692 discs kept in a
#: square of side 0.3115 m (pi E[r^2] / 0.818 would say 97,300).
AREA_PER_DISC = 0.3115**2 / 99_692


def timed(cmd):
    """Wall time (s), peak RSS (MiB) and CPU time (user + system, s) of one child process:
    on a loaded machine the CPU time is the steadier figure."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall, rss = measure(cmd)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return wall, rss, cpu


def generate(kind, side, seed):
    call = (f"random_packing({side}, {side}, 1e-3, 1.5, {seed})" if kind == "random" else
            f"(hex_packing({side}, {side}, 1e-3), None)")
    code = ("from demfat.random_packing import random_packing\n"
            "from demfat.hexagonal import hex_packing\n"
            f"pk, stats = {call}")
    return [sys.executable, "-c", code]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--particles", type=int, default=100_000)
    args = parser.parse_args()
    side = math.ceil(math.sqrt(args.particles * AREA_PER_DISC) * 1e4) / 1e4
    measure(generate("random", 0.02, 1))  # warm the numba cache
    base = [timed(BASELINE) for _ in range(args.repeat)]
    print(f"baseline (import only): {statistics.median(b[0] for b in base):.2f} s, "
          f"CPU {statistics.median(b[2] for b in base):.2f} s, "
          f"{statistics.median(b[1] for b in base):.0f} MiB")
    for kind in ("random", "hex"):
        runs = [timed(generate(kind, side, seed)) for seed in range(1, args.repeat + 1)]
        wall = statistics.median(r[0] for r in runs)
        rss = statistics.median(r[1] for r in runs)
        cpu = statistics.median(r[2] for r in runs)
        print(f"{kind} {side} m x {side} m: {wall:.2f} s (runs "
              f"{', '.join(f'{r[0]:.2f}' for r in runs)}), CPU {cpu:.2f} s, peak RSS "
              f"{rss:.0f} MiB")
        if kind == "random":  # the same arrays again, in this process, for the figures
            from demfat.random_packing import random_packing

            print(f"  seed 1: {random_packing(side, side, 1e-3, 1.5, 1)[1]}")


if __name__ == "__main__":
    main()
