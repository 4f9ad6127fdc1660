"""Cost of the free-body search per broken bond (demfat.mechanisms.free_body_dofs, as the
implicit solver calls it when a bond reaches D = 1), against the packing's size.

The paper's plate (2b = 100 mm, h = 160 mm, a0 = 12 mm) on square lattices of diameters
``--diameters`` (mm): the ``--bonds`` bonds of the crack plane ahead of the left crack are
broken one after another, and the search for what each newly broken bond leaves is timed
(time.process_time around the call, CPU seconds of this one-thread process: steadier than
wall time on a loaded machine; median over the bonds). With ``--baseline DIR`` (a source
tree of demfat, e.g. `git archive` of another branch) its mechanisms.free_body_dofs is timed on
the same states, interleaved call by call, and the pins of the two compared.

    python benchmarks/free_bodies.py [--diameters 1 0.5 0.25] [--bonds 40] [--baseline DIR]
"""

import argparse
import importlib.util
import statistics
import time
from pathlib import Path

import demfat  # noqa: F401  (first: it keeps the BLAS to one thread, as in a run)
import numpy as np

from demfat.bond_graph import bond_graph
from demfat.mechanisms import free_body_dofs
from demfat.specimen import square_plate


def baseline_search(folder):
    """free_body_dofs of the demfat tree in ``folder`` (its older signature)."""
    spec = importlib.util.spec_from_file_location("baseline_mechanisms",
                                                  Path(folder) / "demfat" / "mechanisms.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.free_body_dofs


def crack_plane_bonds(sp, count):
    """The first ``count`` intact bonds of the crack plane, from the left crack's tip on."""
    points = sp.packing.contact_points
    y = np.median(points[sp.damage0 >= 1.0, 1])
    ahead = np.flatnonzero((np.abs(points[:, 1] - y) < 1e-9) & (sp.damage0 < 1.0))
    return ahead[np.argsort(points[ahead, 0])][:count]


def measure(d_mm, n_bonds, old):
    sp = square_plate(0.1, 0.16, 1.0, d_mm * 1e-3, 0.012, 1e6, 1e10, 1e10)
    pk = sp.packing
    load = sp.load.ravel() * np.column_stack([np.ones(pk.n_particles), np.ones(pk.n_particles),
                                              1.0 / pk.radii]).ravel()  # moments M -> M / r
    held = np.unique(3 * sp.constraints[:, 0] + sp.constraints[:, 1])
    start = time.process_time()
    graph = bond_graph(pk.contacts, pk.n_particles)
    build = time.process_time() - start
    damage = sp.damage0.copy()
    new_t, old_t, same = [], [], True
    for c in crack_plane_bonds(sp, n_bonds):
        damage[c] = 1.0
        start = time.process_time()
        pins = free_body_dofs(pk, graph, sp.kn, sp.ks, damage, held, [c], load, False)
        new_t.append(time.process_time() - start)
        if old is not None:
            start = time.process_time()
            ref = old(pk, sp.kn, sp.ks, damage, held, [c], load)
            old_t.append(time.process_time() - start)
            same &= np.array_equal(pins, ref)
    row = (f"d = {d_mm:g} mm, {pk.n_particles:8,} particles: graph built once in "
           f"{1e3 * build:6.1f} ms; per broken bond {1e3 * statistics.median(new_t):6.2f} ms")
    if old is not None:
        row += (f", baseline {1e3 * statistics.median(old_t):6.2f} ms (ratio "
                f"{statistics.median(old_t) / statistics.median(new_t):5.1f}), same pins: {same}")
    print(row, flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--diameters", type=float, nargs="+", default=[1.0, 0.5, 0.25])
    parser.add_argument("--bonds", type=int, default=40)
    parser.add_argument("--baseline", type=Path, default=None)
    args = parser.parse_args()
    old = baseline_search(args.baseline) if args.baseline else None
    for d_mm in args.diameters:
        measure(d_mm, args.bonds, old)


if __name__ == "__main__":
    main()
