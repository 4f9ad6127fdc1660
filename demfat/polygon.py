"""The user's own specimens: a polygon outline with optional holes, straight initial cracks,
and named boxes that load or support the particles inside them.

The packing is generated over the outline's bounding box (``build_packing``), moved onto it,
and the particles whose centre lies outside the outline or inside a hole are removed; the
bonds must still hold it together in one piece. A load region's force vector is shared by its
particles in proportion to their diameters; a support region fixes the listed dofs of its
particles. delta_bar is the loads' work-conjugate displacement, sum f_i . u_i / P with P the
largest region force's magnitude (``total_load``), so that the compliance's released energy
P d(delta_bar) / 2 is the loads' own. Geometry (simplicity, containment) is shapely's.
"""

import math
from dataclasses import replace

import numpy as np

from demfat.case import CaseError
from demfat.packing import Packing
from demfat.specimen import Specimen, _constraints, _cracks

DOFS = {"x": 0, "y": 1, "theta": 2}


def _points(where, value, count=None):
    """A list of [x, y] pairs of finite numbers as an (n, 2) array; CaseError otherwise."""
    ok = isinstance(value, (list, tuple)) and all(
        isinstance(v, (list, tuple)) and len(v) == 2 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
            for c in v) for v in value)
    if not ok or (count is not None and len(value) != count) or (count is None and
                                                                 len(value) < 3):
        what = f"{count} points" if count else "at least 3 points"
        raise CaseError(f"{where}: expected a list of {what} [x, y] (m), got {value!r}")
    return np.array(value, float)


def _simple(where, ring):
    from shapely import LinearRing, is_valid_reason

    r = LinearRing(ring)
    if not r.is_simple or r.length == 0:
        raise CaseError(f"{where}: the polygon is self-intersecting or degenerate "
                        f"({is_valid_reason(r)})")


def shape(case):
    """The shapely Polygon of the case's outline and holes, checked simple and valid."""
    from shapely import Polygon, is_valid_reason

    sp, src = case.specimen, f"{case.source}: [specimen]"
    outline = _points(f"{src} outline", sp.outline)
    _simple(f"{src} outline", outline)
    if not isinstance(sp.holes, (list, tuple)):
        raise CaseError(f"{src} holes: expected a list of polygons, got {sp.holes!r}")
    holes = [_points(f"{src} holes[{k}]", h) for k, h in enumerate(sp.holes)]
    for k, h in enumerate(holes):
        _simple(f"{src} holes[{k}]", h)
    poly = Polygon(outline, holes)
    if not poly.is_valid:
        raise CaseError(f"{src} holes: each hole must lie inside the outline without touching "
                        f"it or another hole ({is_valid_reason(poly)})")
    return poly


def regions(case):
    """{name: (box (4,), force (2,) or None, fixed dof indices)} of the case, checked."""
    sp, src = case.specimen, f"{case.source}: [specimen] regions"
    out = {}
    for name, r in sp.regions.items():
        where = f"{src}.{name}"
        if not isinstance(r, dict) or "box" not in r or set(r) - {"box", "force", "fixed"}:
            raise CaseError(f"{where}: expected a table with box = [x0, y0, x1, y1] and "
                            f"force = [F_x, F_y] and/or fixed = ['x', 'y', 'theta'], got {r!r}")
        box = _points(f"{where}.box", [r["box"][:2], r["box"][2:]] if isinstance(
            r["box"], list) and len(r["box"]) == 4 else r["box"], 2).ravel()
        if not (box[0] < box[2] and box[1] < box[3]):
            raise CaseError(f"{where}.box: expected x0 < x1 and y0 < y1, got {r['box']!r}")
        force = _points(f"{where}.force", [r["force"]], 1)[0] if "force" in r else None
        fixed = r.get("fixed", [])
        if not isinstance(fixed, list) or any(f not in DOFS for f in fixed):
            raise CaseError(f"{where}.fixed: expected a list of 'x', 'y', 'theta', got "
                            f"{fixed!r}")
        if force is None and not fixed:
            raise CaseError(f"{where}: expected a force or fixed dofs")
        out[name] = (box, force, sorted({DOFS[f] for f in fixed}))
    if not any(f is not None and np.any(f) for _, f, _ in out.values()):
        raise CaseError(f"{src}: expected at least one region with a non-zero force")
    if not any(fixed for *_, fixed in out.values()):
        raise CaseError(f"{src}: expected at least one region with fixed dofs (supports)")
    return out


def check_polygon(case) -> None:
    """Parse-time checks: a simple outline and holes, cracks inside, well-formed regions."""
    from shapely import LineString

    src = f"{case.source}: [specimen]"
    poly = shape(case)
    tolerance = 1e-9 * math.sqrt(poly.area)
    if not isinstance(case.specimen.cracks, list) or not case.specimen.cracks:
        raise CaseError(f"{src} cracks: expected a list of segments [[x0, y0], [x1, y1]]")
    for k, c in enumerate(case.specimen.cracks):
        seg = _points(f"{src} cracks[{k}]", c, 2)
        if not np.any(seg[1] != seg[0]):
            raise CaseError(f"{src} cracks[{k}]: the segment's ends coincide")
        if not poly.buffer(tolerance).covers(LineString(seg)):
            raise CaseError(f"{src} cracks[{k}]: the segment {c!r} leaves the polygon")
    regions(case)


def _moved(packing: Packing, offset) -> Packing:
    """The packing translated by ``offset`` (m)."""
    offset = np.asarray(offset, float)
    return replace(packing, positions=packing.positions + offset,
                   facets=packing.facets + offset)


def polygon_specimen(case, packing, stats, kn, ks):
    """The polygon specimen on ``packing`` (generated over the outline's bounding box from
    the origin; kn, ks per bond), and the figures of the packing it keeps."""
    from shapely import contains_xy

    from demfat.specimens import shaped

    sp, src = case.specimen, f"{case.source}: [specimen]"
    poly = shape(case)
    x_min, y_min, _, _ = poly.bounds
    packing = _moved(packing, (x_min, y_min))
    keep = contains_xy(poly, packing.positions[:, 0], packing.positions[:, 1])
    full = packing.n_contacts
    packing, stats, kept, _ = shaped(packing, stats, keep, f"{src} outline")
    n, pos = packing.n_particles, packing.positions
    load, fixed = np.zeros((n, 3)), []
    for name, (box, force, dofs) in regions(case).items():
        inside = np.flatnonzero((pos[:, 0] >= box[0]) & (pos[:, 0] <= box[2]) &
                                (pos[:, 1] >= box[1]) & (pos[:, 1] <= box[3]))
        if not len(inside):
            raise CaseError(f"{src} regions.{name}: the box {box.tolist()} holds no particle "
                            "centre")
        if force is not None:
            share = packing.radii[inside] / packing.radii[inside].sum()
            load[inside, :2] += share[:, None] * force[None, :]
        fixed += [[i, dof] for i in inside for dof in dofs]
    total = max(float(np.hypot(*f)) for _, f, _ in regions(case).values() if f is not None)
    segments = [tuple(map(tuple, c)) for c in sp.cracks]
    try:
        cracks, damage0 = _cracks(packing, segments)
    except ValueError as exc:
        raise CaseError(f"{src} cracks: {exc}") from None
    constraints = np.unique(_constraints(packing, fixed), axis=0)
    kn = np.broadcast_to(np.asarray(kn, float), full)[kept].copy()
    ks = np.broadcast_to(np.asarray(ks, float), full)[kept].copy()
    measure = load / total
    measure[:, 2] = 0.0
    x0, y0, x1, y1 = poly.bounds
    return Specimen(
        kind="polygon", packing=packing, kn=kn, ks=ks, load=load, constraints=constraints,
        measure=measure, damage0=damage0, tips=np.array([c.tip for c in cracks]),
        directions=np.array([c.direction for c in cracks]),
        a0=np.array([c.a0 for c in cracks]), ref_length=case.ref_length,
        thickness=sp.thickness, total_load=total, a_rel_name="a/L_ref",
        dimensions=dict(width=x1 - x0, height=y1 - y0, ref_length=case.ref_length)), stats
