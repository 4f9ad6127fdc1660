"""CHOLMOD called directly (ctypes) on the shared library that cvxopt's wheel ships.

cvxopt's ``cholmod.symbolic``, ``numeric`` and ``solve`` hold Python's interpreter lock for
the whole call, so a Ctrl-C waits for the factorisation to end; a ctypes call releases it.
The library is the one cvxopt links (``cvxopt.libs/libcholmod-*.so*``) and the options are
cvxopt's (CHOLMOD's defaults, supernodal L L^T, no printing), so the analysis (ordering
choice included), the factor and each solve are those cvxopt computes, bit for bit. None of
this is used where the library is not found or the Common layout check fails.
"""

import ctypes
import glob
import mmap
import os
import sys
import weakref

import numpy as np

#: cholmod.h constants (CHOLMOD 1 to 5).
SUPERNODAL, LONG, REAL, DOUBLE, SOLVE_A = 2, 2, 1, 0, 0
#: Bytes reserved for cholmod_common (about 2.5 KiB in CHOLMOD 3, 20 KiB in CHOLMOD 5).
COMMON_BYTES = 65_536


class _CommonHead(ctypes.Structure):
    """The leading fields of cholmod_common (cholmod.h, unchanged from CHOLMOD 1 to 5)."""

    _fields_ = [(name, ctypes.c_double) for name in ("dbound", "grow0", "grow1")] + [
        (name, ctypes.c_size_t) for name in ("grow2", "maxrank")] + [
        ("supernodal_switch", ctypes.c_double)] + [
        (name, ctypes.c_int) for name in ("supernodal", "final_asis", "final_super",
                                          "final_ll", "final_pack", "final_monotonic",
                                          "final_resymbol")] + [
        ("zrelax", ctypes.c_double * 3), ("nrelax", ctypes.c_size_t * 3)] + [
        (name, ctypes.c_int) for name in ("prefer_zomplex", "prefer_upper",
                                          "quick_return_if_not_posdef", "prefer_binary",
                                          "print", "precise", "try_catch")]


#: What cholmod_l_start leaves in those fields (cholmod_defaults): the layout check.
DEFAULTS = dict(dbound=0.0, grow0=1.2, grow1=1.2, grow2=5, maxrank=8, supernodal_switch=40.0,
                supernodal=1, final_asis=1, final_super=1, final_ll=0, final_pack=1,
                final_monotonic=1, final_resymbol=0, zrelax=[0.8, 0.1, 0.05],
                nrelax=[4, 16, 48], prefer_zomplex=0, prefer_upper=1,
                quick_return_if_not_posdef=0, prefer_binary=0, print=3, precise=0,
                try_catch=0)


class _Sparse(ctypes.Structure):
    """cholmod_sparse."""

    _fields_ = [(name, ctypes.c_size_t) for name in ("nrow", "ncol", "nzmax")] + [
        (name, ctypes.c_void_p) for name in ("p", "i", "nz", "x", "z")] + [
        (name, ctypes.c_int) for name in ("stype", "itype", "xtype", "dtype", "sorted",
                                          "packed")]


class _Dense(ctypes.Structure):
    """cholmod_dense."""

    _fields_ = [(name, ctypes.c_size_t) for name in ("nrow", "ncol", "nzmax", "d")] + [
        (name, ctypes.c_void_p) for name in ("x", "z")] + [
        (name, ctypes.c_int) for name in ("xtype", "dtype")]


_LIBRARY = []


def library():
    """cvxopt's CHOLMOD as a ctypes.CDLL (calls release the interpreter lock), or None."""
    if not _LIBRARY:
        _LIBRARY.append(_load())
    return _LIBRARY[0]


def _load():
    try:  # loads the library with its dependencies (found through the module's rpath)
        import cvxopt.cholmod
    except ImportError:
        return None
    site = os.path.dirname(os.path.dirname(cvxopt.cholmod.__file__))
    found = sorted(glob.glob(os.path.join(site, "cvxopt.libs", "libcholmod-*.so*")))
    if not found:
        return None
    try:
        lib = ctypes.CDLL(found[0])
    except OSError:
        return None
    p, c = ctypes.c_void_p, ctypes.c_char_p
    for name, restype, argtypes in [
            ("start", ctypes.c_int, [c]), ("finish", ctypes.c_int, [c]),
            ("free_work", ctypes.c_int, [c]), ("analyze", p, [p, c]),
            ("analyze_p", p, [p, p, p, ctypes.c_size_t, c]),
            ("factorize", ctypes.c_int, [p, p, c]), ("solve", p, [ctypes.c_int, p, p, c]),
            ("free_factor", ctypes.c_int, [p, c]), ("free_dense", ctypes.c_int, [p, c])]:
        fn = getattr(lib, "cholmod_l_" + name)
        fn.restype, fn.argtypes = restype, argtypes
    return lib


def _common(lib):
    """A started cholmod_common set as cvxopt sets it, or None if its layout is not the
    expected one."""
    common = ctypes.create_string_buffer(COMMON_BYTES)
    lib.cholmod_l_start(common)
    head = _CommonHead.from_buffer(common)
    got = {name: getattr(head, name) for name in DEFAULTS}
    got["zrelax"], got["nrelax"] = list(head.zrelax), list(head.nrelax)
    if got != DEFAULTS:
        lib.cholmod_l_finish(common)
        return None
    head.supernodal = SUPERNODAL
    head.print = 0
    return common


class _Factor(ctypes.Structure):
    """cholmod_factor (cholmod.h, unchanged from CHOLMOD 1 to 5)."""

    _fields_ = [(name, ctypes.c_size_t) for name in ("n", "minor")] + [
        (name, ctypes.c_void_p) for name in ("Perm", "ColCount", "IPerm")] + [
        ("nzmax", ctypes.c_size_t)] + [
        (name, ctypes.c_void_p) for name in ("p", "i", "x", "z", "nz", "next", "prev")] + [
        (name, ctypes.c_size_t) for name in ("nsuper", "ssize", "xsize", "maxcsize",
                                             "maxesize")] + [
        (name, ctypes.c_void_p) for name in ("super", "pi", "px", "s")] + [
        (name, ctypes.c_int) for name in ("ordering", "is_ll", "is_super", "is_monotonic",
                                          "itype", "xtype", "dtype", "useGPU")]


def supernodes(address, n):
    """Views (no copy) of the supernodal arrays of the cholmod_factor at ``address``: first
    column, row start, value start per supernode, rows, values and the ordering; None unless
    it is a real double supernodal L L^T with 64-bit indices of order n (what is checked of
    the layout before any array is read; a factor that is not positive definite has
    minor < n and fails the check)."""
    f = _Factor.from_address(address)
    if (f.n, f.minor, f.is_ll, f.is_super, f.itype, f.xtype, f.dtype) != (n, n, 1, 1, 2, 1, 0):
        return None

    def view(start, length, kind):
        return np.ctypeslib.as_array(ctypes.cast(start, ctypes.POINTER(kind)), (length,))

    m = f.nsuper + 1
    return (view(f.super, m, ctypes.c_int64), view(f.pi, m, ctypes.c_int64),
            view(f.px, m, ctypes.c_int64), view(f.s, f.ssize, ctypes.c_int64),
            view(f.x, f.xsize, ctypes.c_double), view(f.Perm, n, ctypes.c_int64))


class DirectFactor:
    """P K0 P^T = C C^T by CHOLMOD's supernodal Cholesky, the factor owned here (freed with
    this object), at ``address``. Raises RuntimeError if K0 is not positive definite,
    MemoryError if CHOLMOD fails (the input being valid, for want of memory), LookupError if
    the library's Common is not laid out as expected."""

    def __init__(self, lib, k0, order=None):
        common = _common(lib)
        if common is None:
            raise LookupError("unexpected cholmod_common layout")
        self._lib, self._common = lib, common
        self.n = n = k0.shape[0]
        indptr, indices, data = lower_triangle(k0)
        a = _Sparse(nrow=n, ncol=n, nzmax=len(data), p=indptr.ctypes.data,
                    i=indices.ctypes.data, x=data.ctypes.data, stype=-1, itype=LONG,
                    xtype=REAL, dtype=DOUBLE, sorted=1, packed=1)
        perm = None if order is None else np.ascontiguousarray(order, np.int64)
        # As cvxopt's symbolic: cholmod_analyze_p, a NULL permutation when none is given.
        self.address = lib.cholmod_l_analyze_p(
            ctypes.byref(a), None if perm is None else perm.ctypes.data, None, 0, common)
        # Not at exit: a factorisation abandoned by Ctrl-C may still be using the factor.
        weakref.finalize(self, _free, lib, self.address, common).atexit = False
        if not self.address or not lib.cholmod_l_factorize(ctypes.byref(a), self.address,
                                                           common):
            raise MemoryError
        del a, indptr, indices, data, perm
        lib.cholmod_l_free_work(common)  # the factorisation's workspace, not needed again
        minor = _Factor.from_address(self.address).minor
        if minor < n:
            raise RuntimeError(f"not positive definite (CHOLMOD, column {minor})")

    def solve(self, b):
        """K0^-1 b for b of shape (n,) or (n, m), one column at a time as cvxopt does."""
        cols = np.array(np.asarray(b, float).reshape(len(b), -1), order="F")
        for j in range(cols.shape[1]):
            col = cols[:, j]
            rhs = _Dense(nrow=self.n, ncol=1, nzmax=self.n, d=self.n, x=col.ctypes.data,
                         xtype=REAL, dtype=DOUBLE)
            x = self._lib.cholmod_l_solve(SOLVE_A, self.address, ctypes.byref(rhs),
                                          self._common)
            if not x:
                raise MemoryError
            ctypes.memmove(col.ctypes.data, _Dense.from_address(x).x, 8 * self.n)
            self._lib.cholmod_l_free_dense(ctypes.byref(ctypes.c_void_p(x)), self._common)
        return cols.reshape(np.shape(b))


#: madvise(2) advice that frees a range's pages at once (Linux; reads then give zeros).
MADV_DONTNEED = 4


def release_pages(view, start):
    """Give the whole memory pages of ``view[start:]`` back to the system without freeing the
    allocation: for a factor's arrays that are never read again once it is rewritten as L
    (the padding of CHOLMOD's supernodal values behind the compacted L, the supernodes' row
    lists), which would otherwise stay resident until the factor is freed. Linux only
    (madvise MADV_DONTNEED); elsewhere, and if the call fails, the pages simply stay."""
    if not sys.platform.startswith("linux"):
        return 0
    page = mmap.PAGESIZE
    first = -(-(view.ctypes.data + start * view.itemsize) // page) * page
    end = (view.ctypes.data + view.nbytes) // page * page
    if end <= first:
        return 0
    madvise = ctypes.CDLL(None, use_errno=True).madvise
    madvise.restype = ctypes.c_int
    madvise.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    return end - first if madvise(first, end - first, MADV_DONTNEED) == 0 else 0


def lower_triangle(k0):
    """(indptr, indices, values) of the lower triangle of the CSC matrix k0, sorted, 64-bit
    indices: what cvxopt hands CHOLMOD for uplo="L". By numpy masks, which release the
    interpreter lock (scipy's tril holds it for a few tenths of a second at 10^6 rows)."""
    if not k0.has_canonical_format:
        k0 = k0.copy()
        k0.sum_duplicates()
    n = k0.shape[0]
    keep = k0.indices >= np.repeat(np.arange(n, dtype=k0.indices.dtype), np.diff(k0.indptr))
    kept = np.zeros(len(keep) + 1, np.int64)
    np.cumsum(keep, out=kept[1:])
    return kept[k0.indptr], k0.indices[keep].astype(np.int64), k0.data[keep].astype(float)


def _free(lib, address, common):
    if address:
        lib.cholmod_l_free_factor(ctypes.byref(ctypes.c_void_p(address)), common)
    lib.cholmod_l_finish(common)
