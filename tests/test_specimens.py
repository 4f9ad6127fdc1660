"""SENT, M(T), C(T) and polygon specimens on any packing: their geometry, loads, K solutions,
bad input, the specimen figure, and (slow) their lives against the Paris integration of K."""

import math
import re

import numpy as np
import pytest

from conftest import CASES, one_line_error, run_cli
from demfat.case import parse_case
from demfat.simulation import build_specimen
from demfat.specimens import CT_HOLE_RADIUS, ct_holes

POLYGON = """schema_version = 1
[case]
name = "holed"
[specimen]
kind = "polygon"
thickness = 0.01
outline = [[0.0, 0.0], [0.06, 0.0], [0.06, 0.1], [0.0, 0.1]]
holes = [[[0.035, 0.045], [0.045, 0.045], [0.045, 0.055], [0.035, 0.055]]]
cracks = [[[0.0, 0.05], [0.012, 0.05]]]
ref_length = 0.06
[specimen.regions.grip]
box = [0.0, 0.095, 0.06, 0.1]
force = [0.0, 2000.0]
[specimen.regions.base]
box = [0.0, 0.0, 0.06, 0.005]
fixed = ["x", "y"]
[packing]
kind = "hex"
diameter = 0.004
[material]
E = 10e9
nu = 0.2
[paris]
C = 1e-12
M = 1.25
[fatigue]
a_rel_max = 0.4
"""


def _coarse(name, diameter):
    """A case of cases/ with a coarser packing."""
    text = (CASES / f"{name}.toml").read_text()
    text = re.sub(r"(?m)^diameter = \S+", f"diameter = {diameter}", text)
    return parse_case(text, f"{name}.toml")


def test_ct_proportions_and_pin_loads():
    """C(T) of E647: no particle centre inside a pin hole; each pin carries +-P on the half of
    its hole facing the load, with its resultant on the load line (so the constraints carry
    no reaction); delta_bar is work-conjugate to P; a0 is measured from the load line."""
    case = _coarse("ct_hex", 0.002)
    sp = build_specimen(case)
    w = case.specimen.width
    holes, radius = ct_holes(w)
    pos = sp.packing.positions
    assert radius == pytest.approx(CT_HOLE_RADIUS * w)
    for c in holes:
        assert np.hypot(*(pos - c).T).min() >= radius
    fy = sp.load[:, 1]
    up, down = fy > 0, fy < 0
    assert fy[up].sum() == pytest.approx(1000.0) and fy[down].sum() == pytest.approx(-1000.0)
    assert np.all(pos[up, 1] > holes[0][1]) and np.all(pos[down, 1] < holes[1][1])
    assert np.sum(fy[up] * pos[up, 0]) / 1000 == pytest.approx(0.25 * w, rel=1e-12)
    assert np.sum(fy[down] * pos[down, 0]) / -1000 == pytest.approx(0.25 * w, rel=1e-12)
    assert np.sum(sp.load * sp.measure) * sp.total_load == pytest.approx(
        np.sum(sp.load**2), rel=1e-12)
    assert abs(sp.a0[0] - case.specimen.crack_length) <= sp.packing.mean_diameter
    assert sp.ref_length == w and sp.a_rel_name == "a/W"


def test_mt_and_sent_cracks():
    """M(T): two tips running outwards from the centre, half-lengths a0 within a diameter of
    a, a_rel = 2a/W (ref_length W/2), mirror-image tips even when the crack line runs along
    a row of centres; SENT: one tip from the left edge, a_rel = a/W."""
    mt = build_specimen(_coarse("mt_hex", 0.004))
    assert mt.n_tips == 2 and mt.ref_length == pytest.approx(0.05, rel=1e-3)
    assert np.allclose(mt.directions, [[-1, 0], [1, 0]])
    assert mt.a0.sum() == pytest.approx(0.02, abs=0.004)
    # d = 4 mm: the crack line runs along a row of centres; the tips are still mirror images
    mid = mt.packing.positions[mt.packing.contacts[mt.tips]].mean(1)
    assert mid[0, 0] + mid[1, 0] == pytest.approx(0.1, rel=1e-12)
    assert mt.a0[0] == mt.a0[1]
    sent = build_specimen(_coarse("sent_hex", 0.004))
    assert sent.n_tips == 1 and sent.a_rel_name == "a/W"
    assert sent.ref_length == pytest.approx(0.1, rel=1e-3)
    assert sent.a0[0] == pytest.approx(0.02, abs=0.004)


def test_paris_theory_closed_form():
    """paris_theory against closed forms for K = sigma sqrt(pi a), M = 2: N = ln(a/a0) /
    (C pi sigma^2), and delta_bar - delta_bar(a0) = n pi sigma (a^2 - a0^2) / (E W) for the
    load F = sigma W w (n tips); to 1e-6."""
    from demfat.theory import paris_theory

    sigma, c, e, w, n = 1e6, 1e-12, 10e9, 0.1, 2
    th = paris_theory(lambda a: sigma * np.sqrt(np.pi * a), 0.01, 0.03, w / 2, n, 1.0,
                      sigma * w, e, c, 2.0, 0.0, 1.0, 0.0)
    assert th.n_cycles[-1] == pytest.approx(math.log(3) / (c * np.pi * sigma**2), rel=1e-6)
    du = th.delta_bar[-1] - th.delta_bar[0]
    assert du == pytest.approx(n * np.pi * sigma * (0.03**2 - 0.01**2) / (e * w), rel=1e-6)


def test_ct_validity_note():
    """C(T) below a/W = 0.2: a warning naming the range, and the run still goes."""
    from demfat.specimens import validity_note

    text = (CASES / "ct_hex.toml").read_text().replace("crack_length = 0.015",
                                                       "crack_length = 0.005")
    note = validity_note(parse_case(text, "ct.toml"))
    assert "warning" in note and "[0.2, 1]" in note
    assert validity_note(parse_case((CASES / "ct_hex.toml").read_text(), "ct.toml")) == ""


def test_polygon_holes_regions_and_compliance(tmp_path):
    """A polygon with a hole: no particle centre in the hole or outside; the grip's force and
    the base's supports on their boxes' particles; the run and `compare compliance` go,
    `compare theory` is refused (no K solution), exit 2."""
    case = parse_case(POLYGON, "holed.toml")
    sp = build_specimen(case)
    pos = sp.packing.positions
    in_hole = (pos[:, 0] > 0.035) & (pos[:, 0] < 0.045) & (pos[:, 1] > 0.045) & (
        pos[:, 1] < 0.055)
    assert not in_hole.any() and pos.min() >= 0 and pos[:, 0].max() <= 0.06
    assert sp.load[:, 1].sum() == pytest.approx(2000.0)
    assert np.all(pos[sp.load[:, 1] > 0, 1] >= 0.095)
    assert np.all(pos[sp.constraints[:, 0], 1] <= 0.005)
    from demfat.compare import compare_compliance, compare_theory
    from demfat.errors import InputError
    from demfat.results import open_result
    from demfat.simulation import run_case

    out = tmp_path / "holed.h5"
    assert run_case(case, out).status == "complete"
    _, dem, _ = compare_compliance(open_result(out), write=False)
    assert dem.rows and abs(dem.rows[-1].dn_rel) < 0.03  # measured +1.85 % (d = 4 mm)
    with pytest.raises(InputError, match="no LEFM K solution"):
        compare_theory(open_result(out), write=False)


BAD_POLYGON = {
    "self-intersecting": (
        "outline = [[0.0, 0.0], [0.06, 0.0], [0.06, 0.1], [0.0, 0.1]]",
        "outline = [[0.0, 0.0], [0.06, 0.1], [0.06, 0.0], [0.0, 0.1]]",
        r"\[specimen\] outline: the polygon is self-intersecting"),
    "crack outside": ("cracks = [[[0.0, 0.05], [0.012, 0.05]]]",
                      "cracks = [[[-0.01, 0.05], [0.012, 0.05]]]",
                      r"\[specimen\] cracks\[0\]: the segment .* leaves the polygon"),
    "empty region": ("box = [0.0, 0.0, 0.06, 0.005]", "box = [0.0, 0.0, 0.06, 0.0005]",
                     r"\[specimen\] regions.base: the box .* holds no particle"),
    "falls apart": (  # two boxes joined by a neck narrower than a particle
        "outline = [[0.0, 0.0], [0.06, 0.0], [0.06, 0.1], [0.0, 0.1]]",
        "outline = [[0.0, 0.0], [0.06, 0.0], [0.06, 0.07], [0.031, 0.07], [0.031, 0.08], "
        "[0.06, 0.08], [0.06, 0.1], [0.0, 0.1], [0.0, 0.08], [0.029, 0.08], [0.029, 0.07], "
        "[0.0, 0.07]]", r"\[specimen\] outline: the packing falls apart into \d+ parts"),
}


@pytest.mark.parametrize("name", BAD_POLYGON)
def test_bad_polygon(name):
    """Bad polygon input is refused with one CaseError line naming the file and the key."""
    from demfat.case import CaseError

    old, new, message = BAD_POLYGON[name]
    assert old in POLYGON
    with pytest.raises(CaseError, match=r"^bad\.toml: " + message):
        build_specimen(parse_case(POLYGON.replace(old, new), "bad.toml"))


def test_bad_polygon_cli(tmp_path):
    """A region holding no particle, found while building: exit 2, one line, nothing
    written."""
    old, new, message = BAD_POLYGON["empty region"]
    path = tmp_path / "bad.toml"
    path.write_text(POLYGON.replace(old, new))
    out = tmp_path / "bad.h5"
    one_line_error(run_cli("run", path, "-q", "-o", out), re.escape(str(path)), message)
    assert not out.exists()


def test_plot_specimen(tmp_path):
    """`demfat plot specimen` draws a case's specimen without running it."""
    from demfat.specimen_plot import specimen_figures

    path = tmp_path / "holed.toml"
    path.write_text(POLYGON)
    (figure,) = specimen_figures([path], tmp_path)
    assert figure == tmp_path / "holed_specimen.png"
    assert figure.stat().st_size > 10_000 and not (tmp_path / "holed.h5").exists()


def _life_against_theory(tmp_path, name, rows):
    """Run cases/<name>.toml; N of the DEM against the Paris integration of K at ``rows``."""
    out = tmp_path / f"{name}.h5"
    assert run_cli("run", CASES / f"{name}.toml", "-q", "-o", out,
                   timeout=3600).returncode == 0
    from demfat.compare import compare_theory
    from demfat.results import open_result

    comp = compare_theory(open_result(out), write=False)
    return {round(r.a_rel, 2): r.dn_rel for r in comp.rows if round(r.a_rel, 2) in rows}, out


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sent_hex", "mt_hex", "ct_hex"])
def test_astm_life_against_k(tmp_path, name):
    """SENT, M(T), C(T) on hex packings with 50 particles across the ligament at a_rel = 0.5:
    N within 3 % of the Paris integration of each K solution there (measured -0.75 %,
    -1.85 %, -2.34 %)."""
    dn, _ = _life_against_theory(tmp_path, name, {0.5})
    assert abs(dn[0.5]) < 0.03


@pytest.mark.slow
def test_dent_hex_d1(tmp_path):
    """The paper's DENT plate on a hex packing, d = 1 mm (consistent scheme): N at a/b = 0.5
    and 0.8 within 3 % of Eq. 17-20 (measured -0.14 %, +0.33 %) and within 0.5 % of its own
    `compare compliance` (measured +0.42 %, +0.40 %; run to a/b = 0.85 so that the compliance
    integration, which ends at the last bond broken, covers 0.8)."""
    from demfat.compare import compare_compliance
    from demfat.results import open_result

    dn, _ = _life_against_theory(tmp_path, "plate_hex_d1", {0.5, 0.8})
    assert abs(dn[0.5]) < 0.03 and abs(dn[0.8]) < 0.03
    case = tmp_path / "hex085.toml"
    case.write_text((CASES / "plate_hex_d1.toml").read_text().replace(
        "a_rel_max = 0.8", "a_rel_max = 0.85"))
    out = tmp_path / "hex085.h5"
    assert run_cli("run", case, "-q", "-o", out, timeout=3600).returncode == 0
    _, dem, _ = compare_compliance(open_result(out), write=False)
    rows = {round(r.a_rel, 2): r.dn_rel for r in dem.rows}
    assert abs(rows[0.5]) < 0.005 and abs(rows[0.8]) < 0.005, rows


def test_polygon_case_reads_back():
    """The resolved polygon case (lists, tables, the defaulted ref_length) reads back."""
    case = parse_case(POLYGON.replace("ref_length = 0.06\n", ""), "holed.toml")
    again = parse_case(case.resolved_toml(), "resolved")
    for key in ("outline", "holes", "cracks", "regions", "thickness"):
        assert getattr(again.specimen, key) == getattr(case.specimen, key)
    assert again.ref_length == pytest.approx(0.06)
