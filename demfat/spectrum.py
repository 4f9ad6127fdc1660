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
        """Cycles of the spectrum in which one tip accumulates ``psi`` reference cycles.

        psi (ascending, >= 0) is N of the reference cycle at the same crack length,
        integral da / (C (K/K_ref)^M); block i adds phi_i n_i to it when, at the block's start,
        psi >= onset[i] (the psi at which its dK_eff reaches dK_th; -inf: from the start,
        inf: never). NaN where psi is not reached (arrest, or the end of the spectrum).
        Whole passes with an unchanging set of growing blocks are taken at once.
        """
        psi = np.asarray(psi, float)
        phi = self.rate_factor
        onset = np.full(len(phi), -np.inf) if onset is None else np.asarray(onset, float)
        out = np.where(psi <= 0.0, 0.0, np.nan)
        top = psi.max(initial=0.0)
        psi_now, n_now, passes = 0.0, 0.0, 0
        while psi_now < top and passes < self.repeat:
            grows = (phi > 0) & (onset <= psi_now)
            per_pass = float(np.sum(self.cycles * phi * grows))
            if per_pass == 0.0:
                break
            later = onset[(phi > 0) & (onset > psi_now)]
            limit = min(later.min(initial=np.inf), top)
            bulk = max(0, min(math.floor((limit - psi_now) / per_pass) - 1, self.repeat - passes))
            if bulk:
                self._fill(out, psi, psi_now, n_now, grows, bulk)
                psi_now, n_now, passes = psi_now + bulk * per_pass, n_now + bulk * self.period, \
                    passes + bulk
                continue
            grows = np.zeros(len(phi), bool)  # one pass, the onset checked at each block start
            acc = psi_now
            for i in range(len(phi)):
                grows[i] = phi[i] > 0 and onset[i] <= acc
                acc += self.cycles[i] * phi[i] * grows[i]
            self._fill(out, psi, psi_now, n_now, grows, 1)
            psi_now, n_now, passes = acc, n_now + self.period, passes + 1
        return out

    def _fill(self, out, psi, psi0, n0, grows, passes):
        """N of the targets psi in (psi0, psi0 + passes x the pass gain], ``grows`` fixed."""
        gain = self.cycles * self.rate_factor * grows
        cum = np.cumsum(gain)
        per_pass = cum[-1]
        sel = (psi > psi0) & (psi <= psi0 + passes * per_pass * (1 + 1e-15))
        local = psi[sel] - psi0
        k = np.minimum(np.ceil(local / per_pass) - 1, passes - 1)
        rest = local - k * per_pass
        j = np.minimum(np.searchsorted(cum, rest, side="left"), len(cum) - 1)
        before = cum[j] - gain[j]
        rate = np.where(gain[j] > 0, self.rate_factor[j], np.inf)
        out[sel] = n0 + k * self.period + self.edges[j] + (rest - before) / rate

    def as_dict(self) -> dict:
        """Every field, arrays and scalars (for the results file)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data):
        """The spectrum of ``as_dict`` (extra keys ignored)."""
        return cls(**{f.name: data[f.name] for f in fields(cls)})
