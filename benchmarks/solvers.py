"""Implicit against explicit solver on the paper's plate: one equilibrium from rest and a
20-step fatigue run, d = 4 and 2 mm. Prints sweeps, contact-updates per second and the
explicit / implicit time ratio (numba caches are warmed first).

    python benchmarks/solvers.py [--threads 1 2] [--diameters 4 2]
"""

import argparse
import time

import numpy as np

from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.solvers.explicit import ExplicitSolver
from demfat.solvers.implicit import ImplicitSolver
from demfat.specimen import plate


def _plate(d_mm):
    return plate(0.1, 0.16, 1.0, d_mm * 1e-3, 0.012, 1e6, 1e10, 1e10)


def equilibrium(sp, make):
    start = time.perf_counter()
    solver = make(sp)
    solver.delta_bar()
    return solver, time.perf_counter() - start


def fatigue(sp, make, steps=20):
    solver = make(sp)
    solver.delta_bar()
    settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, scheme="consistent", max_steps=steps)
    start = time.perf_counter()
    run_fatigue(sp, solver, settings, sp.intact_delta_bar())
    return solver, time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--diameters", type=float, nargs="*", default=[4, 2])
    parser.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--dampings", nargs="*", default=["local", "viscous"])
    args = parser.parse_args()
    _ = ExplicitSolver.for_specimen(_plate(8), tolerance=1e-3).delta_bar()  # warm the caches
    print(f"{'d mm':>5} {'solver':<22} {'equil. s':>9} {'sweeps':>9} {'Mupd/s':>8} "
          f"{'20 steps s':>11} {'sweeps/step':>12} {'expl/impl':>10}")
    for d in args.diameters:
        sp = _plate(d)
        _, t_imp = equilibrium(sp, ImplicitSolver.for_specimen)
        _, f_imp = fatigue(sp, ImplicitSolver.for_specimen)
        print(f"{d:5g} {'implicit':<22} {t_imp:9.3f} {'-':>9} {'-':>8} {f_imp:11.3f} "
              f"{'-':>12} {1:10.1f}")
        for damping in args.dampings:
            for threads in args.threads:
                make = lambda s: ExplicitSolver.for_specimen(s, damping=damping, threads=threads)
                solver, t_exp = equilibrium(sp, make)
                rate = solver.last_sweeps * sp.packing.n_contacts / t_exp / 1e6
                label = f"explicit {damping} {threads}t"
                if damping == "viscous" and threads > 1:
                    print(f"{d:5g} {label:<22} {t_exp:9.3f} {solver.last_sweeps:9d} "
                          f"{rate:8.1f}")
                    continue
                solver_f, f_exp = fatigue(sp, make)
                per_step = (solver_f.sweeps_total - solver_f.last_sweeps) / max(
                    solver_f.solves - 1, 1)
                print(f"{d:5g} {label:<22} {t_exp:9.3f} {solver.last_sweeps:9d} {rate:8.1f} "
                      f"{f_exp:11.3f} {per_step:12.0f} {f_exp / f_imp:10.1f}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
