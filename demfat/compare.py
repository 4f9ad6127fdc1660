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
from demfat.damage import paris_rate
from demfat.errors import InputError
from demfat.results import Result, write_group
from demfat.spectrum import Spectrum
from demfat.theory import beam_k, beam_theory, plate_theory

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
    ref_name: str = "b"  #: a is normalised by b (plate) or H (beam)
    notes: list = field(default_factory=list)  #: lines printed under the table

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
                    rows=[r.as_dict() for r in self.rows], notes=self.notes,
                    summary=dict(max_abs_dN_rel=self.max_dn, max_abs_dratio=self.max_dratio))


def result_case(result: Result):
    return parse_case(result.resolved_toml, f"{result.path}:/input/resolved_toml")


def beam_dimensions(result: Result):
    """The beam's effective depth and span as built (after any rounding of the packing), m."""
    la = result.lattice_attrs
    return la["effective_depth"], la["effective_span"]


def result_spectrum(result: Result):
    """The loading spectrum a result was run under (/input/spectrum), None for 0 -> max."""
    return None if result.spectrum is None else Spectrum.from_dict(result.spectrum)


def theory_curve(result: Result, spectrum=None):
    """The LEFM prediction for the case of a result, from a0 to just past its final crack
    length: Eq. 15-20 (plate), or the beam's Guinea et al. K with the Paris integration and
    the compliance-based deflection on top of the lattice's intact deflection; under the
    result's loading spectrum, or ``spectrum`` when given."""
    from demfat.specimens import k_solution

    spectrum = result_spectrum(result) if spectrum is None else spectrum
    case = result_case(result)
    sp, pa = case.specimen, case.paris
    if sp.kind == "polygon":
        return None
    ref = case.ref_length
    a_end = min(max(result.history["a"][-1], sp.crack_length + 1e-9) * 1.02, 0.99 * ref)
    if k_solution(case):
        return _specimen_theory(result, case, a_end, spectrum)
    if case.is_beam:
        depth, span = beam_dimensions(result)
        return beam_theory(depth, span, sp.thickness, case.loading.force, case.material.E,
                           sp.crack_length, a_end, pa.C, pa.M,
                           result.lattice_attrs["delta_bar_intact"], pa.K_ref,
                           case.fatigue.N0, spectrum=spectrum)
    return plate_theory(ref, sp.height, case.loading.sigma, case.material.E, sp.crack_length,
                        a_end, pa.C, pa.M, pa.K_ref, n_start=case.fatigue.N0,
                        spectrum=spectrum)


def spectrum_notes(result: Result, th) -> list:
    """Lines on the spectrum under the theory table: its blocks and the equivalent constant
    amplitude s_eq (docs/spectra.md) with the theory's N at it, for reference."""
    spectrum = result_spectrum(result)
    if spectrum is None:
        return []
    s_eq, ref, name = spectrum.equivalent_level, result.spectrum["reference_load"], _ref_name(result)
    lines = [f"spectrum: {len(spectrum.cycles)} blocks, {spectrum.period:g} cycles per pass, "
             + ("until failure" if spectrum.repeat == np.inf else f"{spectrum.repeat:g} passes"),
             f"equivalent constant amplitude (R = 0): s_eq = {s_eq:.6g} x the reference load "
             f"= {s_eq * ref:.6g}"]
    if len(th.a):
        a_end = th.a_rel[-1]
        ref_curve = theory_curve(result, Spectrum.constant(0.0, spectrum.paris_m))
        n_eq = th.n_start + (float(ref_curve.n_at(a_end)) - th.n_start) / (s_eq ** spectrum.paris_m)
        lines.append(f"theory N at a/{name} = {a_end:.3f}: {float(th.n_at(a_end)):.6g} under "
                     f"the spectrum, {n_eq:.6g} at s_eq")
    return lines


def _specimen_theory(result, case, a_end, spectrum=None):
    """Paris integration of the SENT, M(T) or C(T) K solution (demfat.specimens), the
    displacement from the energy balance on top of the lattice's intact value (C(T): from the
    run's own delta_bar at a0, its K not holding down to a = 0)."""
    from demfat.specimens import stress_intensity
    from demfat.theory import paris_theory

    sp, pa, h = case.specimen, case.paris, result.history
    dbar0 = result.lattice_attrs["delta_bar_intact"]
    n_tips = 2 if sp.kind == "mt" else 1
    force = case.loading.force if sp.kind == "ct" else case.loading.sigma * sp.width * \
        sp.thickness
    start = float(h["delta_bar"][0]) if sp.kind == "ct" else None
    return paris_theory(lambda a: stress_intensity(case, a), sp.crack_length, a_end,
                        case.ref_length, n_tips, sp.thickness, force, case.material.E, pa.C,
                        pa.M, dbar0, pa.K_ref, case.fatigue.N0, delta_bar_a0=start,
                        spectrum=spectrum)


def formula_g(result, a):
    """K^2/E of the LEFM formula of a result's case at crack lengths ``a`` (m), J/m^2; NaN
    where the case has none (a polygon)."""
    from demfat.specimens import k_solution, stress_intensity

    case = result_case(result)
    sp = case.specimen
    if sp.kind == "polygon":
        return np.full(np.shape(a), np.nan)
    if k_solution(case):
        k = stress_intensity(case, a)
    elif case.is_beam:
        depth, span = beam_dimensions(result)
        k = beam_k(a, depth, span, sp.thickness, case.loading.force)
    else:
        from demfat.theory import plate_k

        k = plate_k(a, case.ref_length, case.loading.sigma)
    return k**2 / case.material.E


def _ref_name(result):
    """What a is divided by in the tables' a/... column."""
    name = result_case(result).a_rel_name
    return {"2a/W": "(W/2)"}.get(name, name.split("/", 1)[1])


def _grid(result):
    a_rel = result.history["a_rel"]
    return [float(x) for x in A_REL_GRID if a_rel[0] < x <= a_rel[-1] + 1e-12]


def _dem_at(result, x):
    h = result.history
    return float(np.interp(x, h["a_rel"], h["N"])), float(np.interp(x, h["a_rel"],
                                                                      h["delta_ratio"]))


def compare_theory(result: Result, write=True) -> Comparison:
    """The table of DEM against Eq. 15-20; writes /theory/* into the result if ``write``."""
    from demfat.specimens import K_SOLUTIONS, k_solution, validity_note

    th = theory_curve(result)
    case = result_case(result)
    if th is None:
        raise InputError(f"{result.path}: a {case.specimen.kind} specimen has no LEFM K "
                         "solution; compare it with `demfat compare compliance`")
    comp = Comparison(result.name, str(result.path), "theory", ref_name=_ref_name(result))
    note = validity_note(case, float(result.history["a_rel"][0]),
                         float(result.history["a_rel"][-1]))
    for x in _grid(result):
        n_dem, r_dem = _dem_at(result, x)
        comp.rows.append(Row(x, n_dem, float(th.n_at(x)), r_dem, float(th.delta_ratio_at(x))))
    comp.notes = ([note] if note else []) + spectrum_notes(result, th)
    if write:
        if k_solution(case):
            k_name, ref, u_name = K_SOLUTIONS[k_solution(case)][2], _ref_name(result), \
                "F d(delta_bar) = 2 n w G da"
            formula = f"{k_name}, Paris law (Eq. 15)" + (f"; {note}" if note else "")
        elif case.is_beam:
            k_name, ref, u_name = "Guinea et al. (1998)", "H", "w G da = F du / 2"
            formula = ("three-point-bend beam, K of Guinea, Pastor, Planas and Elices (1998) "
                       "for the span/depth ratio; uncracked delta_bar = the lattice's intact "
                       "value")
        else:
            k_name, ref, u_name = "Eq. 17", "b", "Eq. 20"
            formula = "Eq. 15-20 (double-edge-cracked plate, Tada's K)"
        result.stamp = write_group(result.path, "theory", {
            "N": (th.n_cycles, "cycles", f"N(a) of Eq. 15 with K of {k_name}"),
            "a": (th.a, "m", "crack length"),
            "a_rel": (th.a_rel, "1", f"a / {ref}"),
            "delta_bar": (th.delta_bar, "m", f"delta_bar of {u_name} integrated from a = 0"),
            "delta_ratio": (th.delta_ratio, "1", "uncracked delta_bar / delta_bar"),
        }, attrs=dict(formula=formula, delta_bar_uncracked=th.delta_bar_uncracked),
            expect=result.stamp)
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
    g_formula: np.ndarray = None  #: K^2/E of the LEFM formula at a_mid, J/m^2
    #: Under a spectrum: (spectrum, onset of each block, N0, reference cycles at ``a``); the
    #: reference cycles are linear in a inside a contact, the spectrum's cycles are not.
    spectrum: tuple = None

    def n_at(self, a_rel):
        if self.spectrum is None:
            return np.interp(a_rel * self.ref_length, self.a, self.n_cycles)
        spectrum, onset, n0, psi = self.spectrum
        return n0 + _spectrum_cycles(spectrum, onset,
                                     np.interp(a_rel * self.ref_length, self.a, psi))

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


def contact_cycles(g, length, modulus, c, m, k_ref):
    """N at the contact boundaries (0 at the first) when contact j, of extension length l_c,j,
    is crossed at its constant G_j: l_c,j / (C (sqrt(G_j E)/K_ref)^M) cycles (Eq. 16)."""
    rate = paris_rate(np.asarray(g, float), modulus, c, m, k_ref)
    return np.concatenate([[0.0], np.cumsum(np.asarray(length, float) / rate)])


def compliance_curve(result: Result, on_break=None) -> ComplianceCurve:
    """Break the run's recorded crack path contact by contact; G and the Paris integral
    (``on_break(done, total)`` after each break)."""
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
    curve = break_sequence(solver, specimen, paths, on_break=on_break)
    b = specimen.ref_length
    pa, e = case.paris, case.material.E
    # Paris law (Eq. 16) over the lattice: while contact j breaks its G is constant (the
    # energy released is linear in a_c, Eq. 10-12 with the contact's constant p), so the crack
    # crosses it in l_c / (C (sqrt(G_j E)/K_ref)^M) cycles, at a constant rate.
    a_break = curve.a_break
    n_cycles = contact_cycles(curve.g, curve.length, e, pa.C, pa.M, pa.K_ref)
    # N0 at the run's initial crack (a partly cracked first contact: the rest of it).
    a_start = float(result.history["a"][0])
    psi = n_cycles - np.interp(a_start, a_break, n_cycles)
    spectrum, n0 = result_spectrum(result), case.fatigue.N0
    if spectrum is not None:
        spectrum = (spectrum, spectrum_onset(spectrum, psi, curve.g * e), n0, psi)
        n_cycles = n0 + _spectrum_cycles(*spectrum[:2], psi)
    else:
        n_cycles = n0 + psi
    dbar0 = result.lattice_attrs["delta_bar_intact"]
    return ComplianceCurve(curve.a_mid, curve.g, _loop_g(result, paths[0]), a_break,
                           dbar0 / curve.delta_bar, a_break, n_cycles, b,
                           formula_g(result, curve.a_mid), spectrum)


def spectrum_onset(spectrum, psi, g_modulus):
    """Reference cycles (0 at the run's start) from which each block grows, contact j being
    crossed at the constant K_j = sqrt(G_j E) (``g_modulus`` = G_j E, ``psi`` at the contact
    boundaries): the first contact with s_i g_i K_j >= dK_th (inf: none)."""
    k = np.sqrt(np.asarray(g_modulus, float))
    onset = np.full(len(spectrum.cycles), np.inf)
    for i, scale in enumerate(spectrum.level * spectrum.range_factor):
        above = np.flatnonzero((scale * k > 0) & (scale * k >= spectrum.threshold))
        if len(above):
            onset[i] = -np.inf if above[0] == 0 else max(psi[above[0]], 0.0)
    return onset


def _spectrum_cycles(spectrum, onset, psi):
    """Spectrum cycles of the reference cycles ``psi`` (Spectrum.cycles_to); a point before
    the run's start (a partly cracked first contact) is placed at the mean rate."""
    psi = np.asarray(psi, float)
    return np.where(psi < 0, psi / spectrum.mean_rate_factor,
                    spectrum.cycles_to(np.maximum(psi, 0.0), onset))


def tips_in_step(history) -> bool:
    """Whether every tip moved to its next contact at the same rows (a symmetric lattice
    plate): only then do the paths break contact j of every tip together."""
    contact = np.asarray(history["tip_contact"])
    moved = contact[1:] != contact[:-1]
    return bool(np.all(moved.all(axis=1) == moved.any(axis=1)))


def compare_compliance(result: Result, write=True, on_break=None):
    """DEM against the compliance prediction, and the compliance against the theory. A run
    with [[crack]] cracks, or whose tips moved at different N (a random packing), is checked
    bond by bond in the order it broke them (``demfat.pathcompliance``). ``on_break(done,
    total)`` is called after each break (progress)."""
    if result_case(result).cracks or not tips_in_step(result.history):
        from demfat.pathcompliance import compare_ordered

        return compare_ordered(result, write, on_break)
    cc = compliance_curve(result, on_break)
    th = theory_curve(result)
    ref = _ref_name(result)
    dem = Comparison(result.name, str(result.path), "compliance", ref_name=ref)
    disc = Comparison(result.name, str(result.path), "theory (compliance as DEM)", ref_name=ref)
    a_max = min(result.history["a_rel"][-1], cc.a[-1] / cc.ref_length)
    for x in [x for x in _grid(result) if x <= a_max + 1e-12]:
        n_dem, r_dem = _dem_at(result, x)
        n_c, r_c = float(cc.n_at(x)), float(cc.ratio_at(x))
        dem.rows.append(Row(x, n_dem, n_c, r_dem, r_c))
        if th is not None:
            disc.rows.append(Row(x, n_c, float(th.n_at(x)), r_c, float(th.delta_ratio_at(x))))
    if write:
        result.stamp = write_group(result.path, "compliance", {
            "a_mid": (cc.a_mid, "m", "crack length at the middle of each broken contact"),
            "G": (cc.g, "J/m^2", "energy release rate per tip from the compliance jump"),
            "G_loop": (cc.g_loop, "J/m^2", "Sec. 3.2 loop's G of the same contact "
                                           "(a_c-weighted mean, tip 0)"),
            "a": (cc.a, "m", "crack length at the contact boundaries"),
            "N": (cc.n_cycles, "cycles", "N(a): Paris law (Eq. 16), each contact crossed at "
                                         "its own constant G"),
            "a_break": (cc.a_break, "m", "crack length before the first and after each break"),
            "delta_ratio": (cc.ratio_break, "1", "delta0/delta at a_break"),
            "G_formula": (cc.g_formula, "J/m^2", "K^2/E of the LEFM formula at a_mid"),
        }, attrs=dict(method="contacts of the recorded path broken one by one, exact solves"),
            expect=result.stamp)
    return cc, dem, disc



#: Range of a/b or a/H of the energy-release-rate table (the beam's acceptance range).
G_TABLE_RANGE = (0.2, 0.6)


def g_table(cc: ComplianceCurve, rows=12):
    """(a/ref at the contact's middle, G lattice, G formula, ratio) of the broken contacts with
    a_mid/ref in G_TABLE_RANGE: all of them, or ``rows`` evenly spread ones (always the first
    and the last, and the extreme ratios)."""
    x = cc.a_mid / cc.ref_length
    inside = np.flatnonzero((x >= G_TABLE_RANGE[0]) & (x <= G_TABLE_RANGE[1]) &
                            np.isfinite(cc.g_formula))
    if len(inside) > rows:
        ratio = cc.g[inside] / cc.g_formula[inside]
        keep = set(np.linspace(0, len(inside) - 1, rows).round().astype(int))
        keep |= {int(np.argmin(ratio)), int(np.argmax(ratio))}
        inside = inside[sorted(keep)]
    return [(float(x[j]), float(cc.g[j]), float(cc.g_formula[j]),
             float(cc.g[j] / cc.g_formula[j])) for j in inside]
