"""The one numba option set shared by every kernel of demfat."""

import numba

#: cache=True keeps compiled kernels between runs; nogil lets a caller thread them.
JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")

njit = numba.njit
