"""The lattice's own energy release rate from compliance jumps (no fatigue).

Breaking one contact per tip at a time under the constant load, the structure releases
dU = F d(delta_bar) / 2 (Clapeyron, load control; F the resultant load and delta_bar its
work-conjugate displacement), so the energy release rate over those contacts is
G = dU / (w sum of their l_c), the discrete form of G = F^2/(2w) dC/da, l_c being each
contact's extension length (its facet projected on the tip's crack direction; d on the square
lattice). It is compared with the LEFM K^2/E (Eq. 17) at the crack length of the contact's
middle, a + l_c/2.
"""

from dataclasses import dataclass

import numpy as np

from demfat.cracks import extension_length


@dataclass(frozen=True)
class ComplianceCurve:
    """Energy release rate of each broken contact along the given paths."""

    a_mid: np.ndarray  #: crack length at the middle of each broken contact, m
    g: np.ndarray  #: energy release rate per tip, J/m^2
    delta_bar: np.ndarray  #: displacement measure before the first and after each break, m
    a_break: np.ndarray  #: crack length before the first break and after each, m
    length: np.ndarray  #: l_c of each broken contact (mean of the tips), m


def break_sequence(solver, specimen, paths, a_start=None, on_break=None) -> ComplianceCurve:
    """Break contacts ``paths[tip][j]`` for j = 0, 1, ..., all tips together, with exact solves.

    ``a_start`` is the crack length of each tip before the first break (default the
    specimen's a0); crack lengths are means of the tips. ``on_break(done, total)`` is called
    after each break (progress).
    """
    paths = np.asarray(paths, np.int64)
    n_tips, n_steps = paths.shape
    ell = np.array([extension_length(specimen.packing, paths[k], specimen.directions[k])
                    for k in range(n_tips)]).reshape(n_tips, n_steps)
    a = np.broadcast_to(np.asarray(specimen.a0 if a_start is None else a_start, float),
                        n_tips)
    edges = a[:, None] + np.concatenate([np.zeros((n_tips, 1)), np.cumsum(ell, 1)], 1)
    dbar = [solver.delta_bar()]
    solver.expect(paths.T.ravel())
    for j in range(n_steps):
        solver.set_damage(paths[:, j], 1.0)
        solver.commit()
        dbar.append(solver.delta_bar())
        if on_break is not None:
            on_break(j + 1, n_steps)
    dbar = np.array(dbar)
    released = 0.5 * specimen.total_load * np.diff(dbar)
    g = released / (specimen.thickness * ell.sum(0))
    a_mid = (edges[:, :-1] + 0.5 * ell).mean(0)
    return ComplianceCurve(a_mid, g, dbar, edges.mean(0), ell.mean(0))
