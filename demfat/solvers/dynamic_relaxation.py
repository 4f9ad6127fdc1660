"""The lattice as the dynamic-relaxation kernels (``demfat.relaxation``) step it: the masses
and time step, the dashpots, the particles renumbered along a Hilbert curve, the contacts'
coefficient table, the particles' state (the warm start of the next solve) and, for adaptive
damping, the rigid-body modes. The formulas are those of ``demfat.solvers.explicit``.
"""

import dataclasses

import numpy as np
import scipy.sparse as sp

from demfat import relaxation
from demfat.contact import DAMPING_RATIO, contact_b_vectors, stiffness_triplets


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


class DynamicRelaxation:
    """Leapfrog time stepping of a packing towards equilibrium under ``load`` (N, N m per
    particle), the dofs not ``free`` held; solves start from the current state."""

    def __init__(self, packing, kn, ks, load, free, thickness, density, density_scaling,
                 damping, alpha, safety, threads, check_every, min_block_contacts):
        self._kn, self._ks = kn, ks
        n = packing.n_particles
        rows, cols, vals = stiffness_triplets(packing.contacts, packing.normals, packing.arms,
                                              packing.radii, kn, ks, np.zeros(packing.n_contacts))
        k = sp.coo_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n)).tocsr()
        mass, self.dt = _masses(packing, k, damping, alpha, safety, density, thickness,
                                density_scaling)
        self.inv_mass = np.where(free, 1.0 / mass, 0.0)  # fixed dofs never move
        self.damping = damping
        if damping == "viscous":
            pm = 0.5 * (mass[packing.contacts[:, 0], 0] + mass[packing.contacts[:, 1], 0])
            self.cn = DAMPING_RATIO * np.sqrt(kn * pm)
            self.cs = DAMPING_RATIO * np.sqrt(ks * pm)
        else:
            self.cn = np.zeros(packing.n_contacts)
            self.cs = np.zeros(packing.n_contacts)
        self.alpha = float(alpha) if damping == "local" else 0.0
        self._check = int(check_every)
        # Particles along a Hilbert curve: state row j is particle perm[j].
        self.perm = perm = hilbert_order(packing.positions)
        self._rank = np.argsort(perm)
        contacts = self._rank[packing.contacts]
        # One block per thread, each of at least ``min_block_contacts`` contacts: a shorter
        # sweep (about 10 us at 2,000 contacts) does not pay for its parallel region.
        self.layout = lay = relaxation.Layout(contacts, packing.normals, packing.arms, n,
                                              int(threads), min_block_contacts)
        self.threads = len(lay.bounds) - 1
        if self.threads > 1:
            relaxation.set_threads(self.threads)
        self._kernel = getattr(relaxation, "relax_" + damping
                               + ("_parallel" if self.threads > 1 else ""))
        R = relaxation
        self._table = table = np.zeros((packing.n_contacts, R.N_COEF))
        table[:, [R.NX, R.NY]] = lay.normals
        table[:, [R.LP, R.LQ]] = lay.arms
        self._dashpots = np.column_stack([self.cn[lay.order], self.cs[lay.order]])
        self.state = state = np.zeros((n, R.N_STATE))  #: the particles' rows, Hilbert order
        state[:, [R.HX, R.HY, R.HT]] = self.dt * self.inv_mass[perm]
        load = load[perm]
        self._loaded = np.flatnonzero(np.any(load != 0.0, axis=1)).astype(np.uint32)
        self._load_rows = np.ascontiguousarray(load[self._loaded])
        self._inv_r = 1.0 / np.asarray(packing.radii, float)[perm]
        self.dyn = np.zeros(R.N_DYN)  #: the adaptive damping's scalars
        self.dyn[[R.LAM, R.BOUND]] = (2 * safety) ** 2  # lambda from the first sweeps on
        if damping == "adaptive":
            self.rigid = RigidModes(_permuted(packing, perm, contacts), kn, ks, free[perm])

    @property
    def u(self):
        """(n, 3) u_x, u_y (m), theta (rad) in the packing's order."""
        return self.state[self._rank, :3]

    def from_rest(self, damage):
        """The contacts' stiffnesses (1 - D) k of ``damage`` and the particles at rest at
        their current displacements, for the next ``sweeps``."""
        lay, R = self.layout, relaxation
        stiff = 1.0 - damage[lay.order]
        self._table[:, R.KN] = stiff * self._kn[lay.order]
        self._table[:, R.KS] = stiff * self._ks[lay.order]
        if self.damping == "adaptive":
            self.rigid.update(damage)
            self.dyn[[R.HAVE, R.C0, R.C1, R.C2]] = 0.0
        st = self.state
        st[:, [R.VX, R.VY, R.VT]] = 0.0
        st[:, [R.FX, R.FY, R.FM]] = 0.0

    def sweeps(self, tol, use_max, sweeps):
        """Sweep until the unbalanced-force ratio (max if ``use_max``, else mean) is below
        ``tol`` or ``sweeps`` are done: (sweeps done, last ratio)."""
        lay, st = self.layout, self.state
        args = (lay.gs, lay.xs, lay.cp, lay.cq, self._table, self._dashpots, st, self._loaded,
                self._load_rows, self._inv_r, lay.bounds, lay.cross, self.dt)
        if self.damping == "adaptive":
            rg = self.rigid
            return self._kernel(*args, tol, use_max, sweeps, self._check, rg.centred,
                                rg.particles, rg.KZ, rg.Ei, self.dyn)
        return self._kernel(*args, self.alpha, tol, use_max, sweeps, self._check)

    def reset(self):
        """Back to rest at zero displacement, the adaptive damping's estimate at its bound."""
        self.state[:, :3] = 0.0
        self.dyn[relaxation.LAM] = self.dyn[relaxation.BOUND]


def _permuted(packing, perm, contacts):
    """The packing with particle j = packing's perm[j] (contacts already renumbered)."""
    return dataclasses.replace(packing, positions=packing.positions[perm],
                               radii=packing.radii[perm], contacts=contacts)
