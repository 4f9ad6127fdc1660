"""Sweeps: expansion of the sweep file, bad input, runs on an embedded and on an external
dask cluster, reruns that skip what is done, a worker killed mid-sweep."""

import contextlib
import csv
import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import CASES, one_line_error, run_cli
from demfat.case import load_case
from demfat.errors import InputError
from demfat.results import open_result
from demfat.simulation import run_case
from demfat.sweep import case_digest, load_sweep
from demfat.sweep_run import run_sweep


def _sweep_file(tmp_path, vary, extra="", base=CASES / "smoke.toml", name="sweep.toml"):
    path = tmp_path / name
    path.write_text(f'base = "{base}"\n{extra}\n[vary]\n{vary}\n')
    return path


def _table(out_dir):
    with open(out_dir / "summary.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_an_implicit_case_is_blind_to_the_explicit_solvers_keys():
    """Their defaults (or values) do not make two implicit runs different cases; an explicit
    run's do."""
    from demfat.case import parse_case

    text = (CASES / "smoke.toml").read_text()
    plain = case_digest(parse_case(text))
    assert case_digest(parse_case(text + '[solver]\ntolerance = 1e-5\nratio = "mean"\n')) == plain
    explicit = text + '[solver]\nkind = "explicit"\n'
    mean = explicit + 'ratio = "mean"\n'
    assert case_digest(parse_case(explicit)) != case_digest(parse_case(mean))


def test_runs_of_one_case_share_a_result(tmp_path):
    """Two tolerances of the explicit solver under the implicit one: one case, run once; both
    rows give its result."""
    path = _sweep_file(tmp_path, "solver.tolerance = [1e-8, 1e-10]")
    sweep = load_sweep(path, tmp_path / "out")
    assert sweep.runs[0].digest == sweep.runs[1].digest
    outcome = run_sweep(sweep, tmp_path / "out", workers=1)
    assert (outcome.ran, outcome.skipped) == (1, 1)
    first, second = outcome.rows
    assert first["status"] == second["status"] == "complete"
    assert first["file"] == second["file"] and first["final_N"] == second["final_N"]
    rerun = run_cli("sweep", path, "-o", tmp_path / "out", "-q")
    assert "2 runs: 0 run, 2 skipped" in rerun.stdout, rerun.stdout + rerun.stderr
    assert "1 run(s) the same case as another" in rerun.stdout


def test_expansion(tmp_path):
    """Lists, linear and log ranges and integer ranges; cartesian and zip; one digest per
    resolved case, blind to the result path."""
    sweep = load_sweep(_sweep_file(tmp_path, 'paris.C = {start = 1e-12, stop = 1e-10, num = 3, '
                                             'spacing = "log"}\nloading.sigma = [1e6, 2e6]\n'
                                             'fatigue.max_steps = {first = 3, last = 7, step = 2}'),
                       tmp_path / "out")
    assert len(sweep.runs) == 3 * 2 * 3
    assert sweep.keys == ["paris.C", "loading.sigma", "fatigue.max_steps"]
    np.testing.assert_allclose(sorted({r.values["paris.C"] for r in sweep.runs}),
                               [1e-12, 1e-11, 1e-10], rtol=1e-12)
    assert sorted({r.values["fatigue.max_steps"] for r in sweep.runs}) == [3, 5, 7]
    assert len({r.digest for r in sweep.runs}) == len(sweep.runs)
    assert sweep.a_rel == [0.4, 0.5, 0.6, 0.7, 0.8]  # default: above a0/b = 1/3
    zipped = load_sweep(_sweep_file(tmp_path, '"paris.C" = [1e-12, 2e-12]\n'
                                              'paris.M = {start = 1.0, stop = 2.0, num = 2}',
                                    'combine = "zip"'), tmp_path / "out")
    assert [r.values for r in zipped.runs] == [{"paris.C": 1e-12, "paris.M": 1.0},
                                               {"paris.C": 2e-12, "paris.M": 2.0}]
    smoke = load_case(CASES / "smoke.toml")
    one = load_sweep(_sweep_file(tmp_path, "paris.C = [1e-12]"), tmp_path / "elsewhere")
    assert one.runs[0].digest == case_digest(smoke)
    assert one.base_digest == case_digest(smoke, every_solver_key=True)  # either solver's keys


@pytest.mark.parametrize("vary, extra, message", [
    ("paris.CC = [1e-12]", "", r"\[vary\] paris\.CC: not a case key; did you mean 'paris\.C'"),
    ("paris.C = {start = 1e-12, stop = 2e-12, num = 0}", "", r"paris\.C: empty range"),
    ("packing.seed = {first = 5, last = 4}", "", r"packing\.seed: empty range"),
    ("fatigue.max_steps = {first = 5, last = 4}", "", r"max_steps: empty range"),
    ("paris.C = []", "", r"paris\.C: empty list"),
    ("paris.C = [1e-12, 2e-12]\nparis.M = [1.0]", 'combine = "zip"', r"lists of one length"),
    ("fatigue.a_rel_max = [0.2]", "", r"run 0 .*a_rel_max = 0.2 must exceed"),
    ("output.path = ['x.h5']", "", r"output\.path: set by the sweep"),
    ("paris.C = [1e-12]", "combin = 'zip'", r"unknown key 'combin'; did you mean 'combine'"),
    ("paris.C = [1e-12, 1e-12]", "", r"\[vary\] gives the same values more than once"),
])
def test_bad_sweep_file(tmp_path, vary, extra, message):
    """Each mistake in a sweep file is one InputError line naming the file and the key."""
    with pytest.raises(InputError, match=message) as info:
        load_sweep(_sweep_file(tmp_path, vary, extra), tmp_path / "out")
    assert "sweep.toml" in str(info.value) and "\n" not in str(info.value)
    assert not (tmp_path / "out").exists()


def test_unreachable_scheduler(tmp_path):
    """A scheduler address where nothing listens: one line, at once, nothing written."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    sweep = load_sweep(_sweep_file(tmp_path, "paris.C = [1e-12]"), tmp_path / "out")
    start = time.perf_counter()
    with pytest.raises(InputError, match=rf"tcp://127.0.0.1:{port}: scheduler unreachable"):
        run_sweep(sweep, tmp_path / "out", scheduler=f"tcp://127.0.0.1:{port}")
    assert time.perf_counter() - start < 10
    assert not (tmp_path / "out").exists()
    with pytest.raises(InputError, match="expected tcp://HOST:PORT"):
        run_sweep(sweep, tmp_path / "out", scheduler="127.0.0.1")


@pytest.fixture(scope="module")
def embedded(tmp_path_factory):
    """Four smoke-plate runs on the embedded cluster, two of which fail (the explicit solver
    allowed one sweep per equilibrium)."""
    tmp = tmp_path_factory.mktemp("embedded")
    base = tmp / "base.toml"
    base.write_text((CASES / "smoke.toml").read_text() + "\n[solver]\nmax_sweeps = 1\n")
    sweep = _sweep_file(tmp, 'paris.C = [1e-12, 2e-12]\nsolver.kind = ["implicit", "explicit"]',
                        "a_rel = [0.5, 0.7]", base=base)
    out = tmp / "out"
    proc = run_cli("sweep", sweep, "-o", out)
    return sweep, out, proc


def test_embedded_sweep(embedded):
    """Every run is in the table with its N at the chosen a/b; the failed ones are reported
    and did not stop the others; no temporary file is left."""
    sweep, out, proc = embedded
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.count("failed: explicit solver did not converge") == 2, proc.stderr
    rows = _table(out)
    assert [r["status"] for r in rows] == ["complete", "failed"] * 2
    plan = load_sweep(sweep, out)
    for row, run in zip(rows, plan.runs):
        if row["status"] != "complete":
            continue
        r = open_result(out / row["file"])
        assert r.history["N"].size and run.path.name == (out / row["file"]).name
        h = r.history
        assert float(row["N_at_0.5"]) == float(np.interp(0.5, h["a_rel"], h["N"]))
        assert float(row["final_N"]) == h["N"][-1]
    for name in ("summary.csv", "summary.h5", "sweep.json"):
        assert (out / name).exists()
    assert not list((out / "runs").glob("*.partial"))


def test_run_matches_demfat_run(embedded, tmp_path):
    """A sweep run is the run of its own case: same history, bit for bit."""
    sweep, out, _ = embedded
    run = load_sweep(sweep, out).runs[0]
    from demfat.case import parse_case

    alone = tmp_path / "alone.h5"
    run_case(parse_case(run.text, "run 0"), alone)
    np.testing.assert_array_equal(open_result(alone).history["N"],
                                  open_result(run.path).history["N"])


def test_rerun_skips(embedded):
    """The same command again skips all four runs and leaves the table as it was (its time
    is measured by benchmarks/sweep.py)."""
    sweep, out, _ = embedded
    before = _table(out)
    proc = run_cli("sweep", sweep, "-o", out, "--quiet")
    assert "0 run, 4 skipped" in proc.stdout and proc.returncode == 1
    assert _table(out) == before


def test_plot_sweep(embedded, tmp_path):
    """`demfat plot sweep DIR` draws the ensemble's a(N) and its life against paris.C."""
    from demfat.sweep_plot import sweep_figures

    written = sweep_figures(embedded[1], tmp_path)
    assert [p.name for p in written] == ["smoke_sweep_crack.png", "smoke_sweep_life.png"]
    assert all(p.stat().st_size > 10_000 for p in written)


def test_other_base_case_refused(embedded, tmp_path):
    """A sweep folder holding the runs of another base case is refused, with nothing
    written."""
    _, out, _ = embedded
    listing = sorted((p.name, p.stat().st_mtime_ns) for p in out.rglob("*"))
    other = load_sweep(_sweep_file(tmp_path, "paris.C = [1e-12]"), out)
    with pytest.raises(InputError, match="holds the runs of another base case"):
        run_sweep(other, out)
    assert sorted((p.name, p.stat().st_mtime_ns) for p in out.rglob("*")) == listing
    assert json.loads((out / "sweep.json").read_text())["base"].endswith("base.toml")


def _start(args, log):
    """A process in its own session (to be killed with its children), stderr to ``log``."""
    with open(log, "w") as f:
        return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=f,
                                start_new_session=True)


def _wait_for(predicate, timeout, what):
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


@contextlib.contextmanager
def _cluster(tmp_path, workers=2, before_workers=None):
    """A dask scheduler and ``workers`` one-thread workers, each a process of its own on
    127.0.0.1 (free ports), as the README starts them by hand; yields (address, processes);
    every process is killed at the end. ``before_workers(address)`` runs once the scheduler
    listens and no worker has joined yet."""
    dask = os.path.join(os.path.dirname(sys.executable), "dask")
    info = tmp_path / "scheduler.json"
    procs = [_start([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(info)], tmp_path / "scheduler.log")]
    try:
        _wait_for(info.exists, 60, "the scheduler")
        address = json.loads(info.read_text())["address"]
        if before_workers is not None:
            before_workers(address)
        logs = [tmp_path / f"worker{k}.log" for k in range(workers)]
        procs += [_start([dask, "worker", address, "--nthreads", "1", "--nworkers", "1",
                          "--no-dashboard"], log) for log in logs]
        _wait_for(lambda: all("Registered to" in log.read_text() for log in logs), 60,
                  f"{workers} workers")
        yield address, procs
    finally:
        for proc in procs:
            _stop(proc)


def _same_n_columns(out, ref, columns):
    rows, ref_rows = _table(out), _table(ref)
    for column in columns:
        assert [r[column] for r in rows] == [r[column] for r in ref_rows], column
    return rows


def test_external_cluster(embedded, tmp_path):
    """The embedded fixture's sweep (2 complete, 2 failed runs) sent to a scheduler and two
    workers started as separate processes: the same table, N columns bit for bit; the rerun
    skips all four."""
    sweep, embedded_out, _ = embedded
    with _cluster(tmp_path) as (address, _):
        out = tmp_path / "external"
        proc = run_cli("sweep", sweep, "-o", out, "--scheduler", address, "--quiet",
                       timeout=120)
        assert proc.returncode == 1 and "4 runs: 4 run, 0 skipped" in proc.stdout, \
            proc.stdout + proc.stderr
        rows = _same_n_columns(out, embedded_out, ("N_at_0.5", "N_at_0.7", "final_N",
                                                   "status"))
        for row in rows[::2]:  # the failed runs end before their first row: no file
            assert open_result(out / row["file"]).attrs["status"] == row["status"]
        rerun = run_cli("sweep", sweep, "-o", out, "--scheduler", address, "--quiet",
                        timeout=120)
        assert "0 run, 4 skipped" in rerun.stdout, rerun.stdout + rerun.stderr
    assert not list((out / "runs").glob("*.partial"))


@pytest.mark.slow
def test_external_cluster_and_killed_worker(tmp_path):
    """A scheduler and two workers started as separate processes on 127.0.0.1: the table's N
    columns equal the embedded cluster's bit for bit; one worker killed mid-sweep: the sweep
    completes and no result is damaged; the rerun skips every run within 3 s; --retry-failed
    runs the failed ones (here the explicit solver allowed one sweep) again. Before the
    workers join, a sweep is refused with one line."""
    base = tmp_path / "base.toml"
    base.write_text((CASES / "plate_d2.toml").read_text() + "\nmax_sweeps = 1\n")
    sweep = _sweep_file(tmp_path, 'paris.C = {start = 1e-12, stop = 2e-12, num = 6}\n'
                                  'solver.kind = ["implicit", "explicit"]', "a_rel = [0.5, 0.8]",
                        base=base)
    n_runs = 12
    embedded = run_cli("sweep", sweep, "-o", tmp_path / "embedded", "--quiet")
    assert embedded.returncode == 1 and f"{n_runs} runs: {n_runs} run" in embedded.stdout

    def refused_without_workers(address):
        one_line_error(run_cli("sweep", sweep, "-o", tmp_path / "none", "--scheduler", address),
                       "no worker has joined this scheduler")
        assert not (tmp_path / "none").exists()

    with _cluster(tmp_path, before_workers=refused_without_workers) as (address, procs):
        out = tmp_path / "external"
        runs = out / "runs"
        sweep_proc = subprocess.Popen([sys.executable, "-m", "demfat", "sweep", sweep, "-o", out,
                                       "--scheduler", address, "--quiet"],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            _wait_for(lambda: runs.exists() and len(list(runs.glob("*.h5"))) >= 2
                      and list(runs.glob("*.partial")), 120, "a run under way")
            _stop(procs[1])  # one worker and its nanny, mid-sweep
            stdout, stderr = sweep_proc.communicate(timeout=600)
        finally:
            sweep_proc.kill()
        assert sweep_proc.returncode == 1 and f"{n_runs} run, 0 skipped" in stdout, stderr
        ref = tmp_path / "embedded"
        rows = _same_n_columns(out, ref, ("N_at_0.5", "N_at_0.8", "final_N", "status"))
        assert [r["status"] for r in rows] == ["complete", "failed"] * 6
        assert not list(runs.glob("*.partial"))
        for row in rows:  # an explicit run that fails at its first equilibrium writes none
            if row["solver.kind"] == "explicit":
                assert not (out / row["file"]).exists()
                assert "no result written" in row["stop_reason"]
            else:
                assert open_result(out / row["file"]).attrs["status"] == row["status"]
        start = time.perf_counter()
        rerun = run_cli("sweep", sweep, "-o", out, "--scheduler", address, "--quiet")
        elapsed = time.perf_counter() - start
        assert f"0 run, {n_runs} skipped" in rerun.stdout and elapsed <= 3.0, elapsed
        retry = run_cli("sweep", sweep, "-o", out, "--scheduler", address, "--quiet",
                        "--retry-failed")
        assert "6 run, 6 skipped, 6 not complete" in retry.stdout, retry.stdout + retry.stderr
        assert [r["N_at_0.5"] for r in _table(out)] == [r["N_at_0.5"] for r in _table(ref)]


def test_killed_workers_partial_files_go_once_the_result_is_written(tmp_path):
    """A worker killed mid-run leaves ``<run>.h5.<pid>.<random>.partial``; once the task's rerun
    has written the result, the sweep removes it. Without a result it is kept (what the killed
    run computed) unless it holds no history row (killed in the set-up: empty, or the header
    only), and a result being written by another process keeps its files."""
    from demfat.files import result_lock
    from demfat.results import ResultWriter
    from demfat.simulation import build_specimen
    from demfat.sweep_run import _drop_superseded

    done, lost, busy = (tmp_path / f"{name}.h5" for name in ("done", "lost", "busy"))
    done.write_bytes(b"result")
    busy.write_bytes(b"result")
    stale = [tmp_path / f"{p.name}.4242.abcdefgh.partial" for p in (done, lost, busy)]
    for path in stale:
        path.write_bytes(b"rows")
    empty, header = (tmp_path / f"lost.h5.{pid}.abcdefgh.partial" for pid in (4243, 4244))
    empty.touch()
    case = load_case(CASES / "smoke.toml")
    specimen = build_specimen(case)
    ResultWriter(lost, case, specimen, specimen.n_tips, header).file.close()
    for path in (done, lost):
        _drop_superseded(path)
    with result_lock(busy):
        _drop_superseded(busy)
    assert [path.exists() for path in stale] == [False, True, True]
    assert not empty.exists() and not header.exists()
    assert done.read_bytes() == b"result"


def test_run_imports_neither_dask_nor_the_vtk_writer(tmp_path):
    """`demfat run` and `demfat info` start without dask, distributed or pyevtk: those are
    imported only by `sweep` and `export vtk`, so they add nothing to a run's start-up."""
    script = ("import sys\nfrom demfat.cli import main\n"
              "for argv in (['run', sys.argv[1], '-o', sys.argv[2], '--quiet'],"
              " ['info', sys.argv[2]]):\n"
              "    sys.argv = ['demfat', *argv]\n"
              "    try:\n        main()\n    except SystemExit as e:\n        assert not e.code\n"
              "print(sorted({m.split('.')[0] for m in sys.modules}"
              " & {'dask', 'distributed', 'pyevtk', 'vtk'}))\n")
    proc = subprocess.run([sys.executable, "-c", script, str(CASES / "smoke.toml"),
                           str(tmp_path / "smoke.h5")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
