"""The implicit solver's factorisation with new free-body pins fixed, built on the second core
while the run goes on.

A free body found after the set-up is a spring in the low-rank updates (``demfat.solvers.pins``)
until a factorisation with its pins fixed replaces K0, which also empties the base. That
factorisation (assembly, ordering, numeric factorisation: about 2 s at 64,000 discs) runs in
a worker thread, started at the commit that leaves springs, at that commit's damage; the
solver goes on meanwhile with the springs, which are exact (``pins``). The new factorisation
replaces K0 at the ``LAG``-th commit after, where the changes since (the tips' bonds, newer
springs) enter its base as one batch. That commit is fixed by the count, not by when the
thread ends, so the run's arithmetic does not depend on the machine's load: the same history
on every run, and after a resume (the checkpoint holds the pending factorisation's damage,
pins and count).
"""

import numpy as np

from demfat.interrupt import Background
from demfat.solvers.active import ActiveUpdate, Field
from demfat.solvers.checkpoint import enter_base
from demfat.solvers.low_rank import Base
from demfat.solvers.reference import Reference

#: Commits between the start of a factorisation and its use: on the 64,000-disc random plate
#: of benchmarks/cracks.py the factorisation is then mostly done when due (docs/cracks.md,
#: "Performance").
LAG = 32


class PendingRefold:
    """K(damage) with the specimen's constraints and ``pins`` fixed, factorised in a worker
    thread (``Reference``), to replace the solver's K0 after ``commits`` more commits."""

    def __init__(self, solver, pins, damage, commits):
        self.pins = np.asarray(pins, np.int64)
        self.damage = np.array(damage, float)
        self.commits = int(commits)
        self._work = Background(reference, solver, solver._bodies.fixed(self.pins),
                                self.damage, name="demfat-refold")

    def result(self):
        """The Reference, once the thread has built it (its exception, if any, raised)."""
        return self._work.result()


def reference(solver, fixed, damage):
    """K(damage) of the solver's specimen with the dofs of the mask ``fixed`` removed,
    factorised (``Reference``)."""
    return Reference(solver._packing, solver._kn, solver._ks, solver._load, solver._measure,
                     fixed, damage)


def start_refold(solver):
    """At a commit: where pins are springs and no factorisation is under way, start one at the
    committed damage with every pin fixed."""
    if solver._pending is None and len(solver._bodies.springs()):
        solver._pending = PendingRefold(solver, solver._bodies.pins,
                                        solver._d[:solver._m], LAG)


def install(solver, ref):
    """``ref`` becomes the solver's factorisation: the base of the updates starts empty at its
    damage, with no spring."""
    solver._springs = {}
    solver._ref = ref
    solver._d = ref.d0.copy()
    solver._base = Base(ref)
    solver._active = ActiveUpdate(ref, solver._base)
    solver._field = Field(ref, solver._base, solver._active)


def take_refold(solver):
    """At a commit, before the damage changes enter the base: where a pending factorisation is
    due, install it, fix its pins, put springs on the newer ones, and move every contact
    whose damage differs from its own into its base as one batch (as a resume rebuilds a
    base: through the active update's capacitance data, not its solve, whose determinant
    over so many contacts says nothing); the commit then factorises the base. A
    factorisation whose pins no longer all hold (a bond they rested on restored) is dropped:
    the commit starts another."""
    pending = solver._pending
    if pending is None:
        return
    pending.commits -= 1
    if pending.commits > 0:
        return
    solver._pending = None
    if not np.isin(pending.pins, solver._bodies.pins).all():
        return
    ref = pending.result()
    damage = solver._d[:solver._m].copy()
    solver._bodies.fixed_pins = pending.pins
    solver._refolded = True
    install(solver, ref)
    solver._d[:solver._m] = damage
    changed = np.flatnonzero(damage != solver._ref.d0[:solver._m]).tolist()
    changed += set_springs(solver).tolist()
    if changed:
        enter_base(solver._base, solver._active, changed)
    solver._state_changed()


def pending_state(solver):
    """The checkpoint's arrays of a pending factorisation (none where there is none)."""
    pending = solver._pending
    if pending is None:
        return {}
    return dict(pending_damage=pending.damage.copy(), pending_pins=pending.pins.copy(),
                pending_commits=np.array([pending.commits], np.int64))


def restore_pending(solver, state):
    """The pending factorisation of a checkpoint, started again (the same inputs give the
    same factorisation)."""
    solver._pending = None
    if "pending_damage" in state:
        solver._pending = PendingRefold(solver, state["pending_pins"], state["pending_damage"],
                                        int(np.asarray(state["pending_commits"])[0]))


def set_springs(solver):
    """The springs on the pins that are not fixed in K0 on (D = 1), the others off: the
    ids of those changed (``demfat.solvers.pins``)."""
    on = solver._bodies.springs().tolist()
    add_springs(solver, [dof for dof in on if dof not in solver._springs])
    on = set(on)
    changed = []
    for dof, c in solver._springs.items():
        value = 1.0 if dof in on else 0.0
        if solver._d[c] != value:
            solver._d[c] = value
            changed.append(c)
    return np.array(changed, np.int64)


def add_springs(solver, dofs):
    """New springs (off) on the full dofs ``dofs``, in order."""
    if not len(dofs):
        return
    ids = solver._ref.add_springs(dofs, solver._spring_k)
    solver._springs.update(zip(dofs, ids.tolist()))
    off = np.zeros(len(dofs))
    solver._d = np.concatenate([solver._d, off])
    solver._base.damage = np.concatenate([solver._base.damage, off])
