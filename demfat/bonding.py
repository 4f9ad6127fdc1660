"""Bonds of a packing from its centres and radii: neighbour pairs, normals, arms, facets."""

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
