"""The central window a random packing is calibrated on (demfat.calibration)."""

import numpy as np

from demfat.calibration import WINDOW, central_window, parallel_bond, uniaxial_test
from demfat.random_packing import random_packing

D = 1e-3


def test_central_window_is_a_rigid_central_square():
    """The window keeps the discs whose centre lies in the central square, the bonds among
    them and no disc with fewer than two bonds (a loose disc would make its stiffness
    singular); a packing narrower than the window is returned whole."""
    pk, _ = random_packing(0.03, 0.02, D, 1.5, 4)
    assert central_window(pk, WINDOW * D) is pk
    win = central_window(pk, 0.01)
    r = pk.radii[:, None]
    mid = ((pk.positions - r).min(0) + (pk.positions + r).max(0)) / 2
    assert (np.abs(win.positions - mid) <= 0.005 + 1e-15).all()
    assert 0.8 * 100 / 0.97 < win.n_particles <= 110
    counts = np.bincount(win.contacts.ravel(), minlength=win.n_particles)
    assert counts.min() >= 2
    E, nu = uniaxial_test(win, *parallel_bond(win, 1e10, 0.5, 1.0), 1.0)
    assert np.isfinite(E) and E > 0 and 0 < nu < 0.5


def test_secant_root_meets_nu_in_fewer_tests_than_brent():
    """The secant steps from the measured nu(kappa) reach the target nu to 1e-4, as Brent's
    method on the whole range does, with at most four virtual tests."""
    from demfat.calibration import _bracketed, _secant

    pk, _ = random_packing(0.03, 0.03, D, 1.5, 2)
    calls = []

    def nu_of(kappa):
        calls.append(kappa)
        return uniaxial_test(pk, *parallel_bond(pk, 1.0, kappa, 1.0), 1.0)[1]

    kappa = _secant(nu_of, 0.25, 1e-4)
    assert kappa is not None and len(calls) <= 4 and abs(nu_of(kappa) - 0.25) < 1e-4
    assert abs(_bracketed(nu_of, 0.25, 1e-4) - kappa) < 1e-3  # both within 1e-4 in nu: 4.4e-4 in kappa
