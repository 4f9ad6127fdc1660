"""The implicit solver's factorisation of the Sec. 4.1 plate stiffness, library against library.

Each variant runs in a fresh process: the plate at diameter d is built and handed to the
implicit solver, whose factorisation is timed (ordering, factorisation and the rewrite as unit
L D L^T, not the assembly nor the first solve). Printed per variant: factor time, stored entries of L (diagonal
included), the peak RSS of the process and its growth during the factorisation, and the
entries one restricted solve touches (median over 40 random dofs of the column lengths on the
dof's elimination-tree path: the work of a tip move's sparse triangular solves).

    python benchmarks/factorisation.py [--sizes 0.5 0.25] [--variants superlu cholmod ...]

Variants: superlu (SuperLU, MMD on A^T + A, symmetric mode), cholmod (CHOLMOD supernodal,
its own AMD ordering), cholmod-metis (METIS nested dissection offered, needs pymetis),
cholmod-getfactor (the factor copied out by cvxopt's getfactor instead of read in place).
"""

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
VARIANTS = ["superlu", "cholmod", "cholmod-metis", "cholmod-getfactor"]


def one(d_mm, variant):
    """Measure one variant in this process; returns a dict."""
    sys.path.insert(0, str(ROOT))
    from demfat._jit import start_up
    from demfat.linalg import reach
    from demfat.solvers import factor as factor_module
    from demfat.solvers import implicit, reference
    from demfat.case import parse_case
    from demfat.paper import plate_case_text
    from demfat.simulation import build_specimen

    got = {}
    base = factor_module.SparseFactor

    class Timed(base):
        backend = "superlu" if variant == "superlu" else "cholmod"

        def __init__(self, k0, order=None):
            got["rss_before_MiB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            start = time.perf_counter()
            super().__init__(k0, order if variant == "cholmod-metis" else None)
            _ = self._l  # CHOLMOD's supernodes rewritten as L (else at the first restricted solve)
            got["factor_s"] = time.perf_counter() - start

    if variant == "cholmod-getfactor":
        factor_module._supernodes = lambda factor, n: None
    factor_module.DISSECTION_MIN = 0
    reference.SparseFactor = Timed
    start_up()  # numba's one-time cost, paid here rather than beside the factorisation
    text = plate_case_text(1).replace("diameter = 0.001", f"diameter = {d_mm * 1e-3!r}")
    specimen = build_specimen(parse_case(text, f"plate at d = {d_mm:g} mm"))
    factor = implicit.ImplicitSolver.for_specimen(specimen)._ref.k0
    n = len(factor._udiag)
    column = np.diff(factor._l[0])
    mark, found = np.zeros(n, np.bool_), np.empty(n, np.int64)
    touched = []
    for dof in np.random.default_rng(0).integers(0, n, 40):
        path = reach(factor._parent, factor._perm_r[[dof]], mark, found)
        mark[path] = False
        touched.append(int(column[path].sum()))
    got.update(variant=variant, d_mm=d_mm, particles=specimen.packing.n_particles, dofs=n,
               nnz=factor.nnz, path_entries=float(np.median(touched)),
               peak_MiB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    return got


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="*", default=[0.5, 0.25])
    parser.add_argument("--variants", nargs="*", default=VARIANTS, choices=VARIANTS)
    parser.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one(float(args.one[0]), args.one[1])))
        return
    print("| library, ordering | particles | factor (s) | L entries | peak RSS (MiB) | "
          "RSS growth (MiB) | entries per path |")
    print("|---|---|---|---|---|---|---|")
    for d in args.sizes:
        for variant in args.variants:
            out = subprocess.run([sys.executable, __file__, "--one", str(d), variant],
                                 capture_output=True, text=True)
            if out.returncode:
                print(f"| {variant} | d = {d:g} mm | failed: {out.stderr.strip()[-200:]} |")
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"| {variant} | {r['particles']:,} | {r['factor_s']:.2f} | {r['nnz']:.3g} | "
                  f"{r['peak_MiB']:,.0f} | {r['peak_MiB'] - r['rss_before_MiB']:,.0f} | "
                  f"{r['path_entries']:.3g} |", flush=True)


if __name__ == "__main__":
    main()
