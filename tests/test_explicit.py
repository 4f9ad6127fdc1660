"""The explicit (dynamic relaxation) solver against the exact implicit one."""

import numpy as np
import pytest

from conftest import CASES, PLATE, E, history, rel, run_cli
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.solvers.explicit import ExplicitSolver
from demfat.solvers.implicit import ImplicitSolver


@pytest.fixture(scope="module")
def plate_d4():
    from demfat.specimen import plate

    kw = PLATE
    return plate(kw["width"], kw["height"], kw["thickness"], 4e-3, kw["crack_length"],
                 kw["sigma"], kw["kn"], kw["ks"])


def test_intact_plate(plate_d4):
    """Density scaling, local damping 0.7, unbalanced-force ratio 1e-6: the intact delta_bar
    within 1e-4 of (n_rows - 1) d sigma / E, in a few thousand sweeps from rest."""
    sp = plate_d4
    solver = ExplicitSolver(sp.packing, sp.kn, sp.ks, sp.load, sp.constraints, sp.measure,
                            np.zeros(sp.packing.n_contacts), sp.thickness, tolerance=1e-6)
    expected = (sp.n_rows - 1) * 4e-3 * PLATE["sigma"] / E
    assert rel(solver.delta_bar(), expected) < 1e-4
    assert solver.last_ratio < 1e-6 and 0 < solver.last_sweeps < 20_000


@pytest.mark.parametrize("damping", ["local", "viscous"])
def test_cracked_plate_matches_implicit(plate_d4, damping):
    """With the initial cracks: delta_bar and the tip contacts' normal forces within 1e-4."""
    sp = plate_d4
    implicit = ImplicitSolver.for_specimen(sp)
    explicit = ExplicitSolver.for_specimen(sp, damping=damping, tolerance=1e-6)
    assert rel(explicit.delta_bar(), implicit.delta_bar()) < 1e-4
    dn_e, _ = explicit.contact_displacements(sp.tips)
    dn_i, _ = implicit.contact_displacements(sp.tips)
    np.testing.assert_allclose(dn_e, dn_i, rtol=1e-4)


def test_non_convergence_fails_the_run_and_keeps_the_history(plate_d4):
    sp = plate_d4
    solver = ExplicitSolver.for_specimen(sp)
    solver.delta_bar()  # the first equilibrium converges ...
    solver._max_sweeps = 5  # ... the next ones cannot
    rows = []
    outcome = run_fatigue(sp, solver, FatigueSettings(E, 1e-12, 1.25, 1.0), sp.intact_delta_bar(),
                          on_records=rows.append)
    assert outcome.status == "failed" and "did not converge" in outcome.stop_reason
    assert sum(len(r["N"]) for r in rows) >= 1


def test_cli_reports_a_failed_explicit_run(tmp_path):
    case = tmp_path / "x.toml"
    case.write_text((CASES / "smoke.toml").read_text()
                    + '\n[solver]\nkind = "explicit"\nmax_sweeps = 10\n')
    out = tmp_path / "x.h5"
    proc = run_cli("run", case, "-o", out, "-q")
    assert proc.returncode == 1 and "did not converge" in proc.stderr
    h = history(out)
    assert h["attrs"]["status"] == "failed" and "did not converge" in h["attrs"]["stop_reason"]


def test_smoke_case_with_the_explicit_solver(tmp_path):
    """The smoke plate (consistent scheme) gives the same a(N) with both solvers."""
    text = (CASES / "smoke.toml").read_text()
    results = {}
    for kind in ("implicit", "explicit"):
        case = tmp_path / f"{kind}.toml"
        case.write_text(text.replace('name = "smoke"', f'name = "{kind}"')
                        + f'\n[solver]\nkind = "{kind}"\ntolerance = 1e-10\n')
        out = tmp_path / f"{kind}.h5"
        assert run_cli("run", case, "-o", out, "-q").returncode == 0
        results[kind] = history(out)
    ex, im = results["explicit"], results["implicit"]
    assert ex["sweeps"].sum() > 0 and im["sweeps"].sum() == 0
    for a_rel in (0.5, 0.7):
        n_ex = np.interp(a_rel, ex["a_rel"], ex["N"])
        n_im = np.interp(a_rel, im["a_rel"], im["N"])
        assert abs(n_ex / n_im - 1) < 5e-3


def test_two_threads_give_the_same_equilibrium(plate_d4):
    """The race-free parallel kernel reaches the serial kernel's equilibrium."""
    sp = plate_d4
    one = ExplicitSolver.for_specimen(sp, tolerance=1e-7)
    two = ExplicitSolver.for_specimen(sp, tolerance=1e-7, threads=2)
    assert rel(two.delta_bar(), one.delta_bar()) < 1e-6
    assert abs(two.last_sweeps - one.last_sweeps) <= 10


@pytest.mark.slow
def test_plate_d4_fatigue_with_the_explicit_solver(tmp_path):
    """cases/plate_d4.toml (paper scheme, 7000 steps) with kind = explicit, tolerance 1e-8:
    N within 0.5 % of the implicit run at a/b = 0.5 and 0.8 (about 10 minutes)."""
    text = (CASES / "plate_d4.toml").read_text()
    explicit = tmp_path / "x.toml"
    explicit.write_text(text.replace('kind = "implicit"', 'kind = "explicit"\ntolerance = 1e-8'))
    out = {}
    for name, case in (("implicit", CASES / "plate_d4.toml"), ("explicit", explicit)):
        out[name] = tmp_path / f"{name}.h5"
        assert run_cli("run", case, "-o", out[name], "-q", timeout=3000).returncode == 0
    h_ex, h_im = history(out["explicit"]), history(out["implicit"])
    for a_rel in (0.5, 0.8):
        n_ex = np.interp(a_rel, h_ex["a_rel"], h_ex["N"])
        n_im = np.interp(a_rel, h_im["a_rel"], h_im["N"])
        assert abs(n_ex / n_im - 1) < 5e-3
