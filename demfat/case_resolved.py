"""A case written back with every default filled in: the TOML that results store
(/input/resolved_toml), that ``--resume`` compares and that a sweep varies."""

import dataclasses

import tomli_w

from demfat.case import EXPLICIT_KEYS, RANDOM_KEYS, SCHEMA_VERSION, SECTIONS


def _value(case, name, f, every_solver_key=False):
    """The value of key ``f`` of table [name] as written back; None leaves it out (a key of
    another specimen or packing kind or of the other solver, a default computed elsewhere, an
    initial_p measured)."""
    kinds = f.metadata["kinds"]
    if kinds is not None and case.specimen.kind not in kinds:
        return None
    if (name == "solver" and f.name in EXPLICIT_KEYS and case.solver.kind != "explicit"
            and not every_solver_key):
        return None
    value = getattr(getattr(case, name), f.name)
    if name == "packing" and f.name in RANDOM_KEYS and case.packing.kind != "random":
        return None
    if name == "specimen" and f.name == "platen_width":
        value = case.platen_width
    if name == "specimen" and f.name == "ref_length":
        value = case.ref_length
    if name == "material" and f.name == "nu" and case.packing.kind == "square":
        return None  # 0 by definition of the square lattice (k_s = k_n written)
    if name == "material" and value is None:
        if case.packing.kind != "square" or f.name == "nu":
            return None  # calibrated on the packing, not a case value
        value = case.kn if f.name == "kn" else case.ks
    if name == "fatigue" and f.name == "dD_max":
        value = case.fatigue.step_cap
    if name == "output" and f.name == "path" and not value:
        value = str(case.output_path)
    if name == "loading" and f.name == "history" and value:
        value = str(case.history_path.resolve())
    if name == "loading" and f.name == "block":
        value = [{k: v for k, v in dataclasses.asdict(b).items() if v is not None}
                 for b in value] or None
    return value


def resolved(case, every_solver_key=False) -> dict:
    """The case with every default filled in, as a TOML-ready dict (only the keys of the
    case's specimen kind and solver, or with ``every_solver_key`` those of both solvers; an
    initial_p to be measured is left out)."""
    out = {"schema_version": SCHEMA_VERSION}
    for name in SECTIONS:
        section = {}
        for f in dataclasses.fields(getattr(case, name)):
            value = _value(case, name, f, every_solver_key)
            if value is not None:
                section[f.name] = value
        out[name] = section
    if case.cracks:
        out["crack"] = [c.as_toml() for c in case.cracks]
    return out


def resolved_toml(case) -> str:
    """``resolved`` as TOML text."""
    return tomli_w.dumps(resolved(case))
