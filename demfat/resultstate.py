"""The /state group of a result (docs/results.md): the fatigue loop's state at its last
checkpoint (``demfat.loopstate``), written in place at each one, read back to resume, and the
rewind of a copy of the result to that state.

``/state`` attribute ``rows`` is the number of history rows the state follows; it is set to -1
while the datasets are rewritten and to its value last, so a state interrupted half-written is
recognised as such.
"""

import h5py
import numpy as np

from demfat.errors import InputError

#: What ``ResultWriter.finish`` writes at the end of a run; a rewound result has none of it.
FINISHED = ("lattice/final_damage", "lattice/crack_paths", "history/tip_position", "events")


#: Elements of a chunk of a long 1-D state dataset (the damage of every bond): a state
#: written again rewrites only the chunks that changed since (``write_state``).
STATE_CHUNK = 1 << 16


def write_state(f, arrays: dict, attrs: dict, written: dict | None = None) -> None:
    """Write the state into the open file ``f``: datasets of the same kind resized and
    overwritten (the file does not grow with every checkpoint), each with a checksum.

    ``written`` (name -> array), kept by the caller across calls, holds what the file's
    datasets hold: a long 1-D dataset of the same shape then gets only its chunks that differ
    (between two states the damage changes at a few bonds of hundreds of thousands)."""
    g = f.require_group("state")
    g.attrs["rows"] = -1
    for name, value in arrays.items():
        value = np.asarray(value)
        ds = g.get(name)
        if ds is not None and (ds.dtype != value.dtype or ds.ndim != value.ndim):
            del g[name]
            ds = None
        if ds is None:
            chunks = tuple(max(n, 1) for n in value.shape) or None
            if value.ndim == 1 and len(value) > STATE_CHUNK:
                chunks = (STATE_CHUNK,)
            g.create_dataset(name, data=value, maxshape=(None,) * value.ndim, chunks=chunks,
                             fletcher32=True)
        elif not _write_changed(ds, value, None if written is None else written.get(name)):
            ds.resize(value.shape)
            ds[...] = value
        if written is not None:  # a copy of the long 1-D arrays only, the others written whole
            written.pop(name, None)
            if _chunked(value):
                written[name] = value.copy()
    attrs = dict(attrs)
    rows = attrs.pop("rows")
    g.attrs.update(attrs)
    g.attrs["rows"] = rows
    f.flush()


def _chunked(value) -> bool:
    """Whether ``value`` is a long 1-D array of 8-byte items, written chunk by chunk."""
    return value.ndim == 1 and len(value) > STATE_CHUNK and value.itemsize == 8


def _write_changed(ds, value, old) -> bool:
    """Write into ``ds``, which holds ``old``, the chunks of the long 1-D ``value`` that differ
    from it bit for bit; False (nothing written) where that does not apply."""
    if (old is None or not _chunked(value) or old.shape != value.shape
            or ds.shape != value.shape or old.dtype != value.dtype):
        return False
    changed = np.flatnonzero(old.view(np.uint64) != value.view(np.uint64))
    for c in np.unique(changed // STATE_CHUNK).tolist():
        part = slice(c * STATE_CHUNK, (c + 1) * STATE_CHUNK)
        ds[part] = value[part]
    return True


def read_state(path) -> tuple[dict, dict]:
    """(arrays by name, attributes) of a result's /state; InputError (one line) when it has
    none or one interrupted while being written."""
    try:
        with h5py.File(path, "r") as f:
            g = f.get("state")
            if g is None or "rows" not in g.attrs:
                version = f.attrs.get("format_version")
                raise InputError(f"{path}: the result holds no loop state (format version "
                                 f"{version}, written by demfat {f.attrs.get('demfat_version')}"
                                 "); it cannot be resumed: rerun the case")
            arrays = {}
            g.visititems(lambda name, obj: arrays.__setitem__(name, obj[()])
                         if isinstance(obj, h5py.Dataset) else None)
            attrs = {k: v.decode() if isinstance(v, bytes) else
                     v.item() if isinstance(v, np.generic) else v for k, v in g.attrs.items()}
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"{path}: damaged loop state ({exc}); it cannot be resumed") from None
    if attrs["rows"] < 1:
        raise InputError(f"{path}: the loop state was being written when the run ended; it "
                         "cannot be resumed: rerun the case")
    return arrays, attrs


def rewind(f, rows: int, frames: int) -> None:
    """Cut the open copy ``f`` of a result back to its state: the history to ``rows`` rows,
    the frames to the first ``frames``, nothing of the run's end; status running."""
    for ds in f["history"].values():
        ds.resize(rows, axis=0)
    for name in FINISHED:
        if name in f:
            del f[name]
    group = f.get("frames")
    if group is not None:
        for key in [k for k in group if int(k) >= frames]:
            del group[key]
    f.attrs.update(status="running", stop_reason="")
