"""The implicit solver's reference system: K0 = K(D0) on the free dofs, factorised once, and
the contact vectors (columns of U) in those dofs.

K(D) = sum_c (1 - D_c)(k_n bn bn^T + k_s bs bs^T) (CHOLMOD, or SuperLU where cvxopt is missing:
``demfat.solvers.factor``); the low-rank updates (``demfat.solvers.low_rank``) are taken on it.
Degrees of freedom are (u_x, u_y, phi = r theta) per particle, constrained ones removed.
"""

import numpy as np
import scipy.sparse as sp

from demfat._jit import start_up
from demfat.contact import contact_b_vectors, stiffness_triplets
from demfat.errors import OutOfMemory, SingularStiffness
from demfat.interrupt import Background
from demfat.solvers.factor import SparseFactor, nested_dissection

#: Relative residual of the first solve above which K0 is taken as singular.
RESIDUAL_MAX = 1e-6

#: Contacts whose triplets are made at a time: the 6 x 6 blocks and int64 indices of one
#: chunk stay small; the kept triplets take 16 bytes each (int32 indices).
ASSEMBLY_CHUNK = 65_536

#: Contacts whose sparse factors share one solve: their paths' common columns are read once.
BATCH = 8
#: Contacts whose sparse factors are kept (the tips, the candidates of the last tip moves):
#: the least recently used beyond these are dropped, and computed again if asked for. The
#: base keeps its own copy of its contacts' factors, and the couplings to it of as many
#: contacts (``low_rank.Base``).
FACTORS_KEPT = 256


def drop_least_recent(kept, count, protected=()):
    """Delete from the dict ``kept`` (in the order of use, the most recently used last) its
    least recently used entries beyond ``count``, or beyond the number ``protected``, never
    those in ``protected``."""
    spare = [c for c in kept if c not in protected]
    for c in spare[:max(0, len(kept) - max(count, len(protected)))]:
        del kept[c]


def _reduced_stiffness(packing, kn, ks, damage, reduced, n):
    """K(damage) on the free dofs (CSC, n x n; ``reduced`` maps a full dof to its free one,
    n for a constrained one). The triplets are made chunk by chunk of contacts (the 6 x 6
    blocks' temporaries stay small), kept with int32 indices and without their exact zeros
    (the broken contacts'), and summed in one conversion."""
    total = 36 * packing.n_contacts
    rows_all, cols_all = np.empty(total, np.int32), np.empty(total, np.int32)
    vals_all = np.empty(total)
    size = 0
    for start in range(0, packing.n_contacts, ASSEMBLY_CHUNK):
        part = slice(start, start + ASSEMBLY_CHUNK)
        rows, cols, vals = stiffness_triplets(packing.contacts[part], packing.normals[part],
                                              packing.arms[part], packing.radii, kn[part],
                                              ks[part], damage[part])
        rows, cols = reduced[rows], reduced[cols]
        keep = np.flatnonzero((rows < n) & (cols < n) & (vals != 0.0))  # constrained: n
        end = size + len(keep)
        rows_all[size:end], cols_all[size:end], vals_all[size:end] = \
            rows[keep], cols[keep], vals[keep]
        size = end
    k = sp.csc_matrix((vals_all[:size], (rows_all[:size], cols_all[:size])), shape=(n, n))
    k.eliminate_zeros()  # entries whose contributions cancel
    return k


class Reference:
    """K0 = K(damage) with the dofs ``fixed`` (a full-dof mask) removed, its factorisation,
    x0 = K0^-1 f and yg = K0^-1 g (``load``, ``measure``: generalised, full dofs).

    Beyond the packing's contacts 0..m-1 it holds the springs the free-body pins put on single
    dofs (``add_springs``, ``demfat.solvers.pins``): spring m + k stands on full dof
    ``spring_dofs[k]``, a column e_dof of U with k_n = -stiffness, k_s = 0 and D0 = 0, so that
    D = 1 adds stiffness * e e^T to K through the same low-rank updates as a bond's damage."""

    def __init__(self, packing, kn, ks, load, measure, fixed, damage):
        self.packing = packing
        self.kn, self.ks = np.asarray(kn, float), np.asarray(ks, float)
        self.m = packing.n_contacts
        self.spring_dofs = np.empty(0, np.int64)
        n_p = packing.n_particles
        self.free = np.flatnonzero(~fixed)
        n = len(self.free)
        self.n = n
        self.reduced = np.full(3 * n_p + 1, n, np.int64)  # full dof -> reduced (n = fixed)
        self.reduced[self.free] = np.arange(n)
        self.f = load[self.free]
        self.g = measure[self.free]
        self.d0 = np.array(damage, float)
        k0 = _reduced_stiffness(packing, kn, ks, self.d0, self.reduced, n)
        order = nested_dissection(n_p, packing.contacts)
        if order is not None:  # particles to reduced dofs, constrained ones dropped
            order = self.reduced[3 * order[:, None] + np.arange(3)].ravel()
            order = order[order < n]
        # SuperLU releases the GIL: it factorises on a second core while this thread does
        # numba's one-time start-up, which the kernels used next would otherwise pay.
        # A daemon thread (demfat.interrupt): an abandoned factorisation never holds up exit.
        factor = Background(SparseFactor, k0, order, name="demfat-factorisation")
        start_up()
        try:
            self.k0 = factor.result()
        except RuntimeError as exc:
            raise SingularStiffness("stiffness matrix is singular at the initial damage "
                                    f"({exc})")
        except MemoryError:
            raise OutOfMemory(f"the sparse factorisation of the stiffness ({n:,} degrees "
                              "of freedom) does not fit in this machine's memory; use a "
                              "larger [packing] diameter") from None
        fg = self.k0.solve(np.column_stack([self.f, self.g]))
        x0, self.yg = np.ascontiguousarray(fg[:, 0]), np.ascontiguousarray(fg[:, 1])
        residual = np.linalg.norm(k0 @ x0 - self.f) / max(np.linalg.norm(self.f), 1e-300)
        if not np.all(np.isfinite(fg)) or residual > RESIDUAL_MAX:
            raise SingularStiffness("stiffness matrix is singular at the initial damage "
                                    f"(relative residual {residual:.1e})")
        del k0
        # Every run's first tip needs restricted solves: the factor's rewrite (half a second
        # at 256,000 particles) is done here, in the set-up's worker thread, where Ctrl-C
        # does not wait for it.
        self.k0.prepare_restricted()
        self.x0 = x0
        self.gx0 = float(self.g @ x0)
        self._split: dict[int, tuple] = {}  # contact -> (Vn, Vs, Wn, Ws) sparse factors

    def add_springs(self, dofs, stiffness):
        """Ids of new springs (N/m) on the free full dofs ``dofs``, at D0 = 0 (no stiffness
        added until their damage is set to 1)."""
        dofs = np.asarray(dofs, np.int64)
        if (self.reduced[dofs] == self.n).any():
            raise ValueError("a spring on a constrained dof")
        ids = self.m + len(self.spring_dofs) + np.arange(len(dofs))
        self.spring_dofs = np.concatenate([self.spring_dofs, dofs])
        self.kn = np.concatenate([self.kn, np.full(len(dofs), -float(stiffness))])
        self.ks = np.concatenate([self.ks, np.zeros(len(dofs))])
        self.d0 = np.concatenate([self.d0, np.zeros(len(dofs))])
        return ids

    # -- contact kinematics in reduced dofs -------------------------------------------------
    def rows(self, ids):
        """Reduced dofs and coefficients of contacts (or springs) ``ids``; constrained dofs
        point at row 0 with a zero coefficient, so gathers need no padding. A spring's row
        is e_dof (bn) and zero (bs)."""
        p = self.packing
        ids = np.asarray(ids, np.int64)
        springs = ids >= self.m
        if springs.any():
            dofs = np.zeros((len(ids), 6), np.int64)
            bn, bs = np.zeros((len(ids), 6)), np.zeros((len(ids), 6))
            real = ~springs
            dofs[real], bn[real], bs[real] = contact_b_vectors(p.contacts, p.normals, p.arms,
                                                               p.radii, ids[real])
            dofs[springs, 0] = self.spring_dofs[ids[springs] - self.m]
            bn[springs, 0] = 1.0
        else:
            dofs, bn, bs = contact_b_vectors(p.contacts, p.normals, p.arms, p.radii, ids)
        dofs = self.reduced[dofs]
        fixed = dofs == self.n
        dofs[fixed] = 0
        bn[fixed] = 0.0
        bs[fixed] = 0.0
        return dofs, bn, bs

    def project(self, ids, y):
        """U^T y for contacts ``ids``: rows (delta_n, delta_s) interleaved."""
        dofs, bn, bs = self.rows(ids)
        gathered = y[dofs]  # (k, 6)
        out = np.empty(2 * len(ids))
        out[0::2], out[1::2] = (bn * gathered).sum(1), (bs * gathered).sum(1)
        return out

    def apply(self, ids, r):
        """U r for contacts ``ids`` (r interleaved n, s), a dense reduced vector."""
        dofs, bn, bs = self.rows(ids)
        v = np.zeros(self.n)
        np.add.at(v, dofs.ravel(), (bn * r[0::2, None] + bs * r[1::2, None]).ravel())
        return v

    def factors(self, c):
        """(Vn, Vs, Wn, Ws) of contact c, computed once while kept (``FACTORS_KEPT``)."""
        got = self._split.pop(c, None)
        if got is None:
            self.prefetch([c])
            got = self._split.pop(c)
        self._split[c] = got  # the most recently used last
        return got

    def prefetch(self, contacts):
        """Compute the factors of those of ``contacts`` not yet known, ``BATCH`` contacts to
        a sparse solve (``SparseFactor.split_many``)."""
        new = [c for c in dict.fromkeys(contacts) if c not in self._split]
        for start in range(0, len(new), BATCH):
            part = new[start:start + BATCH]
            for c, ((vn, wn), (vs, ws)) in zip(part, self.k0.split_many(self.pairs(part))):
                self._split[c] = (vn, vs, wn, ws)
        drop_least_recent(self._split, max(FACTORS_KEPT, len(new)))

    def pairs(self, contacts):
        """(reduced dofs, coefficients (k, 2) of delta_n and delta_s) of each contact's
        vectors, the constrained dofs left out: what ``SparseFactor.split_many`` takes."""
        dofs, bn, bs = self.rows(contacts)
        keep = (bn != 0.0) | (bs != 0.0)
        return [(dofs[i][keep[i]], np.column_stack([bn[i][keep[i]], bs[i][keep[i]]]))
                for i in range(len(dofs))]

    def vectors(self, contacts):
        """The V factors (n, s) of ``contacts``, in order."""
        return [f[i] for c in contacts for f in [self.factors(c)] for i in (0, 1)]
