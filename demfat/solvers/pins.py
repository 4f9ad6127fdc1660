"""The implicit solver's free-body pins: dofs fixed, beyond the specimen's constraints, so that
bodies the broken bonds cut loose do not make the stiffness singular (the searches are
``demfat.mechanisms``)."""

import numpy as np

from demfat.bond_graph import bond_graph

#: Whole-packing searches remembered (the oldest forgotten first).
SEARCHES_KEPT = 8


class FreeBodies:
    """The pins (full dofs) at the current damage, beyond the specimen's ``held`` dofs; ``load``
    is the generalised load (N, N, N m / r)."""

    def __init__(self, packing, kn, ks, load, held, damage):
        self._packing, self._kn, self._ks, self._load = packing, kn, ks, load
        self.held = held
        self._graph = bond_graph(packing.contacts, packing.n_particles)
        self.pins = self._search(damage, held, np.flatnonzero(damage >= 1.0), everywhere=True)
        #: broken bonds the pins may rest on, set by ``fixed`` for a factorisation
        self.pin_bonds = None
        #: pins of the whole-packing searches, by the set of broken bonds they were made for
        #: (a tip whose trials go to D = 1 and back repeats the same two)
        self._searched = {}

    def fixed(self, damage):
        """Mask of the full dofs fixed (held or pinned) for a factorisation at ``damage``;
        while pins are held, every broken bond is one they may rest on."""
        self.pin_bonds = (damage >= 1.0) if len(self.pins) else np.zeros(len(damage), bool)
        fixed = np.zeros(3 * self._packing.n_particles, bool)
        fixed[self.held] = True
        fixed[self.pins] = True
        return fixed

    def _search(self, damage, held, broken, everywhere):
        """Dofs to fix, beyond ``held``, for the free bodies the ``broken`` contacts leave
        (demfat.mechanisms; ``everywhere``: detached bodies searched in the whole packing, else
        only those the ``broken`` contacts, newly broken, cut off)."""
        from demfat.mechanisms import free_body_dofs

        if not len(broken):
            return np.zeros(0, np.int64)
        return free_body_dofs(self._packing, self._graph, self._kn, self._ks, damage, held,
                              broken, self._load, everywhere)

    def update(self, d, contacts, before):
        """After a change of ``contacts`` (from damage ``before``) to ``d``: new free bodies
        where they reached D = 1, or pins that no longer hold where a bond they may rest on
        healed. True if the pins changed (the stiffness is then to be factorised anew)."""
        if (self.pin_bonds[contacts] & (d[contacts] < 1.0)).any():  # search anew
            broken = np.flatnonzero(d >= 1.0)
            pins = self._searched.get(broken.tobytes())
            if pins is None:
                pins = self._search(d, self.held, broken, everywhere=True)
                if len(self._searched) >= SEARCHES_KEPT:
                    self._searched.pop(next(iter(self._searched)))
                self._searched[broken.tobytes()] = pins
        else:
            new = contacts[(d[contacts] >= 1.0) & (before < 1.0)]
            if not len(new):
                return False
            pins = np.union1d(self.pins, self._search(
                d, np.union1d(self.held, self.pins), new, everywhere=False))
        if np.array_equal(pins, self.pins):
            return False
        self.pins = pins
        return True
