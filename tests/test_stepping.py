"""The compiled paper-scheme steps (demfat.stepping) against the step-by-step loop."""

import dataclasses

import numpy as np
import pytest

from conftest import StepByStep, crack_line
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
        right = crack_line(sp, 1)
        damage0 = sp.damage0.copy()
        damage0[right[2]] = 0.0
        sp = dataclasses.replace(sp, damage0=damage0, tips=np.array([sp.tips[0], right[2]]),
                                 a0=np.array([0.012, 0.008]))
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
