"""The ASTM E647 specimens, middle-crack tension M(T) and compact tension C(T), and the
single-edge-cracked plate (SENT), with their LEFM stress intensities; the user's own
polygons are in demfat.polygon. All are built on any packing from its arrays alone.

M(T): a plate W x h under the stress sigma on its top and bottom edges (as the plate of
Sec. 4.1), with a central crack of half-length a along mid-height, two tips growing
outwards; a_rel = 2a/W.

C(T) (ASTM E647, Fig. A1.1 proportions): overall width 1.25 W and height 1.2 W; the load line
0.25 W from the front face; two pin holes of diameter 0.25 W on the load line, centred
0.275 W above and below the crack line at mid-height; the notch runs from the front face
along the crack line to a (measured from the load line), a_rel = a/W. The particles whose
centre lies inside a hole are removed. A hole's boundary particles are those that had a bond
to a removed one; the upper pin pulls the upper half of the upper hole's boundary (centres
above the hole's centre) up, the lower pin the lower half of the lower hole down, each
particle's share in proportion to cos(angle from the load direction), the bearing pressure
of a pin in its hole, and the resultant moved onto the load line (``layer_forces``), so the
two pin loads +-P are self-equilibrated and form no couple. The constraints (u_x, u_y of the
back-face particle on the crack line, u_y of the one 0.1 W in front of it) then carry no
reaction. delta_bar is the load-line opening, the pin forces' work-conjugate:
sum f_i u_i / P.
"""

from dataclasses import replace

import numpy as np

from demfat.case import CaseError
from demfat.packing import Packing
from demfat.specimen import (Specimen, _constraints, _cracks, layer_forces, nearest,
                             outline, tension)
from demfat.theory import ct_k, mt_k, sent_k

#: C(T) proportions of ASTM E647 (Fig. A1.1), as fractions of W.
CT_LOAD_LINE, CT_HOLE_OFFSET, CT_HOLE_RADIUS = 0.25, 0.275, 0.125

#: Where each K solution holds, in a_rel, and its source.
K_SOLUTIONS = {
    "sent": (0.0, 1.0, "SENT, K of Tada, Paris and Irwin (2000), p. 52 (0.5 % for any a/W)"),
    "mt": (0.0, 0.95, "M(T), K = sigma sqrt(pi a sec(pi a / W)), Feddersen (1966), ASTM E647 "
                      "(2a/W < 0.95)"),
    "ct": (0.2, 1.0, "C(T), K = P / (B sqrt(W)) f(a/W) of ASTM E647 (a/W >= 0.2)"),
}


def k_solution(case):
    """The key of ``K_SOLUTIONS`` for a case: "sent", "mt", "ct", or None (the DENT plate
    and the beam have their own, the polygon none)."""
    sp = case.specimen
    if sp.kind == "plate":
        return "sent" if sp.crack_edges == "single" else None
    return sp.kind if sp.kind in ("mt", "ct") else None


def stress_intensity(case, a):
    """K (Pa m^0.5) of the case's K solution at crack lengths ``a`` (m: the SENT's edge
    crack, M(T)'s half-length, C(T)'s length from the load line)."""
    sp, key = case.specimen, k_solution(case)
    if key == "sent":
        return sent_k(a, sp.width, case.loading.sigma)
    if key == "mt":
        return mt_k(a, sp.width, case.loading.sigma)
    if key == "ct":
        return ct_k(a, sp.width, sp.thickness, case.loading.force)
    raise ValueError(f"no K solution here for kind {sp.kind!r}")


def validity_note(case, a_rel_lo=None, a_rel_hi=None) -> str:
    """A one-line warning where a_rel from a0 to a_rel_max (or the range given) leaves the
    range of the case's K solution; '' when inside or without one."""
    key = k_solution(case)
    if key is None:
        return ""
    lo, hi, name = K_SOLUTIONS[key]
    a_lo = case.a0_rel if a_rel_lo is None else a_rel_lo
    a_hi = case.fatigue.a_rel_max if a_rel_hi is None else a_rel_hi
    if lo <= a_lo and a_hi <= hi:
        return ""
    return (f"{case.source}: warning: {case.a_rel_name} from {a_lo:.3g} to {a_hi:.3g} leaves "
            f"[{lo:g}, {hi:g}], where the K solution holds ({name}); the theory is "
            "extrapolated there")


def subset(packing: Packing, keep):
    """The packing of the particles ``keep`` (bool per particle) and their bonds among
    themselves, and the indices of those bonds in ``packing``. A zero-mode constraint on a
    removed particle moves to the first kept one (the square lattice's checkerboard rotation
    is one mode of the whole connected packing)."""
    keep = np.asarray(keep, bool)
    index = np.cumsum(keep) - 1
    p, q = packing.contacts[:, 0], packing.contacts[:, 1]
    kept = np.flatnonzero(keep[p] & keep[q])
    modes = packing.zero_modes.copy()
    if len(modes):
        first = int(np.flatnonzero(keep)[0])
        modes[:, 0] = index[np.where(keep[modes[:, 0]], modes[:, 0], first)]
    return Packing(packing.positions[keep], packing.radii[keep], index[packing.contacts[kept]],
                   packing.normals[kept], packing.arms[kept], packing.facets[kept],
                   zero_modes=modes), kept


def check_connected(packing: Packing, where: str) -> None:
    """CaseError when the bonds do not hold the packing together in one piece."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = packing.n_particles
    c = packing.contacts
    graph = coo_matrix((np.ones(len(c)), (c[:, 0], c[:, 1])), shape=(n, n))
    parts, labels = connected_components(graph, directed=False)
    if parts > 1:
        largest = int(np.bincount(labels).max())
        raise CaseError(f"{where}: the packing falls apart into {parts} parts held by no bond "
                        f"(the largest {largest} of {n} particles); widen the narrow parts "
                        "or use smaller particles")


def shaped(packing, stats, keep, where):
    """``subset`` with the connectivity check and the packing figures updated; the kept
    bonds' indices (for the calibrated stiffnesses) and particles come back with it. A particle the cut leaves with
    fewer than two bonds (at a corner of the outline: one bond cannot hold a disc's three
    dofs) is removed too, repeatedly, and counted with the rattlers."""
    keep = np.asarray(keep, bool).copy()
    c = packing.contacts
    while True:
        both = keep[c[:, 0]] & keep[c[:, 1]]
        bonds = np.bincount(c[both].ravel(), minlength=packing.n_particles)
        loose = keep & (bonds < 2)
        if not loose.any():
            break
        keep &= ~loose
        stats = replace(stats, rattlers=stats.rattlers + int(loose.sum()))
    packing, kept = subset(packing, keep)
    if packing.n_particles == 0:
        raise CaseError(f"{where}: no particle centre lies inside the specimen")
    check_connected(packing, where)
    stats = replace(stats, n_particles=packing.n_particles, n_bonds=packing.n_contacts,
                    coordination=2 * packing.n_contacts / packing.n_particles)
    return packing, stats, kept, keep


def middle_crack(packing, width, height, thickness, a, sigma, kn, ks) -> Specimen:
    """M(T): the tension plate with a central crack of half-length ``a`` (m) at mid-height
    and mid-width, one tip running left and one right; a_rel = 2a/W (ref_length W/2)."""
    x0, y0, _, _ = outline(packing)
    centre = (x0 + width / 2, y0 + height / 2)
    segments = [(centre, (centre[0] - a, centre[1])), (centre, (centre[0] + a, centre[1]))]
    sp = tension(packing, width, height, thickness, segments, sigma, kn, ks, kind="mt")
    return replace(sp, ref_length=width / 2, a_rel_name="2a/W",
                   dimensions=dict(width=width, height=height, crack_length=float(sp.a0.mean())))


def ct_holes(width):
    """Centres (2, 2) of the upper and lower pin holes and their radius, m, in the box
    [0, 1.25 W] x [0, 1.2 W]."""
    x, y = CT_LOAD_LINE * width, 0.6 * width
    return (np.array([[x, y + CT_HOLE_OFFSET * width], [x, y - CT_HOLE_OFFSET * width]]),
            CT_HOLE_RADIUS * width)


def _pin_load(packing, ring, centre, radius, force, sign):
    """Forces (N, along y) of one pin on the half of its hole's ``ring`` facing the load."""
    pos = packing.positions[ring]
    half = ring[sign * (pos[:, 1] - centre[1]) > 0]
    cosine = sign * (packing.positions[half, 1] - centre[1]) / (radius + packing.radii[half])
    return half, sign * layer_forces(packing, half, force, centre[0], weights=cosine)


def compact_tension(packing, stats, width, thickness, a, force, kn, ks, where):
    """C(T) of ASTM E647 (module docstring) on ``packing`` filling [0, 1.25 W] x [0, 1.2 W];
    kn, ks per bond of ``packing``. Returns the specimen and the shaped packing's figures."""
    holes, radius = ct_holes(width)
    pos = packing.positions
    inside = np.zeros(packing.n_particles, bool)
    for c in holes:
        inside |= np.hypot(*(pos - c).T) < radius
    # Boundary of each hole: kept particles that had a bond to a particle in it.
    c = packing.contacts
    cut = inside[c[:, 0]] != inside[c[:, 1]]
    edge = np.zeros(packing.n_particles, bool)
    edge[c[cut].ravel()] = True
    edge &= ~inside
    which = np.argmin([np.hypot(*(pos - h).T) for h in holes], axis=0)  # nearer hole
    shaped_packing, stats, kept, keep = shaped(packing, stats, ~inside, where)
    index = np.cumsum(keep) - 1
    n = shaped_packing.n_particles
    load = np.zeros((n, 3))
    for k, sign in ((0, 1.0), (1, -1.0)):
        ring = index[np.flatnonzero(edge & keep & (which == k))]
        half, f = _pin_load(shaped_packing, ring, holes[k], radius, force, sign)
        if not len(half):
            raise CaseError(f"{where}: no particle bears on pin hole {k + 1}; use smaller "
                            "particles")
        load[half, 1] = f
    y_c, x_back = 0.6 * width, 1.25 * width
    everyone = np.arange(n)
    back = nearest(shaped_packing, everyone, (x_back, y_c))
    front = nearest(shaped_packing, everyone, (x_back - 0.1 * width, y_c))
    constraints = _constraints(shaped_packing, [[back, 0], [back, 1], [front, 1]])
    x_load = CT_LOAD_LINE * width
    (crack,), damage0 = _cracks(shaped_packing, [((0.0, y_c), (x_load + a, y_c))])
    m = shaped_packing.n_contacts
    kn = np.broadcast_to(np.asarray(kn, float), packing.n_contacts)[kept].copy()
    ks = np.broadcast_to(np.asarray(ks, float), packing.n_contacts)[kept].copy()
    assert len(kn) == m
    a0 = crack.a0 - x_load  # from the load line
    sp = Specimen(kind="ct", packing=shaped_packing, kn=kn, ks=ks, load=load,
                  constraints=constraints, measure=load / force, damage0=damage0,
                  tips=np.array([crack.tip]), directions=crack.direction[None, :],
                  a0=np.array([a0]), ref_length=width, thickness=thickness,
                  total_load=float(force), a_rel_name="a/W",
                  dimensions=dict(width=width, crack_length=a0))
    return sp, stats


def check_geometry(case) -> None:
    """Parse-time checks of the M(T), C(T) and polygon keys (CaseError, one line)."""
    sp, d, src = case.specimen, case.packing.diameter, case.source
    if sp.kind == "polygon":
        from demfat.polygon import check_polygon

        check_polygon(case)
        return
    if sp.kind == "mt" and not 2 * sp.crack_length < sp.width - 2 * d:
        raise CaseError(f"{src}: [specimen] crack_length = {sp.crack_length:g} m leaves no "
                        f"intact ligament; expected 2a < W - 2 d = {sp.width - 2 * d:g} m")
    if sp.kind == "ct" and not sp.crack_length < sp.width - 2 * d:
        raise CaseError(f"{src}: [specimen] crack_length = {sp.crack_length:g} m leaves no "
                        f"intact ligament; expected a < W - 2 d = {sp.width - 2 * d:g} m")
    if sp.kind == "ct" and not CT_HOLE_RADIUS * sp.width >= 2 * d:
        raise CaseError(f"{src}: [specimen] width = {sp.width:g} m: the pin holes (diameter "
                        f"0.25 W) need at least 4 particle diameters; expected W >= "
                        f"{16 * d:g} m")
    if min(case.box) < 4 * d:
        raise CaseError(f"{src}: [specimen] width and height: expected at least 4 diameters "
                        f"({4 * d:g} m)")


def specimen_of(case, packing, stats, kn, ks):
    """The M(T), C(T) or polygon specimen of a case on ``packing`` (generated over
    ``case.box``; kn, ks per bond), and the figures of the packing it keeps."""
    sp, src = case.specimen, f"{case.source}: [specimen]"
    if sp.kind == "mt":
        x0, y0, x1, y1 = outline(packing)
        return middle_crack(packing, x1 - x0, y1 - y0, sp.thickness, sp.crack_length,
                            case.loading.sigma, kn, ks), stats
    if sp.kind == "ct":
        return compact_tension(packing, stats, sp.width, sp.thickness, sp.crack_length,
                               case.loading.force, kn, ks, src)
    from demfat.polygon import polygon_specimen

    return polygon_specimen(case, packing, stats, kn, ks)
