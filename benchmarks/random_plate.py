"""Whole-process wall time, CPU time and peak memory of `demfat run` on a random DENT plate.

The paper's plate (2b = 100 mm, h = 160 mm, a0 = 12 mm, E = 10 GPa, nu = 0.2) on a random
packing whose mean diameter gives about ``--particles`` discs (0.4 mm for 100,000), consistent
scheme, run to a/b = 0.5: generation, calibration, factorisation and the fatigue loop in one
fresh process, median of ``--repeat`` runs (numba caches warm: one untimed run first). A
second child process times the generation and the calibration alone (CPU seconds), and the
result file gives the run's own split.

    python benchmarks/random_plate.py [--repeat 3] [--particles 100000] [--seed 2]
"""

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import h5py

from packings import AREA_PER_DISC, timed  # wall, peak RSS, CPU of a child process

ROOT = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT, A0 = 0.100, 0.160, 0.012

CASE = """schema_version = 1
[case]
name = "{name}"
description = "Sec. 4.1 plate on a random packing, mean diameter {d:g} m, seed {seed}"
[specimen]
kind = "plate"
width = {width}
height = {height}
thickness = 1.0
crack_length = {a0}
crack_edges = "double"
[packing]
kind = "random"
diameter = {d}
seed = {seed}
[material]
E = 10e9
nu = 0.2
[paris]
C = 1e-12
M = {M}
[loading]
sigma = 1e6
[fatigue]
scheme = "consistent"
a_rel_max = {a_rel}
"""

PHASES = """import time
from demfat.random_packing import random_packing
from demfat.calibration import calibrate
t0 = time.process_time()
pk, stats = random_packing({width}, {height}, {d}, 1.5, {seed})
t1 = time.process_time()
cal = calibrate(pk, "random", 1.0, 10e9, 0.2)
t2 = time.process_time()
print(pk.n_particles, t1 - t0, t2 - t1, cal.E_model, cal.nu_model)
"""


def write_case(folder, d, seed, M=1.25, a_rel=0.5, width=WIDTH, height=HEIGHT, name=None):
    """A random DENT plate case in ``folder``; its path."""
    name = name or f"random_d{d * 1e3:g}mm_s{seed}".replace(".", "p")
    path = Path(folder) / f"{name}.toml"
    path.write_text(CASE.format(name=name, d=d, seed=seed, width=width, height=height, a0=A0,
                                M=M, a_rel=a_rel))
    return path


def run_command(case, out):
    return [sys.executable, "-m", "demfat", "run", str(case), "-o", str(out), "--force",
            "--quiet"]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--particles", type=int, default=100_000)
    # seed 1 at 0.41 mm leaves a loose disc on the initial crack (docs/packings.md)
    parser.add_argument("--seed", type=int, default=2)
    args = parser.parse_args()
    d = round(math.sqrt(WIDTH * HEIGHT / (args.particles * AREA_PER_DISC)) * 1e-3, 5)
    code = PHASES.format(width=WIDTH, height=HEIGHT, d=d, seed=args.seed)
    phases = [[float(v) for v in subprocess.run([sys.executable, "-c", code],
                                                capture_output=True, text=True,
                                                check=True).stdout.split()]
              for _ in range(args.repeat)]
    print(f"random DENT plate, mean diameter {d * 1e3:g} mm, seed {args.seed}: "
          f"{phases[0][0]:.0f} discs; CPU alone (median of {args.repeat}): generation "
          f"{statistics.median(p[1] for p in phases):.2f} s, calibration "
          f"{statistics.median(p[2] for p in phases):.2f} s; E_model = "
          f"{phases[0][3] / 1e9:.4f} GPa, nu_model = {phases[0][4]:.4f}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        case = write_case(tmp, d, args.seed)
        out = Path(tmp) / "out.h5"
        try:
            timed(run_command(case, out))  # warm the numba caches
            runs = [timed(run_command(case, out)) for _ in range(args.repeat)]
        except SystemExit as exc:
            raise SystemExit(f"the run failed: {exc}") from None
        with h5py.File(out, "r") as f:
            attrs = dict(f.attrs)
    wall = statistics.median(r[0] for r in runs)
    rss = max(r[1] for r in runs)
    cpu = statistics.median(r[2] for r in runs)
    print(f"run to a/b = {attrs['final_a_rel']:.3f}, N = {attrs['final_N']:.6g}")
    print(f"whole process: wall {wall:.2f} s (runs {', '.join(f'{r[0]:.2f}' for r in runs)}), "
          f"CPU {cpu:.2f} s (runs {', '.join(f'{r[2]:.2f}' for r in runs)}), peak RSS "
          f"{rss:.0f} MiB")
    print(f"run's own split (wall, last run): build {attrs['time_build']:.2f} s (generation "
          f"and calibration), factorisation {attrs['time_setup']:.2f} s, loop "
          f"{attrs['time_loop']:.2f} s")


if __name__ == "__main__":
    main()
