"""The paper scheme's steps between tip moves, compiled (Sec. 3.2 a-g).

Between two tip moves only the tip contacts change, so the implicit solver's equilibrium of the
tips is the small capacitance system of its active update (``ImplicitSolver.tip_system``): a
step is ``paper_step`` (Eq. 8, 14, 16), a 2k x 2k solve for the tips' (delta_n, delta_s) and
Eq. 1-7 for their (F, delta). ``paper_steps`` runs these steps in one call, writing the history
rows, until a tip's contact breaks, a stop limit is reached or the row buffer is full. It is
the same arithmetic as the step-by-step loop in ``fatigue.py`` (a test holds them equal); its
cost per step does not depend on the lattice size.
"""

import numpy as np

from demfat._jit import JIT, njit
from demfat.contact import tip_state
from demfat.damage import paper_step
from demfat.linalg import active_update

#: Return codes of ``paper_steps``.
CONTINUE, TIP_BREAKS, A_REL_MAX, N_MAX, MAX_STEPS, UNSTABLE, SINGULAR = range(7)


@njit(**JIT)
def paper_steps(state, counters, tips, ga, ya, gza, gxb, d_base, kn, ks, a0, broken, params,
                rows, tip_rows, tip_contact, row0, n_rows, det_min, break_tol):
    """Paper-scheme steps until an event; returns (code, rows written).

    ``state`` (11, k), updated in place: delta_prev, force_prev, delta, force, k0, da_c, a_c,
    D, stale (0/1), p, G of the k tips. ``counters`` [N, steps, steps_here of each tip...].
    ``a0`` and ``broken`` per tip. ``params`` [w, d, E, C, M, K_ref, dD_max, N_max, rtol,
    ref_length, delta_bar_intact, a_rel_max, max_steps]. ``rows`` the history columns N, dN, a, a_rel, delta_bar, delta_ratio (size,);
    ``tip_rows`` tip_a, tip_D, tip_a_c, tip_p, tip_G (size, k); ``tip_contact`` (size, k).
    Rows row0 ... n_rows - 1 may be written.
    """
    (w, d, modulus, c, m, k_ref, dd_max, n_max, rtol, ref_length, dbar0, a_rel_max,
     max_steps) = (params[0], params[1], params[2], params[3], params[4], params[5],
                   params[6], params[7], params[8], params[9], params[10], params[11],
                   params[12])
    k = len(tips)
    # Element loops here, no slice assignments: those compile numba's shape-error
    # messages, a third of this kernel's first-run compile time.
    ids = np.empty(k, np.int64)
    dn_tips, ds_tips = np.empty(k), np.empty(k)
    for t in range(k):
        ids[t] = t
    i = row0
    while i < n_rows:
        stale = state[8] != 0.0
        dn, p, g, d_new, da_c = paper_step(state[0], state[1], state[2], state[3], state[4],
                                           state[5], state[6], state[7], stale, state[9],
                                           state[10], w, d, modulus, c, m, k_ref, dd_max,
                                           n_max - counters[0], rtol)
        if not dn >= 0.0:
            for t in range(k):
                state[9, t], state[10, t] = p[t], g[t]
            return UNSTABLE, i - row0
        ends = 1.0 - d_new <= break_tol
        any_end = False
        for t in range(k):
            if ends[t]:
                d_new[t] = 1.0
                any_end = True
        wz, z, det = active_update(ga, ya, ids, d_new, d_base, kn, ks)
        if not det > det_min:
            return SINGULAR, i - row0
        for t in range(k):  # contiguous copies: tip_state then has the Python callers' types
            dn_tips[t], ds_tips[t] = z[2 * t], z[2 * t + 1]
        force, delta, k0 = tip_state(dn_tips, ds_tips, kn, ks, d_new)
        for t in range(k):
            state[0, t], state[1, t] = state[2, t], state[3, t]
            state[2, t], state[3, t], state[4, t] = delta[t], force[t], k0[t]
            state[5, t] = da_c[t]
            state[6, t] += da_c[t]
            state[7, t] = d_new[t]
            state[8, t] = 0.0
            state[9, t], state[10, t] = p[t], g[t]
        counters[0] += dn
        counters[1] += 1
        for t in range(k):
            counters[2 + t] += 1
            if ends[t]:
                state[6, t] = d
        # The history row (same quantities as _Loop.record).
        a_sum = 0.0
        for t in range(k):
            a_t = a0[t] + broken[t] * d + state[6, t]
            a_sum += a_t
            tip_rows[0][i, t] = a_t
            tip_rows[1][i, t] = state[7, t]
            tip_rows[2][i, t] = state[6, t]
            tip_rows[3][i, t] = p[t]
            tip_rows[4][i, t] = g[t]
            tip_contact[i, t] = tips[t]
        a = a_sum / k
        dbar = gxb
        for j in range(len(gza)):
            dbar += gza[j] * (wz[j] * z[j])
        a_rel = a / ref_length
        rows[0][i], rows[1][i], rows[2][i], rows[3][i] = counters[0], dn, a, a_rel
        rows[4][i], rows[5][i] = dbar, dbar0 / dbar
        i += 1
        if a_rel >= a_rel_max:
            return A_REL_MAX, i - row0
        if counters[0] >= n_max:
            return N_MAX, i - row0
        if counters[1] >= max_steps:
            return MAX_STEPS, i - row0
        if any_end:
            return TIP_BREAKS, i - row0
    return CONTINUE, i - row0
