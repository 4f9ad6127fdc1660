"""Dense random packing of polydisperse discs: the advancing-front method, then bonding.

Algorithm (Feng, Han & Owen 2003, "Filling domains with disks: an advancing front approach",
Int. J. Numer. Meth. Engng 56:699-713). The front is a chain of discs; a new disc is placed
touching a front disc P and its successor Q, on the far side of the front. If it overlaps a
front disc F, the front is shortened to P..F (F ahead of Q) or F..Q (F behind P), the discs
cut out becoming interior, and the placement is tried again with the same radius. Every disc
is placed touching two others, so the assembly is dense and connected. Feng et al. grow the
front outwards from three discs, the disc nearest the origin first; here it grows upwards
from a chain of touching discs resting on the box's bottom edge, the lowest front disc first:
started from three discs the structure is not stationary (mean coordination number 4.30
within 20 mean diameters of the start, 4.21 beyond 40), started from the line it is (4.20-4.22
at every height, docs/packings.md). Front discs beyond the box's sides (by two largest
diameters) or top stop growing; the discs whose centre lies in the box are kept.

Radii are uniform in [r_min, r_max] with r_max/r_min = ``size_ratio`` and mean d/2, drawn
from PCG64(seed) through its raw 64-bit output (the top 53 bits as a double in [0, 1)), so
the stream does not depend on numpy's distribution code. The kernel uses only +, -, *, / and
sqrt (correctly rounded in IEEE 754), no threads and no fast-math, and ties are broken by
index: one seed gives bit-identical arrays on any machine.

Bonds join discs closer than the gap tolerance. Only the discs the bonds hold rigidly are
kept (``rigid_body``): the others (a disc with one bond, free of contact moment, can roll on
it) are removed and counted as rattlers. A packing whose rigid body holds less than 90 % of
the discs is refused.
"""

import math
from dataclasses import dataclass

import numpy as np

from demfat._jit import JIT, njit
from demfat.errors import InputError

#: Default largest bonded gap between two discs, as a fraction of the mean diameter.
GAP_TOLERANCE = 0.15
#: Overlap below this fraction of the mean diameter counts as touching (round-off).
TOUCH = 1e-9
#: Smallest share of the discs the rigid main body must hold (the rattlers of a small box are
#: a few per cent: 3 of 101 in 10 x 10 mean diameters).
MAIN_BODY = 0.9


@dataclass(frozen=True)
class PackingStats:
    """Figures of a generated packing (for the summary, ``demfat info`` and the result)."""

    kind: str  #: "square", "hex" or "random"
    n_particles: int
    n_bonds: int
    packing_fraction: float  #: disc area / area, away from the box edges
    coordination: float  #: mean number of bonds per particle, 2 n_bonds / n_particles
    #: discs removed as not held rigidly by the bonds (fewer than two bonds to the main body)
    rattlers: int = 0
    seed: int | None = None


def uniform_draws(seed: int, n: int) -> np.ndarray:
    """n doubles uniform in [0, 1) from PCG64(seed): (raw >> 11) * 2^-53."""
    raw = np.random.PCG64(seed).random_raw(n)
    return (raw >> np.uint64(11)).astype(np.float64) * 2.0**-53


@njit(**JIT)
def _heap_push(key, val, size, k, v):
    i = size
    key[i] = k
    val[i] = v
    while i > 0:
        parent = (i - 1) // 2
        if key[parent] < key[i] or (key[parent] == key[i] and val[parent] < val[i]):
            break
        key[parent], key[i] = key[i], key[parent]
        val[parent], val[i] = val[i], val[parent]
        i = parent
    return size + 1


@njit(**JIT)
def _heap_pop(key, val, size):
    size -= 1
    key[0] = key[size]
    val[0] = val[size]
    i = 0
    while True:
        left = 2 * i + 1
        small = i
        for c in (left, left + 1):
            if c < size and (key[c] < key[small] or (key[c] == key[small]
                                                     and val[c] < val[small])):
                small = c
        if small == i:
            return size
        key[small], key[i] = key[i], key[small]
        val[small], val[i] = val[i], val[small]
        i = small


@njit(**JIT)
def _cell(x, y, grid):
    """Grid cell of a point, clamped to the grid (monotone, so neighbours stay neighbours)."""
    x0, y0, size, nx, ny = grid[0], grid[1], grid[2], int(grid[3]), int(grid[4])
    i = min(max(int((x - x0) / size), 0), nx - 1)
    j = min(max(int((y - y0) / size), 0), ny - 1)
    return i, j


@njit(**JIT)
def _touching(p, q, r, pos, rad):
    """Centre of a disc of radius r touching discs p and q, on the right of p -> q; if the
    two are too far apart for that, the disc touching p on the line towards q."""
    ex = pos[q, 0] - pos[p, 0]
    ey = pos[q, 1] - pos[p, 1]
    c = math.sqrt(ex * ex + ey * ey)
    ex /= c
    ey /= c
    a = rad[p] + r
    b = rad[q] + r
    s = (a * a - b * b + c * c) / (2 * c)
    h2 = a * a - s * s
    if c >= a + b or h2 <= 0.0:
        return pos[p, 0] + a * ex, pos[p, 1] + a * ey
    h = math.sqrt(h2)
    return pos[p, 0] + s * ex + h * ey, pos[p, 1] + s * ey - h * ex


@njit(**JIT)
def _overlaps(x, y, r, p, q, pos, rad, head, link, grid, r_max, touch, out):
    """Discs other than p, q that a disc (x, y, r) overlaps by more than ``touch``; count."""
    i0, j0 = _cell(x - r - r_max, y - r - r_max, grid)
    i1, j1 = _cell(x + r + r_max, y + r + r_max, grid)
    nx = int(grid[3])
    n = 0
    for j in range(j0, j1 + 1):
        for i in range(i0, i1 + 1):
            k = head[j * nx + i]
            while k >= 0:
                if k != p and k != q:
                    dx = pos[k, 0] - x
                    dy = pos[k, 1] - y
                    reach = r + rad[k] - touch
                    if dx * dx + dy * dy < reach * reach:
                        out[n] = k
                        n += 1
                k = link[k]
    return n


@njit(**JIT)
def _metric(x, y, centre, half):
    """Growth distance of a point: max(|x - c_x| / h_x, |y - c_y| / h_y) (h_x = inf: height)."""
    return max(abs(x - centre[0]) / half[0], abs(y - centre[1]) / half[1])


@njit(**JIT)
def _in(k, items, n):
    for m in range(n):
        if items[m] == k:
            return True
    return False


@njit(**JIT)
def _walk(k, step):
    return step[k] if k >= 0 else -1


@njit(**JIT)
def advancing_front(radii, seed, closed, centre, half, region, grid, touch):
    """Feng-Han-Owen advancing front (see the module text) with the radii in order.

    ``seed`` (k, 2): centres of the first k discs (radii[:k]), a chain of touching discs that
    is the first front, in order (closed: the last joins the first). The new disc of a front
    pair p -> q goes on the right of p -> q. The front disc of least ``_metric`` grows first;
    front discs whose centre lies outside ``region`` (x0, y0, x1, y1) no longer grow.
    Returns (positions, n_placed, interior_clashes): the first n_placed rows of positions
    are the discs; n_placed = -1 if the radii ran out.
    """
    n_max = len(radii)
    pos = np.empty((n_max, 2))
    nxt = np.full(n_max, -1, np.int64)
    prv = np.full(n_max, -1, np.int64)
    front = np.zeros(n_max, np.bool_)
    hkey = np.empty(n_max)
    hval = np.empty(n_max, np.int64)
    head = np.full(int(grid[3]) * int(grid[4]), -1, np.int64)
    link = np.full(n_max, -1, np.int64)
    r_max = radii.max()
    out = np.empty(int(4 * (3 * r_max / radii.min()) ** 2) + 16, np.int64)
    nx = int(grid[3])
    n_seed = len(seed)
    size = 0
    for k in range(n_seed):
        pos[k, 0], pos[k, 1] = seed[k, 0], seed[k, 1]
        nxt[k] = k + 1 if k + 1 < n_seed else (0 if closed else -1)
        prv[k] = k - 1 if k > 0 else (n_seed - 1 if closed else -1)
        front[k] = True
        i, j = _cell(pos[k, 0], pos[k, 1], grid)
        link[k] = head[j * nx + i]
        head[j * nx + i] = k
        size = _heap_push(hkey, hval, size, _metric(pos[k, 0], pos[k, 1], centre, half), k)
    n_front = n_seed
    placed = n_seed
    clashes = 0
    while size > 0:
        p = hval[0]
        if (not front[p] or nxt[p] < 0 or pos[p, 0] < region[0] or pos[p, 0] > region[2]
                or pos[p, 1] < region[1] or pos[p, 1] > region[3]):
            size = _heap_pop(hkey, hval, size)
            continue
        if placed == n_max:
            return pos, -1, clashes
        r = radii[placed]
        q = nxt[p]
        while True:
            x, y = _touching(p, q, r, pos, radii)
            n_hit = _overlaps(x, y, r, p, q, pos, radii, head, link, grid, r_max, touch, out)
            if n_hit == 0:
                break
            # The nearest overlapping front disc along the front, ahead of q or behind p.
            ahead, behind, hit, forward = nxt[q], prv[p], -1, True
            for _ in range(n_front):
                if ahead >= 0 and _in(ahead, out, n_hit):
                    hit = ahead
                    break
                if behind >= 0 and _in(behind, out, n_hit):
                    hit, forward = behind, False
                    break
                ahead, behind = _walk(ahead, nxt), _walk(behind, prv)
            if hit < 0 or n_front <= 3:
                break
            lo, hi = (p, hit) if forward else (hit, q)
            k = nxt[lo]
            while k != hi:
                front[k] = False
                n_front -= 1
                k = nxt[k]
            nxt[lo] = hi
            prv[hi] = lo
            p, q = lo, hi
        if n_hit > 0:
            # Clash with an interior disc: close p (rare; the radius is kept for the next try).
            clashes += 1
            if n_front <= 3:
                return pos, placed, clashes
            if prv[p] < 0:
                size = _heap_pop(hkey, hval, size)
                continue
            front[p] = False
            n_front -= 1
            nxt[prv[p]] = nxt[p]
            prv[nxt[p]] = prv[p]
            continue
        k = placed
        pos[k, 0], pos[k, 1] = x, y
        nxt[p], prv[k], nxt[k], prv[q] = k, p, q, k
        front[k] = True
        n_front += 1
        i, j = _cell(x, y, grid)
        link[k] = head[j * nx + i]
        head[j * nx + i] = k
        size = _heap_push(hkey, hval, size, _metric(x, y, centre, half), k)
        placed += 1
    return pos, placed, clashes


@njit(**JIT)
def _hold(j, held, queue, tail):
    """Mark disc j held and queue it; returns the new queue length."""
    held[j] = True
    queue[tail] = j
    return tail + 1


@njit(**JIT)
def _bootstrap(indptr, indices, seeds):
    """Discs held rigidly, grown from the mutually bonded ``seeds`` by two extensions of a
    rigid body of discs pinned at their contact points: a disc with two bonds to the body
    (3 dofs, 4 constraints), and two bonded discs with one bond each to the body (6 dofs,
    6 constraints: a three-pin arch, rigid unless its pins are collinear)."""
    n = len(indptr) - 1
    held = np.zeros(n, np.bool_)
    count = np.zeros(n, np.int64)
    queue = np.empty(n, np.int64)
    tail = 0
    for s in seeds:
        tail = _hold(s, held, queue, tail)
    head = 0
    while head < tail:
        i = queue[head]
        head += 1
        for a in range(indptr[i], indptr[i + 1]):
            j = indices[a]
            if held[j]:
                continue
            count[j] += 1
            if count[j] >= 2:
                tail = _hold(j, held, queue, tail)
                continue
            for b in range(indptr[j], indptr[j + 1]):
                k = indices[b]
                if not held[k] and count[k] >= 1:
                    tail = _hold(j, held, queue, tail)
                    tail = _hold(k, held, queue, tail)
                    break
    return held


def rigid_body(n, contacts, near):
    """Mask of the discs held rigidly by their bonds (a bond pins two discs at its contact
    point: k_n and k_s, no moment), grown from the bonded triangle nearest disc ``near`` by
    the extensions of ``_bootstrap``. A disc with one bond (it can roll on it), or a cluster
    hinged on one bond, is left out. All False if no bonded triangle exists."""
    from scipy.sparse import coo_matrix

    ones = np.ones(len(contacts))
    adjacency = coo_matrix((ones, (contacts[:, 0], contacts[:, 1])), shape=(n, n))
    adjacency = (adjacency + adjacency.T).tocsr()
    adjacency.sort_indices()
    indptr, indices = adjacency.indptr.astype(np.int64), adjacency.indices.astype(np.int64)
    # Discs by distance from ``near`` in bonds, and the first one with two bonded neighbours.
    from scipy.sparse.csgraph import breadth_first_order

    for i in breadth_first_order(adjacency, near, directed=False, return_predecessors=False):
        nbrs = indices[indptr[i]:indptr[i + 1]]
        for j in nbrs:
            common = np.intersect1d(nbrs, indices[indptr[j]:indptr[j + 1]])
            if len(common):
                return _bootstrap(indptr, indices, np.array([i, j, common[0]], np.int64))
    return np.zeros(n, bool)


def base_chain(radii, x_start, x_end):
    """Centres of a chain of touching discs resting on the line y = 0, from x_start down to
    past x_end: radii[0], radii[1], ... in order (centre spacing 2 sqrt(r_i r_i+1))."""
    x = [x_start]
    while x[-1] > x_end:
        i = len(x) - 1
        x.append(x[-1] - 2 * math.sqrt(radii[i] * radii[i + 1]))
    return np.column_stack([x, radii[:len(x)]])


def random_packing(width: float, height: float, diameter: float, size_ratio: float = 1.5,
                   seed: int = 0, gap_tolerance: float = GAP_TOLERANCE):
    """Dense random packing of discs of mean diameter ``diameter`` (m) in [0, width] x
    [0, height], radii uniform with r_max/r_min = ``size_ratio``; bonds between discs whose gap
    is below ``gap_tolerance`` x diameter. Returns (Packing, PackingStats).

    InputError if the bonded discs fall apart (main body below 90 % of the discs).
    """
    from demfat.bonding import bonded_packing, bonds_within

    if not size_ratio >= 1:
        raise ValueError("size_ratio must be >= 1")
    r_mean = diameter / 2
    r_min = 2 * r_mean / (1 + size_ratio)
    r_max = size_ratio * r_min
    margin = 4 * r_max
    region = np.array([-margin, 0.0, width + margin, height + margin])
    size = 2 * r_max
    x0, y0 = -margin - 4 * size, -4 * size
    grid = np.array([x0, y0, size, math.ceil((width + 2 * margin + 8 * size) / size),
                     math.ceil((height + margin + 8 * size) / size)])
    # Growth from the base line y = 0 upwards: the front disc of least height first.
    centre, half = np.zeros(2), np.array([np.inf, 1.0])
    n_guess = int(1.2 * (width + 4 * margin) * (height + 2 * margin) / (math.pi * r_mean**2))
    n_guess += 1000
    while True:
        radii = r_min + (r_max - r_min) * uniform_draws(seed, n_guess)
        base = base_chain(radii, width + 2 * margin, -2 * margin)
        pos, placed, clashes = advancing_front(radii, base, False, centre, half, region, grid,
                                               TOUCH * diameter)
        if placed >= 0:
            break
        n_guess *= 2
    pos, radii = pos[:placed], radii[:placed]
    inside = ((pos[:, 0] >= 0) & (pos[:, 0] <= width) & (pos[:, 1] >= 0)
              & (pos[:, 1] <= height))
    pos, radii = pos[inside], radii[inside]
    pairs = bonds_within(pos, 2 * r_max + gap_tolerance * diameter)
    gap = (np.linalg.norm(pos[pairs[:, 1]] - pos[pairs[:, 0]], axis=1)
           - radii[pairs[:, 0]] - radii[pairs[:, 1]])
    pairs = pairs[gap < gap_tolerance * diameter + TOUCH * diameter]
    near = int(np.argmin(np.abs(pos[:, 0] - width / 2) + pos[:, 1]))
    keep = rigid_body(len(radii), pairs, near)
    if keep.sum() < MAIN_BODY * len(radii):
        raise InputError(f"random packing (seed {seed}): the bonded discs fall apart, the "
                         f"rigid main body holds {keep.sum()} of {len(radii)} discs; raise the "
                         "gap tolerance")
    index = np.cumsum(keep) - 1
    pairs = index[pairs[keep[pairs[:, 0]] & keep[pairs[:, 1]]]]
    pos, radii = pos[keep], radii[keep]
    packing = bonded_packing(np.ascontiguousarray(pos), radii, pairs, (0.0, 0.0, width, height))
    stats = PackingStats("random", packing.n_particles, packing.n_contacts,
                         packing_fraction(pos, radii, (0.0, 0.0, width, height), 2 * r_max),
                         2 * packing.n_contacts / packing.n_particles,
                         int(len(keep) - keep.sum()), seed)
    return packing, stats


def packing_fraction(positions, radii, box, inset):
    """Disc area over area, counting the discs whose centre lies in ``box`` inset by
    ``inset`` on every side (away from the edges, where the box cuts the discs)."""
    x0, y0, x1, y1 = box[0] + inset, box[1] + inset, box[2] - inset, box[3] - inset
    if x1 <= x0 or y1 <= y0:
        x0, y0, x1, y1 = box
    inner = ((positions[:, 0] >= x0) & (positions[:, 0] < x1) & (positions[:, 1] >= y0)
             & (positions[:, 1] < y1))
    return float(np.pi * (radii[inner] ** 2).sum() / ((x1 - x0) * (y1 - y0)))
