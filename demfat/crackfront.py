"""Where the cracks are: which crack owns each broken bond, the events that end a tip
(coalescence, through), initiation of a tip inside a box, and the crack paths as polylines.

A crack is the union of the facets of its broken bonds. Two cracks *coalesce* when a facet a
tip has just broken shares an end point with a broken facet of another crack: their cells
meet there, so the two sets of faces form one connected crack. They coalesce too when a
tip's contact within the search radius of another crack's faces can no longer shed load: the
ligament between the two cracks then fails at once. A tip runs *through* when the
bond it has just broken holds a particle of the free boundary (centre within one mean
diameter of the outline) at least two mean diameters from where the tip started.
"""

from dataclasses import dataclass

import numpy as np

#: Facet end points closer than this (mean diameters) are one point (round-off of the cells).
VERTEX_TOLERANCE = 1e-6
#: A tip that started this close to the boundary (mean diameters) is not through there.
THROUGH_CLEARANCE = 2.0


@dataclass(frozen=True)
class Event:
    """Something that ended a tip: ``kind`` "coalescence" or "through" at cycle count N."""

    n_cycles: float
    kind: str
    tip: int
    crack: int
    other: int  #: the crack it joined (coalescence), -1 otherwise
    contact: int  #: the bond whose breaking caused it
    point: tuple  #: (x, y) of that bond's contact point, m


class CrackFronts:
    """Ownership of the broken bonds and the events of the tips."""

    def __init__(self, specimen, search):
        pk = specimen.packing
        self.sp, self.search = specimen, search
        n = specimen.n_tips
        self.tip_crack = (np.arange(n) if specimen.tip_crack is None
                          else np.asarray(specimen.tip_crack, np.int64))
        self.owner = np.full(pk.n_contacts, -1, np.int64)
        for k, path in enumerate(specimen.initial_paths):
            self.owner[np.asarray(path, np.int64)] = self.tip_crack[k]
        self.points = search.points
        self.tol = VERTEX_TOLERANCE * pk.mean_diameter
        x0, y0 = (pk.positions - pk.radii[:, None]).min(axis=0)
        x1, y1 = (pk.positions + pk.radii[:, None]).max(axis=0)
        d = pk.mean_diameter
        x, y = pk.positions[:, 0], pk.positions[:, 1]
        self.boundary = (x - x0 < d) | (x1 - x < d) | (y - y0 < d) | (y1 - y < d)
        self.starts = self.points[np.asarray(specimen.tips, np.int64)].copy()
        self.events = []

    def restart(self, k, contact):
        """Tip k starts at ``contact`` (initiation): its through clearance is counted from
        there."""
        self.starts[k] = self.points[contact]

    def broken(self, k, contact, n_cycles):
        """Record that tip k broke ``contact``; returns the Event it causes, or None."""
        crack, others = self._other_cracks(k, contact)
        self.owner[contact] = crack
        facet = self.sp.packing.facets[contact]
        for b in others:
            gap = np.linalg.norm(self.sp.packing.facets[b][:, None, :] - facet[None, :, :],
                                 axis=2)
            if gap.min() <= self.tol:
                return self._event(n_cycles, "coalescence", k, crack, int(self.owner[b]),
                                   contact)
        d = self.sp.packing.mean_diameter
        ends = self.sp.packing.contacts[contact]
        far = np.linalg.norm(self.points[contact] - self.starts[k]) > THROUGH_CLEARANCE * d
        if far and self.boundary[ends].any():
            return self._event(n_cycles, "through", k, crack, -1, contact)
        return None

    def ligament(self, k, contact, n_cycles):
        """Tip k's ``contact`` can no longer shed load, so the ligament it holds fails at once
        (final fracture). When a broken bond of another crack lies within the tip search
        radius of it, that ligament is the one between the two cracks, and its failure joins
        them: returns the coalescence Event (the other crack: that of the nearest such bond),
        or None."""
        crack, others = self._other_cracks(k, contact)
        if not len(others):
            return None
        gap = np.linalg.norm(self.points[others] - self.points[contact], axis=1)
        other = int(self.owner[others[np.argmin(gap)]])
        return self._event(n_cycles, "coalescence", k, crack, other, contact)

    def _other_cracks(self, k, contact):
        """Tip k's crack, and the broken bonds of other cracks within the tip search radius
        of ``contact``."""
        crack = int(self.tip_crack[k])
        near = self.search.near(contact)
        return crack, near[(self.owner[near] >= 0) & (self.owner[near] != crack)]

    def _event(self, n_cycles, kind, k, crack, other, contact):
        event = Event(float(n_cycles), kind, int(k), crack, other, int(contact),
                      tuple(float(v) for v in self.points[contact]))
        self.events.append(event)
        return event


def initiate(tips, solver, specimen):
    """Put each tip with an initiation box on the intact bond of largest tensile normal
    force k_n delta_n whose contact point lies in its box (Sec. 3.2's start then imposes
    D_1 on it); its crack direction is the bond's facet direction. Returns the tips moved."""
    boxes = specimen.initiation
    if boxes is None:
        return []
    points = tips.points
    damage = solver.damage()
    moved = []
    for k, box in enumerate(np.asarray(boxes, float)):
        if not np.all(np.isfinite(box)):
            continue
        x0, y0, x1, y1 = box
        inside = np.flatnonzero((points[:, 0] >= x0) & (points[:, 0] <= x1)
                                & (points[:, 1] >= y0) & (points[:, 1] <= y1)
                                & (damage == 0.0))
        inside = np.setdiff1d(inside, np.delete(tips.tips, k))
        if not len(inside):  # every bond of the box taken by another tip: keep the first
            continue
        dn, _ = solver.contact_displacements(inside)
        best = int(inside[np.argmax(specimen.kn[inside] * dn)])
        n = specimen.packing.normals[best]
        tips.directions[k] = (-n[1], n[0])
        tips.move(k, best)
        moved.append(k)
    return moved


def initiation_box_contacts(packing, box):
    """Bonds whose contact point lies in ``box`` = (x0, y0, x1, y1), m."""
    x0, y0, x1, y1 = box
    p = packing.contact_points
    return np.flatnonzero((p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0)
                          & (p[:, 1] <= y1))


def tip_polylines(specimen, paths):
    """Per tip, the (n, 2) polyline of its path, m: the contact points of its initial crack's
    bonds, then those of the bonds it broke, in order."""
    points = specimen.packing.contact_points
    lines = []
    for k, broken in enumerate(paths):
        initial = (list(specimen.initial_paths[k]) if len(specimen.initial_paths) > k
                   else [])
        lines.append(np.array([points[b] for b in initial + list(broken)]).reshape(-1, 2))
    return lines


def path_lengths(line, direction):
    """(projected, true) length of a polyline, m: its end minus its start on the unit initial
    ``direction``, and the sum of its pieces."""
    if len(line) < 2:
        return 0.0, 0.0
    projected = float((line[-1] - line[0]) @ np.asarray(direction, float))
    return projected, float(np.sum(np.linalg.norm(np.diff(line, axis=0), axis=1)))


EVENT_DTYPE = np.dtype([("N", "f8"), ("kind", "S16"), ("tip", "i8"), ("crack", "i8"),
                        ("other", "i8"), ("contact", "i8"), ("x", "f8"), ("y", "f8")])


def event_table(events):
    """The events as a structured array (the result's /events table)."""
    return np.array([(e.n_cycles, e.kind.encode(), e.tip, e.crack, e.other, e.contact,
                      *e.point) for e in events], EVENT_DTYPE).reshape(-1)


def crack_lines(specimen, paths):
    """Per crack, name -> (polyline (n, 2) in m, attributes): one tip's path, or for a crack
    with two tips the second tip's path reversed then the first's. The attributes give each
    tip's path length projected on its initial direction and its true length, m."""
    lines = tip_polylines(specimen, paths)
    owner = (np.arange(specimen.n_tips) if specimen.tip_crack is None
             else np.asarray(specimen.tip_crack))
    out = {}
    for c in np.unique(owner):
        ks = np.flatnonzero(owner == c)
        parts = [lines[ks[-1]][::-1]] + [lines[k] for k in ks[-2::-1]] if len(ks) > 1 \
            else [lines[ks[0]]]
        lengths = [path_lengths(lines[k], specimen.directions[k]) for k in ks]
        out[f"crack{int(c)}"] = (np.vstack(parts), dict(
            tips=ks, projected_length=[p for p, _ in lengths],
            path_length=[t for _, t in lengths]))
    return out
