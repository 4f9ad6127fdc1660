"""Integration schemes of Sec. 3.2: "consistent" against "paper", against the lattice's own LEFM.

The reference is `demfat compare compliance`: the run's crack path broken contact by contact
with exact solves, each contact crossed at its own constant G (the model's exact fatigue life).
"""

import numpy as np
import pytest

from conftest import CASES, asymmetric_plate, run_cli
from demfat.compare import compare_compliance
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.results import open_result
from demfat.solvers.implicit import ImplicitSolver

PAPER_LINES = ('scheme = "paper"          # Sec. 3.2 as written, for the reproduction\n'
               'step_control = "fixed"    # every step dD = dD_max\n'
               "D1 = 1e-4\ndD_max = 1e-3\n")


def _plate_case(tmp_path, name, extra=""):
    text = (CASES / "plate_d2.toml").read_text()
    assert PAPER_LINES in text
    text = text.replace(PAPER_LINES, extra).replace('name = "plate_d2"', f'name = "{name}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _run(tmp_path, case):
    out = tmp_path / (case.stem + ".h5")
    proc = run_cli("run", case, "-o", out, "-q")
    assert proc.returncode == 0, proc.stderr
    return open_result(out)


def test_consistent_matches_compliance_in_few_steps(tmp_path):
    """Default scheme (consistent, adaptive): N at a/b = 0.3 ... 0.8 within 1e-4 of the
    model's own LEFM (measured at most 3.4e-5) with at most 10 steps per contact."""
    result = _run(tmp_path, _plate_case(tmp_path, "consistent_d2"))
    assert result.attrs["steps_per_contact"] <= 10
    _, dem, _ = compare_compliance(result, write=False)
    assert len(dem.rows) == 6 and max(abs(r.dn_rel) for r in dem.rows) < 1e-4, dem.rows


def test_consistent_with_a_steep_paris_law(tmp_path):
    """M = 9.27 (the beam's exponent): within 1e-4 of the compliance (measured at most
    3.1e-5) at <= 20 steps/contact."""
    case = _plate_case(tmp_path, "steep", "")
    text = case.read_text().replace("C = 1e-12", "C = 1e-5").replace(
        "M = 1.25", "M = 9.27\nK_ref = 1e6")
    case.write_text(text)
    result = _run(tmp_path, case)
    assert result.attrs["steps_per_contact"] <= 20
    _, dem, _ = compare_compliance(result, write=False)
    assert dem.rows and max(abs(r.dn_rel) for r in dem.rows) < 1e-4, dem.rows


def _asymmetric_plate(plate_factory):
    """Left crack 3 contacts, right crack 2 (d = 4 mm): the tips interact, p and G drift
    inside a contact."""
    return asymmetric_plate(plate_factory(4e-3))


def _cycles_to_first_break(sp, scheme, cap, rtol):
    rows = []
    settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, dD_max=cap, scheme=scheme,
                               step_control="fixed", rtol=rtol, a_rel_max=0.6)
    run_fatigue(sp, ImplicitSolver.for_specimen(sp), settings, sp.delta_bar_intact,
                on_records=rows.append)
    n = np.concatenate([r["N"] for r in rows])
    damage = np.concatenate([r["tip_D"] for r in rows])
    return n[np.flatnonzero(damage[:, 0] == 1.0)[0]]


def test_observed_orders_of_convergence(plate_factory):
    """N at tip 0's first break against the step cap, on interacting tips. Observed: "paper"
    first order (0.7 - 1), "consistent" first order too but with an error some thousands of
    times smaller (the part inside one contact is exact; the coupling of the tips through p
    remains). Below a cap of 0.025 the consistent error (1e-5 and less) is no longer smooth in
    the cap: whether the landing comes at D = 1 or where the crack crosses the contact
    (a_c = l_c) changes from one cap to the next."""
    sp = _asymmetric_plate(plate_factory)
    reference = _cycles_to_first_break(sp, "consistent", 0.002, 1e-12)
    caps = {"paper": np.array([0.1, 0.05, 0.025, 0.0125]),
            "consistent": np.array([0.2, 0.1, 0.05, 0.025])}
    err = {s: np.array([abs(_cycles_to_first_break(sp, s, c, r) / reference - 1)
                        for c in caps[s]]) for s, r in (("paper", 1e-3), ("consistent", 1e-12))}
    order = {s: np.polyfit(np.log(caps[s]), np.log(e), 1)[0] for s, e in err.items()}
    assert 0.6 < order["paper"] < 1.3, order
    assert 0.8 < order["consistent"] < 2.5, order
    # at the caps both take (0.1, 0.05, 0.025)
    assert np.all(err["consistent"][1:] < err["paper"][:3] / 300), err


class _ParallelSprings:
    """Two tip contacts as parallel springs k (1 - D_i) under one fixed load f: the load a
    damaged spring sheds goes to the other, whose force then rises."""

    def __init__(self, k=1.0, f=1.0):
        self.k, self.f, self.d = k, f, None

    def set_damage(self, contacts, damage):
        self.d = np.array(damage, float)

    def measure(self, damage):
        u = self.f / (self.k * np.sum(1.0 - damage))
        return self.k * (1.0 - damage) * u, np.full(2, u), np.full(2, self.k)


def test_own_secant_of_a_tip_the_other_unloads_onto():
    """Tip 1 damaged fast unloads onto tip 0, whose force rises over the step: its joint secant
    p is below -1 (outside Eq. 13-14). Its own increment at tip 1's new damage follows
    F_0 + K_e delta = f with the rest a spring K_e = k (1 - D_1): p = k / K_e = 1 / (1 - D_1)
    (Eq. 11), the value ``own_secants`` must give; the solver is left at the new damage."""
    from types import SimpleNamespace

    from demfat.schemes import own_secants, secants

    springs = _ParallelSprings()
    d_old, d_new = np.array([0.2, 0.3]), np.array([0.25, 0.9])
    force, delta, _ = springs.measure(d_old)
    tips = SimpleNamespace(D=d_old, force=force, delta=delta, tips=np.array([0, 1]),
                           sp=SimpleNamespace(thickness=1.0),
                           measure=lambda solver, damage: springs.measure(damage))
    after = springs.measure(d_new)
    da_c = np.array([1e-4, 1e-3])
    p, g = secants((force, delta), after, da_c, 1.0)
    assert p[0] < -1.0 < p[1]
    p_joint_1, g_joint_1 = p[1], g[1]
    own_secants(tips, springs, d_new, after, da_c, p, g)
    assert p[0] == pytest.approx(1.0 / (1.0 - d_new[1]), rel=4e-14)  # measured 1.4e-14
    assert (p[1], g[1]) == (p_joint_1, g_joint_1)
    np.testing.assert_array_equal(springs.d, d_new)
