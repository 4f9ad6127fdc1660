"""The explicit (dynamic relaxation) solver against the exact implicit one."""

import dataclasses

import numpy as np
import pytest

from conftest import CASES, PLATE, E, history, rel, run_cli
from demfat.errors import NotConverged
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.solvers.explicit import ExplicitSolver
from demfat.solvers.implicit import ImplicitSolver

pytestmark = pytest.mark.explicit


@pytest.fixture(scope="module")
def plate_d4():
    from demfat.specimen import square_plate as plate

    kw = PLATE
    return plate(kw["width"], kw["height"], kw["thickness"], 4e-3, kw["crack_length"],
                 kw["sigma"], kw["kn"], kw["ks"])


def test_intact_plate(plate_d4):
    """Density scaling, adaptive damping, unbalanced-force ratio 1e-6: the intact delta_bar
    within 6e-7 of (n_rows - 1) d sigma / E (measured 1.8e-7), in under 2,000 sweeps from rest
    (measured 800; local damping 0.7 needs about 7,500)."""
    sp = plate_d4
    solver = ExplicitSolver(sp.packing, sp.kn, sp.ks, sp.load, sp.constraints, sp.measure,
                            np.zeros(sp.packing.n_contacts), sp.thickness, tolerance=1e-6)
    expected = (round(PLATE["height"] / 4e-3) - 1) * 4e-3 * PLATE["sigma"] / E
    assert rel(solver.delta_bar(), expected) < 6e-7
    assert solver.last_ratio < 1e-6 and 0 < solver.last_sweeps < 2_000


@pytest.mark.parametrize("damping", ["adaptive", "local",
                                     pytest.param("viscous", marks=pytest.mark.slow)])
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


def test_smoke_case_with_the_explicit_solver_defaults(tmp_path):
    """The smoke plate (consistent scheme) with only [solver] kind changed: the explicit a(N)
    within 1e-6 of the implicit one (measured 2e-7 and 3e-7 at a/b = 0.5, 0.7), where the old
    default tolerance of 1e-5 stopped the run at its first step with "final fracture"."""
    text = (CASES / "smoke.toml").read_text()
    results = {}
    for kind in ("implicit", "explicit"):
        case = tmp_path / f"{kind}.toml"
        case.write_text(text.replace('name = "smoke"', f'name = "{kind}"')
                        + f'\n[solver]\nkind = "{kind}"\n')
        out = tmp_path / f"{kind}.h5"
        assert run_cli("run", case, "-o", out, "-q").returncode == 0
        results[kind] = history(out)
    ex, im = results["explicit"], results["implicit"]
    assert ex["sweeps"].sum() > 0 and im["sweeps"].sum() == 0
    assert ex["attrs"]["stop_reason"] == im["attrs"]["stop_reason"]
    for a_rel in (0.5, 0.7):
        n_ex = np.interp(a_rel, ex["a_rel"], ex["N"])
        n_im = np.interp(a_rel, im["a_rel"], im["N"])
        assert abs(n_ex / n_im - 1) < 1e-6


def _two_pass(solver, sp, sweeps):
    """Reference leapfrog in numpy: all contact forces (Eq. 1) from the previous step, then
    every particle; the adaptive kind as demfat.relaxation writes it (heavy-ball a, b from the
    Rayleigh quotient, the rigid-body correction of one sweep applied in the next)."""
    pk = sp.packing
    p, q = pk.contacts[:, 0], pk.contacts[:, 1]
    nx, ny = pk.normals[:, 0], pk.normals[:, 1]
    lp, lq = pk.arms[:, 0], pk.arms[:, 1]
    kn, ks = (1 - solver._d) * sp.kn, (1 - solver._d) * sp.ks
    u = np.zeros((pk.n_particles, 3))
    v = np.zeros_like(u)
    h = solver.dt * solver._relaxation.inv_mass
    free = h > 0
    adaptive = solver._relaxation.damping == "adaptive"
    if adaptive:
        rg = solver._relaxation.rigid
        xy = pk.positions - pk.positions.mean(axis=0)
        sup = solver._relaxation.perm[rg.particles.astype(np.int64)]
        bound = lam = solver._relaxation.dyn[1]
        c, wf, wmw = np.zeros(3), 0.0, 0.0

    def gap(x):
        dx, dy = x[q, 0] - x[p, 0], x[q, 1] - x[p, 1]
        return dx * nx + dy * ny, dy * nx - dx * ny - (lp * x[p, 2] + lq * x[q, 2])

    for k in range(sweeps):
        (dn, ds), (vn, vs) = gap(u), gap(v)
        fn = kn * dn + solver._relaxation.cn * vn
        fs = ks * ds + solver._relaxation.cs * vs
        f = sp.load.copy()
        for j, g in enumerate((fn * nx - fs * ny, fn * ny + fs * nx)):
            np.add.at(f[:, j], p, g)
            np.add.at(f[:, j], q, -g)
        np.add.at(f[:, 2], p, lp * fs)
        np.add.at(f[:, 2], q, lq * fs)
        if not adaptive:
            f -= solver._relaxation.alpha * np.abs(f) * np.sign(v)
            v += h * f
            u += solver.dt * v
            continue
        f[sup] -= rg.KZ @ c
        f = np.where(free, f, 0.0)
        a = 4 / (np.sqrt(bound) + np.sqrt(lam)) ** 2
        b = ((np.sqrt(bound) - np.sqrt(lam)) / (np.sqrt(bound) + np.sqrt(lam))) ** 2
        w = b * v + a * h * f
        shift = np.column_stack([c[0] - xy[:, 1] * c[2], c[1] + xy[:, 0] * c[2],
                                 np.full(len(u), c[2])])
        u += solver.dt * w + np.where(free, shift, 0.0)
        if k > 0 and wmw > 0 and (wf - np.sum(v * f)) / wmw > 0:
            lam = min((wf - np.sum(v * f)) / wmw, bound)
        wf, wmw = np.sum(w * f), np.sum(np.where(free, w * w / np.where(free, h, 1), 0.0))
        g = [f[:, 0].sum(), f[:, 1].sum(), np.sum(xy[:, 0] * f[:, 1] - xy[:, 1] * f[:, 0]
                                                  + f[:, 2])]
        c = rg.Ei @ g
        v = w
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


@pytest.mark.parametrize("damping, sweeps", [("viscous", 400), ("local", 3), ("adaptive", 300)])
@pytest.mark.parametrize("threads", [1, pytest.param(2, marks=pytest.mark.slow)])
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


@pytest.mark.parametrize("damping", ["local",
                                     pytest.param("viscous", marks=pytest.mark.slow)])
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
        assert solver._relaxation.threads == threads
        with pytest.raises(NotConverged):
            solver.delta_bar()
        states.append(solver._u)
    assert np.abs(states[0]).max() > 0
    np.testing.assert_array_equal(states[1], states[0])


@pytest.mark.slow
@pytest.mark.parametrize("damping", ["adaptive", "local", "viscous"])
def test_two_threads_give_the_same_equilibrium(plate_d4, damping):
    """The race-free two-block kernel sums every particle's forces in the one-block order:
    the same sweeps and delta_bar to round-off (bit for bit with local and viscous damping;
    the adaptive kind adds its global sums per block: 9e-10 relative measured). Slow: thousands of
    parallel regions, each a scheduler slice on a busy machine (17 s idle, minutes loaded)."""
    sp = plate_d4
    one = ExplicitSolver.for_specimen(sp, damping=damping, tolerance=1e-7)
    two = ExplicitSolver.for_specimen(sp, damping=damping, tolerance=1e-7, threads=2,
                                      min_block_contacts=0)
    layout = two._relaxation.layout
    assert len(layout.bounds) == 3 and layout.cross < sp.packing.n_contacts
    # Without min_block_contacts = 0 the d = 4 mm plate (1,935 contacts) keeps one block.
    assert ExplicitSolver.for_specimen(sp, threads=2)._relaxation.threads == 1
    assert rel(two.delta_bar(), one.delta_bar()) < 1e-12
    assert two.last_sweeps == one.last_sweeps
    if damping == "adaptive":
        np.testing.assert_allclose(two._u, one._u, rtol=3e-9, atol=1e-20)
    else:
        np.testing.assert_array_equal(two._u, one._u)


def test_rigid_modes_of_the_plate(plate_d4):
    """Z^T K Z of the translations in closed form: particle 0 (a corner, one horizontal and one
    vertical contact) fixed in x gives k_n + k_s; particles 0 and n_cols - 1 fixed in y give
    2 (k_n + k_s). K Z is non-zero only at the fixed particles and their neighbours."""
    sp = plate_d4
    solver = ExplicitSolver.for_specimen(sp)
    rg = solver._relaxation.rigid
    rg.update(sp.damage0)
    e = np.linalg.pinv(rg.Ei)
    k = PLATE["kn"] + PLATE["ks"]
    assert rel(e[0, 0], k) < 1e-12 and rel(e[1, 1], 2 * k) < 1e-12
    nc = round(PLATE["width"] / 4e-3)  # particles per row of the d = 4 mm lattice
    near = {0, 1, nc, nc - 2, nc - 1, 2 * nc - 1}
    assert set(solver._relaxation.perm[rg.particles.astype(np.int64)].tolist()) == near


def _shuffled(sp, seed=1):
    """The specimen with its particles in a random order (contacts renumbered)."""
    pk = sp.packing
    perm = np.random.default_rng(seed).permutation(pk.n_particles)  # new j = old perm[j]
    rank = np.argsort(perm)
    packing = dataclasses.replace(pk, positions=pk.positions[perm], radii=pk.radii[perm],
                                  contacts=rank[pk.contacts])
    cons = sp.constraints.copy()
    cons[:, 0] = rank[cons[:, 0]]
    return dataclasses.replace(sp, packing=packing, load=sp.load[perm], measure=sp.measure[perm],
                               constraints=cons), perm


def test_particle_order_does_not_matter(plate_d4):
    """The solver renumbers the particles along a Hilbert curve: a shuffled packing gets the
    square lattice's contact layout and the same equilibrium, bit for bit, in its own order."""
    sp = plate_d4
    mixed, perm = _shuffled(sp)
    a = ExplicitSolver.for_specimen(sp, tolerance=1e-6)
    b = ExplicitSolver.for_specimen(mixed, tolerance=1e-6)
    np.testing.assert_array_equal(a._relaxation.layout.cp, b._relaxation.layout.cp)
    np.testing.assert_array_equal(a._relaxation.layout.cq, b._relaxation.layout.cq)
    assert b.delta_bar() == a.delta_bar() and b.last_sweeps == a.last_sweeps
    np.testing.assert_array_equal(b.displacement(), a.displacement()[perm])


def test_jittered_lattice_matches_implicit(plate_d4):
    """A square lattice with centres moved by up to 0.15 d (normals and arms from the moved
    centres, contact at the midpoint): delta_bar and the tip openings within 1e-4 of the
    implicit solver at tolerance 1e-6."""
    sp = plate_d4
    pk = sp.packing
    rng = np.random.default_rng(7)
    pos = pk.positions + rng.uniform(-0.15, 0.15, pk.positions.shape) * pk.mean_diameter
    gap = pos[pk.contacts[:, 1]] - pos[pk.contacts[:, 0]]
    dist = np.linalg.norm(gap, axis=1)
    packing = dataclasses.replace(pk, positions=pos, normals=gap / dist[:, None],
                                  arms=np.column_stack([dist, dist]) / 2)
    jittered = dataclasses.replace(sp, packing=packing)
    implicit = ImplicitSolver.for_specimen(jittered)
    explicit = ExplicitSolver.for_specimen(jittered, tolerance=1e-6)
    assert rel(explicit.delta_bar(), implicit.delta_bar()) < 1e-4
    dn_e, _ = explicit.contact_displacements(sp.tips)
    dn_i, _ = implicit.contact_displacements(sp.tips)
    np.testing.assert_allclose(dn_e, dn_i, rtol=1e-4)


def test_random_plate_matches_implicit_at_1e_6():
    """cases/plate_random_d1.toml (16,441 discs, random packing) from rest at tolerance 1e-6,
    the default ratio: every intact bond's opening (|(delta_n, delta_s)| of Eq. 3-7) within
    1e-4 of the largest of the implicit solve (measured 3.7e-5 in 2,190 sweeps; the mean
    ratio stops at 1,990 sweeps with 1.10e-4). The broken bonds of the initial crack are left
    out: where they cut a disc loose its place is not determined (the implicit solver pins
    it, docs/cracks.md "Free bodies")."""
    from demfat.case import load_case
    from demfat.simulation import build_specimen

    sp = build_specimen(load_case(CASES / "plate_random_d1.toml"))
    intact = np.flatnonzero(sp.damage0 < 1.0)
    implicit = np.column_stack(ImplicitSolver.for_specimen(sp).contact_displacements(intact))
    explicit = ExplicitSolver.for_specimen(sp, tolerance=1e-6)
    error = np.linalg.norm(np.column_stack(explicit.contact_displacements(intact)) - implicit,
                           axis=1)
    assert error.max() < 1e-4 * np.linalg.norm(implicit, axis=1).max()


def test_warm_start_resolves_the_change(plate_d4):
    """A step of the paper's scheme (tip damage + 1e-3) from the previous equilibrium at the
    default tolerance: fewer sweeps than the equilibrium from rest, and the change of the tip
    openings within 1e-4 of the implicit solver's change."""
    sp = plate_d4
    implicit = ImplicitSolver.for_specimen(sp)
    explicit = ExplicitSolver.for_specimen(sp)
    before = [s.contact_displacements(sp.tips)[0] for s in (implicit, explicit)]
    cold = explicit.last_sweeps
    for s in (implicit, explicit):
        s.set_damage(sp.tips, np.full(len(sp.tips), 1e-3))
    after = [s.contact_displacements(sp.tips)[0] for s in (implicit, explicit)]
    assert 0 < explicit.last_sweeps < cold
    np.testing.assert_allclose(after[1] - before[1], after[0] - before[0], rtol=1e-4)


@pytest.mark.slow
@pytest.mark.parametrize("ratio", ["mean", "max"])
def test_plate_d1_from_rest_in_few_sweeps(plate_factory, ratio):
    """cases/plate_d1.toml's plate from rest to unbalanced-force ratio 1e-5 in at most 4,100
    sweeps (a well-tuned peer code, whose ratio is the mean one: 4,100 to 8,300; measured
    1,190 mean, 1,260 max); delta_bar within 1e-3 of implicit."""
    sp = plate_factory(1e-3)
    explicit = ExplicitSolver.for_specimen(sp, tolerance=1e-5, ratio=ratio)
    value = explicit.delta_bar()
    assert explicit.last_sweeps <= 4_100
    assert rel(value, ImplicitSolver.for_specimen(sp).delta_bar()) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("scheme, bound", [("paper", 2e-3), ("consistent", 5e-5)])
def test_plate_d4_fatigue_with_the_explicit_solver(tmp_path, scheme, bound):
    """cases/plate_d4.toml with only [solver] kind = "explicit" (and, for the consistent
    scheme, adaptive steps): N within ``bound`` of the implicit run at a/b = 0.5 and 0.8
    (measured 3.8e-4 and 7.1e-4 with the paper's 7,000 steps, about 4 minutes on an idle
    machine; 4e-6 and 1.7e-5 with the consistent scheme)."""
    text = (CASES / "plate_d4.toml").read_text()
    if scheme == "consistent":
        text = (text.replace('scheme = "paper"', 'scheme = "consistent"')
                .replace('step_control = "fixed"', 'step_control = "adaptive"')
                .replace("dD_max = 1e-3", ""))
    out = {}
    for kind in ("implicit", "explicit"):
        case = tmp_path / f"{kind}.toml"
        case.write_text(text.replace('kind = "implicit"', f'kind = "{kind}"'))
        out[kind] = tmp_path / f"{kind}.h5"
        assert run_cli("run", case, "-o", out[kind], "-q", timeout=3000).returncode == 0
    h_ex, h_im = history(out["explicit"]), history(out["implicit"])
    for a_rel in (0.5, 0.8):
        n_ex = np.interp(a_rel, h_ex["a_rel"], h_ex["N"])
        n_im = np.interp(a_rel, h_im["a_rel"], h_im["N"])
        assert abs(n_ex / n_im - 1) < bound
