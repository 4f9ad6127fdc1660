"""The one numba option set shared by every kernel of demfat, and numba's start-up."""

import numba

#: cache=True keeps compiled kernels between runs; nogil lets a caller thread them; no
#: kernel is passed as a first-class function, so none needs numba's C-callable wrapper.
JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy", no_cfunc_wrapper=True)
#: For a kernel that other kernels call: typed into each caller instead of compiled, optimised
#: and machine-coded on its own and then once more inside every caller (a first run compiles
#: a compiled callee's code once per level of calls). Called from Python it compiles as usual.
INLINE = dict(JIT, inline="always")

njit = numba.njit


@njit(**JIT)
def _ready(x):
    return x + 1.0


def start_up():
    """Pay numba's one-time cost per process (target context and LLVM set-up, about 0.3 s on
    one core; each cached kernel then loads in milliseconds). Called where the time can
    overlap work that runs without the GIL on another core (the sparse factorisation)."""
    _ready(0.0)
