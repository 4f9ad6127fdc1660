"""Initial cracks as segments, and the crack extension a bond stands for.

Everything here works on a packing's arrays alone (centres, contacts, normals, facets), so
one rule serves every packing.

A bond is *crossed* by a straight crack when its centre-to-centre segment crosses the crack's
line between the crack's start and its end. A bond's extension length is its facet projected
on the crack direction e (docs/model.md), l_c = facet_length |t . e|, t = (-n_y, n_x) the facet's
direction: a straight crack of projected length L then crosses bonds whose l_c sum to L in
any packing, and G per unit l_c is G per unit macroscopic length (K^2/E).
"""

import math
from dataclasses import dataclass

import numpy as np

#: l_c is rounded to this (m, one femtometre): a facet computed from its end points' coordinates
#: carries their round-off (d + 1 ulp on the square lattice), and a crack length that lands
#: exactly on a stop limit must not depend on it.
LENGTH_QUANTUM_DIGITS = 15
#: Smallest |t . e| of a bond's facet on the crack direction: a bond whose facet runs nearly
#: along the crack (it opens sideways, a kink of 60 degrees or more) still counts half its
#: facet, so that Eq. 12-14 keep a length to divide by.
MIN_PROJECTION = 0.5


def projected_length(facet_length, normals, direction) -> np.ndarray:
    """l_c = facet_length max(|t . e|, MIN_PROJECTION), t = (-n_y, n_x), for crack
    directions ``direction`` (unit vectors, (2,) or one per contact), m, to the nearest
    femtometre."""
    e = np.broadcast_to(np.asarray(direction, float), normals.shape)
    projection = np.abs(-normals[:, 1] * e[:, 0] + normals[:, 0] * e[:, 1])  # |t . e|
    ell = facet_length * np.maximum(projection, MIN_PROJECTION)
    return np.round(ell, LENGTH_QUANTUM_DIGITS)


def extension_length(packing, contacts, direction) -> np.ndarray:
    """l_c of ``contacts`` of ``packing`` (``projected_length``), m."""
    contacts = np.asarray(contacts, np.int64)
    return projected_length(packing.facet_length[contacts], packing.normals[contacts],
                            direction)


def crossings(packing, start, direction):
    """Bonds crossed by the ray from ``start`` along the unit ``direction``, and the distance
    s (m) from ``start`` at which the ray crosses each, sorted by s.

    Sides are taken against the crack line's normal oriented to +y (or +x for a vertical
    line), a centre on the line counting on the positive side: mirror-image cracks then
    select mirror-image bonds, and a bond lying along the line is not crossed.
    """
    e = np.asarray(direction, float)
    normal = np.array([-e[1], e[0]])
    if normal[1] < 0 or (normal[1] == 0 and normal[0] < 0):
        normal = -normal
    x = packing.positions - np.asarray(start, float)
    side = x @ normal
    # A centre on the line (a row of a hexagonal packing) is taken a billionth of a radius on
    # the positive side: its bonds to the negative side then cross just short of it, in the
    # order of their other ends, instead of all at the centre, where equal s would leave a
    # tip's choice to the bond numbering (mirror-image cracks with different tips).
    tiny = 1e-9 * float(packing.radii.mean())
    side = np.where(np.abs(side) <= tiny, tiny, side)
    sp, sq = side[packing.contacts[:, 0]], side[packing.contacts[:, 1]]
    hit = np.flatnonzero(((sp < 0) & (sq >= 0)) | ((sq < 0) & (sp >= 0)))
    p, q = packing.contacts[hit, 0], packing.contacts[hit, 1]
    f = (sp[hit] / (sp[hit] - sq[hit]))[:, None]
    s = ((1 - f) * x[p] + f * x[q]) @ e
    ahead = s >= 0
    hit, s = hit[ahead], s[ahead]
    order = np.argsort(s, kind="stable")
    return hit[order], s[order]


@dataclass(frozen=True)
class InitialCrack:
    """What a crack segment does to a packing."""

    broken: np.ndarray  #: bonds broken (D = 1), in order from the crack's start
    tip: int  #: the intact bond at the crack's end
    direction: np.ndarray  #: (2,) unit crack direction e
    a0: float  #: distance from the segment's start to the crack front (the far end of the
    #: last broken facet along e): the bond-free stretch before the first facet plus the
    #: broken bonds' l_c, m
    a_c0: float  #: the crack's length beyond them, inside the tip bond (partial crack), m


def segment_crack(packing, start, end, partial=False) -> InitialCrack:
    """The initial crack of the segment ``start`` -> ``end``.

    Without ``partial`` the bonds the segment crosses are broken and the tip is the intact
    bond crossed by its forward extension nearest the segment's end. With ``partial`` the
    bonds crossed are broken as long as their facets, end to end along e, fit in the
    segment's length L, and the rest, L - a0, is the extension a_c0 of the next crossed bond,
    the tip (the beam's a0 = n d + a_c0 of Sec. 4.2); a rest below 1e-9 l_c counts as none.
    """
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = float(np.hypot(*(end - start)))
    if not length > 0:
        raise ValueError("a crack segment needs two distinct end points")
    e = (end - start) / length
    bonds, s = crossings(packing, start, e)
    if not len(bonds):
        raise ValueError("the crack segment crosses no bond")
    ell = extension_length(packing, bonds, e)
    # Where the first crossed facet begins, seen along e: the stretch from the segment's
    # start (an edge) to it holds no bond and counts as crack.
    offset = float(np.round(s[0] - 0.5 * ell[0], LENGTH_QUANTUM_DIGITS))
    if partial:
        total = offset + np.cumsum(ell)
        n = int(np.sum(total <= length + 1e-9 * ell))
    else:
        n = int(np.sum(s <= length))
    if n >= len(bonds):
        raise ValueError("the crack segment leaves no intact bond ahead of its end")
    # fsum is correctly rounded: n bonds of one l_c give exactly n l_c.
    a0 = offset + math.fsum(ell[:n])
    a_c0 = length - a0 if partial else 0.0
    if a_c0 < 1e-9 * ell[n]:
        a_c0 = 0.0
    return InitialCrack(bonds[:n], int(bonds[n]), e, a0, a_c0)
