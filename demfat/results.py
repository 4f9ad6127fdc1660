"""The HDF5 results file of a run (layout in docs/results.md; writing, lock and checksums in
docs/results-and-errors.md).

The file is written as a unique temporary file ``<name>.h5.<pid>.<random>.partial`` beside the
result while the run goes on, with the history appended in blocks and flushed, and renamed
over ``<name>.h5`` (``os.replace``) when the run ends, whatever way it ends after its first
step. A killed process leaves its ``.partial`` file with status "running" and the rows flushed
so far, and the earlier ``<name>.h5`` untouched. Every dataset is chunked with a Fletcher-32
checksum, which ``open_result`` verifies by reading every dataset once.
``ResultWriter`` keeps the file and its life; ``demfat.result_groups`` writes its groups.
"""

import datetime
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from demfat import __version__, resultstate
from demfat.errors import InputError
from demfat.fatigue import HISTORY
from demfat.files import result_lock, temporary
from demfat.frames import FIELDS, Frame
from demfat.result_groups import (create_history, dataset, write_end, write_frame,
                                  write_input, write_lattice)

FORMAT = "demfat-result"
#: 3: the loop's state under /state (``demfat.resultstate``), so that a run can be resumed;
#: 2: every dataset chunked with a Fletcher-32 checksum, the TOML texts as UTF-8 byte arrays;
#: 1: the same layout without checksums, texts as scalar strings (2 and 1 still read).
FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
#: HDF5 object headers and B-trees of the 1.10 format carry checksums of their own.
LIBVER = ("v110", "latest")


def _read_text(value) -> str:
    if isinstance(value, bytes):  # format version 1
        return value.decode()
    return np.asarray(value, np.uint8).tobytes().decode()


def is_result(path) -> bool:
    """Whether ``path`` is an HDF5 file carrying the demfat result format attribute."""
    try:
        if not h5py.is_hdf5(path):
            return False
        with h5py.File(path, "r") as f:
            return f.attrs.get("format") == FORMAT
    except (OSError, ValueError):
        return False


def check_output(path: Path, force: bool, case_source=None) -> None:
    """Refuse an output that exists (unless ``force``), that is the case file itself or any
    existing file but a demfat result (even with ``force``), or that cannot be created;
    touches nothing."""
    if path.is_dir():
        raise InputError(f"{path}: output path is a directory; expected a file name (.h5)")
    if path.exists():
        if case_source and Path(case_source).exists() and path.samefile(case_source):
            raise InputError(f"{path}: is the case file of this run; refusing to overwrite it "
                             "(choose the result file with -o)")
        if not force:
            raise InputError(f"{path}: result exists; use --force to overwrite it or -o to "
                             "choose another file")
        if not is_result(path):
            raise InputError(f"{path}: exists and is not a demfat result; refusing to replace "
                             "it, even with --force (remove it yourself or choose another -o)")
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise InputError(f"{path}: cannot create the result file here ({parent} is not a "
                         "writable directory)")


class ResultWriter:
    """Writes one run's results file atomically (temporary file, then rename)."""

    def __init__(self, path, case, specimen, n_tips: int, tmp=None):
        """``tmp``: the temporary file to write (default: a new one beside ``path``)."""
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"{path}: cannot create its folder ({exc.strerror})") from None
        self.tmp = Path(tmp) if tmp is not None else temporary(self.path)
        try:
            self.file = h5py.File(self.tmp, "w", libver=LIBVER)
        except OSError as exc:
            self.tmp.unlink(missing_ok=True)
            raise InputError(f"{path}: cannot write the result ({_reason(exc)})") from None
        f = self.file
        f.attrs.update(format=FORMAT, format_version=FORMAT_VERSION, demfat_version=__version__,
                       created=datetime.datetime.now(datetime.timezone.utc).isoformat(),
                       status="running", stop_reason="", case_name=case.case.name,
                       specimen=specimen.kind, solver=case.solver.kind,
                       scheme=case.fatigue.scheme, **specimen.model)
        write_input(f, case)
        self._history = create_history(f, n_tips)
        write_lattice(f, specimen)
        self._specimen, self._points = specimen, specimen.packing.contact_points
        self._state = {}  # what /state holds (``resultstate.write_state``)
        f.flush()

    @classmethod
    def continuing(cls, path, source, specimen, tmp, rows, frames):
        """A writer that goes on with a copy of the result ``source`` in ``tmp``, cut back to
        its loop state after ``rows`` history rows and ``frames`` frames (``resultstate``)."""
        self = cls.__new__(cls)
        self.path, self.tmp = Path(path), Path(tmp)
        try:
            shutil.copyfile(source, self.tmp)
            self.file = h5py.File(self.tmp, "r+")
        except OSError as exc:
            raise InputError(f"{path}: cannot write the result ({_reason(exc)})") from None
        resultstate.rewind(self.file, rows, frames)
        self.file.attrs.update(format_version=FORMAT_VERSION, demfat_version=__version__)
        self._history = self.file["history"]
        self._specimen, self._points = specimen, specimen.packing.contact_points
        self._state = {}
        self.file.flush()
        return self

    def write_state(self, arrays, attrs):
        """/state: the loop's state after the rows written so far (``demfat.loopstate``)."""
        resultstate.write_state(self.file, arrays, attrs, self._state)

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
        """Store a frame as /frames/<i> (``result_groups.write_frame``) and flush."""
        write_frame(self.file, frame)
        self.file.flush()

    def finish(self, status, stop_reason, damage=None, crack_paths=(), contact_steps=(),
               events=(), **attrs):
        """Write the final state, close, and move the file to its final name."""
        f = self.file
        write_end(f, self._specimen, self._points, damage, crack_paths, contact_steps, events)
        f.attrs.update(status=status, stop_reason=stop_reason, steps=max(len(f["history/N"]) - 1, 0),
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
    stamp: tuple = ()  #: (inode, size, mtime) when read: a rewrite checks it is still that file
    crack_lines: dict = None  #: crack name -> (n, 2) polyline, m (results with [[crack]] paths)
    events: np.ndarray | None = None  #: the /events table (coalescence, through), if any
    spectrum: dict | None = None  #: /input/spectrum datasets and attributes, if any

    @property
    def name(self) -> str:
        return str(self.attrs.get("case_name", self.path.stem))

    @property
    def complete(self) -> bool:
        return self.attrs.get("status") == "complete"

    @property
    def steps(self) -> int:
        """Fatigue steps of the run: the history's rows less the initial state's."""
        return max(len(self.history["N"]) - 1, 0)


def _stamp(path):
    st = os.stat(path)
    return (st.st_ino, st.st_size, st.st_mtime_ns)


def _read_all(f) -> dict:
    """Every dataset of an open file, read once (which verifies its checksum), by path."""
    data = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            data[name] = obj[()]

    f.visititems(visit)
    return data


def open_result(path, require_complete=True) -> Result:
    """Read a demfat result, verifying every dataset's checksum; InputError (one line) for a
    missing, unreadable, foreign, damaged, truncated or (when ``require_complete``) unfinished
    file."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such result file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a result file (.h5)")
    if not h5py.is_hdf5(path):
        raise InputError(f"{path}: not an HDF5 file, so not a demfat result")
    try:
        stamp = _stamp(path)
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise InputError(f"{path}: not a demfat result (no format = '{FORMAT}' "
                                 "attribute)")
            version = int(f.attrs.get("format_version", -1))
            if version not in READABLE_VERSIONS:
                raise InputError(f"{path}: result format version {version}; this demfat reads "
                                 f"versions {', '.join(map(str, READABLE_VERSIONS))}")
            attrs = {k: _plain(v) for k, v in f.attrs.items()}
            if require_complete and attrs.get("status") != "complete":
                raise InputError(f"{path}: the run is not complete (status "
                                 f"{attrs.get('status')!r}: {attrs.get('stop_reason', '')}); "
                                 "rerun it, or read it with `demfat info`")
            _check_layout(path, f)
            data = _read_all(f)
            lattice_attrs = {k: _plain(v) for k, v in f["lattice"].attrs.items()}
            sp = f["input"].get("spectrum")
            spectrum = None if sp is None else dict(
                {k: _plain(v) for k, v in sp.attrs.items()}, **{k: v[()] for k, v in sp.items()})
    except InputError:
        raise
    except (OSError, KeyError, ValueError, RuntimeError) as exc:
        raise InputError(f"{path}: damaged result ({_reason(exc)}); it cannot be read, rerun "
                         "the case") from None
    history = {k: data[f"history/{k}"] for k in HISTORY}
    lattice = {k[len("lattice/"):]: v for k, v in data.items()
               if k.startswith("lattice/") and k.count("/") == 1}
    tips = sorted((k for k in data if k.startswith("lattice/crack_paths/tip")),
                  key=lambda s: int(s.rsplit("tip", 1)[1]))
    return Result(path, attrs, history, lattice, lattice_attrs,
                  _read_text(data["input/case_toml"]), _read_text(data["input/resolved_toml"]),
                  [data[k] for k in tips], stamp,
                  {k.rsplit("/", 1)[1]: v for k, v in data.items()
                   if k.startswith("lattice/crack_paths/crack")}, data.get("events"), spectrum)


#: Datasets every result must hold besides the history (the results contract of docs/results.md).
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


def write_group(path, group: str, datasets: dict, attrs=None, expect=()) -> tuple:
    """Replace ``/group`` of a result atomically: under the result's lock, copy it to a unique
    temporary file, write there, rename over the original. ``expect``, the ``Result.stamp``
    the tables were computed from, refuses a file replaced since it was read. Returns the
    new file's stamp.

    ``datasets`` maps names to (array, units, description).
    """
    path = Path(path)
    with result_lock(path):
        if expect and _stamp(path) != tuple(expect):
            raise InputError(f"{path}: the result changed while it was being compared; "
                             "compare it again")
        tmp = temporary(path, ".tmp")
        try:
            shutil.copyfile(path, tmp)
            shutil.copymode(path, tmp)
            with h5py.File(tmp, "r+") as f:
                if group in f:
                    del f[group]
                g = f.create_group(group)
                for name, (data, units, description) in datasets.items():
                    dataset(g, name, data, units, description)
                g.attrs.update(attrs or {})
            os.replace(tmp, path)
            return _stamp(path)
        except OSError as exc:
            raise InputError(f"{path}: cannot rewrite the result ({_reason(exc)}); it is "
                             "unchanged") from None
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
