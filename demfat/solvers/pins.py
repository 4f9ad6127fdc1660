"""The implicit solver's free-body pins: dofs fixed, beyond the specimen's constraints, so that
bodies the broken bonds cut loose do not make the stiffness singular (the searches are
``demfat.mechanisms``).

The pins of a factorisation are removed from K0 with the constraints. Those found later are
springs of stiffness k on their dofs S (``Reference.add_springs``), switched on and off
through the low-rank updates, so that a free body forming and vanishing within a step (a
tip's trials) costs no factorisation; a factorisation with them fixed is built in a worker
thread from the commit that leaves them, and replaces K0 some commits later
(``demfat.solvers.refold``). A spring does what fixing S does: with K N = 0 (the
bodies' zero-energy modes, N_S invertible by the choice of S) and N^T f = 0 (they carry no
load), (K + k E_S E_S^T) u = f projected on N gives N_S^T k u_S = 0, so u_S = 0 and
K u = f: the same forces, whatever k > 0.
"""

import numpy as np

from demfat.bond_graph import bond_graph

#: Searches remembered, the least recently used forgotten first (a tip whose trials go to
#: D = 1 and back repeats the same few within a step).
SEARCHES_KEPT = 64


class FreeBodies:
    """The pins (full dofs) at the current damage, beyond the specimen's ``held`` dofs; ``load``
    is the generalised load (N, N, N m / r); ``fixed_pins`` are those fixed in the solver's
    factorisation, the others its springs."""

    def __init__(self, packing, kn, ks, load, held, damage):
        self._packing, self._kn, self._ks, self._load = packing, kn, ks, load
        self.held = held
        self._graph = bond_graph(packing.contacts, packing.n_particles)
        self._searched = {}  # the searches' pins by what they depend on, the last used last
        self.pins = self._search(damage, held, np.flatnonzero(damage >= 1.0), everywhere=True)
        #: the pins fixed in the factorisation (removed from K0)
        self.fixed_pins = self.pins
        #: broken bonds the pins may rest on: those broken when the pins last changed
        self.pin_bonds = self._resting(damage)

    def _resting(self, damage):
        """The broken bonds at ``damage``, as a mask: those the pins, if any, may rest on."""
        return (damage >= 1.0) if len(self.pins) else np.zeros(len(damage), bool)

    def fixed(self, pins=None):
        """Mask of the full dofs fixed in a factorisation: held or ``pins`` (default
        ``fixed_pins``)."""
        fixed = np.zeros(3 * self._packing.n_particles, bool)
        fixed[self.held] = True
        fixed[self.fixed_pins if pins is None else pins] = True
        return fixed

    def springs(self):
        """The pins that are springs (not fixed in the factorisation), sorted full dofs."""
        return np.setdiff1d(self.pins, self.fixed_pins)

    def released(self):
        """True if a pin fixed in the factorisation no longer holds (it takes a new one)."""
        return not np.isin(self.fixed_pins, self.pins).all()

    def _search(self, damage, held, broken, everywhere):
        """Dofs to fix, beyond ``held``, for the free bodies the ``broken`` contacts leave
        (demfat.mechanisms; ``everywhere``: detached bodies searched in the whole packing, else
        only those the ``broken`` contacts, newly broken, cut off)."""
        from demfat.mechanisms import free_body_dofs

        if not len(broken):
            return np.zeros(0, np.int64)
        # The pins depend on which bonds are broken only (mechanisms.hinged_modes).
        every = b"" if everywhere else np.flatnonzero(damage >= 1.0).tobytes()  # = broken
        key = (everywhere, broken.tobytes(), every, held.tobytes())
        pins = self._searched.pop(key, None)
        if pins is None:
            pins = free_body_dofs(self._packing, self._graph, self._kn, self._ks, damage, held,
                                  broken, self._load, everywhere)
            if len(self._searched) >= SEARCHES_KEPT:
                self._searched.pop(next(iter(self._searched)))
        self._searched[key] = pins
        return pins

    def update(self, d, contacts, before):
        """After a change of ``contacts`` (from damage ``before``) to ``d``: new free bodies
        where they reached D = 1, or pins that no longer hold where a bond they may rest on
        healed. True if the pins changed (their springs are then to be set anew)."""
        if (self.pin_bonds[contacts] & (d[contacts] < 1.0)).any():  # search anew
            pins = self._search(d, self.held, np.flatnonzero(d >= 1.0), everywhere=True)
        else:
            new = contacts[(d[contacts] >= 1.0) & (before < 1.0)]
            if not len(new):
                return False
            pins = np.union1d(self.pins, self._search(
                d, np.union1d(self.held, self.pins), new, everywhere=False))
        if np.array_equal(pins, self.pins):
            return False
        self.pins = pins
        self.pin_bonds = self._resting(d)
        return True

    def restore(self, fixed_pins, pins, pin_bonds):
        """Back to the pins (fixed in the factorisation, all) and the broken bonds
        ``pin_bonds`` (ids) of a checkpoint."""
        self.fixed_pins = np.asarray(fixed_pins, np.int64)
        self.pins = np.asarray(pins, np.int64)
        self.pin_bonds = np.zeros(len(self.pin_bonds), bool)
        self.pin_bonds[np.asarray(pin_bonds, np.int64)] = True
