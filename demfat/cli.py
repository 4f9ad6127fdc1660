"""Command line: `demfat run CASE.toml`. Thin: parse, call the library, print, exit code.

Exit codes: 0 success, 1 the run failed, 2 bad input or usage, 130 interrupted.
"""

import atexit
import gc
import os
import signal
import sys
import time
from pathlib import Path
from typing import Optional

import typer

from demfat import __version__
from demfat.errors import DemfatError, InputError

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False,
                  help="Fatigue crack growth in bonded-particle (DEM) models.")


def _fail(message: str, code: int = 2):
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _version(value: bool):
    if value:
        typer.echo(f"demfat {__version__}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")):
    """Fatigue crack growth in bonded-particle (DEM) models (Eq. numbers: see docs/model.md)."""


class _Progress:
    """A rich progress bar on stderr: a/b (a/H) from a0 to a_rel_max, with N."""

    def __init__(self, a0_rel, a_max, name, ref="a/b"):
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.a0, self.span = a0_rel, a_max - a0_rel
        self.bar = Progress(TextColumn(f"{name}"), BarColumn(),
                            TextColumn(f"{ref} = "
                                       "{task.fields[a]:.4f}  N = {task.fields[n]:.4g}"
                                       "  steps = {task.fields[steps]}"),
                            TimeElapsedColumn(), console=Console(stderr=True), transient=False)
        self.task = self.bar.add_task("run", total=1.0, a=a0_rel, n=0.0, steps=0)
        self.last = 0.0
        self.started = False

    def __call__(self, steps, n_cycles, a_rel, final=False):
        if not self.started:  # start at the first report, so a refused run prints no bar
            self.started = True
            self.bar.start()
        now = time.monotonic()
        if final or now - self.last > 0.1:
            self.last = now
            self.bar.update(self.task, completed=(a_rel - self.a0) / self.span, a=a_rel,
                            n=n_cycles, steps=steps)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.started:
            self.bar.stop()


class _StopRequest:
    """Ctrl-C / SIGTERM handler: the first signal asks the fatigue loop to stop after the
    current step (it then writes what it computed, status interrupted); a second one stops at
    once. A flag, not an exception raised at an arbitrary point, so numba and h5py are never
    interrupted mid-call. Until the run first looks at the flag (the imports and the checks
    of the case, up to a few seconds on a loaded machine, before the set-up) nothing is
    computed and the first signal stops at once too."""

    def __init__(self):
        self.requested = self.polled = False

    def __call__(self, signum, frame):
        if self.requested or not self.polled:
            raise KeyboardInterrupt
        self.requested = True

    def is_set(self):
        self.polled = True
        return self.requested


@app.command()
def run(case_file: Path = typer.Argument(..., metavar="CASE.toml", help="Case file."),
        output: Optional[Path] = typer.Option(None, "-o", "--output", metavar="OUT.h5",
                                              help="Result file (default: the case's output "
                                                   "path, or outputs/<case name>.h5)."),
        force: bool = typer.Option(False, "--force", help="Overwrite an existing result."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar, no summary."),
        resume: Optional[Path] = typer.Option(
            None, "--resume", metavar="RESULT.h5",
            help="Continue this interrupted result of the case from its last state (written "
                 "over it, or to -o).")):
    """Run the fatigue simulation of a case and write its HDF5 history."""
    stop = _StopRequest()
    previous = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        signal.signal(signal.SIGINT, stop)
        signal.signal(signal.SIGTERM, stop)
        from demfat import ahead
        from demfat.case import load_case

        case = load_case(case_file)
        ahead.start_for(case)  # before numba's import: a first run compiles meanwhile
        from demfat.simulation import run_case
        from demfat.specimens import validity_note

        ref = case.a_rel_name
        if validity_note(case):  # the run goes on; compare theory says so again
            typer.echo(validity_note(case), err=True)
        if quiet:
            summary = run_case(case, output, force, should_stop=stop.is_set, resume=resume)
        else:
            with _Progress(case.a0_rel, case.fatigue.a_rel_max, case.case.name,
                           ref) as progress:
                summary = run_case(case, output, force, on_progress=progress,
                                   should_stop=stop.is_set, resume=resume)
                progress(summary.steps, summary.n_cycles, summary.a_rel, final=True)
    except InputError as exc:
        _fail(str(exc), 2)
    except DemfatError as exc:
        _fail(str(exc), 1)
    except KeyboardInterrupt:
        _interrupted("interrupted; no result written (an earlier result is unchanged)")
    finally:  # the caller's handlers back (the command can run inside another program)
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])
    if not summary.written:  # ended in the set-up: one line, nothing written
        message = f"run {summary.status}: {summary.stop_reason}"
        if summary.status == "interrupted":
            _interrupted(message)
        _fail(message, 1)
    if not quiet:
        s = summary
        typer.echo(f"{s.case_name}: {s.status} ({s.stop_reason})")
        typer.echo(f"  lattice      {s.n_particles} particles, {s.n_contacts} contacts, "
                   f"solver {s.solver}")
        if s.model_text():
            typer.echo(f"  packing      {s.model_text()}")
        if s.kind == "beam" and s.dimensions:
            typer.echo("  dimensions   " + ", ".join(
                f"{k} {1e3 * v:.4g} mm" for k, v in s.dimensions.items()) +
                " (whole particles)")
        if s.initial_tip:
            typer.echo(f"  initial tip  {s.initial_tip}")
        if s.solver_info:
            typer.echo(f"  {s.solver:<12} {s.solver_info}")
        typer.echo(f"  steps        {s.steps}")
        typer.echo(f"  final N      {s.n_cycles:.6g} cycles")
        typer.echo(f"  final {ref:<6} {s.a_rel:.4f}")
        typer.echo(f"  delta0/delta {s.delta_ratio_initial:.4f} -> {s.delta_ratio_final:.4f}")
        typer.echo(f"  wall time    {s.wall_time:.2f} s")
        if s.timing:
            typer.echo(f"  time split   {s.timing_text()}")
        typer.echo(f"  result       {s.path}")
    if summary.status == "failed":
        typer.echo(f"error: run failed: {summary.stop_reason}", err=True)
        raise typer.Exit(1)
    if summary.status == "interrupted":
        _interrupted()


#: Set when `run` ends interrupted: its files are written, closed and unlocked by then.
_RUN_INTERRUPTED = []


def _interrupted(message=None):
    """Exit 130 from `run` (with ``message`` as the one error line)."""
    _RUN_INTERRUPTED.append(True)
    if message is not None:
        _fail(message, 130)
    raise typer.Exit(130)


compare_app = typer.Typer(help="Compare results with the LEFM theory or the lattice's "
                                "compliance.", no_args_is_help=True)
app.add_typer(compare_app, name="compare")

_RESULTS = typer.Argument(..., metavar="RESULT.h5...", help="Result files of `demfat run`.")


def _open_all(paths):
    from demfat.results import open_result

    return [open_result(p) for p in paths]


def _guard(fn):
    """Run ``fn``; map demfat errors to one line and an exit code."""
    try:
        return fn()
    except InputError as exc:
        _fail(str(exc), 2)
    except DemfatError as exc:
        _fail(str(exc), 1)


@compare_app.command("theory")
def compare_theory_cmd(results: list[Path] = _RESULTS,
                       as_json: bool = typer.Option(False, "--json", help="Print JSON."),
                       tolerance: Optional[float] = typer.Option(
                           None, "--tolerance", metavar="REL", min=0.0,
                           help="Exit 3 if a relative difference of N or of the ratio "
                                "exceeds REL.")):
    """DEM beside the LEFM prediction (plate: Eq. 15-20); writes /theory into each result."""
    from demfat.compare import compare_theory
    from demfat.report import comparison_table, to_json

    comps = _guard(lambda: [compare_theory(r) for r in _open_all(results)])
    if as_json:
        typer.echo(to_json([c.as_dict() for c in comps]))
    else:
        typer.echo("\n\n".join(comparison_table(c) for c in comps))
    _check_tolerance(comps, tolerance)


def _check_tolerance(comps, tolerance):
    if tolerance is None:
        return
    worst = max(c.worst_relative() for c in comps)
    if worst > tolerance:
        typer.echo(f"tolerance exceeded: largest relative difference {worst:.4g} > "
                   f"{tolerance:g}", err=True)
        raise typer.Exit(3)


@compare_app.command("compliance")
def compare_compliance_cmd(results: list[Path] = _RESULTS,
                           as_json: bool = typer.Option(False, "--json", help="Print JSON."),
                           tolerance: Optional[float] = typer.Option(
                               None, "--tolerance", metavar="REL", min=0.0,
                               help="Exit 3 if DEM and compliance differ by more than REL.")):
    """Split the DEM - theory gap: break the recorded crack path contact by contact (exact
    solves), integrate the Paris law over the lattice's own G; writes /compliance."""
    from demfat.compare import compare_compliance
    from demfat.report import comparison_table, g_table_text, to_json

    def checked(result):
        with _BreakProgress(result.name) as progress:
            return compare_compliance(result, on_break=progress)

    out = _guard(lambda: [checked(r) for r in _open_all(results)])
    if as_json:
        typer.echo(to_json([dict(dem_vs_compliance=dem.as_dict(),
                                 compliance_vs_theory=disc.as_dict(),
                                 contacts=dict(a_mid=cc.a_mid.tolist(), G=cc.g.tolist(),
                                               G_loop=cc.g_loop.tolist(),
                                               G_formula=cc.g_formula.tolist()))
                            for cc, dem, disc in out]))
    else:
        blocks = []
        for cc, dem, disc in out:
            ratio = cc.g_loop / cc.g
            blocks.append(comparison_table(dem))
            if disc.rows:
                blocks.append(comparison_table(disc, dem_label="compl.", ref_label="theory"))
            blocks.append(f"  G of the Sec. 3.2 loop / G of the compliance, per contact: "
                          f"{ratio.min():.4f} to {ratio.max():.4f} ({len(ratio)} contacts)")
            blocks.append(g_table_text(cc))
        typer.echo("\n\n".join(blocks))
    _check_tolerance([dem for _, dem, _ in out], tolerance)


@app.command()
def plot(items: list[str] = typer.Argument(..., metavar="[FIGURE] RESULT.h5...",
                                           help="Optional figure name (ratio, crack, damage, "
                                                "tip; all when omitted), then result files; "
                                                "or sweep DIR; or 'specimen' then case "
                                                "files (drawn without running)."),
         out_dir: Path = typer.Option(Path("."), "-o", "--output-dir", help="Folder."),
         fmt: str = typer.Option("png", "--format", help="png, pdf or svg."),
         data: Optional[Path] = typer.Option(None, "--data", metavar="CSV",
                                             help="Measured points N, a (SI) for `crack`.")):
    """Draw the paper's figures (Fig. 6a ratio, 6b crack), the damage map and the tips;
    `plot sweep DIR` draws a sweep's ensemble."""
    from demfat.plotting import FIGURES, make_figures, read_points

    if fmt not in ("png", "pdf", "svg"):
        _fail(f"--format: expected png, pdf or svg, got {fmt!r}")
    if items and items[0] == "sweep":
        from demfat.sweep_plot import sweep_figures

        if len(items) != 2:
            _fail("plot sweep: expected one sweep folder (plot sweep DIR)")
        for path in _guard(lambda: sweep_figures(items[1], out_dir, fmt)):
            typer.echo(str(path))
        return
    if items and items[0] == "specimen":
        from demfat.specimen_plot import specimen_figures

        for path in _guard(lambda: specimen_figures(items[1:], out_dir, fmt)):
            typer.echo(str(path))
        return
    figures = FIGURES
    if items and items[0] in FIGURES + ("all",):
        figures = FIGURES if items[0] == "all" else (items[0],)
        items = items[1:]
    if not items:
        _fail("plot: no result file given")
    written = _guard(lambda: make_figures(_open_all(items), figures, out_dir, fmt,
                                          read_points(data) if data else None))
    for path in written:
        typer.echo(str(path))


@app.command()
def spectrum(history: Path = typer.Argument(..., metavar="FILE.csv",
                                            help="Load history: lines time, load."),
             out_dir: Path = typer.Option(Path("."), "-o", "--output-dir",
                                          help="Folder of the figure."),
             classes: int = typer.Option(16, "--classes", min=1,
                                         help="Classes per axis of the range-mean binning.")):
    """Rainflow-count a load history into spectrum blocks: print them and plot them."""
    from demfat.loadhistory import count_cycles, read_history_csv
    from demfat.plotting import spectrum_figure
    from demfat.report import count_table

    def go():
        time_, load = read_history_csv(history)
        count = count_cycles(load, classes)
        out_dir.mkdir(parents=True, exist_ok=True)
        return count, spectrum_figure(time_, load, count, out_dir / f"{history.stem}_count.png")

    count, figure = _guard(go)
    typer.echo(count_table(history, count))
    typer.echo(str(figure))


@app.command()
def calibrate(case_file: Path = typer.Argument(..., metavar="CASE.toml", help="Case file."),
              data: Path = typer.Argument(..., metavar="DATA.csv",
                                          help="Measured points N, a (SI; a header allowed)."),
              fit: str = typer.Option("C", "--fit", metavar="C|C,M",
                                      help="Parameters to fit: C, or C and M."),
              output: Optional[Path] = typer.Option(None, "-o", "--output", metavar="OUT.toml",
                                                    help="Calibrated case (default: "
                                                         "<case>_calibrated.toml beside it).")):
    """Fit the Paris law (C, or C and M) so the model's a(N) matches measured points; writes
    the calibrated case."""
    from demfat.calibrate import calibrate as run_calibration
    from demfat.case import load_case

    def go():
        case = load_case(case_file)
        return run_calibration(case, data, fit.replace(" ", ""), output)

    cal = _guard(go)
    typer.echo(f"{case_file}: Paris law fitted to {len(cal.a)} points of {data}")
    typer.echo(f"  C        {cal.c:.6g} m/cycle (was {cal.c_start:.6g})")
    typer.echo(f"  M        {cal.m:.6g}" + (" (fitted)" if "M" in cal.fit else " (kept)")
               + f" (was {cal.m_start:.6g})")
    typer.echo(f"  misfit   rms {100 * cal.misfit:.3g} %, max {100 * cal.max_misfit:.3g} % "
               "(a of the model / a measured - 1, at the measured N)")
    typer.echo(f"  written  {cal.path}")


@app.command()
def reproduce(target: str = typer.Argument(..., help="plate (Sec. 4.1), beam (Sec. 4.2) or "
                                                        "all."),
              out_dir: Path = typer.Option(Path("outputs/reproduce"), "-o", "--output-dir"),
              jobs: int = typer.Option(2, "--jobs", "-j", min=1, help="Parallel runs.")):
    """Reproduce a section of the paper: runs, comparisons, figures and REPORT.md."""
    from demfat import reproduce as rep

    targets = {"plate": rep.reproduce_plate, "beam": rep.reproduce_beam,
               "all": rep.reproduce_all}
    if target not in targets:
        _fail(f"reproduce: unknown target {target!r}; expected 'plate', 'beam' or 'all'")
    report = _guard(lambda: targets[target](out_dir, jobs,
                                            log=lambda m: typer.echo(m, err=True)))
    typer.echo(str(report))


class _BreakProgress:
    """A transient rich progress bar on stderr, shown on a terminal only: the bonds a
    compliance check has broken again, of all."""

    def __init__(self, name):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

        console = Console(stderr=True)
        self.bar = Progress(TextColumn(f"{name}: breaking the path again"), BarColumn(),
                            MofNCompleteColumn(), console=console, transient=True,
                            disable=not console.is_terminal)
        self.task = None

    def __call__(self, done, total):
        if self.task is None:
            self.bar.start()
            self.task = self.bar.add_task("bonds", total=total)
        self.bar.update(self.task, completed=done)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.task is not None:
            self.bar.stop()


class _RunsProgress:
    """A rich progress bar over a sweep's runs on stderr; a failed run gets its own line."""

    def __init__(self, total, quiet):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn
        from rich.progress import TimeElapsedColumn

        self.console = Console(stderr=True)
        self.bar = Progress(TextColumn("runs"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[note]}"), TimeElapsedColumn(),
                            console=self.console, disable=quiet)
        self.task = self.bar.add_task("runs", total=total, note="")
        self.skipped = 0

    def __call__(self, run, info):
        label = ", ".join(f"{k} = {v!r}" for k, v in run.values.items())
        if info["skipped"]:
            self.skipped += 1
        if info["status"] == "failed" and not info["skipped"]:
            self.console.print(f"run {run.index} ({label}): failed: {info['stop_reason']}",
                               markup=False, highlight=False, soft_wrap=True)
        note = f"{self.skipped} skipped" if self.skipped else ""
        self.bar.update(self.task, advance=1, note=note)

    def __enter__(self):
        self.bar.start()
        return self

    def __exit__(self, kind, *exc):
        self.bar.live.transient = kind is not None  # an error leaves its one line only
        self.bar.stop()


@app.command()
def sweep(sweep_file: Path = typer.Argument(..., metavar="SWEEP.toml", help="Sweep file."),
          out_dir: Path = typer.Option(..., "-o", "--output-dir", metavar="DIR",
                                       help="Folder of the runs and the summary table."),
          scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="tcp://HOST:PORT",
                                                  help="A running dask scheduler (default: "
                                                       "an embedded cluster)."),
          retry_failed: bool = typer.Option(False, "--retry-failed",
                                            help="Run the failed runs again."),
          workers: Optional[int] = typer.Option(None, "--workers", min=1,
                                                help="Embedded cluster: worker processes "
                                                     "(default one per core)."),
          quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar.")):
    """Run a base case over varied keys on dask.distributed; writes DIR/summary.csv, .h5."""
    from demfat.sweep import load_sweep
    from demfat.sweep_run import run_sweep

    plan = _guard(lambda: load_sweep(sweep_file, out_dir))
    try:
        with _RunsProgress(len(plan.runs), quiet) as progress:
            outcome = _guard(lambda: run_sweep(plan, out_dir, scheduler, retry_failed, workers,
                                               progress))
    except KeyboardInterrupt:
        _fail("sweep interrupted; the same command continues it", 130)
    bad = [r for r in outcome.rows if r["status"] != "complete"]
    shared = len(plan.runs) - len({r.digest for r in plan.runs})
    typer.echo(f"{sweep_file}: {len(outcome.rows)} runs: {outcome.ran} run, {outcome.skipped} "
               f"skipped, {len(bad)} not complete; {outcome.wall_time:.1f} s; summary "
               f"{Path(out_dir) / 'summary.csv'}")
    if shared:
        typer.echo(f"{sweep_file}: {shared} run(s) the same case as another (varied keys that "
                   "do not apply to them, e.g. the explicit solver's under the implicit one): "
                   "they share its result")
    if bad:
        raise typer.Exit(1)


export_app = typer.Typer(help="Export results for other programs.", no_args_is_help=True)
app.add_typer(export_app, name="export")


@export_app.command("vtk")
def export_vtk_cmd(result: Path = typer.Argument(..., metavar="RESULT.h5"),
                   out_dir: Path = typer.Option(..., "-o", "--output-dir", metavar="DIR",
                                                help="Folder of the .vtu and .pvd files.")):
    """ParaView files: one .vtu per frame (particles, bonds, crack paths), .pvd with time N."""
    from demfat.export import export_vtk

    for path in _guard(lambda: export_vtk(result, out_dir)):
        typer.echo(str(path))


@app.command()
def info(result: Path = typer.Argument(..., metavar="RESULT.h5")):
    """What a result holds: case, status, stop reason, solver, steps, final N and a."""
    from demfat.results import open_result

    r = _guard(lambda: open_result(result, require_complete=False))
    a, h, la = r.attrs, r.history, r.lattice_attrs
    rows = [("case", r.name), ("status", a.get("status")), ("stop reason", a.get("stop_reason")),
            ("specimen", a.get("specimen")), ("solver", a.get("solver")),
            ("scheme", a.get("scheme")),
            ("lattice", f"{la.get('n_particles')} particles, {la.get('n_contacts')} contacts, "
                        f"d = {la.get('diameter')} m"),
            ("packing", _packing_text(a)),
            ("steps", r.steps),
            ("final N", f"{h['N'][-1]:.6g} cycles" if len(h["N"]) else "-"),
            ("final a", f"{h['a'][-1]:.6g} m ({_a_rel_name(r)} = "
                        f"{h['a_rel'][-1]:.4f})" if len(h["N"])
             else "-"),
            ("wall time", f"{a['wall_time']:.2f} s" if "wall_time" in a else "-"),
            ("created", a.get("created")), ("demfat", a.get("demfat_version")),
            ("format", f"{a.get('format')} v{a.get('format_version')}")]
    for key, value in rows:
        typer.echo(f"{key:<12} {value}")


def _a_rel_name(result) -> str:
    """How the result's a_rel is named (a/b, a/W, 2a/W, a/H, ...), from its resolved case."""
    from demfat.compare import result_case

    try:
        return result_case(result).a_rel_name
    except InputError:  # a case this version no longer reads: the plate's and beam's names
        return "a/H" if result.attrs.get("specimen") == "beam" else "a/b"


def _packing_text(attrs) -> str:
    """Packing figures and elastic constants stored in a result's root attributes."""
    if "packing" not in attrs:
        return "-"
    text = (f"{attrs['packing']}, fraction {attrs['packing_fraction']:.3f}, coordination "
            f"{attrs['coordination']:.2f}, {attrs['n_bonds']} bonds; E_model = "
            f"{attrs['E_model']:.4g} Pa, nu_model = {attrs['nu_model']:.4f}")
    if "E_target" in attrs:
        text += f" (targets {attrs['E_target']:.4g} Pa, {attrs['nu_target']:.4g})"
    return text


@app.command()
def validate(case_file: Path = typer.Argument(..., metavar="CASE.toml")):
    """Check a case file as `demfat run` does, without running it."""
    from demfat.case import load_case

    def go():
        case = load_case(case_file)
        from demfat.simulation import check_first_rate

        check_first_rate(case)
        return case

    case = _guard(go)
    sp, n = case.specimen, case.n_particles
    typer.echo(f"{case_file}: ok ({case.case.name}: {sp.kind}, {n} particles, "
               f"result {case.output_path})")


@app.command()
def reference(output: Optional[Path] = typer.Option(None, "-o", "--output", metavar="FILE.md",
                                                    help="Write here instead of stdout.")):
    """Print the case-file reference (Markdown), generated from the schema."""
    from demfat.reference import case_reference

    text = case_reference()
    if output is None:
        typer.echo(text, nl=False)
        return
    from demfat.files import write_text

    _guard(lambda: write_text(output, text))


def main():
    """Entry point of the `demfat` console script."""
    # At exit, skip the collector's passes over the objects numba and LLVM leave (about 0.2 s
    # of a short run); files are closed by then and memory goes back with the process.
    atexit.register(gc.freeze)
    try:
        app()
    except SystemExit as exc:
        if exc.code == 130 and _RUN_INTERRUPTED:
            # Ctrl-C answered at once: the exit handlers and the interpreter's teardown (up
            # to a second once numba's kernels are loaded) are skipped, also because a
            # factorisation or numba's start-up may still run in a daemon thread, on objects
            # they would free. Only the streams are flushed.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        raise
    except InputError as exc:  # pragma: no cover - raised outside a command
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
