"""Frames in the result and their ParaView export, read back with VTK's own reader."""

import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from conftest import CASES, one_line_error, run_cli
from demfat.case import load_case
from demfat.errors import InputError
from demfat.export import export_vtk
from demfat.results import open_result, read_frames
from demfat.simulation import run_case

from vtkmodules import vtkIOXML as vtk_xml
from vtkmodules.util.numpy_support import vtk_to_numpy


def _case_with(tmp_path, extra):
    text = (CASES / "smoke.toml").read_text()
    path = tmp_path / "case.toml"
    path.write_text(text + "\n" + extra)
    return path


@pytest.fixture(scope="module")
def framed(tmp_path_factory):
    """The smoke plate with a frame every 2 broken bonds."""
    tmp = tmp_path_factory.mktemp("framed")
    out = tmp / "framed.h5"
    case = load_case(_case_with(tmp, "[output]\nframes = 2\n"))
    assert run_case(case, out).status == "complete"
    return out


def _read_vtu(path):
    reader = vtk_xml.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def _cell(grid, name):
    return vtk_to_numpy(grid.GetCellData().GetArray(name))


def test_frames_layout(framed):
    """Frames at the start, every 2 broken bonds and at the end, chunked and compressed."""
    frames = read_frames(framed)
    r = open_result(framed)
    broken = [f.broken for f in frames]
    total = sum(len(p) for p in r.crack_paths)
    assert broken[0] == 0 and broken[-1] == total and total >= 6
    assert all(b - a >= 2 for a, b in zip(broken[:-2], broken[1:-1]))
    assert frames[0].n_cycles == r.history["N"][0] and frames[-1].n_cycles == r.history["N"][-1]
    assert frames[-1].a == pytest.approx(r.history["a"][-1], rel=1e-12)
    np.testing.assert_array_equal(frames[-1].damage, r.lattice["final_damage"])
    with h5py.File(framed) as f:
        ds = f["frames/1/force_n"]
        assert ds.compression == "gzip" and ds.chunks is not None
        assert ds.attrs["units"] == "N" and f["frames/1"].attrs["N"] == frames[1].n_cycles


def test_frame_forces_balance_the_load(framed):
    """Statics of the cut along the crack line: the normal forces of its bonds carry the whole
    load sigma 2b w; the frame's displacement gives the history's delta_bar."""
    r = open_result(framed)
    lat, la = r.lattice, r.lattice_attrs
    pos, contacts = lat["positions"], lat["contacts"]
    y_cut = pos[:, 1].mean()
    p, q = pos[contacts[:, 0]], pos[contacts[:, 1]]
    crossing = (p[:, 1] < y_cut) & (q[:, 1] > y_cut)
    top = pos[:, 1] == pos[:, 1].max()
    bottom = pos[:, 1] == pos[:, 1].min()
    for k, frame in enumerate(read_frames(framed)):
        assert frame.force_n[crossing].sum() == pytest.approx(la["total_load"], rel=1e-9)
        assert np.all(frame.force_n[frame.damage == 1.0] == 0.0)
        if k in (0, len(read_frames(framed)) - 1):
            u = frame.displacement[:, 1]
            dbar = u[top].mean() - u[bottom].mean()
            row = 0 if k == 0 else -1
            assert dbar == pytest.approx(r.history["delta_bar"][row], rel=1e-10)


def test_vtk_matches_the_result(framed, tmp_path):
    """Every .vtu read back by VTK: positions, radius, displacement, rotation, bonds and D
    equal to the HDF5's; the .pvd times are N; crack polylines start at the edge."""
    pvd, cracks_pvd = export_vtk(framed, tmp_path)
    r = open_result(framed)
    frames = read_frames(framed)
    lat = r.lattice
    entries = ET.parse(pvd).getroot().find("Collection").findall("DataSet")
    assert [float(e.get("timestep")) for e in entries] == [f.n_cycles for f in frames]
    crack_entries = ET.parse(cracks_pvd).getroot().find("Collection").findall("DataSet")
    assert [float(e.get("timestep")) for e in crack_entries] == [f.n_cycles for f in frames]
    for entry, frame in zip(entries, frames):
        grid = _read_vtu(tmp_path / entry.get("file"))
        points = vtk_to_numpy(grid.GetPoints().GetData())
        np.testing.assert_allclose(points[:, :2], lat["positions"], rtol=0, atol=1e-12)
        pd = grid.GetPointData()
        np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("radius")), lat["radii"])
        u = vtk_to_numpy(pd.GetArray("displacement"))
        np.testing.assert_array_equal(u[:, :2], frame.displacement)
        np.testing.assert_array_equal(vtk_to_numpy(pd.GetArray("rotation")), frame.rotation)
        conn = vtk_to_numpy(grid.GetCells().GetConnectivityArray()).reshape(-1, 2)
        np.testing.assert_array_equal(conn, lat["contacts"])
        assert {grid.GetCellType(i) for i in range(grid.GetNumberOfCells())} == {3}
        np.testing.assert_allclose(_cell(grid, "D"), frame.damage, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(_cell(grid, "F_n"), frame.force_n)
        np.testing.assert_array_equal(_cell(grid, "F_s"), frame.force_s)
        np.testing.assert_array_equal(_cell(grid, "broken"), frame.damage == 1.0)
    last = _read_vtu(tmp_path / crack_entries[-1].get("file"))
    assert last.GetNumberOfCells() == 2 and last.GetCellType(0) == 4  # one polyline per tip
    line = last.GetCell(0)
    xy = np.array([line.GetPoints().GetPoint(i)[:2] for i in range(line.GetNumberOfPoints())])
    d = r.lattice_attrs["diameter"]
    n_broken = round(float(np.atleast_1d(r.lattice_attrs["a0"])[0]) / d) + len(r.crack_paths[0])
    np.testing.assert_allclose(xy[:, 1], lat["positions"][:, 1].mean(), atol=1e-12)
    np.testing.assert_allclose(xy[:, 0], d * (np.arange(n_broken) + 0.5), atol=1e-12)


def test_export_without_frames_solves_the_final_state(tmp_path):
    """A result without frames: one frame of the final damage, its field from a fresh exact
    solve, whose delta_bar matches the run's last row."""
    out = tmp_path / "plain.h5"
    assert run_case(load_case(CASES / "smoke.toml"), out).status == "complete"
    proc = run_cli("export", "vtk", out, "-o", tmp_path / "vtk")
    assert proc.returncode == 0, proc.stderr
    r = open_result(out)
    entries = ET.parse(tmp_path / "vtk" / "smoke.pvd").getroot().iter("DataSet")
    (entry,) = list(entries)
    assert float(entry.get("timestep")) == r.history["N"][-1]
    grid = _read_vtu(tmp_path / "vtk" / entry.get("file"))
    np.testing.assert_array_equal(_cell(grid, "D"), r.lattice["final_damage"])
    pos = r.lattice["positions"]
    u = vtk_to_numpy(grid.GetPointData().GetArray("displacement"))[:, 1]
    dbar = u[pos[:, 1] == pos[:, 1].max()].mean() - u[pos[:, 1] == pos[:, 1].min()].mean()
    assert dbar == pytest.approx(r.history["delta_bar"][-1], rel=1e-9)


def test_export_bad_input(tmp_path):
    """A missing result and a file that is not HDF5: one line, exit 2, nothing written."""
    one_line_error(run_cli("export", "vtk", tmp_path / "none.h5", "-o", tmp_path / "o"),
                   "no such result file")
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    with pytest.raises(InputError, match="not an HDF5 file"):
        export_vtk(bad, tmp_path / "o")
    assert not (tmp_path / "o").exists()
