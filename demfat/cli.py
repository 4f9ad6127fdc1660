"""Command line: `demfat run CASE.toml`. Thin: parse, call the library, print, exit code.

Exit codes: 0 success, 1 the run failed, 2 bad input or usage, 130 interrupted.
"""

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
    """Fatigue crack growth in bonded-particle (DEM) models (Eq. numbers: see README)."""


class _Progress:
    """A rich progress bar on stderr: a/b from a0/b to a_rel_max, with N."""

    def __init__(self, a0_rel, a_max, name):
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        self.a0, self.span = a0_rel, a_max - a0_rel
        self.bar = Progress(TextColumn(f"{name}"), BarColumn(),
                            TextColumn("a/b = {task.fields[a]:.4f}  N = {task.fields[n]:.4g}"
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


def _terminate(signum, frame):
    raise KeyboardInterrupt


@app.command()
def run(case_file: Path = typer.Argument(..., metavar="CASE.toml", help="Case file."),
        output: Optional[Path] = typer.Option(None, "-o", "--output", metavar="OUT.h5",
                                              help="Result file (default: [output] path, or "
                                                   "outputs/<case name>.h5)."),
        force: bool = typer.Option(False, "--force", help="Overwrite an existing result."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar, no summary.")):
    """Run the fatigue simulation of a case and write its HDF5 history."""
    from demfat.case import load_case
    from demfat.simulation import run_case

    try:
        case = load_case(case_file)
        signal.signal(signal.SIGTERM, _terminate)
        sp = case.specimen
        if quiet:
            summary = run_case(case, output, force)
        else:
            with _Progress(sp.crack_length / (sp.width / 2), case.fatigue.a_rel_max,
                           case.case.name) as progress:
                summary = run_case(case, output, force, on_progress=progress)
                progress(summary.steps, summary.n_cycles, summary.a_rel, final=True)
    except InputError as exc:
        _fail(str(exc), 2)
    except DemfatError as exc:
        _fail(str(exc), 1)
    except KeyboardInterrupt:
        _fail("interrupted before the run started; no result written", 130)
    if not quiet:
        s = summary
        typer.echo(f"{s.case_name}: {s.status} ({s.stop_reason})")
        typer.echo(f"  lattice      {s.n_particles} particles, {s.n_contacts} contacts, "
                   f"solver {s.solver}")
        typer.echo(f"  steps        {s.steps}")
        typer.echo(f"  final N      {s.n_cycles:.6g} cycles")
        typer.echo(f"  final a/b    {s.a_rel:.4f}")
        typer.echo(f"  delta0/delta {s.delta_ratio_initial:.4f} -> {s.delta_ratio_final:.4f}")
        typer.echo(f"  wall time    {s.wall_time:.2f} s")
        typer.echo(f"  result       {s.path}")
    if summary.status == "failed":
        typer.echo(f"error: run failed: {summary.stop_reason}", err=True)
        raise typer.Exit(1)
    if summary.status == "interrupted":
        raise typer.Exit(130)


def main():
    """Entry point of the `demfat` console script."""
    try:
        app()
    except InputError as exc:  # pragma: no cover - raised outside a command
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
