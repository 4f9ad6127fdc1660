"""The consistent scheme's steps compiled (``schemes.Consistent.step``, Sec. 3.2 with the
shifted Eq. 13), for the fatigue loop between tip moves.

``consistent_steps`` does what ``Consistent.step`` and the loop's step-by-step path do, with
the same kernels in the same order (``damage.consistent_increment``, ``linalg.active_update``
on the tips' capacitance system, ``contact.tip_state``, then ``stepping.advance`` and
``write_row``), so the history is the same bit for bit. It hands back to the step-by-step
path, before changing anything, every step that the solver must see: a trial that lands a
tip on D = 1 (its free-body search), a tip within round-off of D = 1 at the end (the tip
move), a joint secant p or G not finite or p <= -1 (where the step-by-step path either takes
a tip's own secant, ``schemes.own_secants``, solving with its own damage, or raises the final
fracture), a dN the scheme rejects and a singular update.
"""

import numpy as np

from demfat._jit import INLINE, JIT, njit
from demfat.damage import consistent_increment, force_release, released_energy
from demfat.stepping import A_REL_MAX, CONTINUE, advance, limit, measure_tips, write_row

#: Return code: the next step is left to the step-by-step path (module docstring).
STEP_BY_STEP = 100
#: Trials of one step at most, as ``Consistent.step``.
ATTEMPTS = 12


@njit(**INLINE)
def _secants(state, force, delta, k0, da_c, w, d_new, p_use, g_use, min_dd, p_new, g_new):
    """``schemes.secants`` (Sec. 3.2 a-c) from the state before the step (``state`` rows 2,
    3) to (F, delta, k0) after it, into ``p_new``, ``g_new`` (J/m^2); a tip whose damage grew
    by less than ``min_dd`` keeps the values it used (``Consistent.step``)."""
    for t in range(len(p_new)):
        f0, d0 = state[3, t], state[2, t]
        p_new[t] = force_release(k0[t], d0, f0, delta[t], force[t])
        g_new[t] = released_energy(d0, f0, delta[t], force[t]) / (w * da_c[t])
        if d_new[t] - state[7, t] < min_dd:
            p_new[t], g_new[t] = p_use[t], g_use[t]


@njit(**INLINE)
def _change(p_new, g_new, p_use, g_use):
    """``Consistent.step``'s err, the largest relative change of G and of p over the tips;
    NaN where one of them is not finite or a p <= -1 (the step is then the step-by-step
    path's: an own secant or the final fracture)."""
    err = -np.inf
    for t in range(len(p_new)):
        e_g = np.abs(g_new[t] - g_use[t]) / g_use[t]
        if not np.isfinite(e_g):
            return np.nan
        err = max(err, e_g)
    for t in range(len(p_new)):
        e_p = np.abs(p_new[t] - p_use[t]) / (1.0 + np.abs(p_use[t]))
        if not np.isfinite(e_p) or p_new[t] <= -1.0:
            return np.nan
        err = max(err, e_p)
    return err


@njit(**JIT)
def consistent_steps(state, counters, tips, length, base, order, ga, ya, gza, gxb, d_base, kn,
                     ks, params, fresh, secant, dn_next, rows, tip_rows, tip_contact, row0,
                     row_end, det_min, break_tol):
    """Consistent-scheme steps until an event; returns (code, rows written).

    ``state``, ``counters``, ``length``, ``base`` and the rows as in ``stepping.paper_steps``;
    the tips' system (``Solver.tip_update``) in the active set's ``order``, ``d_base``,
    ``kn``, ``ks`` per tip; ``params`` [w, E, C, M, K_ref, dD_max, N_max, rtol,
    ref_length, delta_bar_intact, a_rel_max, max_steps, adaptive (1 or 0), the smallest
    damage increment measured on]; ``fresh`` (tips on their first step), ``secant`` (4, k):
    p_init, g_init, p_secant, g_secant; ``dn_next`` [the next step's dN bound]: updated in
    place as ``Consistent.step`` updates them. Code ``STEP_BY_STEP``: the next step is the
    step-by-step path's, nothing of it done here.
    """
    (w_th, modulus, c, m, k_ref, dd_max, n_max, rtol, ref_length, dbar0, a_rel_max,
     max_steps, adaptive, min_dd) = (params[0], params[1], params[2], params[3], params[4],
                                     params[5], params[6], params[7], params[8], params[9],
                                     params[10], params[11], params[12] != 0.0, params[13])
    k = len(tips)
    p_use, g_use = np.empty(k), np.empty(k)
    p_new, g_new = np.empty(k), np.empty(k)
    ends = np.zeros(k, np.bool_)
    i = row0
    while i < row_end:
        for t in range(k):
            p_use[t] = secant[0, t] if fresh[t] else secant[2, t]
            g_use[t] = secant[1, t] if fresh[t] else secant[3, t]
        dn_target = min(dn_next[0], n_max - counters[0])
        last_err = np.inf
        first_err = np.nan
        for attempt in range(ATTEMPTS):
            dn, d_new, da_c, lands = consistent_increment(
                state[6], state[7], p_use, g_use, length, modulus, c, m, k_ref, dd_max,
                dn_target)
            if not dn >= 0.0:
                return STEP_BY_STEP, i - row0
            for t in range(k):
                if lands[t] or d_new[t] >= 1.0:
                    return STEP_BY_STEP, i - row0
            wz, z, det, force, delta, k0 = measure_tips(ga, ya, order, d_new, d_base, kn, ks)
            if not det > det_min:
                return STEP_BY_STEP, i - row0
            _secants(state, force, delta, k0, da_c, w_th, d_new, p_use, g_use, min_dd, p_new,
                     g_new)
            err = _change(p_new, g_new, p_use, g_use)
            if not np.isfinite(err):
                return STEP_BY_STEP, i - row0
            if attempt == 0:
                first_err = err
            if err <= rtol:
                break
            diverging = err > last_err
            if diverging or (attempt % 4 == 3 and adaptive):
                dn_target = 0.5 * dn
            elif attempt % 4 == 3:
                break
            last_err = err
            for t in range(k):
                p_use[t], g_use[t] = p_new[t], g_new[t]
        for t in range(k):
            if 1.0 - d_new[t] <= break_tol:  # a tip move: the step-by-step path's
                return STEP_BY_STEP, i - row0
        # The step is taken: Consistent.step's bookkeeping, then the loop's.
        if adaptive and first_err > rtol:
            dn_next[0] = dn * max(0.2, 0.9 * rtol / first_err)
        else:
            dn_next[0] = np.inf
        for t in range(k):
            secant[2, t], secant[3, t] = p_new[t], g_new[t]
            fresh[t] = False
        advance(state, counters, length, d_new, da_c, p_use, g_use, dn, force, delta, k0,
                ends)
        dbar = gxb + np.dot(gza, wz * z)
        a_rel = write_row(state, counters, base, tips, dn, dbar, dbar0, ref_length, rows,
                          tip_rows, tip_contact, i)
        i += 1
        if a_rel >= a_rel_max:
            return A_REL_MAX, i - row0
        event = limit(counters, a_rel, a_rel_max, n_max, max_steps)
        if event != CONTINUE:
            return event, i - row0
    return CONTINUE, i - row0
