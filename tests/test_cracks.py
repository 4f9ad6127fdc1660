"""Cracks in any direction: [[crack]] segments and initiation, the tip search ahead of the
tip, the energy released by several tips, coalescence events and the result's crack paths."""

import math
from pathlib import Path

import numpy as np
import pytest

from demfat.calibration import calibrate
from demfat.contact import tip_state
from demfat.crackspec import CrackSpec, apply_cracks
from demfat.random_packing import random_packing
from demfat.solvers import make_solver
from demfat.specimen import outline, plate

D = 1e-3


@pytest.fixture(scope="module")
def inclined():
    """A 16 x 16 mm random plate (d = 1 mm) with a centre crack of half-length 3 mm at 45
    degrees, tips at both ends."""
    pk, _ = random_packing(0.016, 0.016, D, 1.5, 3, 0.15)
    cal = calibrate(pk, "random", 1.0, 10e9, 0.2, None, None)
    x0, y0, x1, y1 = outline(pk)
    sp = plate(pk, x1 - x0, y1 - y0, 1.0, 0.004, 1e6, cal.kn, cal.ks)
    h = 0.003 / math.sqrt(2)
    c = 0.008
    return apply_cracks(sp, [CrackSpec((c - h, c - h), (c + h, c + h), 2)])


def test_released_energy_of_all_tips_is_the_structures(inclined):
    """Clapeyron with several tips in mixed mode: damaging both tips of an inclined crack at
    once releases, summed over the tips' normal and shear components, exactly the
    structure's 1/2 f . (u_1 - u_0) under the fixed load (measured 1.1e-15). The resultant
    triangles of Eq. 3-7 and Sec. 3.2 (b), whose angle theta moves with the mode mix between
    the two states, are an estimate of it: measured 0.70 % low here (1.15 % high on a 24 mm
    plate)."""
    sp = inclined
    solver = make_solver("implicit", sp)
    tips = sp.tips
    dn0, ds0 = solver.contact_displacements(tips)
    f0, delta0, _ = tip_state(dn0, ds0, sp.kn[tips], sp.ks[tips], np.zeros(2))
    u0 = solver.displacement().copy()
    d1 = np.array([0.3, 0.55])
    solver.set_damage(tips, d1)
    dn1, ds1 = solver.contact_displacements(tips)
    f1, delta1, _ = tip_state(dn1, ds1, sp.kn[tips], sp.ks[tips], d1)
    work = 0.5 * float(np.sum(sp.load * (solver.displacement() - u0)))
    bilinear = 0.5 * float(np.sum(d1 * (sp.kn[tips] * dn0 * dn1 + sp.ks[tips] * ds0 * ds1)))
    triangles = 0.5 * float(np.sum(np.abs(delta0 * f1 - delta1 * f0)))
    assert abs(bilinear / work - 1) < 1e-9
    assert abs(triangles / work - 1) < 0.021


SQUARE_CASE = """schema_version = 1
[case]
name = "two"
[specimen]
kind = "plate"
width = 0.020
height = 0.020
thickness = 1.0
crack_length = 0.004
[packing]
diameter = 0.001
[material]
E = 10e9
[paris]
C = 1e-12
M = 1.25
[loading]
sigma = 1e6
"""


def _square(cracks):
    from demfat.case import parse_case
    from demfat.simulation import build_specimen

    return build_specimen(parse_case(SQUARE_CASE + cracks, "two.toml"))


@pytest.mark.parametrize("table, message", [
    ("[[crack]]\nstart = [0, 0.01]\n", "[[crack]] 1 end: missing"),
    ("[[crack]]\nstart = [0, 0.01]\nend = [0.03, 0.01]\n", "lies outside the specimen"),
    ("[[crack]]\nstart = [0, 0.01]\nend = [0.005, 0.01]\ntip = 2\n", "unknown key 'tip'"),
    ("[[crack]]\nstart = [0, 0.01]\nend = [0.005, 0.01]\ntips = 3\n", "tips: expected 1"),
    ("[[crack]]\ninitiate = {box = [0.01, 0, 0.005, 0.01]}\n", "initiate.box: expected"),
])
def test_bad_crack_table_is_one_line_naming_the_key(table, message):
    """A wrong [[crack]] table is refused with one line naming the file, the table and the
    key."""
    from demfat.case import CaseError, parse_case

    with pytest.raises(CaseError) as err:
        parse_case(SQUARE_CASE + table, "two.toml")
    text = str(err.value)
    assert text.startswith("two.toml: ") and message in text and "\n" not in text


def test_crack_tables_replace_the_built_in_crack():
    """[[crack]] segments replace the plate's edge cracks: an edge crack has one tip at its
    end, an interior one two tips pointing away from its middle, on one crack."""
    sp = _square("[[crack]]\nstart = [0, 0.010]\nend = [0.005, 0.010]\n"
                 "[[crack]]\nstart = [0.010, 0.014]\nend = [0.016, 0.014]\ntips = 2\n")
    assert sp.n_tips == 3 and list(sp.tip_crack) == [0, 1, 1]
    assert sp.damage0.sum() == 5 + 6  # bonds crossed: 5 and 6 vertical bonds of d = 1 mm
    np.testing.assert_allclose(sp.directions, [[1, 0], [1, 0], [-1, 0]])
    np.testing.assert_allclose(sp.a0, [0.005, 0.003, 0.003], rtol=1e-12)


class _Tension:
    """A solver stand-in: the normal opening of every contact is given."""

    def __init__(self, opening):
        self.opening = opening

    def contact_displacements(self, contacts):
        return self.opening[contacts], np.zeros(len(contacts))

    def damage(self):
        return np.zeros(len(self.opening))


def test_tip_search_leaves_out_the_bonds_behind_the_tip():
    """The next tip is the most stretched bond ahead of the broken one along the crack
    direction, not a more stretched bond behind it on the crack's own faces."""
    from demfat.tipsearch import TipSearch

    sp = _square("")
    search = TipSearch(sp, rule="force")  # the side rule is the same under both rules
    points = sp.packing.contact_points
    old = int(sp.tips[0])
    near = search.near(old)
    ahead = near[(points[near] - points[old]) @ [1.0, 0.0] > 0]
    behind = near[(points[near] - points[old]) @ [1.0, 0.0] < 0]
    opening = np.zeros(sp.packing.n_contacts)
    opening[behind[0]], opening[ahead[0]] = 2.0, 1.0
    solver = _Tension(opening)
    damage = np.zeros(sp.packing.n_contacts)
    assert search.next_tip(solver, damage, old, [], [1.0, 0.0]) == ahead[0]
    assert search.next_tip(solver, damage, old, [], None) == behind[0]


def _two_edge_cracks(y1, x1):
    """The square test plate with crack 0 from the left edge to x = 8 mm at y = 10 mm and
    crack 1 from the right edge to ``x1`` at ``y1`` (m); returns it and the function giving
    the bond whose contact point is nearest (x, y)."""
    sp = _square("[[crack]]\nstart = [0, 0.010]\nend = [0.008, 0.010]\n"
                 f"[[crack]]\nstart = [0.020, {y1}]\nend = [{x1}, {y1}]\n")
    points = sp.packing.contact_points

    def bond_at(x, y):
        return int(np.argmin(np.linalg.norm(points - [x, y], axis=1)))

    return sp, bond_at


def test_crack_meeting_crack_is_a_coalescence_event():
    """A tip that breaks a bond whose facet touches another crack's broken facet ends in a
    coalescence event naming both cracks; one that reaches the free edge ends 'through'."""
    from demfat.crackfront import CrackFronts
    from demfat.tipsearch import TipSearch

    sp, bond_at = _two_edge_cracks(0.011, 0.008)
    fronts = CrackFronts(sp, TipSearch(sp))
    assert fronts.broken(0, int(sp.tips[0]), 10.0) is None  # ahead on its own line
    # the bond between the discs at (8.5, 10.5) and (9.5, 10.5) mm: its facet runs from
    # (9, 10) to (9, 11) mm, the corner of crack 1's broken facets at y = 11 mm
    event = fronts.broken(0, bond_at(0.009, 0.0105), 12.0)
    assert (event.kind, event.tip, event.crack, event.other, event.n_cycles) == (
        "coalescence", 0, 0, 1, 12.0)
    fronts = CrackFronts(sp, TipSearch(sp))
    event = fronts.broken(0, bond_at(0.0195, 0.005), 20.0)
    assert (event.kind, event.other) == ("through", -1)


def test_a_ligament_failing_beside_another_crack_is_a_coalescence():
    """A tip whose contact can no longer shed load (final fracture) within the search radius
    (4 d) of another crack's broken bonds: the ligament between the two cracks fails, a
    coalescence event naming both; farther than that, or near its own crack only, none."""
    from demfat.crackfront import CrackFronts
    from demfat.fatigue import _fracture_reason
    from demfat.schemes import FinalFracture
    from demfat.tipsearch import TipSearch

    sp, bond_at = _two_edge_cracks(0.012, 0.010)
    fronts = CrackFronts(sp, TipSearch(sp))
    # 1.5 mm below crack 1's faces, 2.5 mm past crack 0's end
    event = fronts.ligament(0, bond_at(0.0105, 0.0105), 150.0)
    assert (event.kind, event.tip, event.crack, event.other, event.n_cycles) == (
        "coalescence", 0, 0, 1, 150.0)
    assert fronts.events == [event]
    fronts = CrackFronts(sp, TipSearch(sp))
    assert fronts.ligament(0, bond_at(0.0045, 0.0035), 150.0) is None  # 8 mm below crack 1
    assert fronts.ligament(1, bond_at(0.0155, 0.0145), 150.0) is None  # its own crack only

    class Loop:  # the fatigue loop's parts the reason reads
        t = type("Tips", (), dict(tips=np.array([bond_at(0.0105, 0.0105), 0]),
                                  n_cycles=150.0))()
        fronts = CrackFronts(sp, TipSearch(sp))

    reason = _fracture_reason(Loop, FinalFracture("final fracture: tip 0", tip=0))
    assert reason.startswith("coalescence: tip 0 (crack 0) met crack 1 at N = 150"), reason
    assert _fracture_reason(Loop, FinalFracture("final fracture: none")) == \
        "final fracture: none"


def test_specimen_coming_apart_beside_another_crack_is_a_coalescence():
    """A tip's break that makes the stiffness singular (the specimen comes apart at the
    commit) within the search radius of another crack's broken bonds: the run stops with a
    coalescence event naming both cracks; elsewhere the singular stiffness goes on up."""
    from demfat.crackfront import CrackFronts
    from demfat.errors import SingularStiffness
    from demfat.fatigue import _Loop
    from demfat.tipsearch import TipSearch

    sp, bond_at = _two_edge_cracks(0.012, 0.010)

    class Solver:
        def commit(self):
            raise SingularStiffness("capacitance rcond 1e-17")

    def loop(contact):
        tips = type("Tips", (), dict(tips=np.array([contact, 0]), n_cycles=150.0,
                                     extend=lambda self, ends: None))()
        return type("Loop", (), dict(t=tips, solver=Solver(),
                                     fronts=CrackFronts(sp, TipSearch(sp))))()

    ends = np.array([True, False])
    near = loop(bond_at(0.0105, 0.0105))  # 1.5 mm below crack 1's faces
    reason = _Loop.move_tips(near, ends)
    assert reason.startswith("coalescence: tip 0 (crack 0) met crack 1 at N = 150"), reason
    assert "coming apart" in reason and near.fronts.events[0].kind == "coalescence"
    with pytest.raises(SingularStiffness):
        _Loop.move_tips(loop(bond_at(0.0045, 0.0035)), ends)  # 8 mm below crack 1


def test_initiation_starts_on_the_most_stretched_bond_of_its_box():
    """A crack that initiates takes the bond of largest tensile normal force in its box
    (uniform tension: a vertical bond), with that bond's facet as its direction."""
    from demfat.crackfront import initiate
    from demfat.tips import TipState

    sp = _square("[[crack]]\ninitiate = {box = [0.004, 0.008, 0.008, 0.012]}\n")
    assert sp.damage0.sum() == 0 and sp.a0[0] == 0
    solver = make_solver("implicit", sp)
    tips = TipState(sp)
    assert initiate(tips, solver, sp) == [0]
    tip = int(tips.tips[0])
    x, y = sp.packing.contact_points[tip]
    assert 0.004 <= x <= 0.008 and 0.008 <= y <= 0.012
    np.testing.assert_allclose(np.abs(sp.packing.normals[tip]), [0, 1], atol=1e-12)
    np.testing.assert_allclose(np.abs(tips.directions[0]), [1, 0], atol=1e-12)
    box = (sp.packing.contact_points[:, 0] >= 0.004) & (sp.packing.contact_points[:, 0] <= 0.008)
    box &= (sp.packing.contact_points[:, 1] >= 0.008) & (sp.packing.contact_points[:, 1] <= 0.012)
    dn, _ = solver.contact_displacements(np.flatnonzero(box))
    assert solver.contact_displacements([tip])[0][0] == pytest.approx(dn.max(), rel=1e-12)


def test_break_order_interleaves_the_tips_as_they_broke():
    """compare compliance breaks the bonds in the run's order: a tip's bond counts as broken
    at the last row it held it, several tips interleaved, each with its own l_c (the jump of
    a0 + broken l_c)."""
    from demfat.pathcompliance import break_order

    h = {"tip_contact": np.array([[5, 9], [5, 9], [6, 9], [6, 4], [7, 3]]),
         "tip_a": np.array([[1.0, 2.0], [1.2, 2.1], [1.5, 2.2], [1.6, 2.6], [2.1, 3.0]]),
         "tip_a_c": np.array([[0.0, 0.0], [0.2, 0.1], [0.0, 0.2], [0.1, 0.1], [0.1, 0.1]])}
    order = break_order(h)
    assert [(b.row, b.tip, b.contact) for b in order] == [(1, 0, 5), (2, 1, 9), (3, 0, 6),
                                                         (3, 1, 4)]
    np.testing.assert_allclose([b.length for b in order], [0.5, 0.5, 0.5, 0.4])


def test_run_with_crack_tables_writes_paths_positions_and_events(tmp_path):
    """A run with [[crack]] tables writes each tip's contact point per row, a polyline per
    crack with its projected and true lengths, and the (here empty) events table, and reads
    back through open_result."""
    from demfat.case import parse_case
    from demfat.results import open_result
    from demfat.simulation import run_case

    crack = "[[crack]]\nstart = [0.010, 0.0085]\nend = [0.016, 0.0145]\ntips = 2\n"
    out = tmp_path / "incl.h5"
    summary = run_case(parse_case(SQUARE_CASE + "[fatigue]\nmax_steps = 40\n" + crack,
                                  "incl.toml"), out)
    assert summary.status == "complete" and summary.steps == 40
    r = open_result(out)
    sp = _square(crack)
    np.testing.assert_array_equal(_position(out),
                                  sp.packing.contact_points[r.history["tip_contact"]])
    (line,) = r.crack_lines.values()
    assert line.shape[1] == 2 and len(line) >= sp.damage0.sum()
    assert r.events is not None and len(r.events) == 0


def _position(path):
    import h5py

    with h5py.File(path) as f:
        return f["history/tip_position"][...]


def test_a_bond_bridging_the_broken_facets_is_the_next_tip(inclined):
    """A straight cut through a random packing with one crossed bond left intact: that bond
    (the bridge between its neighbours' facets) is the next tip before a stronger bond
    ahead, when its force is at least BRIDGE_SHARE of that bond's, and not below (a bridge
    that carries almost nothing would hold a tip that sheds no energy); with no bond skipped
    the cut has no bridge (guards the continuity of the crack)."""
    from demfat.cracks import crossings
    from demfat.tipsearch import BRIDGE_SHARE, TipSearch

    pk = inclined.packing
    x0, y0, x1, y1 = outline(pk)
    e = np.array([1.0, 0.0])
    bonds, s = crossings(pk, (x0, 0.5 * (y0 + y1) + 0.2 * D), e)
    cut = bonds[s < 0.6 * (x1 - x0)]
    search = TipSearch(inclined, rule="force")  # the bridge rule is the same under both
    near = search.near(int(cut[-1]))
    inside = [j for j in range(1, len(cut) - 1) if np.isin(cut[j - 1:j + 2], near).all()]
    assert len(inside) >= 4
    for j in inside:  # both neighbours of the skipped bond within the search radius
        path = np.delete(cut, j)
        gaps = search.gaps(search.near(int(path[-1])), path, e)
        assert search.bridges(search.near(int(path[-1])), gaps).tolist() == [cut[j]]
    assert not len(search.bridges(near, search.gaps(near, cut, e)))
    skipped, path = int(cut[-3]), np.delete(cut, -3)
    old = int(path[-1])
    damage = np.zeros(pk.n_contacts)
    damage[path] = 1.0
    kn = inclined.kn
    for share, expected in ((2 * BRIDGE_SHARE, True), (0.5 * BRIDGE_SHARE, False)):
        force = np.zeros(pk.n_contacts)  # N: the bridge's force a share of the others'
        force[search.near(old)] = 2.0
        force[skipped] = 2.0 * share
        tension = _Tension(force / kn)
        assert (search.next_tip(tension, damage, old, [], e, path) == skipped) == expected
        assert search.next_tip(tension, damage, old, [], e) != skipped


def test_a_crack_initiated_at_an_edge_grows_into_the_plate(tmp_path):
    """cases/hole_random.toml: the tip that initiates beside the left edge has no faces behind
    its first bond, so its first move searches on every side; it grows into the plate (18 mm
    in by a/b = 0.5, measured), where a search that left out the half-plane its facet's
    arbitrary sense points away from ran down the edge and ended "through" in 30 steps."""
    from demfat.case import load_case
    from demfat.simulation import run_case

    case = load_case(Path(__file__).resolve().parents[1] / "cases" / "hole_random.toml")
    out = tmp_path / "hole.h5"
    summary = run_case(case, out)
    assert summary.status == "complete" and "through" not in summary.stop_reason
    assert _position(out)[-1, 0, 0] > 0.012


def test_specimen_coming_apart_within_a_step_beside_another_crack_is_a_coalescence():
    """The stiffness turning singular within a step (no commit): a coalescence event for the
    most damaged tip whose bond lies within the search radius of another crack's broken
    bonds; with no such tip, final fracture."""
    from demfat.crackfront import CrackFronts
    from demfat.errors import SingularStiffness
    from demfat.fatigue import _apart_reason
    from demfat.tipsearch import TipSearch

    sp, bond_at = _two_edge_cracks(0.012, 0.010)
    exc = SingularStiffness("update determinant -2e-24")

    def loop(contacts, damage):
        tips = type("Tips", (), dict(tips=np.array(contacts), D=np.array(damage),
                                     n_cycles=150.0))()
        return type("Loop", (), dict(t=tips, fronts=CrackFronts(sp, TipSearch(sp))))()

    near, far = bond_at(0.0105, 0.0105), bond_at(0.0045, 0.0035)
    both = loop([far, near], [0.9, 0.6])  # the more damaged tip is far from crack 1
    reason = _apart_reason(both, exc)
    assert reason.startswith("coalescence: tip 1 (crack 1) met crack 0 at N = 150"), reason
    assert "coming apart" in reason and both.fronts.events[0].tip == 1
    assert _apart_reason(loop([far, bond_at(0.0155, 0.0145)], [0.9, 0.6]), exc) == \
        f"final fracture: the specimen came apart ({exc})"
