"""Compile the explicit engine's relaxation kernels into numba's cache, in a process of its
own (started by conftest.py when the cache lacks them, as after installing): each kernel
takes 10-25 s to compile, and the suite's explicit tests would otherwise compile them one
after the other on one core while the second stays idle. The kernels are compiled by small
relaxations of a tiny plate, so with the argument types a run passes."""

from demfat.errors import NotConverged
from demfat.packing import square_packing
from demfat.solvers.explicit import ExplicitSolver
from demfat.specimen import outline, plate

D = 4e-3
#: (damping, threads): the fast tests' first (the default adaptive one-thread kernel, then
#: the other one-thread kernels and the two-thread local one; conftest.py runs the tests
#: that use them last), the slow tests' after.
NEEDED = (("adaptive", 1), ("local", 1), ("viscous", 1), ("local", 2), ("adaptive", 2),
          ("viscous", 2))


def main():
    packing = square_packing(6, 8, D)
    x0, y0, x1, y1 = outline(packing)
    specimen = plate(packing, x1 - x0, y1 - y0, 1.0, 2 * D, 1e6, 1e10, 1e10)
    for damping, threads in NEEDED:
        solver = ExplicitSolver.for_specimen(specimen, damping=damping, threads=threads,
                                             tolerance=0.0, max_sweeps=20, min_block_contacts=0)
        try:
            solver.delta_bar()
        except NotConverged:
            pass


if __name__ == "__main__":
    main()
