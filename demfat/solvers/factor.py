"""The implicit solver's factorisation K0 = P^T L D L^T P, and solves restricted to a reach.

The stiffness is symmetric positive definite once the constraints are removed, so a Cholesky
factorisation stores half of an LU. CHOLMOD's supernodal Cholesky (Chen, Davis, Hager &
Rajamanickam 2008; the library of cvxopt's wheel called directly, ``cholmod_lib``, so that
the interpreter lock is released, else through cvxopt) computes P K0 P^T = C C^T with its own fill-reducing
ordering; it is rewritten once as a unit lower L = C diag(C)^-1 and D = diag(C)^2 in CSC
arrays (float64 values, int32 row indices, the exact zeros of supernodal padding dropped),
on which the solver's own sparse triangular solves run (``demfat.linalg``); the batched
forward solve takes the fundamental supernodes of that L as dense blocks. Where cvxopt is
not installed, SuperLU (scipy) in symmetric mode gives the same L D L^T to round-off.
"""

import ctypes

import numpy as np

from demfat.interrupt import TWO_CORES, both
from demfat.solvers.cholmod_lib import DirectFactor, library, release_pages, supernodes
from demfat.linalg import (permuted_elimination_tree, reach, sparse_triangular_solve,
                           supernodal_transpose_solve_at, supernodal_unit_lower_solve,
                           supernode_ends,
                           unit_lower_from_cholesky, unit_lower_from_supernodes,
                           unit_lower_solve, unit_lower_transpose_solve,
                           unit_lower_transpose_solve_at)


def _supernodes(factor, n):
    """``cholmod_lib.supernodes`` of a cvxopt CHOLMOD factor (a capsule), or None."""
    capsule_name = ctypes.pythonapi.PyCapsule_GetName
    capsule_name.restype, capsule_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    pointer = ctypes.pythonapi.PyCapsule_GetPointer
    pointer.restype, pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    name = capsule_name(factor)
    if name != b"CHOLMOD FACTOR D L":
        return None
    return supernodes(pointer(factor, name), n)


def _direct_factor(k0, order):
    """(perm, factor, supernodes) from CHOLMOD called directly (``cholmod_lib``: the
    interpreter lock released, so Ctrl-C is answered while it runs), or None where the
    library or its layout is not the expected one."""
    lib = library()
    if lib is None:
        return None
    try:
        factor = DirectFactor(lib, k0, order)
    except LookupError:
        return None
    arrays = supernodes(factor.address, k0.shape[0])
    return None if arrays is None else _in_place(factor, arrays)


def _in_place(factor, arrays):
    """(perm, factor, supernodal blocks) from ``supernodes``' arrays."""
    *blocks, ordering = arrays
    perm = np.empty(len(ordering), np.int64)
    perm[ordering] = np.arange(len(ordering))  # row k of the factor is dof ordering[k]
    return perm, factor, blocks


def _cholmod_factor(k0, order=None):
    """(lower, perm, factor, supernodes) of K0 from CHOLMOD: perm[i] is the factor row of
    dof i. Where the supernodes can be read in place (``_supernodes``), lower is None and
    CHOLMOD's factor is returned with its supernodal arrays, to be rewritten in place later
    (``SparseFactor._rewrite``); otherwise lower = (indptr, indices, data, diag) of the unit
    L and D, copied out through cvxopt's getfactor (16 bytes per entry more at the peak),
    and the factor is not kept. Raises RuntimeError if K0 is not positive definite."""
    direct = _direct_factor(k0, order)
    if direct is not None:
        return None, *direct
    import scipy.sparse as sp
    from cvxopt import cholmod, matrix, spmatrix

    n = k0.shape[0]
    low = sp.tril(k0, format="coo")
    a = spmatrix(low.data, low.row.astype(np.int64), low.col.astype(np.int64), (n, n))
    del low
    options = dict(cholmod.options)
    cholmod.options.clear()
    cholmod.options.update(supernodal=2)  # supernodal L L^T
    try:
        if order is None:
            factor = cholmod.symbolic(a, uplo="L")
        else:
            given = matrix(np.asarray(order, np.int64).tolist(), tc="i")
            factor = cholmod.symbolic(a, p=given, uplo="L")
        cholmod.numeric(a, factor)
    except ArithmeticError as exc:
        raise RuntimeError(f"not positive definite (CHOLMOD, column {exc})") from None
    finally:
        cholmod.options.clear()
        cholmod.options.update(options)
    del a
    arrays = _supernodes(factor, n)
    if arrays is not None:
        return None, *_in_place(factor, arrays)
    perm = np.empty(n, np.int64)
    # P b for b = 0, 1, ..., n-1 is the ordering itself: row k of the factor is dof order[k].
    ordering = matrix(np.arange(n, dtype=float))
    cholmod.solve(factor, ordering, sys=7)
    perm[np.asarray(ordering, float).ravel().astype(np.int64)] = np.arange(n)
    del ordering
    lower = cholmod.getfactor(factor)
    del factor
    indptr, indices, data = lower.CCS
    del lower
    indptr = np.asarray(indptr, np.int64).ravel()
    data = np.asarray(data).ravel()
    indices = np.asarray(indices).ravel()
    if not np.array_equal(indices[indptr[:-1]], np.arange(n)):
        raise RuntimeError("CHOLMOD factor without a leading diagonal")
    rows = np.empty(len(indices), np.int32 if n < 2**31 else np.int64)
    diag, count = unit_lower_from_cholesky(indptr, indices, data, rows)
    del indices
    return (indptr, rows[:count], data[:count], diag), perm, None, None  # views, no copy


def _cholmod_available():
    try:
        import cvxopt.cholmod  # noqa: F401
    except ImportError:
        return False
    return True


class SparseFactor:
    """K0 = Pr^T L U Pc^T with full solves and sparse solves of local vectors.

    With symmetric pivoting (Pc = Pr^T: CHOLMOD always, SuperLU's symmetric mode on an SPD
    matrix) U = D L^T and u^T K0^-1 v = (L^-1 Pr u)^T D^-1 (L^-1 Pr v): one sparse solve per
    vector. Otherwise (SuperLU only) the second factor is a sparse solve with U^T.
    """

    #: "cholmod", "superlu", or None for CHOLMOD where cvxopt is installed.
    backend = None

    def __init__(self, k0, order=None):
        """Factorise ``k0`` (CSC); ``order``, an elimination order of its rows (first to
        last), is offered to CHOLMOD against its own (``nested_dissection``)."""
        n = k0.shape[0]
        backend = self.backend or ("cholmod" if _cholmod_available() else "superlu")
        self.backend_used = backend
        self.lu = self._lower = None
        if backend == "cholmod":
            lower, perm, self._cholmod, self._supernodes = _cholmod_factor(k0, order)
            if lower is not None:
                *self._lower, self._diag = lower
            self._perm_r = self._perm_c = perm
        else:
            import scipy.sparse.linalg as spla

            self.lu = spla.splu(k0, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                options=dict(SymmetricMode=True))
            lower = self.lu.L
            self._lower = (lower.indptr, lower.indices, lower.data)
            del lower
            self._perm_r = self.lu.perm_r.astype(np.int64)
            self._perm_c = self.lu.perm_c.astype(np.int64)
            self._diag = self.lu.U.diagonal()
        self._symmetric = bool(np.array_equal(self._perm_r, self._perm_c))
        # The elimination tree of the ordered K0 bounds every reach (of L, and of U^T, whose
        # pattern is L's under diagonal pivoting).
        order = np.empty(n, np.int64)
        order[self._perm_r] = np.arange(n)
        self._parent = permuted_elimination_tree(k0.indptr, k0.indices, order, self._perm_r)
        del order
        self._ut = None
        self._ends = None  # ``supernodes``
        self._work = np.zeros(n)
        self._scratch = [Scratch(n), None]  # this thread's, a second half's (split_together)
        self._mark, self._stack = self._scratch[0].mark, self._scratch[0].stack

    @property
    def _l(self):
        """(indptr, indices, data) of the unit lower L in CSC."""
        if self._lower is None:
            self._rewrite()
        return self._lower

    @property
    def _udiag(self):
        """D of K0 = P^T L D L^T P."""
        if self._lower is None:
            self._rewrite()
        return self._diag

    def prepare_restricted(self):
        """Make the factor ready for restricted solves (``_rewrite``, ``supernodes``) now,
        where the caller chooses, rather than at the first restricted solve."""
        if self._lower is None:
            self._rewrite()
        self.supernodes()

    def supernodes(self):
        """``supernode_ends`` of CHOLMOD's L (its columns' rows ascending, the diagonal
        first), found once; None for SuperLU's, whose rows are in no set order."""
        if self._ends is None and self.lu is None:
            self._ends = supernode_ends(*self._l[:2], self._parent)
        return self._ends

    def _rewrite(self):
        """CHOLMOD's supernodes rewritten in place as the unit L (``data`` is the front of
        CHOLMOD's own value array, which is why the factor is kept; it is no longer a valid
        CHOLMOD factor) and D. Done after the first solve, at the first restricted solve or
        ``prepare_restricted``."""
        indptr, indices, self._diag, count = unit_lower_from_supernodes(*self._supernodes)
        rows, values = self._supernodes[3:5]
        self._lower = (indptr, indices, values[:count])
        self._supernodes = None
        release_pages(values, count)  # CHOLMOD's padding behind L
        release_pages(rows, 0)

    @property
    def nnz(self) -> int:
        """Stored entries of L (with its diagonal)."""
        return len(self._l[1])

    def solve(self, b):
        """K0^-1 b for b of shape (n,) or (n, m) (``full_solve``)."""
        return full_solve(self, b)

    def split(self, dofs, coef):
        """Sparse factors of two local vectors u_r (``coef[:, r]`` at reduced ``dofs``, the same
        rows): returns [(V, W)] per vector, each (indices, values), with V = L^-1 Pr u and
        W = U^-T Pc^T u, so that u^T K0^-1 v = W_u . V_v. Both share one reach."""
        return self.split_many([(dofs, coef)])[0]

    def split_many(self, pairs):
        """``split`` of several pairs (dofs, coef) in one sparse solve (``split_together``)."""
        return split_together(self, pairs)

    def scratch(self, m):
        """A zero (n, m) array on this thread's kept buffer (``Scratch.dense``)."""
        return self._scratch[0].dense(m)

    def _forward(self, vectors, coefficients, packed=None):
        """D^-1 L^-1 Pr sum_k c_k u_k from the V factors of the u_k (dense, permuted): the
        ``packed`` ones first, (``SparseColumns``, coefficients), then ``vectors``."""
        n = len(self._work)
        y = np.zeros(n) if packed is None else packed[0].combine(packed[1], n)
        for (idx, val), c in zip(vectors, coefficients):
            y[idx] += c * val  # indices are unique within one vector
        y /= self._udiag
        return y

    def solve_split(self, vectors, coefficients, packed=None):
        """K0^-1 sum_k c_k u_k from the V factors of the u_k (symmetric pivoting only; as in
        ``_forward``): the forward half L^-1 Pr u is already known, so only D^-1 and the
        backward L^-T remain, half the work of a full solve."""
        y = self._forward(vectors, coefficients, packed)
        unit_lower_transpose_solve(*self._l, y)
        return y[self._perm_c]

    def partial_solve(self, vectors, coefficients, packed=None):
        """Start x = K0^-1 sum_k c_k u_k for evaluation at a few entries (``solve_at``):
        the forward half from the V factors (as in ``_forward``); nothing of the backward
        half yet."""
        return (self._forward(vectors, coefficients, packed),
                np.zeros(len(self._work), np.bool_))

    def solve_at(self, partial, dofs):
        """Entries ``dofs`` of the x of ``partial``: the backward solve restricted to what
        they depend on (a few thousand nodes of n), reusing what earlier calls computed."""
        y, known = partial
        ends = self.supernodes()
        if ends is not None:
            return supernodal_transpose_solve_at(*self._l, ends, self._parent, y, known,
                                                 self._perm_c[dofs], self._stack)
        return unit_lower_transpose_solve_at(*self._l, self._parent, y, known,
                                             self._perm_c[dofs], self._stack)

    def scatter(self, vector):
        """``vector`` (indices, values) written into the dense scratch; returns it."""
        self._work[vector[0]] = vector[1]
        return self._work

    def clear(self, vector):
        self._work[vector[0]] = 0.0


def full_solve(factor, b):
    """K0^-1 b for b of shape (n,) or (n, m). Until the factor is rewritten as L (the first
    restricted solve) on CHOLMOD's supernodes: dense blocks, BLAS."""
    f = factor
    if f.lu is not None:
        return f.lu.solve(b)
    if isinstance(f._cholmod, DirectFactor) and f._lower is None:
        return f._cholmod.solve(b)
    if f._lower is None:
        from cvxopt import cholmod, matrix

        x = matrix(np.asarray(b, float).reshape(len(b), -1))
        cholmod.solve(f._cholmod, x)
        return np.asarray(x).reshape(b.shape)
    y = np.zeros(b.shape)
    y[f._perm_r] = b
    y = np.ascontiguousarray(y.reshape(len(y), -1).T)
    for col in y:
        unit_lower_solve(*f._l, col)
        col /= f._udiag
        unit_lower_transpose_solve(*f._l, col)
    return y.T[f._perm_c].reshape(b.shape)


class Scratch:
    """What a restricted solve works in, each returned clean: ``mark`` (n, False), ``stack``
    (n: the reach, indices of V and W) and zero (n, m) blocks (``dense``); one per thread."""

    def __init__(self, n):
        self.mark = np.zeros(n, np.bool_)
        self.stack = np.empty(n, np.int32)
        self._kept = np.zeros(0)

    def dense(self, m):
        """A zero (n, m) array, on a buffer kept up to ``SCRATCH_KEPT`` bytes (the solves that
        use it leave it zero again): at 64,000 particles an allocation per solve costs as much
        as the solve, at a million the kept pages would cost memory."""
        n = len(self.mark)
        if 8 * n * m > SCRATCH_KEPT:
            return np.zeros((n, m))
        if len(self._kept) < n * m:
            self._kept = np.zeros(n * m)
        return self._kept[:n * m].reshape(n, m)


def split_together(factor, pairs):
    """``SparseFactor.split`` of several pairs (dofs, coef) in one sparse solve: the reach of
    their union is walked once, so the columns every path shares (the top separators',
    dense, most of the work) are read once for all. Each pair keeps its own reach; its values
    are those ``split`` gives alone, bit for bit (the other pairs' columns add zeros).

    From ``SPLIT_MIN`` entries of CHOLMOD's L, on two cores, the pairs go in two halves to
    two threads at once, each with its own scratch; the halves are grouped by the first
    factor row of each pair (the elimination tree is postordered, so the pairs near one tip
    go together and each half's paths share their lower columns)."""
    f = factor
    if not (len(pairs) > 1 and TWO_CORES and f.nnz >= SPLIT_MIN and f.supernodes() is not None):
        return _split(f, pairs, f._scratch[0])
    order = np.argsort([f._perm_r[d].min() for d, _ in pairs], kind="stable").tolist()
    half = (len(pairs) + 1) // 2
    if f._scratch[1] is None:
        f._scratch[1] = Scratch(len(f._work))
    first, second = both(lambda: _split(f, [pairs[k] for k in order[:half]], f._scratch[0]),
                         lambda: _split(f, [pairs[k] for k in order[half:]], f._scratch[1]))
    out = [None] * len(pairs)
    for k, got in zip(order, first + second):
        out[k] = got
    return out


def union_right_hand_sides(pairs):
    """(dofs, coefficients (k, 2 m)) of m pairs (dofs, coef (., 2)) on the union of their
    dofs: the right-hand sides of one batched solve."""
    dofs = np.unique(np.concatenate([d for d, _ in pairs]))
    coef = np.zeros((len(dofs), 2 * len(pairs)))
    for j, (d, c) in enumerate(pairs):
        coef[np.searchsorted(dofs, d), 2 * j:2 * j + 2] = c
    return dofs, coef


def _split(f, pairs, scratch):
    """``split_together`` of ``pairs`` in one solve on ``scratch``."""
    dofs, coef = union_right_hand_sides(pairs)
    work, mark, stack = scratch.dense(coef.shape[1]), scratch.mark, scratch.stack
    ends = f.supernodes()
    if ends is not None:
        idx, v = supernodal_unit_lower_solve(*f._l, ends, f._parent, f._perm_r[dofs], coef,
                                             work, mark, stack)
    else:
        idx, v = sparse_triangular_solve(*f._l, f._udiag, True, f._parent, f._perm_r[dofs],
                                         coef, work, mark, stack)
    if not f._symmetric:
        if f._ut is None:
            ut = f.lu.U.tocsr()  # the CSC arrays of U^T
            f._ut = (ut.indptr, ut.indices, ut.data)
        idx_w, w = sparse_triangular_solve(*f._ut, f._udiag, False, f._parent,
                                           f._perm_c[dofs], coef, work, mark, stack)
    out = []
    for j, (d, _) in enumerate(pairs):
        own = _own(f, idx, f._perm_r[d], scratch)
        vj = v[own, 2 * j:2 * j + 2]
        if f._symmetric:
            vi = wi = idx[own]  # one index array for V and W
            wj = vj / f._udiag[vi, None]
        else:
            own_w = _own(f, idx_w, f._perm_c[d], scratch)
            vi, wi, wj = idx[own], idx_w[own_w], w[own_w, 2 * j:2 * j + 2]
        out.append([((vi, vj[:, r].copy()), (wi, wj[:, r].copy())) for r in range(2)])
    return out


def _own(factor, union, rows, scratch):
    """Positions in the sorted ``union`` of the reach of ``rows`` alone."""
    own = reach(factor._parent, rows, scratch.mark, scratch.stack)
    scratch.mark[own] = False
    return np.searchsorted(union, own)


#: Bytes of the zero buffer a thread keeps for batched solves (``Scratch.dense``).
SCRATCH_KEPT = 64 << 20
#: Entries of L from which ``split_together`` solves in two halves at once: below it the
#: second thread's start costs more than the half it takes (docs/performance.md).
SPLIT_MIN = 2_000_000

#: Below this many particles minimum degree alone is cheaper than ordering twice.
DISSECTION_MIN = 50_000


def nested_dissection(n_particles, contacts):
    """Elimination order of the particles (first to last) by METIS's multilevel nested
    dissection of the bond graph (Karypis & Kumar 1998, through pymetis), or None where
    pymetis is not installed. A factor in this order keeps every elimination-tree path short
    (about sqrt(n) separator nodes above any particle in 2D): on the 64k-particle plate it
    halves the entries a restricted solve touches against CHOLMOD's minimum degree, and
    fills 14 % less. CHOLMOD takes it only where it fills less than its own ordering."""
    if n_particles < DISSECTION_MIN:
        return None
    try:
        import pymetis
    except ImportError:
        return None
    import scipy.sparse as sp

    p, q = contacts[:, 0], contacts[:, 1]
    graph = sp.csr_matrix((np.ones(2 * len(p), np.int8), (np.r_[p, q], np.r_[q, p])),
                          shape=(n_particles, n_particles))
    order, _ = pymetis.nested_dissection(pymetis.CSRAdjacency(graph.indptr, graph.indices))
    return np.asarray(order, np.int64)
