"""The base level of the implicit solver's low-rank updates: every contact whose damage
differed from D0 at the last commit (the broken contacts).

A change of damage on a set S of contacts is the rank-2|S| update K = K0 - U diag(w) U^T with
w = (D - D0)(k_n, k_s) per contact (``weights``). By the Woodbury identity
K_b^-1 = K0^-1 + Z0 W C^-1 Z0^T, Z0 = K0^-1 U_b, C = I - U_b^T Z0 W, and the base's equilibrium
is kept as x_b = x0 + K0^-1 U_b r_b, never formed in full. No column of Z0 is stored: the
entries of G0 = U_b^T K0^-1 U_b are bilinear forms of the contacts' sparse factors.
"""

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from demfat.errors import SingularStiffness
from demfat.interrupt import TWO_CORES, both
from demfat.linalg import sparse_dots, sparse_dots_many
from demfat.solvers.reference import BATCH, FACTORS_KEPT, drop_least_recent

#: Reciprocal condition number below which a capacitance matrix is taken as singular.
RCOND_MIN = 1e-12
#: Entries from which ``SparseColumns.dots_many`` reads its vectors in two halves at once.
DOTS_SPLIT = 1_000_000


def weights(ids, reference, damage, kn, ks):
    """w = (D - D_ref)(k_n, k_s) of contacts ``ids``, interleaved (N/m)."""
    ids = np.asarray(ids, np.int64)
    dd = damage[ids] - reference[ids]
    w = np.empty(2 * len(ids))
    w[0::2], w[1::2] = dd * kn[ids], dd * ks[ids]
    return w


class SparseColumns:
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

    def combine(self, coefficients, n):
        """sum_k c_k v_k as a dense vector of length n, in one pass (scipy's compressed-column
        product): the same terms added in the same order as adding the vectors one by one."""
        if not self._count:
            return np.zeros(n)
        columns = sp.csc_matrix((self._values[:self._size], self._indices[:self._size],
                                 self._offsets[:self._count + 1]), shape=(n, self._count))
        return columns @ coefficients

    def dots(self, dense, start=0):
        """Dot products of the vectors ``start``, ``start + 1``, ... with ``dense``."""
        return sparse_dots(self._offsets[start:self._count + 1], self._indices, self._values,
                           dense)

    def dots_many(self, dense, start=0):
        """``dots`` with each column of ``dense`` (n, m): (vectors, m). From ``DOTS_SPLIT``
        entries, on two cores, the vectors' two halves on two threads (each dot the same)."""
        offsets = self._offsets[start:self._count + 1]
        if not (TWO_CORES and len(offsets) > 2 and offsets[-1] - offsets[0] >= DOTS_SPLIT):
            return sparse_dots_many(offsets, self._indices, self._values, dense)
        mid = int(np.searchsorted(offsets, (offsets[0] + offsets[-1]) // 2))
        mid = min(max(mid, 1), len(offsets) - 2)
        first, second = both(
            lambda: sparse_dots_many(offsets[:mid + 1], self._indices, self._values, dense),
            lambda: sparse_dots_many(offsets[mid:], self._indices, self._values, dense))
        return np.concatenate([first, second])


def _batches(contacts, done):
    """``contacts`` in batches of up to ``BATCH`` with the same count ``done`` of rows known:
    a batch reads the base columns from there on once for all its contacts."""
    out = []
    for c in sorted(contacts, key=done.get):
        if out and len(out[-1]) < BATCH and done[out[-1][0]] == done[c]:
            out[-1].append(c)
        else:
            out.append([c])
    return out


class Base:
    """Contacts in the order they entered (``ids``, in ``batches``), G0 = U_b^T K0^-1 U_b,
    hb = U_b^T yg, hx = U_b^T x0, the capacitance factorisation at the committed damage
    ``damage`` and x_b = x0 + K0^-1 U_b rb, g^T x_b = ``gxb``; on a ``Reference``."""

    def __init__(self, ref):
        self._ref = ref
        self.ids: list[int] = []
        self.pos: dict[int, int] = {}
        self.w_cols = SparseColumns()  # W factors of the base columns
        self.v_cols = SparseColumns()  # their V factors
        self.g0 = np.empty((0, 0))
        self.hb = np.empty(0)
        self.w = np.empty(0)
        self.lu = None
        self.batches: list[int] = []  # contacts that entered the base at each commit
        self._coupling: dict[int, np.ndarray] = {}  # contact -> its rows of P so far
        self.hx = np.empty(0)
        self.rb = np.empty(0)
        self.gxb = ref.gx0
        self.damage = ref.d0.copy()

    def couplings(self, contacts):
        """Each contact c's rows of P = U_b^T K0^-1 U_a, (2 m, 2): the W factor of every base
        column dotted with c's V factors. Each entry is a K0 form of one pair of contacts and
        never changes, so only the base columns added since c's last call are computed, read
        once for a batch of contacts (``_batches``, ``sparse_dots_many``). The rows of the
        contacts used most recently are kept (``retain_coupling``): a tip move weighs again
        about four of the ten candidates of the move before."""
        total = 2 * len(self.ids)
        for c in dict.fromkeys(contacts):  # the most recently used last
            if c in self._coupling:
                self._coupling[c] = self._coupling.pop(c)
        done = {c: len(self._coupling.get(c, ())) for c in contacts}
        for part in _batches([c for c in dict.fromkeys(contacts) if done[c] < total], done):
            first = done[part[0]]
            vectors = [v for c in part for v in self._ref.factors(c)[:2]]
            dense = self._ref.k0.scratch(len(vectors))
            for r, (idx, val) in enumerate(vectors):
                dense[idx, r] = val
            rows = self.w_cols.dots_many(dense, first)
            for r, (idx, _) in enumerate(vectors):
                dense[idx, r] = 0.0
            for k, c in enumerate(part):
                new = rows[done[c] - first:, 2 * k:2 * k + 2]
                have = self._coupling.get(c)
                self._coupling[c] = new if have is None else np.concatenate([have, new])
        return [self._coupling.get(c, np.empty((0, 2))) for c in contacts]

    def retain_coupling(self, contacts):
        """Keep the stored P rows of ``contacts`` (the active set at a commit) and of the
        most recently used others, up to ``FACTORS_KEPT`` contacts in all."""
        drop_least_recent(self._coupling, FACTORS_KEPT, set(contacts))

    def absorb(self, update, damage):
        """At a commit: the contacts of the active ``update`` (solved) whose ``damage`` differs
        from D0 and that are not in the base yet enter it, as one batch."""
        active = list(update.contacts)
        self.retain_coupling(active)  # the tips go on, and recent candidates may come again
        new = [k for k, c in enumerate(active)
               if damage[c] != self._ref.d0[c] and c not in self.pos]
        if new:
            self.extend(active, new, update)

    def extend(self, active, new, update):
        """Append the contacts ``active`` at positions ``new`` to the base, as one batch: G0
        gains their rows from the active update's P and G_a0 (``ActiveUpdate.prepare``)."""
        cols = np.ravel([[2 * k, 2 * k + 1] for k in new])
        m = len(self.ids)
        g0 = np.empty((2 * m + len(cols),) * 2)
        g0[:2 * m, :2 * m] = self.g0
        g0[:2 * m, 2 * m:] = update.p[:, cols]
        g0[2 * m:, :2 * m] = update.p[:, cols].T
        g0[2 * m:, 2 * m:] = update.ga0[np.ix_(cols, cols)]
        self.g0 = g0
        self.hb = np.concatenate([self.hb, update.ha[cols]])
        self.hx = np.concatenate([self.hx, update.hxa[cols]])
        for k in new:
            c = active[k]
            self.pos[c] = len(self.ids)
            self.ids.append(c)
            vn, vs, wn, ws = self._ref.factors(c)
            self.w_cols.extend([wn, ws])
            self.v_cols.extend([vn, vs])
        self.batches.append(len(new))

    def factor(self):
        """The base's capacitance factorisation at the committed damage, and x_b."""
        ref = self._ref
        if not self.ids:
            self.lu = None
            self.rb, self.gxb = np.empty(0), ref.gx0
            return
        self.w = weights(self.ids, ref.d0, self.damage, ref.kn, ref.ks)
        cap = np.eye(len(self.g0)) - self.g0 * self.w[None, :]
        lu = sla.lu_factor(cap, check_finite=False)
        anorm = np.abs(cap).sum(0).max()
        rcond, _ = sla.lapack.dgecon(lu[0], anorm, norm="1")
        if not rcond > RCOND_MIN:
            raise SingularStiffness("stiffness matrix became singular: part of the specimen is "
                                    f"free to move (capacitance rcond {rcond:.1e})")
        self.lu = lu
        # Woodbury on K0: x_b = x0 + K0^-1 U_b W C^-1 U_b^T x0, C = I - G0 W.
        self.rb = self.w * sla.lu_solve(lu, self.hx)
        self.gxb = ref.gx0 + float(self.hb @ self.rb)
