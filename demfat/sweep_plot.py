"""`demfat plot sweep DIR`: the ensemble of a sweep's runs.

Two figures: every complete run's a/b (a/H) against N with the LEFM theory of each distinct
physical case (Eq. 15-17; beam: Guinea et al.), and the life, N at the largest a/b of the
summary that the runs reached, as a scatter against the first varied key with real values (a
material or load parameter) or, when every varied key is an integer or a word (seeds), as a
histogram.
"""

from pathlib import Path

import h5py
import numpy as np

from demfat.case import SECTIONS
from demfat.errors import InputError
from demfat.plotting import _figure, _style, _theories
from demfat.results import open_result
from demfat.sweep_run import MANIFEST, SUMMARY


def read_summary(out_dir) -> dict:
    """The summary table of a sweep folder: column -> array, in the sweep's order."""
    path = Path(out_dir) / f"{SUMMARY}.h5"
    if not (Path(out_dir) / MANIFEST).exists() or not path.exists():
        raise InputError(f"{out_dir}: not a sweep folder (no {MANIFEST} and {path.name}); "
                         "run `demfat sweep SWEEP.toml -o DIR` first")
    with h5py.File(path, "r") as f:
        table = {}
        for name in f.attrs["columns"]:
            data = f[name][()]
            table[str(name)] = (np.array([v.decode() for v in data]) if data.dtype.kind in "OS"
                                else data)
    return table


def _varied(table):
    fixed = {"run", "digest", "final_N", "final_a", "final_a_rel", "status", "stop_reason",
             "wall_time", "file"}
    return [c for c in table if c not in fixed and not c.startswith("N_at_")]


def _life(table):
    """(N of each run, label) at the largest a_rel column with a value for some run."""
    columns = sorted((c for c in table if c.startswith("N_at_")),
                     key=lambda c: float(c[5:]), reverse=True)
    for c in columns:
        if np.isfinite(table[c]).any():
            return table[c], f"N at a/b = {c[5:]}"
    return table["final_N"], "final N"


def crack_figure(results):
    fig, ax = _figure()
    for k, th in enumerate(_theories(results)):
        ax.plot(th.n_cycles, th.a_rel, color="k", linewidth=1.4, linestyle="--",
                label="theory" if k == 0 else None, zorder=3)
    for k, r in enumerate(results):
        ax.plot(r.history["N"], r.history["a_rel"], linewidth=0.9, alpha=0.8,
                label="DEM runs" if k == 0 else None)
    beam = any(r.attrs.get("specimen") == "beam" for r in results)
    _style(ax, "number of cycles N", f"relative crack length a/{'H' if beam else 'b'} (-)")
    ax.set_xlim(left=0)
    ax.legend(frameon=False)
    ax.set_title(f"Crack length against cycles, {len(results)} runs")
    return fig


def life_figure(table):
    fig, ax = _figure()
    life, label = _life(table)
    ok = (table["status"] == "complete") & np.isfinite(life)
    real = [c for c in _varied(table) if SECTIONS[c.split(".")[0]].__dataclass_fields__[
        c.split(".")[1]].metadata["kind"] is float]
    if real:
        x = table[real[0]]
        ax.plot(x[ok], life[ok], "o", markersize=5)
        if ok.any() and x[ok].min() > 0 and x[ok].max() > 20 * x[ok].min():
            ax.set_xscale("log")
        if ok.any() and life[ok].min() > 0 and life[ok].max() > 20 * life[ok].min():
            ax.set_yscale("log")
        _style(ax, real[0], f"{label} (cycles)")
        ax.set_title(f"Life against {real[0]}, {int(ok.sum())} runs")
    else:
        ax.hist(life[ok], bins=max(5, int(np.sqrt(ok.sum()))), color="0.55", edgecolor="k")
        _style(ax, f"{label} (cycles)", "runs")
        mean = life[ok].mean() if ok.any() else np.nan
        std = life[ok].std(ddof=1) if ok.sum() > 1 else np.nan
        ax.set_title(f"Life of {int(ok.sum())} runs: mean {mean:.4g}, std {std:.3g} cycles")
    return fig


def sweep_figures(out_dir, fig_dir=".", fmt="png") -> list:
    """Draw both figures of the sweep in ``out_dir`` into ``fig_dir``; returns their paths."""
    table = read_summary(out_dir)
    complete = table["status"] == "complete"
    if not complete.any():
        raise InputError(f"{out_dir}: no complete run to draw")
    results = [open_result(Path(out_dir) / f) for f in table["file"][complete]]
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    name = results[0].name
    written = []
    for fig, tag in ((crack_figure(results), "crack"), (life_figure(table), "life")):
        path = fig_dir / f"{name}_sweep_{tag}.{fmt}"
        fig.savefig(path, dpi=150)
        written.append(path)
    return written
