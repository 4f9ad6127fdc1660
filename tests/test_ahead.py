"""The kernels a first run compiles ahead in a second process (``demfat.ahead``)."""

import pytest

from demfat import ahead, compiled_steps, stepping, tips
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.solvers import factor
from demfat.solvers.implicit import ImplicitSolver
from demfat.specimen import square_plate


@pytest.mark.parametrize("scheme", ["paper", "consistent"])
def test_kernels_compiled_ahead_have_the_types_of_a_run(monkeypatch, scheme):
    """A short run of either scheme with the implicit solver (tip moves included) calls each
    kernel of ``demfat.ahead`` with exactly the types of its example arguments, so the
    second process compiles what the run then loads from the cache, not another signature."""
    expected = ahead._kernels(scheme)
    seen = {}

    def recording(module, name):
        kernel = getattr(module, name)

        def call(*args):
            seen.setdefault(kernel, set()).add(ahead.signature(args))
            return kernel(*args)

        monkeypatch.setattr(module, name, call)

    # write_row is also called by the compiled paper_steps, which must see the kernel itself
    # in its module, not a recording wrapper: its signatures are read from the dispatcher.
    before = set(stepping.write_row.signatures)
    recording(tips, "tip_state")
    recording(stepping, "paper_steps")
    recording(compiled_steps, "consistent_steps")
    recording(factor, "supernodal_transpose_solve_at")
    sp = square_plate(0.1, 0.16, 1.0, 4e-3, 0.012, 1e6, 1e10, 1e10)
    solver = ImplicitSolver.for_specimen(sp)
    settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, dD_max=0.02, scheme=scheme,
                               step_control="fixed", a_rel_max=0.5)
    outcome = run_fatigue(sp, solver, settings, sp.delta_bar_intact)
    assert len(outcome.crack_paths[0]) >= 2, outcome  # tips moved: restricted solves ran
    for kernel, arguments in expected:
        if kernel is stepping.write_row:
            signatures = set(kernel.signatures)
            assert ahead.signature(arguments) in signatures, signatures
            assert signatures - before <= {ahead.signature(arguments)}, signatures
        else:
            assert seen.get(kernel) == {ahead.signature(arguments)}, kernel


def test_nothing_starts_where_the_marker_says_the_steps_are_cached(tmp_path, monkeypatch):
    """The second process, finding the compiled steps in numba's cache, compiles nothing and
    writes the marker; with the marker no second process starts (the check needs no numba),
    and a change to a source the steps are made of makes the marker stale."""
    for kernel, arguments in ahead._kernels():
        kernel.compile(ahead.signature(arguments))
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # the marker's folder only
    assert not ahead._marked()
    ahead.compile_all()  # what the second process runs
    assert ahead._marked()
    ahead.start()
    assert ahead._process is None
    ahead.wait()
    path, stamps = ahead._marker()
    path.write_text(stamps.replace(":", ";", 1))  # as if stepping.py had changed
    assert not ahead._marked()


def test_the_second_process_imports_this_copy_of_the_package(tmp_path, monkeypatch):
    """Started from a folder holding another copy of demfat (a checkout's root, where the
    README's command runs after `pip install .`), the second process still imports the copy
    the run imported: numba keys its cache by the source file, so kernels compiled from the
    other copy would be compiled again by the run."""
    import subprocess
    import sys

    import demfat

    decoy = tmp_path / "demfat"
    decoy.mkdir()
    (decoy / "__init__.py").write_text("")
    seen = {}

    class Recorder:
        def __init__(self, args, **kwargs):
            seen.update(kwargs, args=args)

        def poll(self):
            return 0

        def wait(self):
            return 0

    monkeypatch.chdir(tmp_path)
    popen = subprocess.Popen
    monkeypatch.setattr(subprocess, "Popen", Recorder)
    monkeypatch.setattr(ahead, "_marked", lambda scheme="paper": False)
    monkeypatch.setattr(ahead, "_process", None)
    ahead.start()
    monkeypatch.setattr(subprocess, "Popen", popen)
    assert seen["args"][1:] == ["-m", "demfat.ahead", "paper"]
    where = subprocess.run([sys.executable, "-c", "import demfat; print(demfat.__file__)"],
                           cwd=seen.get("cwd"), capture_output=True, text=True, check=True)
    assert where.stdout.strip() == demfat.__file__
    ahead.wait()
