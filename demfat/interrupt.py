"""Long library calls (building a lattice, the sparse factorisation) in a worker thread, so
that the main thread, where Python delivers signals, answers Ctrl-C within a fraction of a
second instead of when the call returns.

The worker is a daemon thread: once abandoned it never holds the process open at exit.
"""

import os
import threading

#: Seconds between two looks at the stop request while a worker runs.
POLL = 0.1
#: Whether this process may run on two cores (``both``).
TWO_CORES = len(os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity")
                else range(os.cpu_count() or 1)) >= 2


class Background:
    """``fn(*args)`` running in a daemon thread; ``result()`` waits for it."""

    def __init__(self, fn, *args, name="demfat-worker"):
        self._value = self._error = None
        self._thread = threading.Thread(target=self._run, args=(fn, args), name=name,
                                        daemon=True)
        self._thread.start()

    def _run(self, fn, args):
        try:
            self._value = fn(*args)
        except BaseException as exc:  # handed to the waiting thread
            self._error = exc

    def result(self, should_stop=None):
        """The call's value (or its exception, re-raised). ``should_stop()`` is polled every
        POLL s; when it returns True, KeyboardInterrupt is raised at once and the worker is
        left to finish on its own."""
        while self._thread.is_alive():
            if should_stop is not None and should_stop():
                raise KeyboardInterrupt
            self._thread.join(POLL)
        if self._error is not None:
            raise self._error
        return self._value


def call(fn, *args, should_stop=None):
    """``fn(*args)`` in a worker thread, the caller waiting interruptibly (see Background)."""
    return Background(fn, *args).result(should_stop)


def both(first, second):
    """(first(), second()), second() run meanwhile on another thread: for two halves of one
    piece of work done by kernels that release the interpreter lock, on two cores."""
    worker = Background(second, name="demfat-half")
    return first(), worker.result()
