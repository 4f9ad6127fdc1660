"""Random DENT plates: the window calibration, and a small ensemble of lives against the
compliance integration and Eq. 17-20 (benchmarks/ensemble.py runs the full one)."""

import statistics

import numpy as np
import pytest

from demfat.calibration import WINDOW, central_window, parallel_bond, uniaxial_test
from demfat.case import parse_case
from demfat.compare import compare_compliance, compare_theory
from demfat.random_packing import random_packing
from demfat.results import open_result
from demfat.simulation import run_case

D = 1e-3

PLATE = """schema_version = 1
[case]
name = "random_{seed}"
[specimen]
kind = "plate"
width = 0.100
height = 0.160
thickness = 1.0
crack_length = 0.012
crack_edges = "double"
[packing]
kind = "random"
diameter = {d}
seed = {seed}
[material]
E = 10e9
nu = 0.2
[paris]
C = 1e-12
M = 1.25
[loading]
sigma = 1e6
[fatigue]
a_rel_max = 0.5
"""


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


@pytest.mark.slow
def test_small_random_ensemble_follows_compliance_and_theory(tmp_path):
    """Three random DENT plates at d = 2 mm (consistent scheme, a/b = 0.5): each life within
    1 % of its own compliance integration, and the mean within 5 % of Eq. 17-20."""
    lives, theory = [], []
    for seed in (1, 2, 3):
        case = parse_case(PLATE.format(seed=seed, d=2 * D), f"random_{seed}.toml")
        out = tmp_path / f"random_{seed}.h5"
        assert run_case(case, out).status == "complete"
        result = open_result(out)
        _, dem, _ = compare_compliance(result)
        row = min(dem.rows, key=lambda r: abs(r.a_rel - 0.5))
        assert abs(row.dn_rel) < 0.01
        lives.append(row.n_dem)
        theory.append(min(compare_theory(open_result(out)).rows,
                          key=lambda r: abs(r.a_rel - 0.5)).n_ref)
    assert abs(statistics.fmean(lives) / theory[0] - 1) < 0.05
