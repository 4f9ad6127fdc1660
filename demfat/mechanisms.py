"""Free bodies that broken bonds leave, and the degrees of freedom that remove them.

A disc whose bonds are all broken, a cluster no intact bond joins to the constraints, or a
disc or cluster held by a single bond (a bond pins two discs at its contact point, with no
moment: the cluster turns about it) is a zero-energy mode of the stiffness K: the
factorisation is singular, although the mode carries no load and the rest of the specimen has
a well-defined equilibrium.

Two searches find such modes:

* detached bodies: the parts of the intact bond graph that hold no constrained dof; every
  dof of theirs is fixed. At set-up they are the connected components (scipy.sparse.csgraph);
  afterwards only a newly broken bond can cut a part off, and a search grown from its two
  ends finds it (demfat.bond_graph.detached_near), at a cost independent of the packing's size;
* hinged clusters: around given discs (the ends of newly broken bonds), the stiffness of the
  discs within ``HOPS`` intact bonds of them with the discs beyond held fixed; its null space
  N (eigenvalues below ``NULL_TOL`` of the largest) holds every mode local to that
  neighbourhood, and the dofs S chosen by a QR factorisation of N^T with column pivoting
  (Businger & Golub 1965, Numer. Math. 7:269-276) make N_S invertible. A neighbourhood whose
  discs its bonds hold rigidly, two pinned points each (``_held_rigidly``), has none, and
  most do: their stiffness is not formed.

Fixing S changes no force: any solution u of K u = f plus N c, with c chosen so that u_S = 0,
is still a solution, so the fixed dofs carry no reaction and every bond's force is that of
the singular system's equilibrium. That holds only for a mode with no load on it (f . N = 0):
a loaded free body is a specimen that has come apart, refused as a singular stiffness.
"""

import numpy as np

from demfat.bond_graph import detached_near, disc_bonds, neighbourhood, touching
from demfat.contact import stiffness_triplets
from demfat.errors import SingularStiffness

#: Intact bonds from the broken bonds' discs over which a hinged cluster is searched.
HOPS = 4
#: Eigenvalue of the neighbourhood's stiffness, relative to its largest, below which a mode
#: counts as zero-energy (round-off of the dense eigensolver is ~1e-16).
NULL_TOL = 1e-10
#: Factor over NULL_TOL by which the Cholesky bound must clear it for a neighbourhood to be
#: taken as free of null modes without the eigensolver: well above its round-off (~1e-16).
CERTAIN = 10.0
#: Shear over normal stiffness of a bond from which it counts as pinning its contact point
#: in the graph test of a rigid neighbourhood (``_held_rigidly``); weaker bonds go to the
#: eigensolver.
SHEAR_MIN = 1e-3
#: Load on a mode, relative to the largest load on any disc, above which it is loaded.
LOAD_TOL = 1e-9


def _adjacency(n, contacts):
    from scipy.sparse import coo_matrix

    ones = np.ones(len(contacts))
    a = coo_matrix((ones, (contacts[:, 0], contacts[:, 1])), shape=(n, n))
    return (a + a.T).tocsr()


def _check_unloaded(load, dofs, modes, what):
    """SingularStiffness if the load does work on the modes (columns over ``dofs``)."""
    scale = max(float(np.abs(load).max()), 1e-300)
    if len(dofs) and np.abs(load[dofs] @ modes).max() > LOAD_TOL * scale:
        raise SingularStiffness(f"stiffness matrix became singular: {what} carrying load is "
                                "held by no intact bond (the specimen has come apart)")


def detached(packing, damage, constrained):
    """Discs of the components of the intact bond graph that hold no constrained particle
    (the whole graph: at set-up)."""
    from scipy.sparse.csgraph import connected_components

    n = packing.n_particles
    intact = packing.contacts[np.asarray(damage) < 1.0]
    _, label = connected_components(_adjacency(n, intact), directed=False)
    anchored = np.zeros(label.max() + 1, bool)
    anchored[label[np.asarray(constrained, np.int64)]] = True
    return np.flatnonzero(~anchored[label])


def _local(dofs, full):
    """Positions of dofs ``full`` in the sorted ``dofs``, -1 for those not there."""
    at = np.minimum(np.searchsorted(dofs, full), max(len(dofs) - 1, 0))
    return np.where(dofs[at] == full, at, -1) if len(dofs) else np.full(full.shape, -1)


def _no_null_space(k):
    """True if every eigenvalue of the symmetric k is above CERTAIN NULL_TOL lambda_max, by
    bounds a Cholesky factor k = L L^T gives at a fraction of the cost of the eigenvalues:
    lambda_min = 1 / ||L^-1||_2^2 >= 1 / ||L^-1||_F^2 and lambda_max <= ||k||_F (Golub &
    Van Loan, Matrix Computations, 4th ed., Sec. 2.3.2 and 4.2). False if k is not positive
    definite or the bound does not decide."""
    from scipy.linalg import LinAlgError, cholesky
    from scipy.linalg.lapack import dtrtri

    try:
        factor = cholesky(k, lower=True, check_finite=False)
    except LinAlgError:
        return False
    inverse, info = dtrtri(factor, lower=1)
    return not info and 1.0 / (inverse ** 2).sum() > CERTAIN * NULL_TOL * np.linalg.norm(k)


def _held_rigidly(graph, kn, ks, damage, region):
    """True if, with the discs beyond ``region`` (sorted) held, every disc of it is held
    too: a bond pins its two discs together at its contact point (normal and shear springs,
    ``SHEAR_MIN``), and a disc with two distinct points pinned to held discs has no rigid
    motion left in the plane. Grown disc by disc from the discs beyond until none is added;
    a sufficient condition for the region's stiffness to have no null space, at the cost of
    a walk over its bonds instead of a dense factorisation."""
    counts = graph.indptr[region + 1] - graph.indptr[region]
    disc = np.repeat(np.arange(len(region)), counts)
    other, bonds = disc_bonds(graph, region)
    usable = (damage[bonds] < 1.0) & (kn[bonds] > 0.0) & (ks[bonds] >= SHEAR_MIN * kn[bonds])
    disc, other = disc[usable], _local(region, other[usable])  # -1: a disc beyond
    pinned = np.bincount(disc[other < 0], minlength=len(region))  # bonds to discs held
    inner = other >= 0
    ends = [[] for _ in region]  # each disc's bonds to other discs of the region
    for i, j in zip(disc[inner].tolist(), other[inner].tolist()):
        ends[i].append(j)
    held = pinned >= 2
    queue = np.flatnonzero(held).tolist()
    while queue:
        for j in ends[queue.pop()]:
            if not held[j]:
                pinned[j] += 1
                if pinned[j] >= 2:
                    held[j] = True
                    queue.append(j)
    return bool(held.all())


def region_stiffness(packing, graph, kn, ks, damage, fixed_dofs, region):
    """(dofs, k): the dofs of discs ``region`` (sorted) less ``fixed_dofs``, and the dense
    stiffness over them of the intact bonds at full stiffness, the discs beyond held."""
    dofs = (3 * region[:, None] + np.arange(3)).ravel()
    dofs = dofs[~np.isin(dofs, fixed_dofs)]
    bonds = touching(graph, damage, region)
    rows, cols, vals = stiffness_triplets(packing.contacts[bonds], packing.normals[bonds],
                                          packing.arms[bonds], packing.radii, kn[bonds],
                                          ks[bonds], np.zeros(len(bonds)))
    rows, cols = _local(dofs, rows), _local(dofs, cols)
    keep = (rows >= 0) & (cols >= 0)
    k = np.zeros((len(dofs), len(dofs)))
    np.add.at(k, (rows[keep], cols[keep]), vals[keep])
    return dofs, k


def hinged_modes(packing, graph, kn, ks, damage, fixed_dofs, around, load, hops=HOPS):
    """Dofs (3 p + k, k = 0 u_x, 1 u_y, 2 theta) to fix that remove the zero-energy modes
    local to the ``hops``-bond neighbourhood of discs ``around`` (``graph``: the packing's
    BondGraph); ``fixed_dofs`` are already held. ``load`` is the (3 n,) load in the
    stiffness's dofs. The intact bonds enter at full stiffness: the null space of a sum of
    positive multiples of b b^T does not depend on the multiples, so the pins depend on which
    bonds are broken, not on the others' damage. A neighbourhood the graph test holds
    rigidly (``_held_rigidly``) has none, and its stiffness is not formed."""
    damage = np.asarray(damage, float)
    region = neighbourhood(graph, damage, np.asarray(around, np.int64), hops)
    if _held_rigidly(graph, kn, ks, damage, region):
        return np.zeros(0, np.int64)
    dofs, k = region_stiffness(packing, graph, kn, ks, damage, fixed_dofs, region)
    if not len(dofs) or _no_null_space(k):
        return np.zeros(0, np.int64)
    values, vectors = np.linalg.eigh(k)
    modes = vectors[:, values < NULL_TOL * max(values.max(), 1e-300)]
    if not modes.shape[1]:
        return np.zeros(0, np.int64)
    _check_unloaded(load, dofs, modes, "a cluster")
    from scipy.linalg import qr

    # Rotations first: of equally good pivots the rotation is taken (a disc on one bond).
    order = np.argsort(2 - dofs % 3, kind="stable")
    _, _, pivots = qr(modes[order].T, pivoting=True, mode="economic")
    return np.sort(dofs[order][pivots[:modes.shape[1]]])


def free_body_dofs(packing, graph, kn, ks, damage, fixed_dofs, broken, load, everywhere):
    """Dofs (3 p + k) to fix, beyond ``fixed_dofs``, that remove the free bodies the
    ``broken`` contacts leave: every dof of a detached body, and the pivots of the hinged
    clusters around each broken contact in turn, the pins found so far held (module
    docstring). ``graph``: the packing's BondGraph; ``load``: (3 n,) in the stiffness's dofs.
    ``everywhere``: detached bodies are searched in the whole graph (at set-up), else only
    those ``broken`` (newly, all else held) cut off."""
    fixed_dofs = np.asarray(fixed_dofs, np.int64)
    constrained = np.unique(fixed_dofs // 3)
    if everywhere:
        loose = detached(packing, damage, constrained)
    else:
        loose = detached_near(graph, damage, set(constrained.tolist()), broken)
    body = np.setdiff1d((3 * loose[:, None] + np.arange(3)).ravel(), fixed_dofs)
    if len(body):
        _check_unloaded(load, body, np.eye(len(body)), "a detached part")
    held = np.union1d(fixed_dofs, body)
    for c in np.asarray(broken, np.int64):
        around = np.setdiff1d(packing.contacts[c], loose)
        if len(around):
            held = np.union1d(held, hinged_modes(packing, graph, kn, ks, damage, held, around,
                                                 load))
    return np.setdiff1d(held, fixed_dofs)
