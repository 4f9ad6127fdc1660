"""One entry point for the packing generators: a packing for a rectangular box from the case's
[packing] table (square, hex or random), with its figures."""

import math

from demfat.hexagonal import hex_packing
from demfat.packing import square_packing
from demfat.random_packing import PackingStats, packing_fraction, random_packing


def build_packing(spec, width: float, height: float):
    """(Packing, PackingStats) filling [0, width] x [0, height] (m) as ``spec`` (a
    case.PackingSpec: kind, diameter and, for random, size_ratio, seed, gap_tolerance) says.

    square: round(width/d) x round(height/d) discs (the case checks whole numbers); hex: the
    rows that fit; random: see random_packing.
    """
    d = spec.diameter
    if spec.kind == "random":
        return random_packing(width, height, d, spec.size_ratio, spec.seed, spec.gap_tolerance)
    if spec.kind == "hex":
        packing = hex_packing(width, height, d)
    elif spec.kind == "square":
        packing = square_packing(int(round(width / d)), int(round(height / d)), d)
    else:
        raise ValueError(f"unknown packing kind {spec.kind!r}")
    box = (0.0, 0.0, width, height)
    fraction = packing_fraction(packing.positions, packing.radii, box, 0.0)
    if spec.kind == "hex":  # the lattice's own value, pi / (2 sqrt 3), free of the box edges
        fraction = math.pi / (2 * math.sqrt(3))
    coordination = 2 * packing.n_contacts / packing.n_particles
    stats = PackingStats(spec.kind, packing.n_particles, packing.n_contacts, float(fraction),
                         float(coordination))
    return packing, stats

