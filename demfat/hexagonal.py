"""Hexagonal (triangular) packing of equal discs: every disc touches six neighbours.

Rows run along x with centre spacing d; successive rows are d sqrt(3)/2 apart and every
second row is shifted by d/2. The discs fill the box [0, width] x [0, height] from its lower
left corner, each lying wholly inside it. The Voronoi (Laguerre) cell of an interior disc is a
regular hexagon whose edges, the bond facets, have length d/sqrt(3).
"""

import math

import numpy as np

from demfat.facets import bond_facets
from demfat.packing import Packing


def bonds_within(positions, reach):
    """(k, 2) sorted pairs p < q of discs whose centres lie within ``reach`` (m), found with
    a k-d tree; the order does not depend on the tree's internals."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(positions).query_pairs(reach, output_type="ndarray").astype(np.int64)
    pairs.sort(axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def bonded_packing(positions, radii, contacts, box):
    """A Packing from centres, radii and bonds p -> q: unit normals, arms to the contact point
    (where the radical line of the two discs crosses the line of centres: the touching point
    for touching discs) and facets clipped to ``box`` = (x0, y0, x1, y1)."""
    p, q = contacts[:, 0], contacts[:, 1]
    branch = positions[q] - positions[p]
    length = np.linalg.norm(branch, axis=1)
    normals = branch / length[:, None]
    # Radical line: |z - x_p|^2 - r_p^2 = |z - x_q|^2 - r_q^2 at distance l_p from x_p.
    arm_p = (length**2 + radii[p] ** 2 - radii[q] ** 2) / (2 * length)
    arms = np.column_stack([arm_p, length - arm_p])
    points = positions[p] + normals * arm_p[:, None]
    facets = bond_facets(positions, radii, contacts, normals, points, box)
    return Packing(positions, radii, contacts, normals, arms, facets)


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
