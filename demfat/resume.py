"""`demfat run CASE --resume RESULT.h5`: whether a result can be continued by a case.

A result can be resumed when it is a readable demfat result (every checksum verified), its run
ended interrupted (or was killed: status running, a ``.partial`` file), it holds the loop's
state (format version 3, ``demfat.resultstate``) and it was run with this very case: the
stored resolved case equals the case's own resolved form key for key, but for where the result
is written and the description, and a spectrum read from a CSV file gives the same blocks.
"""

import tomllib

import numpy as np

from demfat.case import EXPLICIT_KEYS
from demfat.errors import InputError
from demfat.resultstate import read_state
from demfat.results import open_result

#: Keys of the resolved case that do not change the run.
IGNORED = {("output", "path"), ("case", "description")}


def _flat(table, prefix=()):
    out = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(_flat(value, prefix + (key,)))
        else:
            out[prefix + (key,)] = value
    return out


def _name(key):
    return f"[{'.'.join(key[:-1])}] {key[-1]}" if len(key) > 1 else key[0]


def _short(value, width=40):
    text = "(absent)" if value is None else repr(value)
    return text if len(text) <= width else text[:width - 3] + "..."


def first_difference(stored: str, current: str):
    """The first key (case order) whose value differs between two resolved cases, as
    (name, stored value, current value), or None."""
    old, new = _flat(tomllib.loads(stored)), _flat(tomllib.loads(current))
    ignored = IGNORED
    if new.get(("solver", "kind")) != "explicit":  # earlier versions stored them for any run
        ignored = ignored | {("solver", k) for k in EXPLICIT_KEYS}
    for key in list(new) + [k for k in old if k not in new]:
        if key in ignored:
            continue
        if key not in old or key not in new or old[key] != new[key]:
            return _name(key), old.get(key), new.get(key)
    return None


def _check_spectrum(path, result, case):
    stored, spectrum = result.spectrum, case.spectrum
    if (stored is None) != (spectrum is None):
        raise InputError(f"{path}: result of another case: a loading spectrum in "
                         f"{'the result' if spectrum is None else case.source} only")
    if spectrum is None:
        return
    for name in ("cycles", "level", "ratio"):
        a, b = np.asarray(stored[name]), np.asarray(getattr(spectrum, name))
        if a.shape != b.shape or not np.array_equal(a, b):
            raise InputError(f"{path}: result of another case: the blocks of the loading "
                             f"spectrum ({name}) of {case.source} differ from the result's")


def check_resumable(case, path):
    """(the Result, the state's arrays, its attributes) of a result ``case`` can resume;
    InputError (one line, naming the file and what is wrong) otherwise."""
    result = open_result(path, require_complete=False)
    status, reason = result.attrs.get("status"), result.attrs.get("stop_reason", "")
    if status == "complete":
        raise InputError(f"{path}: the run is complete ({reason}); there is nothing to resume")
    if status == "failed":
        raise InputError(f"{path}: the run failed ({reason}); resuming it would fail the "
                         "same way: change the case and rerun it")
    arrays, attrs = read_state(path)
    diff = first_difference(result.resolved_toml, case.resolved_toml())
    if diff is not None:
        name, old, new = diff
        raise InputError(f"{path}: result of another case: {name} = {_short(old)} in the "
                         f"result, {_short(new)} in {case.source}; resume it with the case it "
                         "was run with")
    _check_spectrum(path, result, case)
    if attrs.get("solver") != case.solver.kind or attrs["rows"] > len(result.history["N"]):
        raise InputError(f"{path}: damaged loop state (solver {attrs.get('solver')!r}, "
                         f"{attrs['rows']} rows of {len(result.history['N'])}); it cannot be "
                         "resumed: rerun the case")
    _check_factorisation(path, result, arrays)
    return result, arrays, attrs


def _check_factorisation(path, result, arrays):
    """An implicit solver's state written before it held the solver's factorisations (no
    ``solver/fixed_pins``) can be resumed only where the run never factorised again for a
    free body: its base then holds every contact whose damage differs from the initial."""
    if "solver/base_ids" not in arrays or "solver/fixed_pins" in arrays:
        return
    initial = np.asarray(result.lattice["initial_damage"])
    committed = np.asarray(arrays["solver/damage_base"])[:len(initial)]
    if not np.isin(np.flatnonzero(committed != initial), arrays["solver/base_ids"]).all():
        raise InputError(f"{path}: its loop state comes from a solver factorised again for "
                         "a free body, which this format did not record; it cannot be "
                         "resumed exactly: rerun the case")
