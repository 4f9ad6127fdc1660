"""The next crack tip (Sec. 3.2, "Crack tips identification"): the intact contact of largest
tensile normal force within four diameters of the broken one, against a brute-force search of
a separate solve."""

import dataclasses

import numpy as np
import pytest

from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.solvers.implicit import ImplicitSolver

D = 4e-3


@pytest.fixture(scope="module")
def weakened(tmp_path_factory):
    """The d = 4 mm plate with the two contacts ahead of each tip at D = 0.9: the stress
    concentration, and the next tip, lie 3 d ahead, where only a 4 d search reaches."""
    from demfat.specimen import square_plate

    sp = square_plate(0.1, 0.16, 1.0, D, 0.012, 1e6, 1e10, 1e10)
    points = sp.packing.contact_points
    damage0 = sp.damage0.copy()
    for tip, direction in zip(sp.tips, sp.directions):
        for k in (1, 2):  # the contacts one and two diameters ahead on the crack line
            ahead = points[tip] + k * D * direction
            damage0[np.argmin(np.linalg.norm(points - ahead, axis=1))] = 0.9
    return dataclasses.replace(sp, damage0=damage0)


def _brute_force_next_tips(sp):
    """For each tip: every contact of a fresh solve with both tip contacts broken, the intact
    ones within 4 d of the tip's contact point, the one of largest k_n delta_n."""
    damage = sp.damage0.copy()
    damage[sp.tips] = 1.0
    solver = ImplicitSolver(sp.packing, sp.kn, sp.ks, sp.load, sp.constraints, sp.measure,
                            damage)
    dn, _ = solver.contact_displacements(np.arange(sp.packing.n_contacts))
    force = sp.kn * dn
    points = sp.packing.contact_points
    picks, distances = [], []
    for tip in sp.tips:
        distance = np.linalg.norm(points - points[tip], axis=1)
        cand = np.flatnonzero((damage == 0.0) & (distance <= 4 * D * (1 + 1e-9)))
        best = cand[np.argmax(force[cand])]
        # The pick must be unambiguous: the runner-up carries at least 10 % less force.
        runner_up = np.sort(force[cand])[-2]
        assert runner_up < 0.9 * force[best]
        picks.append(int(best))
        distances.append(distance[best] / D)
    return picks, distances


@pytest.mark.parametrize("rule", ["force", "energy"])
def test_next_tip_is_the_largest_tension_within_four_diameters(weakened, rule):
    """The loop moves each tip to the brute-force pick, 3 d ahead of the broken contact:
    guards the search radius (a 2 d search misses it) and the largest-force rule (the
    nearest intact contact is another one); the energy rule takes the same contact."""
    sp = weakened
    picks, distances = _brute_force_next_tips(sp)
    assert np.allclose(distances, 3.0), distances  # on the crack line, past the weak contacts
    rows = []
    a_stop = (0.012 + D + 1e-4) / 0.05  # stop on the first step of the next contact
    settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, dD_max=0.2, a_rel_max=a_stop,
                               tip_rule=rule)
    out = run_fatigue(sp, ImplicitSolver.for_specimen(sp), settings, sp.delta_bar_intact,
                      on_records=rows.append)
    assert out.crack_paths == [[int(t)] for t in sp.tips]
    new_tips = np.concatenate([r["tip_contact"] for r in rows])[-1]
    assert list(new_tips) == picks


@pytest.mark.parametrize("kind, radius", [("square", 4.0), ("random", 4.0), ("random", 1.0)])
def test_near_is_every_contact_within_the_radius_in_x_order(kind, radius):
    """The grid's search around each contact returns what a scan of all contacts does: those
    within the radius (and within it in x), ordered by x as a stable sort puts them."""
    from demfat.packing import square_packing
    from demfat.random_packing import random_packing
    from demfat.specimen import outline, plate
    from demfat.tipsearch import TipSearch

    packing = (square_packing(12, 16, D) if kind == "square"
               else random_packing(0.012, 0.016, 1e-3, 1.5, 3, 0.15)[0])
    x0, y0, x1, y1 = outline(packing)
    spec = plate(packing, x1 - x0, y1 - y0, 1.0, 0.003, 1e6, 1e10, 1e10)
    search = TipSearch(spec, radius=radius)
    points = packing.contact_points
    by_x = np.argsort(points[:, 0], kind="stable")
    r = search.radius
    for c in range(packing.n_contacts):
        x = points[by_x, 0]
        inside = ((x >= points[c, 0] - r) & (x <= points[c, 0] + r)
                  & (np.linalg.norm(points[by_x] - points[c], axis=1) <= r))
        assert np.array_equal(search.near(c), by_x[inside])
