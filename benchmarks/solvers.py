"""Implicit against explicit solver on the paper's plate: throughput of the explicit kernels,
one equilibrium from rest and a 20-step fatigue run. Prints sweeps, contact-updates per
second, the second thread's gain, sweeps from rest with each damping, the sweeps per fatigue
step against those of the same run's equilibrium from rest (at the fatigue tolerance), the
explicit / implicit time ratio (numba caches are warmed first), and the rate on the same plate with its particles
shuffled, with its centres jittered and on the random packing of cases/plate_random_d1.toml
(irregular packings, ordered by the solver along a Hilbert curve) against the square
lattice's.

    python benchmarks/solvers.py [--threads 1 2] [--diameters 4 2] [--throughput 4 2 1]
        [--orders 1] [--ratio max|mean]

A contact-update is one contact's force (Eq. 1) evaluated from the state of its two particles
and applied to both, once per sweep: contact-updates per second = n_contacts x sweeps / wall
time of the relaxation kernel call (time.perf_counter around it; the particles' integration
and the convergence checks run inside that time and are not counted separately; each contact
counts once however many threads share the sweep). Throughput: equilibria from rest with adaptive
damping to ratio 1e-5, repeated for at least ``--seconds`` and at least 3 times; best and
median, and the gain of each thread count: the one-thread median kernel time over its median
kernel time for the same equilibrium (every thread count takes the same sweeps), one block
per thread even where the solver's default (at least 2,048 contacts per block) keeps one. The
machine's load average is printed with it: the figures are only meaningful on an otherwise
idle machine.
"""

import argparse
import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.solvers.explicit import ExplicitSolver
from demfat.solvers.implicit import ImplicitSolver
from demfat.specimen import square_plate


def _plate(d_mm):
    return square_plate(0.1, 0.16, 1.0, d_mm * 1e-3, 0.012, 1e6, 1e10, 1e10)


def equilibrium(sp, make):
    start = time.perf_counter()
    solver = make(sp)
    solver.delta_bar()
    return solver, time.perf_counter() - start


def fatigue(sp, make, steps=20):
    """(solver, wall time, steps done, sweeps from rest) of a fatigue run (consistent scheme)
    after one equilibrium from rest."""
    solver = make(sp)
    solver.delta_bar()
    cold = getattr(solver, "last_sweeps", 0)
    settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, scheme="consistent", max_steps=steps)
    start = time.perf_counter()
    outcome = run_fatigue(sp, solver, settings, sp.delta_bar_intact)
    return solver, time.perf_counter() - start, outcome.steps, cold


def shuffled(sp, seed=1):
    """The plate with its particles in a random order (contacts renumbered)."""
    pk = sp.packing
    perm = np.random.default_rng(seed).permutation(pk.n_particles)
    rank = np.argsort(perm)
    packing = dataclasses.replace(pk, positions=pk.positions[perm], radii=pk.radii[perm],
                                  contacts=rank[pk.contacts])
    cons = sp.constraints.copy()
    cons[:, 0] = rank[cons[:, 0]]
    return dataclasses.replace(sp, packing=packing, load=sp.load[perm],
                               measure=sp.measure[perm], constraints=cons)


def jittered(sp, amount=0.15, seed=7):
    """The plate with centres moved by up to ``amount`` d (normals and arms follow)."""
    pk = sp.packing
    rng = np.random.default_rng(seed)
    d = 2 * float(np.mean(pk.radii))
    pos = pk.positions + rng.uniform(-amount, amount, pk.positions.shape) * d
    gap = pos[pk.contacts[:, 1]] - pos[pk.contacts[:, 0]]
    dist = np.linalg.norm(gap, axis=1)
    packing = dataclasses.replace(pk, positions=pos, normals=gap / dist[:, None],
                                  arms=np.column_stack([dist, dist]) / 2)
    return dataclasses.replace(sp, packing=packing)


def random_plate(d_mm, seed=0):
    """The Sec. 4.1 plate on the random packing of cases/plate_random_d1.toml, mean diameter
    ``d_mm``, bonds calibrated to E = 10 GPa, nu = 0.2."""
    from demfat.case import load_case
    from demfat.simulation import build_specimen

    case = load_case(Path(__file__).resolve().parents[1] / "cases" / "plate_random_d1.toml")
    packing = dataclasses.replace(case.packing, diameter=d_mm * 1e-3, seed=seed)
    return build_specimen(dataclasses.replace(case, packing=packing))


def throughput(sp, threads, seconds, damping="adaptive", tolerance=1e-5, ratio="max"):
    """(sweeps, best and median contact-updates / s) of repeated equilibria from rest."""
    solver = ExplicitSolver.for_specimen(sp, damping=damping, threads=threads,
                                         min_block_contacts=0, tolerance=tolerance, ratio=ratio)
    rates = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(rates) < 3:
        solver.reset()
        solver.delta_bar()
        rates.append(solver.last_sweeps * sp.packing.n_contacts / solver.last_seconds)
    return solver.last_sweeps, max(rates), float(np.median(rates))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--diameters", type=float, nargs="*", default=[4, 2])
    parser.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--dampings", nargs="*", default=["adaptive", "local", "viscous"])
    parser.add_argument("--throughput", type=float, nargs="*", default=[4, 2, 1],
                        help="plate diameters (mm) of the throughput table")
    parser.add_argument("--orders", type=float, nargs="*", default=[1],
                        help="plate diameters (mm) of the square / shuffled / jittered rates")
    parser.add_argument("--fatigue-tolerance", type=float, default=1e-10,
                        help="explicit solver tolerance of the fatigue runs")
    parser.add_argument("--ratio", choices=("max", "mean"), default="max",
                        help="unbalanced-force ratio of every explicit solve")
    parser.add_argument("--seconds", type=float, default=2.0,
                        help="minimum timing per throughput entry")
    args = parser.parse_args()
    for threads in args.threads:  # warm the caches of every kernel
        for damping in args.dampings:
            ExplicitSolver.for_specimen(_plate(8), damping=damping, threads=threads,
                                        tolerance=1e-3).delta_bar()
    if args.throughput:
        print(f"load average {os.getloadavg()[0]:.2f} (1 min) on {os.cpu_count()} cpus")
        print(f"{'d mm':>5} {'particles':>9} {'contacts':>8} {'threads':>7} {'sweeps':>7} "
              f"{'best Mupd/s':>11} {'median':>7} {'gain':>5}")
        for d in args.throughput:
            sp = _plate(d)
            base = None
            for threads in args.threads:
                sweeps, best, median = throughput(sp, threads, args.seconds, ratio=args.ratio)
                base = median if base is None else base
                print(f"{d:5g} {sp.packing.n_particles:9d} {sp.packing.n_contacts:8d} "
                      f"{threads:7d} {sweeps:7d} {best / 1e6:11.1f} {median / 1e6:7.1f} "
                      f"{median / base:5.2f}", flush=True)
        print(f"load average {os.getloadavg()[0]:.2f} (1 min)\n")
    for d in args.orders:
        sp = _plate(d)
        print(f"{'d mm':>5} {'packing':<9} {'sweeps':>7} {'median Mupd/s':>13} {'/ square':>8} {'contacts':>9}")
        base = None
        variants = (("square", sp), ("shuffled", shuffled(sp)), ("jittered", jittered(sp)),
                    ("random", random_plate(d)))
        for label, spec in variants:
            sweeps, _, median = throughput(spec, 1, args.seconds, ratio=args.ratio)
            base = median if base is None else base
            print(f"{d:5g} {label:<9} {sweeps:7d} {median / 1e6:13.1f} {median / base:8.2f} "
                  f"{spec.packing.n_contacts:9d}", flush=True)
        print(f"load average {os.getloadavg()[0]:.2f} (1 min)\n")
    print(f"{'d mm':>5} {'solver':<22} {'equil. s':>9} {'sweeps':>9} {'Mupd/s':>8} "
          f"{'fatigue s':>11} {'steps':>6} {'sweeps/step':>12} {'from rest':>10} "
          f"{'expl/impl':>10}")
    for d in args.diameters:
        sp = _plate(d)
        _, t_imp = equilibrium(sp, ImplicitSolver.for_specimen)
        _, f_imp, n_imp, _ = fatigue(sp, ImplicitSolver.for_specimen)
        print(f"{d:5g} {'implicit':<22} {t_imp:9.3f} {'-':>9} {'-':>8} {f_imp:11.3f} "
              f"{n_imp:6d} {'-':>12} {'-':>10} {1:10.1f}")
        from_rest = {}
        for damping in args.dampings:
            for threads in args.threads:
                make = lambda s: ExplicitSolver.for_specimen(s, damping=damping, threads=threads,
                                                             tolerance=1e-5, ratio=args.ratio)
                solver, t_exp = equilibrium(sp, make)
                from_rest[damping] = solver.last_sweeps
                rate = solver.last_sweeps * sp.packing.n_contacts / solver.last_seconds / 1e6
                label = f"explicit {damping} {threads}t"
                if damping == "viscous":
                    print(f"{d:5g} {label:<22} {t_exp:9.3f} {solver.last_sweeps:9d} "
                          f"{rate:8.1f}", flush=True)
                    continue
                # The consistent scheme works on differences of successive equilibria.
                make_f = lambda s: ExplicitSolver.for_specimen(
                    s, damping=damping, threads=threads, tolerance=args.fatigue_tolerance,
                    ratio=args.ratio)
                solver_f, f_exp, steps, cold = fatigue(sp, make_f)
                per_step = (solver_f.sweeps_total - cold) / max(solver_f.solves - 1, 1)
                print(f"{d:5g} {label:<22} {t_exp:9.3f} {solver.last_sweeps:9d} {rate:8.1f} "
                      f"{f_exp:11.3f} {steps:6d} {per_step:12.0f} {cold:10d} "
                      f"{f_exp / f_imp:10.1f}",
                      flush=True)
        if {"local", "viscous"} <= from_rest.keys():
            print(f"{d:5g} sweeps from rest: viscous 0.141 / local 0.7 = "
                  f"{from_rest['viscous'] / from_rest['local']:.1f}")
        if {"local", "adaptive"} <= from_rest.keys():
            print(f"{d:5g} sweeps from rest: local 0.7 / adaptive = "
                  f"{from_rest['local'] / from_rest['adaptive']:.1f}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
