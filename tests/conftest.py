"""Shared helpers: paths, the plate of the paper, running the CLI."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"

#: The Sec. 4.1 plate: 2b = 100 mm, h = 160 mm, w = 1 m, a0 = 12 mm, E = 10 GPa, sigma = 1 MPa.
PLATE = dict(width=0.1, height=0.16, thickness=1.0, crack_length=0.012, sigma=1e6,
             kn=1e10, ks=1e10)
E = 10e9


#: The second process that compiles the explicit engine's kernels (``pytest_sessionstart``).
_warming = None


def pytest_sessionstart(session):
    """Every process the tests start imports the demfat this one imports (the checkout, not
    an installed copy): numba keys its cache by the source file, so a process importing
    another copy would compile every kernel again. Where numba's cache lacks the relaxation
    kernels, a second process (tests/warm_kernels.py) compiles them while the tests run on
    the first core; where it lacks the consistent scheme's compiled steps, which the tests
    run in process, demfat's own second process compiles them (``ahead.start``: the first
    such run waits for it, as a first ``demfat run`` does)."""
    global _warming
    import demfat
    from demfat import ahead, relaxation
    from demfat.ahead import cached

    package_root = Path(demfat.__file__).resolve().parents[1]
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(package_root)] + [p for p in [os.environ.get("PYTHONPATH")] if p])
    ahead.start("consistent")
    if all(cached(getattr(relaxation, name)) for name in dir(relaxation)
           if name.startswith("relax_")):
        return
    _warming = subprocess.Popen([sys.executable, str(ROOT / "tests" / "warm_kernels.py")],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)


def pytest_collection_modifyitems(session, config, items):
    """The tests marked ``explicit`` run last (in their order): by then the second process
    has cached the relaxation kernels they load."""
    items.sort(key=lambda item: item.get_closest_marker("explicit") is not None)


def pytest_sessionfinish(session):
    """End the compiling process if it still runs (numba writes a cache file whole or not
    at all)."""
    if _warming is not None and _warming.poll() is None:
        _warming.terminate()
        _warming.wait()


#: Commands run in a new process even when ``process=False``: they start worker processes
#: or clusters of their own.
OWN_PROCESS = {"sweep", "reproduce"}


def run_cli(*args, cwd=None, timeout=300, process=False):
    """`demfat ARGS`; returns CompletedProcess (text). With ``process`` (and for the commands
    of OWN_PROCESS) in a new `python -m demfat` process; otherwise the same entry point is
    called in this process with its streams captured, which saves the interpreter start and
    the imports (about 1 s a call). An exception that escapes the command propagates."""
    args = [str(a) for a in args]
    if process or (args and args[0] in OWN_PROCESS):
        return subprocess.run([sys.executable, "-m", "demfat", *args], cwd=cwd,
                              capture_output=True, text=True, timeout=timeout)
    import contextlib
    import io

    from demfat import cli

    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        if cwd is not None:
            stack.enter_context(contextlib.chdir(cwd))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        try:
            cli.app(args=args, prog_name="demfat", standalone_mode=True)
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except cli.InputError as exc:  # as cli.main does outside a command
            print(f"error: {exc}", file=sys.stderr)
            code = 2
    return subprocess.CompletedProcess(["demfat", *args], code, out.getvalue(),
                                       err.getvalue())


def one_line_error(proc, *needles):
    """Exit code 2, no traceback, and exactly one line on stderr matching every regex."""
    import re

    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr + proc.stdout
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert re.search(needle, lines[0]), (needle, lines[0])


def history(path):
    from demfat.results import read_history

    return read_history(path)


@pytest.fixture
def plate_factory():
    from demfat.specimen import square_plate

    def make(diameter, **over):
        kw = dict(PLATE, **over)
        return square_plate(kw["width"], kw["height"], kw["thickness"], diameter,
                            kw["crack_length"], kw["sigma"], kw["kn"], kw["ks"])

    return make


class StepByStep:
    """The implicit solver without its tip system: the loop then steps through the Solver
    interface only (the path every solver takes) instead of the compiled steps."""

    def __init__(self, solver):
        self._solver = solver

    def __getattr__(self, name):
        return getattr(self._solver, name)

    def tip_system(self, contacts, as_active=False):
        return None


def crack_line(sp, k):
    """Bonds along tip k's straight crack line, from the specimen's edge: those crossed by the
    line through the tip contact's point along the tip's crack direction."""
    from demfat.cracks import crossings

    e = sp.directions[k]
    extent = np.ptp(sp.packing.positions, axis=0).sum()
    start = sp.packing.contact_points[sp.tips[k]] - 2 * extent * e
    bonds, _ = crossings(sp.packing, start, e)
    return bonds


def asymmetric_plate(sp):
    """The DENT plate ``sp`` with its right crack one contact shorter (a0 = 12 and 8 mm on
    the 4 mm lattice): its two tips break at different steps."""
    import dataclasses

    right = crack_line(sp, 1)
    damage0 = sp.damage0.copy()
    damage0[right[2]] = 0.0
    return dataclasses.replace(sp, damage0=damage0, tips=np.array([sp.tips[0], right[2]]),
                               a0=np.array([0.012, 0.008]))


def rel(a, b):
    return abs(a - b) / abs(b)


__all__ = ["ROOT", "CASES", "PLATE", "E", "run_cli", "one_line_error", "history", "rel", "np",
           "crack_line", "StepByStep"]
