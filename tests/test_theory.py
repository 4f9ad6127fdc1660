"""LEFM theory of the plate, Eq. 15-20, against independent numbers."""

import pytest
from scipy.integrate import quad

from demfat.theory import dent_factor, plate_k, plate_theory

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
