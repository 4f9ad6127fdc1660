"""Measured load histories: a CSV file of (time, load) rainflow-counted into spectrum blocks.

The counting is ASTM E1049-85 (rainflow, section 5.4.4) as the ``rainflow`` package does it:
each counted cycle (full or half) has a range and a mean, so a peak
max = mean + range / 2, a trough min = mean - range / 2 and R = min / max. The counted cycles
are binned in the range-mean plane into ``classes`` x ``classes`` equal classes spanning the
counted ranges and means; each non-empty class is one block whose cycles are the class's
count and whose max and min are the count-weighted means of its cycles' (so the blocks keep
the count's total cycles exactly). The blocks come in the order in which rainflow extracts
the first cycle of each class; all cycles of a class are applied back to back. A cycle whose
max is not tensile (max <= 0) keeps its cycles at level 0: it adds to N without growth.
"""

from dataclasses import dataclass

import numpy as np

from demfat.csvfile import read_pairs
from demfat.errors import InputError

#: Classes per axis of the range-mean binning (the default of ``[loading] history_classes``).
CLASSES = 16


def read_history_csv(path):
    """(time, load) arrays of a CSV file: two numeric columns (one header line and lines
    starting with # allowed), time strictly increasing, at least 3 points; InputError naming
    the file and the line otherwise."""
    data, lines = read_pairs(path, "time, load", "load history file")
    back = np.flatnonzero(np.diff(data[:, 0]) <= 0)
    if len(back):
        i = back[0] + 1
        raise InputError(f"{path}: line {lines[i]}: time {data[i, 0]:g} does not increase "
                         f"(previous {data[i - 1, 0]:g}); expected strictly increasing time")
    if len(data) < 3:
        raise InputError(f"{path}: {len(data)} point(s); a load history needs at least 3 "
                         "lines time, load")
    return data[:, 0], data[:, 1]


@dataclass(frozen=True)
class CycleCount:
    """A rainflow count binned into blocks, in the load's own unit (N or Pa)."""

    range: np.ndarray  #: count-weighted mean range of each block
    mean: np.ndarray  #: count-weighted mean of each block
    cycles: np.ndarray  #: counted cycles of each block (half cycles count 0.5)
    extracted: int  #: number of cycles (full and half) rainflow extracted

    @property
    def peak(self) -> np.ndarray:
        return self.mean + 0.5 * self.range

    @property
    def trough(self) -> np.ndarray:
        return self.mean - 0.5 * self.range

    @property
    def ratio(self) -> np.ndarray:
        """R = min / max of each block; 0 where the max is not tensile (level 0 there)."""
        peak = self.peak
        return np.divide(self.trough, peak, out=np.zeros_like(peak), where=peak > 0)


def count_cycles(load, classes=CLASSES) -> CycleCount:
    """Rainflow count of a load sequence, binned into range-mean classes (module docstring)."""
    import rainflow

    cyc = np.array([c[:3] for c in rainflow.extract_cycles(np.asarray(load, float))],
                   float).reshape(-1, 3)
    if not len(cyc):
        return CycleCount(np.zeros(0), np.zeros(0), np.zeros(0), 0)
    rng, mean, count = cyc.T
    cls = _classes(rng, classes) * classes + _classes(mean, classes)
    _, first, inverse = np.unique(cls, return_index=True, return_inverse=True)
    block = np.argsort(np.argsort(first))[inverse]  # classes in the order of first extraction
    n = np.bincount(block, weights=count)
    return CycleCount(np.bincount(block, weights=count * rng) / n,
                      np.bincount(block, weights=count * mean) / n, n, len(cyc))


def _classes(values, classes):
    """Class index 0 .. classes - 1 of each value on equal classes spanning the values."""
    lo, hi = values.min(), values.max()
    if hi <= lo:
        return np.zeros(len(values), int)
    return np.minimum(((values - lo) / (hi - lo) * classes).astype(int), classes - 1)
