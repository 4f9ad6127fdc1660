"""Either scheme's steps run compiled between tip moves (``stepping.paper_steps``,
``consistent_steps.consistent_steps``), for the fatigue loop, when the solver offers its
tips' system (``Solver.tip_system``)."""

import numpy as np

from demfat import ahead, schemes, stepping
from demfat.consistent_steps import STEP_BY_STEP, consistent_steps
from demfat.errors import SingularStiffness
from demfat.linalg import DET_MIN

#: A tip whose damage comes within this of 1 after a step is broken (round-off of the landing).
BREAK_TOLERANCE = 1e-9


def step_columns(h):
    """The history's columns of one value per step, in ``stepping.write_row``'s order."""
    return tuple(h[k] for k in ("N", "dN", "a", "a_rel", "delta_bar", "delta_ratio"))


def tip_columns(h):
    """The history's columns of one value per tip, in ``stepping.write_row``'s order."""
    return tuple(h[k] for k in ("tip_a", "tip_D", "tip_a_c", "tip_p", "tip_G"))


def _row_limit(loop, history):
    """The row a compiled call stops before: back here every 2000 steps for progress and
    Ctrl-C, at the buffer's end, and at the step count a test stops after."""
    stop = min(history.size, history.n + 2000)
    if loop.stop_after is not None:
        stop = min(stop, history.n + max(loop.stop_after - loop.t.steps, 1))
    return stop


def compiled_steps(loop, history):
    """Paper-scheme steps of the fatigue loop ``loop`` (``fatigue._Loop``) in
    ``stepping.paper_steps`` until an event; None when the solver offers no tip system in
    this state."""
    t, s = loop.t, loop.s
    system = loop.solver.tip_system(t.tips)
    if system is None:
        return None
    ga, ya, gza, gxb, d_base = system
    params = np.array([loop.sp.thickness, s.modulus, s.paris_c, s.paris_m, s.k_ref,
                       s.dD_max, s.n_max, schemes.paper_rtol(s), loop.sp.ref_length,
                       loop.dbar0, s.a_rel_max, float(s.max_steps)])
    h = history.data
    kn, ks = loop.sp.kn[t.tips], loop.sp.ks[t.tips]
    ahead.wait()  # on a first run, these kernels compiled in a second process
    event = stepping.CONTINUE
    while event == stepping.CONTINUE and history.n < history.size:
        stop = _row_limit(loop, history)
        event, count = stepping.paper_steps(
            t.state, t.counters, t.tips, t.ell, t.base, ga, ya, gza, gxb, d_base, kn, ks,
            params, step_columns(h), tip_columns(h), h["tip_contact"], history.n, stop,
            DET_MIN, BREAK_TOLERANCE)
        history.n += count
        if event in (stepping.UNSTABLE, stepping.SINGULAR):  # the last step's damage
            loop.solver.set_damage(t.tips, t.D)
        if event == stepping.UNSTABLE:
            raise schemes.unstable(t, loop.solver, t.p, t.g)
        if event == stepping.SINGULAR:
            raise SingularStiffness("stiffness matrix became singular: part of the "
                                    "specimen is free to move (tip update)")
        loop.after_step()
        if loop.stop_requested:
            break  # to the loop's checkpoint, which stops
    loop.solver.set_damage(t.tips, t.D)
    loop.ends = t.D == 1.0  # only a contact broken in the last step has D = 1 here
    if loop.ends.any():
        t.close(loop.ends)
    return event


def compiled_consistent_steps(loop, history):
    """Consistent-scheme steps of the fatigue loop ``loop`` (``fatigue._Loop``) in
    ``consistent_steps`` until an event or a step it leaves to the step-by-step path; None
    when the solver offers no tip system in this state or that step comes first."""
    t, s = loop.t, loop.s
    system = loop.solver.tip_system(t.tips, as_active=True)
    if system is None:
        return None
    params = np.array([loop.sp.thickness, s.modulus, s.paris_c, s.paris_m, s.k_ref,
                       s.dD_max, s.n_max, s.rtol, loop.sp.ref_length, loop.dbar0,
                       s.a_rel_max, float(s.max_steps), float(s.step_control == "adaptive"),
                       schemes.MIN_MEASURED_DD])
    h = history.data
    kn, ks = loop.sp.kn[t.tips], loop.sp.ks[t.tips]
    secant = np.array([t.p_init, t.g_init, t.p_secant, t.g_secant])
    dn_next = np.array([loop.consistent.dn_next])
    ahead.wait()  # on a first run, these kernels compiled in a second process
    event, written = stepping.CONTINUE, 0
    while event == stepping.CONTINUE and history.n < history.size:
        stop = _row_limit(loop, history)
        event, count = consistent_steps(
            t.state, t.counters, t.tips, t.ell, t.base, *system, kn, ks, params, t.fresh,
            secant, dn_next, step_columns(h), tip_columns(h), h["tip_contact"], history.n,
            stop, DET_MIN, BREAK_TOLERANCE)
        history.n += count
        written += count
        if count:
            loop.after_step()
        if loop.stop_requested:
            break  # to the loop's checkpoint, which stops
    t.p_secant, t.g_secant = secant[2].copy(), secant[3].copy()
    loop.consistent.dn_next = float(dn_next[0])
    if written:
        loop.solver.set_damage(t.tips, t.D)
    if event == STEP_BY_STEP:
        return None if not written else stepping.CONTINUE
    return event
