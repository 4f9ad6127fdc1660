"""Linear-elastic fracture mechanics predictions (Sec. 4.1, Eq. 15-20, and Sec. 4.2).

Double-edge-cracked plate of width 2b under a 0 -> sigma cycle: K from Eq. 17 (Tada's DENT
factor), crack growth from the Paris law (Eq. 15, with an optional reference intensity K_ref)
and the displacement measure from the energy balance Eq. 18-20, integrated from a = 0 so that
the uncracked value is h sigma / E.

Single-edge-notched beam in three-point bending under a 0 -> F cycle: K of Guinea et al.
(1998) for the beam's span/depth ratio, the same Paris integration, and the load-point
deflection from the analogue of Eq. 18-20, w G da = F du / 2 with G = K^2/E, integrated from
a = 0 on top of an uncracked deflection given by the caller (the lattice's own intact value:
no closed form includes the load point's local indentation).

Under a loading spectrum (demfat.spectrum) both are integrated block by block with the same
rate factors and threshold as the DEM loop (``paris_cycles``).
"""

from dataclasses import dataclass

import numpy as np


def _cumulative_simpson(y, x, initial):
    """scipy's composite Simpson rule, cumulative; scipy.integrate is imported here because
    it costs a run's start-up a third of a second and only the comparisons use it."""
    from scipy.integrate import cumulative_simpson

    return cumulative_simpson(y, x=x, initial=initial)


def dent_factor(xi):
    """Eq. 17 geometry factor F(xi) = (1.122 - 0.561 xi - 0.205 xi^2 + 0.471 xi^3 - 0.190 xi^4)
    / sqrt(1 - xi), xi = a/b, for a double-edge-cracked plate in tension."""
    xi = np.asarray(xi, float)
    poly = 1.122 - 0.561 * xi - 0.205 * xi**2 + 0.471 * xi**3 - 0.190 * xi**4
    return poly / np.sqrt(1.0 - xi)


def plate_k(a, b, sigma):
    """Eq. 17: stress intensity K = sigma sqrt(pi a) F(a/b), Pa m^0.5 (a, b in m, sigma in Pa)."""
    a = np.asarray(a, float)
    return sigma * np.sqrt(np.pi * a) * dent_factor(a / b)


@dataclass(frozen=True)
class TheoryCurve:
    """a(N) and delta_bar(N) of the LEFM prediction, SI units."""

    a: np.ndarray  #: crack length, m
    n_cycles: np.ndarray  #: N, cycles (n_start at a0)
    delta_bar: np.ndarray  #: m
    delta_bar_uncracked: float  #: h sigma / E (plate) or the given intact value (beam), m
    ref_length: float  #: b (plate) or H (beam), m

    @property
    def a_rel(self):
        return self.a / self.ref_length

    @property
    def delta_ratio(self):
        return self.delta_bar_uncracked / self.delta_bar

    n_start: float = 0.0  #: N at a0, cycles

    def n_at(self, a_rel):
        """N at the given a/b (linear interpolation on the fine grid)."""
        return np.interp(a_rel, self.a_rel, self.n_cycles)

    def delta_ratio_at(self, a_rel):
        return np.interp(a_rel, self.a_rel, self.delta_ratio)


def paris_cycles(a, k, paris_c, paris_m, k_ref=1.0, n_start=0.0, spectrum=None):
    """N at the crack lengths ``a`` (ascending from a0, m) with K(a) = ``k`` of the reference
    load, and the points to keep (False beyond final fracture, arrest or the spectrum's end).

    psi(a) = int_a0^a da' / (C (K/K_ref)^M) (Eq. 15, composite Simpson rule) is N of the
    reference 0 -> max cycle. Under a spectrum, block i multiplies the rate by phi_i and
    grows only once s_i g_i K >= dK_th (K increases with a here, so that is psi >= the psi
    at that crossing); ``Spectrum.cycles_to`` turns psi into the spectrum's cycles. Points
    with K_max = s_max K >= K_c are dropped (unstable fracture).
    """
    rate = paris_c * (np.asarray(k) / k_ref) ** paris_m
    psi = _cumulative_simpson(1.0 / rate, x=a, initial=0.0)
    if spectrum is None:
        return n_start + psi, np.ones(len(a), bool)
    onset = np.full(len(spectrum.cycles), -np.inf)
    if spectrum.threshold > 0:
        scale = spectrum.level * spectrum.range_factor
        k_on = np.divide(spectrum.threshold, scale, out=np.full(len(scale), np.inf),
                         where=scale > 0)
        onset = np.interp(k_on, k, psi, left=-np.inf, right=np.inf)
    n_cycles = n_start + spectrum.cycles_to(psi, onset)
    keep = np.isfinite(n_cycles) & (spectrum.level.max() * np.asarray(k) < spectrum.toughness)
    return n_cycles, keep


def plate_theory(b, h, sigma, modulus, a0, a_end, paris_c, paris_m, k_ref=1.0,
                 points=4001, n_start=0.0, spectrum=None) -> TheoryCurve:
    """Eq. 15-20 for the plate, integrated in a on a fine grid (composite Simpson rule).

    N(a) = int_a0^a da' / (C (K/K_ref)^M)    (Eq. 15 with Eq. 17)
    delta_bar(a) = h sigma / E + int_0^a 4 K^2 / (E sigma 2b) da'    (Eq. 20)

    The paper advances a = a + (da/dN) dN explicitly; this is the limit of that scheme as
    dN -> 0. The integrand of delta_bar behaves as a near 0, so both integrals are smooth.
    ``spectrum``: N under a loading spectrum (``paris_cycles``); delta_bar stays that of the
    reference load.
    """
    if not 0 <= a0 < a_end < b:
        raise ValueError("plate_theory needs 0 <= a0 < a_end < b")
    du_uncracked = h * sigma / modulus
    # delta_bar from a = 0 to a_end on a grid that includes a0.
    n0 = max(int(points * a0 / a_end), 2)
    a_lo = np.linspace(0.0, a0, n0) if a0 > 0 else np.array([0.0])
    a_hi = np.linspace(a0, a_end, points)
    slope = lambda a: 4.0 * plate_k(a, b, sigma) ** 2 / (modulus * sigma * 2 * b)  # Eq. 20
    du0 = _cumulative_simpson(slope(a_lo), x=a_lo, initial=0.0)[-1] if a0 > 0 else 0.0
    du = du_uncracked + du0 + _cumulative_simpson(slope(a_hi), x=a_hi, initial=0.0)
    n_cycles, keep = paris_cycles(a_hi, plate_k(a_hi, b, sigma), paris_c, paris_m, k_ref,
                                  n_start, spectrum)
    return TheoryCurve(a_hi[keep], n_cycles[keep], du[keep], du_uncracked, b, n_start)


def senb_factor(alpha, beta):
    """Geometry factor k_beta(alpha) of a single-edge-notched beam in three-point bending, for
    any span/depth ratio beta = S/H >= 2.5 and crack depth alpha = a/H in [0, 1).

    K = sigma_N sqrt(H) k_beta(alpha), sigma_N = 3 F S / (2 w H^2), with (Guinea, Pastor, Planas
    and Elices 1998, "Stress intensity factor, compliance and CMOD for a general three-point-
    bend beam", Int. J. Fract. 89:103-116)

        k_beta(alpha) = sqrt(alpha) p_beta(alpha) / ((1 + 2 alpha) (1 - alpha)^(3/2)),
        p_beta = p_inf + (4 / beta) (p_4 - p_inf),
        p_inf = 1.989 - alpha (1 - alpha) (0.448 - 0.458 (1 - alpha) + 1.226 (1 - alpha)^2),
        p_4 = 1.900 - alpha (-0.089 + 0.603 (1 - alpha) - 0.441 (1 - alpha)^2
                             + 1.223 (1 - alpha)^3).

    The 1/beta interpolation carries the local stress field of the load point, which falls
    off as depth/span. Checked (tests/test_theory.py): at beta = 4 it agrees with the ASTM
    E399 / Srawley (1976) formula to 0.3 % for 0.2 <= alpha <= 0.7, and as beta -> inf with
    Tada's pure-bending edge crack to 0.7 %.
    """
    a = np.asarray(alpha, float)
    b = 1.0 - a
    p_inf = 1.989 - a * b * (0.448 - 0.458 * b + 1.226 * b**2)
    p_4 = 1.900 - a * (-0.089 + 0.603 * b - 0.441 * b**2 + 1.223 * b**3)
    p = p_inf + 4.0 / beta * (p_4 - p_inf)
    return np.sqrt(a) * p / ((1.0 + 2.0 * a) * b**1.5)


def beam_k(a, depth, span, thickness, force):
    """Stress intensity of the three-point-bend beam, K = sigma_N sqrt(H) k_beta(a/H), Pa m^0.5."""
    sigma_n = 3.0 * force * span / (2.0 * thickness * depth**2)
    return sigma_n * np.sqrt(depth) * senb_factor(np.asarray(a, float) / depth, span / depth)


def beam_theory(depth, span, thickness, force, modulus, a0, a_end, paris_c, paris_m,
                delta_bar_uncracked, k_ref=1.0, n_start=0.0, points=4001,
                spectrum=None) -> TheoryCurve:
    """Paris integration and compliance-based deflection of the three-point-bend beam
    (``paris_theory`` with K from ``beam_k``, one crack, load F; under ``spectrum`` if given)."""
    if not 0 <= a0 < a_end < depth:
        raise ValueError("beam_theory needs 0 <= a0 < a_end < depth")
    return paris_theory(lambda a: beam_k(a, depth, span, thickness, force), a0, a_end, depth,
                        1, thickness, force, modulus, paris_c, paris_m, delta_bar_uncracked,
                        k_ref, n_start, points, spectrum=spectrum)


def paris_theory(k, a0, a_end, ref_length, n_cracks, thickness, force, modulus, paris_c,
                 paris_m, delta_bar_uncracked, k_ref=1.0, n_start=0.0,
                 points=4001, delta_bar_a0=None, spectrum=None) -> TheoryCurve:
    """Paris integration of a stress intensity ``k(a)`` (Pa m^0.5, a in m) and the
    displacement conjugate to the load ``force`` (N) from the energy balance, for
    ``n_cracks`` equal tips each of length a:

    N(a) = n_start + int_a0^a da' / (C (K/K_ref)^M)    (Eq. 15)
    delta_bar(a) = delta_bar_uncracked + int_0^a 2 n w K^2 / (E F) da'
                   (F d(delta_bar) / 2 = n w G da, G = K^2/E, the analogue of Eq. 18-20)

    ``delta_bar_a0`` (m), if given, replaces the integral up to a0 (a K solution that does
    not hold down to a = 0, as the C(T)'s from its notch). Under a loading ``spectrum`` N(a)
    comes from ``paris_cycles`` block by block.
    """
    slope = lambda a: 2.0 * n_cracks * thickness * k(a) ** 2 / (modulus * force)
    n0 = max(int(points * a0 / a_end), 2)
    a_lo = np.linspace(0.0, a0, n0)
    a_hi = np.linspace(a0, a_end, points)
    with np.errstate(divide="ignore", invalid="ignore"):  # K at a = 0 of 1/sqrt-type factors
        lo = np.nan_to_num(slope(a_lo))
    du0 = _cumulative_simpson(lo, x=a_lo, initial=0.0)[-1] if a0 > 0 else 0.0
    start = delta_bar_uncracked + du0 if delta_bar_a0 is None else delta_bar_a0
    du = start + _cumulative_simpson(slope(a_hi), x=a_hi, initial=0.0)
    n_cycles, keep = paris_cycles(a_hi, k(a_hi), paris_c, paris_m, k_ref, n_start, spectrum)
    return TheoryCurve(a_hi[keep], n_cycles[keep], du[keep], delta_bar_uncracked, ref_length,
                       n_start)


def sent_factor(alpha):
    """Geometry factor F(alpha), alpha = a/W, of a single-edge-cracked strip of width W under
    uniform remote tension (ends free to rotate), K = sigma sqrt(pi a) F (Tada, Paris and Irwin,
    The Stress Analysis of Cracks Handbook, 3rd ed. 2000, p. 52; 0.5 % for any alpha < 1):

        F = sqrt(2/(pi alpha) tan(pi alpha/2)) (0.752 + 2.02 alpha
            + 0.37 (1 - sin(pi alpha/2))^3) / cos(pi alpha/2).
    """
    a = np.asarray(alpha, float)
    t = 0.5 * np.pi * a
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where(a > 0, np.sqrt(np.tan(t) / np.where(a > 0, t, 1.0)), 1.0)
    return root * (0.752 + 2.02 * a + 0.37 * (1.0 - np.sin(t)) ** 3) / np.cos(t)


def sent_k(a, width, sigma):
    """SENT: K = sigma sqrt(pi a) F(a/W), Pa m^0.5 (a, W in m, sigma in Pa)."""
    a = np.asarray(a, float)
    return sigma * np.sqrt(np.pi * a) * sent_factor(a / width)


def mt_k(a, width, sigma):
    """Middle-crack tension M(T), central crack of half-length a in a plate of width W under
    the remote stress sigma: K = sigma sqrt(pi a sec(pi a / W)) (Feddersen 1966; ASTM E647
    Eq. for the M(T) specimen with sigma = P / (W B)), Pa m^0.5. E647 states it for
    2a/W < 0.95."""
    a = np.asarray(a, float)
    return sigma * np.sqrt(np.pi * a / np.cos(np.pi * a / width))


def ct_factor(alpha):
    """ASTM E647 compact-tension factor f(alpha), alpha = a/W (a from the load line):
    K = P / (B sqrt(W)) f, f = (2 + alpha)/(1 - alpha)^1.5 (0.886 + 4.64 alpha
    - 13.32 alpha^2 + 14.72 alpha^3 - 5.6 alpha^4), valid for alpha >= 0.2."""
    a = np.asarray(alpha, float)
    poly = 0.886 + 4.64 * a - 13.32 * a**2 + 14.72 * a**3 - 5.6 * a**4
    return (2.0 + a) / (1.0 - a) ** 1.5 * poly


def ct_k(a, width, thickness, force):
    """C(T): K = P / (B sqrt(W)) f(a/W), Pa m^0.5 (a, W, B in m, P in N)."""
    return force / (thickness * np.sqrt(width)) * ct_factor(np.asarray(a, float) / width)
