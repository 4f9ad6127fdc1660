"""The next crack tip (Sec. 3.2, "Crack tips identification"), in any packing.

When a tip's contact breaks, the next tip is chosen among the intact contacts in tension
whose contact point lies within ``SEARCH_RADIUS`` mean particle diameters of the broken
contact's point. Two rules (``[fatigue] tip_rule``):

* ``"force"``, Sec. 3.2 as written: the contact of largest tensile normal force;
* ``"energy"`` (the default): of the candidates whose tensile normal force is at least
  ``ENERGY_SHARE`` of the largest, the one whose complete break would release the most energy
  per unit crack extension, U_c / l_c (the solver's ``break_energy``; l_c the facet projected
  on the tip's crack direction, ``demfat.cracks``): the crack grows where the energy release
  rate is largest (Griffith; the maximum energy release rate criterion of Hussain, Pu &
  Underwood 1974, ASTM STP 560, 2-28). On the square and hex lattices both rules take the
  same contacts; on a random packing the contact of largest force can be one that sheds load
  to its neighbours as it softens and releases almost no energy (docs/cracks.md).

Both leave out the contacts behind the tip: those whose contact point lies on
the side of the broken contact the crack came from, a negative projection on the tip's crack
direction e (docs/cracks.md; without it a tip can walk back along its own faces). Contacts
sideways of the tip (projection 0) stay candidates, so a crack may turn by up to 90 degrees
in one contact. The candidates come from the 3 x 3 cells of a grid of the contact points
around the broken contact (binned once, by one sort), then the exact distance.

The crack grows continually (Sec. 3.2: the next contact is the one "in whose contact domain
the crack continually grew"): its faces are the broken facets, end to end. On a lattice the
facets of consecutive broken contacts share an end point; on a random packing the largest
force may lie a contact further on, and the contacts across the gap between two broken facets
then stay intact behind the tip and hold the faces together (bridges, docs/packings.md). So a
*bridge*, an intact contact whose centre-to-centre segment crosses the gap between two broken
facets of the tip's path near the tip (the path's facets in order along the crack direction,
each gap the segment between their nearest end points), is the next tip before any other: the
bridge the rule ranks first, unless the largest force of the bridges is less than
``BRIDGE_SHARE`` of the largest force ahead (such a bridge holds the faces with almost
nothing, and a tip on it sheds almost no energy while the other tips grow; docs/cracks.md).
"""

import numpy as np

from demfat.cracks import extension_length

#: The rules of the next-tip choice.
TIP_RULES = ("energy", "force")
#: Radius of the tip search, in mean particle diameters (Sec. 3.2: 4 d).
SEARCH_RADIUS = 4.0
#: Candidates whose score (force or energy rate) is within this (relative) of the largest
#: tie: a symmetric specimen makes exact ties, which round-off alone would otherwise decide.
TIE = 1e-9
#: The energy rule weighs the candidates whose force is at least this share of the largest.
ENERGY_SHARE = 0.5
#: A bridge is the next tip when its force is at least this share of the largest ahead.
BRIDGE_SHARE = 0.1


class TipSearch:
    """Candidates for the next tip around a broken contact."""

    def __init__(self, specimen, radius=SEARCH_RADIUS, rule="energy"):
        """``radius``: of the search, in mean diameters; ``rule``: one of ``TIP_RULES``."""
        if rule not in TIP_RULES:
            raise ValueError(f"tip rule must be one of {TIP_RULES}, not {rule!r}")
        self.kn, self.rule = specimen.kn, rule
        pk = self.packing = specimen.packing
        self.points = pk.contact_points
        half = 0.5 * pk.facet_length[:, None] * pk.tangents
        self.facet_ends = np.stack([self.points - half, self.points + half], 1)  #: (m, 2, 2)
        self.centres = pk.positions[pk.contacts]  #: (m, 2, 2) centres of each contact's discs
        self.radius = radius * specimen.packing.mean_diameter * (1 + 1e-9)
        self.slack = 1e-9 * specimen.packing.mean_diameter  #: m, a sideways point's round-off
        self.grid = ContactGrid(self.points, self.radius)
        self._memo = None  #: contact -> U_c (J) within ``next_tips``

    def near(self, contact):
        """Contacts whose point lies within the search radius of ``contact``'s point, in the
        order of x (``ContactGrid.near``)."""
        return self.grid.near(contact)

    def gaps(self, near, path, direction):
        """(start, end) points (g, 2) of the gaps between consecutive broken facets of
        ``path`` whose contact points lie in ``near``, the facets taken in order along the
        unit ``direction``; gaps shorter than the round-off slack are left out."""
        chain = np.intersect1d(np.asarray(path, np.int64), near)
        if len(chain) < 2:
            return np.empty((0, 2, 2))
        chain = chain[np.argsort(self.points[chain] @ direction, kind="stable")]
        a, b = self.facet_ends[chain[:-1]], self.facet_ends[chain[1:]]
        pairs = np.linalg.norm(a[:, :, None] - b[:, None, :], axis=3).reshape(-1, 4)
        pick = np.argmin(pairs, axis=1)
        rows = np.arange(len(chain) - 1)
        gap = np.stack([a[rows, pick // 2], b[rows, pick % 2]], 1)
        return gap[pairs[rows, pick] > self.slack]

    def bridges(self, cand, gaps):
        """The contacts of ``cand`` whose centre-to-centre segment crosses one of ``gaps``."""
        if not len(gaps) or not len(cand):
            return cand[:0]
        hit = segments_cross(self.centres[cand, 0][:, None], self.centres[cand, 1][:, None],
                             gaps[None, :, 0], gaps[None, :, 1])
        return cand[hit.any(axis=1)]

    def next_tip(self, solver, damage, old, taken, direction=None, path=()):
        """The intact contact (D = 0, not in ``taken``) near contact ``old`` and not behind it
        along the unit crack ``direction`` (None: any side) that the rule ranks first; None
        when no candidate is in tension. A bridge of the broken ``path`` (the tip's contacts,
        ``old`` last) comes first when the largest force of the bridges is at least
        ``BRIDGE_SHARE`` of the largest ahead. Of candidates tied to ``TIE`` (the two ends of
        a symmetric ligament) the one nearest ``old``. The energy rule needs the damage
        committed."""
        cand, bridges = self._candidates(damage, old, taken, direction, path)
        front, force = self._first(solver, cand, old, direction)
        bridge, bridge_force = self._first(solver, bridges, old, direction)
        if bridge is not None and bridge_force >= BRIDGE_SHARE * force:
            return bridge
        return front

    def next_tips(self, solver, damage, tips, moving, directions, paths):
        """``next_tip`` of the tips ``moving`` in turn (``tips``: every tip's contact; none
        takes another's, the new contacts of those moved before it included), with their
        ``directions`` and ``paths``: the new contacts, up to the first None. Under the
        energy rule every candidate of them all is weighed in one call of the solver's
        ``break_energy`` (the implicit solver: one batch of sparse solves)."""
        tips = np.array(tips, np.int64)
        self._memo = {}
        try:
            if self.rule == "energy" and len(moving):
                want = [self._weighed(solver, c)
                        for k, d, p in zip(moving, directions, paths)
                        for c in self._candidates(damage, int(tips[k]), np.delete(tips, k), d, p)]
                self._energies(solver, np.unique(np.concatenate(want)))
            out = []
            for k, d, p in zip(moving, directions, paths):
                out.append(self.next_tip(solver, damage, int(tips[k]), np.delete(tips, k), d, p))
                if out[-1] is None:
                    break
                tips[k] = out[-1]
            return out
        finally:
            self._memo = None

    def _candidates(self, damage, old, taken, direction, path):
        """The intact contacts near ``old`` not in ``taken`` and not behind it, and of them
        the bridges of ``path`` (``next_tip``)."""
        near = self.near(old)
        cand = np.setdiff1d(near[damage[near] == 0.0], taken)
        bridges = cand[:0]
        if direction is not None and len(path) > 1:
            bridges = self.bridges(cand, self.gaps(near, path, np.asarray(direction, float)))
        if direction is not None and len(cand):
            ahead = (self.points[cand] - self.points[old]) @ np.asarray(direction, float)
            cand = cand[ahead >= -self.slack]
        return cand, bridges

    def _tension(self, solver, cand):
        """Normal forces k_n delta_n (N) of the (non-empty) ``cand`` and the largest."""
        score = self.kn[cand] * solver.contact_displacements(cand)[0]
        return score, float(score.max())

    def _weighed(self, solver, cand):
        """The contacts of ``cand`` whose tensile normal force is at least ``ENERGY_SHARE``
        of the largest: those the energy rule weighs."""
        if not len(cand):
            return cand
        score, top = self._tension(solver, cand)
        return cand[score >= ENERGY_SHARE * top] if top > 0 else cand[:0]

    def _first(self, solver, cand, old, direction):
        """The contact of ``cand`` the rule ranks first (ties: nearest ``old``) and the
        largest tensile normal force k_n delta_n of ``cand`` (N); (None, 0) when none is in
        tension."""
        if not len(cand):
            return None, 0.0
        score, top = self._tension(solver, cand)
        if not top > 0:
            return None, 0.0
        if self.rule == "energy":
            cand = cand[score >= ENERGY_SHARE * top]
            score = self.release_rates(solver, cand, direction)
        best = float(score.max())
        tied = np.flatnonzero(score >= best * (1 - TIE))
        distance = np.linalg.norm(self.points[cand[tied]] - self.points[old], axis=1)
        return int(cand[tied[np.argmin(distance)]]), top

    def release_rates(self, solver, cand, direction):
        """U_c / l_c (J/m) of ``cand``: the energy each one's complete break would release
        per unit crack extension along the unit ``direction`` (None: its facet length)."""
        energy = self._energies(solver, cand)
        if direction is None:
            return energy / self.packing.facet_length[cand]
        return energy / extension_length(self.packing, cand, np.asarray(direction, float))

    def _energies(self, solver, cand):
        """The solver's ``break_energy`` of ``cand``; within ``next_tips``, each contact's
        once."""
        memo = self._memo
        if memo is None:
            return solver.break_energy(cand)
        new = [c for c in cand.tolist() if c not in memo]
        if new:
            memo.update(zip(new, solver.break_energy(np.array(new, np.int64)).tolist()))
        return np.array([memo[c] for c in cand.tolist()], float)


def segments_cross(p, q, a, b):
    """Whether the segments p-q and a-b (points (..., 2), broadcast) cross strictly: each
    one's ends lie on opposite sides of the other's line."""
    def side(o, u, v):
        return np.sign((u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1])
                       - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0]))

    return (side(p, q, a) * side(p, q, b) < 0) & (side(a, b, p) * side(a, b, q) < 0)


class ContactGrid:
    """The contact points binned on square cells a little wider than a radius (CSR over the
    cells, each cell's contacts in the order of x), so that the contacts within the radius of
    a point are found among the 3 x 3 cells around it, not among all."""

    def __init__(self, points, radius):
        """``points`` (m, 2) and ``radius`` in m."""
        self.points, self.radius = points, radius
        self.rank = np.empty(len(points), np.int64)  #: position of each contact in x order
        self.rank[np.argsort(points[:, 0], kind="stable")] = np.arange(len(points))
        self.cell = 1.001 * radius
        self.origin = points.min(axis=0) if len(points) else np.zeros(2)
        ij = np.floor((points - self.origin) / self.cell).astype(np.int64)
        self.shape = tuple(int(v) + 1 for v in (ij.max(axis=0) if len(points) else (0, 0)))
        key = ij[:, 0] * self.shape[1] + ij[:, 1]
        self.by_cell = np.lexsort((self.rank, key))
        self.cell_start = np.searchsorted(key[self.by_cell],
                                          np.arange(self.shape[0] * self.shape[1] + 1))

    def near(self, contact):
        """Contacts whose point lies within the radius of ``contact``'s point, in the order of
        x (the test on x alone kept as well: at the radius it decides as the exact distance's
        rounding may not)."""
        centre = self.points[contact]
        i, j = np.floor((centre - self.origin) / self.cell).astype(np.int64)
        rows = range(max(i - 1, 0), min(i + 2, self.shape[0]))
        cols = max(j - 1, 0), min(j + 2, self.shape[1])
        cand = np.concatenate([self.by_cell[self.cell_start[r * self.shape[1] + cols[0]]:
                                            self.cell_start[r * self.shape[1] + cols[1]]]
                               for r in rows])
        x = self.points[cand, 0]
        keep = ((x >= centre[0] - self.radius) & (x <= centre[0] + self.radius)
                & (np.linalg.norm(self.points[cand] - centre, axis=1) <= self.radius))
        cand = cand[keep]
        return cand[np.argsort(self.rank[cand])]
