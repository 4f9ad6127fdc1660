"""`demfat calibrate` and the beam's case schema: recovery of the Paris parameters from
synthetic data of the model itself (acceptance 4 of issue 4) and one-line refusals."""

import math
import re

import numpy as np
import pytest

from conftest import CASES, one_line_error, run_cli
from demfat.case import CaseError, load_case, parse_case

BEAM = (CASES / "beam_bazant_xu.toml").read_text()
SMOKE = (CASES / "smoke.toml").read_text()
#: The paper's beam at d = 4 mm (3,876 particles): C = 1e-5 m/cycle, M = 9.27.
COARSE = BEAM.replace("diameter = 0.002", "diameter = 0.004").replace(
    'name = "beam_bazant_xu"', 'name = "beam_d4"')


_one_line = one_line_error


@pytest.mark.parametrize("text, message", [
    (BEAM.replace("span = 0.381", "span = 0.381\nwidth = 0.1"),
     r"\[specimen\] width: not a key of a 'beam' specimen \(it belongs to kind 'plate' or 'mt' or 'ct'\)"),
    (BEAM.replace("force = 4147.4", "sigma = 1e6"),
     r"\[loading\] sigma: not a key of a 'beam' specimen"),
    (SMOKE.replace("crack_length = 0.004", "crack_length = 0.004\ndepth = 0.1"),
     r"\[specimen\] depth: not a key of a 'plate' specimen \(it belongs to kind 'beam'\)"),
    (SMOKE.replace("sigma = 1e6", "force = 1e3"),
     r"\[loading\] force: not a key of a 'plate' specimen"),
    (BEAM.replace("span = 0.381\n", ""), r"\[specimen\] span: missing; expected a number \(m\)"),
    (BEAM.replace("force = 4147.4", ""), r"\[loading\] force: missing"),
    (BEAM.replace("crack_length = 0.0323", "crack_length = 0.152"),
     r"crack_length = 0.152 m leaves no intact ligament"),
    (BEAM.replace("span = 0.381", "span = 0.5"),
     r"span = 0.5 m: the supports must lie on the beam"),
    (BEAM.replace("initial_p = 2.85", "initial_p = -2.0"),
     r"\[specimen\] initial_p: expected a value > -1"),
])
def test_beam_schema_refusals(text, message):
    with pytest.raises(CaseError, match=message):
        parse_case(text, "beam.toml")


def test_plate_key_in_a_beam_is_one_line_exit_2(tmp_path):
    case = tmp_path / "case.toml"
    case.write_text(BEAM.replace("span = 0.381", "span = 0.381\nheight = 0.1"))
    _one_line(run_cli("validate", case), re.escape(str(case)),
              r"\[specimen\] height: not a key of a 'beam' specimen")


def test_resolved_beam_case_round_trips():
    case = parse_case(BEAM)
    resolved = case.resolved()
    assert "width" not in resolved["specimen"] and "sigma" not in resolved["loading"]
    assert resolved["specimen"]["platen_width"] == pytest.approx(0.004)
    assert parse_case(case.resolved_toml()).resolved() == resolved
    measured = parse_case(BEAM.replace("initial_p = 2.85\n", ""))
    assert "initial_p" not in measured.resolved()["specimen"]


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """A DEM run of the coarse beam with C = 1e-5, M = 9.27 (the truth), and points
    (N, a) read off its history at 200 crack lengths from a0 to a/H = 0.6 with 2 % noise on a."""
    from conftest import history

    tmp = tmp_path_factory.mktemp("calibrate")
    truth = tmp / "truth.toml"
    truth.write_text(COARSE)
    proc = run_cli("run", truth, "-o", tmp / "truth.h5", "--quiet")
    assert proc.returncode == 0, proc.stderr
    h = history(tmp / "truth.h5")
    a = np.linspace(h["a"][0], 0.6 * 0.152, 200)
    n = np.interp(a, h["a"], h["N"])
    rng = np.random.default_rng(0)
    noisy = a * (1 + 0.02 * rng.standard_normal(len(a)))
    data = tmp / "data.csv"
    np.savetxt(data, np.column_stack([n, noisy]), delimiter=",", header="N,a", comments="")
    # Start from wrong values: C three times too large, M 8 % too small.
    start = tmp / "start.toml"
    start.write_text(COARSE.replace("C = 1e-05", "C = 3e-05").replace("M = 9.27", "M = 8.5"))
    return tmp, data, start, h


def _calibrated(path):
    case = load_case(path)
    return case.paris.C, case.paris.M


def test_calibrate_recovers_c(synthetic):
    """Acceptance 4: C within 1 % (M kept at the truth)."""
    tmp, data, _, _ = synthetic
    start = tmp / "start_c.toml"
    start.write_text(COARSE.replace("C = 1e-05", "C = 3e-05"))
    proc = run_cli("calibrate", start, data, "--fit", "C", "-o", tmp / "fit_c.toml")
    assert proc.returncode == 0, proc.stderr
    c, m = _calibrated(tmp / "fit_c.toml")
    assert abs(c / 1e-5 - 1) < 0.01 and m == 9.27, (c, m)
    assert "misfit" in proc.stdout and "fit_c.toml" in proc.stdout


def test_calibrate_recovers_c_and_m_and_a_run_confirms(synthetic):
    """Acceptance 4: C and M within 1 % each; a real run of the calibrated case reproduces
    the noise-free a(N) of the truth."""
    from conftest import history

    tmp, data, start, truth = synthetic
    out = tmp / "fit_cm.toml"
    proc = run_cli("calibrate", start, data, "--fit", "C,M", "-o", out)
    assert proc.returncode == 0, proc.stderr
    c, m = _calibrated(out)
    assert abs(c / 1e-5 - 1) < 0.01 and abs(m / 9.27 - 1) < 0.01, (c, m)
    assert load_case(out).case.name == "beam_d4_calibrated"
    proc = run_cli("run", out, "-o", tmp / "check.h5", "--quiet")
    assert proc.returncode == 0, proc.stderr
    h = history(tmp / "check.h5")
    for a_rel in (0.3, 0.4, 0.5):
        n_fit = np.interp(a_rel, h["a_rel"], h["N"])
        n_true = np.interp(a_rel, truth["a_rel"], truth["N"])
        assert abs(n_fit / n_true - 1) < 0.02, (a_rel, n_fit, n_true)


@pytest.mark.parametrize("rows, message", [
    ("N\n10\n20\n30\n", r"line 2: expected two columns N, a"),
    ("N,a\n10,0.033\n20,abc\n30,0.04\n", r"line 3: expected two numbers N, a"),
    ("N,a\n10,0.033\n20,0.035\n", r"2 data point\(s\); at least 3"),
    ("N,a\n10,0.033\n30,0.035\n20,0.04\n", r"N must increase from point to point; point 3"),
    ("", r"no data rows"),
])
def test_bad_csv_is_one_line_exit_2(tmp_path, rows, message):
    data = tmp_path / "data.csv"
    data.write_text(rows)
    case = tmp_path / "beam.toml"
    case.write_text(COARSE)
    proc = run_cli("calibrate", case, data)
    _one_line(proc, re.escape(str(data)), message)
    assert not (tmp_path / "beam_calibrated.toml").exists()


def test_bad_fit_option(tmp_path):
    data = tmp_path / "data.csv"
    data.write_text("10,0.033\n20,0.035\n30,0.04\n")
    case = tmp_path / "beam.toml"
    case.write_text(COARSE)
    _one_line(run_cli("calibrate", case, data, "--fit", "K"), r"--fit: expected C or C,M")


def test_model_law_scales_as_one_over_c():
    """N - N0 of the growth model is exactly proportional to 1/C."""
    from demfat.calibrate import GrowthModel

    model = GrowthModel(np.array([10.0, 20.0, 40.0]), np.array([0.0, 1.0, 2.0, 3.0]) * 1e-3,
                        0.5e-3, 1e-3, 1e9, 1e6, 10.0)
    a = np.array([0.7e-3, 1.5e-3, 2.9e-3])
    n1, n2 = model.cycles(a, 1e-5, 3.0), model.cycles(a, 2e-5, 3.0)
    np.testing.assert_allclose(n1 - 10.0, 2 * (n2 - 10.0), rtol=1e-12)
    np.testing.assert_allclose(model.crack(n1, 1e-5, 3.0), a, rtol=1e-12)
    assert math.isclose(model.cycles(np.array([0.5e-3]), 1e-5, 3.0)[0], 10.0)
