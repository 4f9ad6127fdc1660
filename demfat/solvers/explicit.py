"""Quasi-static equilibrium by dynamic relaxation, as PFC reaches it (Sec. 2).

Explicit leapfrog time stepping of the particles with the contact forces of Eq. 1: elastic
(1 - D) k delta plus, optionally, the paper's viscous dashpots c = 0.141 sqrt(k_n m), and/or
PFC's local damping alpha (default 0.7). Each solve starts from the previous equilibrium
(warm start) and stops when the unbalanced-force ratio, mean (or max) |F_unbalanced| over the
mean contact force, falls below ``tolerance``.

Masses: a disc of density rho and thickness w has m = rho pi r^2 w and I = m r^2 / 2; the
time step is dt = 2 s / sqrt(b omega2) with the Gershgorin bound
omega2 = max_i sum_j |K_ij| / sqrt(m_i m_j) of M^-1/2 K M^-1/2 (physical units), s the safety
factor and b = 1 + alpha with local damping (which can raise a decelerating force to
(1 + alpha) |F|), 1 otherwise. With density scaling every degree of freedom gets the mass
m_i = beta K_ii (Jacobi scaling: translations and rotations alike), beta = b max_i rho_i /
(2 s)^2 with rho_i = sum_j |K_ij| / sqrt(K_ii K_jj): then omega_max <= 2 s and the unit time
step dt = 1 s is stable. The equilibrium does not depend on
the masses, only the path to it does.
"""

import time

import numpy as np
import scipy.sparse as sp

from demfat.contact import DAMPING_RATIO, contact_displacements, stiffness_triplets
from demfat.errors import NotConverged
from demfat import relaxation


class ExplicitSolver:
    """Dynamic relaxation (numba), warm-started between fatigue steps."""

    name = "explicit"

    def __init__(self, packing, kn, ks, load, constraints, measure, damage, thickness,
                 density=2500.0, density_scaling=True, damping="local", alpha=0.7,
                 tolerance=1e-5, ratio="mean", max_sweeps=10_000_000, safety=0.8, threads=1,
                 check_every=10, min_block_contacts=2048):
        self._packing = packing
        self._kn = np.ascontiguousarray(kn, float)
        self._ks = np.ascontiguousarray(ks, float)
        self._load = np.ascontiguousarray(load, float)
        self._measure = np.asarray(measure, float)
        self._d = np.array(damage, float)
        n = packing.n_particles
        self._free = np.ones((n, 3), np.bool_)
        self._free[constraints[:, 0], constraints[:, 1]] = False
        # Gershgorin bound of every stiffness row (physical dofs, intact lattice).
        rows, cols, vals = stiffness_triplets(packing.contacts, packing.normals, packing.arms,
                                              packing.radii, self._kn, self._ks,
                                              np.zeros(packing.n_contacts))
        k = sp.coo_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n)).tocsr()
        # Physical stiffness K_phys = R K R with R = diag(1, 1, r) (K is in phi = r theta).
        r_diag = np.column_stack([np.ones(n), np.ones(n), packing.radii]).ravel()
        k_abs = abs(sp.diags(r_diag) @ k @ sp.diags(r_diag)).tocsr()
        k_diag = k_abs.diagonal()
        # Local damping can raise a decelerating force to (1 + alpha) |F|: the stable step
        # shrinks by sqrt(1 + alpha).
        boost = 1.0 + (alpha if damping == "local" else 0.0)
        if density_scaling:
            # Jacobi scaling m_i = beta K_ii: omega_max^2 <= max_i sum_j |K_ij| / sqrt(m_i m_j)
            # = max_i rho_i / beta (units consistent across translations and rotations).
            inv_sqrt = 1.0 / np.sqrt(np.maximum(k_diag, 1e-300))
            rho = inv_sqrt * (k_abs @ inv_sqrt)
            beta = boost * rho.max() / (2 * safety) ** 2
            self.dt = 1.0
            mass = (beta * np.maximum(k_diag, 1e-300)).reshape(n, 3)
        else:
            m = density * np.pi * packing.radii**2 * thickness
            mass = np.column_stack([m, m, 0.5 * m * packing.radii**2])
            inv_sqrt = 1.0 / np.sqrt(mass.ravel())
            omega2 = (inv_sqrt * (k_abs @ inv_sqrt)).max()
            self.dt = safety * 2.0 / np.sqrt(boost * omega2)
        self._inv_mass = np.where(self._free, 1.0 / mass, 0.0)  # fixed dofs never move
        if damping == "viscous":
            pm = 0.5 * (mass[packing.contacts[:, 0], 0] + mass[packing.contacts[:, 1], 0])
            self._cn = DAMPING_RATIO * np.sqrt(self._kn * pm)
            self._cs = DAMPING_RATIO * np.sqrt(self._ks * pm)
            self._alpha = 0.0
        else:
            self._cn = np.zeros(packing.n_contacts)
            self._cs = np.zeros(packing.n_contacts)
            self._alpha = float(alpha)
        self.tolerance, self._use_max = float(tolerance), ratio == "max"
        self._max_sweeps, self._check = int(max_sweeps), int(check_every)
        # One block per thread, each of at least ``min_block_contacts`` contacts: a shorter
        # sweep (about 10 us at 2,000 contacts) does not pay for its parallel region.
        self._layout = lay = relaxation.Layout(packing.contacts, packing.normals, packing.arms,
                                               n, int(threads), min_block_contacts)
        self._threads = len(lay.bounds) - 1
        if self._threads > 1:
            relaxation.set_threads(self._threads)
        viscous = damping == "viscous"
        self._kernel = getattr(relaxation, "relax_" + ("viscous" if viscous else "local")
                               + ("_parallel" if self._threads > 1 else ""))
        R = relaxation
        self._table = table = np.zeros((packing.n_contacts, R.N_COEF))
        table[:, [R.NX, R.NY]] = lay.normals
        table[:, [R.LP, R.LQ]] = lay.arms
        self._dashpots = np.column_stack([self._cn[lay.order], self._cs[lay.order]])
        self._state = state = np.zeros((n, R.N_STATE))
        state[:, [R.HX, R.HY, R.HT]] = self.dt * self._inv_mass
        self._loaded = np.flatnonzero(np.any(self._load != 0.0, axis=1)).astype(np.uint32)
        self._load_rows = np.ascontiguousarray(self._load[self._loaded])
        self._inv_r = 1.0 / np.asarray(packing.radii, float)
        self._dirty = True
        self.sweeps_total = 0
        self._taken = 0
        self.solves = 0
        self.last_sweeps = 0
        self.last_ratio = np.nan
        self.last_seconds = np.nan  #: wall time of the last kernel call

    @property
    def _u(self):
        return self._state[:, :3].copy()

    @classmethod
    def for_specimen(cls, specimen, **options):
        return cls(specimen.packing, specimen.kn, specimen.ks, specimen.load,
                   specimen.constraints, specimen.measure, specimen.damage0,
                   specimen.thickness, **options)

    def _equilibrate(self):
        if not self._dirty:
            return
        lay, R = self._layout, relaxation
        stiff = 1.0 - self._d[lay.order]
        self._table[:, R.KN] = stiff * self._kn[lay.order]
        self._table[:, R.KS] = stiff * self._ks[lay.order]
        st = self._state
        st[:, [R.VX, R.VY, R.VT]] = 0.0  # from rest at the current displacements
        st[:, [R.FX, R.FY, R.FM]] = 0.0
        start = time.perf_counter()
        sweeps, ratio = self._kernel(lay.gs, lay.xs, lay.cp, lay.cq, self._table, self._dashpots,
                                     st, self._loaded, self._load_rows, self._inv_r, lay.bounds,
                                     lay.cross, self.dt, self._alpha, self.tolerance,
                                     self._use_max, self._max_sweeps, self._check)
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

    def delta_bar(self):
        self._equilibrate()
        return float(np.sum(self._measure * self._u))

    def displacement(self):
        self._equilibrate()
        return self._u

    def reset(self):
        """Back to rest at zero displacement: the next query solves from scratch."""
        self._state[:, :3] = 0.0
        self._dirty = True

    def tip_system(self, contacts):
        """Not offered: every change goes through a relaxation of the whole lattice."""
        return None

    def stats(self):
        """Sweeps, solves, time step and the last unbalanced-force ratio."""
        return dict(sweeps_total=self.sweeps_total, solves=self.solves, dt=self.dt,
                    last_ratio=self.last_ratio)

    def take_sweeps(self):
        """Sweeps since the last call (for the fatigue history)."""
        value = self.sweeps_total - self._taken
        self._taken = self.sweeps_total
        return value
