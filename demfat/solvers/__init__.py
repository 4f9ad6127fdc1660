"""Quasi-static solvers: given the damage of every contact, the equilibrium of the lattice.

A solver holds the damage of every contact. ``set_damage`` changes some of them; the queries
return the equilibrium under the specimen's load at the current damage. ``commit`` tells the
solver that the current damage will stay the reference for a while (a performance hint: the
implicit solver rebuilds its low-rank base there). The fatigue loop does not know which solver
it has.
"""

from typing import Protocol

import numpy as np


class Solver(Protocol):
    name: str
    #: Unbalanced-force ratio an iterative solver converges to; None for an exact one.
    tolerance: float | None

    def set_damage(self, contacts: np.ndarray, damage: np.ndarray) -> None: ...

    def damage(self) -> np.ndarray: ...

    def commit(self) -> None: ...

    def contact_displacements(self, contacts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """delta_n, delta_s (m) of the given contacts."""

    def tip_displacements(self, contacts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``contact_displacements`` of the crack tips, asked for at every step (a solver may
        keep them ready)."""

    def break_energy(self, contacts: np.ndarray) -> np.ndarray:
        """Energy (J) the specimen would release under its constant load if each of the given
        intact contacts broke alone, the damage committed (the next-tip rule by energy)."""

    def delta_bar(self) -> float:
        """The specimen's displacement measure (m)."""

    def displacement(self) -> np.ndarray:
        """(n_particles, 3) u_x, u_y (m), theta (rad)."""

    def expect(self, contacts: np.ndarray) -> None:
        """A hint: the given contacts will change one after another (the implicit solver
        computes their sparse factors together); nothing else changes."""

    def take_sweeps(self) -> int:
        """Iterations spent since the last call (explicit sweeps; 0 for a direct solver)."""

    def tip_system(self, contacts: np.ndarray, as_active: bool = False) -> tuple | None:
        """The small linear system of the given contacts alone, for a compiled loop that
        changes only them (see ``ImplicitSolver.tip_system``); None where not offered."""

    def stats(self) -> dict:
        """Counters for the run's summary and result attributes (empty when none)."""


def make_solver(kind: str, specimen, options=None, density=2500.0) -> Solver:
    """The solver of the given kind for a specimen, at the specimen's initial damage.

    ``options`` is the case's [solver] table (a SolverSpec); the explicit solver reads its
    settings from it.
    """
    if kind == "implicit":
        from demfat.solvers.implicit import ImplicitSolver

        return ImplicitSolver.for_specimen(specimen)
    if kind == "explicit":
        from demfat.solvers.explicit import ExplicitSolver

        o = options
        settings = {} if o is None else dict(
            density=density, density_scaling=o.density_scaling, damping=o.damping,
            alpha=o.alpha, tolerance=o.tolerance, ratio=o.ratio, max_sweeps=o.max_sweeps,
            safety=o.safety, threads=o.threads)
        return ExplicitSolver.for_specimen(specimen, **settings)
    raise ValueError(f"unknown solver kind {kind!r}")
