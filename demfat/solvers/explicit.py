"""Quasi-static equilibrium by dynamic relaxation, as PFC reaches it (Sec. 2).

Explicit leapfrog time stepping of the particles with the contact forces of Eq. 1 (elastic
(1 - D) k delta), damped in one of three ways:

- ``adaptive`` (default): mass-proportional damping at the critical value of the slowest mode,
  from the Rayleigh quotient of the velocity (adaptive dynamic relaxation, Underwood 1983), the
  time step at the stability bound, and the specimen's rigid-body motions balanced every sweep
  (a coarse correction; demfat.relaxation gives the formulas and references);
- ``local``: PFC's local damping alpha (default 0.7);
- ``viscous``: the paper's dashpots c = 0.141 sqrt(k_n m).

Every sweep is one force pass over the contacts. Each solve starts from the previous
equilibrium (warm start) and stops when the unbalanced-force ratio, the largest (or the mean)
|F_unbalanced| over the mean contact force, falls below ``tolerance`` (default 1e-10: the
fatigue loop differentiates successive equilibria, Sec. 3.2).

Masses: a disc of density rho and thickness w has m = rho pi r^2 w and I = m r^2 / 2; the
time step is dt = 2 s / sqrt(b omega2) with the Gershgorin bound
omega2 = max_i sum_j |K_ij| / sqrt(m_i m_j) of M^-1/2 K M^-1/2 (physical units), s the safety
factor and b = 1 + alpha with local damping (which can raise a decelerating force to
(1 + alpha) |F|), 1 otherwise. With density scaling every degree of freedom gets the mass
m_i = beta K_ii (Jacobi scaling: translations and rotations alike), beta = b max_i rho_i /
(2 s)^2 with rho_i = sum_j |K_ij| / sqrt(K_ii K_jj): then omega_max <= 2 s and the unit time
step dt = 1 s is stable. The adaptive damping takes its step at the bound itself (s drops out).
The equilibrium does not depend on the masses, only the path to it does.

The particles are renumbered along a Hilbert curve through their centres (Hilbert 1891), so
that the particles of a contact lie close in memory whatever order the packing has; the
solver's results are in the packing's order.

The parts: the stepped system (``dynamic_relaxation``: masses, time step, dashpots, Hilbert
order, rigid-body modes, the kernels' data) and ``ExplicitSolver``, which holds the damage,
decides convergence and answers the Solver protocol.
"""

import time

import numpy as np

from demfat.contact import contact_displacements
from demfat.errors import NotConverged
from demfat.solvers.dynamic_relaxation import DynamicRelaxation

#: Default unbalanced-force ratio: the Sec. 3.2 schemes differentiate successive equilibria
#: (the consistent scheme's large steps need about 1e-10, the paper's 1e-3 steps 1e-8).
TOLERANCE = 1e-10
DAMPINGS = ("adaptive", "local", "viscous")
#: Fewest sweeps a trial break (``break_energy``) may take before it counts as a mechanism.
TRIAL_SWEEPS = 100_000


class ExplicitSolver:
    """Dynamic relaxation (numba), warm-started between fatigue steps."""

    name = "explicit"

    def __init__(self, packing, kn, ks, load, constraints, measure, damage, thickness,
                 density=2500.0, density_scaling=True, damping="adaptive", alpha=0.7,
                 tolerance=TOLERANCE, ratio="max", max_sweeps=10_000_000, safety=0.8, threads=1,
                 check_every=10, min_block_contacts=2048):
        if damping not in DAMPINGS:
            raise ValueError(f"damping must be one of {DAMPINGS}, not {damping!r}")
        self._packing = packing
        self._kn = np.ascontiguousarray(kn, float)
        self._ks = np.ascontiguousarray(ks, float)
        self._load = np.ascontiguousarray(load, float)
        self._d = np.array(damage, float)
        free = np.ones((packing.n_particles, 3), np.bool_)
        free[constraints[:, 0], constraints[:, 1]] = False
        self._relaxation = DynamicRelaxation(
            packing, self._kn, self._ks, self._load, free, thickness, density,
            density_scaling, damping, alpha, safety, threads, check_every, min_block_contacts)
        self.dt = self._relaxation.dt
        # in the solver's (Hilbert) order, so that delta_bar sums the same terms in the same
        # order whatever order the packing came in
        self._measure = np.asarray(measure, float)[self._relaxation.perm]
        self.tolerance, self._use_max = float(tolerance), ratio == "max"
        self._max_sweeps = int(max_sweeps)
        self._dirty = True
        self.sweeps_total = 0
        self._taken = 0
        self.solves = 0
        self.last_sweeps = 0
        self.last_ratio = np.nan
        self.last_seconds = np.nan  #: wall time of the last kernel call

    @property
    def _u(self):
        return self._relaxation.u

    @classmethod
    def for_specimen(cls, specimen, **options):
        return cls(specimen.packing, specimen.kn, specimen.ks, specimen.load,
                   specimen.constraints, specimen.measure, specimen.damage0,
                   specimen.thickness, **options)

    def _equilibrate(self):
        if not self._dirty:
            return
        self._relaxation.from_rest(self._d)
        start = time.perf_counter()
        sweeps, ratio = self._relaxation.sweeps(self.tolerance, self._use_max,
                                                self._max_sweeps)
        self.last_seconds = time.perf_counter() - start
        self.sweeps_total += sweeps
        self.solves += 1
        self.last_sweeps, self.last_ratio = int(sweeps), float(ratio)
        if not ratio < self.tolerance:
            raise NotConverged(f"explicit solver did not converge: unbalanced-force ratio "
                               f"{ratio:.3g} > tolerance {self.tolerance:g} after {sweeps} "
                               "sweeps (raise [solver] max_sweeps or tolerance)")
        self._dirty = False

    # -- Solver interface -------------------------------------------------------------------
    def damage(self):
        return self._d.copy()

    def set_damage(self, contacts, damage):
        contacts = np.atleast_1d(np.asarray(contacts, np.int64))
        if np.any(self._d[contacts] != damage):
            self._d[contacts] = damage
            self._dirty = True

    def commit(self):
        """Nothing to rebuild: the next solve starts from the current state anyway."""

    def contact_displacements(self, contacts):
        self._equilibrate()
        pk = self._packing
        return contact_displacements(self._u, pk.contacts, pk.normals, pk.arms,
                                     np.atleast_1d(np.asarray(contacts, np.int64)))

    def tip_displacements(self, contacts):
        """``contact_displacements``: nothing to keep ready."""
        return self.contact_displacements(contacts)

    def break_energy(self, contacts):
        """Energy (J) the specimen would release under its constant load if each of
        ``contacts`` broke alone (``trial_breaks``)."""
        return trial_breaks(self, contacts)

    def delta_bar(self):
        self._equilibrate()
        return float(np.sum(self._measure * self._relaxation.state[:, :3]))

    def displacement(self):
        self._equilibrate()
        return self._u

    def reset(self):
        """Back to rest at zero displacement: the next query solves from scratch."""
        self._relaxation.reset()
        self._dirty = True

    def checkpoint(self):
        """What the solver carries between steps, as arrays (docs/results.md, /state): the
        damage, the particles' state (the warm start), the adaptive damping's scalars and
        the sweep counters."""
        return dict(damage=self._d.copy(), particles=self._relaxation.state.copy(),
                    dyn=self._relaxation.dyn.copy(),
                    counters=np.array([self.sweeps_total, self._taken, self.solves,
                                       self.last_sweeps, int(self._dirty)], np.int64),
                    last_ratio=np.array([self.last_ratio]))

    def restore(self, state):
        """Back to a ``checkpoint`` of a solver built for the same specimen and settings."""
        particles = np.asarray(state["particles"], float)
        relax = self._relaxation
        if particles.shape != relax.state.shape:
            raise ValueError("checkpoint of another lattice")
        self._d = np.array(state["damage"], float)
        relax.state[...] = particles
        relax.dyn[...] = state["dyn"]
        (self.sweeps_total, self._taken, self.solves, self.last_sweeps,
         dirty) = (int(v) for v in state["counters"])
        self._dirty = bool(dirty)
        self.last_ratio = float(state["last_ratio"][0])

    def tip_system(self, contacts, as_active=False):
        """Not offered: every change goes through a relaxation of the whole lattice."""
        return None

    def stats(self):
        """Sweeps, solves, time step and the last unbalanced-force ratio."""
        return dict(sweeps_total=self.sweeps_total, solves=self.solves, dt=self.dt,
                    last_ratio=self.last_ratio)

    def expect(self, contacts):
        """Nothing to prepare: each change is a relaxation."""

    def take_sweeps(self):
        """Sweeps since the last call (for the fatigue history)."""
        value = self.sweeps_total - self._taken
        self._taken = self.sweeps_total
        return value


def trial_breaks(solver, contacts):
    """Energy (J) the specimen would release under its constant load if each of
    ``contacts`` broke alone, for an ``ExplicitSolver``: f^T (u' - u) / 2 (Clapeyron) from one relaxation per
    contact with it broken, warm-started from the current state, which is restored after
    each; their sweeps count in the totals. inf where the relaxation does not converge
    within 50 times the sweeps of the last equilibrium (at least ``TRIAL_SWEEPS``): the
    break would free part of the specimen."""
    solver._equilibrate()
    work = float(np.sum(solver._load * solver._u))
    state = solver.checkpoint()
    out = np.empty(len(np.atleast_1d(contacts)))
    spent = solves = 0
    cap = solver._max_sweeps
    solver._max_sweeps = min(cap, max(TRIAL_SWEEPS, 50 * solver.last_sweeps))
    for i, c in enumerate(np.atleast_1d(np.asarray(contacts, np.int64)).tolist()):
        solver.set_damage([c], 1.0)
        try:
            solver._equilibrate()
            out[i] = 0.5 * (float(np.sum(solver._load * solver._u)) - work)
        except NotConverged:
            out[i] = np.inf
        spent, solves = spent + solver.last_sweeps, solves + 1
        solver.restore(state)
    solver._max_sweeps = cap
    solver.sweeps_total += spent
    solver.solves += solves
    return out
