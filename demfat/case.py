"""Case files: TOML read into frozen dataclasses (SI units), checked before any computing.

A case file has ``schema_version = 1`` and the tables [case], [specimen], [packing],
[material], [paris], [loading], [fatigue], [solver] and [output]. Every key is declared once,
below, with its type, unit, default and admissible range; that declaration drives the parsing,
the error messages, the defaults written back into results, and the reference in the README.
Every problem is reported as one ``CaseError`` line naming the file and the key.
"""

import dataclasses
import difflib
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from demfat.errors import InputError

SCHEMA_VERSION = 1
REQUIRED = dataclasses.MISSING
#: Peak memory of a run per particle (bytes), measured on the plate with the implicit solver:
#: 3.1 GiB at 256,000 particles and 12.9 GiB at 1,024,000 (the sparse factor's fill grows a
#: little faster than n), with a margin.
BYTES_PER_PARTICLE = 14_000


def max_particles() -> int:
    """Largest lattice this machine's memory holds: 60 % of physical RAM at
    ``BYTES_PER_PARTICLE`` (16 GiB assumed where the size cannot be read). The margin is for
    the factorisation's growing work arrays and whatever else runs: 1.02 million particles
    (54 % of 24 GiB) ran, 1.6 million did not."""
    try:
        ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        ram = 16 * 2**30
    return int(0.6 * ram / BYTES_PER_PARTICLE)


def _check_size(source, d, n, area):
    limit = max_particles()
    if n > limit:
        raise CaseError(f"{source}: [packing] diameter = {d:g} m gives {n:,} particles; this "
                        f"machine's memory holds about {limit:,} (diameter >= "
                        f"{math.sqrt(area / limit):.3g} m)")


class CaseError(InputError):
    """A case file that cannot be run, with the file and the key it concerns."""


#: Specimen kinds; keys marked with ``kinds`` belong to those kinds only.
SPECIMEN_KINDS = ("plate", "beam")


def param(doc, units="", default=REQUIRED, kind=float, gt=None, ge=None, lt=None, le=None,
          choices=None, kinds=None, default_doc=None):
    """A case key: its documentation, unit, default (REQUIRED if none) and admissible range.

    ``kinds`` (specimen kinds) restricts the key to those specimens: it is refused for the
    others, and required only for them. Such a field holds None when it does not apply.
    ``default_doc`` describes a default computed from other keys (the field then holds None).
    """
    meta = dict(doc=doc, units=units, kind=kind, gt=gt, ge=ge, lt=lt, le=le, choices=choices,
                kinds=kinds, required=default is REQUIRED, default_doc=default_doc)
    if kinds is not None:
        return field(default=None if default is REQUIRED else default, metadata=meta)
    if default is REQUIRED:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True, kw_only=True)
class CaseInfo:
    name: str = param("case name; the default result is outputs/<name>.h5", kind=str)
    description: str = param("free text", default="", kind=str)


PLATE, BEAM = ("plate",), ("beam",)


@dataclass(frozen=True, kw_only=True)
class SpecimenSpec:
    kind: str = param("specimen type", kind=str, choices=SPECIMEN_KINDS)
    width: float = param("plate width 2b", "m", gt=0, kinds=PLATE)
    height: float = param("plate height h", "m", gt=0, kinds=PLATE)
    depth: float = param("beam depth H", "m", gt=0, kinds=BEAM)
    span: float = param("beam span S, support to support", "m", gt=0, kinds=BEAM)
    length: float = param("beam total length L, with the overhang beyond the supports", "m",
                          gt=0, kinds=BEAM)
    thickness: float = param("out-of-plane thickness w", "m", gt=0)
    crack_length: float = param("initial crack length a0 (plate: of each edge crack; beam: "
                                "from the bottom at mid-span)", "m", ge=0)
    crack_edges: str = param("edges with an initial crack", default="double", kind=str,
                             choices=("double",), kinds=PLATE)
    platen_width: float = param("beam: width of the loading platen at the top centre; the load "
                                "is shared by the top particles under it", "m", default=None,
                                gt=0, kinds=BEAM, default_doc="2 d")
    initial_p: float = param("beam: p of Eq. 13 that sets the damage of the partly cracked tip "
                             "contact from a_c0 = a0 - n d (the paper: 2.85); omitted: measured "
                             "on the model", "", default=None, gt=-1, kinds=BEAM,
                             default_doc="measured")


@dataclass(frozen=True, kw_only=True)
class PackingSpec:
    kind: str = param("particle arrangement", default="square", kind=str, choices=("square",))
    diameter: float = param("particle diameter d", "m", gt=0)


@dataclass(frozen=True, kw_only=True)
class MaterialSpec:
    E: float = param("Young's modulus E", "Pa", gt=0)
    kn: float | None = param("intact normal contact stiffness k_n0 (default E * thickness)",
                             "N/m", default=None, gt=0)
    ks: float | None = param("intact shear contact stiffness k_s0 (default E * thickness)",
                             "N/m", default=None, gt=0)
    density: float = param("particle density (explicit solver without density scaling)",
                           "kg/m^3", default=2500.0, gt=0)


@dataclass(frozen=True, kw_only=True)
class ParisSpec:
    C: float = param("Paris coefficient C of da/dN = C (sqrt(G E) / K_ref)^M (Eq. 16)",
                     "m/cycle", gt=0)
    M: float = param("Paris exponent M", "", gt=0)
    K_ref: float = param("reference stress intensity K_ref", "Pa m^0.5", default=1.0, gt=0)


@dataclass(frozen=True, kw_only=True)
class LoadingSpec:
    sigma: float = param("plate: maximum stress of the 0 -> sigma cycle", "Pa", gt=0,
                         kinds=PLATE)
    force: float = param("beam: maximum force F of the 0 -> F cycle at mid-span", "N", gt=0,
                         kinds=BEAM)


@dataclass(frozen=True, kw_only=True)
class FatigueSpec:
    scheme: str = param("integration of Sec. 3.2: 'consistent' (Eq. 13 exactly, G corrected) "
                        "or 'paper' (Eq. 14 increments, as written)", default="consistent",
                        kind=str, choices=("consistent", "paper"))
    step_control: str = param("'adaptive' (local error below rtol, steps at most dD_max) or "
                              "'fixed' (every step dD = dD_max)", default="adaptive", kind=str,
                              choices=("adaptive", "fixed"))
    rtol: float = param("adaptive step control: relative local error per step", default=1e-3,
                        gt=0, le=0.5)
    dD_max: float | None = param("largest damage increment of a tip per step (default 0.2 "
                                 "adaptive, 1e-3 fixed)", default=None, gt=0, le=1)
    D1: float = param("damage imposed to start each tip contact (Sec. 3.2)", default=1e-4,
                      gt=0, lt=1)
    a_rel_max: float = param("stop when a/b (plate) or a/H (beam) reaches this", default=0.8,
                             gt=0, lt=1)
    N0: float = param("cycle count at the initial crack (the beam of Sec. 4.2 starts at 10)",
                      "cycles", default=0.0, ge=0)
    N_max: float = param("stop when N reaches this", "cycles", default=math.inf, gt=0)
    max_steps: int = param("stop after this many steps", default=10_000_000, kind=int, gt=0)

    @property
    def step_cap(self) -> float:
        """dD_max with its default: 0.2 for adaptive control, 1e-3 for fixed steps."""
        if self.dD_max is not None:
            return self.dD_max
        return 0.2 if self.step_control == "adaptive" else 1e-3


@dataclass(frozen=True, kw_only=True)
class SolverSpec:
    kind: str = param("quasi-static solver: 'implicit' (exact, sparse LU) or 'explicit' "
                      "(dynamic relaxation)", default="implicit", kind=str,
                      choices=("implicit", "explicit"))
    density_scaling: bool = param("explicit: masses chosen so that a unit time step is stable",
                                  default=True, kind=bool)
    damping: str = param("explicit: 'adaptive' (critical for the slowest mode, rigid-body "
                         "motions balanced), 'local' (PFC, coefficient alpha) or 'viscous' (the "
                         "paper's c = 0.141 sqrt(k_n m))", default="adaptive", kind=str,
                         choices=("adaptive", "local", "viscous"))
    alpha: float = param("explicit: local damping coefficient", default=0.7, ge=0, lt=1)
    tolerance: float = param("explicit: unbalanced-force ratio at equilibrium", default=1e-10,
                             gt=0, lt=1)
    ratio: str = param("explicit: 'mean' or 'max' unbalanced force over the mean contact force",
                       default="mean", kind=str, choices=("mean", "max"))
    max_sweeps: int = param("explicit: sweeps allowed for one equilibrium", default=10_000_000,
                            kind=int, gt=0)
    safety: float = param("explicit: fraction of the critical time step", default=0.8, gt=0,
                          le=1)
    threads: int = param("explicit: threads of the sweep (one block per thread, at least "
                         "2,048 contacts each)", default=1, kind=int, ge=1)


@dataclass(frozen=True, kw_only=True)
class OutputSpec:
    path: str = param("result file (relative paths from the working directory); default "
                      "outputs/<case name>.h5", default="", kind=str)


SECTIONS = {
    "case": CaseInfo, "specimen": SpecimenSpec, "packing": PackingSpec,
    "material": MaterialSpec, "paris": ParisSpec, "loading": LoadingSpec,
    "fatigue": FatigueSpec, "solver": SolverSpec, "output": OutputSpec,
}
OPTIONAL_SECTIONS = {"fatigue", "solver", "output"}


@dataclass(frozen=True)
class Case:
    """A checked case, every quantity in SI units."""

    case: CaseInfo
    specimen: SpecimenSpec
    packing: PackingSpec
    material: MaterialSpec
    paris: ParisSpec
    loading: LoadingSpec
    fatigue: FatigueSpec
    solver: SolverSpec
    output: OutputSpec
    source: str = ""  #: the file it was read from
    text: str = ""  #: the TOML text as given

    @property
    def kn(self) -> float:
        return self.material.kn if self.material.kn is not None else (
            self.material.E * self.specimen.thickness)

    @property
    def ks(self) -> float:
        return self.material.ks if self.material.ks is not None else (
            self.material.E * self.specimen.thickness)

    @property
    def output_path(self) -> Path:
        return Path(self.output.path or f"outputs/{self.case.name}.h5")

    @property
    def is_beam(self) -> bool:
        return self.specimen.kind == "beam"

    @property
    def platen_width(self) -> float | None:
        """Beam: the loading platen's width with its default 2 d."""
        if not self.is_beam:
            return None
        w = self.specimen.platen_width
        return 2 * self.packing.diameter if w is None else w

    @property
    def ref_length(self) -> float:
        """Length that normalises a: b = width/2 (plate) or the effective depth H (beam), m."""
        if self.is_beam:
            return round(self.specimen.depth / self.packing.diameter) * self.packing.diameter
        return self.specimen.width / 2

    @property
    def a0_rel(self) -> float:
        return self.specimen.crack_length / self.ref_length

    @property
    def n_particles(self) -> int:
        sp, d = self.specimen, self.packing.diameter
        if self.is_beam:
            return round(sp.depth / d) * 2 * round(sp.length / (2 * d))
        return round(sp.width / d) * round(sp.height / d)

    def resolved(self) -> dict:
        """The case with every default filled in, as a TOML-ready dict (only the keys of the
        case's specimen kind; an initial_p to be measured is left out)."""
        out = {"schema_version": SCHEMA_VERSION}
        for name in SECTIONS:
            section = {}
            for f in dataclasses.fields(getattr(self, name)):
                kinds = f.metadata["kinds"]
                if kinds is not None and self.specimen.kind not in kinds:
                    continue
                value = getattr(getattr(self, name), f.name)
                if name == "specimen" and f.name == "platen_width":
                    value = self.platen_width
                if value is None and name == "specimen" and f.name == "initial_p":
                    continue
                if name == "material" and value is None:
                    value = self.kn if f.name == "kn" else self.ks
                if name == "fatigue" and f.name == "dD_max":
                    value = self.fatigue.step_cap
                if name == "output" and f.name == "path" and not value:
                    value = str(self.output_path)
                section[f.name] = value
            out[name] = section
        return out

    def resolved_toml(self) -> str:
        return tomli_w.dumps(self.resolved())


def _kind_name(kind):
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false"}[kind]


def _check_value(where, f, value):
    meta = f.metadata
    kind = meta["kind"]
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)) if kind is float \
        else (isinstance(value, int) and not isinstance(value, bool)) if kind is int \
        else isinstance(value, bool) if kind is bool \
        else isinstance(value, str)
    if not ok:
        raise CaseError(f"{where}: expected {_kind_name(kind)}, got {value!r} "
                        f"({type(value).__name__})")
    if kind is float:
        value = float(value)
        if math.isnan(value):
            raise CaseError(f"{where}: expected a number, got nan")
    if meta["choices"] and value not in meta["choices"]:
        options = ", ".join(repr(c) for c in meta["choices"])
        raise CaseError(f"{where}: expected one of {options}, got {value!r}")
    unit = f" {meta['units']}" if meta["units"] else ""
    for bound, test, word in (("gt", lambda v, b: v > b, ">"), ("ge", lambda v, b: v >= b, ">="),
                              ("lt", lambda v, b: v < b, "<"), ("le", lambda v, b: v <= b, "<=")):
        b = meta[bound]
        if b is not None and not test(value, b):
            raise CaseError(f"{where}: expected a value {word} {b:g}{unit}, got {value!r}")
    return value


def _suggest(key, valid):
    close = difflib.get_close_matches(key, valid, n=1, cutoff=0.5)
    if not close:
        lower = {v.lower(): v for v in valid}
        close = [lower[key.lower()]] if key.lower() in lower else []
    return f"; did you mean '{close[0]}'?" if close else f"; valid keys: {', '.join(valid)}"


def _section(source, name, cls, table, specimen_kind=None):
    """Check one table; keys restricted to other specimen kinds than ``specimen_kind`` are
    refused, naming the kinds they belong to."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    if not isinstance(table, dict):
        raise CaseError(f"{source}: [{name}] must be a table, got {table!r}")

    def applies(f):
        kinds = f.metadata["kinds"]
        return kinds is None or specimen_kind is None or specimen_kind in kinds

    valid = [k for k, f in fields.items() if applies(f)]
    for key in table:
        if key not in fields:
            raise CaseError(f"{source}: unknown key '{key}' in [{name}]{_suggest(key, valid)}")
        if not applies(fields[key]):
            owner = " or ".join(f"'{k}'" for k in fields[key].metadata["kinds"])
            raise CaseError(f"{source}: [{name}] {key}: not a key of a '{specimen_kind}' "
                            f"specimen (it belongs to kind {owner}); valid keys for "
                            f"'{specimen_kind}': {', '.join(valid)}")
    values = {}
    for key, f in fields.items():
        where = f"{source}: [{name}] {key}"
        if not applies(f):
            continue
        if key not in table:
            if f.default is REQUIRED or (f.metadata["kinds"] and f.metadata["required"]):
                unit = f" ({f.metadata['units']})" if f.metadata["units"] else ""
                raise CaseError(f"{where}: missing; expected {_kind_name(f.metadata['kind'])}"
                                f"{unit}: {f.metadata['doc']}")
            continue
        values[key] = _check_value(where, f, table[key])
    return cls(**values)


def _whole(source, key, value, d, what):
    """Number of particles spanned by ``value``; CaseError naming the nearest valid value."""
    n = value / d
    k = round(n)
    if abs(n - k) > 1e-6 * max(1.0, abs(n)) or (k == 0 and what != "crack"):
        nearest = max(k, 1) * d
        raise CaseError(f"{source}: {key} = {value:g} m is {n:.4g} particle diameters of "
                        f"{d:g} m; it must be a whole number: nearest valid value {nearest:g} m")
    return k


def _check_geometry(source, case):
    sp, d = case.specimen, case.packing.diameter
    n_cols = _whole(source, "[specimen] width", sp.width, d, "width")
    n_rows = _whole(source, "[specimen] height", sp.height, d, "height")
    n0 = _whole(source, "[specimen] crack_length", sp.crack_length, d, "crack")
    b = sp.width / 2
    _check_size(source, d, n_cols * n_rows, sp.width * sp.height)
    if n_rows < 2:
        raise CaseError(f"{source}: [specimen] height = {sp.height:g} m holds {n_rows} particle "
                        f"row(s); at least 2 are needed (height >= {2 * d:g} m)")
    if not sp.crack_length < b or 2 * n0 >= n_cols:
        raise CaseError(f"{source}: [specimen] crack_length = {sp.crack_length:g} m leaves no "
                        f"intact ligament; expected a0 < b = {b:g} m with at least one intact "
                        f"contact between the two cracks (a0 <= {(n_cols - 1) // 2 * d:g} m)")


def _check_limits(source, case):
    """Checks common to every specimen: the stop limit beyond a0 and a usable case name."""
    ref = "H" if case.is_beam else "b"
    if not case.fatigue.a_rel_max > case.a0_rel:
        raise CaseError(f"{source}: [fatigue] a_rel_max = {case.fatigue.a_rel_max:g} must exceed "
                        f"the initial a0/{ref} = {case.a0_rel:.4g}")
    if not re.fullmatch(r"[A-Za-z0-9_.+-]+", case.case.name):
        raise CaseError(f"{source}: [case] name = {case.case.name!r}: expected letters, digits "
                        "and _ . + - only (it names the result file)")


def _particles(source, key, value, d, minimum):
    """Nearest whole number of particles spanned by ``value`` (a beam rounds its dimensions
    and reports the effective ones); CaseError below ``minimum``."""
    n = int(round(value / d))
    if n < minimum:
        raise CaseError(f"{source}: [specimen] {key} = {value:g} m holds {n} particle "
                        f"diameter(s) of {d:g} m; at least {minimum} are needed ({key} >= "
                        f"{minimum * d:g} m)")
    return n


def _check_beam_geometry(source, case):
    sp, d = case.specimen, case.packing.diameter
    n_rows = _particles(source, "depth", sp.depth, d, 2)
    n_cols = 2 * _particles(source, "length", sp.length / 2, d, 1)
    n_span = _particles(source, "span", sp.span, d, 1)
    _check_size(source, d, n_cols * n_rows, sp.length * sp.depth)
    if not sp.span < n_cols * d:
        raise CaseError(f"{source}: [specimen] span = {sp.span:g} m: the supports must lie on "
                        f"the beam; expected span < length ({n_cols * d:g} m as whole "
                        "particles)")
    if not n_span >= 2 or not case.platen_width < sp.span:
        raise CaseError(f"{source}: [specimen] platen_width = {case.platen_width:g} m: expected "
                        f"a platen narrower than the span ({sp.span:g} m)")
    h = n_rows * d
    if not sp.crack_length <= h - d:
        raise CaseError(f"{source}: [specimen] crack_length = {sp.crack_length:g} m leaves no "
                        f"intact ligament; expected a0 <= H - d = {h - d:g} m")


def parse_case(text: str, source: str = "<case>") -> Case:
    """Check a case given as TOML text; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(f"{source}: TOML syntax error: {exc}") from None
    version = data.get("schema_version")
    if version is None:
        raise CaseError(f"{source}: schema_version: missing; expected schema_version = "
                        f"{SCHEMA_VERSION} at the top of the file")
    if version != SCHEMA_VERSION or isinstance(version, bool):
        raise CaseError(f"{source}: schema_version: expected {SCHEMA_VERSION}, got {version!r}")
    valid = ["schema_version", *SECTIONS]
    for key in data:
        if key not in valid:
            raise CaseError(f"{source}: unknown table or key '{key}'{_suggest(key, valid)}")
    parts = {}
    table = data.get("specimen")
    kind = table.get("kind") if isinstance(table, dict) else None
    kind = kind if kind in SPECIMEN_KINDS else None  # else [specimen] kind's own check fails
    for name, cls in SECTIONS.items():
        if name not in data and name not in OPTIONAL_SECTIONS:
            raise CaseError(f"{source}: [{name}]: missing table")
        parts[name] = _section(source, name, cls, data.get(name, {}), kind)
    case = Case(**parts, source=source, text=text)
    if case.is_beam:
        _check_beam_geometry(source, case)
    else:
        _check_geometry(source, case)
    _check_limits(source, case)
    return case


def load_case(path) -> Case:
    """Read and check a case file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CaseError(f"{path}: no such case file") from None
    except IsADirectoryError:
        raise CaseError(f"{path}: is a directory, expected a case file (.toml)") from None
    except UnicodeDecodeError as exc:
        raise CaseError(f"{path}: not a UTF-8 text file ({exc.reason})") from None
    except OSError as exc:
        raise CaseError(f"{path}: cannot read the case file ({exc.strerror})") from None
    return parse_case(text, str(path))


def reference_rows():
    """(table, key, type, unit, default, doc) of every key, for documentation."""
    rows = []
    for name, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            m = f.metadata
            if m["required"]:
                default = "required"
            elif m["default_doc"]:
                default = m["default_doc"]
            else:
                default = repr(f.default)
            rows.append((name, f.name, m["kind"].__name__, m["units"], default, m["doc"]))
    return rows
