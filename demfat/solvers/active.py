"""The second level of the implicit solver's low-rank updates: the contacts whose damage
changed since the last commit (the crack tips), an update on the base K_b whose capacitance
system has 2 rows per active contact; and the equilibrium x = K^-1 f read from both levels.

Every entry is a bilinear form u^T K0^-1 v = (U^-T Pc^T u) . (L^-1 Pr v) of two contact
vectors, both factors sparse triangular solves over the nodes reachable from the contact
(Gilbert-Peierls). The field at a few dofs comes from a back-substitution restricted to what
they depend on; a full backward solve is done only when the whole field is asked for.
"""

import numpy as np
import scipy.linalg as sla

from demfat.errors import SingularStiffness
from demfat.linalg import DET_MIN, active_update
from demfat.solvers.low_rank import SparseColumns


class ActiveUpdate:
    """The active ``contacts`` (in order) on a ``Base``: G_a, y_a and g^T K_b^-1 U_a prepared
    once per set of contacts, (w, z) solved once per damage (``state``)."""

    def __init__(self, ref, base):
        self._ref, self._base = ref, base
        self.contacts: dict[int, None] = {}
        self._prepared = False
        self._solved = None

    def reset(self, contacts):
        """A new active set (a dict, in order)."""
        self.contacts = contacts
        self._prepared = False

    def track(self, contacts, damage):
        """After a change of ``contacts`` to ``damage``: active those whose damage differs
        from the committed one, in the order they became so."""
        committed = self._base.damage
        for c in contacts.tolist():
            if damage[c] != committed[c]:
                if c not in self.contacts:
                    self.contacts[c] = None
                    self._prepared = False
            elif c in self.contacts:
                del self.contacts[c]
                self._prepared = False

    def extend_to(self, contacts):
        """Make the distinct ``contacts`` active (the tips, some at their committed damage:
        w = 0 for those), first in the active set, the other active contacts after them (the
        pins' springs); the field is the same whatever the active set."""
        if len(contacts) != len(set(contacts)) or set(contacts) <= set(self.contacts):
            return
        wanted = set(contacts)
        self.reset(dict.fromkeys(list(contacts) + [c for c in self.contacts if c not in wanted]))
        self.forget()

    def forget(self):
        """Forget the update solved at the previous damage."""
        self._solved = None

    def state(self, damage):
        """(ids, w, z) of the active update at ``damage``, solved once per change."""
        if self._solved is None:
            self._solved = self._solve(damage)
        return self._solved

    def prepare(self):
        """Capacitance data of the active set on the base: G_a = U_a^T K_b^-1 U_a,
        y_a = U_a^T x_b, g^T K_b^-1 U_a, from the sparse factors (no full solve)."""
        ref, base = self._ref, self._base
        ids = np.fromiter(self.contacts, np.int64, len(self.contacts))
        self.ids = ids
        if not len(ids):
            return
        ref.prefetch(ids.tolist())
        factors = [ref.factors(c) for c in ids.tolist()]
        v_cols = [f[i] for f in factors for i in (0, 1)]
        w_active = SparseColumns()
        w_active.extend([f[i] for f in factors for i in (2, 3)])
        k2 = 2 * len(ids)
        ga0 = np.empty((k2, k2))
        p = np.empty((len(base.ids) * 2, k2))
        for j, v in enumerate(v_cols):
            ga0[:, j] = w_active.dots(ref.k0.scatter(v))
            ref.k0.clear(v)
        for k, rows in enumerate(base.couplings(ids.tolist())):
            p[:, 2 * k:2 * k + 2] = rows
        ga0 = 0.5 * (ga0 + ga0.T)  # symmetric up to round-off
        self.ga0, self.p = ga0, p
        self.ha = ref.project(ids, ref.yg)
        self.ga, self.gza = ga0.copy(), self.ha.copy()
        self.q = np.zeros((len(p), k2))
        if base.lu is not None:
            self.q = base.w[:, None] * sla.lu_solve(base.lu, p)  # W C^-1 P
            self.ga += p.T @ self.q
            self.gza += base.hb @ self.q
        self.hxa = ref.project(ids, ref.x0)
        self.ya = self.hxa + self.p.T @ base.rb if len(base.rb) else self.hxa

    def _solve(self, damage):
        if not self._prepared:
            self.prepare()
            self._prepared = True
        ids = self.ids
        if not len(ids):
            return ids, None, None
        w, z, det = active_update(self.ga, self.ya, ids, damage, self._base.damage,
                                  self._ref.kn, self._ref.ks)
        if not det > DET_MIN:
            raise SingularStiffness("stiffness matrix became singular: part of the specimen is "
                                    f"free to move (update determinant {det:.1e})")
        return ids, w, z


class Field:
    """x = K^-1 f at the current damage from the reference, the base and the active update:
    in full (one backward solve) or at a few dofs (a solve restricted to their reach, shared
    by the queries at one equilibrium state)."""

    def __init__(self, ref, base, update):
        self._ref, self._base, self._update = ref, base, update
        self._partial = None

    def forget(self):
        """Forget the partial back-substitution of the previous damage."""
        self._partial = None

    def correction(self, damage):
        """(contacts, r) with x = K^-1 f = x0 + K0^-1 U r, U the columns (n, s) of the
        contacts: the base's r_b, corrected for the active update, then the active r = w z."""
        base = self._base
        ids, w, z = self._update.state(damage)
        if not len(ids):
            return list(base.ids), base.rb
        r = w * z
        rb = self._update.q @ r
        if len(base.rb):
            rb += base.rb
        return base.ids + ids.tolist(), np.concatenate([rb, r])

    def _vectors(self, contacts, r):
        """(vectors, coefficients, packed) of ``correction``'s (contacts, r) for the
        factor's ``_forward``: the base's V factors packed, the active ones after them."""
        m = len(self._base.ids)
        return (self._ref.vectors(contacts[m:]), r[2 * m:],
                (self._base.v_cols, r[:2 * m]))

    def full(self, damage):
        """x = K^-1 f at ``damage`` (one backward solve on the stored factors)."""
        ref = self._ref
        contacts, r = self.correction(damage)
        if not contacts:
            return ref.x0
        if ref.k0._symmetric:
            return ref.x0 + ref.k0.solve_split(*self._vectors(contacts, r))
        return ref.x0 + ref.k0.solve(ref.apply(contacts, r))

    def at(self, dofs, damage):
        """Entries ``dofs`` (reduced) of x = K^-1 f, from a backward solve restricted to what
        they depend on: the next-tip search costs the reach of a few contacts, not a solve."""
        ref = self._ref
        if self._partial is not None:
            return ref.x0[dofs] + ref.k0.solve_at(self._partial, dofs)
        contacts, r = self.correction(damage)
        if not contacts:
            return ref.x0[dofs]
        if not ref.k0._symmetric:
            return self.full(damage)[dofs]
        self._partial = ref.k0.partial_solve(*self._vectors(contacts, r))
        return ref.x0[dofs] + ref.k0.solve_at(self._partial, dofs)
