"""What the implicit solver carries between steps, as arrays (docs/results.md, /state), and the
rebuild of its low-rank base from them for ``--resume``."""

import numpy as np


def checkpoint(damage, base, active, bodies, spring_dofs, reference=None):
    """The damage, the committed damage (of the contacts, then of the pins' springs), the
    base's contacts in the batches they entered, the ``active`` contacts in their order; the
    free ``bodies``' pins (those fixed in the factorisation, all), the broken bonds they rest
    on and the dofs of the springs; and the ``reference`` damage of the factorisation where
    it is not the initial one."""
    state = dict(damage=damage.copy(), damage_base=base.damage.copy(),
                 base_ids=np.array(base.ids, np.int64),
                 base_batches=np.array(base.batches, np.int64),
                 active=np.fromiter(active, np.int64, len(active)),
                 fixed_pins=bodies.fixed_pins.copy(), pins=bodies.pins.copy(),
                 pin_bonds=np.flatnonzero(bodies.pin_bonds),
                 spring_dofs=np.array(spring_dofs, np.int64))
    if reference is not None:
        state["reference_damage"] = np.array(reference, float)
    return state


def rebuild_base(base, update, state):
    """Fill an empty ``base`` from a ``checkpoint``: each batch enters it as it did (through
    the active ``update``), so G0 is that of the run that was checkpointed, bit for bit; the
    committed damage is the checkpoint's (the base is then to be factorised)."""
    if base.ids:
        raise ValueError("restore needs a solver with nothing committed")
    ids, start = np.asarray(state["base_ids"], np.int64).tolist(), 0
    for size in np.asarray(state["base_batches"], np.int64).tolist():
        enter_base(base, update, ids[start:start + size])
        start += size
    base.damage = np.array(state["damage_base"], float)


def enter_base(base, update, batch):
    """The contacts ``batch`` into ``base`` as one batch, through the active ``update``'s
    capacitance data (G_a, P; not its solve), which is left empty."""
    update.reset(dict.fromkeys(batch))
    update.prepare()
    base.extend(batch, range(len(batch)), update)
    update.reset({})
