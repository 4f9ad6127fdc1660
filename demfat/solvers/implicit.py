"""Exact quasi-static equilibrium: one sparse factorisation, then low-rank updates.

K(D) = sum_c (1 - D_c)(k_n bn bn^T + k_s bs bs^T) is factorised once, at the damage D0 given at
construction (the initial crack). A change of damage on a set S of contacts is the rank-2|S|
update K = K0 - U diag(w) U^T with w = (D - D0)(k_n, k_s) per contact, solved by the Woodbury
identity through a small capacitance matrix. Two levels keep each fatigue step cheap:

* the *base* holds every contact whose damage differed from D0 at the last ``commit``
  (broken contacts): K_b^-1 v = y + Z0 diag(w) (I - G0 diag(w))^-1 U^T y, y = K0^-1 v;
* the *active* contacts (damage changed since the commit, the crack tips) form a second update
  on K_b whose capacitance system has 2 rows per active contact.

Degrees of freedom are (u_x, u_y, phi = r theta) per particle, constrained ones removed.
"""

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from demfat.contact import contact_b_vectors, contact_displacements, stiffness_triplets
from demfat.errors import SingularStiffness
from demfat.linalg import active_update

#: Reciprocal condition number below which a capacitance matrix is taken as singular.
RCOND_MIN = 1e-12
#: det(K)/det(K_b) below which an active update is taken as singular.
DET_MIN = 1e-12


class ImplicitSolver:
    """Direct sparse LU (SuperLU) with two-level Woodbury updates for damage changes."""

    name = "implicit"

    def __init__(self, packing, kn, ks, load, constraints, measure, damage):
        self._packing = packing
        self._kn = np.asarray(kn, float)
        self._ks = np.asarray(ks, float)
        n_p = packing.n_particles
        radii = packing.radii
        # scale = d(physical dof)/d(solver dof): 1 for u_x, u_y and 1/r for theta = phi / r;
        # generalised forces are physical ones times scale (M -> M / r).
        scale = np.column_stack([np.ones(n_p), np.ones(n_p), 1.0 / radii]).ravel()
        fixed = np.zeros(3 * n_p, bool)
        fixed[3 * constraints[:, 0] + constraints[:, 1]] = True
        self._free = np.flatnonzero(~fixed)
        self._scale = scale
        n = len(self._free)
        self._n = n
        self._reduced = np.full(3 * n_p + 1, n, np.int64)  # full dof -> reduced (n = fixed)
        self._reduced[self._free] = np.arange(n)
        self._load = np.asarray(load, float).ravel() * scale  # moments M -> M / r
        self._f = self._load[self._free]
        self._g = (np.asarray(measure, float).ravel() * scale)[self._free]

        self._d0 = np.array(damage, float)
        self._d = self._d0.copy()
        rows, cols, vals = stiffness_triplets(packing.contacts, packing.normals, packing.arms,
                                              radii, self._kn, self._ks, self._d0)
        k_full = sp.coo_matrix((vals, (rows, cols)), shape=(3 * n_p, 3 * n_p)).tocsc()
        k0 = k_full[self._free][:, self._free].tocsc()
        try:
            self._lu0 = spla.splu(k0, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                  options=dict(SymmetricMode=True))
        except RuntimeError as exc:
            raise SingularStiffness(f"stiffness matrix is singular at the initial damage ({exc})")
        x0 = self._lu0.solve(self._f)
        residual = np.linalg.norm(k0 @ x0 - self._f) / max(np.linalg.norm(self._f), 1e-300)
        if not np.all(np.isfinite(x0)) or residual > 1e-6:
            raise SingularStiffness("stiffness matrix is singular at the initial damage "
                                    f"(relative residual {residual:.1e})")
        self._x0 = x0
        # Base level: K0^-1 U columns of every contact that ever entered the base, in order.
        self._base_ids: list[int] = []
        self._base_pos: dict[int, int] = {}
        self._z0_store = np.empty((n, 0))
        self._z0 = self._z0_store
        self._z0_active: dict[int, np.ndarray] = {}  # K0^-1 U of active contacts
        self._base_w = np.empty(0)
        self._base_lu = None
        self._xb = x0
        self._d_base = self._d0.copy()
        self._active: dict[int, None] = {}
        self._cache_key = None
        self._solved = None
        self._gxb = float(self._g @ x0)

    @classmethod
    def for_specimen(cls, specimen):
        return cls(specimen.packing, specimen.kn, specimen.ks, specimen.load,
                   specimen.constraints, specimen.measure, specimen.damage0)

    # -- contact kinematics in reduced dofs -------------------------------------------------
    def _rows(self, ids):
        """Reduced dofs and coefficients of contacts ``ids``; constrained dofs point at row 0
        with a zero coefficient, so gathers need no padding."""
        p = self._packing
        dofs, bn, bs = contact_b_vectors(p.contacts, p.normals, p.arms, p.radii,
                                         np.asarray(ids, np.int64))
        dofs = self._reduced[dofs]
        fixed = dofs == self._n
        dofs[fixed] = 0
        bn[fixed] = 0.0
        bs[fixed] = 0.0
        return dofs, bn, bs

    def _project(self, ids, y):
        """U^T y for contacts ``ids``: rows (delta_n, delta_s) interleaved, (2k,) or (2k, m)."""
        dofs, bn, bs = self._rows(ids)
        gathered = y[dofs]  # (k, 6) or (k, 6, m)
        if y.ndim == 1:
            dn, ds = (bn * gathered).sum(1), (bs * gathered).sum(1)
        else:
            dn = np.einsum("kj,kjm->km", bn, gathered)
            ds = np.einsum("kj,kjm->km", bs, gathered)
        out = np.empty((2 * len(ids),) + y.shape[1:])
        out[0::2], out[1::2] = dn, ds
        return out

    def _columns(self, ids):
        """Dense U (n x 2k) for contacts ``ids``."""
        dofs, bn, bs = self._rows(ids)
        u = np.zeros((self._n, 2 * len(ids)))
        for k in range(len(ids)):
            np.add.at(u[:, 2 * k], dofs[k], bn[k])
            np.add.at(u[:, 2 * k + 1], dofs[k], bs[k])
        return u

    def _weights(self, ids, reference):
        ids = np.asarray(ids, np.int64)
        dd = self._d[ids] - reference[ids]
        w = np.empty(2 * len(ids))
        w[0::2], w[1::2] = dd * self._kn[ids], dd * self._ks[ids]
        return w

    def _solve_base(self, v, y=None):
        """K_b^-1 v (v of shape (n,) or (n, m)); ``y`` = K0^-1 v when already known."""
        if y is None:
            y = self._lu0.solve(v)
        if self._base_lu is not None:
            s = sla.lu_solve(self._base_lu, self._project(self._base_ids, y))
            w = self._base_w if y.ndim == 1 else self._base_w[:, None]
            y = y + self._z0 @ (w * s)
        return y

    # -- Solver interface -------------------------------------------------------------------
    def damage(self):
        return self._d.copy()

    def set_damage(self, contacts, damage):
        contacts = np.atleast_1d(np.asarray(contacts, np.int64))
        self._d[contacts] = damage
        self._solved = None
        for c in contacts.tolist():
            if self._d[c] != self._d_base[c]:
                if c not in self._active:
                    self._active[c] = None
                    self._cache_key = None
            elif c in self._active:
                del self._active[c]
                self._cache_key = None

    def commit(self):
        """Move every damage change into the base (refresh K_b^-1 f); check for singularity."""
        changed = np.flatnonzero(self._d != self._d0)
        new = [c for c in changed.tolist() if c not in self._base_pos]
        unknown = [c for c in new if c not in self._z0_active]
        if unknown:
            z = self._lu0.solve(self._columns(unknown))
            for k, c in enumerate(unknown):
                self._z0_active[c] = z[:, 2 * k:2 * k + 2]
        for c in new:
            m = len(self._base_ids)
            if 2 * m + 2 > self._z0_store.shape[1]:  # grow the column store geometrically
                grown = np.empty((self._n, max(16, 2 * self._z0_store.shape[1])))
                grown[:, :2 * m] = self._z0_store[:, :2 * m]
                self._z0_store = grown
            self._z0_store[:, 2 * m:2 * m + 2] = self._z0_active[c]
            self._base_pos[c] = m
            self._base_ids.append(c)
        self._z0 = self._z0_store[:, :2 * len(self._base_ids)]
        self._z0_active = {}
        self._d_base = self._d.copy()
        self._active = {}
        self._cache_key = None
        self._solved = None
        if not self._base_ids:
            self._base_lu, self._xb = None, self._x0
            self._gxb = float(self._g @ self._xb)
            return
        self._base_w = self._weights(self._base_ids, self._d0)
        g0 = self._project(self._base_ids, self._z0)
        cap = np.eye(len(g0)) - g0 * self._base_w[None, :]
        lu = sla.lu_factor(cap, check_finite=False)
        anorm = np.abs(cap).sum(0).max()
        rcond, _ = sla.lapack.dgecon(lu[0], anorm, norm="1")
        if not rcond > RCOND_MIN:
            raise SingularStiffness("stiffness matrix became singular: part of the specimen is "
                                    f"free to move (capacitance rcond {rcond:.1e})")
        self._base_lu = lu
        self._xb = self._solve_base(self._f, y=self._x0)
        self._gxb = float(self._g @ self._xb)

    def _active_state(self):
        """(ids, w, z) of the active update at the current damage, solved once per change."""
        if self._solved is None:
            self._solved = self._solve_active()
        return self._solved

    def _solve_active(self):
        if self._cache_key is None:
            ids = np.fromiter(self._active, np.int64, len(self._active))
            if len(ids):
                missing = [c for c in self._active if c not in self._z0_active]
                if missing:
                    y = self._lu0.solve(self._columns(missing))
                    for k, c in enumerate(missing):
                        self._z0_active[c] = y[:, 2 * k:2 * k + 2]
                y = np.hstack([self._z0_active[c] for c in self._active])
                z = self._solve_base(None, y=y)
                self._za, self._ga = z, self._project(ids, z)
                self._ya, self._gza = self._project(ids, self._xb), self._g @ z
            self._ids = ids
            self._cache_key = True
        ids = self._ids
        if not len(ids):
            return ids, None, None
        w, z, det = active_update(self._ga, self._ya, ids, self._d, self._d_base, self._kn,
                                  self._ks)
        if not det > DET_MIN:
            raise SingularStiffness("stiffness matrix became singular: part of the specimen is "
                                    f"free to move (update determinant {det:.1e})")
        return ids, w, z

    def contact_displacements(self, contacts):
        if not (isinstance(contacts, np.ndarray) and contacts.dtype == np.int64):
            contacts = np.atleast_1d(np.asarray(contacts, np.int64))
        ids, w, z = self._active_state()
        if len(ids) == len(contacts) and (ids == contacts).all():
            return z[0::2], z[1::2]  # the fatigue loop's query: exactly the active tips
        u = self.displacement()
        p = self._packing
        return contact_displacements(u, p.contacts, p.normals, p.arms, contacts)

    def delta_bar(self):
        ids, w, z = self._active_state()
        value = self._gxb
        if len(ids):
            value += self._gza @ (w * z)
        return float(value)

    def _reduced_solution(self):
        ids, w, z = self._active_state()
        return self._xb if not len(ids) else self._xb + self._za @ (w * z)

    def displacement(self):
        x = np.zeros(3 * self._packing.n_particles)
        x[self._free] = self._reduced_solution()
        return (x * self._scale).reshape(-1, 3)  # theta = phi / r

    def reactions(self):
        """Support reactions K u - f at the constrained dofs (N, N, N m); zero when the
        constraints only remove rigid-body modes of a self-equilibrated load."""
        p = self._packing
        rows, cols, vals = stiffness_triplets(p.contacts, p.normals, p.arms, p.radii,
                                              self._kn, self._ks, self._d)
        n3 = 3 * p.n_particles
        k = sp.coo_matrix((vals, (rows, cols)), shape=(n3, n3)).tocsr()
        x = np.zeros(n3)
        x[self._free] = self._reduced_solution()
        r = (k @ x - self._load) / self._scale
        fixed = np.setdiff1d(np.arange(n3), self._free)
        return r[fixed]
