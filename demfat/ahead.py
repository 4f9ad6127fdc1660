"""The first run's last-needed kernels compiled ahead, in a second process.

With an empty numba cache (the first run after installing or upgrading) every kernel is
compiled at its first call, one after the other: numba compiles under one lock per process.
The compiled paper steps (``stepping.paper_steps``, with the kernels it calls) and the
restricted back-substitution are needed last, after the set-up, so a second process started
at the beginning of an implicit paper-scheme run compiles them (and, first, ``tip_state``
and ``write_row``, which the set-up's end calls too) into the shared cache on the second
core while this one builds, factorises and compiles the rest; the fatigue loop loads them
(``wait`` before the compiled steps). Nothing starts where the cache already holds them.

    python -m demfat.ahead    # what the second process runs
"""

import atexit
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

_process = None


def _kernels():
    """(kernel, example arguments) with the types a run passes (tested against a run)."""
    from demfat import compiled_steps, contact, fatigue, linalg, stepping, tips

    k = 2
    history = {name: np.zeros((1, k) if per_tip else 1,
                              np.int64 if name in fatigue.INTEGER_HISTORY else float)
               for name, (per_tip, _, _) in fatigue.HISTORY.items()}
    vec, ints = np.zeros(k), np.zeros(k, np.int64)
    state, counters = np.zeros((tips.N_STATE, k)), np.zeros(2 + k)
    rows = (compiled_steps.step_columns(history), compiled_steps.tip_columns(history),
            history["tip_contact"])
    steps = (state, counters, ints, vec, vec, np.eye(2 * k), np.zeros(2 * k), np.zeros(2 * k),
             0.0, vec, vec, vec, np.zeros(12), *rows, 0, 0, 0.0, 0.0)
    row = (state, counters, vec, ints, 0.0, 0.0, 0.0, 0.0, *rows, 0)
    solve_at = (np.zeros(2, np.int64), np.zeros(1, np.int32), np.ones(1),
                -np.ones(1, np.int64), np.zeros(1), np.zeros(1, np.bool_),
                np.zeros(1, np.int64), np.zeros(1, np.int32))
    # In the order of need: the first two are also needed (by Python) before the set-up
    # ends; the process wins that race on two idle cores, else both compile them.
    return [(contact.tip_state, (vec,) * 5), (stepping.write_row, row),
            (stepping.paper_steps, steps), (linalg.unit_lower_transpose_solve_at, solve_at)]


def signature(arguments):
    """numba's signature of a call with ``arguments``."""
    import numba

    return tuple(numba.typeof(a) for a in arguments)


def _cached(kernel):
    """Whether numba's cache holds an index for ``kernel`` (any signature)."""
    try:
        return os.path.exists(kernel._cache._cache_file._index_path)
    except AttributeError:  # another numba: assume cached, start nothing
        return True


def start():
    """Start the second process unless the kernels are cached; returns at once."""
    global _process
    if _process is not None or all(_cached(kernel) for kernel, _ in _kernels()):
        return
    # Started in the folder that holds this package, so that ``-m`` imports this very copy
    # (numba keys its cache by the source file): from a checkout's root, where a user who
    # installed the package runs the README's command, it would import the checkout's.
    _process = subprocess.Popen([sys.executable, "-m", "demfat.ahead"],
                                cwd=Path(__file__).resolve().parents[1],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    atexit.register(_stop)


def wait():
    """Wait for the second process, if one runs (its kernels are then in the cache)."""
    global _process
    if _process is not None:
        _process.wait()
        _process = None


def _stop():
    """A run that ended without waiting (an error, no compiled steps) ends the second
    process too (numba writes a cache file whole or not at all)."""
    if _process is not None and _process.poll() is None:
        _process.terminate()
        _process.wait()


def compile_all():
    for kernel, arguments in _kernels():
        kernel.compile(signature(arguments))


if __name__ == "__main__":
    compile_all()
