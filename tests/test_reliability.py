"""Nothing lost, nothing crashes: concurrent writers, atomic results, checksums, kill -9,
Ctrl-C in the set-up, unwritable outputs, and the one-line refusals of bad input."""

import errno
import hashlib
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import tomli_w
from typer.testing import CliRunner

from conftest import CASES, history
from demfat import simulation
from demfat.case import NAME_MAX, load_case
from demfat.cli import app
from demfat.errors import SingularStiffness
from demfat.files import result_lock
from demfat.paper import plate_case
from demfat.results import open_result

SMOKE = (CASES / "smoke.toml").read_text()


def cli(*args):
    """Run a command in-process; (exit code, lines printed)."""
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output
    return result.exit_code, [line for line in result.output.splitlines() if line.strip()]


def refused(*args, code=2):
    """The one line of a command refused with ``code``."""
    status, lines = cli(*args)
    assert status == code and len(lines) == 1, (status, lines)
    return lines[0]


def digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def popen(*args):
    return subprocess.Popen([sys.executable, "-m", "demfat", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(test, timeout=120.0, step=0.002):
    deadline = time.monotonic() + timeout
    while not test():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(step)


def large_plate(tmp_path, diameter, name="large"):
    """The Sec. 4.1 plate at a small diameter: a run of many seconds."""
    case = plate_case(1)
    case["packing"]["diameter"] = diameter
    case["case"]["name"] = name
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(case))
    return path


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A complete smoke result, compared with the theory (it has /theory)."""
    out = tmp_path_factory.mktemp("done") / "smoke.h5"
    summary = simulation.run_case(load_case(CASES / "smoke.toml"), out)
    assert summary.status == "complete"
    assert cli("compare", "theory", out)[0] == 0
    return out, summary


def copy_of(done, tmp_path, name="r.h5"):
    out = tmp_path / name
    shutil.copyfile(done[0], out)
    return out


# -- 1. concurrent writers ------------------------------------------------------------------
def test_second_writer_is_refused_while_the_lock_is_held(tmp_path):
    """A run refuses (one line, exit 2) an output another process is writing."""
    out = tmp_path / "same.h5"
    with result_lock(out):
        line = refused("run", CASES / "smoke.toml", "-o", out, "-q")
    assert "another demfat process is writing this result" in line and str(out) in line
    assert not out.exists() and not list(tmp_path.glob("*.partial"))


def test_two_real_processes_writing_one_result(tmp_path):
    """Two `demfat run -o same.h5` at once: the second refuses while the first runs, and the
    first one's result is readable afterwards."""
    out = tmp_path / "same.h5"
    # 64,000 particles: still running when the second process, started after it, checks.
    first = popen("run", large_plate(tmp_path, 0.5e-3), "-o", out, "-q")
    wait_for(lambda: out.with_name("same.h5.lock").exists())
    second = subprocess.run([sys.executable, "-m", "demfat", "run", CASES / "smoke.toml", "-o",
                             out, "-q"], capture_output=True, text=True, timeout=120)
    first.send_signal(signal.SIGINT)
    first.communicate(timeout=120)
    assert second.returncode == 2 and "Traceback" not in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1
    assert "another demfat process is writing this result" in second.stderr
    if out.exists():  # interrupted in the loop (its rows kept), or done before the signal
        status = open_result(out, require_complete=False).attrs["status"]
        assert status in ("interrupted", "complete"), status
    assert not list(tmp_path.glob("same.h5*.partial")) and not out.with_name(
        "same.h5.lock").exists()


# -- 6. the case file and foreign files are never overwritten --------------------------------
def test_run_never_overwrites_its_case_file(tmp_path):
    """`demfat run case.toml -o case.toml --force` refuses and leaves the case file as it
    was."""
    case = tmp_path / "case.toml"
    case.write_text(SMOKE)
    line = refused("run", case, "-o", case, "--force")
    assert "is the case file of this run" in line
    assert case.read_text() == SMOKE


def test_force_replaces_only_a_demfat_result(tmp_path):
    """--force refuses to replace an existing file that is not a demfat result."""
    out = tmp_path / "notes.h5"
    out.write_text("my notes")
    line = refused("run", CASES / "smoke.toml", "-o", out, "--force")
    assert "is not a demfat result" in line and out.read_text() == "my notes"


# -- 2. a run that ends in its set-up --------------------------------------------------------
def test_failure_in_the_set_up_keeps_the_earlier_result(tmp_path, monkeypatch, done):
    """A --force run that fails before its first step (singular stiffness) exits 1 with one
    line and leaves the earlier result byte for byte."""
    out = copy_of(done, tmp_path)
    before = digest(out)

    def singular(*args, **kw):
        raise SingularStiffness("stiffness matrix is singular at the initial damage (test)")

    monkeypatch.setattr(simulation, "make_solver", singular)
    line = refused("run", CASES / "smoke.toml", "-o", out, "--force", "-q", code=1)
    assert "singular" in line and "earlier result is unchanged" in line
    assert digest(out) == before and not list(tmp_path.glob("*.partial"))


def test_overflowing_paris_rate_is_refused_before_running(tmp_path):
    """Keys within their bounds whose Paris rate at a0 overflows: validate and run refuse."""
    case = tmp_path / "over.toml"
    case.write_text(SMOKE.replace("C = 1e-12", "C = 1.0").replace(
        "M = 1.25", "M = 100\nK_ref = 1e-3").replace("sigma = 1e6", "sigma = 1e10"))
    assert "Paris rate (Eq. 16) of inf" in refused("validate", case)
    assert "Paris rate" in refused("run", case, "-o", tmp_path / "o.h5")
    assert not list(tmp_path.glob("o.h5*"))


def test_overflowing_block_rate_is_refused_before_running(tmp_path):
    """A block whose peak is so far above the reference load that its rate factor (s g(R))^M
    overflows, though the reference rate is finite: validate refuses, naming [loading]."""
    case = tmp_path / "blocks.toml"
    text = (CASES / "plate_blocks.toml").read_text()
    case.write_text(text.replace("M = 1.25", "M = 100\nK_ref = 2e5").replace(
        "max = 0.7e6", "max = 1e10"))
    line = refused("validate", case)
    assert "[loading] the largest block" in line and "gives inf" in line


# -- 4. name length --------------------------------------------------------------------------
def test_case_name_too_long_for_its_file_names(tmp_path, monkeypatch):
    """validate refuses a [case] name of 252 characters (run would fail on Errno 36); the
    longest admitted name runs, its temporary file and figures fitting NAME_MAX."""
    case = tmp_path / "long.toml"
    case.write_text(SMOKE.replace('name = "smoke"', f'name = "{"n" * 252}"'))
    assert "[case] name: 252 characters" in refused("validate", case)
    case.write_text(SMOKE.replace('name = "smoke"', f'name = "{"n" * NAME_MAX}"')
                    .replace("a_rel_max = 0.8", "a_rel_max = 0.5"))
    monkeypatch.chdir(tmp_path)
    status, lines = cli("run", case, "-q")
    assert status == 0, lines
    out = tmp_path / "outputs" / f"{'n' * NAME_MAX}.h5"
    assert cli("plot", "damage", out, "-o", tmp_path / "figures")[0] == 0


# -- 3. outputs that cannot be written -------------------------------------------------------
def test_unwritable_run_output(tmp_path):
    """run: a regular file used as a folder, and /proc: one line, exit 2."""
    plain = tmp_path / "plain"
    plain.write_text("")
    for out in (plain / "r.h5", "/proc/demfat-r.h5"):
        assert str(out) in refused("run", CASES / "smoke.toml", "-o", out, "-q")


def test_unwritable_plot_reproduce_calibrate(tmp_path, done):
    """plot, reproduce and calibrate into a place that cannot hold files: one line, exit 2,
    before any long work."""
    plain = tmp_path / "plain"
    plain.write_text("")
    for folder in (plain / "figs", "/proc/demfat-figs"):
        assert "cannot write the figures" in refused("plot", done[0], "-o", folder)
    assert "cannot write the reproduction" in refused("reproduce", "plate", "-o",
                                                      "/proc/demfat-rep")
    data = tmp_path / "data.csv"
    data.write_text("N,a\n10,0.0323\n100,0.034\n200,0.036\n")
    assert "cannot write the calibrated case" in refused(
        "calibrate", CASES / "beam_bazant_xu.toml", data, "-o", "/proc/demfat-cal.toml")


def test_compare_on_a_read_only_filesystem(tmp_path, monkeypatch, done):
    """compare cannot write its copy (read-only filesystem): one line, exit 2, result
    unchanged."""
    import tempfile

    out = copy_of(done, tmp_path)
    before = digest(out)

    def read_only(*args, **kw):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    assert "Read-only file system" in refused("compare", "theory", out)
    assert digest(out) == before


# -- 5. checksums ----------------------------------------------------------------------------
def test_garbage_inside_a_result_is_detected(tmp_path, done):
    """5,000 garbage bytes in the middle of a result: info, compare and plot say "damaged
    result" on one line, exit 2, and leave the file as it is."""
    out = copy_of(done, tmp_path)
    data = bytearray(out.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 5000] = bytes((7 * i + 3) % 256 for i in range(5000))
    out.write_bytes(bytes(data))
    before = digest(out)
    for args in (("info", out), ("compare", "theory", out), ("compare", "compliance", out),
                 ("plot", out, "-o", tmp_path / "figs")):
        assert "damaged result" in refused(*args), args
    assert digest(out) == before and not list(tmp_path.glob("r.h5.*"))


def test_compare_rewrites_through_a_unique_copy(tmp_path, done):
    """compare replaces the result by a complete copy (a new inode), leaving no temporary file,
    and the rewritten result verifies."""
    import os

    out = copy_of(done, tmp_path)
    inode = os.stat(out).st_ino
    assert cli("compare", "theory", out)[0] == 0
    assert os.stat(out).st_ino != inode and not list(tmp_path.glob("r.h5.*"))
    assert open_result(out).complete


# -- 11. kill -9 -----------------------------------------------------------------------------
def test_kill_9_during_a_run_keeps_the_earlier_result(tmp_path, done):
    """kill -9 of a --force run in its loop: the earlier result opens, verifies and is
    unchanged byte for byte."""
    out = copy_of(done, tmp_path)
    before = digest(out)
    proc = popen("run", large_plate(tmp_path, 1e-3), "-o", out, "-q", "--force")
    wait_for(lambda: any(f.stat().st_size for f in tmp_path.glob("r.h5.*.partial")))
    time.sleep(0.3)
    proc.kill()
    proc.communicate(timeout=60)
    assert digest(out) == before and open_result(out).complete


def test_kill_9_during_a_compare_keeps_the_earlier_result(tmp_path, done):
    """kill -9 of `compare compliance` while it writes its copy: the earlier result opens and
    verifies."""
    out = copy_of(done, tmp_path)
    proc = popen("compare", "compliance", out)
    wait_for(lambda: list(tmp_path.glob("r.h5.*.tmp")) or proc.poll() is not None,
             step=0.0005)
    proc.kill()
    proc.communicate(timeout=60)
    assert open_result(out).complete


# -- 7. Ctrl-C in the set-up -----------------------------------------------------------------
def sigint_latency(tmp_path, diameter, delay):
    """Seconds from a SIGINT sent ``delay`` s into the set-up to the process's exit, and its
    exit code and stderr."""
    out = tmp_path / "big.h5"
    proc = popen("run", large_plate(tmp_path, diameter), "-o", out, "-q")
    wait_for(lambda: list(tmp_path.glob("big.h5.*.partial")))
    time.sleep(delay)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    return time.monotonic() - sent, proc.returncode, err


def test_ctrl_c_during_the_set_up_is_honoured_at_once(tmp_path):
    """SIGINT during the set-up of a 64,000-particle plate ends the run within 1 s
    (measured about 0.1 s), exit 130, one line, nothing written."""
    latency, code, err = sigint_latency(tmp_path, 0.5e-3, 0.3)
    assert code == 130 and "Traceback" not in err, err
    assert "interrupted by the user during the set-up" in err and len(err.splitlines()) == 1
    assert latency < 1.0, latency
    assert not list(tmp_path.glob("big.h5*"))


def test_a_signal_before_the_run_looks_at_its_stop_request_stops_at_once():
    """Ctrl-C before the run first polls the request (imports, case checks: nothing computed)
    raises at once; after that the first one only asks the loop to stop, the second raises."""
    from demfat.cli import _StopRequest

    early = _StopRequest()
    with pytest.raises(KeyboardInterrupt):
        early(signal.SIGINT, None)
    stop = _StopRequest()
    assert not stop.is_set()
    stop(signal.SIGINT, None)
    assert stop.is_set()
    with pytest.raises(KeyboardInterrupt):
        stop(signal.SIGINT, None)


#: `demfat run` with lines on stderr at the start and the end of the factorisation.
MARKED_RUN = Path(__file__).resolve().parents[1] / "benchmarks" / "marked_run.py"


def sigint_in_the_factorisation(tmp_path, diameter, delay):
    """(latency, exit code, stderr lines without the markers, factorisation ended before
    the signal) of a SIGINT sent ``delay`` s after the factorisation starts."""
    proc = subprocess.Popen([sys.executable, str(MARKED_RUN), "run",
                             str(large_plate(tmp_path, diameter)), "-o",
                             str(tmp_path / "big.h5"), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while "marker: factorising" not in proc.stderr.readline():
        assert proc.poll() is None, proc.communicate()
    time.sleep(delay)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    latency = time.monotonic() - sent
    lines = [line for line in err.splitlines() if not line.startswith("marker:")]
    return latency, proc.returncode, lines, "marker: factorised" in err


def test_ctrl_c_during_the_factorisation_is_honoured_within_1_s(tmp_path):
    """SIGINT 1 s into CHOLMOD's factorisation of a 144,000-particle plate (3-6 s on this
    loaded machine) ends the run within 1 s (measured 0.1-0.25 s; 2.3 s through cvxopt,
    which holds the interpreter lock to the end), exit 130, one line, nothing written."""
    latency, code, lines, ended = sigint_in_the_factorisation(tmp_path, 1 / 3000, 1.0)
    assert code == 130 and not ended, (code, ended, lines)
    assert len(lines) == 1 and "interrupted by the user during the set-up" in lines[0], lines
    assert latency < 1.0, latency
    assert not list(tmp_path.glob("big.h5*"))


@pytest.mark.slow
def test_ctrl_c_during_the_set_up_of_256k_particles(tmp_path):
    """The same at d = 0.25 mm (256,000 particles, set-up of 11-13 s), signalled 2 s in."""
    latency, code, err = sigint_latency(tmp_path, 0.25e-3, 2.0)
    assert code == 130 and "during the set-up" in err, err
    assert latency < 1.0, latency


# -- 8, 9, 10 --------------------------------------------------------------------------------
def test_step_count_agrees_between_summary_and_info(tmp_path, done):
    """The run summary, `demfat info` and the steps attribute give one step count (the
    history holds one row more: the initial state)."""
    out, summary = done
    status, lines = cli("info", out)
    steps = next(line.split()[1] for line in lines if line.startswith("steps"))
    h = history(out)
    assert int(steps) == summary.steps == h["attrs"]["steps"] == len(h["N"]) - 1


def test_calibrate_blames_data_below_a0(tmp_path):
    """calibrate with a point below a0 names the CSV, the row and a0 (not the case)."""
    data = tmp_path / "low.csv"
    data.write_text("N,a\n10,0.0323\n100,0.030\n200,0.036\n")
    line = refused("calibrate", CASES / "beam_bazant_xu.toml", data)
    assert str(data) in line and "data row 2" in line and "a0 = 0.0323 m" in line


def test_run_help_names_its_default():
    """`run --help` prints the default output in full (rich markup had eaten "[output]")."""
    status, lines = cli("run", "--help")
    text = " ".join(" ".join(lines).split())
    assert status == 0 and "default:  path" not in text
    assert "the case's output" in text and "outputs/<case name>.h5" in text


def test_version_1_results_are_still_read(tmp_path, done):
    """A format-version-1 result (TOML texts as scalar strings) still opens."""
    import h5py

    out = copy_of(done, tmp_path)
    with h5py.File(out, "r+") as f:
        for key in ("case_toml", "resolved_toml"):
            text = f["input"][key][()].tobytes().decode()
            del f["input"][key]
            f["input"].create_dataset(key, data=text)
        f.attrs["format_version"] = 1
    r = open_result(out)
    assert r.case_toml == SMOKE and r.attrs["format_version"] == 1
