"""The case's ``[[crack]]`` tables: initial crack segments and initiation boxes, and the
specimen they give.

Each table is one crack, in the specimen's coordinates (m, origin at the lower left corner of
the specimen's box):

    start = [x, y], end = [x, y]   a straight initial crack; its tip is at ``end``
    tips = 2                       an interior crack with a tip at each end
    initiate = {box = [x0, y0, x1, y1]}   no initial crack: one tip starts on the bond of
                                   largest tensile normal force in the box (Sec. 3.2's D_1)

Given, the tables replace the specimen's built-in initial crack ([specimen] crack_length is
then not used for the geometry).
"""

import math
from dataclasses import dataclass, replace

import numpy as np

from demfat.case import CaseError
from demfat.cracks import segment_crack
from demfat.crackfront import initiation_box_contacts

KEYS = ("start", "end", "tips", "initiate")


@dataclass(frozen=True)
class CrackSpec:
    """One ``[[crack]]`` table, checked (m)."""

    start: tuple | None = None
    end: tuple | None = None
    tips: int = 1
    box: tuple | None = None

    def as_toml(self) -> dict:
        if self.box is not None:
            return {"initiate": {"box": list(self.box)}}
        return {"start": list(self.start), "end": list(self.end), "tips": self.tips}


def _numbers(where, value, n):
    if (not isinstance(value, list) or len(value) != n
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in value)):
        raise CaseError(f"{where}: expected a list of {n} finite numbers (m), got {value!r}")
    return tuple(float(v) for v in value)


def parse_cracks(source, tables, box):
    """Check the ``[[crack]]`` array of tables against the specimen's ``box`` = (width,
    height), m; returns a tuple of CrackSpec (empty when there is none)."""
    if tables is None:
        return ()
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise CaseError(f"{source}: crack: expected an array of tables [[crack]]")
    width, height = box
    out = []
    for i, t in enumerate(tables):
        where = f"{source}: [[crack]] {i + 1}"
        for key in t:
            if key not in KEYS:
                raise CaseError(f"{where}: unknown key {key!r}; valid keys: {', '.join(KEYS)}")
        if "initiate" in t:
            if set(t) - {"initiate"}:
                raise CaseError(f"{where}: initiate: a crack that initiates has no start, end "
                                "or tips")
            init = t["initiate"]
            if not isinstance(init, dict) or set(init) != {"box"}:
                raise CaseError(f"{where} initiate: expected {{box = [x0, y0, x1, y1]}}")
            b = _numbers(f"{where} initiate.box", init["box"], 4)
            if not (0 <= b[0] < b[2] <= width and 0 <= b[1] < b[3] <= height):
                raise CaseError(f"{where} initiate.box: expected 0 <= x0 < x1 <= {width:g} "
                                f"and 0 <= y0 < y1 <= {height:g} m, got {list(b)}")
            out.append(CrackSpec(box=b))
            continue
        for key in ("start", "end"):
            if key not in t:
                raise CaseError(f"{where} {key}: missing; expected [x, y] in m")
        start, end = (_numbers(f"{where} {k}", t[k], 2) for k in ("start", "end"))
        for key, (x, y) in (("start", start), ("end", end)):
            if not (0 <= x <= width and 0 <= y <= height):
                raise CaseError(f"{where} {key}: {[x, y]} lies outside the specimen "
                                f"(0..{width:g}, 0..{height:g} m)")
        if start == end:
            raise CaseError(f"{where}: start and end coincide; expected a segment")
        tips = t.get("tips", 1)
        if tips not in (1, 2) or isinstance(tips, bool):
            raise CaseError(f"{where} tips: expected 1 (tip at end) or 2 (both ends), got "
                            f"{tips!r}")
        out.append(CrackSpec(start, end, tips))
    return tuple(out)


def loose_modes(packing, damage):
    """(particle, dof) pairs of the zero-energy modes a straight cut leaves in an irregular
    packing: a disc centred on the crack line loses the bonds above and below it; with no
    intact bond it is detached (u_x, u_y, theta), with one it turns freely about that bond's
    contact point (theta). Neither mode carries load (such a disc is unloaded), so fixing it
    leaves the equilibrium of the rest unchanged and keeps the stiffness regular."""
    intact = packing.contacts[np.asarray(damage) < 1.0]
    bonds = np.bincount(intact.ravel(), minlength=packing.n_particles)
    free = np.flatnonzero(bonds == 0)
    hinged = np.flatnonzero(bonds == 1)
    pairs = [np.column_stack([np.repeat(free, 3), np.tile([0, 1, 2], len(free))]),
             np.column_stack([hinged, np.full(len(hinged), 2)])]
    return np.vstack(pairs).astype(np.int64).reshape(-1, 2)


def apply_cracks(specimen, cracks):
    """The specimen with its initial cracks and tips replaced by ``cracks`` (CrackSpec);
    the specimen's box origin is its outline's lower left corner."""
    from demfat.specimen import outline

    pk = specimen.packing
    x0, y0, _, _ = outline(pk)
    origin = np.array([x0, y0])
    damage0 = np.zeros(pk.n_contacts)
    tips, directions, a0, paths, owner, boxes = [], [], [], [], [], []
    for c_id, c in enumerate(cracks):
        if c.box is not None:
            box = np.asarray(c.box) + np.tile(origin, 2)
            inside = initiation_box_contacts(pk, box)
            if not len(inside):
                raise CaseError(f"[[crack]] {c_id + 1} initiate.box: no bond in the box")
            tips.append(int(inside[0]))  # placeholder: the loop picks the bond (crackfront)
            directions.append(pk.tangents[inside[0]])
            a0.append(0.0)
            paths.append(np.zeros(0, np.int64))
            owner.append(c_id)
            boxes.append(box)
            continue
        start, end = np.asarray(c.start) + origin, np.asarray(c.end) + origin
        halves = [(start, end)] if c.tips == 1 else [(0.5 * (start + end), end),
                                                      (0.5 * (start + end), start)]
        for a, b in halves:
            try:
                crack = segment_crack(pk, a, b)
            except ValueError as exc:
                raise CaseError(f"[[crack]] {c_id + 1}: {exc}") from None
            damage0[crack.broken] = 1.0
            tips.append(crack.tip)
            directions.append(crack.direction)
            a0.append(crack.a0)
            paths.append(crack.broken)
            owner.append(c_id)
            boxes.append(np.full(4, np.nan))
    if len(set(tips)) != len(tips):
        raise CaseError("[[crack]]: two cracks end on the same tip bond; move them apart")
    initiation = np.array(boxes) if any(np.isfinite(b).all() for b in boxes) else None
    constraints = np.vstack([specimen.constraints, loose_modes(pk, damage0)])
    return replace(specimen, damage0=damage0, constraints=constraints, tips=np.array(tips, np.int64),
                   directions=np.array(directions), a0=np.array(a0),
                   initial_paths=tuple(paths), tip_crack=np.array(owner, np.int64),
                   initiation=initiation, initial_a_c=None,
                   dimensions={**specimen.dimensions, "crack_length": float(max(a0))})
