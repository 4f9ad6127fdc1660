"""Shared helpers: paths, the plate of the paper, running the CLI in a real process."""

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


def run_cli(*args, cwd=None, timeout=300):
    """Run `python -m demfat ARGS` in a new process; returns CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "demfat", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout)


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

    def tip_system(self, contacts):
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


def rel(a, b):
    return abs(a - b) / abs(b)


__all__ = ["ROOT", "CASES", "PLATE", "E", "run_cli", "one_line_error", "history", "rel", "np",
           "crack_line", "StepByStep"]
