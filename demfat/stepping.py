"""The kernels every fatigue step shares, and the paper scheme's steps compiled (Sec. 3.2 a-g).

A step of either scheme ends the same way, whichever path computed it: ``mark_ends`` lands
the tips within round-off of D = 1, ``advance`` is Sec. 3.2 (f)-(g) on the tips' state array
(``demfat.tips``), ``write_row`` the history row and ``limit`` the stop test. The step-by-step
loop (``demfat.fatigue``) calls these kernels between its solver queries; ``paper_steps``
calls them, and ``damage.paper_step`` (Eq. 8, 14, 16), in a compiled loop, as
``consistent_steps.consistent_steps`` does for the consistent scheme.

Between two tip moves only the tip contacts change, so the implicit solver's equilibrium of
the tips is the small capacitance system of its active update (``Solver.tip_system``): a
paper step is then ``paper_step``, a 2k x 2k solve for the tips' (delta_n, delta_s) and
Eq. 1-7 for their (F, delta). ``paper_steps`` runs these steps in one call until a tip's
contact breaks, a stop limit is reached or the row buffer is full; its cost per step does not
depend on the lattice size.
"""

import numpy as np

from demfat._jit import INLINE, JIT, njit
from demfat.contact import tip_state
from demfat.damage import paper_step
from demfat.linalg import active_update

#: Return codes of ``paper_steps`` and ``limit``.
CONTINUE, TIP_BREAKS, A_REL_MAX, N_MAX, MAX_STEPS, UNSTABLE, SINGULAR = range(7)


@njit(**INLINE)
def mark_ends(d_new, break_tol):
    """Tips whose damage comes within ``break_tol`` of 1 are broken: D = 1 exactly. Returns
    the mask and whether any."""
    ends = np.empty(len(d_new), np.bool_)
    any_end = False
    for t in range(len(d_new)):
        ends[t] = 1.0 - d_new[t] <= break_tol
        if ends[t]:
            d_new[t] = 1.0
            any_end = True
    return ends, any_end


@njit(**INLINE)
def measure_tips(ga, ya, order, damage, d_base, kn, ks):
    """(w, z, det, F, delta, k0) of the tips at ``damage``: their capacitance system solved
    (``active_update``; tip ``order[j]`` at position j of the system) and Eq. 1-7 on its
    (delta_n, delta_s), gathered per tip into contiguous arrays for ``tip_state``."""
    w, z, det = active_update(ga, ya, order, damage, d_base, kn, ks)
    k = len(order)
    dn_tip, ds_tip = np.empty(k), np.empty(k)
    for j in range(k):
        dn_tip[order[j]], ds_tip[order[j]] = z[2 * j], z[2 * j + 1]
    force, delta, k0 = tip_state(dn_tip, ds_tip, kn, ks, damage)
    return w, z, det, force, delta, k0


@njit(**INLINE)
def advance(state, counters, length, d_new, da_c, p, g, dn, force, delta, k0, ends):
    """Sec. 3.2 (f)-(g) in place: the new (delta, F, k0) of the solve after the step becomes
    the current state, a_c += da_c (a_c = l_c on a broken contact), D = d_new, and the step's
    p and G are kept; N += dN and the step counters grow."""
    for t in range(state.shape[1]):
        state[0, t], state[1, t] = state[2, t], state[3, t]
        state[2, t], state[3, t], state[4, t] = delta[t], force[t], k0[t]
        state[5, t] = da_c[t]
        state[6, t] += da_c[t]
        if ends[t]:
            state[6, t] = length[t]
        state[7, t] = d_new[t]
        state[8, t] = 0.0
        state[9, t], state[10, t] = p[t], g[t]
        counters[2 + t] += 1
    counters[0] += dn
    counters[1] += 1


@njit(**JIT)
def write_row(state, counters, base, tips, dn, dbar, dbar0, ref_length, rows, tip_rows,
              tip_contact, i):
    """History row i: ``rows`` N, dN, a (mean of the tips' a = base + a_c), a_rel,
    delta_bar, delta_ratio; ``tip_rows`` a, D, a_c, p, G per tip; ``tip_contact``. Returns
    a_rel."""
    k = len(tips)
    a_sum = 0.0
    for t in range(k):
        a_t = base[t] + state[6, t]
        a_sum += a_t
        tip_rows[0][i, t] = a_t
        tip_rows[1][i, t] = state[7, t]
        tip_rows[2][i, t] = state[6, t]
        tip_rows[3][i, t] = state[9, t]
        tip_rows[4][i, t] = state[10, t]
        tip_contact[i, t] = tips[t]
    a = a_sum / k
    a_rel = a / ref_length
    rows[0][i], rows[1][i], rows[2][i], rows[3][i] = counters[0], dn, a, a_rel
    rows[4][i], rows[5][i] = dbar, dbar0 / dbar
    return a_rel


@njit(**INLINE)
def limit(counters, a_rel, a_rel_max, n_max, max_steps):
    """The stop limit reached after a step (a/ref, N, step count), or CONTINUE."""
    if a_rel >= a_rel_max:
        return A_REL_MAX
    if counters[0] >= n_max:
        return N_MAX
    if counters[1] >= max_steps:
        return MAX_STEPS
    return CONTINUE


@njit(**JIT)
def paper_steps(state, counters, tips, length, base, ga, ya, gza, gxb, d_base, kn, ks, params,
                rows, tip_rows, tip_contact, row0, row_end, det_min, break_tol):
    """Paper-scheme steps until an event; returns (code, rows written).

    ``state`` (11, k) and ``counters`` [N, steps, steps_here...] as in ``demfat.tips``,
    updated in place; ``length`` l_c and ``base`` a0 + broken l_c per tip. ``params`` [w, E,
    C, M, K_ref, dD_max, N_max, rtol, ref_length, delta_bar_intact, a_rel_max, max_steps].
    ``rows``, ``tip_rows``, ``tip_contact`` as in ``write_row``; rows row0 ... row_end - 1 may
    be written.
    """
    (w, modulus, c, m, k_ref, dd_max, n_max, rtol, ref_length, dbar0, a_rel_max,
     max_steps) = (params[0], params[1], params[2], params[3], params[4], params[5],
                   params[6], params[7], params[8], params[9], params[10], params[11])
    k = len(tips)
    ids = np.empty(k, np.int64)
    stale = np.empty(k, np.bool_)
    for t in range(k):
        ids[t] = t
    i = row0
    while i < row_end:
        for t in range(k):  # element by element: no array expressions or slice assignment
            stale[t] = state[8, t] != 0.0
        dn, p, g, d_new, da_c = paper_step(state[0], state[1], state[2], state[3], state[4],
                                           state[5], state[6], state[7], stale, state[9],
                                           state[10], w, length, modulus, c, m, k_ref, dd_max,
                                           n_max - counters[0], rtol)
        if not dn >= 0.0:
            for t in range(k):
                state[9, t], state[10, t] = p[t], g[t]
            return UNSTABLE, i - row0
        ends, any_end = mark_ends(d_new, break_tol)
        wz, z, det, force, delta, k0 = measure_tips(ga, ya, ids, d_new, d_base, kn, ks)
        if not det > det_min:
            return SINGULAR, i - row0
        advance(state, counters, length, d_new, da_c, p, g, dn, force, delta, k0, ends)
        dbar = gxb
        for j in range(len(gza)):
            dbar += gza[j] * (wz[j] * z[j])
        a_rel = write_row(state, counters, base, tips, dn, dbar, dbar0, ref_length, rows,
                          tip_rows, tip_contact, i)
        i += 1
        event = limit(counters, a_rel, a_rel_max, n_max, max_steps)
        if event != CONTINUE:
            return event, i - row0
        if any_end:
            return TIP_BREAKS, i - row0
    return CONTINUE, i - row0
