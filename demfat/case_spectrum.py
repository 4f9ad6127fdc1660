"""The loading spectrum of a case: its [[loading.block]] tables, its rainflow-counted
[loading] history or its constant amplitude, with the [paris] threshold and toughness
(docs/spectra.md)."""

import math

import numpy as np

from demfat.case import UNTIL_FAILURE, CaseError
from demfat.spectrum import Spectrum


def case_spectrum(case) -> Spectrum | None:
    """The spectrum (``Spectrum``) of [loading] and [paris], levels relative to the reference
    load; None for the paper's 0 -> max cycle. A history is read and rainflow-counted here."""
    lo, pa, ref = case.loading, case.paris, case.reference_load
    if lo.history:
        from demfat.loadhistory import count_cycles, read_history_csv

        count = count_cycles(read_history_csv(case.history_path)[1], lo.history_classes)
        if not np.any(count.range > 0):
            raise CaseError(f"{case.history_path}: no load cycle counted (the load never "
                            "changes); empty spectrum")
        cycles, peak, ratio = count.cycles, count.peak, count.ratio
    elif lo.block:
        cycles = [b.cycles for b in lo.block]
        peak = [b.max for b in lo.block]
        ratio = [lo.R if b.R is None else b.R for b in lo.block]
    elif (lo.R, pa.dK_th, pa.K_c, lo.repeat) == (0.0, 0.0, math.inf, UNTIL_FAILURE):
        return None
    else:
        cycles, peak, ratio = [1.0], [ref], [lo.R]
    repeat = math.inf if lo.repeat == UNTIL_FAILURE else float(lo.repeat)
    gamma = 1.0 if lo.walker_gamma is None else lo.walker_gamma
    return Spectrum(np.asarray(cycles, float), np.maximum(peak, 0.0) / ref, ratio, pa.M,
                    repeat, gamma, lo.R_negative == "counted", pa.dK_th, pa.K_c)
