"""`demfat run` on the paper's plates against the Eq. 15-20 theory (Sec. 4.1, Fig. 6)."""

import numpy as np
import pytest

from conftest import CASES, history, run_cli
from demfat.case import load_case
from demfat.results import open_result
from demfat.theory import plate_theory


def _theory(case):
    sp, pa = case.specimen, case.paris
    b = sp.width / 2
    return plate_theory(b, sp.height, case.loading.sigma, case.material.E, sp.crack_length,
                        0.9 * b, pa.C, pa.M, pa.K_ref)


def _initial_ratio(h, th):
    """delta0/delta at a0 from LEFM: the lattice's intact delta_bar ((n_rows - 1) d sigma / E,
    tested in test_lattice.py) plus Eq. 20 integrated from a = 0 to a0."""
    intact = h["lattice_attrs"]["delta_bar_intact"]
    return intact / (intact + th.delta_bar[0] - th.delta_bar_uncracked)


@pytest.fixture(scope="module")
def plate_d2(tmp_path_factory):
    out = tmp_path_factory.mktemp("d2") / "plate_d2.h5"
    proc = run_cli("run", CASES / "plate_d2.toml", "-o", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    return dict(history(out), path=out), _theory(load_case(CASES / "plate_d2.toml"))


def test_plate_d2_cycles_match_theory(plate_d2):
    """N at a/b = 0.5 and 0.8 within 3 % of the theory (acceptance of the plate, d = 2 mm)."""
    h, th = plate_d2
    for a_rel in (0.5, 0.8):
        n_dem = np.interp(a_rel, h["a_rel"], h["N"])
        assert abs(n_dem / th.n_at(a_rel) - 1) < 0.03, (a_rel, n_dem, th.n_at(a_rel))


def test_plate_d2_displacement_ratio(plate_d2):
    """delta0/delta starts within 0.008 of LEFM (measured 0.9287 against 0.9326: the crack's
    lattice error, first order in d) and is within 0.015 of theory at a/b = 0.8 (measured
    -0.011)."""
    h, th = plate_d2
    assert abs(h["delta_ratio"][0] - _initial_ratio(h, th)) < 0.008
    ratio = np.interp(0.8, h["a_rel"], h["delta_ratio"])
    assert abs(ratio - th.delta_ratio_at(0.8)) < 0.015


def test_plate_d2_history_is_consistent(plate_d2):
    """Both tips stay mirror images, N and a grow, no step exceeds the damage cap, every
    contact ends exactly at D = 1, and the crack follows the mid-height line."""
    h, _ = plate_d2
    assert h["attrs"]["status"] == "complete"
    np.testing.assert_allclose(h["tip_a"][:, 0], h["tip_a"][:, 1], rtol=1e-9)
    assert np.all(np.diff(h["N"]) > 0) and np.all(np.diff(h["a"]) > 0)
    # From row 1 on: row 0 is N = 0 at D = 0, before D1 is imposed.
    step_dd = np.diff(h["tip_D"][1:], axis=0)
    same = h["tip_contact"][2:] == h["tip_contact"][1:-1]
    assert step_dd[same].max() <= 1e-3 * (1 + 1e-9)
    ends = np.flatnonzero(h["tip_D"][:, 0] == 1.0)
    assert len(ends) == round((0.8 * 0.05 - 0.012) / 0.002)
    lattice = open_result(h["path"]).lattice
    pos, pairs = lattice["positions"], lattice["contacts"][h["tip_contact"][ends, 0]]
    points = 0.5 * (pos[pairs[:, 0]] + pos[pairs[:, 1]])  # equal discs: the midpoint
    np.testing.assert_allclose(points[:, 1], 0.08, rtol=1e-12)  # mid-height
    np.testing.assert_allclose(points[:, 0] / 0.002 - 0.5, np.arange(6, 6 + len(ends)),
                               atol=1e-9)  # one column after another from the 7th


@pytest.mark.parametrize("name, n_tol, ratio_tol", [("plate_d4", 0.05, 0.02),
                                                     ("plate_d1", 0.03, 0.004)])
def test_other_plates_complete(tmp_path, name, n_tol, ratio_tol):
    """d = 4 and 1 mm complete; their N at a/b = 0.5, 0.8 stay near theory (measured -4.1,
    -4.2 % at d = 4 mm, the coarsest lattice, whose G is 4-9 % high, docs/model.md; -0.9, -1.2 %
    at d = 1 mm) and their initial ratios near LEFM (measured 0.9233 against 0.9318 and
    0.9314 against 0.9330: the gap halves with d)."""
    out = tmp_path / f"{name}.h5"
    proc = run_cli("run", CASES / f"{name}.toml", "-o", out, "--quiet")
    assert proc.returncode == 0, proc.stderr
    h, th = history(out), _theory(load_case(CASES / f"{name}.toml"))
    assert h["attrs"]["status"] == "complete"
    assert abs(h["delta_ratio"][0] - _initial_ratio(h, th)) < ratio_tol
    for a_rel in (0.5, 0.8):
        assert abs(np.interp(a_rel, h["a_rel"], h["N"]) / th.n_at(a_rel) - 1) < n_tol


@pytest.mark.slow
def test_step_control_converges(tmp_path):
    """Halving dD_max shrinks the gap to theory at a/b = 0.5 (docs/model.md: first order)."""
    case = (CASES / "plate_d2.toml").read_text()
    gaps = []
    for cap in (4e-3, 2e-3, 1e-3, 5e-4):
        f = tmp_path / f"cap{cap}.toml"
        f.write_text(case.replace("dD_max = 1e-3", f"dD_max = {cap}"))
        out = tmp_path / f"cap{cap}.h5"
        assert run_cli("run", f, "-o", out, "--quiet").returncode == 0
        h = history(out)
        th = _theory(load_case(f))
        gaps.append(abs(np.interp(0.5, h["a_rel"], h["N"]) / th.n_at(0.5) - 1))
    assert all(a > b for a, b in zip(gaps, gaps[1:])), gaps
