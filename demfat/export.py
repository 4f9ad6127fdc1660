"""`demfat export vtk`: a result's frames as ParaView files (VTK XML, written by pyevtk).

Per frame i, ``<case>_<i>.vtu`` holds the lattice: the particles as points (radius, displacement
u_x, u_y, 0 and rotation theta as point data) and the bonds as line cells between their particles
(damage D, normal force F_n, shear force F_s and broken = 1 where D = 1 as cell data), and
``<case>_cracks_<i>.vtu`` the crack path of each tip as a polyline through the contact points of
its broken bonds, edge first. ``<case>.pvd`` and ``<case>_cracks.pvd`` (pyevtk's VtkGroup)
collect them with the frame's N as the time value. A result without frames is exported as one
frame of its final state: the final damage, and the field of an exact (implicit) solve at it.
"""

from pathlib import Path

import numpy as np

from demfat.errors import InputError
from demfat.frames import Frame, frame_of
from demfat.results import Result, open_result, read_frames

#: Initial-crack bonds within this many diameters of each other form one polyline.
CHAIN_RADIUS = 1.5


def final_frame(result: Result) -> Frame:
    """The final state of a result without frames: its final damage, solved exactly."""
    from demfat.compare import result_case
    from demfat.simulation import build_specimen
    from demfat.solvers import make_solver

    if "final_damage" not in result.lattice:
        raise InputError(f"{result.path}: the result has no final damage (status "
                         f"{result.attrs.get('status')!r}) and no frames; nothing to export")
    specimen = build_specimen(result_case(result))
    solver = make_solver("implicit", specimen)
    final = result.lattice["final_damage"]
    changed = np.flatnonzero(final != specimen.damage0)
    solver.set_damage(changed, final[changed])
    solver.commit()
    h = result.history
    broken = sum(len(p) for p in result.crack_paths)
    return frame_of(specimen, solver, h["N"][-1], h["a"][-1], broken)


def _initial_chain(points, initial, start, reach):
    """Initially broken bonds chained from the tip's first bond outwards, nearest first, each
    within ``reach`` (m) of the previous; returned edge first."""
    chain, here, left = [], points[start], list(initial)
    while left:
        dist = np.linalg.norm(points[left] - here, axis=1)
        k = int(np.argmin(dist))
        if dist[k] > reach:
            break
        chain.append(left.pop(k))
        here = points[chain[-1]]
    return chain[::-1]


def crack_polylines(result: Result, damage):
    """Contact ids of each tip's crack path at damage ``damage``: its initial crack, then the
    bonds it broke so far (those of /lattice/crack_paths with D = 1)."""
    lat = result.lattice
    pos, contacts = lat["positions"], lat["contacts"]
    first = contacts[:, 0]  # contact point: the arm l_p from the centre of p along the normal
    arm = lat["arms"][:, 0] if "arms" in lat else lat["radii"][first]
    points = pos[first] + lat["normals"] * arm[:, None]
    initial = np.flatnonzero(lat["initial_damage"] == 1.0)
    reach = CHAIN_RADIUS * float(result.lattice_attrs["diameter"])
    lines = []
    for k, tip in enumerate(lat["initial_tips"]):
        chain = _initial_chain(points, initial, int(tip), reach)
        path = result.crack_paths[k] if k < len(result.crack_paths) else np.empty(0, int)
        done = np.cumprod(damage[path] == 1.0).astype(bool)
        lines.append(np.concatenate([np.asarray(chain, np.int64), path[done]]))
    return points, lines


def _write_lattice(stem, result, frame):
    from pyevtk.hl import unstructuredGridToVTK
    from pyevtk.vtk import VtkLine

    lat = result.lattice
    pos, contacts = lat["positions"], lat["contacts"]
    z = np.zeros(len(pos))
    m = len(contacts)
    u = frame.displacement
    return unstructuredGridToVTK(
        str(stem), np.ascontiguousarray(pos[:, 0]), np.ascontiguousarray(pos[:, 1]), z,
        connectivity=np.ascontiguousarray(contacts.ravel(), np.int64),
        offsets=np.arange(2, 2 * m + 1, 2, dtype=np.int64),
        cell_types=np.full(m, VtkLine.tid, np.uint8),
        cellData={"D": frame.damage, "F_n": frame.force_n, "F_s": frame.force_s,
                  "broken": (frame.damage == 1.0).astype(np.int32)},
        pointData={"radius": np.ascontiguousarray(lat["radii"]),
                   "displacement": (np.ascontiguousarray(u[:, 0]),
                                    np.ascontiguousarray(u[:, 1]), z.copy()),
                   "rotation": frame.rotation})


def _write_cracks(stem, result, frame):
    from pyevtk.hl import unstructuredGridToVTK
    from pyevtk.vtk import VtkPolyLine

    points, lines = crack_polylines(result, frame.damage)
    tips = [k for k, line in enumerate(lines) if len(line) >= 2]
    ids = np.concatenate([lines[k] for k in tips] + [np.empty(0, np.int64)])
    xy = points[ids]
    sizes = np.array([len(lines[k]) for k in tips], np.int64)
    return unstructuredGridToVTK(
        str(stem), np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]),
        np.zeros(len(ids)), connectivity=np.arange(len(ids), dtype=np.int64),
        offsets=np.cumsum(sizes), cell_types=np.full(len(tips), VtkPolyLine.tid, np.uint8),
        cellData={"tip": np.array(tips, np.int32)})


def export_vtk(path, out_dir) -> list[Path]:
    """Write the .vtu files of every frame of result ``path`` and their two .pvd collections
    into ``out_dir``; returns the .pvd paths."""
    try:
        from pyevtk.vtk import VtkGroup
    except ImportError:
        raise InputError("demfat export vtk needs pyevtk: pip install 'demfat[vtk]'") from None
    result = open_result(path, require_complete=False)
    if result.attrs.get("status") == "running":
        raise InputError(f"{path}: the run has not ended (status 'running'); nothing to export")
    frames = read_frames(result.path) or [final_frame(result)]
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{out_dir}: not a directory; expected the output folder of the .vtu "
                         "files")
    out_dir.mkdir(parents=True, exist_ok=True)
    name = result.name
    lattice, cracks = VtkGroup(str(out_dir / name)), VtkGroup(str(out_dir / f"{name}_cracks"))
    for i, frame in enumerate(frames):
        time = float(frame.n_cycles)
        lattice.addFile(_write_lattice(out_dir / f"{name}_{i:04d}", result, frame), time)
        cracks.addFile(_write_cracks(out_dir / f"{name}_cracks_{i:04d}", result, frame), time)
    lattice.save()
    cracks.save()
    return [out_dir / f"{name}.pvd", out_dir / f"{name}_cracks.pvd"]
