"""The fatigue loop under a loading spectrum (docs/spectra.md): the block a step runs in.

The tips' state stays that of the reference load. Each step runs inside one block i of the
spectrum (``demfat.spectrum.Spectrum``): its rate factor phi_i multiplies C of Eq. 16, and the
step ends at the block's boundary at the latest. A tip whose dK_eff = s_i g(R_i) sqrt(G E) is
below dK_th does not grow in that step (it keeps its damage, p and G); a block in which no tip
grows is passed in one history row. The run stops with "arrest" when no tip grows in any block,
"unstable fracture" when s_i sqrt(G E) reaches K_c, and at the spectrum's last cycle.
"""

import numpy as np

from demfat.damage import paper_rates


class SpectrumStop(Exception):
    """The loading spectrum ends the run: arrest, unstable fracture or its last cycle."""


class Blocks:
    """The current block of the spectrum: its index, C times its rate factor, the tips that
    grow in it (indices) and its end (absolute N)."""

    def __init__(self, spectrum, settings):
        self.spectrum, self.s = spectrum, settings
        self.block, self.paris_c, self.boundary = 0, settings.paris_c, np.inf
        self.growing = None  #: indices of the tips that grow in the current block

    def row(self):
        """(block, load level) of the history row of the current step."""
        return self.block, float(self.spectrum.level[self.block])

    def dn_cap(self, n_cycles):
        """Largest cycle increment of the next step: to N_max and to the block's end."""
        return min(self.s.n_max, self.boundary) - n_cycles

    def tip_k(self, t):
        """K = sqrt(G E) of every tip under the reference load from the G the next step will
        use (Eq. 16; the paper scheme's G from Sec. 3.2 b-c of the last two states), Pa m^0.5."""
        s = self.s
        if s.scheme == "consistent":
            g = np.where(t.fresh, t.g_init, t.g_secant)
        else:
            g = paper_rates(t.prev_delta, t.prev_force, t.delta, t.force, t.k0, t.da_c, t.a_c,
                            t.stale != 0.0, t.p, t.g, t.sp.thickness, t.ell, s.modulus,
                            s.paris_c, s.paris_m, s.k_ref)[1]
        return np.sqrt(np.maximum(g, 0.0) * s.modulus)

    def enter(self, t):
        """Set the block of the next step from N of the tips' state ``t``; True when a tip
        grows in it. Raises SpectrumStop on the spectrum's end, unstable fracture or arrest."""
        sp, s = self.spectrum, self.s
        n = t.n_cycles - s.n_start
        if n >= sp.end - 1e-9 * max(1.0, sp.end):
            raise SpectrumStop(f"end of the loading spectrum ({sp.repeat:g} passes, "
                               f"{sp.end:g} cycles)")
        self.block = i = sp.block_at(n)
        k_tip = self.tip_k(t)
        unstable = sp.unstable(k_tip, i)
        if unstable.any():
            k = int(np.argmax(unstable))
            raise SpectrumStop(f"unstable fracture: K_max = {sp.level[i] * k_tip[k]:.4g} Pa "
                               f"m^0.5 at tip {k} reaches K_c = {sp.toughness:.4g} (block {i})")
        grow = sp.growing(k_tip, i)
        if not grow.any() and sp.arrested(k_tip):
            raise SpectrumStop("arrest: dK_eff of every tip is below dK_th = "
                               f"{sp.threshold:.4g} Pa m^0.5 in every block (reference K = "
                               + ", ".join(f"{k:.4g}" for k in k_tip) + " Pa m^0.5)")
        self.growing = np.flatnonzero(grow)
        self.paris_c = s.paris_c * sp.rate_factor[i]
        self.boundary = s.n_start + sp.next_boundary(n)
        return bool(grow.any())

    def pass_block(self, t):
        """No tip grows: N goes to the block's end (or N_max) in one step; returns dN."""
        n_end = min(self.s.n_max, self.boundary)
        dn = n_end - t.n_cycles
        t.counters[0] = n_end  # on the boundary exactly
        t.counters[1] += 1
        return dn

    def spread(self, t, d_new, da_c, lands=None, p=None, g=None):
        """Full per-tip arrays from a step of the growing tips: the others keep D, p and G and
        do not extend. Returns (p, g, D, da_c) (p, g None: not given) and the landings."""
        k, n = self.growing, len(t.tips)
        full_d, full_da, full_lands = t.D.copy(), np.zeros(n), np.zeros(n, np.bool_)
        full_d[k], full_da[k] = d_new, da_c
        if lands is not None:
            full_lands[k] = lands
        full_p = full_g = None
        if p is not None:
            full_p, full_g = t.p.copy(), t.g.copy()
            full_p[k], full_g[k] = p, g
        return full_p, full_g, full_d, full_da, full_lands

    def after_step(self, t):
        """Tips that did not grow saw only the others' change (stale); N at a block boundary
        within round-off is put on it, so that boundaries do not drift."""
        if len(self.growing) < len(t.tips):
            t.stale = 1.0
            t.stale[self.growing] = 0.0
        b = self.boundary
        if t.n_cycles >= b - 1e-9 * max(1.0, b):
            t.counters[0] = b
