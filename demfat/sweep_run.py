"""`demfat sweep`: the runs of a sweep on dask.distributed, and their summary table.

Each run is one task: the worker checks the case and calls ``demfat.simulation.run_case``,
which writes ``DIR/runs/<name>-<digest>.h5`` through a temporary file and a rename, so a worker
killed mid-run leaves only a ``.partial`` file and the scheduler gives the task to another
worker; once that run has ended, the killed one's ``.partial`` is removed if a result
supersedes it or if it holds no history row. Runs whose cases resolve the same (the varied
keys do not apply to them: the explicit solver's under the implicit one) share one result. By
default the runs go to an embedded LocalCluster (one process per core, one thread each);
``scheduler = "tcp://HOST:PORT"`` sends them to a running cluster. A rerun skips every
run whose result is complete and, with ``retry_failed``, runs the failed ones again.
``DIR/sweep.json`` records the base case and the failures that left no result file.
"""

import csv
import json
import logging
import math
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from demfat.case import SECTIONS
from demfat.errors import InputError
from demfat.files import result_lock
from demfat.results import read_outline
from demfat.sweep import Sweep

MANIFEST = "sweep.json"
SUMMARY = "summary"  #: summary.csv and summary.h5
CONNECT_TIMEOUT = 5.0  #: s, to reach an external scheduler


@dataclass
class SweepOutcome:
    rows: list  #: one dict per run, in the sweep's order (the summary table)
    ran: int
    skipped: int
    failed: int
    wall_time: float  #: s


def run_one(text: str, source: str, path: str) -> dict:
    """One run on a worker: check the case, run it, write its result; what the table needs."""
    from demfat.case import parse_case
    from demfat.simulation import run_case

    summary = run_case(parse_case(text, source), path, force=True)
    return dict(status=summary.status, stop_reason=summary.stop_reason,
                wall_time=summary.wall_time)


def _manifest(sweep: Sweep, out_dir: Path) -> dict:
    """The failures recorded in ``out_dir``; InputError if it holds another base case's runs
    or is not a sweep folder."""
    path = out_dir / MANIFEST
    if not out_dir.exists():
        return {}
    if not out_dir.is_dir():
        raise InputError(f"{out_dir}: not a directory; expected the sweep's output folder")
    if not path.exists():
        if any(out_dir.iterdir()):
            raise InputError(f"{out_dir}: not empty and not a sweep folder (no {MANIFEST}); "
                             "choose a new or empty folder")
        return {}
    try:
        data = json.loads(path.read_text())
        digest, failed = data["base_digest"], dict(data.get("failed", {}))
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError(f"{path}: damaged sweep record; remove the folder or choose another"
                         ) from None
    if digest != sweep.base_digest:
        raise InputError(f"{out_dir}: holds the runs of another base case ({data.get('base')}, "
                         f"not {sweep.base.source}, or the same resolved with other defaults "
                         "by another version); choose another folder")
    return failed


def _write_manifest(sweep: Sweep, out_dir: Path, failed: dict):
    data = dict(format="demfat-sweep", base=str(sweep.base.source), sweep=str(sweep.source),
                base_digest=sweep.base_digest, failed=failed)
    tmp = out_dir / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, out_dir / MANIFEST)


def _outline(run):
    return read_outline(run.path) if run.path.exists() else None


def _state(outline, run, failed):
    """'complete', 'failed' or 'todo' from the run's result file and the recorded failures."""
    if outline is not None:
        status = outline[0].get("status")
        return status if status in ("complete", "failed") else "todo"
    return "failed" if run.digest in failed else "todo"


def _probe(address):
    """Fail fast, with one line, when nothing listens at the scheduler's address."""
    rest = address.split("://", 1)[-1]
    host, _, port = rest.rpartition(":")
    if not address.startswith("tcp://") or not host or not port.isdigit():
        raise InputError(f"--scheduler {address}: expected tcp://HOST:PORT")
    try:
        socket.create_connection((host.strip("[]"), int(port)), CONNECT_TIMEOUT).close()
    except OSError as exc:
        raise InputError(f"--scheduler {address}: scheduler unreachable "
                         f"({exc.strerror or exc}); nothing written") from None


def _client(scheduler, workers):
    """(client, cluster): the external scheduler's, or an embedded LocalCluster's."""
    if scheduler:
        _probe(scheduler)
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InputError("demfat sweep needs dask.distributed: pip install 'demfat[sweep]'"
                         ) from None
    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT}s")
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: no dask scheduler answered ({exc}); "
                             "nothing written") from None
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
        except TimeoutError:
            client.close()
            raise InputError(f"--scheduler {scheduler}: no worker has joined this scheduler "
                             "(start one with `dask worker`); nothing written") from None
        return client, None
    import dask

    # The nanny sets MALLOC_TRIM_THRESHOLD_ = 65536 in its workers by default: glibc then hands
    # freed memory back to the system at once and faults it in again at the next allocation,
    # which made a random-plate run 18 % slower (2.8 s of system time instead of 1.1 s).
    # None unsets it (distributed.nanny._get_env_variables); the BLAS thread counts stay 1.
    with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None,
                               silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


def run_sweep(sweep: Sweep, out_dir, scheduler=None, retry_failed=False, workers=None,
              on_run=None) -> SweepOutcome:
    """Run what is not done yet, then write the summary; ``on_run(run, info)`` after each run
    (``info``: status, stop_reason, wall_time, skipped)."""
    start = time.perf_counter()
    out_dir = Path(out_dir)
    failed = _manifest(sweep, out_dir)
    todo, queued = [], set()
    outlines = {run.digest: _outline(run) for run in sweep.runs}
    for run in sweep.runs:
        state = _state(outlines[run.digest], run, failed)
        if (state == "todo" or (state == "failed" and retry_failed)) and run.digest not in queued:
            todo.append(run)
            queued.add(run.digest)
        elif on_run is not None:  # done, or the same case as a run before it: skipped
            on_run(run, dict(status=state, skipped=True))
    n_failed = 0
    if todo:
        client, cluster = _client(scheduler, workers)
        try:
            (out_dir / "runs").mkdir(parents=True, exist_ok=True)
            _write_manifest(sweep, out_dir, failed)
            n_failed = _execute(client, sweep, out_dir, todo, failed, on_run)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_manifest(sweep, out_dir, failed)
    outlines.update({run.digest: _outline(run) for run in todo})
    rows = summary_rows(sweep, outlines, failed)
    write_summary(out_dir, sweep, rows)
    return SweepOutcome(rows, len(todo), len(sweep.runs) - len(todo), n_failed,
                        time.perf_counter() - start)


def _execute(client, sweep, out_dir, todo, failed, on_run):
    from distributed import as_completed

    futures = {client.submit(run_one, r.text, f"{sweep.source} run {r.index}", str(r.path),
                             pure=False): r for r in todo}
    n_failed = 0
    for future in as_completed(futures):
        run = futures[future]
        try:
            info = future.result()
        except Exception as exc:  # the run raised on its worker, or its workers died
            text = f"{type(exc).__name__}: {exc}".splitlines()[0]
            info = dict(status="failed", stop_reason=text, wall_time=math.nan)
        failed.pop(run.digest, None)
        if info["status"] == "failed":
            n_failed += 1
            failed[run.digest] = info["stop_reason"]
        _write_manifest(sweep, out_dir, failed)
        if on_run is not None:
            on_run(run, dict(info, skipped=False))
    for run in todo:
        _drop_superseded(run.path)
    return n_failed


def _drop_superseded(path: Path):
    """Remove the ``.partial`` files that workers killed mid-run left beside ``path``, once the
    run's task has ended: every one when it ended with a result file, which supersedes them
    (the scheduler gave the task to another worker, which ran it from the start); without a
    result file (the run ended before its first history row), those that hold no history row
    either. Any other is kept (what was computed, marked running). Under the result's lock,
    so no writer is alive."""
    pattern = f"{path.name}.*.partial"
    if not any(path.parent.glob(pattern)):
        return
    try:
        with result_lock(path):
            for partial in path.parent.glob(pattern):
                if path.exists() or _holds_no_row(partial):
                    partial.unlink(missing_ok=True)
    except InputError:  # another process writes this result now: its files are its own
        pass


def _holds_no_row(partial: Path) -> bool:
    """True for a run's temporary file that holds no history row: never written (killed in
    the set-up) or a readable result with none yet."""
    try:
        if partial.stat().st_size == 0:
            return True
    except FileNotFoundError:
        return False
    outline = read_outline(partial)
    return outline is not None and len(outline[1]["N"]) == 0


def n_at(history, a_rel):
    """N (cycles) where the run's a/b (a/H) first reaches ``a_rel``, linear between rows;
    NaN beyond its final crack."""
    a, n = history["a_rel"], history["N"]
    if not len(a) or a[-1] < a_rel:
        return math.nan
    return float(np.interp(a_rel, a, n))


def summary_rows(sweep: Sweep, outlines: dict, failed: dict) -> list:
    """Inputs -> N at the chosen a_rel, final N, a and a_rel, status, stop reason, wall time;
    ``outlines``: digest -> ``read_outline`` of the run's result."""
    rows = []
    for run in sweep.runs:
        row = dict(run=run.index, digest=run.digest[:12], **run.values)
        outline = outlines.get(run.digest)
        h = outline[1] if outline is not None else {"a_rel": [], "N": [], "a": []}
        for x in sweep.a_rel:
            row[f"N_at_{x:g}"] = n_at(h, x)
        last = len(h["N"]) > 0
        row.update(final_N=float(h["N"][-1]) if last else math.nan,
                   final_a=float(h["a"][-1]) if last else math.nan,
                   final_a_rel=float(h["a_rel"][-1]) if last else math.nan)
        if outline is not None:
            a = outline[0]
            row.update(status=a.get("status"), stop_reason=a.get("stop_reason", ""),
                       wall_time=float(a.get("wall_time", math.nan)))
        else:
            row.update(status="failed" if run.digest in failed else "not run",
                       stop_reason=failed.get(run.digest, ""), wall_time=math.nan)
        row["file"] = str(Path("runs") / run.path.name)
        rows.append(row)
    return rows


def column_units(sweep: Sweep) -> dict:
    """Units of the summary's columns (those of the varied case keys from the case schema)."""
    units = {"run": "index", "digest": "", "final_N": "cycles", "final_a": "m",
             "final_a_rel": "1", "status": "", "stop_reason": "", "wall_time": "s", "file": ""}
    for x in sweep.a_rel:
        units[f"N_at_{x:g}"] = "cycles"
    for key in sweep.keys:
        table, name = key.split(".")
        field = SECTIONS[table].__dataclass_fields__[name]
        units[key] = field.metadata["units"]
    return units


def write_summary(out_dir: Path, sweep: Sweep, rows: list):
    """``summary.csv`` (one header line) and ``summary.h5`` (one dataset per column, with
    units), each written to a temporary file and renamed."""
    import h5py

    columns = list(rows[0])
    tmp = out_dir / f"{SUMMARY}.csv.tmp"
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, out_dir / f"{SUMMARY}.csv")
    units = column_units(sweep)
    tmp = out_dir / f"{SUMMARY}.h5.tmp"
    with h5py.File(tmp, "w") as f:
        f.attrs.update(format="demfat-sweep-summary", base=str(sweep.base.source),
                       sweep=str(sweep.source), columns=columns)
        for name in columns:
            values = [r[name] for r in rows]
            if all(isinstance(v, str) for v in values):
                data = np.array(values, dtype=h5py.string_dtype())
            else:
                data = np.array(values, dtype=float)
            f.create_dataset(name, data=data).attrs["units"] = units.get(name, "")
    os.replace(tmp, out_dir / f"{SUMMARY}.h5")
