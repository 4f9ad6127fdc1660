"""The next crack tip (Sec. 3.2, "Crack tips identification"), in any packing.

When a tip's contact breaks, the next tip is the intact contact of largest tensile normal
force whose contact point lies within ``SEARCH_RADIUS`` mean particle diameters of the broken
contact's point, leaving out the contacts behind the tip: those whose contact point lies on
the side of the broken contact the crack came from, a negative projection on the tip's crack
direction e (docs/cracks.md; without it a tip can walk back along its own faces). Contacts
sideways of the tip (projection 0) stay candidates, so a crack may turn by up to 90 degrees
in one contact. The candidates come from a slab of the contact points sorted by x (no
spatial index to build or import at start-up), then the exact distance.
"""

import numpy as np

#: Radius of the tip search, in mean particle diameters (Sec. 3.2: 4 d).
SEARCH_RADIUS = 4.0
#: Candidates whose force is within this (relative) of the largest tie: a symmetric specimen
#: makes exact ties, which round-off alone would otherwise decide.
TIE = 1e-9


class TipSearch:
    """Candidates for the next tip around a broken contact."""

    def __init__(self, specimen, radius=SEARCH_RADIUS):
        """``radius``: of the search, in mean diameters."""
        self.kn = specimen.kn
        self.points = specimen.packing.contact_points
        self.radius = radius * specimen.packing.mean_diameter * (1 + 1e-9)
        self.slack = 1e-9 * specimen.packing.mean_diameter  #: m, a sideways point's round-off
        self.by_x = np.argsort(self.points[:, 0], kind="stable")
        self.sorted_x = self.points[self.by_x, 0]

    def near(self, contact):
        """Contacts whose point lies within the search radius of ``contact``'s point."""
        centre = self.points[contact]
        lo = np.searchsorted(self.sorted_x, centre[0] - self.radius, side="left")
        hi = np.searchsorted(self.sorted_x, centre[0] + self.radius, side="right")
        slab = self.by_x[lo:hi]
        return slab[np.linalg.norm(self.points[slab] - centre, axis=1) <= self.radius]

    def next_tip(self, solver, damage, old, taken, direction=None):
        """Intact contact (D = 0, not in ``taken``) of largest tensile normal force
        k_n delta_n near contact ``old`` and not behind it along the unit crack ``direction``
        (None: any side); None when no candidate is in tension. Of candidates tied to ``TIE``
        (the two ends of a symmetric ligament) the one nearest ``old``."""
        near = self.near(old)
        cand = np.setdiff1d(near[damage[near] == 0.0], taken)
        if direction is not None and len(cand):
            ahead = (self.points[cand] - self.points[old]) @ np.asarray(direction, float)
            cand = cand[ahead >= -self.slack]
        if not len(cand):
            return None
        dn, _ = solver.contact_displacements(cand)
        fn = self.kn[cand] * dn
        top = float(fn.max())
        if not top > 0:
            return None
        tied = np.flatnonzero(fn >= top * (1 - TIE))
        distance = np.linalg.norm(self.points[cand[tied]] - self.points[old], axis=1)
        return int(cand[tied[np.argmin(distance)]])
