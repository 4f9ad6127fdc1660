"""`demfat run` under loading spectra: stress ratio, Walker, blocks, threshold, toughness and
rainflow-counted histories, against the reference-load runs and the LEFM theory."""

import numpy as np
import pytest

from conftest import CASES, asymmetric_plate, history, one_line_error, run_cli
from demfat.case import load_case, parse_case
from demfat.simulation import run_case
from demfat.spectrum import Spectrum
from demfat.theory import plate_k, plate_theory

SMOKE = (CASES / "smoke.toml").read_text()
BEAM = (CASES / "beam_bazant_xu.toml").read_text().replace(
    "diameter = 0.002", "diameter = 0.0127").replace(
    "initial_p = 2.85", "initial_p = 2.85\nplaten_width = 0.0254").replace(
    "a_rel_max = 0.8", "a_rel_max = 0.5")
M = 1.25


def _run(tmp_path, text, name, **loading):
    """Run a case text with extra [loading] lines (and [paris] lines under key 'paris')."""
    paris = loading.pop("paris", "")
    extra = "".join(f"{k} = {v}\n" for k, v in loading.items())
    text = text.replace("[loading]\n", "[loading]\n" + extra).replace(
        "[paris]\n", "[paris]\n" + paris)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    summary = run_case(load_case(path), tmp_path / f"{name}.h5")
    assert summary.status == "complete", summary.stop_reason
    return summary, history(tmp_path / f"{name}.h5")


@pytest.mark.parametrize("specimen, scheme", [("plate", "consistent"), ("plate", "paper"),
                                              ("beam", "consistent")])
def test_constant_ratio_and_walker_scale_the_life(tmp_path, specimen, scheme):
    """Constant R = 0.1 and 0.5: N(a) - N0 = (1 - R)^(-M) times the R = 0 run to 1e-9, the
    crack lengths the same; Walker gamma = 0.6 at R = 0.5: (1 - R)^(-M gamma)."""
    steps = 'step_control = "fixed"\ndD_max = 0.05\n' if scheme == "paper" else ""
    text = (SMOKE if specimen == "plate" else BEAM).replace(
        "[fatigue]\n", f'[fatigue]\nscheme = "{scheme}"\n{steps}', 1)
    m = 9.27 if specimen == "beam" else M
    _, base = _run(tmp_path, text, "base")
    n0 = base["N"][0]
    for ratio, gamma in ((0.1, None), (0.5, None), (0.5, 0.6)):
        extra = dict(R=ratio) if gamma is None else dict(R=ratio, walker_gamma=gamma)
        _, h = _run(tmp_path, text, f"r{ratio}_{gamma}", **extra)
        factor = (1 - ratio) ** (-m * (1.0 if gamma is None else gamma))
        assert len(h["N"]) == len(base["N"]) > 5
        np.testing.assert_allclose(h["a"], base["a"], rtol=1e-9)
        np.testing.assert_allclose(h["N"] - n0, (base["N"] - n0) * factor, rtol=1e-9)


def test_blocks_match_the_equivalent_amplitude(tmp_path):
    """cases/plate_blocks.toml (10 cycles at 1.0, 10 at 0.7 sigma until failure, consistent
    scheme, the paper plate): N at a/b = 0.5 and 0.8 within 0.2 % (measured 0.066 and 0.034 %)
    of the constant amplitude s_eq sigma, and as the lattice's own compliance G integrated
    under the same blocks; no step spans a block boundary, and each row names its block."""
    case = load_case(CASES / "plate_blocks.toml")
    s_eq = case.spectrum.equivalent_level
    run_case(case, tmp_path / "blocks.h5")
    h = history(tmp_path / "blocks.h5")
    eq_text = (CASES / "plate_blocks.toml").read_text().split("[[loading.block]]")[0]
    eq_text = eq_text.replace("sigma = 1e6 ", f"sigma = {1e6 * s_eq!r} ").replace(
        'repeat = "until failure"', "") + '[fatigue]\nscheme = "consistent"\n'
    (tmp_path / "eq.toml").write_text(eq_text)
    run_case(load_case(tmp_path / "eq.toml"), tmp_path / "eq.h5")
    eq = history(tmp_path / "eq.h5")
    for x in (0.5, 0.8):
        n_blocks, n_eq = (np.interp(x, r["a_rel"], r["N"]) for r in (h, eq))
        assert abs(n_blocks / n_eq - 1) < 2e-3, (x, n_blocks, n_eq)
    from demfat.compare import compare_compliance
    from demfat.results import open_result

    _, dem, _ = compare_compliance(open_result(tmp_path / "blocks.h5"), write=False)
    assert dem.rows and dem.max_dn < 2e-4  # measured 2e-5: the lattice's own G, same blocks
    n = h["N"]
    # A step ends at the first boundary after its start at the latest, and runs in one block.
    assert np.all(n[1:] <= np.floor(n[:-1] / 10 + 1e-9) * 10 + 10 + 1e-9)
    assert np.all(h["block"][1:] == np.floor(n[:-1] / 10 + 1e-9).astype(int) % 2)
    np.testing.assert_array_equal(h["load_factor"], np.where(h["block"] == 0, 1.0, 0.7))
    assert {10.0, 20.0, 500.0} <= set(np.round(n, 9))


def test_threshold_above_k0_arrests_at_once(tmp_path):
    """K(a0) below dK_th in every block: stop "arrest" at N = 0, the crack unchanged."""
    k0 = float(plate_k(0.004, 0.012, 1e6))
    summary, h = _run(tmp_path, SMOKE, "arrest", paris=f"dK_th = {1.5 * k0!r}\n")
    assert summary.stop_reason.startswith("arrest")
    assert list(h["N"]) == [0.0] and summary.n_cycles == 0.0


def test_threshold_between_the_blocks(tmp_path):
    """Blocks at 1.0 and 0.3 sigma with 0.3 K < dK_th < K along the run: the crack grows in
    the rows of the high blocks only; a low block is passed in one row without growth."""
    k0 = float(plate_k(0.004, 0.012, 1e6))
    text = SMOKE.replace("a_rel_max = 0.8", "a_rel_max = 0.6") + (
        "\n[[loading.block]]\ncycles = 10\nmax = 1e6\n[[loading.block]]\ncycles = 10\n"
        "max = 0.3e6\n")
    assert plate_k(0.6 * 0.012, 0.012, 1e6) * 0.3 < 0.9 * k0
    summary, h = _run(tmp_path, text, "threshold", paris=f"dK_th = {0.9 * k0!r}\n")
    grew = np.diff(h["a"]) > 0
    low = h["block"][1:] == 1
    assert low.sum() > 3 and not grew[low].any()
    assert grew[~low].all()
    assert np.all(np.diff(h["N"])[low] == 10.0)


@pytest.mark.parametrize("scheme", ["consistent", "paper"])
def test_one_tip_arrested_the_other_grows(plate_factory, scheme):
    """Asymmetric plate (a0 = 12 and 8 mm), dK_th between the two tips' K: the short crack
    keeps its damage while the long one grows (its contact breaks), in both schemes."""
    from demfat.fatigue import FatigueSettings, run_fatigue
    from demfat.solvers.implicit import ImplicitSolver

    sp = asymmetric_plate(plate_factory(4e-3))
    k_long, k_short = plate_k(0.012, 0.05, 1e6), plate_k(0.008, 0.05, 1e6)
    spectrum = Spectrum.constant(0.0, M, threshold=0.5 * (k_long + k_short))
    rows = []
    out = run_fatigue(sp, ImplicitSolver.for_specimen(sp), FatigueSettings(
        10e9, 1e-12, M, 1.0, scheme=scheme, a_rel_max=0.3, spectrum=spectrum,
        dD_max=0.05), sp.delta_bar_intact, on_records=rows.append)
    h = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    assert out.status == "complete", out.stop_reason
    assert len(out.crack_paths[0]) >= 1 and out.crack_paths[1] == []
    assert np.all(h["tip_D"][1:, 1] == h["tip_D"][1, 1]) and h["tip_D"][1, 1] < 1e-3
    assert np.all(np.diff(h["tip_a"][:, 0]) >= 0) and h["tip_a"][-1, 0] > 0.014


def test_toughness_stops_unstable_fracture(tmp_path):
    """K_c = 1.5 K(a0): the run stops "unstable fracture" as soon as the lattice's K_max =
    sqrt(G E) of a tip reaches K_c; every step before ran below it."""
    import re

    k_c = 1.5 * float(plate_k(0.004, 0.012, 1e6))
    summary, h = _run(tmp_path, SMOKE, "kc", paris=f"K_c = {k_c!r}\n")
    assert summary.stop_reason.startswith("unstable fracture")
    k_stop = float(re.search(r"K_max = ([0-9.e+]+)", summary.stop_reason).group(1))
    assert k_stop >= k_c * (1 - 1e-3)
    assert np.sqrt(np.nanmax(h["tip_G"]) * 10e9) < k_c
    assert h["a_rel"][-1] < 0.8


def _random_history(path, points=10_000):
    load = np.random.default_rng(7).uniform(0.0, 1e6, points)
    np.savetxt(path, np.c_[0.01 * np.arange(points), load], delimiter=",",
               header="time, stress", comments="")
    return load


def test_random_history_follows_the_count(tmp_path):
    """A 10^4-point random history on the small plate: the blocks of /input/spectrum hold the
    library's count; the run completes; its N(a) is the reference run's N(a) carried through
    the same count block by block (Spectrum.cycles_to) to 1e-10 (measured 1.5e-11: inside a
    contact the consistent scheme's rate is constant, so both N(a) are piecewise linear
    alike); compare theory prints the equivalent constant amplitude."""
    import rainflow

    load = _random_history(tmp_path / "random.csv")
    _, base = _run(tmp_path, SMOKE, "reference")
    _, h = _run(tmp_path, SMOKE, "random", history='"random.csv"')
    from demfat.results import open_result

    result = open_result(tmp_path / "random.h5")
    assert result.spectrum["cycles"].sum() == sum(n for _, n in rainflow.count_cycles(load))
    spectrum = Spectrum.from_dict(result.spectrum)
    x = np.linspace(0.4, 0.8, 9)  # from a0/b = 0.33 on; the D_1 start puts a_c1 at N = 0
    expected = spectrum.cycles_to(np.interp(x, base["a_rel"], base["N"]))
    np.testing.assert_allclose(np.interp(x, h["a_rel"], h["N"]), expected, rtol=1e-10)
    from demfat.compare import compare_theory
    from demfat.report import comparison_table

    table = comparison_table(compare_theory(result, write=False))
    assert "equivalent constant amplitude (R = 0): s_eq = " in table


@pytest.mark.slow
def test_random_history_life_against_lefm(tmp_path):
    """The 10^4-point random history on the paper plate at d = 1 mm: N at a/b = 0.3 ... 0.8
    within 0.5 % of the Eq. 15-17 integration of the same count (the constant-amplitude run
    is within 0.4 % of its theory at this d)."""
    _random_history(tmp_path / "random.csv")
    text = (CASES / "plate_d1.toml").read_text().replace('scheme = "paper"', "").replace(
        'step_control = "fixed"', "").replace("dD_max = 1e-3", "")
    summary, h = _run(tmp_path, text, "random_d1", history='"random.csv"')
    case = load_case(tmp_path / "random_d1.toml")
    th = plate_theory(0.05, 0.16, 1e6, 10e9, 0.012, 0.045, 1e-12, M, spectrum=case.spectrum)
    for x in (0.3, 0.4, 0.5, 0.6, 0.7, 0.8):
        assert abs(np.interp(x, h["a_rel"], h["N"]) / th.n_at(x) - 1) < 5e-3, x


def test_cases_run(tmp_path):
    """cases/plate_R05.toml and cases/beam_history.toml start and write their spectrum."""
    import h5py

    for name in ("plate_R05", "beam_history"):
        text = (CASES / f"{name}.toml").read_text().replace(
            "a_rel_max = 0.8", "a_rel_max = 0.8\nmax_steps = 3")
        if name == "beam_history":
            text = text.replace('"beam_history.csv"', repr(str(CASES / "beam_history.csv")))
        (tmp_path / f"{name}.toml").write_text(text)
        summary = run_case(load_case(tmp_path / f"{name}.toml"), tmp_path / f"{name}.h5")
        assert summary.status == "complete" and summary.steps == 3
        with h5py.File(tmp_path / f"{name}.h5") as f:
            assert "input/spectrum/rate_factor" in f and len(f["history/block"]) == 4


def test_bad_history_is_one_line_and_writes_nothing(tmp_path):
    """`demfat run` with a history whose time goes back: exit 2, one line naming the CSV file
    and the line, no result; `demfat spectrum` on it: the same."""
    (tmp_path / "h.csv").write_text("time, load\n0, 1e6\n1, 0\n0.5, 1e6\n")
    text = SMOKE.replace("sigma = 1e6", 'sigma = 1e6\nhistory = "h.csv"')
    (tmp_path / "c.toml").write_text(text)
    out = tmp_path / "c.h5"
    one_line_error(run_cli("run", tmp_path / "c.toml", "-o", out, "-q"),
                   r"h\.csv: line 4: time 0.5 does not increase")
    assert not out.exists() and not out.with_name("c.h5.partial").exists()
    one_line_error(run_cli("spectrum", tmp_path / "h.csv"), r"h\.csv: line 4")


def test_spectrum_command(tmp_path):
    """`demfat spectrum` prints the blocks (range, mean, max, R, cycles) and writes a figure."""
    proc = run_cli("spectrum", CASES / "beam_history.csv", "-o", tmp_path, "--classes", "4")
    assert proc.returncode == 0, proc.stderr
    assert "60 counted (half cycles 0.5) in 7 blocks" in proc.stdout
    assert "range" in proc.stdout and "cycles" in proc.stdout
    assert (tmp_path / "beam_history_count.png").stat().st_size > 1000
