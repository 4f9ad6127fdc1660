"""DEM results beside the LEFM theory (Eq. 15-20) and beside the lattice's own compliance.

``compare_theory`` answers "how far is the run from the theory": N and delta0/delta of the DEM
and of Eq. 15-20 at a/b = 0.3, 0.4, ... up to the run's final crack.

``compare_compliance`` splits that gap. Along the crack path the run recorded, the contacts are
broken one after another with exact solves (no fatigue); each break gives the lattice's energy
release rate from the compliance jump, and integrating the Paris law (Eq. 16) over it gives the
model's own LEFM prediction. DEM - compliance is then the error of the Sec. 3.2 integration
alone, compliance - theory the error of the discretisation.
"""

from dataclasses import dataclass, field

import numpy as np

from demfat.case import parse_case
from demfat.compliance import break_sequence
from demfat.errors import InputError
from demfat.results import Result, write_group
from demfat.theory import plate_theory

#: Crack lengths a/b of the comparison tables.
A_REL_GRID = np.round(np.arange(0.3, 0.951, 0.1), 10)


@dataclass
class Row:
    a_rel: float
    n_dem: float
    n_ref: float
    ratio_dem: float
    ratio_ref: float

    @property
    def dn_rel(self):
        return self.n_dem / self.n_ref - 1

    @property
    def dratio(self):
        return self.ratio_dem - self.ratio_ref

    @property
    def dratio_rel(self):
        return self.ratio_dem / self.ratio_ref - 1

    def as_dict(self):
        return dict(a_rel=self.a_rel, N_dem=self.n_dem, N_ref=self.n_ref, dN_rel=self.dn_rel,
                    ratio_dem=self.ratio_dem, ratio_ref=self.ratio_ref, dratio=self.dratio)


@dataclass
class Comparison:
    """DEM against a reference (theory or compliance) for one result."""

    name: str
    path: str
    reference: str  #: "theory" or "compliance"
    rows: list = field(default_factory=list)

    @property
    def max_dn(self):
        return max((abs(r.dn_rel) for r in self.rows), default=float("nan"))

    @property
    def max_dratio(self):
        return max((abs(r.dratio) for r in self.rows), default=float("nan"))

    def worst_relative(self):
        """Largest relative difference of N or of the ratio (for --tolerance)."""
        return max((max(abs(r.dn_rel), abs(r.dratio_rel)) for r in self.rows), default=0.0)

    def as_dict(self):
        return dict(name=self.name, path=self.path, reference=self.reference,
                    rows=[r.as_dict() for r in self.rows],
                    summary=dict(max_abs_dN_rel=self.max_dn, max_abs_dratio=self.max_dratio))


def result_case(result: Result):
    return parse_case(result.resolved_toml, f"{result.path}:/input/resolved_toml")


def _require_plate(result, case):
    if case.specimen.kind != "plate":
        raise InputError(f"{result.path}: no theory for specimen kind "
                         f"'{case.specimen.kind}' yet")


def theory_curve(result: Result):
    """Eq. 15-20 for the case of a result, from a0 to just past its final crack length."""
    case = result_case(result)
    _require_plate(result, case)
    sp, pa = case.specimen, case.paris
    b = sp.width / 2
    a_end = min(max(result.history["a"][-1], sp.crack_length + 1e-9) * 1.02, 0.99 * b)
    return plate_theory(b, sp.height, case.loading.sigma, case.material.E, sp.crack_length,
                        a_end, pa.C, pa.M, pa.K_ref)


def _grid(result):
    a_rel = result.history["a_rel"]
    return [float(x) for x in A_REL_GRID if a_rel[0] < x <= a_rel[-1] + 1e-12]


def _dem_at(result, x):
    h = result.history
    return float(np.interp(x, h["a_rel"], h["N"])), float(np.interp(x, h["a_rel"],
                                                                      h["delta_ratio"]))


def compare_theory(result: Result, write=True) -> Comparison:
    """The table of DEM against Eq. 15-20; writes /theory/* into the result if ``write``."""
    th = theory_curve(result)
    comp = Comparison(result.name, str(result.path), "theory")
    for x in _grid(result):
        n_dem, r_dem = _dem_at(result, x)
        comp.rows.append(Row(x, n_dem, float(th.n_at(x)), r_dem, float(th.delta_ratio_at(x))))
    if write:
        write_group(result.path, "theory", {
            "N": (th.n_cycles, "cycles", "N(a) of Eq. 15 with K of Eq. 17"),
            "a": (th.a, "m", "crack length"),
            "a_rel": (th.a_rel, "1", "a / b"),
            "delta_bar": (th.delta_bar, "m", "delta_bar of Eq. 20 integrated from a = 0"),
            "delta_ratio": (th.delta_ratio, "1", "h sigma / E / delta_bar"),
        }, attrs=dict(formula="Eq. 15-20 (double-edge-cracked plate, Tada's K)",
                      delta_bar_uncracked=th.delta_bar_uncracked))
    return comp


@dataclass
class ComplianceCurve:
    """The model's own LEFM: G per broken contact and the Paris integral over it."""

    a_mid: np.ndarray  #: m
    g: np.ndarray  #: J/m^2 per tip
    g_loop: np.ndarray  #: the Sec. 3.2 loop's G of the same contacts (a_c-weighted mean)
    a_break: np.ndarray  #: crack length before the first break and after each, m
    ratio_break: np.ndarray  #: delta0/delta at a_break
    a: np.ndarray  #: crack length at the contact boundaries, m
    n_cycles: np.ndarray  #: N(a) from the Paris law over the per-contact G (linear between)
    ref_length: float

    def n_at(self, a_rel):
        return np.interp(a_rel * self.ref_length, self.a, self.n_cycles)

    def ratio_at(self, a_rel):
        return np.interp(a_rel * self.ref_length, self.a_break, self.ratio_break)


def _loop_g(result, contacts):
    """a_c-weighted mean of the loop's G over each contact of tip 0's path."""
    h = result.history
    tip_contact, g, a_c = h["tip_contact"][:, 0], h["tip_G"][:, 0], h["tip_a_c"][:, 0]
    out = np.full(len(contacts), np.nan)
    for j, c in enumerate(contacts):
        rows = np.flatnonzero(tip_contact == c)
        rows = rows[rows > 0]
        if len(rows) < 2:
            continue
        da = np.diff(np.concatenate([[0.0], a_c[rows]]))
        out[j] = np.sum(g[rows] * da) / np.sum(da)
    return out


def compliance_curve(result: Result) -> ComplianceCurve:
    """Break the run's recorded crack path contact by contact; G and the Paris integral."""
    from demfat.simulation import build_specimen
    from demfat.solvers import make_solver

    case = result_case(result)
    specimen = build_specimen(case)
    paths = result.crack_paths
    n = min((len(p) for p in paths), default=0)
    if n < 2:
        raise InputError(f"{result.path}: the run broke fewer than 2 contacts per tip; "
                         "nothing to compare with the compliance")
    paths = np.array([p[:n] for p in paths])
    solver = make_solver(case.solver.kind, specimen)
    curve = break_sequence(solver, specimen, paths)
    d, b = specimen.diameter, specimen.ref_length
    pa, e = case.paris, case.material.E
    # Paris law (Eq. 16) over the lattice: while contact j breaks its G is constant (the
    # energy released is linear in a_c, Eq. 10-12 with the contact's constant p), so the crack
    # crosses it in d / (C (sqrt(G_j E)/K_ref)^M) cycles, at a constant rate.
    rate = pa.C * (curve.g * e / pa.K_ref**2) ** (pa.M / 2)
    a_break = specimen.a0 + d * np.arange(0, n + 1)
    n_cycles = np.concatenate([[0.0], np.cumsum(d / rate)])
    dbar0 = result.lattice_attrs["delta_bar_intact"]
    return ComplianceCurve(curve.a_mid, curve.g, _loop_g(result, paths[0]), a_break,
                           dbar0 / curve.delta_bar, a_break, n_cycles, b)


def compare_compliance(result: Result, write=True):
    """DEM against the compliance prediction, and the compliance against the theory."""
    cc = compliance_curve(result)
    th = theory_curve(result) if result_case(result).specimen.kind == "plate" else None
    dem = Comparison(result.name, str(result.path), "compliance")
    disc = Comparison(result.name, str(result.path), "theory (compliance as DEM)")
    a_max = min(result.history["a_rel"][-1], cc.a[-1] / cc.ref_length)
    for x in [x for x in _grid(result) if x <= a_max + 1e-12]:
        n_dem, r_dem = _dem_at(result, x)
        n_c, r_c = float(cc.n_at(x)), float(cc.ratio_at(x))
        dem.rows.append(Row(x, n_dem, n_c, r_dem, r_c))
        if th is not None:
            disc.rows.append(Row(x, n_c, float(th.n_at(x)), r_c, float(th.delta_ratio_at(x))))
    if write:
        write_group(result.path, "compliance", {
            "a_mid": (cc.a_mid, "m", "crack length at the middle of each broken contact"),
            "G": (cc.g, "J/m^2", "energy release rate per tip from the compliance jump"),
            "G_loop": (cc.g_loop, "J/m^2", "Sec. 3.2 loop's G of the same contact "
                                           "(a_c-weighted mean, tip 0)"),
            "a": (cc.a, "m", "crack length at the contact boundaries"),
            "N": (cc.n_cycles, "cycles", "N(a): Paris law (Eq. 16), each contact crossed at "
                                         "its own constant G"),
            "a_break": (cc.a_break, "m", "crack length before the first and after each break"),
            "delta_ratio": (cc.ratio_break, "1", "delta0/delta at a_break"),
        }, attrs=dict(method="contacts of the recorded path broken one by one, exact solves"))
    return cc, dem, disc

