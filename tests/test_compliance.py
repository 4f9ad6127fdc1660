"""Lattice energy release rate (compliance jump per broken contact) against LEFM, Eq. 17."""

import numpy as np
import pytest

from conftest import E, PLATE, crack_line
from demfat.compliance import break_sequence
from demfat.solvers.implicit import ImplicitSolver
from demfat.theory import plate_k


@pytest.mark.parametrize("d, tolerance", [(2e-3, 0.06), (1e-3, 0.03)])
def test_lattice_g_matches_lefm(plate_factory, d, tolerance):
    """G_lattice / (K^2/E at a + d/2) within 6 % (d = 2 mm) and 3 % (d = 1 mm) of 1 for
    0.16 <= a/b <= 0.8 (docs/model.md)."""
    b = PLATE["width"] / 2
    a_start = 4 * d
    sp = plate_factory(d, crack_length=a_start)
    solver = ImplicitSolver.for_specimen(sp)
    n0, n_end = round(a_start / d), round(0.8 * b / d) + 1
    curve = break_sequence(solver, sp, [crack_line(sp, k)[n0:n_end] for k in range(2)])
    ratio = curve.g / (plate_k(curve.a_mid, b, PLATE["sigma"]) ** 2 / E)
    window = (curve.a_mid / b >= 0.16) & (curve.a_mid / b <= 0.8)
    assert window.sum() >= 0.6 * b / d - 2
    assert np.all(np.abs(ratio[window] - 1) <= tolerance), ratio[window]
    # The lattice is slightly more compliant than the continuum, never less (to 0.2 %).
    assert np.all(ratio[window] > 0.998)
