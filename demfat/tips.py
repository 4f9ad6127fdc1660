"""The state of every crack tip (Sec. 3.2), its crack length, and the start of a contact.

Each tip holds its contact, damage D, sub-particle extension a_c, the last two states (delta,
F) of its contact and the p and G of its last step. The arrays a step changes live in one
(11, n_tips) array, ``state``, that the compiled steps (``demfat.stepping``) update in place
through the same kernels the step-by-step path uses. Rows of ``state``:

    0 delta_prev, 1 F_prev, 2 delta, 3 F, 4 k0, 5 da_c of the last step, 6 a_c, 7 D,
    8 stale (1: the last pair of states was disturbed by a change elsewhere), 9 p, 10 G.

The crack length of a tip is measured geometrically (docs/model.md): a = a0 + the l_c of the
bonds it broke + a_c, where l_c is a bond's facet projected on the tip's crack direction e
(``demfat.cracks.projected_length``). e follows the path: the chord from the contact point of
the bond broken ``SMOOTHING`` bonds before the tip to the tip contact's point
(``TipState.direction_of``), the path being the tip's initial crack's bonds then the bonds it
broke.
"""

import math

import numpy as np

from demfat.contact import tip_state
from demfat.cracks import projected_length
from demfat.damage import damage_from_crack, first_extension

N_STATE = 11
#: Broken bonds the crack direction is smoothed over. One bond's chord scatters by the
#: contact angles of the packing (+-30 degrees on a hexagonal zigzag); a chord over three
#: (about 3 mean diameters) averages that out and still turns within the 3 diameters over
#: which a kink is measured (MTS kink, docs/cracks.md).
SMOOTHING = 3


class _Row:
    """A named row of ``TipState.state``, read as a view and assigned in place."""

    def __init__(self, index):
        self.index = index

    def __get__(self, obj, owner=None):
        return obj.state[self.index]

    def __set__(self, obj, value):
        obj.state[self.index] = value


class TipState:
    """Per-tip arrays of the loop; ``counters`` is [N, steps, steps on the current contact of
    each tip], the layout the compiled steps share."""

    prev_delta, prev_force, delta, force, k0 = (_Row(i) for i in range(5))
    da_c, a_c, D, stale, p, g = (_Row(i) for i in range(5, 11))

    def __init__(self, specimen, n_start=0.0):
        self.sp = specimen
        n = specimen.n_tips
        self.tips = specimen.tips.astype(np.int64).copy()
        self.state = np.zeros((N_STATE, n))
        self.state[9:] = np.nan
        self.counters = np.zeros(2 + n)
        self.counters[0] = n_start
        self.directions = np.asarray(specimen.directions, float).reshape(n, 2).copy()
        self.facet_length = specimen.packing.facet_length
        self.points = specimen.packing.contact_points  #: m, of every contact
        self.a0 = np.broadcast_to(np.asarray(specimen.a0, float), n).copy()
        self.base = self.a0.copy()  #: a0 + l_c of the broken bonds, m
        self.paths = [[] for _ in range(n)]  #: bonds broken by each tip, in order
        self.ell = self.extension(np.arange(n))  #: l_c of each tip contact, m
        self.lengths = [[] for _ in range(n)]  #: their l_c
        self.contact_steps = [[] for _ in range(n)]
        self.fresh = np.zeros(n, np.bool_)  # tips on their first step of a contact
        self.p_init, self.g_init = np.full(n, np.nan), np.full(n, np.nan)
        self.p_secant, self.g_secant = np.full(n, np.nan), np.full(n, np.nan)
        a_c0 = specimen.initial_a_c
        self.partial = np.zeros(n, np.bool_) if a_c0 is None else np.asarray(a_c0) > 0
        self.d_init = np.zeros(n)
        self.initial_tip = {}

    n_cycles = property(lambda self: float(self.counters[0]))
    steps = property(lambda self: int(self.counters[1]))

    @property
    def steps_here(self):
        return self.counters[2:]

    def direction_of(self, k):
        """Crack direction e of tip k: the unit chord from the contact point of the bond
        ``SMOOTHING`` bonds back on its path to the tip contact's point; the initial crack's
        direction while the path is empty, or the tip contact's facet direction for a tip
        with no crack at all (initiation, where only |t . e| matters)."""
        path = self.path_of(k)
        points = self.points
        if len(path):
            chord = points[self.tips[k]] - points[path[max(len(path) - SMOOTHING, 0)]]
            length = float(np.hypot(*chord))
            if length > 0:
                self.directions[k] = chord / length
        return self.directions[k]

    def path_of(self, k):
        """Bonds on tip k's path: its initial crack's, in order, then those it broke."""
        initial = self.sp.initial_paths[k] if len(self.sp.initial_paths) > k else ()
        return list(initial) + self.paths[k]

    def extension(self, ks):
        """l_c of the current contact of tips ``ks``, m."""
        c = self.tips[ks]
        e = np.array([self.direction_of(k) for k in ks]).reshape(-1, 2)
        return projected_length(self.facet_length[c], self.sp.packing.normals[c], e)

    def a_tip(self):
        """Crack length of each tip, a0 + sum of broken l_c + a_c, m."""
        return self.base + self.a_c

    def a_rel(self):
        return float(self.a_tip().mean() / self.sp.ref_length)

    def measure(self, solver, damage=None):
        """(F, delta, k0) of every tip contact (Eq. 1-7) at the solver's equilibrium, with the
        tips' damage ``damage`` (default: the current D)."""
        t = self.tips
        dn, ds = solver.tip_displacements(t)
        damage = self.D if damage is None else damage
        c = np.ascontiguousarray  # one array layout: tip_state compiled once
        return tip_state(c(dn), c(ds), self.sp.kn[t], self.sp.ks[t], c(damage, float))

    def close(self, ends):
        """Record the contacts of tips ``ends`` (boolean), which reached D = 1."""
        for k in np.flatnonzero(ends):
            self.paths[k].append(int(self.tips[k]))
            self.lengths[k].append(float(self.ell[k]))
            self.contact_steps[k].append(int(self.steps_here[k]))
        self.steps_here[ends] = 0

    def extend(self, ends):
        """The cracks of tips ``ends`` gain the l_c of their broken contacts (a_c = 0 again)."""
        for k in np.flatnonzero(ends):
            # fsum: n bonds of one l_c add exactly n l_c, as a0 + n d on the square lattice.
            self.base[k] = self.a0[k] + math.fsum(self.lengths[k])
        self.a_c[ends] = 0.0

    def move(self, k, contact):
        """Tip k takes ``contact`` (intact) as its new contact."""
        self.tips[k] = contact
        self.ell[k] = self.extension([k])[0]
        self.D[k] = 0.0


def init_partial(tips, solver, d1):
    """Put the partly cracked tips at their initial state, so that the first row of the history
    is the initial crack at N = N0.

    The damage is Eq. 13 at a_c0 with the given p (the paper: 2.85), or with the model's own p
    when none is given. As in the start of Sec. 3.2, the model's p, measured between the
    intact contact and that damage, then places the damage on the contact's own Eq. 12:
    a_c = l_c D / (1 + p (1 - D)). This equals a_c0 when p is the model's; with another p the
    two differ slightly, and starting from a_c0 instead would put the tip off its own Eq. 13
    curve, so that every later step's G = U_c / (w da_c) would be biased.
    """
    sp, k = tips.sp, tips.partial
    ell = tips.ell[k]
    a_c0 = np.asarray(sp.initial_a_c, float)[k]
    given = np.isfinite(sp.initial_p)
    force0, delta0, k0 = tips.measure(solver)
    trial = np.zeros(len(tips.tips))
    trial[k] = damage_from_crack(a_c0 / ell, sp.initial_p) if given else d1
    solver.set_damage(tips.tips, trial)
    force, delta, _ = tips.measure(solver, trial)
    p_model = (-k0 * (delta - delta0) / (force - force0))[k]
    p = np.full(k.sum(), sp.initial_p) if given else p_model
    tips.d_init[k] = damage_from_crack(a_c0 / ell, p)
    tips.D[k] = tips.d_init[k]
    tips.a_c[k] = first_extension(tips.d_init[k], p_model, ell)
    solver.set_damage(tips.tips, tips.D)
    tips.initial_tip = dict(a_c0=float(a_c0[0]), p=float(p[0]),
                            p_source="given" if given else "measured",
                            D=float(tips.d_init[k][0]), p_model=float(p_model[0]),
                            a_c=float(tips.a_c[k][0]))


def start_contacts(tips, solver, new, d1):
    """Sec. 3.2 initialisation of the tips ``new`` (boolean mask), all at D = 0: record
    (delta_0, F_0), impose D_1, solve, p from the two points and a_c1 from Eq. 12. A partly
    cracked initial tip takes its initial damage in place of D_1 (``init_partial``)."""
    pre = new & tips.partial
    if pre.any():
        intact = np.where(pre, 0.0, tips.D)
        solver.set_damage(tips.tips, intact)
        tips.force, tips.delta, tips.k0 = tips.measure(solver, intact)
    force0, delta0 = tips.force[new].copy(), tips.delta[new].copy()
    d_start = np.where(pre, tips.d_init, d1)[new]
    tips.D[new] = d_start
    solver.set_damage(tips.tips[new], d_start)
    force, delta, k0 = tips.measure(solver)
    p1 = -k0[new] * (delta[new] - delta0) / (force[new] - force0)
    tips.a_c[new] = first_extension(d_start, p1, tips.ell[new])
    tips.partial &= ~new
    tips.da_c[new] = tips.a_c[new]
    # The same first G as Sec. 3.2 (a)-(c) will compute from these two points.
    tips.fresh[new] = True
    tips.p_init[new] = p1
    tips.g_init[new] = 0.5 * np.abs(delta0 * force[new] - delta[new] * force0) / (
        tips.sp.thickness * tips.a_c[new])
    tips.prev_delta[new], tips.prev_force[new] = delta0, force0
    tips.stale = ~new  # the other tips moved without a change of their own damage
    tips.delta, tips.force, tips.k0 = delta, force, k0
