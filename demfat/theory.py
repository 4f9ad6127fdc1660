"""Linear-elastic fracture mechanics predictions (Sec. 4.1, Eq. 15-20).

Double-edge-cracked plate of width 2b under a 0 -> sigma cycle: K from Eq. 17 (Tada's DENT
factor), crack growth from the Paris law (Eq. 15, with an optional reference intensity K_ref)
and the displacement measure from the energy balance Eq. 18-20, integrated from a = 0 so that
the uncracked value is h sigma / E.
"""

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_simpson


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
    n_cycles: np.ndarray  #: N, cycles (0 at a0)
    delta_bar: np.ndarray  #: m
    delta_bar_uncracked: float  #: h sigma / E, m
    ref_length: float  #: b, m

    @property
    def a_rel(self):
        return self.a / self.ref_length

    @property
    def delta_ratio(self):
        return self.delta_bar_uncracked / self.delta_bar

    def n_at(self, a_rel):
        """N at the given a/b (linear interpolation on the fine grid)."""
        return np.interp(a_rel, self.a_rel, self.n_cycles)

    def delta_ratio_at(self, a_rel):
        return np.interp(a_rel, self.a_rel, self.delta_ratio)


def plate_theory(b, h, sigma, modulus, a0, a_end, paris_c, paris_m, k_ref=1.0,
                 points=4001) -> TheoryCurve:
    """Eq. 15-20 for the plate, integrated in a on a fine grid (composite Simpson rule).

    N(a) = int_a0^a da' / (C (K/K_ref)^M)    (Eq. 15 with Eq. 17)
    delta_bar(a) = h sigma / E + int_0^a 4 K^2 / (E sigma 2b) da'    (Eq. 20)

    The paper advances a = a + (da/dN) dN explicitly; this is the limit of that scheme as
    dN -> 0. The integrand of delta_bar behaves as a near 0, so both integrals are smooth.
    """
    if not 0 <= a0 < a_end < b:
        raise ValueError("plate_theory needs 0 <= a0 < a_end < b")
    du_uncracked = h * sigma / modulus
    # delta_bar from a = 0 to a_end on a grid that includes a0.
    n0 = max(int(points * a0 / a_end), 2)
    a_lo = np.linspace(0.0, a0, n0) if a0 > 0 else np.array([0.0])
    a_hi = np.linspace(a0, a_end, points)
    slope = lambda a: 4.0 * plate_k(a, b, sigma) ** 2 / (modulus * sigma * 2 * b)  # Eq. 20
    du0 = cumulative_simpson(slope(a_lo), x=a_lo, initial=0.0)[-1] if a0 > 0 else 0.0
    du = du_uncracked + du0 + cumulative_simpson(slope(a_hi), x=a_hi, initial=0.0)
    rate = paris_c * (plate_k(a_hi, b, sigma) / k_ref) ** paris_m  # Eq. 15
    n_cycles = cumulative_simpson(1.0 / rate, x=a_hi, initial=0.0)
    return TheoryCurve(a_hi, n_cycles, du, du_uncracked, b)
