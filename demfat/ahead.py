"""The first run's compiled steps compiled ahead, in a second process.

With an empty numba cache (the first run after installing or upgrading) every kernel is
compiled at its first call, one after the other: numba compiles under one lock per process.
The compiled steps of the run's scheme (``stepping.paper_steps`` or
``consistent_steps.consistent_steps``, with the kernels they call) are the longest
compilation and are needed last, after the set-up, so a second process started at the
beginning of an implicit-solver run compiles them into the shared cache on the second core
while this one builds, factorises and compiles the set-up's kernels; before the fatigue loop
this one compiles the other kernels the loop needs (``wait``), then waits for the second
process and loads its kernels. Nothing starts where the cache already holds the compiled
steps of that scheme.

    python -m demfat.ahead SCHEME    # what the second process runs (paper, consistent)
"""

import atexit
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

_process = None
_scheme = "paper"  #: the scheme of the second process started (``wait``)


def _kernels(scheme="paper"):
    """(kernel, example arguments) with the types a run of ``scheme`` passes (tested against
    a run)."""
    from demfat import (compiled_steps, consistent_steps, contact, fatigue, linalg, stepping,
                        tips)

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
    consistent = (state, counters, ints, vec, vec, ints, np.eye(2 * k), np.zeros(2 * k),
                  np.zeros(2 * k), 0.0, vec, vec, vec, np.zeros(14), np.zeros(k, np.bool_),
                  np.zeros((4, k)), np.zeros(1), *rows, 0, 0, 0.0, 0.0)
    row = (state, counters, vec, ints, 0.0, 0.0, 0.0, 0.0, *rows, 0)
    solve_at = (np.zeros(2, np.int64), np.zeros(1, np.int32), np.ones(1),
                np.zeros(1, np.int32), -np.ones(1, np.int64), np.zeros(1),
                np.zeros(1, np.bool_), np.zeros(1, np.int64), np.zeros(1, np.int32))
    # In the order of need: the first two are also needed (by Python) before the set-up
    # ends; the process wins that race on two idle cores, else both compile them.
    compiled = ((stepping.paper_steps, steps) if scheme == "paper" else
                (consistent_steps.consistent_steps, consistent))
    return [(contact.tip_state, (vec,) * 5), (stepping.write_row, row), compiled,
            (linalg.supernodal_transpose_solve_at, solve_at)]


#: Compiled in the second process: the compiled steps, the longest compilation by far (the
#: kernels they call that the set-up has not compiled yet come with them).
SECOND = ("paper_steps", "consistent_steps")
#: numba's optimisation level in the second process (``start``).
STEPS_OPT = 1
#: The modules whose code the compiled steps are made of (``_marker``).
SOURCES = ("stepping", "consistent_steps", "damage", "linalg", "contact", "_jit")


def signature(arguments):
    """numba's signature of a call with ``arguments``."""
    import numba

    return tuple(numba.typeof(a) for a in arguments)


def cached(kernel):
    """Whether numba's cache holds an index for ``kernel`` (any signature)."""
    try:
        return os.path.exists(kernel._cache._cache_file._index_path)
    except AttributeError:  # another numba: assume cached, start nothing
        return True


def _marker(scheme="paper"):
    """(path, stamps): the file that says the compiled steps of ``scheme`` are in numba's
    cache, and its content, the stamps (modified time, size) of the sources they are compiled
    from; path None where numba caches next to the sources (no NUMBA_CACHE_DIR)."""
    folder = os.environ.get("NUMBA_CACHE_DIR")
    if not folder:
        return None, None
    package = Path(__file__).parent
    stamps = ";".join(f"{name}:{st.st_mtime_ns}:{st.st_size}" for name in SOURCES
                      for st in [(package / f"{name}.py").stat()])
    name = "demfat-compiled-steps" + ("" if scheme == "paper" else f"-{scheme}")
    return Path(folder) / name, stamps


def _marked(scheme="paper"):
    """Whether the marker says the compiled steps are cached (without importing numba)."""
    path, stamps = _marker(scheme)
    try:
        return path is not None and path.read_text() == stamps
    except OSError:
        return False


def _mark(scheme="paper"):
    """Write the marker if numba's cache holds the compiled steps (atomically: a run reading
    it never sees half a file)."""
    path, stamps = _marker(scheme)
    if path is None or not all(cached(kernel) for kernel, _ in _kernels(scheme)
                               if kernel.py_func.__name__ in SECOND):
        return
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(stamps)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)


def start_for(case):
    """``start`` if the run of ``case`` uses the compiled steps (implicit solver)."""
    if case.solver.kind == "implicit":
        start(case.fatigue.scheme)


def start(scheme="paper"):
    """Start the second process for the steps of ``scheme`` unless the marker says they are
    cached; returns at once. Called before numba is imported where it can be (the second
    process checks numba's cache itself and, finding the steps there, only writes the
    marker)."""
    global _process, _scheme
    if _process is not None or _marked(scheme):
        return
    path, _ = _marker(scheme)
    if path is None and all(cached(kernel) for kernel, _ in _kernels(scheme)
                            if kernel.py_func.__name__ in SECOND):
        return
    _scheme = scheme
    # Started in the folder that holds this package, so that ``-m`` imports this very copy
    # (numba keys its cache by the source file): from a checkout's root, where a user who
    # installed the package runs the README's command, it would import the checkout's.
    # LLVM's optimisation level 1 (numba's default is 3): the compiled steps take a few
    # microseconds per step at either level, and compile faster at this one.
    env = dict(os.environ)
    env.setdefault("NUMBA_OPT", str(STEPS_OPT))
    _process = subprocess.Popen([sys.executable, "-m", "demfat.ahead", scheme],
                                cwd=Path(__file__).resolve().parents[1], env=env,
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
    atexit.register(_stop)


def wait():
    """Compile here what the second process does not, while it runs; then wait for it (its
    kernels are then in the cache)."""
    global _process
    if _process is not None:
        for kernel, arguments in _kernels(_scheme):
            if kernel.py_func.__name__ not in SECOND:
                kernel.compile(signature(arguments))
        _process.wait()
        _process = None


def _stop():
    """A run that ended without waiting (an error, no compiled steps) ends the second
    process too (numba writes a cache file whole or not at all)."""
    if _process is not None and _process.poll() is None:
        _process.terminate()
        _process.wait()


def compile_all(scheme="paper"):
    """What the second process does: compile the steps of ``scheme`` (or load them from the
    cache), then write the marker."""
    for kernel, arguments in _kernels(scheme):
        if kernel.py_func.__name__ in SECOND:
            kernel.compile(signature(arguments))
    _mark(scheme)


if __name__ == "__main__":
    compile_all(*sys.argv[1:2])
