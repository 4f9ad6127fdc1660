"""Small dense and sparse kernels for the low-rank updates of the implicit solver."""

import numpy as np

from demfat._jit import INLINE, JIT, njit

#: det(K)/det(K_b) below which an active update is taken as singular.
DET_MIN = 1e-12


@njit(**INLINE)
def capacitance_solve(g, w, y):
    """Solve (I - G diag(w)) z = y by Gaussian elimination with partial pivoting.

    This is the capacitance system of a Woodbury update K = K_b - U diag(w) U^T with
    G = U^T K_b^-1 U and y = U^T K_b^-1 f; z = U^T K^-1 f. Returns z and det(I - G diag(w)),
    which equals det(K) / det(K_b): it falls to zero when the update makes K singular.
    """
    n = len(y)
    a = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            a[i, j] = -g[i, j] * w[j]
        a[i, i] += 1.0
    z = np.empty(n)
    for i in range(n):
        z[i] = y[i]
    det = 1.0
    for k in range(n):
        piv = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                piv = i
        if big == 0.0:
            return z, 0.0
        if piv != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[piv, j]
                a[piv, j] = tmp
            tmp = z[k]
            z[k] = z[piv]
            z[piv] = tmp
            det = -det
        det *= a[k, k]
        for i in range(k + 1, n):
            f = a[i, k] / a[k, k]
            if f != 0.0:
                for j in range(k, n):
                    a[i, j] -= f * a[k, j]
                z[i] -= f * z[k]
    for k in range(n - 1, -1, -1):
        s = z[k]
        for j in range(k + 1, n):
            s -= a[k, j] * z[j]
        z[k] = s / a[k, k]
    return z, det


@njit(**JIT)
def active_update(g, y, ids, damage, damage_base, kn, ks):
    """Weights w = (D - D_b)(k_n, k_s) of the active contacts, interleaved, and the solution
    of their capacitance system (see ``capacitance_solve``): returns w, z, det."""
    n = len(ids)
    w = np.empty(2 * n)
    for k in range(n):
        c = ids[k]
        dd = damage[c] - damage_base[c]
        w[2 * k] = dd * kn[c]
        w[2 * k + 1] = dd * ks[c]
    z, det = capacitance_solve(g, w, y)
    return w, z, det


@njit(**JIT)
def elimination_tree(indptr, indices):
    """Parent of each node in the elimination tree of a symmetric matrix A (CSC pattern, both
    triangles or the upper one), -1 for a root: Liu's algorithm with path compression (Liu
    1990, "The role of elimination trees in sparse factorization"). Every nonzero L_ij of
    its Cholesky factor has i on the tree path from j to the root, so that path holds the
    nonzeros of L^-1 e_j and everything x_j of L^-T y depends on."""
    n = len(indptr) - 1
    identity = np.arange(n)
    return permuted_elimination_tree(indptr, indices, identity, identity)


@njit(**JIT)
def permuted_elimination_tree(indptr, indices, order, position):
    """``elimination_tree`` of P A P^T without forming it: column k of P A P^T is column
    ``order[k]`` of A, and row i of A is row ``position[i]`` of P A P^T (``position`` the
    inverse of ``order``)."""
    n = len(indptr) - 1
    parent = np.empty(n, np.int64)
    ancestor = np.empty(n, np.int64)
    for k in range(n):
        parent[k] = ancestor[k] = -1
    for k in range(n):
        c = order[k]
        for q in range(indptr[c], indptr[c + 1]):
            i = position[indices[q]]
            while i != -1 and i < k:
                step = ancestor[i]
                ancestor[i] = k
                if step == -1:
                    parent[i] = k
                i = step
    return parent


@njit(**JIT)
def reach(parent, start, mark, found):
    """Sorted nodes on the elimination-tree paths from ``start`` to the root: a superset of
    the nonzeros of L^-1 b for b with nonzeros at ``start`` (Gilbert-Peierls), and equally
    of every x_i that x_start of L^-T y depends on; its cost is its length, not the entries
    of L it touches. Nodes already set in ``mark`` end a path and are not returned; ``mark``
    is left set on the returned nodes. ``found`` (n) is scratch."""
    count = 0
    for t in range(len(start)):
        j = start[t]
        while j >= 0 and not mark[j]:
            mark[j] = True
            found[count] = j
            count += 1
            j = parent[j]
    # Heapsort (Williams 1964) of found[:count], one sift-down loop for both phases: a few
    # lines where np.sort compiles numba's generic quicksort. Ascending is a topological
    # order: parents have larger indices.
    heap, end = count // 2, count
    while end > 1:
        if heap > 0:  # building the heap
            heap -= 1
            root = heap
        else:  # the largest to the end
            end -= 1
            found[0], found[end] = found[end], found[0]
            root = 0
        value = found[root]
        while 2 * root + 1 < end:
            child = 2 * root + 1
            if child + 1 < end and found[child + 1] > found[child]:
                child += 1
            if found[child] <= value:
                break
            found[root] = found[child]
            root = child
        found[root] = value
    order = np.empty(count, found.dtype)
    for t in range(count):
        order[t] = found[t]
    return order


@njit(**INLINE)
def _collect(order, work, mark):
    """The rows ``order`` of ``work`` (n, m), which is left zero there, ``mark`` cleared."""
    values = np.empty((len(order), work.shape[1]))
    for t in range(len(order)):
        j = order[t]
        for r in range(work.shape[1]):
            values[t, r] = work[j, r]
            work[j, r] = 0.0
        mark[j] = False
    return values


@njit(**JIT)
def sparse_triangular_solve(indptr, indices, data, diag, unit, parent, rhs_index, rhs_value,
                            work, mark, stack):
    """X = T^-1 B for a sparse lower-triangular T (CSC) and m sparse right-hand sides that
    share their nonzero rows ``rhs_index`` (values ``rhs_value``, (k, m)): Gilbert-Peierls.

    Only the nodes on the elimination-tree paths of those rows are visited (``parent``, see
    ``elimination_parents``; the same reach serves all m columns). ``diag`` is T's diagonal (ignored when ``unit``). ``work`` (n, m,
    zero), ``mark`` (n, False) and ``stack`` (n) are scratch arrays, returned clean. Returns
    the sorted nonzero rows of X and their values, (count, m).
    """
    order = reach(parent, rhs_index, mark, stack)
    count = len(order)
    m = rhs_value.shape[1]
    for t in range(len(rhs_index)):
        for r in range(m):
            work[rhs_index[t], r] += rhs_value[t, r]
    xj = np.empty(m)  # x_j held apart from work: the compiler need not reload it per entry
    for t in range(count):
        j = order[t]
        for r in range(m):
            xj[r] = work[j, r] if unit else work[j, r] / diag[j]
            work[j, r] = xj[r]
        for q in range(indptr[j], indptr[j + 1]):
            i = indices[q]
            if i > j:
                lij = data[q]
                for r in range(m):
                    work[i, r] -= lij * xj[r]
    return order, _collect(order, work, mark)


@njit(**JIT)
def supernode_ends(indptr, indices, parent):
    """Last column (int32) of the fundamental supernode of each column of a lower-triangular
    L (CSC, each column's rows ascending, its diagonal first): columns j and j + 1 are in one
    when j + 1 is j's parent and j's rows below its diagonal are column j + 1's rows (Liu, Ng
    & Peyton 1993, SIAM J. Matrix Anal. Appl. 14, 242-252). A run of such columns is a dense
    triangle over the rows below it, which all its columns share."""
    n = len(indptr) - 1
    end = np.empty(n, np.int32)
    for j in range(n - 1, -1, -1):
        end[j] = j
        if j == n - 1 or parent[j] != j + 1:
            continue
        below, next_ = indptr[j] + 1, indptr[j + 1]
        length = indptr[j + 1] - below
        if length != indptr[j + 2] - next_:
            continue
        same = True
        for q in range(length):
            if indices[below + q] != indices[next_ + q]:
                same = False
                break
        if same:
            end[j] = end[j + 1]
    return end


@njit(**JIT)
def supernodal_unit_lower_solve(indptr, indices, data, ends, parent, rhs_index, rhs_value,
                                work, mark, stack):
    """``sparse_triangular_solve`` with a unit diagonal, bit for bit, for an L whose columns
    hold their rows ascending, the diagonal first, and ``ends`` its ``supernode_ends``.

    Each entry of ``work`` takes the same subtractions in the same order (its columns
    ascending), but each fundamental supernode on the reach is done at once: its own rows
    and the rows below it that all its columns share are gathered once, transposed so that
    every inner loop runs along contiguous values of L, and the rows below are updated from
    four columns a pass; the columns' row indices are read once per supernode, not once per
    entry. Returns the sorted reach and the values on it, (count, m)."""
    m = rhs_value.shape[1]
    order = reach(parent, rhs_index, mark, stack)
    count = len(order)
    widest = longest = 0
    t = 0
    while t < count:
        j0 = order[t]
        j1 = ends[j0]  # the supernode's columns after j0 are j0's ancestors: on the reach
        widest = max(widest, j1 - j0 + 1)
        longest = max(longest, indptr[j1 + 1] - indptr[j1] - 1)
        t += j1 - j0 + 1
    own = np.empty((m, widest))  # x on the supernode's own rows
    below = np.empty((m, longest))  # work on the rows below it
    for t in range(len(rhs_index)):
        for r in range(m):
            work[rhs_index[t], r] += rhs_value[t, r]
    t = 0
    while t < count:
        j0 = order[t]
        b = ends[j0] - j0 + 1
        for r in range(m):
            for c in range(b):
                own[r, c] = work[j0 + c, r]
        for c in range(b - 1):  # the dense triangle, column by column
            column = data[indptr[j0 + c] + 1:indptr[j0 + c] + b - c]
            for r in range(m):
                x = own[r, c]
                rest = own[r, c + 1:b]
                for i in range(b - 1 - c):
                    rest[i] -= column[i] * x
        for r in range(m):
            for c in range(b):
                work[j0 + c, r] = own[r, c]
        first = indptr[j0 + b - 1] + 1
        h = indptr[j0 + b] - first
        rows = indices[first:first + h]
        for r in range(m):
            for p in range(h):
                below[r, p] = work[rows[p], r]
        c = 0
        while c + 3 < b:
            a0 = data[indptr[j0 + c] + b - c:]
            a1 = data[indptr[j0 + c + 1] + b - c - 1:]
            a2 = data[indptr[j0 + c + 2] + b - c - 2:]
            a3 = data[indptr[j0 + c + 3] + b - c - 3:]
            for r in range(m):
                x0, x1, x2, x3 = own[r, c], own[r, c + 1], own[r, c + 2], own[r, c + 3]
                w = below[r]
                for p in range(h):
                    v = w[p]
                    v -= a0[p] * x0
                    v -= a1[p] * x1
                    v -= a2[p] * x2
                    v -= a3[p] * x3
                    w[p] = v
            c += 4
        while c < b:
            a0 = data[indptr[j0 + c] + b - c:]
            for r in range(m):
                x0 = own[r, c]
                w = below[r]
                for p in range(h):
                    w[p] -= a0[p] * x0
            c += 1
        for r in range(m):
            for p in range(h):
                work[rows[p], r] = below[r, p]
        t += b
    return order, _collect(order, work, mark)


@njit(**INLINE)
def _back_substitute(indptr, indices, data, y, j):
    """x_j = y_j - sum_{i > j} L_ij x_i (row j of L^T x = y, column j of L), in place."""
    s = y[j]
    for q in range(indptr[j], indptr[j + 1]):
        i = indices[q]
        if i > j:
            s -= data[q] * y[i]
    y[j] = s


@njit(**JIT)
def unit_lower_transpose_solve_at(indptr, indices, data, parent, y, known, targets, stack):
    """Entries ``targets`` of x = L^-T y for a unit lower-triangular L (CSC), without the rest.

    x_j = y_j - sum_{i > j} L_ij x_i needs x on the pattern of column j only, so the work is
    the reach of ``targets`` (their elimination-tree paths, ``parent``), not all of L.
    ``y`` holds x where ``known`` is set and y elsewhere; the entries computed here are
    written back and marked known, so later calls on the same y only add
    what they newly reach. ``stack`` (n) is scratch.
    """
    order = reach(parent, targets, known, stack)  # sets known on the new nodes
    for t in range(len(order) - 1, -1, -1):
        _back_substitute(indptr, indices, data, y, order[t])
    out = np.empty(len(targets))
    for t in range(len(targets)):
        out[t] = y[targets[t]]
    return out


@njit(**JIT)
def supernodal_transpose_solve_at(indptr, indices, data, ends, parent, y, known, targets,
                                  stack):
    """``unit_lower_transpose_solve_at`` bit for bit, for an L whose columns hold their rows
    ascending, the diagonal first, and ``ends`` its ``supernode_ends``: each x_j is summed in
    the same order (its rows ascending), but the rows below a supernode, which its columns
    share, are gathered once for all of them, and those within it read in place: no row
    index is read per entry."""
    order = reach(parent, targets, known, stack)  # sets known on the new nodes
    longest = 0
    for t in range(len(order)):
        j1 = ends[order[t]]
        longest = max(longest, indptr[j1 + 1] - indptr[j1] - 1)
    below = np.empty(longest)
    t = len(order) - 1
    while t >= 0:
        j1 = ends[order[t]]
        low = t  # the new columns of this supernode: order[low..t]
        while low > 0 and order[low - 1] == order[low] - 1 and ends[order[low - 1]] == j1:
            low -= 1
        first = indptr[j1] + 1
        h = indptr[j1 + 1] - first
        for p in range(h):
            below[p] = y[indices[first + p]]
        for u in range(t, low - 1, -1):
            c = order[u]
            s = y[c]
            q = indptr[c] + 1
            for i in range(c + 1, j1 + 1):
                s -= data[q] * y[i]
                q += 1
            for p in range(h):
                s -= data[q + p] * below[p]
            y[c] = s
        t = low - 1
    out = np.empty(len(targets))
    for t in range(len(targets)):
        out[t] = y[targets[t]]
    return out


@njit(**JIT)
def sparse_dots(offsets, indices, values, dense):
    """Dot products of the sparse vectors k (entries offsets[k]:offsets[k+1] of indices,
    values) with one dense vector."""
    m = len(offsets) - 1
    out = np.empty(m)
    for k in range(m):
        s = 0.0
        for q in range(offsets[k], offsets[k + 1]):
            s += values[q] * dense[indices[q]]
        out[k] = s
    return out


@njit(**JIT)
def sparse_dots_many(offsets, indices, values, dense):
    """``sparse_dots`` with each of the m columns of ``dense`` (n, m): (k, m), every entry
    summed in the order ``sparse_dots`` sums it, each sparse vector read once for all m."""
    k, m = len(offsets) - 1, dense.shape[1]
    out = np.zeros((k, m))
    for v in range(k):
        for q in range(offsets[v], offsets[v + 1]):
            a, i = values[q], indices[q]
            for r in range(m):
                out[v, r] += a * dense[i, r]
    return out


@njit(**JIT)
def unit_lower_transpose_solve(indptr, indices, data, y):
    """y <- L^-T y in place for a unit lower-triangular L in CSC (the backward half of an
    LDL^T solve; each column of L is a row of L^T, so this is a gather)."""
    for j in range(len(y) - 1, -1, -1):
        _back_substitute(indptr, indices, data, y, j)


@njit(**JIT)
def unit_lower_solve(indptr, indices, data, y):
    """y <- L^-1 y in place for a unit lower-triangular L in CSC (the forward half of an
    LDL^T solve: a scatter of each column)."""
    for j in range(len(y)):
        yj = y[j]
        if yj != 0.0:
            for q in range(indptr[j], indptr[j + 1]):
                i = indices[q]
                if i > j:
                    y[i] -= data[q] * yj


@njit(**JIT)
def unit_lower_from_cholesky(indptr, indices, data, rows):
    """Rewrite a Cholesky factor C (CSC, diagonal first in each column) in place as the unit
    lower L = C diag(C)^-1 without its exact zeros (the padding of supernodes outside the
    factor's true pattern, which no solve needs): ``indptr`` is updated, the kept values
    move to the front of ``data`` and their row indices are written to ``rows`` (any
    integer type). Returns diag(C)^2 (D of L D L^T) and the count of kept entries."""
    n = len(indptr) - 1
    d2 = np.empty(n)
    count = 0
    start = indptr[0]
    for j in range(n):
        end = indptr[j + 1]
        d = data[start]
        d2[j] = d * d
        indptr[j] = count
        for q in range(start, end):
            i = indices[q]
            if i == j:
                rows[count] = i
                data[count] = 1.0
                count += 1
            elif data[q] != 0.0:
                rows[count] = i
                data[count] = data[q] / d
                count += 1
        start = end
    indptr[n] = count
    return d2, count


@njit(**JIT)
def unit_lower_from_supernodes(first, row_start, value_start, rows, values):
    """The unit lower L and D of a supernodal Cholesky factor C (CHOLMOD's layout, L L^T),
    written over C's own values: supernode k holds columns first[k] .. first[k+1]-1, whose
    rows are rows[row_start[k]:row_start[k+1]] (its own columns first) and whose values are
    a dense column-major block at values[value_start[k]:] with one column per factor column.
    L = C diag(C)^-1 without C's exact zeros (the padding of supernodes outside the factor's
    true pattern) is compacted to the front of ``values``: each entry moves to a position
    at or before its own, after it has been read. Returns CSC indptr (int64) and indices
    (int32) of L, D = diag(C)^2 and the count of entries (L's data is values[:count])."""
    n = first[len(first) - 1]
    indptr = np.empty(n + 1, np.int64)
    indptr[0] = 0
    for k in range(len(first) - 1):
        height = row_start[k + 1] - row_start[k]
        for c in range(first[k + 1] - first[k]):
            base = value_start[k] + c * height
            kept = 1
            for r in range(c + 1, height):
                if values[base + r] != 0.0:
                    kept += 1
            j = first[k] + c
            indptr[j + 1] = indptr[j] + kept
    indices = np.empty(indptr[n], np.int32)
    d2 = np.empty(n)
    for k in range(len(first) - 1):
        height = row_start[k + 1] - row_start[k]
        for c in range(first[k + 1] - first[k]):
            j = first[k] + c
            base = value_start[k] + c * height
            d = values[base + c]
            d2[j] = d * d
            q = indptr[j]
            indices[q] = j
            values[q] = 1.0
            for r in range(c + 1, height):
                v = values[base + r]
                if v != 0.0:
                    q += 1
                    indices[q] = rows[row_start[k] + r]
                    values[q] = v / d
    return indptr, indices, d2, indptr[n]
