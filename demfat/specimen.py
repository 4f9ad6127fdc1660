"""Specimens: a packing with its loads, supports or rigid-body constraints, initial cracks and
crack tips, all selected geometrically from the packing's arrays.

The double-edge-cracked plate of Sec. 4.1 (Fig. 5a): width 2b, height h, thickness w, initial
cracks of length a0 from both edges along mid-height, and the maximum stress sigma of the
0 -> sigma cycle applied as forces on the particles of the top and bottom boundary layers.

The single-edge-notched beam of Sec. 4.2 (Fig. 7a) in three-point bending: depth H, span S
between the supports, total length L, an initial crack from the bottom at mid-span (a0 = the
broken bonds' l_c plus a partly cracked tip bond, a_c0), the supports at the bottom particles
nearest to mid-span -+ S/2 and the load F shared by the top particles under a loading platen.

A boundary layer is the particles whose centre lies within one radius of the outline's edge
(the outline being the packing's bounding box of the discs): for the square lattice the top
or bottom row. ``square_plate`` and ``square_beam`` build the square packing of Sec. 4 and add
what only that lattice has: whole-particle dimensions and the intact plate's closed form.
"""

import math
from dataclasses import dataclass, field, replace

import numpy as np

from demfat.cracks import segment_crack
from demfat.packing import Packing, square_packing

#: Relative slack of the geometric selections (a centre exactly one radius from an edge).
SLACK = 1e-9


@dataclass(frozen=True)
class Specimen:
    """Everything a solver and the fatigue loop need to know about the structure."""

    kind: str  #: "plate" or "beam"
    packing: Packing
    kn: np.ndarray  #: (n_contacts,) intact normal stiffness k_n0, N/m
    ks: np.ndarray  #: (n_contacts,) intact shear stiffness k_s0, N/m
    load: np.ndarray  #: (n_particles, 3) applied force x, y (N) and moment (N m)
    constraints: np.ndarray  #: (k, 2) fixed (particle, dof) pairs, dof 0 = u_x, 1 = u_y, 2 = theta
    measure: np.ndarray  #: (n_particles, 3) weights of the displacement measure delta_bar
    damage0: np.ndarray  #: (n_contacts,) damage at N = 0 (initial cracks at D = 1)
    tips: np.ndarray  #: (n_tips,) contact of each crack tip at N = 0
    directions: np.ndarray  #: (n_tips, 2) unit crack direction e of each tip
    a0: np.ndarray  #: (n_tips,) length of each initial crack to its last broken facet, m
    #: (a partial crack's a_c0 comes on top)
    ref_length: float  #: length that normalises a (b for the plate, H for the beam), m
    thickness: float  #: w, m
    total_load: float  #: resultant of the load on one side (plate: sigma 2b w; beam: F), N
    #: sub-particle extension a_c0 (m) of each tip contact at N = 0 (a partial initial crack)
    initial_a_c: np.ndarray | None = None
    #: p of Eq. 13 that gives the initial tip damage from a_c0; NaN: measured on the model
    initial_p: float = math.nan
    #: effective dimensions (after rounding to whole particles), name -> m
    dimensions: dict = field(default_factory=dict)
    a_rel_name: str = "a/b"  #: how a/ref_length is named
    #: closed form of the intact delta_bar, m, where the packing has one (the square plate)
    delta_bar_intact: float | None = None
    #: figures of the packing and of its elastic calibration (packing_fraction, coordination,
    #: n_bonds, rattlers, E_model, nu_model, ...), written as root attributes of the result
    model: dict = field(default_factory=dict)
    #: bonds broken by each tip's initial crack, in order from the crack's start (the start
    #: of the path whose last bonds set the tip's crack direction, demfat.tips)
    initial_paths: tuple = ()
    #: crack of each tip (two tips of an interior crack share one); None: one crack per tip
    tip_crack: np.ndarray | None = None
    #: (x0, y0, x1, y1) box of each tip that starts by initiation in that box, m; NaN: none
    initiation: np.ndarray | None = None

    @property
    def n_tips(self) -> int:
        return len(self.tips)


def outline(packing):
    """(x_min, y_min, x_max, y_max) of the discs, m."""
    x, y, r = packing.positions[:, 0], packing.positions[:, 1], packing.radii
    return float((x - r).min()), float((y - r).min()), float((x + r).max()), float((y + r).max())


def boundary_layer(packing, axis, edge, exposed=0.6):
    """The particles that form the edge ``coordinate[axis] = edge`` of the outline: those seen
    from outside that edge (the upper envelope of the discs along it) over at least
    ``exposed`` of their diameter. On a lattice this is the outer row (the row behind is
    hidden); on a random packing the ragged surface layer, whatever its depth.
    """
    pos, r = packing.positions, packing.radii
    along = 1 - axis
    mid = 0.5 * (pos[:, axis].min() + pos[:, axis].max())
    sign = 1.0 if edge >= mid else -1.0
    reach = sign * pos[:, axis] + r
    near = np.flatnonzero(reach >= reach.max() - 4.0 * r.max())
    x, h, rad = pos[near, along], sign * pos[near, axis], r[near]
    step = 0.125 * float(r.min())
    samples = np.arange((x - rad).min(), (x + rad).max() + step, step)
    seen = np.zeros(len(near), np.int64)
    order = np.argsort(x - rad, kind="stable")
    for lo in range(0, len(samples), 512):  # blocks of samples, against the discs over them
        xs = samples[lo:lo + 512]
        cand = order[(x[order] - rad[order] < xs[-1]) & (x[order] + rad[order] > xs[0])]
        if not len(cand):
            continue
        dx = xs[None, :] - x[cand, None]
        inside = np.abs(dx) < rad[cand, None]
        top = np.where(inside, h[cand, None] + np.sqrt(np.maximum(
            rad[cand, None] ** 2 - dx**2, 0.0)), -np.inf)
        best = np.argmax(top, axis=0)
        hit = np.isfinite(top[best, np.arange(len(xs))])
        np.add.at(seen, cand[best[hit]], 1)
    return np.sort(near[seen * step >= exposed * 2.0 * rad])


def nearest(packing, candidates, point):
    """The particle of ``candidates`` whose centre is nearest to ``point``."""
    d = np.linalg.norm(packing.positions[candidates] - np.asarray(point, float), axis=1)
    return int(candidates[np.argmin(d)])


def layer_forces(packing, layer, total, centre, weights=None):
    """Forces on the particles of a boundary layer summing to ``total`` (N) with their
    resultant at x = ``centre`` (m), as a uniform stress on the edge has it: each particle's
    share is its diameter 2 r_i (sigma d w on the square's rows), and where the layer's
    diameter-weighted centre x_bar is off ``centre`` (a hex row shifted by d/2) a share
    linear in x, F_i = total w_i [1 + (centre - x_bar)(x_i - x_bar) W / S] / W with
    S = sum w_i (x_i - x_bar)^2, moves the resultant there without changing the sum, so that
    the top and bottom loads form no couple. ``weights`` replace the diameters as the shares
    (a pin's bearing pressure).
    """
    w = 2.0 * packing.radii[layer] if weights is None else np.asarray(weights, float)
    force = total * w / w.sum()
    x = packing.positions[layer, 0]
    x_bar = float(np.sum(w * x) / w.sum())
    if abs(centre - x_bar) > SLACK * np.ptp(x):
        s = float(np.sum(w * (x - x_bar) ** 2))
        force += total * (centre - x_bar) * w * (x - x_bar) / s
    return force


def _constraints(packing, rigid):
    """The rigid-body constraints and those removing the packing's own zero-energy modes."""
    return np.vstack([np.asarray(rigid, np.int64).reshape(-1, 2),
                      packing.zero_modes]).astype(np.int64)


def _cracks(packing, segments, partial=False):
    cracks = [segment_crack(packing, a, b, partial) for a, b in segments]
    damage0 = np.zeros(packing.n_contacts)
    for c in cracks:
        damage0[c.broken] = 1.0
    return cracks, damage0


def plate(packing: Packing, width: float, height: float, thickness: float,
          crack_length: float, sigma: float, kn, ks, edges="double") -> Specimen:
    """Double-edge-cracked plate of Sec. 4.1 on ``packing`` (all inputs SI); with
    ``edges="single"`` the single-edge-cracked (SENT) plate, one crack from the left edge.

    The cracks run from both side edges along mid-height, length ``crack_length`` each.
    """
    x0, y0, _, _ = outline(packing)
    yc = y0 + height / 2
    segments = [((x0, yc), (x0 + crack_length, yc))]
    if edges == "double":
        segments.append(((x0 + width, yc), (x0 + width - crack_length, yc)))
    sp = tension(packing, width, height, thickness, segments, sigma, kn, ks)
    if edges == "double":
        return sp
    return replace(sp, ref_length=width, a_rel_name="a/W")


def tension(packing: Packing, width: float, height: float, thickness: float, segments,
            sigma: float, kn, ks, kind="plate") -> Specimen:
    """A plate of ``width`` x ``height`` under the stress sigma on its top and bottom edges,
    with the initial cracks of ``segments`` ((start, end) points, m): sigma width w is
    shared by the top layer (up) and by the bottom layer (down) in proportion to the
    particles' diameters, and delta_bar = sum_i f_i u_y,i / F, the u_y of the top layer minus
    that of the bottom one, each weighted by the particle's share of the load: work-conjugate
    to the load (F delta_bar = f^T u), so that F d(delta_bar) / 2 is the energy a break
    releases (Clapeyron) on any packing; the plain mean on the square lattice. The load is self-equilibrated and moment-free, so the constraints (u_x,
    u_y of the bottom-left particle, u_y of the bottom-right one, and the packing's own
    zero-mode constraints) carry no reaction.
    """
    x0, y0, _, _ = outline(packing)
    top = boundary_layer(packing, 1, y0 + height)
    bottom = boundary_layer(packing, 1, y0)
    if not len(top) or not len(bottom):
        raise ValueError("plate: the packing has no particle at its top or bottom edge")
    total = sigma * width * thickness
    load = np.zeros((packing.n_particles, 3))
    load[top, 1] = layer_forces(packing, top, total, x0 + width / 2)
    load[bottom, 1] = -layer_forces(packing, bottom, total, x0 + width / 2)
    measure = load / total
    left = nearest(packing, bottom, (x0, y0))
    right = nearest(packing, bottom, (x0 + width, y0))
    constraints = _constraints(packing, [[left, 0], [left, 1], [right, 1]])
    cracks, damage0 = _cracks(packing, segments)
    m = packing.n_contacts
    return Specimen(
        kind=kind, packing=packing, kn=np.broadcast_to(np.asarray(kn, float), m).copy(),
        ks=np.broadcast_to(np.asarray(ks, float), m).copy(), load=load,
        constraints=constraints, measure=measure, damage0=damage0,
        tips=np.array([c.tip for c in cracks]),
        directions=np.array([c.direction for c in cracks]),
        a0=np.array([c.a0 for c in cracks]), ref_length=width / 2, thickness=thickness,
        total_load=total, initial_paths=tuple(c.broken for c in cracks),
        dimensions=dict(width=width, height=height, crack_length=cracks[0].a0),
    )


def square_plate(width, height, thickness, diameter, crack_length, sigma, kn, ks,
                 edges="double") -> Specimen:
    """The plate on a square packing of diameter d (dimensions whole multiples of d), with
    the intact closed form delta_bar = (n_rows - 1) F / (n_cols k_n): each of the n_cols
    columns of vertical contacts carries F / n_cols through n_rows - 1 contacts in series
    (Eq. 1, no lateral coupling since nu = 0 for k_s = k_n)."""
    d = float(diameter)
    n_cols, n_rows = int(round(width / d)), int(round(height / d))
    n0 = int(round(crack_length / d))
    if n_rows < 2 or n_cols < (2 if edges == "double" else 1) * n0 + 1:
        raise ValueError("plate needs at least 2 rows and an intact ligament")
    sp = plate(square_packing(n_cols, n_rows, d), n_cols * d, n_rows * d, thickness, n0 * d,
               sigma, kn, ks, edges)
    closed = (n_rows - 1) * sp.total_load / (n_cols * float(sp.kn[0]))
    return replace(sp, delta_bar_intact=closed)


def beam_grid(depth, span, length, diameter, crack_length, platen_width=None):
    """Whole-particle geometry of the square beam: rows, columns, and the effective depth,
    span, length, platen width and crack length.

    The column count is the nearest even number to L/d, so that mid-span lies between two
    columns; the supports are the bottom particles nearest to mid-span -+ S/2 (centres at
    (k + 1/2) d from mid-span), the platen covers the top particles whose centres lie within
    half its width (default 2 d) of mid-span.
    """
    d = float(diameter)
    n_rows = int(round(depth / d))
    n_cols = 2 * int(round(length / (2 * d)))
    k_support = max(int(round(span / (2 * d) - 0.5)), 0)  # centre at (k + 1/2) d
    platen = 2 * d if platen_width is None else float(platen_width)
    k_platen = max(int(math.floor(platen / (2 * d) - 0.5 + 1e-9)), 0)
    n0 = int(math.floor(crack_length / d + 1e-9))
    a_c0 = max(crack_length - n0 * d, 0.0)
    if a_c0 < 1e-9 * d:
        a_c0 = 0.0
    return dict(n_rows=n_rows, n_cols=n_cols, depth=n_rows * d, length=n_cols * d,
                span=(2 * k_support + 1) * d, platen_width=(2 * k_platen + 2) * d,
                crack_length=n0 * d + a_c0)


def beam(packing: Packing, depth: float, span: float, length: float, thickness: float,
         crack_length: float, force: float, kn, ks, platen_width: float,
         initial_p=math.nan) -> Specimen:
    """Single-edge-notched beam in three-point bending (Sec. 4.2, Fig. 7a) on ``packing``.

    The left support is pinned (u_x, u_y fixed), the right one a roller (u_y); the load is
    not self-equilibrated, so they carry the reactions F/2 each. The packing's zero-mode
    constraints carry no reaction (the load has no moments). delta_bar is the load-point
    deflection: the mean downward displacement of the platen particles (the supports do not
    move), work-conjugate to F.
    """
    x0, y0, _, _ = outline(packing)
    mid = x0 + length / 2
    bottom = boundary_layer(packing, 1, y0)
    top = boundary_layer(packing, 1, y0 + depth)
    left = nearest(packing, bottom, (mid - span / 2, y0))
    right = nearest(packing, bottom, (mid + span / 2, y0))
    platen = top[np.abs(packing.positions[top, 0] - mid) <= platen_width / 2 * (1 + SLACK)]
    if not len(platen) or left == right:
        raise ValueError("beam: no particle under the platen, or the supports coincide")
    load = np.zeros((packing.n_particles, 3))
    load[platen, 1] = -force / len(platen)
    measure = np.zeros((packing.n_particles, 3))
    measure[platen, 1] = -1.0 / len(platen)
    constraints = _constraints(packing, [[left, 0], [left, 1], [right, 1]])
    (crack,), damage0 = _cracks(packing, [((mid, y0), (mid, y0 + crack_length))], True)
    m = packing.n_contacts
    return Specimen(
        kind="beam", packing=packing, kn=np.broadcast_to(np.asarray(kn, float), m).copy(),
        ks=np.broadcast_to(np.asarray(ks, float), m).copy(), load=load,
        constraints=constraints, measure=measure, damage0=damage0, tips=np.array([crack.tip]),
        directions=crack.direction[None, :], a0=np.array([crack.a0]), ref_length=depth,
        thickness=thickness, total_load=float(force), initial_a_c=np.array([crack.a_c0]),
        initial_p=float(initial_p), a_rel_name="a/H", initial_paths=(crack.broken,),
        dimensions=dict(depth=depth, span=span, length=length, platen_width=platen_width,
                        crack_length=crack.a0 + crack.a_c0),
    )


def square_beam(depth, span, length, thickness, diameter, crack_length, force, kn, ks,
                platen_width=None, initial_p=math.nan) -> Specimen:
    """The beam on a square packing; H, S, L and the platen rounded to whole particles
    (``beam_grid``), ``dimensions`` holding the effective values."""
    d = float(diameter)
    g = beam_grid(depth, span, length, d, crack_length, platen_width)
    if g["n_rows"] < 2 or g["span"] >= g["length"]:
        raise ValueError("beam needs at least 2 rows and its supports inside")
    return beam(square_packing(g["n_cols"], g["n_rows"], d), g["depth"], g["span"],
                g["length"], thickness, crack_length, force, kn, ks, g["platen_width"],
                initial_p)
