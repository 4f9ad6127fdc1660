"""The compliance check of a run whose tips broke their bonds at their own pace: the bonds of
the recorded paths broken one at a time in the order the run broke them (several tips
interleaved), G of each from the compliance jump, and the Paris law integrated per tip.

Breaking one bond under the constant load releases dU = F d(delta_bar) / 2 (Clapeyron, as in
``demfat.compliance``), so the bond's G = dU / (w l_c), l_c the extension length the run gave
it. Every tip shares N but crosses its own bonds at its own rate: tip k reaches the end of its
j-th bond after N_0 + sum_{i <= j} l_c,ki / (C (sqrt(G_ki E)/K_ref)^M) cycles (Eq. 16), each
bond crossed at its constant G (the bonds of the other tips broken as the run had them then).
"""

from dataclasses import dataclass

import numpy as np

from demfat.compare import contact_cycles


@dataclass(frozen=True)
class Break:
    """One bond broken by the run."""

    row: int  #: history row at which the bond reached D = 1
    tip: int
    contact: int
    length: float  #: l_c the run gave the bond, m


def break_order(history):
    """The run's broken bonds in the order it broke them (tips of one step in tip order),
    from the rows where a tip's contact changes; l_c is the jump of a0 + broken l_c."""
    contact = history["tip_contact"]
    base = history["tip_a"] - history["tip_a_c"]
    out = []
    for i in range(1, len(contact)):
        for k in np.flatnonzero(contact[i] != contact[i - 1]):
            out.append(Break(i - 1, int(k), int(contact[i - 1, k]),
                             float(base[i, k] - base[i - 1, k])))
    return out


def ordered_curve(solver, specimen, order, on_break=None):
    """G (J/m^2) of each bond of ``order`` broken one at a time under the constant load, and
    delta_bar (m) before the first break and after each; ``on_break(done, total)`` after each
    break (progress)."""
    dbar = [solver.delta_bar()]
    solver.expect(np.array([b.contact for b in order], np.int64))
    for j, b in enumerate(order):
        solver.set_damage(np.array([b.contact]), 1.0)
        solver.commit()
        dbar.append(solver.delta_bar())
        if on_break is not None:
            on_break(j + 1, len(order))
    dbar = np.array(dbar)
    lengths = np.array([b.length for b in order])
    g = 0.5 * specimen.total_load * np.diff(dbar) / (specimen.thickness * lengths)
    return g, dbar


def tip_cycles(order, g, modulus, c, m, k_ref, n0):
    """N at the end of each broken bond of ``order`` by the Paris law per tip (Eq. 16)."""
    out = np.empty(len(order))
    tips = np.array([b.tip for b in order], np.int64)
    lengths = np.array([b.length for b in order])
    for k in np.unique(tips):
        rows = np.flatnonzero(tips == k)
        out[rows] = n0 + contact_cycles(g[rows], lengths[rows], modulus, c, m, k_ref)[1:]
    return out


def _loop_g(history, order):
    """a_c-weighted mean of the loop's G over each bond of ``order``, on its own tip."""
    out = np.full(len(order), np.nan)
    for j, b in enumerate(order):
        rows = np.flatnonzero(history["tip_contact"][:, b.tip] == b.contact)
        rows = rows[rows > 0]
        if len(rows) < 2:
            continue
        a_c = history["tip_a_c"][rows, b.tip]
        da = np.diff(np.concatenate([[0.0], a_c]))
        out[j] = np.sum(history["tip_G"][rows, b.tip] * da) / np.sum(da)
    return out


def compare_ordered(result, write=True, on_break=None):
    """``compare compliance`` of a run with [[crack]] cracks or whose tips moved at different
    N: one row per broken bond, the run's N and delta ratio when the bond reached D = 1
    against the ordered compliance's (``on_break``: as in ``ordered_curve``)."""
    from demfat.compare import (Comparison, ComplianceCurve, Row, _ref_name, formula_g,
                                result_case)
    from demfat.errors import InputError
    from demfat.results import write_group
    from demfat.simulation import build_specimen
    from demfat.solvers import make_solver

    case = result_case(result)
    h = result.history
    order = break_order(h)
    if len(order) < 2:
        raise InputError(f"{result.path}: the run broke fewer than 2 bonds; nothing to "
                         "compare with the compliance")
    specimen = build_specimen(case)
    solver = make_solver(case.solver.kind, specimen)
    for k in range(specimen.n_tips):  # an initiated tip: its first bond, as the run chose it
        if specimen.initiation is not None and np.isfinite(specimen.initiation[k]).all():
            specimen.tips[k] = h["tip_contact"][0, k]
    g, dbar = ordered_curve(solver, specimen, order, on_break)
    pa = case.paris
    n_c = tip_cycles(order, g, case.material.E, pa.C, pa.M, pa.K_ref, float(h["N"][0]))
    rows = np.array([b.row for b in order])
    tips = np.array([b.tip for b in order])
    base = h["tip_a"] - h["tip_a_c"]
    lengths = np.array([b.length for b in order])
    a_start = base[rows, tips]
    a_end = a_start + lengths
    dbar0 = result.lattice_attrs["delta_bar_intact"]
    ref = specimen.ref_length
    cc = ComplianceCurve(a_start + 0.5 * lengths, g, _loop_g(h, order), a_end, dbar0 / dbar[1:],
                         a_end, n_c, ref, formula_g(result, a_start + 0.5 * lengths))
    dem = Comparison(result.name, str(result.path), "compliance (bonds in the run's order)",
                     ref_name=_ref_name(result))
    for j, b in enumerate(order):
        dem.rows.append(Row(float(a_end[j] / ref), float(h["N"][b.row]), float(n_c[j]),
                            float(h["delta_ratio"][b.row]), float(dbar0 / dbar[j + 1])))
    disc = Comparison(result.name, str(result.path), "theory (compliance as DEM)",
                      ref_name=_ref_name(result))
    if write:
        result.stamp = write_group(result.path, "compliance", {
            "tip": (tips, "index", "tip that broke each bond, in the run's order"),
            "contact": (np.array([b.contact for b in order]), "index", "bond broken"),
            "G": (g, "J/m^2", "energy release rate of each bond from its compliance jump"),
            "G_loop": (cc.g_loop, "J/m^2", "Sec. 3.2 loop's G of the same bond (a_c-weighted)"),
            "a": (a_end, "m", "crack length of the tip after the bond"),
            "N": (n_c, "cycles", "N at the end of the bond: Paris law (Eq. 16) per tip"),
            "N_dem": (h["N"][rows], "cycles", "the run's N when the bond reached D = 1"),
            "delta_ratio": (dbar0 / dbar[1:], "1", "delta0/delta after each break"),
        }, attrs=dict(method="bonds of the recorded paths broken one at a time in the run's "
                             "order, exact solves"), expect=result.stamp)
    return cc, dem, disc
