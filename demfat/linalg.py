"""Small dense kernels for the low-rank updates of the implicit solver."""

import numpy as np

from demfat._jit import JIT, njit


@njit(**JIT)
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
    z = y.copy()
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
