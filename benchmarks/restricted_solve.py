"""A tip move's restricted solves, column by column against supernode by supernode.

Builds the Sec. 4.1 plate at diameter d, factorises it as a run does, takes the contacts
nearest the crack tips (3 per tip, as a tip move weighs them) and solves L X = P B for the
vectors of 1, 2, 3 and 6 of them in turn with ``linalg.sparse_triangular_solve`` (the column
kernel) and ``linalg.supernodal_unit_lower_solve`` (the supernodal one), alternating, then
the back-substitution L^T x = y restricted to their dofs (a random y) with
``linalg.unit_lower_transpose_solve_at`` and ``linalg.supernodal_transpose_solve_at``, and
prints the medians, their ratio and whether the two agree bit for bit.

    python benchmarks/restricted_solve.py [--diameter 0.25] [--repeat 15]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import tomli_w

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from demfat.case import parse_case  # noqa: E402
from demfat.linalg import (sparse_triangular_solve, supernodal_transpose_solve_at,  # noqa: E402
                           supernodal_unit_lower_solve, unit_lower_transpose_solve_at)
from demfat.paper import plate_case  # noqa: E402
from demfat.simulation import build_specimen  # noqa: E402
from demfat.solvers.factor import union_right_hand_sides  # noqa: E402
from demfat.solvers import make_solver  # noqa: E402


def nearest_contacts(specimen, per_tip=3):
    """The ``per_tip`` contacts whose points lie nearest each tip contact's, tips left out."""
    p = specimen.packing
    points = 0.5 * (p.positions[p.contacts[:, 0]] + p.positions[p.contacts[:, 1]])
    out = []
    for tip in specimen.tips:
        order = np.argsort(np.linalg.norm(points - points[tip], axis=1))
        out += [int(c) for c in order[1:per_tip + 1]]
    return out


def right_hand_sides(ref, contacts):
    """(factor rows, values (k, 2 m)) of the contacts' (n, s) vectors, as ``split_many``."""
    dofs, coef = union_right_hand_sides(ref.pairs(contacts))
    return ref.k0._perm_r[dofs], coef


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--diameter", type=float, default=0.25, help="particle diameter, mm")
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    table = plate_case(1)
    table["packing"]["diameter"] = args.diameter * 1e-3
    case = parse_case(tomli_w.dumps(table), "plate.toml")
    specimen = build_specimen(case)
    solver = make_solver("implicit", specimen, case.solver, case.material.density)
    ref = solver._ref
    f = ref.k0
    ends = f.supernodes()
    contacts = nearest_contacts(specimen)
    print(f"d = {args.diameter:g} mm: {specimen.packing.n_particles:,} particles, "
          f"{f.nnz:.3g} entries in L, widest supernode {np.bincount(ends).max()} columns")
    print("contacts  rhs  reach  entries on it  column (ms)  supernodal (ms)  ratio  same")
    for k in (1, 2, 3, 6):
        start, coef = right_hand_sides(ref, contacts[:k])
        work = np.zeros((len(f._work), coef.shape[1]))
        column = lambda: sparse_triangular_solve(*f._l, f._udiag, True, f._parent, start,  # noqa: E731
                                                 coef, work, f._mark, f._stack)
        supernodal = lambda: supernodal_unit_lower_solve(*f._l, ends, f._parent, start,  # noqa: E731
                                                         coef, work, f._mark, f._stack)
        supernodal()
        times = {column: [], supernodal: []}
        for _ in range(args.repeat):
            for kernel in times:
                t = time.perf_counter()
                got = kernel()
                times[kernel].append(time.perf_counter() - t)
                if kernel is column:
                    want = got
        same = np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        entries = int(np.sum(np.diff(f._l[0])[want[0]]))
        a, b = (1e3 * np.median(times[kern]) for kern in (column, supernodal))
        print(f"{k:8d} {coef.shape[1]:4d} {len(want[0]):6d} {entries:14.3g} {a:12.1f} "
              f"{b:16.1f} {a / b:6.2f}  {same}")
    print("back-substitution at the dofs of the 6 contacts (ms): column, supernodal, ratio, same")
    y0 = np.random.default_rng(0).normal(size=len(f._work))
    targets = f._perm_c[np.unique(ref.rows(contacts)[0])]
    times, results = ([], []), [None, None]
    for _ in range(args.repeat):
        for i in range(2):
            y, known = y0.copy(), np.zeros(len(y0), np.bool_)
            t = time.perf_counter()
            if i:
                supernodal_transpose_solve_at(*f._l, ends, f._parent, y, known, targets,
                                              f._stack)
            else:
                unit_lower_transpose_solve_at(*f._l, f._parent, y, known, targets, f._stack)
            times[i].append(time.perf_counter() - t)
            results[i] = y
    a, b = (1e3 * np.median(t) for t in times)
    print(f"{a:.1f} {b:.1f} {a / b:.2f} {np.array_equal(*results)}")


if __name__ == "__main__":
    main()
