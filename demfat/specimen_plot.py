"""`demfat plot specimen`: a case's specimen drawn before any run, to check what it will be.

Particles as discs of their radius, bonds between centres (grey), broken initial-crack bonds
in red with the crack segments, each tip bond in blue, supports as triangles on the fixed
particles, loads as arrows scaled to the largest particle force; one zoom per crack tip,
about ten mean diameters across. Matplotlib's Agg canvas (no display), imported here only.
"""

import numpy as np

#: Half-width of a tip's zoom, in mean diameters.
ZOOM = 6.0


def _draw(ax, specimen):
    from matplotlib.collections import EllipseCollection, LineCollection

    pk = specimen.packing
    pos = pk.positions * 1e3  # mm
    d = 2e3 * pk.radii
    ax.add_collection(EllipseCollection(d, d, 0.0, units="xy", offsets=pos,
                                        offset_transform=ax.transData, facecolors="0.93",
                                        edgecolors="0.6", linewidths=0.3))
    seg = pos[pk.contacts]
    broken = specimen.damage0 >= 1
    ax.add_collection(LineCollection(seg[~broken], colors="0.45", linewidths=0.4))
    ax.add_collection(LineCollection(seg[broken], colors="tab:red", linewidths=1.2,
                                     label="initial crack (broken bonds)"))
    ax.add_collection(LineCollection(seg[specimen.tips], colors="tab:blue", linewidths=2.0,
                                     label="crack tip bond"))
    fixed = np.unique(specimen.constraints[:, 0])
    ax.plot(pos[fixed, 0], pos[fixed, 1], "^", color="tab:green", markersize=5,
            label=f"support ({len(specimen.constraints)} fixed dofs)")
    load = specimen.load[:, :2]
    loaded = np.flatnonzero(np.abs(load).sum(1) > 0)
    scale = np.abs(load).max() / (3.0 * d.mean()) if len(loaded) else 1.0
    ax.quiver(pos[loaded, 0], pos[loaded, 1], load[loaded, 0] / scale, load[loaded, 1] / scale,
              angles="xy", scale_units="xy", scale=1.0, color="tab:orange", width=0.003,
              label="load")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")


def specimen_figure(specimen, title):
    """The whole specimen above, a zoom on each tip below."""
    from matplotlib.figure import Figure

    pk = specimen.packing
    pos = pk.positions * 1e3
    span = np.ptp(pos, axis=0) + 1e-12
    n_tips = specimen.n_tips
    fig = Figure(figsize=(8.0, 8.0 * span[1] / span[0] + 3.2), layout="constrained")
    grid = fig.add_gridspec(2, max(n_tips, 1), height_ratios=[span[1] / span[0] * 2.5, 1.0])
    ax = fig.add_subplot(grid[0, :])
    _draw(ax, specimen)
    r = 1e3 * pk.radii.max()
    ax.set_xlim(pos[:, 0].min() - r, pos[:, 0].max() + r)
    ax.set_ylim(pos[:, 1].min() - r, pos[:, 1].max() + r)
    ax.set_title(title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
    half = ZOOM * 1e3 * pk.mean_diameter
    for k, tip in enumerate(specimen.tips):
        zoom = fig.add_subplot(grid[1, k])
        _draw(zoom, specimen)
        centre = pos[pk.contacts[tip]].mean(0)
        zoom.set_xlim(centre[0] - half, centre[0] + half)
        zoom.set_ylim(centre[1] - half, centre[1] + half)
        zoom.set_title(f"tip {k}: a0 = {1e3 * specimen.a0[k]:.4g} mm", fontsize=9)
    return fig


def specimen_figures(case_files, out_dir=".", fmt="png"):
    """Build the specimen of each case file (no run) and write <case name>_specimen.<fmt>;
    returns the paths."""
    from demfat.case import CaseError, load_case
    from demfat.files import writable_folder
    from demfat.plotting import save_figure
    from demfat.simulation import build_specimen

    if not case_files:
        raise CaseError("plot specimen: no case file given")
    out_dir = writable_folder(out_dir, "figures")
    written = []
    for path in case_files:
        case = load_case(path)
        specimen = build_specimen(case)
        m = specimen.model
        title = (f"{case.case.name}: {case.specimen.kind}, {specimen.packing.n_particles} "
                 f"particles, {specimen.packing.n_contacts} bonds"
                 + (f", {m['packing']} packing" if m else ""))
        written.append(save_figure(specimen_figure(specimen, title),
                                   out_dir / f"{case.case.name}_specimen.{fmt}", fmt))
    return written
