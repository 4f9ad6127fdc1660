"""Whole-process wall time, CPU time and peak memory of a random plate with four interior
cracks (eight tips) run to its first event (coalescence or through) or final fracture.

The plate is square, mean diameter 1 mm, its side set for ``--particles`` discs from the
measured area per disc (benchmarks/packings.py); the four cracks, half-length 10 mm, lie at
the centres of the plate's quarters, alternately at +30 and -30 degrees to the horizontal.
Each run is a fresh `demfat run` process (numba caches warm: one untimed run first).

    python benchmarks/cracks.py [--particles 64000] [--repeat 1]
"""

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from packings import AREA_PER_DISC, timed

CASE = """schema_version = 1
[case]
name = "cracks_benchmark"
[specimen]
kind = "plate"
width = {side}
height = {side}
thickness = 1.0
crack_length = 0.01
[packing]
kind = "random"
diameter = 0.001
[material]
E = 10e9
nu = 0.2
[paris]
C = 1e-12
M = 1.25
[loading]
sigma = 1e6
[fatigue]
a_rel_max = 5.0
"""


def case_text(particles):
    side = math.sqrt(particles * AREA_PER_DISC)
    text = CASE.format(side=f"{side:.6f}")
    for i, (fx, fy) in enumerate([(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)]):
        angle = math.radians(30 if i % 2 == 0 else -30)
        cx, cy, h = fx * side, fy * side, 0.010
        dx, dy = h * math.cos(angle), h * math.sin(angle)
        text += (f"[[crack]]\nstart = [{cx - dx:.6f}, {cy - dy:.6f}]\n"
                 f"end = [{cx + dx:.6f}, {cy + dy:.6f}]\ntips = 2\n")
    return text


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=64_000)
    parser.add_argument("--repeat", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        case = Path(tmp) / "cracks.toml"
        case.write_text(case_text(args.particles))
        cmd = [sys.executable, "-m", "demfat", "run", str(case), "--output",
               str(Path(tmp) / "cracks.h5"), "--force"]
        subprocess.run(cmd, check=True, capture_output=True)  # warm-up: numba caches
        runs = [timed(cmd) for _ in range(args.repeat)]
        out = subprocess.run([sys.executable, "-m", "demfat", "info", str(Path(tmp) /
                              "cracks.h5")], capture_output=True, text=True).stdout
    wall = statistics.median(r[0] for r in runs)
    cpu = statistics.median(r[2] for r in runs)
    rss = max(r[1] for r in runs)
    print(f"{args.particles} discs, 4 cracks (8 tips): whole process {wall:.1f} s wall, "
          f"{cpu:.1f} s CPU, peak {rss:.0f} MiB (median of {args.repeat})")
    print(out)


if __name__ == "__main__":
    main()
