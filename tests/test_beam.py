"""The three-point-bend beam of Sec. 4.2: supports and statics, partial initial crack, the
lattice's G against the SENB formula, and the paper's case end to end (acceptance of issue 4)."""

import numpy as np
import pytest

from conftest import CASES, crack_line, history, rel, run_cli
from demfat.case import load_case, parse_case
from demfat.damage import crack_from_damage, damage_from_crack
from demfat.fatigue import run_fatigue
from demfat.simulation import build_specimen, fatigue_settings, intact_delta_bar
from demfat.solvers.implicit import ImplicitSolver
from demfat.specimen import square_beam as beam

BEAM_CASE = CASES / "beam_bazant_xu.toml"
#: The paper's beam (Sec. 4.2) at d = 4 mm: 38 x 102 particles, fast.
E, W, F = 27120e6, 0.0381, 4147.4
COARSE = dict(depth=0.1524, span=0.381, length=0.4064, thickness=W, diameter=0.004,
              crack_length=0.0323, force=F, kn=E * W, ks=E * W)


def _coarse_case_text(**fatigue):
    text = BEAM_CASE.read_text().replace("diameter = 0.002", "diameter = 0.004")
    text = text.replace('name = "beam_bazant_xu"', 'name = "beam_d4"')
    for key, value in fatigue.items():
        text = text.replace("a_rel_max = 0.8\n", "") if key == "a_rel_max" else text
        text = text.replace("[fatigue]\n", f"[fatigue]\n{key} = {value}\n")
    return text


def test_paper_beam_tip_starts_at_d_040():
    """Acceptance 1: with p = 2.85 given, the tip contact of a0 = 16 d + 0.15 d starts with
    D = 0.40 +- 0.005 (Eq. 13), at a/H = 0.2125 and N = 10."""
    case = load_case(BEAM_CASE)
    specimen = build_specimen(case)
    assert specimen.a0 == pytest.approx(0.032) and specimen.initial_a_c[0] == pytest.approx(3e-4)
    solver = ImplicitSolver.for_specimen(specimen)
    rows = []
    settings = fatigue_settings(case)
    import dataclasses

    out = run_fatigue(specimen, solver, dataclasses.replace(settings, max_steps=1),
                      intact_delta_bar(solver, specimen), on_records=rows.append)
    tip_d0 = rows[0]["tip_D"][0, 0]
    assert abs(tip_d0 - 0.40) <= 0.005, tip_d0
    assert out.initial_tip["D"] == pytest.approx(damage_from_crack(0.15, 2.85), rel=1e-12)
    assert out.initial_tip["p_source"] == "given"
    assert rows[0]["N"][0] == 10.0 and rows[0]["a_rel"][0] == pytest.approx(32.3 / 152, abs=1e-4)
    # The model's own p against the paper's "average value of p = 2.85" (Sec. 4.2): measured
    # 2.8585, bound 3x the deviation.
    tip = out.initial_tip
    assert abs(tip["p_model"] - 2.85) < 0.025, tip["p_model"]
    # a_c is Eq. 12 of that damage with the model's own p (the tip sits on its own Eq. 13).
    assert tip["a_c"] == pytest.approx(0.002 * crack_from_damage(tip["D"], tip["p_model"]),
                                       rel=1e-12)


def test_measured_p_starts_the_tip_at_a_c0():
    """Without initial_p the model's own p (a D1 start) sets D; a_c is then exactly a_c0 and
    D = Eq. 13 (a_c0, p_model)."""
    sp = beam(**COARSE)
    solver = ImplicitSolver.for_specimen(sp)
    case = parse_case(_coarse_case_text().replace("initial_p = 2.85\n", ""))
    import dataclasses

    settings = dataclasses.replace(fatigue_settings(case), max_steps=1)
    out = run_fatigue(sp, solver, settings, intact_delta_bar(solver, sp))
    tip = out.initial_tip
    assert tip["p_source"] == "measured"
    assert tip["a_c"] == pytest.approx(3e-4, rel=1e-9)
    assert tip["D"] == pytest.approx(damage_from_crack(3e-4 / 0.004, tip["p_model"]), rel=1e-9)


def test_beam_statics_and_checkerboard_mode():
    """Pinned + roller supports carry F/2 each (sum F), no horizontal reaction; the theta
    constraint of the checkerboard rotation mode carries none. Without it the stiffness is
    singular: theta_i = +-1 alternating costs no energy."""
    sp = beam(**COARSE)
    solver = ImplicitSolver.for_specimen(sp)
    fixed = sorted(3 * sp.constraints[:, 0] + sp.constraints[:, 1])
    r = dict(zip(fixed, solver.reactions()))
    (left, _), _, (right, _), (theta_p, _) = sp.constraints
    assert rel(r[3 * left + 1], F / 2) < 1e-9 and rel(r[3 * right + 1], F / 2) < 1e-9
    assert rel(r[3 * left + 1] + r[3 * right + 1], F) < 1e-9
    assert abs(r[3 * left]) < 1e-9 * F and abs(r[3 * theta_p + 2]) < 1e-12 * F * 0.004
    # Supports symmetric about mid-span, the load on the two middle top particles.
    x = sp.packing.positions[:, 0]
    mid = sp.dimensions["length"] / 2
    assert x[right] - mid == pytest.approx(mid - x[left])
    assert sp.dimensions["span"] == pytest.approx(x[right] - x[left])
    loaded = np.flatnonzero(sp.load[:, 1])
    assert len(loaded) == 2 and sp.load[:, 1].sum() == pytest.approx(-F)
    # The checkerboard mode passes the three supports (it has no translation) and costs no
    # energy, so without the theta constraint the reduced stiffness has it as a null vector.
    import scipy.sparse as sps

    from demfat.contact import stiffness_triplets

    pk = sp.packing
    rows, cols, vals = stiffness_triplets(pk.contacts, pk.normals, pk.arms, pk.radii, sp.kn,
                                          sp.ks, sp.damage0)
    n3 = 3 * pk.n_particles
    k = sps.coo_matrix((vals, (rows, cols)), shape=(n3, n3)).tocsr()
    col, row = np.round(pk.positions.T / 0.004 - 0.5).astype(int)
    mode = np.zeros((pk.n_particles, 3))
    mode[:, 2] = (-1.0) ** (row + col)
    mode = mode.ravel()
    assert not mode[3 * sp.constraints[:3, 0] + sp.constraints[:3, 1]].any()
    assert np.abs(k @ mode).max() < 1e-9 * abs(k.diagonal()).max()
    assert mode[3 * theta_p + 2] != 0  # the fourth constraint excludes it


@pytest.mark.explicit
def test_explicit_solver_agrees_on_a_small_beam():
    """The explicit solver honours supports that carry reactions: the intact load-point
    deflection of a 12 x 32 beam agrees with the implicit solve to 2e-8 (measured 7.0e-9)."""
    from demfat.solvers.explicit import ExplicitSolver

    sp = beam(**dict(COARSE, diameter=0.0127, platen_width=0.0254))
    implicit = ImplicitSolver.for_specimen(sp).delta_bar()
    explicit = ExplicitSolver.for_specimen(sp, tolerance=1e-9).delta_bar()
    assert rel(explicit, implicit) < 2e-8


def test_paper_beam_effective_dimensions():
    """H, S, L round to whole particles (L to an even count, for a mid-span crack line)."""
    sp = build_specimen(load_case(BEAM_CASE))
    dims = {k: round(v * 1e3, 6) for k, v in sp.dimensions.items()}
    assert dims == dict(depth=152.0, span=382.0, length=408.0, platen_width=4.0,
                        crack_length=32.3)
    assert sp.packing.n_particles == 76 * 204


@pytest.mark.parametrize("diameter", [0.004, 0.002])
def test_lattice_g_against_the_senb_formula(diameter):
    """Acceptance 2: the compliance-jump G of the beam is within 5 % of K^2/E (Guinea et al.)
    at a + d/2 for 0.2 <= a/H <= 0.6. Measured: 0.987-1.030 at d = 4 mm, 0.971-1.003 at
    d = 2 mm, a lattice error of first order in d (the slow test below)."""
    from demfat.compliance import break_sequence
    from demfat.theory import beam_k

    sp = beam(**dict(COARSE, diameter=diameter))
    solver = ImplicitSolver.for_specimen(sp)
    h, s = sp.dimensions["depth"], sp.dimensions["span"]
    n0 = round(sp.a0[0] / diameter)
    last = int(np.ceil(0.6 * h / diameter))
    cc = break_sequence(solver, sp, [crack_line(sp, 0)[n0:last]])
    x = cc.a_mid / h
    ratio = (cc.g / (beam_k(cc.a_mid, h, s, W, F) ** 2 / E))[(x >= 0.2) & (x <= 0.6)]
    assert len(ratio) >= 0.35 * h / diameter
    assert np.abs(ratio - 1).max() <= 0.05, (ratio.min(), ratio.max())


def _g_ratio(diameter, span, length, platen=0.004):
    from demfat.compliance import break_sequence
    from demfat.theory import beam_k

    sp = beam(**dict(COARSE, diameter=diameter, span=span, length=length, platen_width=platen))
    h, s = sp.dimensions["depth"], sp.dimensions["span"]
    n0 = round(sp.a0[0] / diameter)
    cc = break_sequence(ImplicitSolver.for_specimen(sp), sp,
                        [crack_line(sp, 0)[n0:int(np.ceil(0.62 * h / diameter))]])
    ratio = cc.g / (beam_k(cc.a_mid, h, s, W, F) ** 2 / E)
    return np.interp([0.22, 0.3, 0.4, 0.5, 0.6], cc.a_mid / h, ratio)


@pytest.mark.slow
def test_lattice_g_converges_at_first_order_in_d():
    """The README's table: G lattice / G formula at a/H = 0.22 ... 0.6 for d = 4, 2, 1 mm
    (platen 4 mm), S/H = 2.5 and 4. Each halving of d moves the ratio by about half the
    previous change (first order: 0.5); the extrapolated limit d -> 0 lies within the
    acceptance's 5 % of the formula (measured: 2-5 % below it at S/H = 2.5, 1-2 % at S/H = 4,
    where the formula is ASTM E399's). About 60 s."""
    for span, length in ((0.381, 0.4064), (0.6096, 0.66)):
        r4, r2, r1 = (_g_ratio(d, span, length) for d in (0.004, 0.002, 0.001))
        step = (r2 - r1) / (r4 - r2)
        assert np.all((step > 0.4) & (step < 0.6)), step
        limit = r1 - (r2 - r1)
        assert np.all(np.abs(limit - 1) <= 0.05), limit


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """`demfat reproduce beam`: the paper's beam run, compared and plotted."""
    out = tmp_path_factory.mktemp("beam")
    proc = run_cli("reproduce", "beam", "-o", out, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out


def test_paper_beam_run_grows_monotonically(reproduced):
    """Acceptance 3: the run completes, a/H grows monotonically from 0.2125 to the stop limit,
    and the effective dimensions and the initial tip are in the result."""
    h = history(reproduced / "beam_bazant_xu.h5")
    assert h["attrs"]["status"] == "complete"
    assert h["attrs"]["stop_reason"] == "a/H reached a_rel_max = 0.8"
    assert h["a_rel"][0] == pytest.approx(0.2125, abs=1e-4) and h["N"][0] == 10.0
    assert h["a_rel"][-1] >= 0.8
    assert np.all(np.diff(h["a"]) > 0) and np.all(np.diff(h["N"]) > 0)
    assert np.all(np.diff(h["delta_ratio"]) < 0)
    assert h["lattice_attrs"]["effective_span"] == pytest.approx(0.382)
    assert h["attrs"]["initial_tip_p"] == 2.85


def test_paper_beam_n_against_compliance_and_theory(reproduced):
    """Acceptance 3: N within 6e-5 of the compliance prediction at a/H = 0.3, 0.4, 0.5 with
    the default step control (measured -1.95e-5; the acceptance asked for 3 %); against the
    formula theory N is about 14 % higher, which is (G_lattice/G_formula)^(-M/2) of the first
    contacts, where the cycles are spent (measured to 0.19 %, bound 0.6 %)."""
    import h5py

    with h5py.File(reproduced / "beam_bazant_xu.h5") as f:
        h = {k: f["history"][k][()] for k in ("N", "a_rel")}
        cc = {k: f["compliance"][k][()] for k in ("a", "N", "G", "G_formula")}
        th = {k: f["theory"][k][()] for k in ("a_rel", "N")}
        depth = f["lattice"].attrs["ref_length"]
    m = 9.27
    predicted = (cc["G"][0] / cc["G_formula"][0]) ** (-m / 2)
    for a_rel in (0.3, 0.4, 0.5):
        n_dem = np.interp(a_rel, h["a_rel"], h["N"])
        n_cc = np.interp(a_rel * depth, cc["a"], cc["N"])
        n_th = np.interp(a_rel, th["a_rel"], th["N"])
        assert abs(n_dem / n_cc - 1) < 6e-5, (a_rel, n_dem, n_cc)
        assert abs((n_cc / n_th) / predicted - 1) < 0.006, (a_rel, n_cc / n_th, predicted)
    report = (reproduced / "REPORT.md").read_text()
    assert "## Energy release rate: lattice against the formula" in report
    assert len(list((reproduced / "figures").glob("*.png"))) == 4


def test_compare_and_plot_handle_the_beam(reproduced, tmp_path):
    result = reproduced / "beam_bazant_xu.h5"
    proc = run_cli("compare", "theory", result)
    assert proc.returncode == 0, proc.stderr
    assert "a/H" in proc.stdout and "0.30" in proc.stdout
    proc = run_cli("compare", "compliance", result)
    assert proc.returncode == 0, proc.stderr
    assert "G lattice (compliance jump) / K^2/E formula" in proc.stdout
    proc = run_cli("plot", "crack", result, "-o", tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "beam_bazant_xu_crack.png").exists()


def test_beam_case_file_is_the_paper_case():
    from demfat.paper import beam_case_text

    assert BEAM_CASE.read_text() == beam_case_text()
    assert load_case(BEAM_CASE).resolved() == parse_case(beam_case_text()).resolved()


def test_run_summary_reports_dimensions_and_initial_p(tmp_path):
    case = tmp_path / "beam_d4.toml"
    case.write_text(_coarse_case_text(a_rel_max=0.3))
    proc = run_cli("run", case, "-o", tmp_path / "out.h5")
    assert proc.returncode == 0, proc.stderr
    assert "dimensions   depth 152 mm, span 380 mm, length 408 mm" in proc.stdout
    assert "p = 2.85 (given) -> D = 0.2379" in proc.stdout
    assert "final a/H" in proc.stdout


def test_paper_scheme_starts_the_partial_tip_too(tmp_path):
    """The paper's scheme (Eq. 14 increments, fixed dD) starts from the same partial tip and
    converges to the compliance prediction at first order in dD (docs/model.md): N below it
    (the increment over-predicts dD, the crack runs fast), the gap halving with dD. Measured
    at d = 4 mm, a/H = 0.3-0.5: -5.7 to -5.8 % at dD = 2e-3, -2.9 to -3.0 % at 1e-3, -1.5 % at
    5e-4 (ratios 1.95-1.97)."""
    from demfat.compare import compare_compliance
    from demfat.results import open_result

    gaps = []
    for cap in (2e-3, 1e-3):
        case = tmp_path / f"beam_paper_{cap}.toml"
        case.write_text(_coarse_case_text(scheme='"paper"', step_control='"fixed"',
                                          dD_max=cap, a_rel_max=0.5))
        out = tmp_path / f"paper_{cap}.h5"
        proc = run_cli("run", case, "-o", out, "--quiet")
        assert proc.returncode == 0, proc.stderr
        _, dem, _ = compare_compliance(open_result(out), write=False)
        gaps.append(np.array([row.dn_rel for row in dem.rows]))
    assert np.all(gaps[1] < 0), gaps
    order = np.log2(gaps[0] / gaps[1])  # first order: 1
    assert np.all(np.abs(order - 1) < 0.1), order


@pytest.mark.slow
def test_reproduce_all(tmp_path):
    """`demfat reproduce all`: the plates and the beam, with an index report (about 40 s)."""
    proc = run_cli("reproduce", "all", "-o", tmp_path, timeout=900)
    assert proc.returncode == 0, proc.stderr
    index = (tmp_path / "REPORT.md").read_text()
    assert "plate/REPORT.md" in index and "beam/REPORT.md" in index
    assert (tmp_path / "plate" / "plate_d2.h5").exists()
    assert (tmp_path / "beam" / "beam_bazant_xu.h5").exists()
