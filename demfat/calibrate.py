"""`demfat calibrate`: Paris parameters C (and M) fitted to measured crack growth a(N).

The equilibrium of the lattice is linear, so along a crack path its energy release rate G(a)
does not depend on C or M. One model run gives the path; breaking its contacts one after
another (exact solves, as `demfat compare compliance` does) gives the G of every contact, and
the consistent scheme of Sec. 3.2 crosses contact j at that constant G in
l_c,j / (C (sqrt(G_j E)/K_ref)^M) cycles (Eq. 16), l_c,j its extension length. So

    N(a; C, M) = N0 + sum over the contacts up to a of l_c,j / (C (sqrt(G_j E)/K_ref)^M),

linear inside each contact, with N - N0 exactly proportional to 1/C. The cycle count of a
test is exact and its crack length is measured, so the fit minimises the relative misfit of a
at the measured cycle counts, sum_i (a(N_i)/a_i - 1)^2.
"""

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w

from demfat.errors import InputError
from demfat.files import writable_folder, write_text

FITS = {"C": ("C",), "C,M": ("C", "M"), "M,C": ("C", "M")}


@dataclass
class Calibration:
    """Fitted Paris parameters and how well the model then matches the points."""

    fit: tuple
    c: float
    m: float
    c_start: float
    m_start: float
    n_cycles: np.ndarray  #: measured cycle counts
    a: np.ndarray  #: measured crack lengths, m
    a_model: np.ndarray  #: the model's crack length at n_cycles with the fitted parameters
    path: Path | None = None  #: the calibrated case file

    @property
    def misfit(self) -> float:
        """Root mean square of a_model / a_measured - 1."""
        return float(np.sqrt(np.mean((self.a_model / self.a - 1) ** 2)))

    @property
    def max_misfit(self) -> float:
        return float(np.max(np.abs(self.a_model / self.a - 1)))


def read_measurements(path):
    """Measured (N, a) points (SI, one header line allowed): at least 3, N strictly
    increasing, a > 0. InputError (one line) otherwise."""
    from demfat.plotting import read_points

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such data file")
    points = read_points(path)
    if len(points) < 3:
        raise InputError(f"{path}: {len(points)} data point(s); at least 3 (N, a) points are "
                         "needed to fit the Paris law")
    n, a = points[:, 0], points[:, 1]
    if not np.all(np.isfinite(points)):
        raise InputError(f"{path}: N and a must be finite numbers")
    bad = np.flatnonzero(np.diff(n) <= 0)
    if len(bad):
        raise InputError(f"{path}: N must increase from point to point; point {bad[0] + 2} has "
                         f"N = {n[bad[0] + 1]:g} after N = {n[bad[0]]:g}")
    if np.any(a <= 0):
        raise InputError(f"{path}: crack lengths a must be positive (m)")
    return points


@dataclass
class GrowthModel:
    """The lattice's N(a) law along one crack path: G per contact and where contacts start."""

    g: np.ndarray  #: J/m^2, per contact
    a_break: np.ndarray  #: crack length at the contact boundaries, m
    a_start: float  #: the initial crack a0 (+ a_c0), m
    length: np.ndarray  #: l_c per contact, m
    modulus: float
    k_ref: float
    n_start: float

    def cycles(self, a, c, m):
        """N at crack lengths ``a`` for Paris parameters C, M."""
        return np.interp(a, self.a_break, self.boundaries(c, m))

    def crack(self, n_cycles, c, m):
        """Crack length at cycle counts ``n_cycles`` (N is piecewise linear in a, so is a(N))."""
        return np.interp(n_cycles, self.boundaries(c, m), self.a_break)

    def boundaries(self, c, m):
        """N at the contact boundaries a_break, with N = N0 at the initial crack."""
        from demfat.compare import contact_cycles

        n = contact_cycles(self.g, self.length, self.modulus, c, m, self.k_ref)
        return self.n_start + n - np.interp(self.a_start, self.a_break, n)


def growth_model(case, a_max=None) -> GrowthModel:
    """Run the case once (in memory) for its crack path, then break that path contact by
    contact for G. ``a_max`` (m) stops the run once the crack is that long."""
    import dataclasses

    from demfat.compliance import break_sequence
    from demfat.fatigue import run_fatigue
    from demfat.simulation import build_specimen, fatigue_settings, intact_delta_bar
    from demfat.solvers import make_solver

    specimen = build_specimen(case)
    if specimen.n_tips != 1:
        raise InputError(f"{case.source}: calibration needs a single crack tip (the beam); "
                         f"this specimen has {specimen.n_tips}")
    settings = fatigue_settings(case)
    if a_max is not None:
        a_rel = min((a_max + 1.5 * specimen.packing.mean_diameter) / specimen.ref_length,
                    settings.a_rel_max)
        settings = dataclasses.replace(settings, a_rel_max=a_rel)
    solver = make_solver("implicit", specimen)
    outcome = run_fatigue(specimen, solver, settings, intact_delta_bar(solver, specimen))
    if outcome.status != "complete":
        raise InputError(f"{case.source}: the model run did not complete: {outcome.stop_reason}")
    paths = outcome.crack_paths
    n = min(len(p) for p in paths)
    if n < 1:
        raise InputError(f"{case.source}: the model run broke no contact")
    curve = break_sequence(make_solver("implicit", specimen), specimen,
                           np.array([p[:n] for p in paths]))
    a_c0 = outcome.initial_tip.get("a_c", 0.0)
    return GrowthModel(curve.g, curve.a_break, float(specimen.a0[0]) + a_c0, curve.length,
                       case.material.E, case.paris.K_ref, case.fatigue.N0)


def calibrate(case, data_path, fit="C", output=None) -> Calibration:
    """Fit the Paris parameters of ``case`` to the points of ``data_path`` and write the
    calibrated case (default: <case>_calibrated.toml beside the case file)."""
    from scipy.optimize import least_squares

    if fit not in FITS:
        raise InputError(f"--fit: expected C or C,M, got {fit!r}")
    names = FITS[fit]
    points = read_measurements(data_path)
    n_meas, a = points[:, 0], points[:, 1]
    a0 = case.specimen.crack_length
    below = np.flatnonzero(a < a0)
    if len(below):
        i = below[0]
        raise InputError(f"{data_path}: data row {i + 1}: a = {a[i]:g} m lies below the "
                         f"initial crack a0 = {a0:g} m of {case.source}; measured crack lengths "
                         "start at a0")
    path = calibrated_path(case, output)
    writable_folder(path.parent, "calibrated case")
    model = growth_model(case, a_max=float(a.max()))
    a_hi = model.a_break[-1]
    beyond = np.flatnonzero(a > a_hi + 1e-12)
    if len(beyond):
        i = beyond[0]
        raise InputError(f"{data_path}: point {i + 1}: a = {a[i]:g} m lies beyond the model's "
                         f"crack path ({a_hi:g} m at the case's a_rel_max)")
    c0, m0 = case.paris.C, case.paris.M

    def residuals(x):
        m = x[1] if len(x) > 1 else m0
        return model.crack(n_meas, math.exp(x[0]), m) / a - 1.0

    # Start C from N - N0 = S(a)/C exactly (the median over the points past N0).
    later = n_meas > model.n_start
    if not later.any():
        raise InputError(f"{data_path}: every point lies at or before N0 = {model.n_start:g}; "
                         "nothing to fit")
    s = model.cycles(a[later], 1.0, m0) - model.n_start
    x0 = [math.log(float(np.median(s / (n_meas[later] - model.n_start))))]
    x0 += [m0] if "M" in names else []
    sol = least_squares(residuals, x0, x_scale=[1.0] + ([0.1 * m0] if "M" in names else []),
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)
    c_fit = math.exp(sol.x[0])
    m_fit = float(sol.x[1]) if "M" in names else m0
    result = Calibration(names, c_fit, m_fit, c0, m0, n_meas, a,
                         model.crack(n_meas, c_fit, m_fit))
    result.path = write_calibrated(case, c_fit, m_fit, path, data_path)
    return result


def write_calibrated(case, c, m, output=None, data_path=None) -> Path:
    """The case with the fitted C and M (tomli-w), named <name>_calibrated."""
    data = tomllib.loads(case.text)
    data.setdefault("paris", {})
    data["paris"]["C"] = float(c)
    data["paris"]["M"] = float(m)
    info = data.setdefault("case", {})
    info["name"] = f"{info.get('name', 'case')}_calibrated"
    note = f"Paris C, M fitted by demfat calibrate to {data_path}" if data_path else ""
    info["description"] = (info.get("description", "") + ("; " if info.get("description") else "")
                           + note)
    data.get("output", {}).pop("path", None)
    return write_text(calibrated_path(case, output), tomli_w.dumps(data))


def calibrated_path(case, output=None) -> Path:
    """``output``, or <case>_calibrated.toml beside the case file."""
    source = Path(case.source)
    return Path(output) if output is not None else source.with_name(
        f"{source.stem}_calibrated.toml")
