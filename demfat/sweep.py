"""Sweep files: a base case and the case keys to vary, expanded into one checked case per run.

A sweep file (TOML) names the base case (relative to the sweep file), how the varied keys are
combined ("cartesian": every combination; "zip": the i-th value of each key together), the
crack lengths a/b (a/H) at which the summary reports N, and under [vary] the values of each
case key, written ``table.key``: a list, ``{start, stop, num}`` (``spacing = "log"`` for
geometric steps) or an integer range ``{first, last}`` (``step`` optional), as for seeds.
Every run's case is checked completely before anything runs. A run is identified by a digest
of its resolved case (without the result path), so a rerun recognises the runs it has; runs
whose varied keys do not apply to them (the explicit solver's under the implicit one, a random
packing's on a lattice) are the same case and share one result.
"""

import copy
import dataclasses
import difflib
import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tomli_w

from demfat.case import SECTIONS, Case, load_case, parse_case
from demfat.errors import InputError

TOP_KEYS = ("base", "combine", "a_rel", "vary")
#: Keys the sweep sets itself.
FIXED_KEYS = ("output.path",)


@dataclass(frozen=True)
class Run:
    """One case of a sweep."""

    index: int
    values: dict  #: varied key -> value
    text: str  #: the case as TOML, output path included
    digest: str  #: sha-256 of the resolved case without the output path
    path: Path  #: result file


@dataclass(frozen=True)
class Sweep:
    source: Path
    base: Case
    base_digest: str
    keys: list  #: varied keys, "table.key", in the file's order
    combine: str
    a_rel: list  #: crack lengths of the summary's N columns
    runs: list


def case_digest(case: Case, every_solver_key=False) -> str:
    """Identity of a case: sha-256 of its resolved form, the result path left out (a sweep's
    base with ``every_solver_key``: its runs may take either solver)."""
    resolved = case.resolved(every_solver_key)
    resolved["output"].pop("path", None)
    return hashlib.sha256(json.dumps(resolved, sort_keys=True).encode()).hexdigest()


def case_keys() -> list:
    return [f"{name}.{f.name}" for name, cls in SECTIONS.items()
            for f in dataclasses.fields(cls)]


def _check_key(source, key):
    valid = case_keys()
    if key in FIXED_KEYS:
        raise InputError(f"{source}: [vary] {key}: set by the sweep (each run writes "
                         "<DIR>/runs/<name>-<digest>.h5); it cannot be varied")
    if key not in valid:
        close = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else " (keys are written table.key)"
        raise InputError(f"{source}: [vary] {key}: not a case key{hint}")


def _values(source, key, spec) -> list:
    """The values of one varied key from a list or a range table."""
    where = f"{source}: [vary] {key}"
    if isinstance(spec, list):
        if not spec:
            raise InputError(f"{where}: empty list; expected at least one value")
        return spec
    if not isinstance(spec, dict):
        raise InputError(f"{where}: expected a list, {{start, stop, num}} or {{first, last}}, "
                         f"got {spec!r}")
    if set(spec) <= {"start", "stop", "num", "spacing"} and {"start", "stop", "num"} <= set(spec):
        num, spacing = spec["num"], spec.get("spacing", "linear")
        if not isinstance(num, int) or isinstance(num, bool) or num < 0:
            raise InputError(f"{where}: num = {num!r}; expected a whole number of values")
        if num == 0:
            raise InputError(f"{where}: empty range (num = 0)")
        if spacing not in ("linear", "log"):
            raise InputError(f"{where}: spacing = {spacing!r}; expected 'linear' or 'log'")
        start, stop = float(spec["start"]), float(spec["stop"])
        if spacing == "log" and not (start > 0 and stop > 0):
            raise InputError(f"{where}: a log range needs start, stop > 0")
        space = np.geomspace if spacing == "log" else np.linspace
        return [float(v) for v in space(start, stop, num)]
    if set(spec) <= {"first", "last", "step"} and {"first", "last"} <= set(spec):
        first, last, step = spec["first"], spec["last"], spec.get("step", 1)
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (first, last, step)):
            raise InputError(f"{where}: first, last and step of an integer range must be "
                             "integers")
        if step < 1:
            raise InputError(f"{where}: step = {step}; expected step >= 1")
        if last < first:
            raise InputError(f"{where}: empty range (last = {last} < first = {first})")
        return list(range(first, last + 1, step))
    raise InputError(f"{where}: expected a list, {{start, stop, num}} or {{first, last}}, got "
                     f"the keys {', '.join(spec)}")


def _varied(source, vary) -> dict:
    if not isinstance(vary, dict) or not vary:
        raise InputError(f"{source}: [vary]: missing or empty; expected table.key = values")
    out = {}
    for table, entries in vary.items():
        if "." in table:  # a quoted "table.key"
            items = [(table, entries)]
        elif isinstance(entries, dict) and table in SECTIONS:
            items = [(f"{table}.{key}", spec) for key, spec in entries.items()]
        else:
            items = [(table, entries)]  # refused below, with the closest key
        for name, spec in items:
            _check_key(source, name)
            out[name] = _values(source, name, spec)
    return out


def _combinations(source, combine, varied):
    keys = list(varied)
    if combine == "cartesian":
        return keys, [dict(zip(keys, c)) for c in itertools.product(*varied.values())]
    lengths = {k: len(v) for k, v in varied.items()}
    if len(set(lengths.values())) != 1:
        raise InputError(f"{source}: combine = 'zip' needs lists of one length; got "
                         + ", ".join(f"{k}: {n}" for k, n in lengths.items()))
    return keys, [dict(zip(keys, c)) for c in zip(*varied.values())]


def _a_rel(source, data, base):
    if "a_rel" not in data:
        from demfat.compare import A_REL_GRID

        return [float(x) for x in A_REL_GRID if base.a0_rel < x <= base.fatigue.a_rel_max]
    values = data["a_rel"]
    ok = isinstance(values, list) and values and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < 1 for v in values)
    if not ok:
        raise InputError(f"{source}: a_rel: expected a list of crack lengths a/b (a/H) "
                         f"between 0 and 1, got {values!r}")
    return [float(v) for v in values]


def load_sweep(path, out_dir) -> Sweep:
    """Read a sweep file and check every run's case; the runs' results go to out_dir/runs."""
    source = Path(path)
    try:
        data = tomllib.loads(source.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{source}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{source}: cannot read the sweep file ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: TOML syntax error: {exc}") from None
    for key in data:
        if key not in TOP_KEYS:
            close = difflib.get_close_matches(key, TOP_KEYS, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else f"; valid: {', '.join(TOP_KEYS)}"
            raise InputError(f"{source}: unknown key '{key}'{hint}")
    if not isinstance(data.get("base"), str):
        raise InputError(f"{source}: base: missing; expected the base case file, relative to "
                         "the sweep file")
    base = load_case(source.parent / data["base"])
    combine = data.get("combine", "cartesian")
    if combine not in ("cartesian", "zip"):
        raise InputError(f"{source}: combine = {combine!r}; expected 'cartesian' or 'zip'")
    keys, combos = _combinations(source, combine, _varied(source, data.get("vary")))
    base_data = tomllib.loads(base.text)
    runs = []
    for i, values in enumerate(combos):
        case_data = copy.deepcopy(base_data)
        case_data.setdefault("output", {}).pop("path", None)
        for key, value in values.items():
            table, name = key.split(".")
            case_data.setdefault(table, {})[name] = value
        label = ", ".join(f"{k} = {v!r}" for k, v in values.items())
        where = f"{source} run {i} ({label})"
        digest = case_digest(parse_case(tomli_w.dumps(case_data), where))
        # Absolute: the workers of an external cluster need not share this working folder.
        out = Path(out_dir).resolve() / "runs" / f"{base.case.name}-{digest[:12]}.h5"
        case_data["output"]["path"] = str(out)
        runs.append(Run(i, values, tomli_w.dumps(case_data), digest, out))
    if len({json.dumps(r.values, sort_keys=True, default=str) for r in runs}) != len(runs):
        raise InputError(f"{source}: [vary] gives the same values more than once")
    return Sweep(source, base, case_digest(base, every_solver_key=True), keys, combine,
                 _a_rel(source, data, base), runs)
