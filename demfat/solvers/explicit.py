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
equilibrium (warm start) and stops when the unbalanced-force ratio, mean (or max)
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
"""

import dataclasses
import time

import numpy as np
import scipy.sparse as sp

from demfat.contact import (DAMPING_RATIO, contact_b_vectors, contact_displacements,
                            stiffness_triplets)
from demfat.errors import NotConverged
from demfat import relaxation

#: Default unbalanced-force ratio: the Sec. 3.2 schemes differentiate successive equilibria
#: (the consistent scheme's large steps need about 1e-10, the paper's 1e-3 steps 1e-8).
TOLERANCE = 1e-10
DAMPINGS = ("adaptive", "local", "viscous")


def hilbert_order(positions, bits=16):
    """Permutation that orders points along a Hilbert curve (Hilbert 1891) through a grid of
    2^bits cells per side spanning their bounding square; equal cells keep their order."""
    pos = np.asarray(positions, float)
    if len(pos) == 0:
        return np.zeros(0, np.int64)
    lo = pos.min(axis=0)
    span = max(float((pos.max(axis=0) - lo).max()), 1e-300)
    top = (1 << bits) - 1
    x, y = (np.minimum((top * (pos - lo) / span).astype(np.int64), top)).T
    index = np.zeros(len(pos), np.int64)
    for level in range(bits - 1, -1, -1):
        s = 1 << level
        rx = (x & s) > 0
        ry = (y & s) > 0
        index += s * s * ((3 * rx) ^ ry)
        # Into the quadrant's own frame: reflect (rx, ry = 1, 0), then swap x, y (ry = 0).
        flip = rx & ~ry
        x = np.where(flip, x ^ top, x)
        y = np.where(flip, y ^ top, y)
        x, y = np.where(ry, x, y), np.where(ry, y, x)
    return np.argsort(index, kind="stable")


class RigidModes:
    """The three rigid-body motions Z of a packing (x, y translations, rotation about the
    centroid; zero on the fixed dofs) and K Z, which is non-zero only at contacts that a rigid
    motion strains: those of fixed dofs (and any whose arms do not span the centre distance).
    ``update`` refreshes K Z and (Z^T K Z)^+ for the contacts' current damage."""

    def __init__(self, packing, kn, ks, free):
        pk = packing
        n = pk.n_particles
        self.centred = np.ascontiguousarray(pk.positions - pk.positions.mean(axis=0))
        z = np.zeros((n, 3, 3))  # (particle, dof, mode) in scaled dofs (phi = r theta)
        z[:, 0, 0] = 1.0
        z[:, 1, 1] = 1.0
        z[:, 0, 2] = -self.centred[:, 1]
        z[:, 1, 2] = self.centred[:, 0]
        z[:, 2, 2] = pk.radii
        z *= free[:, :, None]
        self._free = free
        self._z = z.reshape(3 * n, 3)
        self._radii = pk.radii
        self._kn, self._ks = kn, ks
        ids = np.arange(pk.n_contacts)
        self._dofs, self._bn, self._bs = contact_b_vectors(pk.contacts, pk.normals, pk.arms,
                                                           pk.radii, ids)
        dn, ds = self._strain(ids)
        scale = max(np.abs(dn).max(initial=0.0), np.abs(ds).max(initial=0.0), 1e-300)
        strained = np.maximum(np.abs(dn).max(axis=1), np.abs(ds).max(axis=1)) > 1e-9 * scale
        self._ids = ids[strained]
        self.particles = np.unique(pk.contacts[self._ids]).astype(np.uint32)
        self.KZ = np.zeros((len(self.particles), 3, 3))
        self.Ei = np.zeros((3, 3))

    def _strain(self, ids):
        ze = self._z[self._dofs[ids]]  # (contacts, 6, modes)
        return (np.einsum("cj,cjm->cm", self._bn[ids], ze),
                np.einsum("cj,cjm->cm", self._bs[ids], ze))

    def update(self, damage):
        ids = self._ids
        dn, ds = self._strain(ids)
        s = 1.0 - damage[ids]
        fn = (s * self._kn[ids])[:, None] * dn
        fs = (s * self._ks[ids])[:, None] * ds
        kz = np.zeros_like(self._z)
        np.add.at(kz, self._dofs[ids], self._bn[ids][:, :, None] * fn[:, None, :]
                  + self._bs[ids][:, :, None] * fs[:, None, :])
        e = self._z.T @ kz
        w, v = np.linalg.eigh(0.5 * (e + e.T))
        keep = w > 1e-12 * max(w.max(initial=0.0), 1e-300)
        self.Ei = np.ascontiguousarray((v[:, keep] / w[keep]) @ v[:, keep].T)
        n = len(self._radii)
        kz = kz.reshape(n, 3, 3) * self._free[:, :, None]
        kz[:, 2, :] *= self._radii[:, None]  # force on phi -> moment (physical dofs)
        self.KZ = np.ascontiguousarray(kz[self.particles.astype(np.int64)])


def _masses(packing, k, damping, alpha, safety, density, thickness, density_scaling):
    """(n, 3) masses and dt (Gershgorin bound of the intact stiffness ``k``, scaled dofs)."""
    n = packing.n_particles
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
        return (beta * np.maximum(k_diag, 1e-300)).reshape(n, 3), 1.0
    m = density * np.pi * packing.radii**2 * thickness
    mass = np.column_stack([m, m, 0.5 * m * packing.radii**2])
    inv_sqrt = 1.0 / np.sqrt(mass.ravel())
    omega2 = (inv_sqrt * (k_abs @ inv_sqrt)).max()
    return mass, safety * 2.0 / np.sqrt(boost * omega2)


class ExplicitSolver:
    """Dynamic relaxation (numba), warm-started between fatigue steps."""

    name = "explicit"

    def __init__(self, packing, kn, ks, load, constraints, measure, damage, thickness,
                 density=2500.0, density_scaling=True, damping="adaptive", alpha=0.7,
                 tolerance=TOLERANCE, ratio="mean", max_sweeps=10_000_000, safety=0.8, threads=1,
                 check_every=10, min_block_contacts=2048):
        if damping not in DAMPINGS:
            raise ValueError(f"damping must be one of {DAMPINGS}, not {damping!r}")
        self._packing = packing
        self._kn = np.ascontiguousarray(kn, float)
        self._ks = np.ascontiguousarray(ks, float)
        self._load = np.ascontiguousarray(load, float)
        self._measure = np.asarray(measure, float)
        self._d = np.array(damage, float)
        n = packing.n_particles
        self._free = np.ones((n, 3), np.bool_)
        self._free[constraints[:, 0], constraints[:, 1]] = False
        rows, cols, vals = stiffness_triplets(packing.contacts, packing.normals, packing.arms,
                                              packing.radii, self._kn, self._ks,
                                              np.zeros(packing.n_contacts))
        k = sp.coo_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n)).tocsr()
        mass, self.dt = _masses(packing, k, damping, alpha, safety, density, thickness,
                                density_scaling)
        self._inv_mass = np.where(self._free, 1.0 / mass, 0.0)  # fixed dofs never move
        self._damping = damping
        if damping == "viscous":
            pm = 0.5 * (mass[packing.contacts[:, 0], 0] + mass[packing.contacts[:, 1], 0])
            self._cn = DAMPING_RATIO * np.sqrt(self._kn * pm)
            self._cs = DAMPING_RATIO * np.sqrt(self._ks * pm)
        else:
            self._cn = np.zeros(packing.n_contacts)
            self._cs = np.zeros(packing.n_contacts)
        self._alpha = float(alpha) if damping == "local" else 0.0
        self.tolerance, self._use_max = float(tolerance), ratio == "max"
        self._max_sweeps, self._check = int(max_sweeps), int(check_every)
        # Particles along a Hilbert curve: state row j is particle perm[j].
        self._perm = perm = hilbert_order(packing.positions)
        self._rank = np.argsort(perm)
        contacts = self._rank[packing.contacts]
        # One block per thread, each of at least ``min_block_contacts`` contacts: a shorter
        # sweep (about 10 us at 2,000 contacts) does not pay for its parallel region.
        self._layout = lay = relaxation.Layout(contacts, packing.normals, packing.arms, n,
                                               int(threads), min_block_contacts)
        self._threads = len(lay.bounds) - 1
        if self._threads > 1:
            relaxation.set_threads(self._threads)
        self._kernel = getattr(relaxation, "relax_" + damping
                               + ("_parallel" if self._threads > 1 else ""))
        R = relaxation
        self._table = table = np.zeros((packing.n_contacts, R.N_COEF))
        table[:, [R.NX, R.NY]] = lay.normals
        table[:, [R.LP, R.LQ]] = lay.arms
        self._dashpots = np.column_stack([self._cn[lay.order], self._cs[lay.order]])
        self._state = state = np.zeros((n, R.N_STATE))
        state[:, [R.HX, R.HY, R.HT]] = self.dt * self._inv_mass[perm]
        load = self._load[perm]
        self._loaded = np.flatnonzero(np.any(load != 0.0, axis=1)).astype(np.uint32)
        self._load_rows = np.ascontiguousarray(load[self._loaded])
        self._inv_r = 1.0 / np.asarray(packing.radii, float)[perm]
        self._dyn = np.zeros(R.N_DYN)
        self._dyn[[R.LAM, R.BOUND]] = (2 * safety) ** 2  # lambda from the first sweeps on
        if damping == "adaptive":
            self._rigid = RigidModes(_permuted(packing, perm, contacts), self._kn, self._ks,
                                     self._free[perm])
        self._dirty = True
        self.sweeps_total = 0
        self._taken = 0
        self.solves = 0
        self.last_sweeps = 0
        self.last_ratio = np.nan
        self.last_seconds = np.nan  #: wall time of the last kernel call

    @property
    def _u(self):
        return self._state[self._rank, :3]

    @classmethod
    def for_specimen(cls, specimen, **options):
        return cls(specimen.packing, specimen.kn, specimen.ks, specimen.load,
                   specimen.constraints, specimen.measure, specimen.damage0,
                   specimen.thickness, **options)

    def _sweeps(self, tol, sweeps):
        lay, st = self._layout, self._state
        args = (lay.gs, lay.xs, lay.cp, lay.cq, self._table, self._dashpots, st, self._loaded,
                self._load_rows, self._inv_r, lay.bounds, lay.cross, self.dt)
        if self._damping == "adaptive":
            rg = self._rigid
            return self._kernel(*args, tol, self._use_max, sweeps, self._check, rg.centred,
                                rg.particles, rg.KZ, rg.Ei, self._dyn)
        return self._kernel(*args, self._alpha, tol, self._use_max, sweeps, self._check)

    def _equilibrate(self):
        if not self._dirty:
            return
        lay, R = self._layout, relaxation
        stiff = 1.0 - self._d[lay.order]
        self._table[:, R.KN] = stiff * self._kn[lay.order]
        self._table[:, R.KS] = stiff * self._ks[lay.order]
        if self._damping == "adaptive":
            self._rigid.update(self._d)
            self._dyn[[R.HAVE, R.C0, R.C1, R.C2]] = 0.0
        st = self._state
        st[:, [R.VX, R.VY, R.VT]] = 0.0  # from rest at the current displacements
        st[:, [R.FX, R.FY, R.FM]] = 0.0
        start = time.perf_counter()
        sweeps, ratio = self._sweeps(self.tolerance, self._max_sweeps)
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
        self._dyn[relaxation.LAM] = self._dyn[relaxation.BOUND]
        self._dirty = True

    def checkpoint(self):
        """What the solver carries between steps, as arrays (docs/results.md, /state): the
        damage, the particles' state (the warm start), the adaptive damping's scalars and
        the sweep counters."""
        return dict(damage=self._d.copy(), particles=self._state.copy(), dyn=self._dyn.copy(),
                    counters=np.array([self.sweeps_total, self._taken, self.solves,
                                       self.last_sweeps, int(self._dirty)], np.int64),
                    last_ratio=np.array([self.last_ratio]))

    def restore(self, state):
        """Back to a ``checkpoint`` of a solver built for the same specimen and settings."""
        particles = np.asarray(state["particles"], float)
        if particles.shape != self._state.shape:
            raise ValueError("checkpoint of another lattice")
        self._d = np.array(state["damage"], float)
        self._state[...] = particles
        self._dyn[...] = state["dyn"]
        (self.sweeps_total, self._taken, self.solves, self.last_sweeps,
         dirty) = (int(v) for v in state["counters"])
        self._dirty = bool(dirty)
        self.last_ratio = float(state["last_ratio"][0])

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


def _permuted(packing, perm, contacts):
    """The packing with particle j = packing's perm[j] (contacts already renumbered)."""
    return dataclasses.replace(packing, positions=packing.positions[perm],
                               radii=packing.radii[perm], contacts=contacts)
