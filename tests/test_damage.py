"""Damage and crack extension, Eq. 12-14, and the Paris law, Eq. 16."""

import numpy as np
import pytest

from demfat.damage import (crack_from_damage, damage_from_crack, damage_per_crack, paris_rate,
                           paper_rates, released_energy)


@pytest.mark.parametrize("p", [0.0, 0.5, 2.85, 10.0])
def test_eq12_inverts_eq13(p):
    x = np.linspace(0, 1, 11)
    damage = damage_from_crack(x, p)
    np.testing.assert_allclose(crack_from_damage(damage, p), x, atol=1e-14)
    assert damage[0] == 0.0 and damage[-1] == pytest.approx(1.0)


def test_eq13_gives_paper_initial_damage_of_the_beam():
    """Sec. 4.2: a_c/d = 0.15 and p = 2.85 give D1 = 0.40."""
    assert damage_from_crack(0.15, 2.85) == pytest.approx(0.40, abs=0.005)


@pytest.mark.parametrize("p", [0.3, 2.85, 7.0])
def test_eq14_is_the_derivative_of_eq13(p):
    d, a_c, h = 2e-3, 0.7e-3, 1e-9
    numeric = (damage_from_crack((a_c + h) / d, p) - damage_from_crack((a_c - h) / d, p)) / (2 * h)
    assert damage_per_crack(a_c, p, d) == pytest.approx(numeric, rel=1e-6)


def test_paris_rate_eq16():
    """Eq. 16 against numbers known without the formula: C is the rate at sqrt(G E) = K_ref
    for any M (G = K_ref^2 / E, Eq. 15-16 with Delta G = Delta K^2 / E); at M = 2 the rate is
    C G E / K_ref^2; four times G is 2^M times the rate. Guards C, the exponent M/2 and E."""
    e, k_ref = 27.12e9, 1e6
    g_ref = k_ref**2 / e  # 36.87 J/m^2: K = 1 MPa m^0.5
    for m in (1.25, 2.0, 9.27):
        assert paris_rate(g_ref, e, 1e-5, m, k_ref) == pytest.approx(1e-5, rel=1e-12)
        assert paris_rate(4 * g_ref, e, 1e-5, m, k_ref) == pytest.approx(1e-5 * 2.0**m,
                                                                          rel=1e-12)
    assert paris_rate(20.0, 1e10, 1e-12, 2.0, 1.0) == pytest.approx(0.2, rel=1e-12)


def test_paper_rates_by_hand():
    """Sec. 3.2 (a)-(e) on one made-up pair of states."""
    k0, d, w, e, c, m = 1e10, 2e-3, 1.0, 1e10, 1e-12, 1.25
    d_prev, f_prev, d_cur, f_cur = 1.0e-7, 1000.0, 1.1e-7, 900.0
    da_c = 1e-6
    p, g, rate_a, rate_d = paper_rates(
        np.array([d_prev]), np.array([f_prev]), np.array([d_cur]), np.array([f_cur]),
        np.array([k0]), np.array([da_c]), np.array([0.5e-3]), np.array([False]),
        np.array([np.nan]), np.array([np.nan]), w, np.array([d]), e, c, m, 1.0)
    p_hand = -k0 * (d_cur - d_prev) / (f_cur - f_prev)
    g_hand = 0.5 * abs(d_prev * f_cur - d_cur * f_prev) / (w * da_c)
    assert p[0] == pytest.approx(p_hand) and g[0] == pytest.approx(g_hand)
    assert rate_a[0] == pytest.approx(c * (g_hand * e) ** (m / 2))
    assert rate_d[0] == pytest.approx(rate_a[0] * (1 + p_hand) / (d * (1 + p_hand * 0.25) ** 2))
    assert released_energy(d_prev, f_prev, d_cur, f_cur) == pytest.approx(g_hand * da_c)


def test_a_tip_whose_p_grew_lands_when_its_crack_crosses_the_contact():
    """Consistent scheme, a tip whose p grew since its contact started (Eq. 13 through its
    state lies above it: D13(a_c0) > D0, so D = 1 lies past a_c = l_c): the landing is at
    a_c = l_c, one finite increment dN = (l_c - a_c0) / (da/dN), not "no positive increment".
    Guards the bound 0 <= a_c <= l_c of the shifted Eq. 13 (``exact_extension``)."""
    from demfat.damage import consistent_increment, exact_extension

    length, p, a_c0, d0 = 1e-3, 111.0, 0.5e-3, 0.95  # D13(a_c0) = 0.991 > D0
    assert damage_from_crack(a_c0 / length, p) > d0
    assert exact_extension(d0, a_c0, 1.0, p, length) == length
    g, modulus, c, m = np.array([3.0]), 10e9, 1e-12, 1.25
    rate = paris_rate(g[0], modulus, c, m, 1.0)
    dn, d_new, da_c, lands = consistent_increment(
        np.array([a_c0]), np.array([d0]), np.array([p]), g, np.array([length]), modulus, c, m,
        1.0, 1.0, np.inf)
    assert lands[0] and dn == pytest.approx((length - a_c0) / rate, rel=1e-12)
    assert a_c0 + da_c[0] == pytest.approx(length, rel=1e-12)
    # Where Eq. 13 through the state reaches D = 1 inside the contact, Eq. 12 as before.
    d_low = 0.995
    x = crack_from_damage(1.0 - d_low + damage_from_crack(a_c0 / length, p), p)
    assert exact_extension(d_low, a_c0, 1.0, p, length) == pytest.approx(length * x, rel=1e-14)
    assert length * x < length
