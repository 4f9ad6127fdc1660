"""Hexagonal (triangular) packing of equal discs: every disc touches six neighbours.

Rows run along x with centre spacing d; successive rows are d sqrt(3)/2 apart and every
second row is shifted by d/2. The discs fill the box [0, width] x [0, height] from its lower
left corner, each lying wholly inside it. The Voronoi (Laguerre) cell of an interior disc is a
regular hexagon whose edges, the bond facets, have length d/sqrt(3).
"""

import math

import numpy as np

from demfat.bonding import bonded_packing, bonds_within
from demfat.packing import Packing


def hex_packing(width: float, height: float, diameter: float) -> Packing:
    """Triangular lattice of discs of one diameter d filling [0, width] x [0, height] (m).

    Bonds join the six nearest neighbours (centre distance d), p < q, in lexicographic order;
    arms d/2; facets are the hexagonal Voronoi cells' shared edges, clipped to the box.
    """
    d = float(diameter)
    row_pitch = d * math.sqrt(3) / 2
    n_rows = int(math.floor((height - d) / row_pitch + 1e-9)) + 1
    n_even = int(math.floor(width / d + 1e-9))
    if n_even < 2 or n_rows < 2:
        raise ValueError("hex_packing needs a box at least 2 d wide and d (1 + sqrt(3)/2) high")
    rows = []
    for j in range(n_rows):
        shift = 0.5 * d * (j % 2)
        count = int(math.floor((width - shift) / d + 1e-9))
        x = (np.arange(count) + 0.5) * d + shift
        rows.append(np.column_stack([x, np.full(count, d / 2 + j * row_pitch)]))
    positions = np.vstack(rows)
    radii = np.full(len(positions), d / 2)
    contacts = bonds_within(positions, 1.01 * d)
    return bonded_packing(positions, radii, contacts, (0.0, 0.0, width, height))
