"""The two integrations of Sec. 3.2 (``[fatigue] scheme``): one step of each, on the tips'
state (``demfat.tips``).

"paper" is (a)-(g) as written: dD = da_c (1 + p) / (l_c (1 + p a_c/l_c)^2) (Eq. 14). D(a_c)
is concave, so the first-order increment over-predicts dD for the Paris da_c; U_c, and with
it the next G = U_c / (w da_c), are then too large and the crack runs fast, by an error of
first order in the step.

"consistent" removes that error. When only tip contacts change, the rest of the lattice acts
on a tip contact as one linear spring, so p is constant inside the contact (tested), and the
exact solution of Eq. 14 through the current state (a_c,i, D_i) is Eq. 13 shifted,

    D = D_i + D13(a_c) - D13(a_c,i),    D13(a_c) = 1 - (1 - a_c/l_c) / (1 + p a_c/l_c).

Along it the contact's point moves on the line of slope -k0/p of Eq. 11 and releases
U_c = (k0/2) dD delta_a delta_b between two states (Eq. 6 and the triangle of Sec. 3.2 b);
divided by w da_c from the exact relation this is G = k0 delta_0^2 (1 + p) / (2 w l_c) for
every step, the contact's compliance G (Eq. 9-12). Each step therefore (i) advances a_c by
C (sqrt(G E)/K_ref)^M dN (Eq. 16) with the current p and G, (ii) sets D from the shifted
Eq. 13, (iii) solves, and (iv) takes the step's own secant p and G from the two points
(Sec. 3.2 a-c); if they differ from the values used by more than ``rtol`` the step is
repeated with them (a predictor-corrector, which accounts for p and G drifting when several
tips interact). With adaptive control the next dN grows or shrinks with the predictor's error.
"""

import numpy as np

from demfat.damage import consistent_increment, paper_step

#: Unbalanced-force ratio of the explicit solver fine enough for the Sec. 3.2 differences of
#: equilibria (the paper scheme's plate_d4 then matches the implicit run to 0.1 %).
EXPLICIT_TOLERANCE = 1e-8
#: Consistent scheme: a step with a smaller damage increment keeps the tip's p and G.
MIN_MEASURED_DD = 1e-3


class FinalFracture(Exception):
    """A tip's contact no longer sheds force as it is damaged: the ligament fails. ``tip``:
    the index of that tip, None when no single tip is inadmissible."""

    def __init__(self, reason, tip=None):
        super().__init__(reason)
        self.tip = tip


def unstable_tip(p, g):
    """The first tip whose p or G is inadmissible (p <= -1, G <= 0 or not finite), or None."""
    bad = np.flatnonzero(~(np.isfinite(p) & np.isfinite(g) & (g > 0) & (p > -1)))
    return int(bad[0]) if len(bad) else None


def unstable(tips, solver, p, g):
    """The FinalFracture of a step with the tips' ``p`` and ``g``."""
    k = unstable_tip(p, g)
    return FinalFracture(_unstable_reason(tips, solver, p, g, k), k)


def _unstable_reason(tips, solver, p, g, k):
    """Why Sec. 3.2 stops applying: tip k's p or G is inadmissible, or (k None) no tip's."""
    if k is not None:
        reason = (f"final fracture: the force of tip {k}'s contact ({tips.tips[k]}) no "
                  f"longer drops as its damage grows (p = {p[k]:.4g}, G = {g[k]:.4g} "
                  "J/m^2); the remaining ligament cannot shed load and Sec. 3.2 does not "
                  "apply beyond here")
    else:  # p and G admissible, yet Eq. 13-14 admit no further damage increment
        reason = ("final fracture: with the measured p = "
                  + ", ".join(f"{v:.4g}" for v in p) + " and G = "
                  + ", ".join(f"{v:.4g}" for v in g) + " J/m^2 of the tips, Eq. 13-14 "
                  "admit no positive damage increment; Sec. 3.2 does not apply beyond here")
    tol = solver.tolerance
    if tol is not None and tol > EXPLICIT_TOLERANCE:
        # p and G come from differences of successive equilibria (Sec. 3.2 b, c): an
        # equilibrium converged to tol can fake this at an early step.
        reason += (f" (or the explicit solver's [solver] tolerance = {tol:g} is too loose "
                   f"for Sec. 3.2's differences of equilibria: try {EXPLICIT_TOLERANCE:g})")
    return reason


def paper_rtol(settings):
    return settings.rtol if settings.step_control == "adaptive" else 0.0


def paper(tips, solver, s, blocks=None):
    """Sec. 3.2 (a)-(f) as written: explicit rates, Eq. 14 increment. Returns dN, p, G, the
    new damage, da_c and None (the solve after the step is the caller's). Under a loading
    spectrum (``blocks``, demfat.blocks.Blocks) only the block's growing tips step, with C
    times the block's rate factor, to the block's end at the latest."""
    k, c, cap = slice(None), s.paris_c, s.n_max - tips.n_cycles
    if blocks is not None:
        k, c, cap = blocks.growing, blocks.paris_c, blocks.dn_cap(tips.n_cycles)
    out = paper_step(tips.prev_delta[k], tips.prev_force[k], tips.delta[k], tips.force[k],
                     tips.k0[k], tips.da_c[k], tips.a_c[k], tips.D[k], (tips.stale != 0.0)[k],
                     tips.p[k], tips.g[k], tips.sp.thickness, tips.ell[k], s.modulus, c,
                     s.paris_m, s.k_ref, s.dD_max, cap, paper_rtol(s))
    if blocks is not None:
        p, g, d_new, da_c, _ = blocks.spread(tips, out[3], out[4], p=out[1], g=out[2])
        out = (out[0], p, g, d_new, da_c)
    if not out[0] >= 0:
        raise unstable(tips, solver, out[1], out[2])
    return out + (None,)


def _increment(tips, p, g, dn_target, s, blocks):
    """``consistent_increment`` of the tips that grow (all without a spectrum); the others
    keep their damage."""
    if blocks is None:
        return consistent_increment(tips.a_c, tips.D, p, g, tips.ell, s.modulus, s.paris_c,
                                    s.paris_m, s.k_ref, s.dD_max, dn_target)
    k = blocks.growing
    dn, d_new, da_c, lands = consistent_increment(
        tips.a_c[k], tips.D[k], p[k], g[k], tips.ell[k], s.modulus, blocks.paris_c, s.paris_m,
        s.k_ref, s.dD_max, dn_target)
    return (dn,) + blocks.spread(tips, d_new, da_c, lands)[2:]


def secants(before, after, da_c, thickness):
    """Sec. 3.2 (a)-(c): each tip's secant p = -k0 (delta - delta_i) / (F - F_i) and
    G = |delta_i F - delta F_i| / (2 w da_c) (J/m^2) between the states ``before``
    (F_i, delta_i) and ``after`` (F, delta, k0); NaN or inf for a tip that did not grow."""
    (f0, d0), (f1, d1, k0) = before[:2], after
    with np.errstate(divide="ignore", invalid="ignore"):
        p = -k0 * (d1 - d0) / (f1 - f0)
        g = 0.5 * np.abs(d0 * f1 - d1 * f0) / (thickness * da_c)
    return p, g


def own_secants(tips, solver, d_new, after, da_c, p, g):
    """Replace, in place, the joint secant p and G of a tip whose joint p is inadmissible
    (p <= -1 or not finite) by those of its own increment, taken at the other tips' new
    damage: from the state with its damage before the step to ``after`` (the solved state
    at ``d_new``). The solver is left at ``d_new``.

    Several tips share each step, so a tip's joint secant also holds what the others' damage
    did to its contact: where a faster tip unloads the ligament onto a slow one, the slow
    tip's force rises along the step and the joint p falls below -1, outside Eq. 13-14.
    That is the loading changing, not the contact failing: the contact's own path (Eq. 11,
    the rest of the lattice one linear spring) is that of its own increment. A tip that
    lands on D = 1 keeps its joint values (it leaves the contact)."""
    bad = np.flatnonzero(~(np.isfinite(p) & (p > -1.0)) & (d_new > tips.D) & (d_new < 1.0))
    if len(bad) == 0 or len(tips.tips) < 2:
        return
    for k in bad:
        own = d_new.copy()
        own[k] = tips.D[k]
        solver.set_damage(tips.tips, own)
        p_own, g_own = secants(tips.measure(solver, own), after, da_c, tips.sp.thickness)
        p[k], g[k] = p_own[k], g_own[k]
    solver.set_damage(tips.tips, d_new)


class Consistent:
    """The consistent scheme's predictor-corrector step, and its adaptive step size."""

    def __init__(self, settings):
        self.s = settings
        self.dn_next = np.inf

    def reset(self):
        """A new contact: the next step is sized by dD_max and the landing alone."""
        self.dn_next = np.inf

    def step(self, tips, solver, blocks=None):
        """One step (under a loading spectrum's ``blocks``, of its growing tips); returns dN,
        p and G used, the new damage, da_c and the solved (F, delta, k0) at that damage."""
        s = self.s
        p_use = np.where(tips.fresh, tips.p_init, tips.p_secant)
        g_use = np.where(tips.fresh, tips.g_init, tips.g_secant)
        cap = s.n_max - tips.n_cycles if blocks is None else blocks.dn_cap(tips.n_cycles)
        dn_target = min(self.dn_next, cap)
        last_err = np.inf
        for attempt in range(12):
            dn, d_new, da_c, lands = _increment(tips, p_use, g_use, dn_target, s, blocks)
            if not dn >= 0:
                raise unstable(tips, solver, p_use, g_use)
            d_new[lands] = 1.0
            solver.set_damage(tips.tips, d_new)
            force, delta, k0 = tips.measure(solver, d_new)
            p_new, g_new = secants((tips.force, tips.delta), (force, delta, k0), da_c,
                                   tips.sp.thickness)
            # A step too small to measure on (a tip finishing its contact) keeps the values
            # it used: its secant p and G would be the solver's round-off or residual.
            small = d_new - tips.D < MIN_MEASURED_DD
            p_new[small], g_new[small] = p_use[small], g_use[small]
            own_secants(tips, solver, d_new, (force, delta, k0), da_c, p_new, g_new)
            err = max(np.max(np.abs(g_new - g_use) / g_use),
                      np.max(np.abs(p_new - p_use) / (1.0 + np.abs(p_use))))
            if not np.isfinite(err) or np.any(p_new <= -1.0):
                raise unstable(tips, solver, p_new, g_new)
            if attempt == 0:
                first_err = err
            if err <= s.rtol:
                break
            diverging = err > last_err
            if diverging or (attempt % 4 == 3 and s.step_control == "adaptive"):
                dn_target = 0.5 * dn  # the secant values do not settle: a smaller step
            elif attempt % 4 == 3:
                break  # fixed steps: accept the converged-as-far-as-it-goes corrector
            last_err = err
            p_use, g_use = p_new, g_new  # corrector: the step's own secant p and G
        # Shrink the next step only when the predictor missed; otherwise dD_max and the
        # landing size it (a short landing step must not shrink the next contact's steps).
        if s.step_control == "adaptive" and first_err > s.rtol:
            self.dn_next = dn * max(0.2, 0.9 * s.rtol / first_err)
        else:
            self.dn_next = np.inf
        tips.p_secant, tips.g_secant = p_new, g_new
        tips.fresh[:] = False
        return dn, p_use, g_use, d_new, da_c, (force, delta, k0)
