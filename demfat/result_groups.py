"""The groups of a results file as a run writes them (layout in docs/results.md): /input and
/lattice at the start with an empty, extendable /history, /frames/<i> as the run goes, and at
the end the crack paths, the tips' positions and /events. Every dataset carries a Fletcher-32
checksum."""

import numpy as np

from demfat.fatigue import HISTORY, INTEGER_HISTORY
from demfat.frames import FIELDS, Frame


def dataset(group, name, data, units, description):
    """A checksummed dataset with its unit and description."""
    ds = group.create_dataset(name, data=data, fletcher32=True)
    ds.attrs["units"] = units
    ds.attrs["description"] = description
    return ds


def _text(group, name, text):
    """A text as a checksummed UTF-8 byte array (a scalar string cannot carry a filter)."""
    ds = group.create_dataset(name, data=np.frombuffer(text.encode(), np.uint8),
                              fletcher32=True)
    ds.attrs["encoding"] = "utf-8"
    return ds


def write_input(file, case):
    """/input: the case file as given, as resolved, its source and the spectrum."""
    inp = file.create_group("input")
    _text(inp, "case_toml", case.text)
    _text(inp, "resolved_toml", case.resolved_toml())
    inp.attrs["source"] = str(case.source)
    if case.spectrum is not None:
        _write_spectrum(inp, case.spectrum, case.reference_load)


def _write_spectrum(group, spectrum, reference_load):
    """/input/spectrum: the blocks as run (a history as counted) and the spectrum's scalars."""
    g = group.create_group("spectrum")
    dataset(g, "cycles", spectrum.cycles, "cycles", "cycles of each block")
    dataset(g, "level", spectrum.level, "1", "peak load of each block / reference load")
    dataset(g, "ratio", spectrum.ratio, "1", "stress ratio R = K_min / K_max of each block")
    dataset(g, "max", spectrum.level * reference_load, "Pa or N",
            "peak load of each block (stress of a plate, force of a beam)")
    dataset(g, "rate_factor", spectrum.rate_factor, "1",
            "phi = (s g(R))^M: Paris rate of the block / rate of the reference cycle")
    g.attrs.update({k: v for k, v in spectrum.as_dict().items() if np.ndim(v) == 0},
                   reference_load=reference_load, equivalent_level=spectrum.equivalent_level)


def create_history(file, n_tips):
    """/history: one empty dataset per column of ``fatigue.HISTORY``, extendable along the
    rows (per-tip columns n_tips wide)."""
    history = file.create_group("history")
    for name, (per_tip, units, description) in HISTORY.items():
        shape = (0, n_tips) if per_tip else (0,)
        dtype = np.int64 if name in INTEGER_HISTORY else np.float64
        ds = history.create_dataset(name, shape=shape, maxshape=(None,) + shape[1:],
                                    dtype=dtype, chunks=(4096,) + shape[1:], fletcher32=True)
        ds.attrs["units"] = units
        ds.attrs["description"] = description
    return history


def write_lattice(file, specimen):
    """/lattice: the packing, the intact stiffnesses, the initial crack and the specimen's
    dimensions as attributes."""
    pk = specimen.packing
    g = file.create_group("lattice")
    dataset(g, "positions", pk.positions, "m", "particle centres x, y")
    dataset(g, "radii", pk.radii, "m", "particle radii")
    dataset(g, "contacts", pk.contacts, "index", "particles p, q of each contact")
    dataset(g, "normals", pk.normals, "1", "unit normal of each contact, p to q")
    dataset(g, "arms", pk.arms, "m", "centre-to-contact-point distances l_p, l_q of each "
                                     "contact")
    dataset(g, "facet_length", pk.facet_length, "m", "length of each contact's facet, the "
                                                     "edge its particles' cells share")
    dataset(g, "kn", specimen.kn, "N/m", "intact normal stiffness k_n0 of each contact")
    dataset(g, "ks", specimen.ks, "N/m", "intact shear stiffness k_s0 of each contact")
    dataset(g, "initial_damage", specimen.damage0, "1", "damage D at N = 0")
    dataset(g, "initial_tips", specimen.tips, "index", "tip contacts at N = 0")
    g.attrs.update(n_particles=pk.n_particles, n_contacts=pk.n_contacts,
                   diameter=pk.mean_diameter, thickness=specimen.thickness,
                   a0=specimen.a0, ref_length=specimen.ref_length,
                   total_load=specimen.total_load,
                   **{f"effective_{k}": v for k, v in specimen.dimensions.items()})
    if specimen.initial_a_c is not None:
        dataset(g, "initial_a_c", specimen.initial_a_c, "m",
                "sub-particle extension a_c0 of each tip contact at N = 0")


def write_frame(file, frame: Frame):
    """/frames/<i>, the next i: the field of ``frame`` (attributes N, a, broken; datasets
    chunked and gzip-compressed)."""
    frames = file.require_group("frames")
    frames.attrs["description"] = "the field at the start, every K broken bonds, the end"
    g = frames.create_group(str(len(frames)))
    g.attrs.update(N=frame.n_cycles, a=frame.a, broken=frame.broken)
    for name, (attr, units, description) in FIELDS.items():
        ds = g.create_dataset(name, data=getattr(frame, attr), chunks=True,
                              compression="gzip", shuffle=True, fletcher32=True)
        ds.attrs.update(units=units, description=description)


def write_end(file, specimen, points, damage, crack_paths, contact_steps, events):
    """What a run writes when it ends: the tips' positions and the cracks (``points``: the
    contact points, m), the final damage (None: not written) and each tip's broken contacts
    with the steps spent on them."""
    _write_cracks(file, specimen, points, crack_paths, events)
    if damage is not None:
        dataset(file["lattice"], "final_damage", damage, "1", "damage D at the end of the run")
    paths = file["lattice"].require_group("crack_paths")
    paths.attrs["description"] = "contacts broken by each tip, in order"
    for k, path in enumerate(crack_paths):
        dataset(paths, f"tip{k}", np.asarray(path, np.int64), "index",
                f"contacts broken by tip {k}, in order")
    for k, steps in enumerate(contact_steps):
        dataset(paths, f"steps_tip{k}", np.asarray(steps, np.int64), "steps",
                f"fatigue steps spent on each contact broken by tip {k}")


def _write_cracks(file, specimen, points, crack_paths, events):
    """Tip positions per row, each crack's polyline and the events table."""
    from demfat.crackfront import crack_lines, event_table

    tips = file["history/tip_contact"][...]
    dataset(file["history"], "tip_position", points[tips].reshape(*tips.shape, 2), "m",
            "contact point of each tip's contact during the step (rows, tips, x y)")
    paths = file["lattice"].require_group("crack_paths")
    for name, (line, attrs) in crack_lines(specimen, crack_paths).items():
        ds = dataset(paths, name, line, "m", "polyline of the crack: the contact points of its "
                     "broken bonds in order along it")
        ds.attrs.update({k: np.asarray(v) for k, v in attrs.items()})
    table = file.create_dataset("events", data=event_table(events))
    table.attrs["units"] = "N: cycles; x, y: m"
    table.attrs["description"] = ("tip events in order: coalescence (crack meets crack) "
                                  "or through (crack meets the free boundary)")
