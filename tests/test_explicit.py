"""The explicit (dynamic relaxation) solver against the exact implicit one."""

import dataclasses

import numpy as np
import pytest

from conftest import CASES, PLATE, E, history, rel, run_cli
from demfat.errors import NotConverged
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.solvers.explicit import ExplicitSolver
from demfat.solvers.implicit import ImplicitSolver


@pytest.fixture(scope="module")
def plate_d4():
    from demfat.specimen import square_plate as plate

    kw = PLATE
    return plate(kw["width"], kw["height"], kw["thickness"], 4e-3, kw["crack_length"],
                 kw["sigma"], kw["kn"], kw["ks"])


def test_intact_plate(plate_d4):
    """Density scaling, local damping 0.7, unbalanced-force ratio 1e-6: the intact delta_bar
    within 6e-7 of (n_rows - 1) d sigma / E (measured 1.8e-7), in a few thousand sweeps from
    rest."""
    sp = plate_d4
    solver = ExplicitSolver(sp.packing, sp.kn, sp.ks, sp.load, sp.constraints, sp.measure,
                            np.zeros(sp.packing.n_contacts), sp.thickness, tolerance=1e-6)
    expected = (round(PLATE["height"] / 4e-3) - 1) * 4e-3 * PLATE["sigma"] / E
    assert rel(solver.delta_bar(), expected) < 6e-7
    assert solver.last_ratio < 1e-6 and 0 < solver.last_sweeps < 20_000


@pytest.mark.parametrize("damping", ["local", "viscous"])
def test_cracked_plate_matches_implicit(plate_d4, damping):
    """With the initial cracks: delta_bar within 6e-6 (measured 2.0e-6 local, 3.9e-8
    viscous) and the tip contacts' normal displacements within 1e-4 (measured 2.7e-5,
    2.8e-5) of the implicit solve."""
    sp = plate_d4
    implicit = ImplicitSolver.for_specimen(sp)
    explicit = ExplicitSolver.for_specimen(sp, damping=damping, tolerance=1e-6)
    assert rel(explicit.delta_bar(), implicit.delta_bar()) < 6e-6
    dn_e, _ = explicit.contact_displacements(sp.tips)
    dn_i, _ = implicit.contact_displacements(sp.tips)
    np.testing.assert_allclose(dn_e, dn_i, rtol=1e-4)


def test_non_convergence_fails_the_run_and_keeps_the_history(plate_d4):
    sp = plate_d4
    solver = ExplicitSolver.for_specimen(sp)
    solver.delta_bar()  # the first equilibrium converges ...
    solver._max_sweeps = 5  # ... the next ones cannot
    rows = []
    outcome = run_fatigue(sp, solver, FatigueSettings(E, 1e-12, 1.25, 1.0), sp.delta_bar_intact,
                          on_records=rows.append)
    assert outcome.status == "failed" and "did not converge" in outcome.stop_reason
    assert sum(len(r["N"]) for r in rows) >= 1


def test_cli_reports_a_failed_explicit_run(tmp_path):
    """An explicit run whose first equilibrium does not converge: exit 1, the reason on one
    line, and no result (nothing was computed)."""
    case = tmp_path / "x.toml"
    case.write_text((CASES / "smoke.toml").read_text()
                    + '\n[solver]\nkind = "explicit"\nmax_sweeps = 10\n')
    out = tmp_path / "x.h5"
    proc = run_cli("run", case, "-o", out, "-q")
    assert proc.returncode == 1 and "did not converge" in proc.stderr
    assert "no result written" in proc.stderr and not out.exists()


def test_loose_tolerance_final_fracture_names_the_tolerance(tmp_path):
    """At the default tolerance 1e-5 the smoke plate's Sec. 3.2 differences of equilibria are
    too noisy: the run stops early, and the stop reason says which [solver] tolerance to try."""
    case = tmp_path / "x.toml"
    case.write_text((CASES / "smoke.toml").read_text() + '\n[solver]\nkind = "explicit"\n')
    out = tmp_path / "x.h5"
    assert run_cli("run", case, "-o", out, "-q").returncode == 0
    h = history(out)
    reason = h["attrs"]["stop_reason"]
    assert h["attrs"]["status"] == "complete" and h["a_rel"][-1] < 0.8
    assert reason.startswith("final fracture") and "tolerance = 1e-05 is too loose" in reason
    assert "try 1e-08" in reason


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


def _two_pass(solver, sp, sweeps):
    """Reference leapfrog in numpy: all contact forces (Eq. 1) from the previous step, then
    every particle."""
    pk = sp.packing
    p, q = pk.contacts[:, 0], pk.contacts[:, 1]
    nx, ny = pk.normals[:, 0], pk.normals[:, 1]
    lp, lq = pk.arms[:, 0], pk.arms[:, 1]
    kn, ks = (1 - solver._d) * sp.kn, (1 - solver._d) * sp.ks
    u = np.zeros((pk.n_particles, 3))
    v = np.zeros_like(u)

    def gap(x):
        dx, dy = x[q, 0] - x[p, 0], x[q, 1] - x[p, 1]
        return dx * nx + dy * ny, dy * nx - dx * ny - (lp * x[p, 2] + lq * x[q, 2])

    for _ in range(sweeps):
        (dn, ds), (vn, vs) = gap(u), gap(v)
        fn = kn * dn + solver._cn * vn
        fs = ks * ds + solver._cs * vs
        f = sp.load.copy()
        for k, g in enumerate((fn * nx - fs * ny, fn * ny + fs * nx)):
            np.add.at(f[:, k], p, g)
            np.add.at(f[:, k], q, -g)
        np.add.at(f[:, 2], p, lp * fs)
        np.add.at(f[:, 2], q, lq * fs)
        f -= solver._alpha * np.abs(f) * np.sign(v)
        v += solver.dt * solver._inv_mass * f
        u += solver.dt * v
    return u


def _flipped(sp):
    """The specimen with every other contact stored q -> p (normal and arms flipped with it)."""
    pk = sp.packing
    flip = np.arange(pk.n_contacts) % 2 == 1
    packing = dataclasses.replace(
        pk, contacts=np.where(flip[:, None], pk.contacts[:, ::-1], pk.contacts),
        normals=np.where(flip[:, None], -pk.normals, pk.normals),
        arms=np.where(flip[:, None], pk.arms[:, ::-1], pk.arms))
    return dataclasses.replace(sp, packing=packing)


@pytest.mark.parametrize("damping, sweeps", [("viscous", 400), ("local", 3)])
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("flip", [False, True])
def test_one_pass_sweep_equals_two_passes(plate_d4, damping, sweeps, threads, flip):
    """The fused pass (every contact on the previous step's state) against the two-pass
    reference, to round-off, also with contacts stored from the higher index. Local damping
    only for a few sweeps: sign(v) at v = 0 turns a rounding difference in a particle just
    reached by the wave into a different force. Two threads for 40 viscous sweeps, enough
    for the waves from both loaded edges to cross the 40 rows: every sweep is a parallel
    region, which costs a scheduler slice when the other core is busy."""
    sp = _flipped(plate_d4) if flip else plate_d4
    if threads > 1:
        sweeps = min(sweeps, 40)
    solver = ExplicitSolver.for_specimen(sp, damping=damping, threads=threads, tolerance=0.0,
                                         max_sweeps=sweeps, min_block_contacts=0)
    with pytest.raises(NotConverged):
        solver.delta_bar()
    u = _two_pass(solver, sp, sweeps)
    assert np.abs(u).max() > 0
    assert np.abs(solver._u - u).max() < 1e-12 * np.abs(u).max()


@pytest.mark.parametrize("damping", ["local", "viscous"])
def test_two_threads_sweep_bit_for_bit(plate_d4, damping):
    """The race-free two-block kernel sums every particle's forces in the one-block order:
    after the same 30 sweeps the two-thread state equals the one-thread state bit for bit
    (the fast form of the next test: equal sweeps imply equal equilibria)."""
    sp = plate_d4
    states = []
    for threads in (1, 2):
        solver = ExplicitSolver.for_specimen(sp, damping=damping, threads=threads,
                                             tolerance=0.0, max_sweeps=30,
                                             min_block_contacts=0)
        assert solver._threads == threads
        with pytest.raises(NotConverged):
            solver.delta_bar()
        states.append(solver._u)
    assert np.abs(states[0]).max() > 0
    np.testing.assert_array_equal(states[1], states[0])


@pytest.mark.slow
@pytest.mark.parametrize("damping", ["local", "viscous"])
def test_two_threads_give_the_same_equilibrium(plate_d4, damping):
    """The race-free two-block kernel sums every particle's forces in the one-block order:
    the same sweeps and delta_bar to round-off (in fact bit for bit). Slow: thousands of
    parallel regions, each a scheduler slice on a busy machine (17 s idle, minutes loaded)."""
    sp = plate_d4
    one = ExplicitSolver.for_specimen(sp, damping=damping, tolerance=1e-7)
    two = ExplicitSolver.for_specimen(sp, damping=damping, tolerance=1e-7, threads=2,
                                      min_block_contacts=0)
    assert len(two._layout.bounds) == 3 and two._layout.cross < sp.packing.n_contacts
    # Without min_block_contacts = 0 the d = 4 mm plate (1,935 contacts) keeps one block.
    assert ExplicitSolver.for_specimen(sp, threads=2)._threads == 1
    assert rel(two.delta_bar(), one.delta_bar()) < 1e-12
    assert two.last_sweeps == one.last_sweeps
    np.testing.assert_array_equal(two._u, one._u)


@pytest.mark.slow
def test_plate_d4_fatigue_with_the_explicit_solver(tmp_path):
    """cases/plate_d4.toml (paper scheme, 7000 steps) with kind = explicit, tolerance 1e-8:
    N within 0.5 % of the implicit run at a/b = 0.5 and 0.8 (about 5 minutes)."""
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
