"""Case files: TOML read into frozen dataclasses (SI units), checked before any computing.

A case file has ``schema_version = 1`` and the tables [case], [specimen], [packing],
[material], [paris], [loading], [fatigue], [solver] and [output]. Every key is declared once,
below, with its type, unit, default and admissible range; that declaration drives the
parsing, the error messages, the defaults written back into results, and
docs/case-reference.md (`demfat reference`). Every problem is reported as one ``CaseError``
line naming the file and the key. The case written back with its defaults is built in
``demfat.case_resolved``, its loading spectrum in ``demfat.case_spectrum``.
"""

import dataclasses
import difflib
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from demfat.errors import InputError
from demfat.files import TEMP_SUFFIX_MAX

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


#: Largest length of a specimen key, m: beyond any laboratory or structural specimen, and a
#: bound that keeps lengths / diameter far from overflow.
LENGTH_MAX = 1e3
#: Longest [case] name, bytes: the longest file derived from it, the temporary file of a
#: calibrated case's result "<name>_calibrated.h5.<pid>.<random>.partial", fits NAME_MAX = 255.
NAME_MAX = 255 - len("_calibrated.h5") - TEMP_SUFFIX_MAX

#: Specimen kinds; keys marked with ``kinds`` belong to those kinds only.
SPECIMEN_KINDS = ("plate", "beam", "mt", "ct", "polygon")


def param(doc, units="", default=REQUIRED, kind=float, gt=None, ge=None, lt=None, le=None,
          choices=None, kinds=None, default_doc=None, finite=True, check=None):
    """A case key: its documentation, unit, default (REQUIRED if none) and admissible range.

    A float key must be finite unless ``finite=False`` (then inf is admitted, e.g. "no
    limit"); the bounds ``gt``, ``ge``, ``lt``, ``le`` are the physically sensible range.

    ``kinds`` (specimen kinds) restricts the key to those specimens: it is refused for the
    others, and required only for them. Such a field holds None when it does not apply.
    ``default_doc`` describes a default computed from other keys (the field then holds None).
    ``check(where, value)`` replaces the type and range checks (its docstring states the
    admissible values); a dataclass ``kind`` is an array of tables, each checked as that
    dataclass.
    """
    meta = dict(doc=doc, units=units, kind=kind, gt=gt, ge=ge, lt=lt, le=le, choices=choices,
                kinds=kinds, required=default is REQUIRED, default_doc=default_doc,
                finite=finite and kind is float, check=check)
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
#: Specimens under a uniform stress sigma on top and bottom, and those with a width W.
TENSION, WIDE = ("plate", "mt"), ("plate", "mt", "ct")
#: Specimens with one straight initial crack of length crack_length.
CRACKED = ("plate", "beam", "mt", "ct")


@dataclass(frozen=True, kw_only=True)
class SpecimenSpec:
    kind: str = param("specimen type", kind=str, choices=SPECIMEN_KINDS)
    width: float = param("width: plate 2b (SENT: W), mt W, ct W (load line to back face; the "
                         "specimen is 1.25 W wide)", "m", gt=0, le=LENGTH_MAX, kinds=WIDE)
    height: float = param("plate and mt: height h", "m", gt=0, le=LENGTH_MAX, kinds=TENSION)
    depth: float = param("beam depth H", "m", gt=0, le=LENGTH_MAX, kinds=BEAM)
    span: float = param("beam span S, support to support", "m", gt=0, le=LENGTH_MAX,
                        kinds=BEAM)
    length: float = param("beam total length L, with the overhang beyond the supports", "m",
                          gt=0, le=LENGTH_MAX, kinds=BEAM)
    thickness: float = param("out-of-plane thickness w", "m", ge=1e-6, le=LENGTH_MAX)
    crack_length: float = param("initial crack length a0 (plate: of each edge crack; beam: "
                                "from the bottom at mid-span; mt: half-length a of the "
                                "central crack; ct: from the load line)", "m", ge=0,
                                le=LENGTH_MAX, kinds=CRACKED)
    crack_edges: str = param("plate: 'double' (DENT, both side edges) or 'single' (SENT, the "
                             "left edge)", default="double", kind=str,
                             choices=("double", "single"), kinds=PLATE)
    platen_width: float = param("beam: width of the loading platen at the top centre; the load "
                                "is shared by the top particles under it", "m", default=None,
                                gt=0, le=LENGTH_MAX, kinds=BEAM, default_doc="2 d")
    initial_p: float = param("beam: p of Eq. 13 that sets the damage of the partly cracked tip "
                             "contact from a_c0 = a0 - n d (the paper: 2.85); omitted: measured "
                             "on the model", "", default=None, gt=-1, le=1e6, kinds=BEAM,
                             default_doc="measured")
    outline: list = param("polygon: outline vertices [[x, y], ...] in order", "m",
                          kind=list, kinds=("polygon",))
    holes: list = param("polygon: holes, each a list of vertices [[x, y], ...]", "m",
                        default=(), kind=list, kinds=("polygon",), default_doc="none")
    cracks: list = param("polygon: initial cracks, each a segment [[x0, y0], [x1, y1]] from "
                         "its start to its tip", "m", kind=list, kinds=("polygon",))
    regions: dict = param("polygon: named boxes [x0, y0, x1, y1] (m) with a force = [F_x, "
                          "F_y] (N, shared by the particles inside) or fixed = ['x', 'y', "
                          "'theta'] (their dofs held); see docs/specimens.md", "", kind=dict,
                          kinds=("polygon",))
    ref_length: float = param("polygon: length that normalises a (a_rel = a / ref_length)",
                              "m", default=None, gt=0, le=LENGTH_MAX, kinds=("polygon",),
                              default_doc="outline width")


#: [packing] keys of random packings only.
RANDOM_KEYS = ("size_ratio", "seed", "gap_tolerance")


@dataclass(frozen=True, kw_only=True)
class PackingSpec:
    kind: str = param("particle arrangement: 'square' lattice, 'hex' (triangular) lattice or "
                      "'random' polydisperse discs (docs/packings.md)", default="square",
                      kind=str, choices=("square", "hex", "random"))
    diameter: float = param("particle diameter d (random: the mean diameter)", "m", ge=1e-6,
                            le=10.0)
    size_ratio: float = param("random: d_max/d_min, radii uniform between", default=1.5, ge=1,
                              le=10.0)
    seed: int = param("random: seed of the radii; the same seed gives the same packing",
                      default=0, kind=int, ge=0, le=2**63 - 1)
    gap_tolerance: float = param("random: largest gap bonded between two discs, as a fraction "
                                 "of the mean diameter", default=0.15, ge=0, lt=1)


@dataclass(frozen=True, kw_only=True)
class MaterialSpec:
    E: float = param("Young's modulus E (plane stress)", "Pa", ge=1e3, le=1e13)
    nu: float | None = param("plane-stress Poisson's ratio the bond stiffnesses are calibrated "
                             "to (square: 0 only; hex: 0 <= nu < 1/3; random: see "
                             "docs/packings.md); required for hex and random unless kn is "
                             "given", "", default=None, ge=-1, lt=0.5, default_doc="0 (square)")
    kn: float | None = param("intact normal contact stiffness k_n0 (default E * thickness)",
                             "N/m", default=None, ge=1e-3, le=1e16)
    ks: float | None = param("intact shear contact stiffness k_s0 (default E * thickness)",
                             "N/m", default=None, ge=1e-3, le=1e16)
    density: float = param("particle density (explicit solver without density scaling)",
                           "kg/m^3", default=2500.0, ge=1.0, le=1e5)


@dataclass(frozen=True, kw_only=True)
class ParisSpec:
    C: float = param("Paris coefficient C of da/dN = C (sqrt(G E) / K_ref)^M (Eq. 16)",
                     "m/cycle", gt=0, le=1.0)
    M: float = param("Paris exponent M", "", gt=0, le=100.0)
    K_ref: float = param("reference stress intensity K_ref", "Pa m^0.5", default=1.0, ge=1e-3,
                         le=1e12)
    dK_th: float = param("threshold: a tip whose dK_eff is below it does not grow (arrests)",
                         "Pa m^0.5", default=0.0, ge=0, le=1e9)
    K_c: float = param("toughness: K_max >= K_c at a tip stops the run (unstable fracture)",
                       "Pa m^0.5", default=math.inf, gt=0, finite=False)


def _repeat(where, value):
    """an integer >= 1 or 'until failure'"""
    if value == UNTIL_FAILURE or (isinstance(value, int) and not isinstance(value, bool)
                                  and value >= 1):
        return value
    raise CaseError(f"{where}: expected a positive integer or '{UNTIL_FAILURE}', got {value!r}")


UNTIL_FAILURE = "until failure"


@dataclass(frozen=True, kw_only=True)
class BlockSpec:
    cycles: int = param("cycles of the block", "cycles", kind=int, gt=0)
    max: float = param("peak load of the block: stress (plate) or force (beam)", "Pa or N",
                       gt=0, le=1e10)
    R: float | None = param("stress ratio K_min / K_max of the block", default=None, ge=-10,
                            lt=1, default_doc="[loading] R")


@dataclass(frozen=True, kw_only=True)
class LoadingSpec:
    sigma: float = param("plate, mt: maximum stress of the reference 0 -> sigma cycle (the "
                         "load the model is solved under)", "Pa", gt=0, le=1e10, kinds=TENSION)
    force: float = param("beam: maximum force F of the reference 0 -> F cycle at mid-span; "
                         "ct: the pin force P", "N", gt=0, le=1e9, kinds=("beam", "ct"))
    R: float = param("stress ratio K_min / K_max (docs/spectra.md)", default=0.0, ge=-10,
                     lt=1)
    walker_gamma: float | None = param("Walker exponent gamma: dK_eff = dK / (1 - R)^(1 - "
                                       "gamma); omitted: the plain Paris law in dK",
                                       default=None, gt=0, le=1, default_doc="none (1)")
    R_negative: str = param("R < 0: 'closed' (the compressive part closes the crack, dK = "
                            "K_max) or 'counted' (dK = (1 - R) K_max)", default="closed",
                            kind=str, choices=("closed", "counted"))
    repeat: int | str = param("passes through the blocks or the history: an integer or "
                              f"'{UNTIL_FAILURE}'", default=UNTIL_FAILURE, kind=str,
                              check=_repeat)
    history: str = param("measured load history, CSV of time, load (the unit of sigma or "
                         "force), relative to the case file; rainflow-counted into blocks",
                         default="", kind=str)
    history_classes: int = param("classes per axis of the history's range-mean binning",
                                 default=16, kind=int, gt=0, le=1000)
    block: tuple = param("[[loading.block]] tables: cycles, max, R", default=(),
                         kind=BlockSpec)


@dataclass(frozen=True, kw_only=True)
class FatigueSpec:
    scheme: str = param("integration of Sec. 3.2: 'consistent' (Eq. 13 exactly, G corrected) "
                        "or 'paper' (Eq. 14 increments, as written)", default="consistent",
                        kind=str, choices=("consistent", "paper"))
    step_control: str = param("'adaptive' (local error below rtol, steps at most dD_max) or "
                              "'fixed' (every step dD = dD_max)", default="adaptive", kind=str,
                              choices=("adaptive", "fixed"))
    rtol: float = param("adaptive step control: relative local error per step", default=1e-3,
                        ge=1e-9, le=0.5)
    dD_max: float | None = param("largest damage increment of a tip per step (default 0.2 "
                                 "adaptive, 1e-3 fixed)", default=None, ge=1e-9, le=1)
    D1: float = param("damage imposed to start each tip contact (Sec. 3.2)", default=1e-4,
                      ge=1e-8, lt=1)
    a_rel_max: float = param("stop when a/b (plate) or a/H (beam) reaches this (the mean "
                             "of the tips; above 1 only for [[crack]] cracks that overlap)",
                             default=0.8, gt=0, le=10)
    N0: float = param("cycle count at the initial crack (the beam of Sec. 4.2 starts at 10)",
                      "cycles", default=0.0, ge=0, le=1e15)
    N_max: float = param("stop when N reaches this (inf: no limit)", "cycles",
                         default=math.inf, gt=0, finite=False)
    max_steps: int = param("stop after this many steps", default=10_000_000, kind=int, gt=0,
                           le=10**12)
    tip_radius: float = param("radius of the next-tip search around a broken tip bond, in "
                              "mean particle diameters (Sec. 3.2: 4)", default=4.0, ge=1,
                              le=100)
    tip_rule: str = param("next tip: 'energy' (of the bonds in tension near the broken one, "
                          "the one whose break releases the most energy per unit crack "
                          "length) or 'force' (the largest tensile normal force, Sec. 3.2)",
                          default="energy", kind=str, choices=("energy", "force"))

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
                             ge=1e-14, lt=1)
    ratio: str = param("explicit: 'max' or 'mean' unbalanced force over the mean contact force",
                       default="max", kind=str, choices=("mean", "max"))
    max_sweeps: int = param("explicit: sweeps allowed for one equilibrium", default=10_000_000,
                            kind=int, gt=0, le=10**12)
    safety: float = param("explicit: fraction of the critical time step", default=0.8, gt=0,
                          le=1)
    threads: int = param("explicit: threads of the sweep (one block per thread, at least "
                         "2,048 contacts each)", default=1, kind=int, ge=1, le=256)


#: The [solver] keys of the explicit solver alone (their documentation says "explicit:"): an
#: implicit case's resolved form leaves them out, so that their defaults do not make two
#: implicit runs different cases.
EXPLICIT_KEYS = tuple(f.name for f in dataclasses.fields(SolverSpec)
                      if f.metadata["doc"].startswith("explicit:"))


@dataclass(frozen=True, kw_only=True)
class OutputSpec:
    path: str = param("result file (relative paths from the working directory); default "
                      "outputs/<case name>.h5", default="", kind=str)
    frames: int = param("store the full field (displacements, rotations, damage and forces of "
                        "every bond) every this many broken bonds and at the end; 0: none",
                        default=0, kind=int, ge=0)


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
    cracks: tuple = ()  #: the [[crack]] tables (demfat.crackspec.CrackSpec)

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
    def box(self) -> tuple:
        """(width, height) of the box the packing fills, m: the plate's and M(T)'s, C(T)'s
        1.25 W x 1.2 W of ASTM E647, the beam's length x depth, the polygon's bounding box."""
        sp = self.specimen
        if self.is_beam:
            return sp.length, sp.depth
        if sp.kind == "ct":
            return 1.25 * sp.width, 1.2 * sp.width
        if sp.kind == "polygon":
            xy = [v for v in sp.outline]
            xs, ys = [float(v[0]) for v in xy], [float(v[1]) for v in xy]
            return max(xs) - min(xs), max(ys) - min(ys)
        return sp.width, sp.height

    @property
    def ref_length(self) -> float:
        """Length that normalises a, m: b = width/2 (DENT plate), W (SENT plate, C(T)), W/2
        (M(T), a being the half-length, so a_rel = 2a/W), the effective depth H (beam), the
        polygon's ref_length (default the outline's width)."""
        sp = self.specimen
        if self.is_beam:
            return round(sp.depth / self.packing.diameter) * self.packing.diameter
        if sp.kind == "polygon":
            return sp.ref_length if sp.ref_length is not None else self.box[0]
        if sp.kind == "ct" or (sp.kind == "plate" and sp.crack_edges == "single"):
            return sp.width
        return sp.width / 2

    @property
    def a_rel_name(self) -> str:
        """How a / ref_length is named."""
        sp = self.specimen
        if sp.kind == "plate":
            return "a/W" if sp.crack_edges == "single" else "a/b"
        return {"beam": "a/H", "mt": "2a/W", "ct": "a/W"}.get(sp.kind, "a/L_ref")

    @property
    def reference_load(self) -> float:
        """The load the model is solved under: sigma (plate, Pa) or F (beam, N)."""
        return self.loading.force if self.is_beam else self.loading.sigma

    @property
    def history_path(self) -> Path | None:
        """[loading] history relative to the case file's folder (None: no history)."""
        if not self.loading.history:
            return None
        path = Path(self.loading.history)
        if path.is_absolute() or self.source.startswith("<"):
            return path
        return Path(self.source).parent / path

    @cached_property
    def spectrum(self):
        """The loading spectrum (demfat.spectrum.Spectrum) of [loading] and [paris]; None for
        the paper's 0 -> max cycle (``demfat.case_spectrum``)."""
        from demfat.case_spectrum import case_spectrum

        return case_spectrum(self)

    @property
    def a0_rel(self) -> float:
        sp = self.specimen
        if sp.kind == "polygon":
            return max(math.dist(*c) for c in sp.cracks) / self.ref_length
        return sp.crack_length / self.ref_length

    @property
    def n_particles(self) -> int:
        sp, d = self.specimen, self.packing.diameter
        if self.is_beam:
            return round(sp.depth / d) * 2 * round(sp.length / (2 * d))
        width, height = self.box
        if self.packing.kind != "square":  # estimate: hex 0.907, random about 0.82 dense
            return round(0.907 * width * height / (math.pi * d * d / 4))
        return round(width / d) * round(height / d)

    def resolved(self, every_solver_key=False) -> dict:
        """The case with every default filled in, as a TOML-ready dict
        (``demfat.case_resolved``)."""
        from demfat.case_resolved import resolved

        return resolved(self, every_solver_key)

    def resolved_toml(self) -> str:
        from demfat.case_resolved import resolved_toml

        return resolved_toml(self)


def _kind_name(kind):
    if dataclasses.is_dataclass(kind):
        return "an array of tables"
    return {float: "a number", int: "an integer", str: "a string", bool: "true or false",
            list: "a list", dict: "a table"}[kind]


def _check_value(where, f, value):
    meta = f.metadata
    kind = meta["kind"]
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)) if kind is float \
        else (isinstance(value, int) and not isinstance(value, bool)) if kind is int \
        else isinstance(value, bool) if kind is bool \
        else isinstance(value, kind)
    if not ok:
        raise CaseError(f"{where}: expected {_kind_name(kind)}, got {value!r} "
                        f"({type(value).__name__})")
    if kind is float:
        value = float(value)
        if math.isnan(value):
            raise CaseError(f"{where}: expected a finite number, got nan")
        if meta["finite"] and not math.isfinite(value):
            raise CaseError(f"{where}: expected a finite number, got {value!r}")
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


def _quoted(key):
    """A key as the user wrote it, escaped where it holds characters that would break the
    one-line message (control characters, line separators)."""
    return f"'{key}'" if key.isprintable() else repr(key)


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
            raise CaseError(f"{source}: unknown key {_quoted(key)} in [{name}]"
                            f"{_suggest(key, valid)}")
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
        if dataclasses.is_dataclass(f.metadata["kind"]):
            values[key] = _tables(source, f"{name}.{key}", f.metadata["kind"], table[key])
        elif f.metadata["check"] is not None:
            values[key] = f.metadata["check"](where, table[key])
        else:
            values[key] = _check_value(where, f, table[key])
    return cls(**values)


def _tables(source, name, cls, items):
    """An array of tables [[name]], each checked as ``cls``; a tuple of them."""
    if not isinstance(items, list) or not all(isinstance(t, dict) for t in items):
        raise CaseError(f"{source}: [[{name}]]: expected an array of tables, got {items!r}")
    if not items:
        raise CaseError(f"{source}: [[{name}]]: empty spectrum; expected at least one table")
    return tuple(_section(source, f"{name} #{i}", cls, t) for i, t in enumerate(items, 1))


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
    if sp.crack_edges == "single":
        if not n0 < n_cols:
            raise CaseError(f"{source}: [specimen] crack_length = {sp.crack_length:g} m leaves "
                            f"no intact ligament; expected a0 < W = {sp.width:g} m")
    elif not sp.crack_length < b or 2 * n0 >= n_cols:
        raise CaseError(f"{source}: [specimen] crack_length = {sp.crack_length:g} m leaves no "
                        f"intact ligament; expected a0 < b = {b:g} m with at least one intact "
                        f"contact between the two cracks (a0 <= {(n_cols - 1) // 2 * d:g} m)")


def _check_packing(source, case, table):
    """The Poisson's ratio a packing can reach, and the keys (in the [packing] ``table`` as
    given) that belong to random packings."""
    from demfat.calibration import check_nu

    kind, m = case.packing.kind, case.material
    if kind != "random":
        for key in RANDOM_KEYS:
            if key in table:
                raise CaseError(f"{source}: [packing] {key}: a key of kind = 'random' only, "
                                f"not of '{kind}'")
    if m.nu is None and kind != "square" and m.kn is None:
        raise CaseError(f"{source}: [material] nu: missing; expected a number: the "
                        f"plane-stress Poisson's ratio a {kind} packing is calibrated to")
    if m.nu is not None:
        if m.kn is not None or m.ks is not None:
            raise CaseError(f"{source}: [material] nu: not with kn/ks (explicit stiffnesses "
                            "give E and nu as results, not targets)")
        try:
            check_nu(kind, m.nu)
        except InputError as exc:
            raise CaseError(f"{source}: {exc}") from None
    if kind != "square" and case.specimen.kind == "plate":
        sp, d = case.specimen, case.packing.diameter
        if min(sp.width, sp.height) < 4 * d:
            raise CaseError(f"{source}: [specimen] width and height: expected at least 4 "
                            f"diameters ({4 * d:g} m) for a {kind} packing")
        if not sp.crack_length < case.ref_length:
            raise CaseError(f"{source}: [specimen] crack_length = {sp.crack_length:g} m leaves "
                            f"no intact ligament; expected a0 < {case.a_rel_name[2:]} = "
                            f"{case.ref_length:g} m")
        _check_size(source, d, case.n_particles, sp.width * sp.height)


def _check_limits(source, case):
    """Checks common to every specimen: the stop limit beyond a0 and a usable case name."""
    if not case.fatigue.a_rel_max > case.a0_rel:
        raise CaseError(f"{source}: [fatigue] a_rel_max = {case.fatigue.a_rel_max:g} must exceed "
                        f"the initial {case.a_rel_name.replace('a', 'a0', 1)} = {case.a0_rel:.4g}")
    if not re.fullmatch(r"[A-Za-z0-9_.+-]+", case.case.name):
        raise CaseError(f"{source}: [case] name = {case.case.name!r}: expected letters, digits "
                        "and _ . + - only (it names the result file)")
    if len(case.case.name) > NAME_MAX:
        raise CaseError(f"{source}: [case] name: {len(case.case.name)} characters; expected at "
                        f"most {NAME_MAX} (the file names made from it must fit 255 bytes)")
    fa = case.fatigue
    if not fa.N_max > fa.N0:
        raise CaseError(f"{source}: [fatigue] N_max = {fa.N_max:g} must exceed N0 = {fa.N0:g}")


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
    valid = ["schema_version", *SECTIONS, "crack"]
    for key in data:
        if key not in valid:
            raise CaseError(f"{source}: unknown table or key {_quoted(key)}"
                            f"{_suggest(key, valid)}")
    parts = {}
    table = data.get("specimen")
    kind = table.get("kind") if isinstance(table, dict) else None
    kind = kind if kind in SPECIMEN_KINDS else None  # else [specimen] kind's own check fails
    for name, cls in SECTIONS.items():
        if name not in data and name not in OPTIONAL_SECTIONS and not (
                name == "loading" and kind == "polygon"):  # its loads are its regions
            raise CaseError(f"{source}: [{name}]: missing table")
        parts[name] = _section(source, name, cls, data.get(name, {}), kind)
    case = Case(**parts, source=source, text=text)
    if "crack" in data:
        from demfat.crackspec import parse_cracks

        box = ((case.specimen.length, case.specimen.depth) if case.is_beam
               else (case.specimen.width, case.specimen.height))
        case = dataclasses.replace(case, cracks=parse_cracks(source, data["crack"], box))
    _check_packing(source, case, data.get("packing", {}))
    if case.is_beam:
        _check_beam_geometry(source, case)
    elif case.specimen.kind != "plate":
        from demfat.specimens import check_geometry

        check_geometry(case)
        _check_size(source, case.packing.diameter, case.n_particles,
                    case.box[0] * case.box[1])
    elif case.packing.kind == "square":
        _check_geometry(source, case)
    _check_limits(source, case)
    _check_spectrum(source, case)
    return case


def _check_spectrum(source, case):
    """Checks across [loading] and [paris] keys of a spectrum (docs/spectra.md)."""
    lo, pa = case.loading, case.paris
    if lo.history and lo.block:
        raise CaseError(f"{source}: [loading] history and [[loading.block]]: give one "
                        "spectrum, not both")
    if lo.history and lo.R != 0.0:
        raise CaseError(f"{source}: [loading] R = {lo.R:g}: a history gives each counted "
                        "cycle its own R; remove R")
    if not pa.K_c > pa.dK_th:
        raise CaseError(f"{source}: [paris] K_c = {pa.K_c:g} Pa m^0.5 must exceed dK_th = "
                        f"{pa.dK_th:g} Pa m^0.5")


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
    case = parse_case(text, str(path))
    case.spectrum  # a history's CSV is read and checked before any work
    return case


def bounds_text(f) -> str:
    """The admissible values of a key in words: type, range with unit, finiteness, choices."""
    m = f.metadata
    if m["check"] is not None:
        return m["check"].__doc__
    if m["choices"]:
        return "one of " + ", ".join(f"'{c}'" for c in m["choices"])
    parts = [f"{word} {m[b]:g}" for b, word in (("gt", ">"), ("ge", ">="), ("lt", "<"),
                                                 ("le", "<=")) if m[b] is not None]
    text = _kind_name(m["kind"]) + (" " + ", ".join(parts) if parts else "")
    text += f" {m['units']}" if parts and m["units"] else ""
    if m["kind"] is float and not m["finite"]:
        text += " (inf admitted)"
    return text
