"""Exact quasi-static equilibrium: one sparse factorisation, then low-rank updates.

K(D) = sum_c (1 - D_c)(k_n bn bn^T + k_s bs bs^T) is factorised once, K0 = P^T L D L^T P
(CHOLMOD, or SuperLU where cvxopt is missing: ``demfat.solvers.factor``), at the damage D0
given at construction (the initial crack).
A change of damage on a set S of contacts is the rank-2|S| update K = K0 - U diag(w) U^T with
w = (D - D0)(k_n, k_s) per contact, solved by the Woodbury identity through a small capacitance
matrix. Two levels keep each fatigue step cheap:

* the *base* holds every contact whose damage differed from D0 at the last ``commit`` (broken
  contacts): K_b^-1 = K0^-1 + Z0 W C^-1 Z0^T, Z0 = K0^-1 U_b, C = I - U_b^T Z0 W;
* the *active* contacts (damage changed since the commit, the crack tips) form a second update
  on K_b whose capacitance system has 2 rows per active contact.

No column of Z0 is stored. Every entry the updates need is a bilinear form
u^T K0^-1 v = (U^-T Pc^T u) . (L^-1 Pr v) of two contact vectors, and a contact vector is local,
so both factors are sparse triangular solves that visit only the few thousand nodes reachable
from the contact (Gilbert-Peierls). The equilibrium of the base is kept as
x_b = x0 + K0^-1 U_b r_b, never formed in full: the displacements of other contacts (the
next-tip search) come from a back-substitution restricted to the nodes they depend on, and a
full backward solve is done only when the whole field is asked for (output). A step costs one
2|S| x 2|S| capacitance solve and a tip move a few sparse solves, both independent of n to
first order.

Degrees of freedom are (u_x, u_y, phi = r theta) per particle, constrained ones removed.
"""


import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from demfat._jit import start_up
from demfat.bond_graph import bond_graph
from demfat.contact import contact_b_vectors, stiffness_triplets
from demfat.errors import OutOfMemory, SingularStiffness
from demfat.interrupt import Background
from demfat.linalg import DET_MIN, active_update, sparse_dots
from demfat.solvers.factor import SparseFactor, nested_dissection

#: Reciprocal condition number below which a capacitance matrix is taken as singular.
RCOND_MIN = 1e-12
#: Relative residual of the first solve above which K0 is taken as singular.
RESIDUAL_MAX = 1e-6


#: Contacts assembled at a time: the triplets (36 per contact, 24 bytes each) of one chunk
#: stay small against the assembled matrix.
ASSEMBLY_CHUNK = 65_536


def _reduced_stiffness(packing, kn, ks, damage, reduced, n):
    """K(damage) on the free dofs (CSC, n x n; ``reduced`` maps a full dof to its free one,
    n for a constrained one), summed chunk by chunk of contacts so that the triplets never
    exist for all contacts at once."""
    k = sp.csc_matrix((n, n))
    for start in range(0, packing.n_contacts, ASSEMBLY_CHUNK):
        part = slice(start, start + ASSEMBLY_CHUNK)
        rows, cols, vals = stiffness_triplets(packing.contacts[part], packing.normals[part],
                                              packing.arms[part], packing.radii, kn[part],
                                              ks[part], damage[part])
        rows, cols = reduced[rows], reduced[cols]
        keep = (rows < n) & (cols < n)  # constrained dofs map to n
        k = k + sp.csc_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n, n))
    return k


class _SparseColumns:
    """A growing list of sparse vectors, packed for ``sparse_dots`` in buffers that double
    when full (appending costs the new entries, not a copy of all earlier ones)."""

    def __init__(self):
        self._offsets = np.zeros(1, np.int64)
        self._indices = np.empty(0, np.int32)
        self._values = np.empty(0)
        self._count = 0  # vectors
        self._size = 0  # entries

    def extend(self, vectors):
        if not vectors:
            return
        need = self._size + sum(len(v[0]) for v in vectors)
        if need > len(self._values):
            room = max(need, 2 * len(self._values))
            self._indices = np.resize(self._indices, room)
            self._values = np.resize(self._values, room)
        if self._count + len(vectors) + 1 > len(self._offsets):
            self._offsets = np.resize(self._offsets, 2 * (self._count + len(vectors)) + 1)
        for idx, val in vectors:
            end = self._size + len(idx)
            self._indices[self._size:end] = idx
            self._values[self._size:end] = val
            self._size = end
            self._count += 1
            self._offsets[self._count] = end

    def dots(self, dense):
        return sparse_dots(self._offsets[:self._count + 1], self._indices, self._values, dense)


class ImplicitSolver:
    """Direct sparse Cholesky with two-level Woodbury updates for damage changes."""

    name = "implicit"
    tolerance = None  #: exact equilibrium

    def __init__(self, packing, kn, ks, load, constraints, measure, damage):
        self._packing = packing
        self._kn = np.asarray(kn, float)
        self._ks = np.asarray(ks, float)
        n_p = packing.n_particles
        # scale = d(physical dof)/d(solver dof): 1 for u_x, u_y and 1/r for theta = phi / r;
        # generalised forces are physical ones times scale (M -> M / r).
        self._scale = np.column_stack([np.ones(n_p), np.ones(n_p), 1.0 / packing.radii]).ravel()
        self._load = np.asarray(load, float).ravel() * self._scale  # moments M -> M / r
        self._measure = np.asarray(measure, float).ravel() * self._scale
        self._held = np.unique(3 * constraints[:, 0] + constraints[:, 1])  # the specimen's
        self._graph = bond_graph(packing.contacts, n_p)
        damage = np.array(damage, float)
        broken = np.flatnonzero(damage >= 1.0)
        self._pins = self._free_bodies(damage, self._held, broken, everywhere=True)
        self._factorise(damage)

    @property
    def pinned(self) -> np.ndarray:
        """(k, 2) (particle, dof) pairs the solver fixed to remove free bodies."""
        return np.column_stack([self._pins // 3, self._pins % 3])

    def _free_bodies(self, damage, held, broken, everywhere):
        """Dofs to fix, beyond ``held``, for the free bodies the ``broken`` contacts leave
        (demfat.mechanisms; ``everywhere``: detached bodies searched in the whole packing, else
        only those the ``broken`` contacts, newly broken, cut off); while pins are held, every
        broken bond is one they may rest on (``_pin_bonds``)."""
        from demfat.mechanisms import free_body_dofs

        if not len(broken):
            return np.zeros(0, np.int64)
        return free_body_dofs(self._packing, self._graph, self._kn, self._ks, damage, held,
                              broken, self._load, everywhere)

    def _check_free_bodies(self, contacts, before):
        """After ``set_damage``: new free bodies where ``contacts`` reached D = 1, or pins that
        no longer hold where a bond they may rest on healed; refactorise if the pins change."""
        d = self._d
        if (self._pin_bonds[contacts] & (d[contacts] < 1.0)).any():  # search anew
            pins = self._free_bodies(d, self._held, np.flatnonzero(d >= 1.0), everywhere=True)
        else:
            new = contacts[(d[contacts] >= 1.0) & (before < 1.0)]
            if not len(new):
                return
            pins = np.union1d(self._pins, self._free_bodies(
                d, np.union1d(self._held, self._pins), new, everywhere=False))
        if not np.array_equal(pins, self._pins):
            self._pins = pins
            self._factorise(d.copy())

    def _factorise(self, damage):
        """Factorise K(damage) with the specimen's constraints and the free-body pins; the
        base of the updates starts empty at that damage."""
        packing = self._packing
        n_p = packing.n_particles
        self._pin_bonds = (damage >= 1.0) if len(self._pins) else np.zeros(len(damage), bool)
        fixed = np.zeros(3 * n_p, bool)
        fixed[self._held] = True
        fixed[self._pins] = True
        self._free = np.flatnonzero(~fixed)
        n = len(self._free)
        self._n = n
        self._reduced = np.full(3 * n_p + 1, n, np.int64)  # full dof -> reduced (n = fixed)
        self._reduced[self._free] = np.arange(n)
        self._f = self._load[self._free]
        self._g = self._measure[self._free]

        self._d0 = np.array(damage, float)
        self._d = self._d0.copy()
        k0 = _reduced_stiffness(packing, self._kn, self._ks, self._d0, self._reduced, n)
        order = nested_dissection(n_p, packing.contacts)
        if order is not None:  # particles to reduced dofs, constrained ones dropped
            order = self._reduced[3 * order[:, None] + np.arange(3)].ravel()
            order = order[order < n]
        # SuperLU releases the GIL: it factorises on a second core while this thread does
        # numba's one-time start-up, which the kernels used next would otherwise pay.
        # A daemon thread (demfat.interrupt): an abandoned factorisation never holds up exit.
        factor = Background(SparseFactor, k0, order, name="demfat-factorisation")
        start_up()
        try:
            self._k0 = factor.result()
        except RuntimeError as exc:
            raise SingularStiffness("stiffness matrix is singular at the initial damage "
                                    f"({exc})")
        except MemoryError:
            raise OutOfMemory(f"the sparse factorisation of the stiffness ({n:,} degrees "
                              "of freedom) does not fit in this machine's memory; use a "
                              "larger [packing] diameter") from None
        fg = self._k0.solve(np.column_stack([self._f, self._g]))
        x0, self._yg = np.ascontiguousarray(fg[:, 0]), np.ascontiguousarray(fg[:, 1])
        residual = np.linalg.norm(k0 @ x0 - self._f) / max(np.linalg.norm(self._f), 1e-300)
        if not np.all(np.isfinite(fg)) or residual > RESIDUAL_MAX:
            raise SingularStiffness("stiffness matrix is singular at the initial damage "
                                    f"(relative residual {residual:.1e})")
        del k0
        self._split: dict[int, tuple] = {}  # contact -> (Vn, Vs, Wn, Ws) sparse factors
        # Base level: contacts in the order they entered, G0 = U_b^T K0^-1 U_b, hb = U_b^T yg.
        self._base_ids: list[int] = []
        self._base_pos: dict[int, int] = {}
        self._base_w_cols = _SparseColumns()  # W factors of the base columns
        self._g0 = np.empty((0, 0))
        self._hb = np.empty(0)
        self._base_w = np.empty(0)
        self._base_lu = None
        self._batches: list[int] = []  # contacts that entered the base at each commit
        # x_b = K_b^-1 f is kept as x0 + K0^-1 U_b r_b: never formed in full between outputs.
        self._x0 = x0
        self._gx0 = float(self._g @ x0)
        self._hx = np.empty(0)  # U_b^T x0
        self._rb = np.empty(0)
        self._gxb = self._gx0
        self._d_base = self._d0.copy()
        self._active: dict[int, None] = {}
        self._cache_key = None
        self._state_changed()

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
        """U^T y for contacts ``ids``: rows (delta_n, delta_s) interleaved."""
        dofs, bn, bs = self._rows(ids)
        gathered = y[dofs]  # (k, 6)
        out = np.empty(2 * len(ids))
        out[0::2], out[1::2] = (bn * gathered).sum(1), (bs * gathered).sum(1)
        return out

    def _apply(self, ids, r):
        """U r for contacts ``ids`` (r interleaved n, s), a dense reduced vector."""
        dofs, bn, bs = self._rows(ids)
        v = np.zeros(self._n)
        np.add.at(v, dofs.ravel(), (bn * r[0::2, None] + bs * r[1::2, None]).ravel())
        return v

    def _factors(self, c):
        """(Vn, Vs, Wn, Ws) of contact c, computed once."""
        got = self._split.get(c)
        if got is None:
            dofs, bn, bs = self._rows([c])
            keep = bn[0] != 0.0
            keep |= bs[0] != 0.0
            (vn, wn), (vs, ws) = self._k0.split(dofs[0][keep],
                                                np.column_stack([bn[0][keep], bs[0][keep]]))
            got = self._split[c] = (vn, vs, wn, ws)
        return got

    def _weights(self, ids, reference, damage=None):
        ids = np.asarray(ids, np.int64)
        dd = (self._d if damage is None else damage)[ids] - reference[ids]
        w = np.empty(2 * len(ids))
        w[0::2], w[1::2] = dd * self._kn[ids], dd * self._ks[ids]
        return w

    # -- Solver interface -------------------------------------------------------------------
    def damage(self):
        return self._d.copy()

    def set_damage(self, contacts, damage):
        contacts = np.atleast_1d(np.asarray(contacts, np.int64))
        before = self._d[contacts]
        self._d[contacts] = damage
        self._state_changed()
        self._check_free_bodies(contacts, before)
        for c in contacts.tolist():
            if self._d[c] != self._d_base[c]:
                if c not in self._active:
                    self._active[c] = None
                    self._cache_key = None
            elif c in self._active:
                del self._active[c]
                self._cache_key = None

    def commit(self):
        """Move every damage change into the base (x_b = the current equilibrium); check the
        base for singularity. Costs the base's capacitance factorisation, no full solve."""
        if self._active:
            self._active_state()
            active = list(self._active)
            new = [k for k, c in enumerate(active)
                   if self._d[c] != self._d0[c] and c not in self._base_pos]
            if new:
                self._extend_base(active, new)
        self._d_base = self._d.copy()
        self._active = {}
        self._cache_key = None
        self._state_changed()
        self._factor_base()

    def _extend_base(self, active, new):
        """Append the active contacts at positions ``new`` to the base, as one batch: G0 gains
        their rows from the active update's P and G_a0 (``_prepare_active``)."""
        cols = np.ravel([[2 * k, 2 * k + 1] for k in new])
        m = len(self._base_ids)
        g0 = np.empty((2 * m + len(cols),) * 2)
        g0[:2 * m, :2 * m] = self._g0
        g0[:2 * m, 2 * m:] = self._p[:, cols]
        g0[2 * m:, :2 * m] = self._p[:, cols].T
        g0[2 * m:, 2 * m:] = self._ga0[np.ix_(cols, cols)]
        self._g0 = g0
        self._hb = np.concatenate([self._hb, self._ha[cols]])
        self._hx = np.concatenate([self._hx, self._hxa[cols]])
        for k in new:
            c = active[k]
            self._base_pos[c] = len(self._base_ids)
            self._base_ids.append(c)
            vn, vs, wn, ws = self._factors(c)
            self._base_w_cols.extend([wn, ws])
        self._batches.append(len(new))

    def _factor_base(self):
        """The base's capacitance factorisation at the committed damage, and x_b."""
        if not self._base_ids:
            self._base_lu = None
            self._rb, self._gxb = np.empty(0), self._gx0
            return
        self._base_w = self._weights(self._base_ids, self._d0, self._d_base)
        cap = np.eye(len(self._g0)) - self._g0 * self._base_w[None, :]
        lu = sla.lu_factor(cap, check_finite=False)
        anorm = np.abs(cap).sum(0).max()
        rcond, _ = sla.lapack.dgecon(lu[0], anorm, norm="1")
        if not rcond > RCOND_MIN:
            raise SingularStiffness("stiffness matrix became singular: part of the specimen is "
                                    f"free to move (capacitance rcond {rcond:.1e})")
        self._base_lu = lu
        # Woodbury on K0: x_b = x0 + K0^-1 U_b W C^-1 U_b^T x0, C = I - G0 W.
        self._rb = self._base_w * sla.lu_solve(lu, self._hx)
        self._gxb = self._gx0 + float(self._hb @ self._rb)

    def checkpoint(self):
        """What the solver carries between steps, as arrays (docs/results.md, /state): the
        damage, the committed damage, the base's contacts in the batches they entered and the
        active contacts in their order. ``restore`` rebuilds the same arithmetic from them."""
        return dict(damage=self._d.copy(), damage_base=self._d_base.copy(),
                    base_ids=np.array(self._base_ids, np.int64),
                    base_batches=np.array(self._batches, np.int64),
                    active=np.fromiter(self._active, np.int64, len(self._active)))

    def restore(self, state):
        """Back to a ``checkpoint`` of a solver built for the same specimen (at its initial
        damage, nothing committed): each batch enters the base as it did, so G0, its
        factorisation and x_b are those of the run that was checkpointed, bit for bit."""
        if self._base_ids:
            raise ValueError("restore needs a solver with nothing committed")
        ids, start = np.asarray(state["base_ids"], np.int64).tolist(), 0
        for size in np.asarray(state["base_batches"], np.int64).tolist():
            batch = ids[start:start + size]
            start += size
            self._active = dict.fromkeys(batch)
            self._prepare_active()
            self._extend_base(batch, range(size))
        self._d_base = np.array(state["damage_base"], float)
        self._d = np.array(state["damage"], float)
        self._factor_base()
        self._active = dict.fromkeys(np.asarray(state["active"], np.int64).tolist())
        self._cache_key = None
        self._state_changed()

    def _state_changed(self):
        """Forget what was solved at the previous damage (the active update, the partial
        back-substitution)."""
        self._solved = self._partial = None

    def _active_state(self):
        """(ids, w, z) of the active update at the current damage, solved once per change."""
        if self._solved is None:
            self._solved = self._solve_active()
        return self._solved

    def _prepare_active(self):
        """Capacitance data of the active set on the base: G_a = U_a^T K_b^-1 U_a,
        y_a = U_a^T x_b, g^T K_b^-1 U_a, from the sparse factors (no full solve)."""
        ids = np.fromiter(self._active, np.int64, len(self._active))
        self._ids = ids
        if not len(ids):
            return
        factors = [self._factors(c) for c in ids.tolist()]
        v_cols = [f[i] for f in factors for i in (0, 1)]
        w_active = _SparseColumns()
        w_active.extend([f[i] for f in factors for i in (2, 3)])
        k2 = 2 * len(ids)
        ga0 = np.empty((k2, k2))
        p = np.empty((len(self._base_ids) * 2, k2))
        for j, v in enumerate(v_cols):
            dense = self._k0.scatter(v)
            ga0[:, j] = w_active.dots(dense)
            p[:, j] = self._base_w_cols.dots(dense)
            self._k0.clear(v)
        ga0 = 0.5 * (ga0 + ga0.T)  # symmetric up to round-off
        self._ga0, self._p = ga0, p
        self._ha = self._project(ids, self._yg)
        self._ga, self._gza = ga0.copy(), self._ha.copy()
        self._q = np.zeros((len(p), k2))
        if self._base_lu is not None:
            self._q = self._base_w[:, None] * sla.lu_solve(self._base_lu, p)  # W C^-1 P
            self._ga += p.T @ self._q
            self._gza += self._hb @ self._q
        self._hxa = self._project(ids, self._x0)
        self._ya = self._hxa + self._p.T @ self._rb if len(self._rb) else self._hxa

    def _solve_active(self):
        if self._cache_key is None:
            self._prepare_active()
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

    def take_sweeps(self):
        """No iterations: a direct solver."""
        return 0

    def stats(self):
        return {}

    def tip_system(self, contacts):
        """The update of ``contacts`` (the crack tips) on the base as plain arrays, for a
        compiled loop that changes only them: (G_a, y_a, g^T K_b^-1 U_a, g^T x_b, D_b of the
        contacts). With w = (D - D_b)(k_n, k_s) and z = (I - G_a diag(w))^-1 y_a the contacts'
        (delta_n, delta_s) are z and delta_bar = g^T x_b + (g^T K_b^-1 U_a)(w z). None if
        other contacts have changed since the last commit."""
        contacts = np.asarray(contacts, np.int64)
        if not set(self._active) <= set(contacts.tolist()):
            return None
        if list(self._active) != contacts.tolist():
            self._active = dict.fromkeys(contacts.tolist())  # in the tips' order
            self._cache_key = None
            self._state_changed()
        self._active_state()
        return self._ga, self._ya, self._gza, self._gxb, self._d_base[contacts]

    def contact_displacements(self, contacts):
        if not (isinstance(contacts, np.ndarray) and contacts.dtype == np.int64):
            contacts = np.atleast_1d(np.asarray(contacts, np.int64))
        ids, w, z = self._active_state()
        if len(ids) == len(contacts) and (ids == contacts).all():
            return z[0::2], z[1::2]  # the fatigue loop's query: exactly the active tips
        dofs, bn, bs = self._rows(contacts)
        x = self._solution_at(dofs.ravel()).reshape(dofs.shape)
        return (bn * x).sum(1), (bs * x).sum(1)

    def delta_bar(self):
        ids, w, z = self._active_state()
        value = self._gxb
        if len(ids):
            value += self._gza @ (w * z)
        return float(value)

    def _correction(self):
        """(contacts, r) with x = K^-1 f = x0 + K0^-1 U r, U the columns (n, s) of the
        contacts: the base's r_b, corrected for the active update, then the active r = w z."""
        ids, w, z = self._active_state()
        if not len(ids):
            return list(self._base_ids), self._rb
        r = w * z
        rb = self._q @ r
        if len(self._rb):
            rb += self._rb
        return self._base_ids + ids.tolist(), np.concatenate([rb, r])

    def _vectors(self, contacts):
        return [f[i] for c in contacts for f in [self._factors(c)] for i in (0, 1)]

    def _full_solution(self):
        """x = K^-1 f at the current damage (one backward solve on the stored factors)."""
        contacts, r = self._correction()
        if not contacts:
            return self._x0
        if self._k0._symmetric:
            return self._x0 + self._k0.solve_split(self._vectors(contacts), r)
        return self._x0 + self._k0.solve(self._apply(contacts, r))

    def _solution_at(self, dofs):
        """Entries ``dofs`` (reduced) of x = K^-1 f, from a backward solve restricted to what
        they depend on: the next-tip search costs the reach of a few contacts, not a solve.
        Queries at one equilibrium state share their reach (``_partial``)."""
        if self._partial is not None:
            return self._x0[dofs] + self._k0.solve_at(self._partial, dofs)
        contacts, r = self._correction()
        if not contacts:
            return self._x0[dofs]
        if not self._k0._symmetric:
            return self._full_solution()[dofs]
        self._partial = self._k0.partial_solve(self._vectors(contacts), r)
        return self._x0[dofs] + self._k0.solve_at(self._partial, dofs)

    def displacement(self):
        x = np.zeros(3 * self._packing.n_particles)
        x[self._free] = self._full_solution()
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
        x[self._free] = self._full_solution()
        r = (k @ x - self._load) / self._scale
        fixed = np.setdiff1d(np.arange(n3), self._free)
        return r[fixed]
