"""The spectrum's cycles of a tip's life: block by block, how many cycles of a spectrum give
a tip the crack growth of a number of reference 0 -> max cycles (docs/spectra.md).

Block i of n_i cycles adds phi_i n_i reference cycles (``Spectrum.rate_factor``, Eq. 15-16
at the block's level and stress ratio) while its dK_eff is above the threshold.
"""

import math

import numpy as np


def cycles_to(spectrum, psi, onset=None) -> np.ndarray:
    """Cycles of a ``Spectrum`` in which one tip accumulates ``psi`` reference cycles.

    psi (ascending, >= 0) is N of the reference cycle at the same crack length,
    integral da / (C (K/K_ref)^M); block i adds phi_i n_i to it when, at the block's start,
    psi >= onset[i] (the psi at which its dK_eff reaches dK_th; -inf: from the start,
    inf: never). NaN where psi is not reached (arrest, or the end of the spectrum).
    Whole passes with an unchanging set of growing blocks are taken at once.
    """
    psi = np.asarray(psi, float)
    phi = spectrum.rate_factor
    onset = np.full(len(phi), -np.inf) if onset is None else np.asarray(onset, float)
    out = np.where(psi <= 0.0, 0.0, np.nan)
    top = psi.max(initial=0.0)
    psi_now, n_now, passes = 0.0, 0.0, 0
    while psi_now < top and passes < spectrum.repeat:
        grows = (phi > 0) & (onset <= psi_now)
        per_pass = float(np.sum(spectrum.cycles * phi * grows))
        if per_pass == 0.0:
            break
        later = onset[(phi > 0) & (onset > psi_now)]
        limit = min(later.min(initial=np.inf), top)
        bulk = max(0, min(math.floor((limit - psi_now) / per_pass) - 1, spectrum.repeat - passes))
        if bulk:
            _fill(spectrum, out, psi, psi_now, n_now, grows, bulk)
            psi_now, n_now, passes = psi_now + bulk * per_pass, n_now + bulk * spectrum.period, \
                passes + bulk
            continue
        grows = np.zeros(len(phi), bool)  # one pass, the onset checked at each block start
        acc = psi_now
        for i in range(len(phi)):
            grows[i] = phi[i] > 0 and onset[i] <= acc
            acc += spectrum.cycles[i] * phi[i] * grows[i]
        _fill(spectrum, out, psi, psi_now, n_now, grows, 1)
        psi_now, n_now, passes = acc, n_now + spectrum.period, passes + 1
    return out

def _fill(spectrum, out, psi, psi0, n0, grows, passes):
    """N of the targets psi in (psi0, psi0 + passes x the pass gain], ``grows`` fixed."""
    gain = spectrum.cycles * spectrum.rate_factor * grows
    cum = np.cumsum(gain)
    per_pass = cum[-1]
    sel = (psi > psi0) & (psi <= psi0 + passes * per_pass * (1 + 1e-15))
    local = psi[sel] - psi0
    k = np.minimum(np.ceil(local / per_pass) - 1, passes - 1)
    rest = local - k * per_pass
    j = np.minimum(np.searchsorted(cum, rest, side="left"), len(cum) - 1)
    before = cum[j] - gain[j]
    rate = np.where(gain[j] > 0, spectrum.rate_factor[j], np.inf)
    out[sel] = n0 + k * spectrum.period + spectrum.edges[j] + (rest - before) / rate
