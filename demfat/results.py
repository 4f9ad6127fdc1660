"""The HDF5 results file of a run (layout in the README, "Results file").

The file is written as ``<name>.h5.partial`` while the run goes on, with the history appended
in blocks and flushed, and renamed to ``<name>.h5`` when the run ends, whatever way it ends
(status complete, interrupted or failed). A killed process leaves the ``.partial`` file with
status "running" and the rows flushed so far.
"""

import datetime
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from demfat import __version__
from demfat.errors import InputError
from demfat.fatigue import HISTORY
from demfat.frames import FIELDS, Frame

FORMAT = "demfat-result"
FORMAT_VERSION = 1


def _dataset(group, name, data, units, description):
    ds = group.create_dataset(name, data=data)
    ds.attrs["units"] = units
    ds.attrs["description"] = description
    return ds


def check_output(path: Path, force: bool) -> None:
    """Refuse an output that exists (unless ``force``) or cannot be created; touches nothing."""
    if path.is_dir():
        raise InputError(f"{path}: output path is a directory; expected a file name (.h5)")
    if path.exists() and not force:
        raise InputError(f"{path}: result exists; use --force to overwrite it or -o to choose "
                         "another file")
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise InputError(f"{path}: cannot create the result file here ({parent} is not a "
                         "writable directory)")


class ResultWriter:
    """Writes one run's results file atomically (temporary file, then rename)."""

    def __init__(self, path, case, specimen, n_tips: int):
        self.path = Path(path)
        self.tmp = self.path.with_name(self.path.name + ".partial")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.file = h5py.File(self.tmp, "w")
        f = self.file
        f.attrs.update(format=FORMAT, format_version=FORMAT_VERSION, demfat_version=__version__,
                       created=datetime.datetime.now(datetime.timezone.utc).isoformat(),
                       status="running", stop_reason="", case_name=case.case.name,
                       specimen=specimen.kind, solver=case.solver.kind,
                       scheme=case.fatigue.scheme)
        inp = f.create_group("input")
        inp.create_dataset("case_toml", data=case.text)
        inp.create_dataset("resolved_toml", data=case.resolved_toml())
        inp.attrs["source"] = str(case.source)
        self._history = f.create_group("history")
        for name, (per_tip, units, description) in HISTORY.items():
            shape = (0, n_tips) if per_tip else (0,)
            dtype = np.int64 if name in ("tip_contact", "sweeps") else np.float64
            ds = self._history.create_dataset(name, shape=shape, maxshape=(None,) + shape[1:],
                                              dtype=dtype, chunks=(4096,) + shape[1:])
            ds.attrs["units"] = units
            ds.attrs["description"] = description
        self._write_lattice(specimen)
        f.flush()

    def _write_lattice(self, specimen):
        pk = specimen.packing
        g = self.file.create_group("lattice")
        _dataset(g, "positions", pk.positions, "m", "particle centres x, y")
        _dataset(g, "radii", pk.radii, "m", "particle radii")
        _dataset(g, "contacts", pk.contacts, "index", "particles p, q of each contact")
        _dataset(g, "normals", pk.normals, "1", "unit normal of each contact, p to q")
        _dataset(g, "kn", specimen.kn, "N/m", "intact normal stiffness k_n0 of each contact")
        _dataset(g, "ks", specimen.ks, "N/m", "intact shear stiffness k_s0 of each contact")
        _dataset(g, "initial_damage", specimen.damage0, "1", "damage D at N = 0")
        _dataset(g, "initial_tips", specimen.tips, "index", "tip contacts at N = 0")
        g.attrs.update(n_particles=pk.n_particles, n_contacts=pk.n_contacts,
                       n_rows=specimen.n_rows, n_cols=specimen.n_cols,
                       diameter=specimen.diameter, thickness=specimen.thickness,
                       a0=specimen.a0, ref_length=specimen.ref_length,
                       total_load=specimen.total_load,
                       **{f"effective_{k}": v for k, v in specimen.dimensions.items()})
        if specimen.initial_a_c is not None:
            _dataset(g, "initial_a_c", specimen.initial_a_c, "m",
                     "sub-particle extension a_c0 of each tip contact at N = 0")

    def set_attrs(self, **attrs):
        self.file.attrs.update(attrs)

    def set_lattice_attrs(self, **attrs):
        self.file["lattice"].attrs.update(attrs)

    def append(self, rows: dict) -> None:
        """Append a block of history rows (arrays of equal length) and flush to disk."""
        n = len(rows["N"])
        for name, values in rows.items():
            ds = self._history[name]
            start = ds.shape[0]
            ds.resize(start + n, axis=0)
            ds[start:] = values
        self.file.flush()

    def add_frame(self, frame: Frame) -> None:
        """Store a frame as /frames/<i> (attributes N, a, broken; datasets chunked and
        gzip-compressed) and flush."""
        frames = self.file.require_group("frames")
        frames.attrs["description"] = "the field at the start, every K broken bonds, the end"
        g = frames.create_group(str(len(frames)))
        g.attrs.update(N=frame.n_cycles, a=frame.a, broken=frame.broken)
        for name, (attr, units, description) in FIELDS.items():
            ds = g.create_dataset(name, data=getattr(frame, attr), chunks=True,
                                  compression="gzip", shuffle=True)
            ds.attrs.update(units=units, description=description)
        self.file.flush()

    def finish(self, status, stop_reason, damage=None, crack_paths=(), contact_steps=(),
               **attrs):
        """Write the final state, close, and move the file to its final name."""
        f = self.file
        if damage is not None:
            _dataset(f["lattice"], "final_damage", damage, "1", "damage D at the end of the run")
        paths = f["lattice"].create_group("crack_paths")
        paths.attrs["description"] = "contacts broken by each tip, in order"
        for k, path in enumerate(crack_paths):
            _dataset(paths, f"tip{k}", np.asarray(path, np.int64), "index",
                     f"contacts broken by tip {k}, in order")
        for k, steps in enumerate(contact_steps):
            _dataset(paths, f"steps_tip{k}", np.asarray(steps, np.int64), "steps",
                     f"fatigue steps spent on each contact broken by tip {k}")
        f.attrs.update(status=status, stop_reason=stop_reason, steps=len(f["history/N"]),
                       finished=datetime.datetime.now(datetime.timezone.utc).isoformat(), **attrs)
        f.close()
        os.replace(self.tmp, self.path)

    def discard(self):
        """Remove the temporary file (a run that failed before computing anything)."""
        try:
            self.file.close()
        finally:
            self.tmp.unlink(missing_ok=True)


@dataclass
class Result:
    """A results file read into memory: history arrays, attributes, case and lattice."""

    path: Path
    attrs: dict
    history: dict
    lattice: dict
    lattice_attrs: dict
    case_toml: str
    resolved_toml: str
    crack_paths: list

    @property
    def name(self) -> str:
        return str(self.attrs.get("case_name", self.path.stem))

    @property
    def complete(self) -> bool:
        return self.attrs.get("status") == "complete"


def open_result(path, require_complete=True) -> Result:
    """Read a demfat result; InputError (one line) for a missing, unreadable, foreign,
    truncated or (when ``require_complete``) unfinished file."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such result file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a result file (.h5)")
    if not h5py.is_hdf5(path):
        raise InputError(f"{path}: not an HDF5 file, so not a demfat result")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise InputError(f"{path}: not a demfat result (no format = '{FORMAT}' "
                                 "attribute)")
            version = int(f.attrs.get("format_version", -1))
            if version != FORMAT_VERSION:
                raise InputError(f"{path}: result format version {version}; this demfat reads "
                                 f"version {FORMAT_VERSION}")
            attrs = {k: _plain(v) for k, v in f.attrs.items()}
            if require_complete and attrs.get("status") != "complete":
                raise InputError(f"{path}: the run is not complete (status "
                                 f"{attrs.get('status')!r}: {attrs.get('stop_reason', '')}); "
                                 "rerun it, or read it with `demfat info`")
            _check_layout(path, f)
            history = {k: f["history"][k][()] for k in f["history"]}
            lattice = {k: v[()] for k, v in f["lattice"].items() if isinstance(v, h5py.Dataset)}
            paths = f["lattice"].get("crack_paths")
            names = list(paths.keys()) if paths is not None else []
            tips = sorted((k for k in names if k.startswith("tip")),
                          key=lambda s: int(s[3:]))
            crack_paths = [paths[k][()] for k in tips]
            return Result(path, attrs, history, lattice,
                          {k: _plain(v) for k, v in f["lattice"].attrs.items()},
                          f["input/case_toml"][()].decode(),
                          f["input/resolved_toml"][()].decode(), crack_paths)
    except InputError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"{path}: damaged or truncated result file ({_reason(exc)})") from None


#: Datasets every result must hold besides the history (DESIGN: the results contract).
_REQUIRED = ("input/case_toml", "input/resolved_toml", "lattice/positions", "lattice/radii",
             "lattice/contacts", "lattice/normals", "lattice/initial_damage")


def _check_layout(path, f):
    for name in _REQUIRED + tuple(f"history/{k}" for k in HISTORY):
        if name not in f:
            raise InputError(f"{path}: damaged result file (/{name} is missing)")
    lengths = {f["history"][k].shape[0] for k in HISTORY}
    if len(lengths) != 1:
        raise InputError(f"{path}: damaged result file (/history datasets have different "
                         f"lengths {sorted(lengths)})")


def _reason(exc):
    """The informative part of an h5py error: the text in its last parentheses, if any."""
    text = str(exc)
    if "(" in text and text.endswith(")"):
        text = text[text.rindex("(") + 1:-1]
    return (text or type(exc).__name__)[:160]


def _plain(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_group(path, group: str, datasets: dict, attrs=None) -> None:
    """Replace ``/group`` of a result atomically: copy, write, rename over the original.

    ``datasets`` maps names to (array, units, description).
    """
    path = Path(path)
    tmp = path.with_name(path.name + f".{group}.tmp")
    shutil.copyfile(path, tmp)
    try:
        with h5py.File(tmp, "r+") as f:
            if group in f:
                del f[group]
            g = f.create_group(group)
            for name, (data, units, description) in datasets.items():
                _dataset(g, name, data, units, description)
            g.attrs.update(attrs or {})
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_outline(path):
    """(root attributes, /history N, a and a_rel) of a result, or None when ``path`` is not a
    readable demfat result: the quick look of a sweep at many results."""
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                return None
            history = {k: f["history"][k][()] for k in ("N", "a", "a_rel")}
            return {k: _plain(v) for k, v in f.attrs.items()}, history
    except (OSError, KeyError, ValueError):
        return None


def read_frames(path) -> list[Frame]:
    """The frames of a result (/frames/<i>, in order); empty when it has none."""
    with h5py.File(path, "r") as f:
        group = f.get("frames")
        if group is None:
            return []
        out = []
        for key in sorted(group, key=int):
            g = group[key]
            out.append(Frame(float(g.attrs["N"]), float(g.attrs["a"]), int(g.attrs["broken"]),
                             **{attr: g[name][()] for name, (attr, _, _) in FIELDS.items()}))
        return out


def read_history(path) -> dict:
    """The /history datasets of a result as arrays, with the root attributes under 'attrs'
    and the /lattice attributes under 'lattice_attrs'."""
    r = open_result(path, require_complete=False)
    return dict(r.history, attrs=r.attrs, lattice_attrs=r.lattice_attrs)
