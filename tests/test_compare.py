"""`demfat compare theory` and `demfat compare compliance` on real runs; bad result files."""

import hashlib
import json

import h5py
import numpy as np
import pytest

from conftest import CASES, run_cli
from demfat.results import open_result


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The smoke case and the d = 2 and 4 mm plates, run once for this module."""
    folder = tmp_path_factory.mktemp("compare")
    out = {}
    for name in ("smoke", "plate_d2", "plate_d4"):
        path = folder / f"{name}.h5"
        proc = run_cli("run", CASES / f"{name}.toml", "-o", path, "-q")
        assert proc.returncode == 0, proc.stderr
        out[name] = path
    return out


def test_theory_table_and_group(runs):
    proc = run_cli("compare", "theory", runs["plate_d2"])
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    rows = [line.split() for line in lines if line.strip()[:4] in ("0.30", "0.50", "0.80")]
    assert [r[0] for r in rows] == ["0.30", "0.50", "0.80"]
    # The same figures as the plate acceptance: N within 3 % of theory at 0.5 and 0.8.
    for r in rows[1:]:
        assert abs(float(r[3].rstrip("%"))) < 3.0
    assert "summary plate_d2 vs theory: max |dN/N|" in proc.stdout
    with h5py.File(runs["plate_d2"]) as f:
        g = f["theory"]
        for name in ("N", "a", "a_rel", "delta_ratio"):
            assert g[name].attrs["units"] and len(g[name]) > 100
        assert g["delta_ratio"][0] == pytest.approx(0.933, abs=5e-4)


def test_theory_json_matches_the_table(runs):
    proc = run_cli("compare", "theory", runs["plate_d2"], runs["smoke"], "--json")
    data = json.loads(proc.stdout)
    assert [d["name"] for d in data] == ["plate_d2", "smoke"]
    row = next(r for r in data[0]["rows"] if r["a_rel"] == 0.5)
    h = open_result(runs["plate_d2"]).history
    assert row["N_dem"] == pytest.approx(np.interp(0.5, h["a_rel"], h["N"]))
    assert row["dN_rel"] == pytest.approx(row["N_dem"] / row["N_ref"] - 1)
    assert data[0]["summary"]["max_abs_dN_rel"] == max(abs(r["dN_rel"]) for r in data[0]["rows"])


def test_tolerance_exit_codes(runs):
    """--tolerance 0.001 on the d = 4 mm plate exits 3, --tolerance 0.2 exits 0."""
    assert run_cli("compare", "theory", runs["plate_d4"], "--tolerance", "0.001").returncode == 3
    assert run_cli("compare", "theory", runs["plate_d4"], "--tolerance", "0.2").returncode == 0


def test_compliance_g_agrees_with_the_loop(runs):
    """d = 2 mm: the loop's G of each contact within 1.5 % of the compliance G (measured
    0.55 %); the DEM - compliance gap is the paper scheme's integration error (measured
    -0.63 to -0.84 %, bound 1 %); the compliance - theory gap lies where the lattice's G
    ratio puts it: N of the Paris law over G_lattice against N over K^2/E is a weighted mean
    of (G_lattice / G_formula)^(-M/2) over the contacts crossed (mean value theorem)."""
    proc = run_cli("compare", "compliance", runs["plate_d2"], "--json")
    assert proc.returncode == 0, proc.stderr
    (data,) = json.loads(proc.stdout)
    contacts = {k: np.array(v) for k, v in data["contacts"].items()}
    g, g_loop = contacts["G"], contacts["G_loop"]
    assert len(g) == 14 and np.all(np.abs(g_loop / g - 1) < 0.015)
    m, b = 1.25, 0.05
    for x in (0.5, 0.8):
        dem = next(r for r in data["dem_vs_compliance"]["rows"] if r["a_rel"] == x)
        disc = next(r for r in data["compliance_vs_theory"]["rows"] if r["a_rel"] == x)
        assert abs(dem["dN_rel"]) < 0.01  # the integration error of dD_max = 1e-3
        crossed = contacts["a_mid"] < x * b
        ratio = (g / contacts["G_formula"])[crossed] ** (-m / 2)
        assert ratio.min() <= 1 + disc["dN_rel"] <= ratio.max(), (
            x, disc["dN_rel"], ratio.min(), ratio.max())
    with h5py.File(runs["plate_d2"]) as f:
        assert f["compliance/G"].attrs["units"] == "J/m^2"


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("kind", ["missing", "not hdf5", "truncated", "foreign hdf5",
                                  "damaged", "incomplete"])
def test_bad_result_files(tmp_path, runs, kind):
    path = tmp_path / "bad.h5"
    if kind == "not hdf5":
        path.write_text("N,a\n1,2\n")
    elif kind == "truncated":
        path.write_bytes(runs["smoke"].read_bytes()[:4096])
    elif kind == "foreign hdf5":
        with h5py.File(path, "w") as f:
            f["x"] = np.arange(3)
    elif kind in ("damaged", "incomplete"):
        path.write_bytes(runs["smoke"].read_bytes())
        with h5py.File(path, "r+") as f:
            if kind == "damaged":
                del f["history/a_rel"]
            else:
                f.attrs["status"] = "interrupted"
    before = _digest(path) if path.exists() else None
    for args in (("compare", "theory"), ("compare", "compliance"), ("plot",)):
        proc = run_cli(*args, path)
        assert proc.returncode == 2, (args, proc.stderr)
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
        assert str(path) in proc.stderr
    if before is not None:
        assert _digest(path) == before


def test_info_and_validate(runs):
    proc = run_cli("info", runs["plate_d2"])
    assert proc.returncode == 0
    for needle in ("plate_d2", "complete", "a/b reached a_rel_max", "implicit",
                   "steps        14000", "a/b = 0.8000"):  # 14 contacts of 1,000 steps
        assert needle in proc.stdout
    proc = run_cli("validate", CASES / "plate_d1.toml")
    assert proc.returncode == 0 and "16000 particles" in proc.stdout


def test_tips_in_step():
    """The tips-together compliance check is only for runs whose tips all moved at the same
    rows; one tip moving alone sends the run to the ordered check."""
    from demfat.compare import tips_in_step

    together = np.array([[3, 8], [3, 8], [4, 9], [4, 9], [5, 10]])
    apart = np.array([[3, 8], [4, 8], [4, 9], [5, 10]])
    assert tips_in_step({"tip_contact": together})
    assert not tips_in_step({"tip_contact": apart})
    assert tips_in_step({"tip_contact": together[:, :1]})


def test_random_plate_is_checked_in_the_run_order(tmp_path):
    """A DENT plate on a random packing (tips breaking at their own rows) is compared bond by
    bond in the order the run broke them, one row per broken bond; the square plate keeps the
    a/b grid with both tips broken together."""
    from demfat.case import load_case
    from demfat.compare import compare_compliance, tips_in_step
    from demfat.pathcompliance import break_order
    from demfat.simulation import run_case

    text = (CASES / "plate_random_d1.toml").read_text()
    for old, new in (("0.100 ", "0.040 "), ("0.160 ", "0.064 "), ("0.012 ", "0.006 "),
                     ("seed = 0", "seed = 1"), ("a_rel_max = 0.8", "a_rel_max = 0.5")):
        text = text.replace(old, new, 1)
    case = tmp_path / "small.toml"
    case.write_text(text)
    run_case(load_case(case), tmp_path / "small.h5")
    r = open_result(tmp_path / "small.h5")
    assert not tips_in_step(r.history)
    calls = []
    _, dem, _ = compare_compliance(r, write=False, on_break=lambda *a: calls.append(a))
    bonds = len(break_order(r.history))
    assert "run's order" in dem.reference and len(dem.rows) == bonds
    assert calls == [(j, bonds) for j in range(1, bonds + 1)]  # the progress reports
    run_case(load_case(CASES / "smoke.toml"), tmp_path / "smoke.h5")
    calls.clear()
    smoke = open_result(tmp_path / "smoke.h5")
    _, grid, _ = compare_compliance(smoke, write=False, on_break=lambda *a: calls.append(a))
    steps = min(len(p) for p in smoke.crack_paths)
    assert grid.reference == "compliance" and calls[-1] == (steps, steps) == (len(calls),) * 2
