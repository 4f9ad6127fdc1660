"""Loading spectra: blocks of cycles at a load level and stress ratio, and the Paris rate each
block gives relative to the reference 0 -> max cycle of the paper (docs/spectra.md).

The model is linear elastic at fixed damage: under s times the reference load every force and
displacement is s times the reference one, so G = s^2 G_ref and K_max = s K_ref with
K_ref = sqrt(G_ref E) (plane stress, as in Eq. 16). With the Paris law in K (Eq. 15,
da/dN = C dK^M) a block therefore needs no new solve, only the rate factor

    phi_i = (s_i g(R_i))^M,    g(R) = dK_eff / K_max,
    g(R) = (1 - R)^gamma                  R >= 0: dK = (1 - R) K_max, Walker
                                          dK_eff = dK / (1 - R)^(1 - gamma); gamma = 1 plain,
    g(R) = 1                              R < 0: the compressive part closes the crack,
    g(R) = (1 - R)^gamma                  R < 0 with the compressive part counted.

In energy terms dG_eff = g^2 G_max: (1 - R)^2 G_max for gamma = 1, not G_max - G_min.
Below the threshold dK_th a tip does not grow (it arrests); K_max >= K_c is unstable fracture.
Cycle counts n are counted from the start of the spectrum; a run adds its N0.
"""

import math
from dataclasses import dataclass, fields

import numpy as np

from demfat.spectrum_life import cycles_to


@dataclass(frozen=True)
class Spectrum:
    """Blocks of n_i cycles at level s_i (K_max over the reference K_max) and ratio R_i,
    passed through ``repeat`` times (inf: until failure), with the Paris exponent M."""

    cycles: np.ndarray  #: n_i, cycles (a rainflow count gives half cycles)
    level: np.ndarray  #: s_i = peak load / reference load; 0: the crack never opens
    ratio: np.ndarray  #: R_i = K_min / K_max (< 1)
    paris_m: float  #: M of Eq. 15-16
    repeat: float = math.inf  #: passes through the blocks
    walker_gamma: float = 1.0  #: gamma of Walker's dK_eff (1: the plain Paris law in dK)
    count_compression: bool = False  #: R < 0: count K_min < 0 in dK (default: dK = K_max)
    threshold: float = 0.0  #: dK_th, Pa m^0.5
    toughness: float = math.inf  #: K_c, Pa m^0.5

    def __post_init__(self):
        for name in ("cycles", "level", "ratio"):
            object.__setattr__(self, name, np.atleast_1d(np.asarray(getattr(self, name), float)))
        object.__setattr__(self, "edges", np.concatenate([[0.0], np.cumsum(self.cycles)]))

    @classmethod
    def constant(cls, ratio=0.0, paris_m=1.0, **kw):
        """Constant amplitude at the reference level with stress ratio ``ratio``."""
        return cls(np.array([1.0]), np.array([1.0]), np.array([ratio]), paris_m, **kw)

    @property
    def range_factor(self) -> np.ndarray:
        """g(R_i) = dK_eff / K_max of each block (module docstring)."""
        r = self.ratio
        g = (1.0 - r) ** self.walker_gamma
        return g if self.count_compression else np.where(r < 0.0, 1.0, g)

    @property
    def rate_factor(self) -> np.ndarray:
        """phi_i = (s_i g(R_i))^M: da/dN of block i over da/dN of the reference cycle."""
        return (np.maximum(self.level, 0.0) * self.range_factor) ** self.paris_m

    @property
    def period(self) -> float:
        """Cycles of one pass through the blocks."""
        return float(self.edges[-1])

    @property
    def end(self) -> float:
        """Cycles of the whole spectrum (inf: until failure)."""
        return self.period * self.repeat

    @property
    def mean_rate_factor(self) -> float:
        """Cycle-weighted mean of phi_i: the life factor 1 / this of a spectrum of short blocks."""
        return float(np.sum(self.cycles * self.rate_factor) / self.period)

    @property
    def equivalent_level(self) -> float:
        """s_eq of the 0 -> max constant amplitude with the same mean rate (docs/spectra.md):
        (sum n_i (s_i g_i)^M / sum n_i)^(1/M), which is (sum n_i s_i^M / sum n_i)^(1/M) when
        every R_i = 0."""
        return self.mean_rate_factor ** (1.0 / self.paris_m)

    def _locate(self, n):
        """(pass, cycles into the pass) of cycle count n, a count within round-off of a block
        boundary being taken as at it."""
        tol = 1e-9 * max(1.0, abs(n))
        k = math.floor(n / self.period)
        r = n - k * self.period
        if self.period - r <= tol:
            k, r = k + 1, 0.0
        return k, max(r, 0.0), tol

    def block_at(self, n) -> int:
        """Index of the block that cycle count n (from the spectrum's start) lies in."""
        _, r, tol = self._locate(n)
        i = int(np.searchsorted(self.edges, r + tol, side="right")) - 1
        return min(max(i, 0), len(self.cycles) - 1)

    def next_boundary(self, n) -> float:
        """The first block boundary (or the spectrum's end) after cycle count n: a step that
        starts at n must not go beyond it. inf for one block repeated until failure."""
        if len(self.cycles) == 1:
            return self.end
        k, r, tol = self._locate(n)
        j = int(np.searchsorted(self.edges, r + tol, side="right"))
        nxt = k * self.period + self.edges[j] if j < len(self.edges) else (
            (k + 1) * self.period + self.edges[1])
        return min(nxt, self.end)

    def growing(self, k_tip, block) -> np.ndarray:
        """Tips that grow in ``block``: dK_eff = s g K_tip > 0 and >= dK_th; ``k_tip`` is each
        tip's K under the reference load, Pa m^0.5."""
        dk = self.level[block] * self.range_factor[block] * np.asarray(k_tip, float)
        return (dk > 0.0) & (dk >= self.threshold)

    def unstable(self, k_tip, block) -> np.ndarray:
        """Tips at which K_max = s K_tip of ``block`` reaches the toughness K_c."""
        return self.level[block] * np.asarray(k_tip, float) >= self.toughness

    def arrested(self, k_tip) -> bool:
        """No tip grows in any block of the spectrum (K_tip fixed)."""
        best = int(np.argmax(np.where(self.cycles > 0, self.level * self.range_factor, 0.0)))
        return not self.growing(k_tip, best).any()

    def cycles_to(self, psi, onset=None) -> np.ndarray:
        """Cycles of the spectrum in which one tip accumulates ``psi`` reference cycles, NaN
        where they are not reached (``demfat.spectrum_life.cycles_to``)."""
        return cycles_to(self, psi, onset)

    def as_dict(self) -> dict:
        """Every field, arrays and scalars (for the results file)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data):
        """The spectrum of ``as_dict`` (extra keys ignored)."""
        return cls(**{f.name: data[f.name] for f in fields(cls)})
