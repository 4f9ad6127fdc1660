"""LEFM theory of the plate, Eq. 15-20, against independent numbers."""

import numpy as np
import pytest
from scipy.integrate import quad

from demfat.theory import (beam_k, beam_theory, dent_factor, plate_k, plate_theory,
                           senb_factor)

B, H, SIGMA, E, A0, C, M = 0.05, 0.16, 1e6, 1e10, 0.012, 1e-12, 1.25


def test_dent_factor_value():
    """Eq. 17 factor at xi = 0.24 (the paper's a0/b) is 1.1258."""
    assert dent_factor(0.24) == pytest.approx(1.1258, abs=5e-5)
    assert dent_factor(0.0) == pytest.approx(1.122)


def test_n_of_a_against_adaptive_quadrature():
    th = plate_theory(B, H, SIGMA, E, A0, 0.9 * B, C, M)
    for a_rel in (0.3, 0.5, 0.8):
        exact, _ = quad(lambda a: 1 / (C * plate_k(a, B, SIGMA) ** M), A0, a_rel * B,
                        epsabs=0, epsrel=1e-12)
        assert th.n_at(a_rel) == pytest.approx(exact, rel=1e-6)


def test_delta_bar_from_uncracked_value():
    """delta_bar(0) = h sigma / E, and Eq. 20 integrated to a0 gives delta0/delta = 0.933."""
    th = plate_theory(B, H, SIGMA, E, A0, 0.9 * B, C, M)
    assert th.delta_bar_uncracked == pytest.approx(H * SIGMA / E, rel=1e-15)
    extra, _ = quad(lambda a: 4 * plate_k(a, B, SIGMA) ** 2 / (E * SIGMA * 2 * B), 0, A0,
                    epsrel=1e-12)
    assert th.delta_bar[0] == pytest.approx(H * SIGMA / E + extra, rel=1e-8)
    assert th.delta_ratio[0] == pytest.approx(0.933, abs=5e-4)


def test_paper_explicit_scheme_converges_to_the_integral():
    """The paper's explicit a_{i+1} = a_i + (da/dN) dN, with small dN, reaches the same N."""
    th = plate_theory(B, H, SIGMA, E, A0, 0.9 * B, C, M)
    a, n, dn = A0, 0.0, 0.05
    while a < 0.5 * B:
        a += C * plate_k(a, B, SIGMA) ** M * dn
        n += dn
    assert n == pytest.approx(th.n_at(0.5), rel=1e-3)


def _srawley(alpha):
    """ASTM E399 / Srawley (1976) for S/W = 4, in the normalisation K = sigma_N sqrt(H) k:
    k = sqrt(a) (1.99 - a (1 - a) (2.15 - 3.93 a + 2.7 a^2)) / ((1 + 2 a) (1 - a)^1.5)."""
    a = np.asarray(alpha)
    return np.sqrt(a) * (1.99 - a * (1 - a) * (2.15 - 3.93 * a + 2.7 * a**2)) / (
        (1 + 2 * a) * (1 - a) ** 1.5)


def _pure_bending(alpha):
    """Tada's edge crack in pure bending, K = sigma sqrt(pi a) F(a/b), as k = sqrt(pi a) F."""
    t = np.pi * np.asarray(alpha) / 2
    return np.sqrt(2 * t) * np.sqrt(np.tan(t) / t) * (0.923 + 0.199 * (1 - np.sin(t)) ** 4) / (
        np.cos(t))


def test_senb_factor_against_astm_e399_at_span_4():
    """Guinea et al. at S/H = 4 agree with the ASTM E399 / Srawley formula to 0.3 %."""
    alpha = np.linspace(0.2, 0.7, 11)
    ratio = senb_factor(alpha, 4.0) / _srawley(alpha)
    assert np.abs(ratio - 1).max() < 3e-3, ratio


def test_senb_factor_long_span_is_pure_bending():
    """As S/H -> inf the load point's local field vanishes: Tada's pure bending, to 0.7 %."""
    alpha = np.linspace(0.05, 0.7, 14)
    ratio = senb_factor(alpha, 1e12) / _pure_bending(alpha)
    assert np.abs(ratio - 1).max() < 7.5e-3, ratio


def test_senb_factor_short_span_and_beam_k():
    """At S/H = 2.5 the local field lowers k below the S/H = 4 value, by 2.5-3.5 % for
    0.2 <= a/H <= 0.6; beam_k is sigma_N sqrt(H) k with sigma_N = 3 F S / (2 w H^2)."""
    alpha = np.linspace(0.2, 0.6, 9)
    drop = senb_factor(alpha, 2.5) / senb_factor(alpha, 4.0)
    assert np.all((drop > 0.965) & (drop < 0.976)), drop
    k = beam_k(0.0323, 0.1524, 0.381, 0.0381, 4147.4)
    sigma_n = 3 * 4147.4 * 0.381 / (2 * 0.0381 * 0.1524**2)
    assert k == pytest.approx(sigma_n * np.sqrt(0.1524) * senb_factor(0.0323 / 0.1524, 2.5))
    assert 0.7e6 < k < 0.9e6  # the paper's beam starts at about 0.8 MPa m^0.5


def test_beam_theory_against_adaptive_quadrature():
    """N(a) of the beam theory is the Paris integral from a0 (with N0 added), and delta_bar
    grows by 2 w K^2 / (E F) per unit crack length."""
    h, s, w, f, e, c, m = 0.152, 0.382, 0.0381, 4147.4, 27.12e9, 1e-5, 9.27
    th = beam_theory(h, s, w, f, e, 0.0323, 0.12, c, m, 1e-4, k_ref=1e6, n_start=10.0)
    for a in (0.05, 0.08, 0.11):
        exact, _ = quad(lambda x: 1 / (c * (beam_k(x, h, s, w, f) / 1e6) ** m), 0.0323, a,
                        epsabs=0, epsrel=1e-10)
        assert float(np.interp(a, th.a, th.n_cycles)) == pytest.approx(10.0 + exact, rel=1e-6)
        du, _ = quad(lambda x: 2 * w * beam_k(x, h, s, w, f) ** 2 / (e * f), 0, a,
                     epsabs=0, epsrel=1e-10)
        assert float(np.interp(a, th.a, th.delta_bar)) == pytest.approx(1e-4 + du, rel=1e-6)


def test_sent_factor_against_brown_srawley():
    """Tada's SENT factor against the independent Brown & Srawley (1966) polynomial
    F = 1.12 - 0.231 a + 10.55 a^2 - 21.72 a^3 + 30.39 a^4 (stated 0.5 % for a/W <= 0.6):
    measured within 0.46 % for 0.15 <= a/W <= 0.6 (below 0.15 the polynomial's 1.12 and
    linear term fall 1 % under the edge-crack limit); that limit 1.122."""
    from demfat.theory import sent_factor

    alpha = np.linspace(0.15, 0.6, 10)
    brown = 1.12 - 0.231 * alpha + 10.55 * alpha**2 - 21.72 * alpha**3 + 30.39 * alpha**4
    assert np.max(np.abs(sent_factor(alpha) / brown - 1)) < 6e-3
    assert sent_factor(1e-9) == pytest.approx(1.122, rel=1e-6)
    assert sent_factor(0.5) == pytest.approx(2.827, abs=1e-3)  # Tada's table: 2.827


def test_mt_k_against_tada_isida_fit():
    """Feddersen's secant formula against Tada's fit of Isida's series,
    F = (1 - 0.025 x^2 + 0.06 x^4) sqrt(sec(pi x / 2)), x = 2a/W (0.1 % accurate): within
    0.3 % for 2a/W <= 0.7 (measured 0.26 %); the Griffith limit sigma sqrt(pi a) for a small
    crack."""
    from demfat.theory import mt_k

    w, sigma = 0.1, 1e6
    x = np.linspace(0.05, 0.7, 14)
    a = x * w / 2
    tada = (1 - 0.025 * x**2 + 0.06 * x**4) * np.sqrt(1 / np.cos(np.pi * x / 2))
    ratio = mt_k(a, w, sigma) / (sigma * np.sqrt(np.pi * a)) / tada
    assert np.max(np.abs(ratio - 1)) < 3e-3
    assert mt_k(1e-6 * w, w, sigma) == pytest.approx(sigma * np.sqrt(np.pi * 1e-6 * w),
                                                     rel=1e-9)


def test_ct_factor_against_the_standard_table():
    """E647/E399 compact-tension factor against the standard's tabulated values
    f(0.45) = 8.34, f(0.50) = 9.66, f(0.55) = 11.36, f(0.60) = 13.65 (ASTM E399 Table A4.1,
    three figures); K scales as P / (B sqrt(W))."""
    from demfat.theory import ct_factor, ct_k

    for alpha, f in ((0.45, 8.34), (0.50, 9.66), (0.55, 11.36), (0.60, 13.65)):
        assert ct_factor(alpha) == pytest.approx(f, abs=0.006)
    assert ct_k(0.025, 0.05, 0.01, 1e3) == pytest.approx(1e3 / (0.01 * 0.05**0.5) * 9.6591,
                                                         rel=1e-4)
