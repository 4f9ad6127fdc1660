"""Damage and sub-particle crack extension, Eq. 12-14, and the Paris law, Eq. 16.

a_c is the crack extension inside the tip contact (0 <= a_c <= l_c, m), D its damage (0 intact,
1 broken), p the force-release variable of Eq. 11 (dimensionless). The paper's d, the length a
contact adds to the crack, is the contact's extension length l_c (its facet projected on the
crack direction, ``demfat.cracks``; l_c = d on the square lattice), given per tip. Kernels
work on arrays of tips so one call serves every crack tip of a specimen.
"""

import numpy as np

from demfat._jit import INLINE, JIT, njit


@njit(**JIT)
def crack_from_damage(damage, p):
    """Eq. 12: a_c / l_c = D / (1 + p (1 - D))."""
    return damage / (1.0 + p * (1.0 - damage))


@njit(**JIT)
def damage_from_crack(ratio, p):
    """Eq. 13: D = 1 - (1 - a_c/l_c) / (1 + p a_c/l_c), with ``ratio`` = a_c / l_c."""
    return 1.0 - (1.0 - ratio) / (1.0 + p * ratio)


@njit(**JIT)
def damage_per_crack(a_c, p, length):
    """Eq. 14: dD/da_c = (1 + p) / (l_c (1 + p a_c/l_c)^2), in 1/m."""
    x = 1.0 + p * a_c / length
    return (1.0 + p) / (length * x * x)


@njit(**JIT)
def paris_rate(g, modulus, c, m, k_ref):
    """Eq. 16 with a reference intensity: da/dN = C (sqrt(G E) / K_ref)^M, m/cycle.

    G in J/m^2, E in Pa, K_ref in Pa m^0.5 (K_ref = 1 Pa m^0.5 is the paper's form).
    """
    return c * (g * modulus / (k_ref * k_ref)) ** (0.5 * m)


@njit(**JIT)
def force_release(k0, delta_prev, force_prev, delta, force):
    """Sec. 3.2 (a): p = -k_0 (delta_i - delta_{i-1}) / (F_i - F_{i-1})."""
    return -k0 * (delta - delta_prev) / (force - force_prev)


@njit(**JIT)
def released_energy(delta_prev, force_prev, delta, force):
    """Sec. 3.2 (b): U_c = |delta_{i-1} F_i - delta_i F_{i-1}| / 2, the triangle (0,0), i-1, i; J."""
    return 0.5 * abs(delta_prev * force - delta * force_prev)


@njit(**INLINE)
def paper_rates(delta_prev, force_prev, delta, force, k0, da_c, a_c, stale, p_last, g_last,
                thickness, length, modulus, c, m, k_ref):
    """Sec. 3.2 steps (a)-(e) for every tip, as rates per cycle.

    ``da_c`` is the crack extension of each tip's last step and ``length`` the l_c of each tip
    contact (m). A tip flagged ``stale`` had its
    last pair of states disturbed by a change elsewhere; it reuses ``p_last`` and ``g_last``.
    Returns p, G (J/m^2, Eq. 8: U_c / (w da_c)), da_c/dN (m/cycle, Eq. 16) and dD/dN (Eq. 14).
    """
    n = len(delta)
    p = np.empty(n)
    g = np.empty(n)
    rate_a = np.empty(n)
    rate_d = np.empty(n)
    for i in range(n):
        if stale[i]:
            p[i] = p_last[i]
            g[i] = g_last[i]
        else:
            p[i] = force_release(k0[i], delta_prev[i], force_prev[i], delta[i], force[i])
            g[i] = released_energy(delta_prev[i], force_prev[i], delta[i], force[i]) / (
                thickness * da_c[i])
        rate_a[i] = paris_rate(g[i], modulus, c, m, k_ref)
        rate_d[i] = rate_a[i] * damage_per_crack(a_c[i], p[i], length[i])
    return p, g, rate_a, rate_d


@njit(**INLINE)
def paper_step(delta_prev, force_prev, delta, force, k0, da_c, a_c, damage, stale, p_last,
               g_last, thickness, length, modulus, c, m, k_ref, dd_max, dn_limit, rtol):
    """One step of Sec. 3.2 (a)-(f) for every tip.

    Rates from ``paper_rates``; the cycle increment dN is the largest with dD <= ``dd_max``
    for every tip, D <= 1 for every tip and dN <= ``dn_limit``. With ``rtol`` > 0 it is also
    small enough that the first-order increment Eq. 14 differs from the exact Eq. 13 by at most
    rtol (relative): |D''/(2D')| da_c = p dx / (1 + p x) <= rtol, x = a_c / l_c. Returns dN, p, G, the new
    damage and the crack extensions da_c of the step. dN is NaN when a tip has no positive
    damage rate (its contact is not opening).
    """
    p, g, rate_a, rate_d = paper_rates(delta_prev, force_prev, delta, force, k0, da_c, a_c,
                                       stale, p_last, g_last, thickness, length, modulus,
                                       c, m, k_ref)
    n = len(delta)
    dn = dn_limit
    opening = True
    for i in range(n):
        if not (rate_d[i] > 0.0 and rate_d[i] < np.inf):
            opening = False
            break
        dn = min(dn, dd_max / rate_d[i], (1.0 - damage[i]) / rate_d[i])
        if rtol > 0.0 and p[i] > 0.0:
            dx = rtol * (1.0 + p[i] * a_c[i] / length[i]) / p[i]
            dn = min(dn, length[i] * dx / rate_a[i])
    d_new = np.empty(n)
    da_c = np.empty(n)
    for i in range(n):  # element by element: no array expressions to compile
        d_new[i] = damage[i] + rate_d[i] * dn if opening else damage[i]
        da_c[i] = rate_a[i] * dn if opening else 0.0
    return dn if opening else np.nan, p, g, d_new, da_c


@njit(**JIT)
def exact_damage(damage0, a_c0, a_c, p, length):
    """Damage after the crack extension a_c0 -> a_c with p held constant: the exact solution
    of Eq. 14 through (a_c0, D0), i.e. Eq. 13 shifted, D = D0 + D13(a_c) - D13(a_c0)."""
    return damage0 + damage_from_crack(a_c / length, p) - damage_from_crack(a_c0 / length, p)


@njit(**JIT)
def exact_extension(damage0, a_c0, damage, p, length):
    """Inverse of ``exact_damage``: the a_c at which the damage reaches ``damage`` (Eq. 12),
    at most l_c. Where p has grown since the contact started, Eq. 13 through the current
    state lies above it (D13(a_c0) > D0) and reaches D = 1 only past a_c = l_c: the crack
    then crosses the contact, a_c = l_c, before the damage gets there."""
    target = min(damage - damage0 + damage_from_crack(a_c0 / length, p), 1.0)
    return length * crack_from_damage(target, p)


@njit(**JIT)
def consistent_limits(a_c, damage, p, g, length, modulus, c, m, k_ref, dd_max):
    """Largest cycle increment of every tip for the consistent scheme: dD <= dd_max and the
    landing on D = 1, both through the exact Eq. 13 relation. Returns (dN_cap, dN_land)."""
    n = len(a_c)
    cap = np.empty(n)
    land = np.empty(n)
    for i in range(n):
        rate = paris_rate(g[i], modulus, c, m, k_ref)
        if not (rate > 0.0 and rate < np.inf and p[i] > -1.0):
            cap[i] = np.nan
            land[i] = np.nan
            continue
        to_one = exact_extension(damage[i], a_c[i], 1.0, p[i], length[i]) - a_c[i]
        to_cap = exact_extension(damage[i], a_c[i], min(damage[i] + dd_max, 1.0), p[i],
                                 length[i]) - a_c[i]
        land[i] = to_one / rate
        cap[i] = to_cap / rate
    return cap, land


@njit(**JIT)
def consistent_increment(a_c, damage, p, g, length, modulus, c, m, k_ref, dd_max, dn_limit):
    """Crack extension and damage of every tip over one cycle increment, consistent scheme.

    dN is the largest increment <= ``dn_limit`` with no tip's dD above ``dd_max`` and none
    past D = 1; da_c = C (sqrt(G E)/K_ref)^M dN (Eq. 16) and D from the exact solution of
    Eq. 14 with p held (``exact_damage``). Returns dN (NaN if a tip has no positive rate), the
    new damage, da_c and the tips that land on D = 1 (those within 0.1 % of the cycles
    they still need).
    """
    cap, land = consistent_limits(a_c, damage, p, g, length, modulus, c, m, k_ref, dd_max)
    n = len(a_c)
    dn = dn_limit
    for i in range(n):
        if not (cap[i] >= 0.0):
            return np.nan, damage.copy(), np.zeros(n), np.zeros(n, np.bool_)
        dn = min(dn, cap[i], land[i])
    da_c = np.empty(n)
    d_new = np.empty(n)
    lands = np.zeros(n, np.bool_)
    for i in range(n):
        da_c[i] = paris_rate(g[i], modulus, c, m, k_ref) * dn
        d_new[i] = exact_damage(damage[i], a_c[i], a_c[i] + da_c[i], p[i], length[i])
        # A tip that would finish within 0.1 % more cycles finishes in this step too: with an
        # iterative solver mirror-image tips differ by its residual, and landing the second
        # one alone would take a step too small to measure p and G on.
        lands[i] = land[i] <= dn * (1.0 + 1e-3)
    return dn, d_new, da_c, lands


def first_extension(damage1, p, length):
    """Sec. 3.2 initialisation: a_c1 = l_c D_1 / (1 + p (1 - D_1)) from Eq. 12, m."""
    # Eq. 12 in numpy (the kernel's Python function): no compiled kernel for a one-off.
    return length * crack_from_damage.py_func(np.asarray(damage1, float), np.asarray(p, float))

