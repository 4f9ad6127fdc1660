"""`demfat run CASE --resume RESULT.h5`: a run stopped mid-way and resumed writes the history of
the uninterrupted run bit for bit (both solvers, both schemes, spectra, two tips, frames, a
state older than the rows, a real SIGINT), and every result that cannot be resumed is refused
with one line."""

import re
import shutil
import signal
import subprocess
import sys
import time
import tomllib

import h5py
import numpy as np
import pytest
import tomli_w

from conftest import CASES
from test_reliability import cli, refused
from demfat.case import load_case
from demfat.resume import first_difference
from demfat.simulation import run_case

SMOKE = tomllib.loads((CASES / "smoke.toml").read_text())


@pytest.fixture(autouse=True)
def state_at_every_block(monkeypatch):
    """A state stored after every block of rows, however fast (fatigue.STATE_INTERVAL), as on
    a long run: the tests stop and resume at those states."""
    from demfat import fatigue

    monkeypatch.setattr(fatigue, "STATE_INTERVAL", 0.0)


def smoke(tmp_path, name="case", **sections):
    """The smoke plate with some keys changed (section -> {key: value})."""
    case = {k: dict(v) if isinstance(v, dict) else v for k, v in SMOKE.items()}
    for section, keys in sections.items():
        case.setdefault(section, {}).update(keys)
    path = tmp_path / f"{name}.toml"
    path.write_text(tomli_w.dumps(case))
    return path


def datasets(path, group):
    """Every dataset under ``group`` of a result, by name."""
    out = {}
    with h5py.File(path, "r") as f:
        if isinstance(f.get(group), h5py.Dataset):
            out[group] = f[group][()]
        elif group in f:
            f[group].visititems(lambda name, obj: out.__setitem__(name, obj[()])
                                if isinstance(obj, h5py.Dataset) else None)
    return out


def assert_same_run(a, b):
    """The two results hold the same history, crack paths, final damage and frames, bit for
    bit (NaN equal to NaN: p and G of the initial row)."""
    for group in ("history", "lattice/crack_paths", "frames", "events"):
        x, y = datasets(a, group), datasets(b, group)
        assert x.keys() == y.keys(), group
        for name in x:
            assert x[name].dtype == y[name].dtype and x[name].shape == y[name].shape, name
            if x[name].dtype.kind == "f":
                assert np.array_equal(x[name], y[name], equal_nan=True), f"{group}/{name}"
            else:
                assert np.array_equal(x[name], y[name]), f"{group}/{name}"
    assert np.array_equal(datasets(a, "lattice")["final_damage"],
                          datasets(b, "lattice")["final_damage"])


def stop_and_resume(case_path, tmp_path, fraction):
    """(uninterrupted result, the run stopped after that fraction of its steps then resumed,
    the step it stopped after)."""
    case = load_case(case_path)
    full = run_case(case, tmp_path / "full.h5")
    assert full.status == "complete"
    stop_after = int(fraction * full.steps)
    part = run_case(case, tmp_path / "part.h5", stop_after=stop_after)
    assert (part.status, part.steps) == ("interrupted", stop_after)
    with h5py.File(tmp_path / "part.h5", "r") as f:
        assert f.attrs["status"] == "interrupted"
        assert f["state"].attrs["rows"] == stop_after + 1 == len(f["history/N"])
    resumed = run_case(case, resume=tmp_path / "part.h5")
    assert (resumed.status, resumed.steps) == ("complete", full.steps)
    return tmp_path / "full.h5", tmp_path / "part.h5", stop_after


@pytest.mark.parametrize("sections, fraction", [
    ({}, 0.5),  # consistent scheme, step by step
    ({"fatigue": {"scheme": "paper"}}, 0.95),  # compiled steps; the state after a flush
    pytest.param({"solver": {"kind": "explicit"}}, 0.5,  # the warm start of dynamic relaxation
                 marks=pytest.mark.explicit),
    ({"output": {"frames": 2}}, 0.6),  # frames before and after the stop
    ({"loading": {"block": [{"cycles": 10, "max": 1e6, "R": 0.0},  # spectrum blocks
                            {"cycles": 10, "max": 0.7e6, "R": 0.0}]}}, 0.5),
], ids=["consistent", "paper", "explicit", "frames", "spectrum"])
def test_stopped_and_resumed_run_equals_the_uninterrupted_run(tmp_path, sections, fraction):
    full, resumed, stop = stop_and_resume(smoke(tmp_path, **sections), tmp_path, fraction)
    assert_same_run(full, resumed)
    with h5py.File(resumed, "r") as f:
        assert f.attrs["status"] == "complete" and f.attrs["resumes"] == 1
    if sections.get("fatigue"):  # stopped after the state written at 4096 rows
        assert stop > 4096


def test_two_tips_on_a_hexagonal_packing(tmp_path):
    """Two cracks growing toward each other (tips moving in different steps, the base of the
    implicit solver built over several commits), stopped between two tip moves."""
    case = tomllib.loads((CASES / "two_cracks_random.toml").read_text())
    case["packing"] = {"kind": "hex", "diameter": 0.003}
    path = tmp_path / "two.toml"
    path.write_text(tomli_w.dumps(case))
    full, resumed, _ = stop_and_resume(path, tmp_path, 0.6)
    assert_same_run(full, resumed)


@pytest.mark.parametrize("interval, rows", [(0.0, 4097), (1e9, 1)],
                         ids=["every-block", "first-step-only"])
def test_state_older_than_the_rows(tmp_path, monkeypatch, interval, rows):
    """An interrupt that lands mid-step (a second Ctrl-C, here raised from the progress
    report) keeps the rows computed and the last state stored: that of the last block of rows
    (4096) or, where STATE_INTERVAL has not passed since the first step, the first step's;
    the resumed run drops the rows after that state and computes them again."""
    from demfat import fatigue

    monkeypatch.setattr(fatigue, "STATE_INTERVAL", interval)
    case = load_case(smoke(tmp_path, fatigue={"scheme": "paper"}))
    run_case(case, tmp_path / "full.h5")

    def hard_stop(steps, n_cycles, a_rel):
        if steps >= 4300:
            raise KeyboardInterrupt

    part = run_case(case, tmp_path / "part.h5", on_progress=hard_stop)
    assert part.status == "interrupted" and part.steps >= 4300
    with h5py.File(tmp_path / "part.h5", "r") as f:
        assert f["state"].attrs["rows"] == rows < len(f["history/N"])
    assert run_case(case, resume=tmp_path / "part.h5").status == "complete"
    assert_same_run(tmp_path / "full.h5", tmp_path / "part.h5")


def test_sigint_then_resume(tmp_path):
    """A real SIGINT to `demfat run` mid-loop: exit 130, status interrupted; `--resume`
    completes it with the uninterrupted run's history. A signal that lands in the set-up
    (on a slow machine the partial file's first bytes come while the lattice is still being
    written into it, before the loop) leaves no result, as documented; one that comes after
    the run ended finds it complete. Either way it is sent again in a new run, later or
    earlier, halving the interval between the two until it lands in the loop."""
    case = smoke(tmp_path, fatigue={"scheme": "paper", "step_control": "fixed",
                                    "dD_max": 1e-4})
    run_case(load_case(case), tmp_path / "full.h5")
    out = tmp_path / "part.h5"
    early, late, delay = 0.0, None, 0.05  # s after the partial file appears
    for _ in range(8):
        stderr = _interrupted_run(case, out, tmp_path, delay)
        if not out.exists():
            assert "during the set-up; no result written" in stderr, stderr
            assert not list(tmp_path.glob("part.h5*"))
            early = delay
        else:
            with h5py.File(out, "r") as f:
                status = f.attrs["status"]
            if status == "interrupted":
                break
            assert status == "complete"
            out.unlink()
            late = delay
        delay = 10 * delay if late is None else (early + late) / 2
    else:
        pytest.skip(f"no signal landed in the loop (in the set-up up to {early:.3g} s, "
                    f"after the end from {late} s)")
    assert run_case(load_case(case), resume=out).status == "complete"
    assert_same_run(tmp_path / "full.h5", out)


def _interrupted_run(case, out, folder, delay):
    """Standard error of `demfat run case -o out` sent SIGINT ``delay`` s after its partial
    file appears in ``folder``; the exit code asserted 130 (0 where the run ended first)."""
    proc = subprocess.Popen([sys.executable, "-m", "demfat", "run", case, "-o", out, "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not any(h5py.is_hdf5(p) for p in folder.glob(f"{out.name}.*.partial")
                      if p.stat().st_size):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.01)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130 or (out.exists() and proc.returncode == 0), stderr
    return stderr


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    """A smoke result stopped after 5 steps, and the complete one."""
    tmp = tmp_path_factory.mktemp("stopped")
    case = smoke(tmp)
    run_case(load_case(case), tmp / "done.h5")
    run_case(load_case(case), tmp / "part.h5", stop_after=5)
    return case, tmp


def test_resume_to_another_file(stopped, tmp_path):
    """-o: the continued run goes there; the interrupted result stays as it was."""
    case, tmp = stopped
    before = (tmp / "part.h5").read_bytes()
    status, lines = cli("run", case, "--resume", tmp / "part.h5", "-o", tmp_path / "out.h5",
                        "-q")
    assert status == 0, lines
    assert (tmp / "part.h5").read_bytes() == before
    assert_same_run(tmp / "done.h5", tmp_path / "out.h5")
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob("*.lock"))


def test_a_state_written_before_the_pins_is_resumed(stopped, tmp_path):
    """A state without the free bodies' datasets, of a run that never factorised again: its
    continuation is still the uninterrupted run."""
    case, tmp = stopped
    part = _changed(tmp / "part.h5", tmp_path, _without_pins)
    assert run_case(load_case(case), resume=part).status == "complete"
    assert_same_run(tmp / "done.h5", part)


def test_a_result_stored_with_the_explicit_solvers_keys_is_resumed(stopped, tmp_path):
    """An implicit run's resolved case written while it held the explicit solver's keys, with
    other values than today's defaults: those keys do not change an implicit run, and its
    continuation is the uninterrupted run."""
    case, tmp = stopped
    part = _changed(tmp / "part.h5", tmp_path, _explicit_keys_stored)
    assert run_case(load_case(case), resume=part).status == "complete"
    assert_same_run(tmp / "done.h5", part)


def test_explicit_keys_count_only_for_the_explicit_solver():
    implicit = 'schema_version = 1\n[solver]\nkind = "implicit"\n'
    stored = implicit + 'ratio = "mean"\ntolerance = 1e-05\n'
    assert first_difference(stored, implicit) is None
    explicit = stored.replace('"implicit"', '"explicit"')
    name, old, new = first_difference(explicit, explicit.replace('"mean"', '"max"'))
    assert (name, old, new) == ("[solver] ratio", "mean", "max")


def _explicit_keys_stored(path):
    from demfat.result_groups import _text

    with h5py.File(path, "r+") as f:
        resolved = tomllib.loads(bytes(f["input/resolved_toml"][()]).decode())
        resolved["solver"].update(damping="local", tolerance=1e-5, ratio="mean")
        del f["input/resolved_toml"]
        _text(f["input"], "resolved_toml", tomli_w.dumps(resolved))


def _without_pins(path):
    with h5py.File(path, "r+") as f:
        for name in ("fixed_pins", "pins", "pin_bonds", "spring_dofs"):
            del f["state/solver"][name]


def _changed(path, tmp_path, edit):
    out = tmp_path / path.name
    shutil.copyfile(path, out)
    edit(out)
    return out


def _no_state(path):
    with h5py.File(path, "r+") as f:
        del f["state"]
        f.attrs["format_version"] = 2


def _half_state(path):
    with h5py.File(path, "r+") as f:
        f["state"].attrs["rows"] = -1


def _failed(path):
    with h5py.File(path, "r+") as f:
        f.attrs["status"] = "failed"


def _rows_missing(path):
    with h5py.File(path, "r+") as f:
        for ds in f["history"].values():
            ds.resize(3, axis=0)


def _before_the_pins(path):
    """A state as written before the solver's factorisations were kept in it, of a run that
    had factorised again for a free body: a committed change not in the base."""
    _without_pins(path)
    with h5py.File(path, "r+") as f:
        solver = f["state/solver"]
        outside = np.setdiff1d(np.flatnonzero(solver["damage_base"][()] == 0.0),
                               solver["base_ids"][()])[0]
        solver["damage_base"][outside] = 1.0


def _truncated(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


@pytest.mark.parametrize("edit, needle", [
    (None, r"the run is complete \(a/b reached a_rel_max = 0.8\); there is nothing to resume"),
    (_no_state, r"holds no loop state \(format version 2.*cannot be resumed"),
    (_half_state, r"loop state was being written when the run ended"),
    (_failed, r"the run failed"),
    (_rows_missing, r"damaged loop state \(solver 'implicit', 6 rows of 3\)"),
    (_truncated, r"damaged result|not an HDF5 file"),
    (_before_the_pins, r"factorised again for a free body, which this format did not"),
], ids=["complete", "no-state", "half-written-state", "failed", "rows-missing", "damaged",
        "before-the-pins"])
def test_refused_results(stopped, tmp_path, edit, needle):
    """One line, exit 2, the result unchanged."""
    case, tmp = stopped
    path = tmp / "done.h5" if edit is None else _changed(tmp / "part.h5", tmp_path, edit)
    before = path.read_bytes()
    line = refused("run", case, "--resume", path)
    assert re.search(rf"{path.name}: .*{needle}", line), line
    assert path.read_bytes() == before


def test_refused_foreign_files(stopped, tmp_path):
    case, tmp = stopped
    notes = tmp_path / "notes.h5"
    notes.write_text("not a result")
    assert "notes.h5: not an HDF5 file" in refused("run", case, "--resume", notes)
    assert "none.h5: no such result file" in refused("run", case, "--resume",
                                                     tmp_path / "none.h5")


@pytest.mark.parametrize("sections, needle", [
    ({"fatigue": {"a_rel_max": 0.7}}, r"\[fatigue\] a_rel_max = 0.8 in the result, 0.7 in"),
    ({"packing": {"diameter": 0.004}}, r"\[packing\] diameter = 0.002 in the result, 0.004"),
    ({"solver": {"kind": "explicit"}}, r"\[solver\] kind = 'implicit' in the result"),
    ({"loading": {"block": [{"cycles": 10, "max": 1e6, "R": 0.0}]}},
     r"\[loading\] block = \(absent\) in the result, \[\{'cycles': 10, "),
], ids=["a_rel_max", "diameter", "solver", "spectrum"])
def test_refused_another_case(stopped, tmp_path, sections, needle):
    """The first key where the case differs from the result's, named; nothing written."""
    _, tmp = stopped
    before = (tmp / "part.h5").read_bytes()
    other = smoke(tmp_path, "other", **sections)
    line = refused("run", other, "--resume", tmp / "part.h5")
    assert "part.h5: result of another case: " in line and re.search(needle, line), line
    assert (tmp / "part.h5").read_bytes() == before
    assert not list(tmp.glob("*.partial"))


def test_implicit_solver_restored_bit_for_bit(tmp_path):
    """The implicit solver's base rebuilt from a checkpoint, batch by batch, has the same G0,
    x_b and active update, bit for bit, as the solver that committed them; committing the same
    contacts one by one gives another G0 (the batches are part of the arithmetic)."""
    from demfat.simulation import build_specimen
    from demfat.solvers.implicit import ImplicitSolver

    sp = build_specimen(load_case(smoke(tmp_path)))
    ids = np.random.default_rng(1).choice(sp.packing.n_contacts, 12, replace=False)
    solver = ImplicitSolver.for_specimen(sp)
    for batch, d in ((ids[:5], 0.5), (ids[5:9], 0.3), (ids[9:], 1.0)):
        solver.set_damage(batch, d)
        solver.commit()
    solver.set_damage(ids[[2, 10]], 0.2)  # an active update on the base, in this order
    solver.set_damage(sp.tips, 0.1)
    restored = ImplicitSolver.for_specimen(sp)
    restored.restore(solver.checkpoint())
    for name in ("g0", "hb", "hx", "rb", "w", "damage"):
        assert np.array_equal(getattr(solver._base, name), getattr(restored._base, name)), name
    assert np.array_equal(solver._d, restored._d)
    query = np.concatenate([ids[[2, 10]], sp.tips])
    assert restored.delta_bar() == solver.delta_bar()
    for x, y in zip(solver.contact_displacements(query), restored.contact_displacements(query)):
        assert np.array_equal(x, y)
    one_by_one = ImplicitSolver.for_specimen(sp)
    for c in ids:
        one_by_one.set_damage([c], 0.5)
        one_by_one.commit()
    assert not np.array_equal(one_by_one._base.g0, solver._base.g0)


@pytest.mark.slow
@pytest.mark.parametrize("stop, held", [(600, "pending_damage"), (1300, "reference_damage")],
                         ids=["under-way", "factorised"])
def test_resumed_after_a_free_body_factorisation(tmp_path, monkeypatch, stop, held):
    """The 5,000-disc plate of benchmarks/cracks.py, whose implicit solver starts a
    factorisation for a free body at step 386 and takes it at step 1,182: stopped while it
    is under way (600) or after (1,300) and resumed, the uninterrupted run bit for bit
    (before the checkpoint held the factorisation, the resumed run took another history)."""
    monkeypatch.syspath_prepend(str(CASES.parent / "benchmarks"))
    from cracks import case_text

    case = tmp_path / "four_cracks.toml"
    case.write_text(case_text(5000))
    full = run_case(load_case(case), tmp_path / "full.h5")
    part = run_case(load_case(case), tmp_path / "part.h5", stop_after=stop)
    assert part.status == "interrupted"
    with h5py.File(tmp_path / "part.h5", "r") as f:
        assert held in f["state/solver"]
    resumed = run_case(load_case(case), resume=tmp_path / "part.h5")
    assert (resumed.status, resumed.steps) == (full.status, full.steps)
    assert_same_run(tmp_path / "full.h5", tmp_path / "part.h5")


def test_a_state_written_again_rewrites_only_the_chunks_that_changed(tmp_path, monkeypatch):
    """``write_state`` with what the file holds: of a long 1-D array only the chunks where it
    differs (bit for bit: -0.0 against 0.0 too) are written, the rest kept; what is read back
    is the new state; a new shape is written whole."""
    from demfat import resultstate

    monkeypatch.setattr(resultstate, "STATE_CHUNK", 100)
    damage = np.zeros(1000)
    written, slices = {}, []
    with h5py.File(tmp_path / "s.h5", "w") as f:
        resultstate.write_state(f, {"solver/damage": damage, "tips/tips": np.arange(2)},
                                {"rows": 1}, written)
        assert f["state/solver/damage"].chunks == (100,)
        new = damage.copy()
        new[[5, 250, 251]] = [1.0, 0.3, -0.0]
        original = h5py.Dataset.__setitem__

        def record(ds, key, value):
            if ds.name == "/state/solver/damage":
                slices.append(key)
            original(ds, key, value)

        monkeypatch.setattr(h5py.Dataset, "__setitem__", record)
        resultstate.write_state(f, {"solver/damage": new, "tips/tips": np.arange(2)},
                                {"rows": 2}, written)
        assert slices == [slice(0, 100), slice(200, 300)]
        assert np.array_equal(f["state/solver/damage"][()].view(np.uint64),
                              new.view(np.uint64))
        resultstate.write_state(f, {"solver/damage": np.ones(1200)}, {"rows": 3}, written)
        assert np.array_equal(f["state/solver/damage"][()], np.ones(1200))
    arrays, attrs = resultstate.read_state(tmp_path / "s.h5")
    assert attrs["rows"] == 3 and np.array_equal(arrays["solver/damage"], np.ones(1200))


def test_states_written_chunk_by_chunk_resume_bit_for_bit(tmp_path, monkeypatch):
    """The smoke plate's states with chunks of 16 bonds (every state after the first written
    in changed chunks only): stopped after the state at 4096 rows and resumed, the run is
    the uninterrupted run bit for bit."""
    from demfat import resultstate

    monkeypatch.setattr(resultstate, "STATE_CHUNK", 16)
    full, resumed, stop = stop_and_resume(smoke(tmp_path, fatigue={"scheme": "paper"}),
                                          tmp_path, 0.95)
    assert stop > 4096
    assert_same_run(full, resumed)
    with h5py.File(resumed, "r") as f:
        assert f["state/solver/damage"].chunks == (16,)
