"""Facets of bonds: the edges shared by neighbouring radical (Laguerre) cells, clipped to a box.

The radical (power, Laguerre) cell of disc i, centre x_i and radius r_i, is the set of points z
whose power |z - x_i|^2 - r_i^2 is smallest over all discs (Aurenhammer 1987, "Power diagrams:
properties, algorithms and applications", SIAM J. Comput. 16:78-96). The edge two cells share
lies on the radical line of the two discs, normal to the line of centres; for touching discs
it passes through the contact point, and for equal discs the cells are the Voronoi cells. The
power diagram is dual to the regular triangulation, which is the lower convex hull of the
lifted points (x, y, x^2 + y^2 - r^2): each lower-hull triangle gives one cell vertex (its
power centre), each of its edges one cell edge. Cells are clipped at the packing's box.

A bond whose two particles share no cell edge inside the box (possible only when the bond
tolerance reaches past a nearer neighbour) has a facet of length 0 at its contact point.
"""

import numpy as np


def _power_centres(x, w2, tri):
    """Power centre z of each triangle (a, b, c): |z - x_a|^2 - w_a^2 equal at a, b and c,
    i.e. 2 (x_b - x_a) . z = |x_b|^2 - w_b^2 - |x_a|^2 + w_a^2 and the same for c."""
    a, b, c = x[tri[:, 0]], x[tri[:, 1]], x[tri[:, 2]]
    lift = (x * x).sum(1) - w2
    m1, m2 = 2 * (b - a), 2 * (c - a)
    r1 = lift[tri[:, 1]] - lift[tri[:, 0]]
    r2 = lift[tri[:, 2]] - lift[tri[:, 0]]
    det = m1[:, 0] * m2[:, 1] - m1[:, 1] * m2[:, 0]
    return np.column_stack([(r1 * m2[:, 1] - r2 * m1[:, 1]) / det,
                            (m1[:, 0] * r2 - m2[:, 0] * r1) / det])


def clip_segments(start, end, box):
    """Liang-Barsky clipping of segments start -> end to box (x0, y0, x1, y1): returns the
    clipped end points and a mask of the segments that keep some part inside."""
    d = end - start
    t0 = np.zeros(len(start))
    t1 = np.ones(len(start))
    keep = np.ones(len(start), bool)
    for axis, lo, hi in ((0, box[0], box[2]), (1, box[1], box[3])):
        for p, q in ((-d[:, axis], start[:, axis] - lo), (d[:, axis], hi - start[:, axis])):
            parallel = p == 0
            keep &= ~(parallel & (q < 0))
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(parallel, 0.0, q / np.where(parallel, 1.0, p))
            t0 = np.where(~parallel & (p < 0), np.maximum(t0, t), t0)
            t1 = np.where(~parallel & (p > 0), np.minimum(t1, t), t1)
    keep &= t0 <= t1
    return start + t0[:, None] * d, start + t1[:, None] * d, keep


def laguerre_edges(positions, radii, box):
    """Every edge of the radical (Laguerre) cells of the discs, clipped to ``box``.

    ``box`` = (x0, y0, x1, y1), m. Returns (pairs, ends): pairs (k, 2) of particle indices
    i < j whose cells share an edge, and ends (k, 2, 2) its end points, m (an edge may be
    of length 0 where cells meet at a point, e.g. the diagonals of a square lattice).
    """
    from scipy.spatial import ConvexHull

    positions = np.asarray(positions, float)
    radii = np.asarray(radii, float)
    scale = 2 * radii.mean()
    centre = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
    x = (positions - centre) / scale  # conditioning: unit mean diameter, origin at the centre
    w2 = (radii / scale) ** 2
    hull = ConvexHull(np.column_stack([x, (x * x).sum(1) - w2]), qhull_options="Qt Qbb Qc")
    lower = hull.equations[:, 2] < -1e-12
    tri = hull.simplices[lower]
    centres = _power_centres(x, w2, tri)
    # The three edges of each triangle with the opposite vertex.
    i = np.concatenate([tri[:, 0], tri[:, 1], tri[:, 2]])
    j = np.concatenate([tri[:, 1], tri[:, 2], tri[:, 0]])
    k = np.concatenate([tri[:, 2], tri[:, 0], tri[:, 1]])
    owner = np.tile(np.arange(len(tri)), 3)
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    order = np.lexsort((owner, hi, lo))
    lo, hi, k, owner = lo[order], hi[order], k[order], owner[order]
    first = np.r_[True, (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])]
    start = np.flatnonzero(first)
    count = np.diff(np.r_[start, len(lo)])
    a = centres[owner[start]]
    b = a.copy()
    shared = count == 2
    b[shared] = centres[owner[start[shared] + 1]]
    # A hull edge has one triangle: its cell edge is a ray from that triangle's power centre,
    # normal to the edge and away from the opposite vertex; a far end point stands for it.
    ray = ~shared
    e = x[hi[start]] - x[lo[start]]
    u = np.column_stack([-e[:, 1], e[:, 0]])
    flip = (u * (x[k[start]] - x[lo[start]])).sum(1) > 0
    u[flip] *= -1
    u /= np.linalg.norm(u, axis=1)[:, None]
    far = np.abs(a).max() + np.abs(x).max() + 1.0
    b[ray] = a[ray] + 2 * far * u[ray]
    scaled_box = np.r_[(np.asarray(box[:2]) - centre) / scale,
                       (np.asarray(box[2:]) - centre) / scale]
    p0, p1, keep = clip_segments(a, b, scaled_box)
    pairs = np.column_stack([lo[start], hi[start]])[keep]
    ends = np.stack([p0[keep], p1[keep]], axis=1) * scale + centre
    return pairs.astype(np.int64), ends


def bond_facets(positions, radii, contacts, normals, contact_points, box):
    """(n_contacts, 2, 2) facet of each bond p -> q: its particles' shared cell edge, ordered
    along the tangent t = (-n_y, n_x); a bond with no shared edge gets a facet of length 0
    at its contact point. Lengths in m."""
    n = len(radii)
    pairs, ends = laguerre_edges(positions, radii, box)
    edge_key = pairs[:, 0] * n + pairs[:, 1]
    order = np.argsort(edge_key)
    edge_key, ends = edge_key[order], ends[order]
    p, q = contacts[:, 0], contacts[:, 1]
    key = np.minimum(p, q) * n + np.maximum(p, q)
    at = np.minimum(np.searchsorted(edge_key, key), max(len(edge_key) - 1, 0))
    found = edge_key[at] == key if len(edge_key) else np.zeros(len(key), bool)
    facets = np.repeat(np.asarray(contact_points, float)[:, None, :], 2, axis=1)
    facets[found] = ends[at[found]]
    t = np.column_stack([-normals[:, 1], normals[:, 0]])
    backwards = ((facets[:, 1] - facets[:, 0]) * t).sum(1) < 0
    facets[backwards] = facets[backwards, ::-1]
    return facets
