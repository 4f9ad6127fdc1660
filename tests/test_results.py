"""The results file: layout, units, atomic writing, reruns, interruption and failure."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest
import tomli_w
import tomllib

from conftest import CASES, PLATE, history, run_cli
from demfat.case import load_case
from demfat.errors import NotConverged, SingularStiffness
from demfat.fatigue import HISTORY
from demfat.results import FORMAT, FORMAT_VERSION, _read_text
from demfat import simulation
from demfat.paper import plate_case


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("smoke") / "smoke.h5"
    proc = run_cli("run", CASES / "smoke.toml", "-o", out)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_summary_and_progress(smoke):
    out, proc = smoke
    assert "smoke: complete (a/b reached a_rel_max = 0.8)" in proc.stdout
    assert "final a/b" in proc.stdout and str(out) in proc.stdout
    assert "a/b =" in proc.stderr and "N =" in proc.stderr  # the progress bar


def test_layout_and_units(smoke):
    out, _ = smoke
    assert not list(out.parent.glob("*.partial"))
    with h5py.File(out) as f:
        assert f.attrs["format"] == FORMAT and f.attrs["format_version"] == FORMAT_VERSION
        assert f.attrs["status"] == "complete"
        for key in ("demfat_version", "created", "stop_reason", "wall_time", "solver"):
            assert key in f.attrs
        rows = f.attrs["steps"] + 1  # the initial state and one row per step
        for name, (per_tip, units, _) in HISTORY.items():
            ds = f["history"][name]
            assert ds.shape == ((rows, 2) if per_tip else (rows,))
            assert ds.fletcher32  # every dataset carries a checksum
            assert ds.attrs["units"] == units and ds.attrs["description"]
        for name in f["lattice"]:
            if isinstance(f["lattice"][name], h5py.Dataset):
                assert "units" in f["lattice"][name].attrs
        resolved = tomllib.loads(_read_text(f["input/resolved_toml"][()]))
        given = _read_text(f["input/case_toml"][()])
    assert given == (CASES / "smoke.toml").read_text()
    assert resolved == load_case(CASES / "smoke.toml").resolved()
    assert resolved["material"]["kn"] == 10e9 * 1.0  # default E * thickness
    assert resolved["fatigue"]["scheme"] == "consistent"
    assert resolved["fatigue"]["dD_max"] == 0.2 and resolved["fatigue"]["D1"] == 1e-4


def test_history_content(smoke):
    """The history against values known without the loop: N = 0 at a0, the intact
    delta_bar of the smoke plate's closed form (n_rows - 1) d sigma / E, and each tip's crack
    length a0 + (contacts broken) d + a_c counted from the D = 1 rows."""
    h = history(smoke[0])
    case = load_case(CASES / "smoke.toml")
    d, sp = case.packing.diameter, case.specimen
    assert h["N"][0] == 0 and h["a"][0] == pytest.approx(sp.crack_length, rel=1e-12)
    assert h["a_rel"][-1] >= 0.8 and np.all(np.diff(h["N"]) > 0)
    n_rows = round(sp.height / d)
    assert h["lattice_attrs"]["delta_bar_intact"] == pytest.approx(
        (n_rows - 1) * d * case.loading.sigma / case.material.E, rel=1e-12)
    broken_before = np.cumsum(h["tip_D"] == 1.0, axis=0) - (h["tip_D"] == 1.0)
    a_tip = sp.crack_length + broken_before * d + np.where(h["tip_D"] == 1.0, d, h["tip_a_c"])
    np.testing.assert_allclose(h["tip_a"], a_tip, rtol=1e-12)


def test_force_replaces_the_old_result(tmp_path):
    out = tmp_path / "r.h5"
    assert run_cli("run", CASES / "smoke.toml", "-o", out, "-q").returncode == 0
    created = history(out)["attrs"]["created"]
    time.sleep(0.01)
    proc = run_cli("run", CASES / "smoke.toml", "-o", out, "-q", "--force")
    assert proc.returncode == 0 and proc.stdout == ""
    assert history(out)["attrs"]["created"] != created


def test_default_output_path(tmp_path):
    proc = run_cli("run", CASES / "smoke.toml", "--quiet", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "outputs" / "smoke.h5").exists()


def test_interrupted_run_keeps_its_rows(tmp_path):
    """Ctrl-C in the loop: the file gets the rows computed so far and status interrupted."""
    calls = []

    def progress(steps, n_cycles, a_rel):
        calls.append(steps)
        if len(calls) == 3:
            raise KeyboardInterrupt

    case = load_case(CASES / "plate_d2.toml")
    out = tmp_path / "int.h5"
    summary = simulation.run_case(case, out, on_progress=progress)
    assert summary.status == "interrupted"
    h = history(out)
    assert h["attrs"]["status"] == "interrupted"
    assert len(h["N"]) == summary.steps + 1 >= calls[-1]


def test_sigint_from_the_shell(tmp_path):
    """A real SIGINT during `demfat run`: exit code 130, result marked interrupted."""
    # d = 0.5 mm (64,000 particles): a run of several seconds, long enough to be caught.
    case = plate_case(1)
    case["packing"]["diameter"] = 0.5e-3
    case_file = tmp_path / "plate_d0p5.toml"
    case_file.write_text(tomli_w.dumps(case))
    out = tmp_path / "sig.h5"
    proc = subprocess.Popen([sys.executable, "-m", "demfat", "run", case_file, "-o", out, "-q"],
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    # The temporary file is reserved empty before the set-up, written once the loop starts.
    while not any(f.stat().st_size for f in tmp_path.glob("sig.h5.*.partial")) and (
            time.time() < deadline):
        time.sleep(0.05)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    h = history(out)
    assert h["attrs"]["status"] == "interrupted" and "interrupted by the user" in (
        h["attrs"]["stop_reason"])
    assert not list(tmp_path.glob("sig.h5.*.partial"))


def _failing_at_first_tip_move(monkeypatch, error):
    """Solvers whose first commit (the first tip move) raises ``error``."""
    real = simulation.make_solver

    def failing(kind, specimen, *options):
        solver = real(kind, specimen, *options)

        def commit():
            raise error

        solver.commit = commit
        return solver

    monkeypatch.setattr(simulation, "make_solver", failing)


def test_a_solver_failure_in_the_loop_marks_the_result_failed(tmp_path, monkeypatch):
    """A solve that cannot be completed during the run: status failed, its reason and the
    rows computed before it in the result."""
    _failing_at_first_tip_move(monkeypatch, NotConverged("did not converge (test)"))
    out = tmp_path / "fail.h5"
    summary = simulation.run_case(load_case(CASES / "smoke.toml"), out)
    assert summary.status == "failed"
    h = history(out)
    assert h["attrs"]["status"] == "failed" and "converge" in h["attrs"]["stop_reason"]
    assert len(h["N"]) > 1


def test_a_stiffness_singular_as_the_cracks_grow_is_a_final_fracture(tmp_path, monkeypatch):
    """The cracks cut the specimen through (its stiffness singular after a tip move): the run
    is complete, its stop reason a final fracture naming the singular stiffness."""
    _failing_at_first_tip_move(
        monkeypatch, SingularStiffness("stiffness matrix became singular (test)"))
    out = tmp_path / "apart.h5"
    summary = simulation.run_case(load_case(CASES / "smoke.toml"), out)
    assert summary.status == "complete"
    h = history(out)
    reason = h["attrs"]["stop_reason"]
    assert h["attrs"]["status"] == "complete", reason
    assert reason.startswith("final fracture: the specimen came apart") and "singular" in reason
    assert len(h["N"]) > 1


def test_factorisation_out_of_memory_is_one_line_exit_1(tmp_path, monkeypatch):
    """SuperLU's MemoryError: one line naming the memory, exit 1; a run that fails in its
    set-up writes no result."""
    from demfat.solvers.factor import SparseFactor

    def no_memory(self, k0, order=None):
        raise MemoryError

    from typer.testing import CliRunner

    from demfat.cli import app

    monkeypatch.setattr(SparseFactor, "__init__", no_memory)
    out = tmp_path / "oom.h5"
    result = CliRunner().invoke(app, ["run", str(CASES / "smoke.toml"), "-o", str(out), "-q"])
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "does not fit in this machine's memory" in lines[0], lines
    assert result.exception is None or isinstance(result.exception, SystemExit)
    assert "no result written" in lines[0] and not list(tmp_path.iterdir())


def test_console_script_is_installed():
    """The `demfat` console script sits beside the interpreter and matches `python -m demfat`."""
    script = os.path.join(os.path.dirname(sys.executable), "demfat")
    proc = subprocess.run([script, "--version"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout == run_cli("--version").stdout
