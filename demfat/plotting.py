"""Figures of the paper (Fig. 6a, 6b) and pictures of the damage and of the tips' state.

Matplotlib ``Figure`` objects with the Agg canvas: no pyplot, no display needed. Theory is
drawn as a line, the DEM as a line with sparse markers; every axis carries its unit.
"""

from pathlib import Path

import numpy as np

FIGURES = ("ratio", "crack", "damage", "tip")
_MARKERS = "osD^v<>"


def _figure(width=6.4, height=4.4, rows=1, sharex=False):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    axes = fig.subplots(rows, 1, sharex=sharex)
    return fig, axes


def _style(ax, xlabel, ylabel):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, color="0.88", linewidth=0.6)
    ax.set_axisbelow(True)


def _label(result):
    d = result.lattice_attrs.get("diameter")
    return f"DEM, d = {1e3 * d:g} mm" if d else f"DEM, {result.name}"


def _theories(results):
    """One theory curve per distinct physical case, with the results it serves."""
    from demfat.compare import result_case, theory_curve

    curves = {}
    for r in results:
        case = result_case(r)
        key = (tuple(sorted(case.resolved()["specimen"].items())),
               tuple(sorted(case.resolved()["loading"].items())), case.material.E,
               case.paris.C, case.paris.M, case.paris.K_ref, case.fatigue.N0)
        th = theory_curve(r)
        if key not in curves or th.a[-1] > curves[key].a[-1]:
            curves[key] = th
    return list(curves.values())


def _dem_lines(ax, results, y_name):
    for k, r in enumerate(results):
        h = r.history
        every = max(1, len(h["N"]) // 12)
        ax.plot(h["N"], h[y_name], marker=_MARKERS[k % len(_MARKERS)], markevery=every,
                markersize=5, linewidth=1.3, label=_label(r))


def _is_beam(results):
    return any(r.attrs.get("specimen") == "beam" for r in results)


def _theory_label(results, plate_label):
    return "theory, Guinea et al. (1998) K" if _is_beam(results) else plate_label


def ratio_figure(results):
    """Fig. 6a: delta0/delta against N for every result, with the theory (Eq. 20; beam: the
    compliance-based deflection)."""
    fig, ax = _figure()
    for th in _theories(results):
        ax.plot(th.n_cycles, th.delta_ratio, color="k", linewidth=1.6,
                label=_theory_label(results, "theory, Eq. 15-20"))
    _dem_lines(ax, results, "delta_ratio")
    _style(ax, "number of cycles N", r"relative displacement $\bar\delta_0/\bar\delta$ (-)")
    ax.set_ylim(0, 1)
    ax.set_xlim(left=0)
    ax.legend(frameon=False)
    ax.set_title("Relative load-point deflection against cycles" if _is_beam(results)
                 else "Relative displacement against cycles (Fig. 6a)")
    return fig


def crack_figure(results, data=None):
    """Fig. 6b (plate, a/b) or 7b (beam, a/H) against N with the theory; measured points
    (N, a in SI) if given."""
    fig, ax = _figure()
    beam = _is_beam(results)
    for th in _theories(results):
        ax.plot(th.n_cycles, th.a_rel, color="k", linewidth=1.6,
                label=_theory_label(results, "theory, Eq. 15-17"))
    _dem_lines(ax, results, "a_rel")
    if data is not None:
        ref = results[0].lattice_attrs["ref_length"]
        ax.plot(data[:, 0], data[:, 1] / ref, "ks", markerfacecolor="none", label="measured")
    _style(ax, "number of cycles N", f"relative crack length a/{'H' if beam else 'b'} (-)")
    ax.set_xlim(left=0)
    ax.legend(frameon=False)
    ax.set_title(f"Relative crack length against cycles (Fig. {'7b' if beam else '6b'})")
    return fig


def damage_figure(result):
    """Every contact drawn between its particle centres, coloured by its final damage D;
    broken contacts in black, the crack path through them; a zoom around the last tips."""
    from matplotlib.collections import LineCollection
    from matplotlib import colormaps

    lat = result.lattice
    pos, contacts = lat["positions"], lat["contacts"]
    damage = lat.get("final_damage", lat["initial_damage"])
    segments = np.stack([pos[contacts[:, 0]], pos[contacts[:, 1]]], axis=1) * 1e3  # mm
    intact, broken = damage == 0, damage >= 1
    partial = ~intact & ~broken
    d = result.lattice_attrs["diameter"] * 1e3
    fig, ax = _figure(7.2, 7.2 * np.ptp(pos[:, 1]) / max(np.ptp(pos[:, 0]), 1e-12) * 0.75 + 1.2)
    cmap = colormaps["plasma_r"]

    def draw(axis, width_scale):
        axis.add_collection(LineCollection(segments[intact], colors="0.82",
                                           linewidths=0.4 * width_scale))
        if partial.any():
            lc = LineCollection(segments[partial], cmap=cmap, linewidths=2.0 * width_scale)
            lc.set_array(damage[partial])
            lc.set_clim(0, 1)
            axis.add_collection(lc)
        axis.add_collection(LineCollection(segments[broken], colors="k",
                                           linewidths=1.6 * width_scale))
        axis.set_aspect("equal")

    draw(ax, 1.0)
    points = 0.5 * (segments[:, 0] + segments[:, 1])
    for k, path in enumerate(result.crack_paths):
        if len(path):
            p = points[np.asarray(path)]
            ax.plot(p[:, 0], p[:, 1], color="tab:red", linewidth=1.0,
                    label="crack path" if k == 0 else None)
    initial = lat["initial_damage"] >= 1
    ax.add_collection(LineCollection(segments[initial], colors="tab:blue", linewidths=1.6,
                                     label="initial cracks" if initial.any() else None))
    events = result.events
    if events is not None and len(events):
        ax.plot(events["x"] * 1e3, events["y"] * 1e3, "*", color="tab:green", markersize=12,
                label="coalescence / through")
    tips = result.history["tip_contact"][-1]
    ax.plot(points[tips, 0], points[tips, 1], "o", color="tab:red", markerfacecolor="none",
            markersize=8, label="final tips")
    ax.autoscale()
    _style(ax, "x (mm)", "y (mm)")
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig.colorbar(ScalarMappable(Normalize(0, 1), cmap), ax=ax, label="damage D (-)",
                 shrink=0.7)
    # Zoom on the first tip.
    c = points[tips[0]]
    half = 5 * d
    inset = ax.inset_axes([0.58, 0.62, 0.38, 0.34])
    draw(inset, 2.5)
    inset.plot(points[tips[0], 0], points[tips[0], 1], "o", color="tab:red",
               markerfacecolor="none", markersize=12)
    inset.set_xlim(c[0] - half, c[0] + half)
    inset.set_ylim(c[1] - half, c[1] + half)
    inset.set_xticks([])
    inset.set_yticks([])
    ax.indicate_inset_zoom(inset, edgecolor="0.3")
    ax.legend(loc="lower left", frameon=True, fontsize=8)
    ax.set_title(f"Final damage, {result.name} (N = {result.history['N'][-1]:.4g})")
    return fig


def tip_figure(result):
    """Per-tip damage D, force release variable p and energy release rate G against N."""
    fig, axes = _figure(6.4, 7.2, rows=3, sharex=True)
    h = result.history
    n_tips = h["tip_D"].shape[1]
    for k in range(n_tips):
        style = dict(linewidth=1.0, label=f"tip {k}", linestyle="-" if k == 0 else "--")
        axes[0].plot(h["N"], h["tip_D"][:, k], **style)
        axes[1].plot(h["N"], h["tip_p"][:, k], **style)
        axes[2].plot(h["N"], h["tip_G"][:, k], **style)
    _style(axes[0], "", "damage D (-)")
    _style(axes[1], "", "force release p (-)")
    _style(axes[2], "number of cycles N", "energy release rate G (J/m²)")
    axes[0].legend(frameon=False, ncol=n_tips)
    axes[0].set_title(f"Crack tips, {result.name} (Sec. 3.2)")
    return fig


def read_points(path):
    """Measured (N, a) points from a CSV file (SI units; one header line allowed)."""
    from demfat.csvfile import read_pairs

    return read_pairs(path)[0]


def spectrum_figure(time, load, count, path):
    """The load history (top) and its rainflow count (bottom: cycles of each block against
    its range, coloured by its R); written to ``path``. Loads in the file's own unit."""
    fig, (top, bottom) = _figure(6.4, 6.0, rows=2)
    top.plot(time, load, color="0.25", linewidth=0.7)
    _style(top, "time (unit of the file)", "load (N or Pa)")
    order = np.argsort(count.range)
    points = bottom.scatter(count.range[order], count.cycles[order], c=count.ratio[order],
                            cmap="viridis", s=18, edgecolors="none")
    bottom.set_yscale("log")
    _style(bottom, "range of the block (N or Pa)", "counted cycles")
    fig.colorbar(points, ax=bottom, label="R = min / max")
    fig.savefig(path, dpi=150)
    return Path(path)


def save_figure(fig, path, fmt):
    """Draw into a unique temporary file, then rename it over ``path``; returns ``path``."""
    from demfat.files import replace_atomically

    return replace_atomically(path, lambda tmp: fig.savefig(tmp, dpi=150, format=fmt),
                              f".{fmt}", "the figure")


def make_figures(results, figures=FIGURES, out_dir=".", fmt="png", data=None):
    """Write the requested figures; returns their paths. Multi-result figures (ratio, crack)
    are named after all cases, the others after each case."""
    from demfat.files import writable_folder

    out_dir = writable_folder(out_dir, "figures")
    stem = "+".join(r.name for r in results)
    written = []

    def save(fig, name):
        written.append(save_figure(fig, out_dir / f"{name}.{fmt}", fmt))

    for figure in figures:
        if figure == "ratio":
            save(ratio_figure(results), f"{stem}_ratio")
        elif figure == "crack":
            save(crack_figure(results, data), f"{stem}_crack")
        elif figure == "damage":
            for r in results:
                save(damage_figure(r), f"{r.name}_damage")
        elif figure == "tip":
            for r in results:
                save(tip_figure(r), f"{r.name}_tip")
    return written
