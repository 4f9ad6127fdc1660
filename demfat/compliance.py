"""The lattice's own energy release rate from compliance jumps (no fatigue).

Breaking one contact per tip at a time under the constant load, the structure releases
dU = F d(delta_bar) / 2 (Clapeyron, load control; F the resultant load and delta_bar its
work-conjugate displacement), so each tip's energy release rate over that contact is
G = dU / (n_tips w d), the discrete form of G = F^2/(2w) dC/da. It is compared with the LEFM
K^2/E (Eq. 17) at the crack length of the contact's middle, a + d/2.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ComplianceCurve:
    """Energy release rate of each broken contact along the given paths."""

    a_mid: np.ndarray  #: crack length at the middle of each broken contact, m
    g: np.ndarray  #: energy release rate per tip, J/m^2
    delta_bar: np.ndarray  #: displacement measure before the first and after each break, m


def break_sequence(solver, specimen, paths, a_start=None) -> ComplianceCurve:
    """Break contacts ``paths[tip][j]`` for j = 0, 1, ..., all tips together, with exact solves.

    ``a_start`` is the crack length before the first break (default the specimen's a0).
    """
    paths = np.asarray(paths, np.int64)
    n_tips, n_steps = paths.shape
    d, w = specimen.diameter, specimen.thickness
    a = specimen.a0 if a_start is None else a_start
    dbar = [solver.delta_bar()]
    for j in range(n_steps):
        solver.set_damage(paths[:, j], 1.0)
        solver.commit()
        dbar.append(solver.delta_bar())
    dbar = np.array(dbar)
    released = 0.5 * specimen.total_load * np.diff(dbar)
    g = released / (n_tips * w * d)
    a_mid = a + d * (np.arange(n_steps) + 0.5)
    return ComplianceCurve(a_mid, g, dbar)
