"""The compiled steps of either scheme (demfat.stepping, demfat.consistent_steps) against the
step-by-step loop."""

import numpy as np
import pytest

from conftest import StepByStep, asymmetric_plate
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.solvers.implicit import ImplicitSolver


def _history(sp, solver, **over):
    rows = []
    settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, **dict(
        dict(dD_max=0.01, scheme="paper", step_control="fixed", a_rel_max=0.7), **over))
    out = run_fatigue(sp, solver, settings, sp.delta_bar_intact, on_records=rows.append,
                      chunk=200)
    return out, {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}


@pytest.mark.parametrize("layout", ["symmetric", "asymmetric"])
@pytest.mark.parametrize("control", ["fixed", "adaptive"])
def test_compiled_steps_equal_step_by_step(plate_factory, layout, control):
    """Same history to round-off, the same stop, crack paths and steps per contact; the
    asymmetric plate has tips breaking at different steps (stale tips, one-tip commits), and
    a buffer of 200 rows makes the compiled loop flush mid-contact."""
    sp = plate_factory(4e-3)
    if layout == "asymmetric":
        sp = asymmetric_plate(sp)
    fast, hf = _history(sp, ImplicitSolver.for_specimen(sp), step_control=control)
    slow, hs = _history(sp, StepByStep(ImplicitSolver.for_specimen(sp)), step_control=control)
    assert fast.status == slow.status == "complete"  # a/b limit or final fracture
    assert fast.stop_reason == slow.stop_reason
    assert fast.steps == slow.steps > 400
    assert fast.crack_paths == slow.crack_paths
    assert fast.contact_steps == slow.contact_steps
    for k in hs:
        if k in ("tip_contact", "sweeps"):
            assert np.array_equal(hf[k], hs[k]), k
        else:
            # The two paths reach the tips' displacements by different routes (capacitance
            # solve / restricted back-substitution), both within 1e-12 of a direct solve; near
            # final fracture (p -> -1) that round-off shows up as a few 1e-9 in dN.
            np.testing.assert_allclose(hf[k], hs[k], rtol=2e-8, atol=0, err_msg=k)


def _consistent_run(sp, solver, control):
    """Every history column, the stop and the paths of a consistent-scheme run."""
    from demfat.simulation import intact_delta_bar

    rows = []
    settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, dD_max=0.02, scheme="consistent",
                               step_control=control, a_rel_max=0.6)
    out = run_fatigue(sp, solver, settings, intact_delta_bar(solver, sp),
                      on_records=rows.append, chunk=150)
    return out, {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}


def _inclined_random_plate():
    """A 20 x 20 mm random plate (d = 1 mm) with a centre crack of half-length 3 mm at 45
    degrees: two tips in mixed mode, turning, that break at different steps."""
    import math

    from demfat.calibration import calibrate
    from demfat.crackspec import CrackSpec, apply_cracks
    from demfat.random_packing import random_packing
    from demfat.specimen import outline, plate

    pk, _ = random_packing(0.020, 0.020, 1e-3, 1.5, 3, 0.15)
    cal = calibrate(pk, "random", 1.0, 10e9, 0.2, None, None)
    x0, y0, x1, y1 = outline(pk)
    sp = plate(pk, x1 - x0, y1 - y0, 1.0, 0.004, 1e6, cal.kn, cal.ks)
    h, c = 0.003 / math.sqrt(2), 0.010
    return apply_cracks(sp, [CrackSpec((c - h, c - h), (c + h, c + h), 2)])


@pytest.mark.parametrize("layout,control", [("asymmetric", "adaptive"),
                                            ("asymmetric", "fixed"),
                                            ("inclined", "adaptive")])
def test_compiled_consistent_steps_equal_step_by_step(plate_factory, layout, control):
    """The consistent scheme's compiled steps (``consistent_steps``) and its step-by-step
    path give the same history bit for bit: the same kernels in the same order on the same
    capacitance system; the steps the compiled loop hands back (a trial landing on D = 1, a
    tip move, the first step after a move) run step by step in both. On a square plate
    whose tips break at different steps, and on a random plate with an inclined crack (two
    tips in mixed mode that turn)."""
    if layout == "inclined":
        sp = _inclined_random_plate()
    else:
        sp = asymmetric_plate(plate_factory(4e-3))
    fast, hf = _consistent_run(sp, ImplicitSolver.for_specimen(sp), control)
    slow, hs = _consistent_run(sp, StepByStep(ImplicitSolver.for_specimen(sp)), control)
    assert fast.stop_reason == slow.stop_reason
    assert fast.steps == slow.steps > 200
    assert fast.crack_paths == slow.crack_paths and min(map(len, fast.crack_paths)) >= 2
    for k in hs:
        assert hf[k].tobytes() == hs[k].tobytes(), k


def test_compiled_consistent_steps_leave_a_tip_with_an_inadmissible_secant_to_the_loop():
    """A tip whose joint secant p is inadmissible takes its own secant, which needs the
    solver (``schemes.own_secants``), or ends the run: the compiled steps hand that step back
    untouched (code STEP_BY_STEP, no row, no state changed); the same tips with an
    admissible secant step."""
    from demfat.consistent_steps import STEP_BY_STEP, consistent_steps
    from demfat.contact import tip_state
    from demfat.schemes import MIN_MEASURED_DD
    from demfat.tips import N_STATE

    k, kn = 2, np.full(2, 1e10)
    ya = np.array([2e-8, 1e-9, 2e-8, 1e-9])  # G_a = 0: the tips' (delta_n, delta_s) are y_a
    force0, delta, k0 = tip_state(ya[0::2].copy(), ya[1::2].copy(), kn, kn, np.zeros(k))
    s = FatigueSettings(10e9, 1e-12, 1.25, 1.0, scheme="consistent")
    params = np.array([1.0, s.modulus, s.paris_c, s.paris_m, s.k_ref, s.dD_max, 1e9, s.rtol,
                       0.05, 1.0, 0.9, 1e6, 1.0, MIN_MEASURED_DD])

    def run(prev_delta):
        state = np.zeros((N_STATE, k))
        state[2], state[3], state[4] = prev_delta, 0.9 * force0, k0  # D = 0.1
        state[6], state[7] = 1e-4, 0.1
        secant = np.array([[0.0, 0.0], [5.0, 5.0], [np.nan] * 2, [np.nan] * 2])
        fresh, dn_next, counters = np.ones(k, np.bool_), np.array([np.inf]), np.zeros(2 + k)
        rows = tuple(np.zeros(8) for _ in range(6))
        tip_rows = tuple(np.zeros((8, k)) for _ in range(5))
        before = [a.copy() for a in (state, secant, fresh, dn_next, counters)]
        code, count = consistent_steps(
            state, counters, np.arange(k), np.full(k, 1e-3), np.zeros(k), np.arange(k),
            np.zeros((2 * k, 2 * k)), ya, np.zeros(2 * k), 1.0, np.zeros(k), kn, kn, params,
            fresh, secant, dn_next, rows, tip_rows, np.zeros((8, k), np.int64), 0, 3,
            1e-12, 1e-9)
        after = (state, secant, fresh, dn_next, counters)
        unchanged = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(before, after))
        return code, count, unchanged

    assert run(delta) == (0, 3, False)  # admissible: three steps, CONTINUE
    # delta before the step far above delta after it: p = -k0 (d1 - d0) / (F1 - F0) < -1
    assert run(delta + 1e-6) == (STEP_BY_STEP, 0, True)
