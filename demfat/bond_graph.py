"""The bonds of a packing as a graph, and searches over its intact bonds that cost what they
visit, not the size of the packing.

The graph (CSR: each particle's neighbours and the contacts that join them) is built once, the
contacts being fixed; a bond is intact while its damage D < 1, read from the damage array at
search time. The searches are breadth-first (Cormen et al., Introduction to Algorithms, 3rd
ed., Sec. 22.2).
"""

from collections import deque
from typing import NamedTuple

import numpy as np

#: Discs a search for a detached part grows on either side of a broken bond before it takes
#: that side as attached. Detached parts are single discs and small clusters; a part larger
#: than this is the specimen come apart, which the singular stiffness then reports, and the
#: bound keeps the worst case of a broken bond to a few milliseconds of search.
LIMIT = 2_000


class BondGraph(NamedTuple):
    """Particle p's bonds are entries indptr[p]:indptr[p + 1] of ``neighbours`` (the particle
    at the other end) and ``bonds`` (the contact id); ``contacts`` (m, 2) are their ends."""

    indptr: np.ndarray
    neighbours: np.ndarray
    bonds: np.ndarray
    contacts: np.ndarray


def bond_graph(contacts, n_particles):
    """The BondGraph of (m, 2) ``contacts`` among ``n_particles`` particles."""
    contacts = np.asarray(contacts, np.int64)
    ends = contacts.T.ravel()  # every contact from p, then from q
    other = contacts[:, ::-1].T.ravel()
    ids = np.tile(np.arange(len(contacts), dtype=np.int64), 2)
    order = np.argsort(ends, kind="stable")
    indptr = np.zeros(n_particles + 1, np.int64)
    np.cumsum(np.bincount(ends, minlength=n_particles), out=indptr[1:])
    return BondGraph(indptr, other[order], ids[order], contacts)


def disc_bonds(graph, discs):
    """(neighbours, bonds) of every bond of particles ``discs``, concatenated."""
    starts = graph.indptr[discs]
    counts = graph.indptr[discs + 1] - starts
    first = np.cumsum(counts) - counts  # where each disc's row starts in the output
    index = np.repeat(starts - first, counts) + np.arange(counts.sum())
    return graph.neighbours[index], graph.bonds[index]


def _intact_neighbours(graph, damage, p, pending=()):
    """(particle, contact) of particle p's bonds intact (D < 1) or ``pending``."""
    lo, hi = graph.indptr[p], graph.indptr[p + 1]
    return [(q, c) for q, c in zip(graph.neighbours[lo:hi].tolist(),
                                   graph.bonds[lo:hi].tolist())
            if damage[c] < 1.0 or c in pending]


def neighbourhood(graph, damage, around, hops):
    """Sorted particles within ``hops`` intact bonds of particles ``around``."""
    region = set(np.asarray(around).tolist())
    frontier = list(region)
    for _ in range(hops):
        reached = {q for p in frontier for q, _ in _intact_neighbours(graph, damage, p)}
        frontier = list(reached - region)
        region |= reached
    return np.array(sorted(region), np.int64)


def touching(graph, damage, discs):
    """Sorted intact contacts with an end among particles ``discs``."""
    bonds = np.unique(disc_bonds(graph, discs)[1])
    return bonds[damage[bonds] < 1.0]


def _grow(graph, damage, pending, start, other, constrained, limit):
    """The part of particle ``start`` over bonds intact or ``pending``, one disc per step
    (yields None). Returns its discs if it closes; None if it reaches ``other`` (the part is
    the one that held before: "joined") or is "held" (a ``constrained`` particle or
    ``limit`` discs reached), with the reason as the second item."""
    if start in constrained:
        return None, "held"
    seen = {start}
    queue = deque(seen)
    while queue:
        for q, _ in _intact_neighbours(graph, damage, queue.popleft(), pending):
            if q in seen:
                continue
            if q == other:
                return None, "joined"
            if q in constrained or len(seen) >= limit:
                return None, "held"
            seen.add(q)
            queue.append(q)
        yield
    return seen, "closed"


def _cut_off(graph, damage, pending, a, b, constrained, limit):
    """Discs that the broken bond (a, b) cuts off from every constrained particle, given that
    with it intact (and the ``pending`` bonds) they held one: both sides are grown in turn,
    so the search costs about twice the smaller side; the first side to close is the one cut
    off (the other holds the constraint)."""
    fronts = [_grow(graph, damage, pending, a, b, constrained, limit),
              _grow(graph, damage, pending, b, a, constrained, limit)]
    while fronts:
        for front in list(fronts):
            try:
                next(front)
            except StopIteration as stop:
                part, how = stop.value
                if how != "held":
                    return part if how == "closed" else set()
                fronts.remove(front)
    return set()


def detached_near(graph, damage, constrained, broken, limit=LIMIT):
    """Sorted particles that the contacts ``broken`` (D >= 1 in ``damage``) cut off from every
    particle of the set ``constrained``, given that before they broke every part held one.
    Each broken bond is taken in turn, the later ones still intact (``pending``): a part cut
    off is cut off at the bond that first separates it, and stays so. A side that grows to
    ``limit`` discs counts as attached."""
    broken = [int(c) for c in broken]
    pending = set(broken)
    loose = set()
    for c in broken:
        pending.discard(c)
        a, b = graph.contacts[c].tolist()
        if a not in loose:
            loose |= _cut_off(graph, damage, pending, a, b, constrained, limit)
    return np.array(sorted(loose), np.int64)
