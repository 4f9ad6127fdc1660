"""Free bodies the broken bonds leave (demfat.mechanisms): found, fixed without load.

The independent check is the equilibrium of the assembled, unpinned stiffness: the
reactions K u - f at every fixed dof (the specimen's constraints and the pins) vanish when the
pins only remove unloaded zero-energy modes. Measured: 5.7e-12 (square) and 7.2e-14 (random)
of the largest disc load; the tolerances are three times that.
"""

import dataclasses

import numpy as np
import pytest

from demfat.bond_graph import LIMIT, bond_graph, detached_near
from demfat.calibration import parallel_bond
from demfat.errors import SingularStiffness
from demfat.mechanisms import detached
from demfat.random_packing import random_packing
from demfat.solvers.implicit import ImplicitSolver
from demfat.specimen import outline, tension

D = 1e-3


@pytest.fixture(scope="module")
def random_plate():
    """A 16 x 16 mm random plate in tension with a 4 mm edge crack, and its central disc."""
    pk, _ = random_packing(0.016, 0.016, D, 1.5, 3)
    kn, ks = parallel_bond(pk, 1e10, 0.5, 1.0)
    x0, y0, x1, y1 = outline(pk)
    yc = (y0 + y1) / 2
    sp = tension(pk, x1 - x0, y1 - y0, 1.0, [((x0, yc), (x0 + 0.004, yc))], 1e6, kn, ks)
    disc = int(np.argmin(((pk.positions - [(x0 + x1) / 2, yc]) ** 2).sum(1)))
    return sp, disc


def bonds_of(packing, discs):
    return np.flatnonzero(np.isin(packing.contacts, discs).any(axis=1))


def broken_solver(sp, bonds):
    """The implicit solver of ``sp`` with ``bonds`` broken and committed."""
    solver = ImplicitSolver.for_specimen(sp)
    solver.set_damage(bonds, 1.0)
    solver.commit()
    return solver


def reaction_ratio(solver, sp):
    return np.abs(solver.reactions()).max() / np.abs(sp.load).max()


def test_a_disc_cut_loose_is_fixed_as_explicit_constraints_would(plate_factory):
    """All four bonds of a square-lattice disc broken: its three dofs are pinned, and the
    equilibrium is that of a solver given those dofs as constraints."""
    sp = plate_factory(4e-3)
    particle = 5 * 25 + 7
    loose = bonds_of(sp.packing, [particle])
    solver = broken_solver(sp, loose)
    assert solver.pinned.tolist() == [[particle, 0], [particle, 1], [particle, 2]]
    damage = sp.damage0.copy()
    damage[loose] = 1.0
    fixed = np.vstack([sp.constraints, [[particle, k] for k in range(3)]])
    ref = ImplicitSolver(sp.packing, sp.kn, sp.ks, sp.load, fixed, sp.measure, damage)
    assert abs(solver.delta_bar() / ref.delta_bar() - 1) < 1e-13
    assert reaction_ratio(solver, sp) < 2e-11


def test_a_disc_on_one_bond_has_one_dof_pinned_and_no_reaction(random_plate):
    sp, disc = random_plate
    solver = ImplicitSolver.for_specimen(sp)
    before = {tuple(p) for p in solver.pinned.tolist()}
    solver.set_damage(bonds_of(sp.packing, [disc])[1:], 1.0)
    solver.commit()
    added = {tuple(p) for p in solver.pinned.tolist()} - before
    assert len(added) == 1 and next(iter(added))[0] == disc
    assert reaction_ratio(solver, sp) < 2e-13


def test_a_pair_hinged_on_one_bond_loses_its_two_modes_and_regains_them(random_plate):
    """Two bonded discs held by one bond to the rest: two zero-energy modes (6 dofs, 4
    constraints), two pins, no reaction; when one of the broken bonds is restored to D = 0.5
    the pins are found anew and the state is that of a solver built at that damage."""
    sp, disc = random_plate
    pk = sp.packing
    other = int(next(q for q in pk.contacts[bonds_of(pk, [disc])].ravel() if q != disc))
    inner = np.flatnonzero(np.isin(pk.contacts, [disc, other]).all(axis=1))
    outer = np.setdiff1d(bonds_of(pk, [disc, other]), inner)
    solver = ImplicitSolver.for_specimen(sp)
    before = {tuple(p) for p in solver.pinned.tolist()}
    solver.set_damage(outer[1:], 1.0)
    solver.commit()
    added = {tuple(p) for p in solver.pinned.tolist()} - before
    assert len(added) == 2 and {p[0] for p in added} <= {disc, other}
    assert reaction_ratio(solver, sp) < 2e-13
    solver.set_damage(outer[1:2], 0.5)
    solver.commit()
    damage = sp.damage0.copy()
    damage[outer[2:]], damage[outer[1]] = 1.0, 0.5
    fresh = ImplicitSolver(pk, sp.kn, sp.ks, sp.load, sp.constraints, sp.measure, damage)
    assert np.array_equal(solver.pinned, fresh.pinned) and len(solver.pinned) < len(before) + 2
    assert abs(solver.delta_bar() / fresh.delta_bar() - 1) < 1e-13


def test_a_tip_toggling_a_free_body_costs_no_factorisation(random_plate, monkeypatch):
    """A tip bond set to 1 (its disc left on one bond: pinned), back to 0.5 and to 1 again
    within a step, as the consistent scheme's trials do: the pin is a spring switched on and
    off in the low-rank update, no new factorisation, and each state that of a solver built
    at that damage, the pin fixed in its factorisation (measured 6.1e-15 in delta_bar)."""
    from demfat.solvers import refold

    sp, disc = random_plate
    pk = sp.packing
    bonds = bonds_of(pk, [disc])
    solver = broken_solver(sp, bonds[2:])
    built = []
    real = refold.Reference
    monkeypatch.setattr(refold, "Reference", lambda *a: built.append(1) or real(*a))
    for value in (1.0, 0.5, 1.0, 0.5, 1.0):
        solver.set_damage(bonds[1:2], value)
        damage = solver.damage()
        fresh = ImplicitSolver(pk, sp.kn, sp.ks, sp.load, sp.constraints, sp.measure, damage)
        assert np.array_equal(solver.pinned, fresh.pinned)
        assert abs(solver.delta_bar() / fresh.delta_bar() - 1) < 1.8e-14
        assert len(solver._bodies.springs()) == (value == 1.0)
    assert len(built) == 5  # one for each fresh solver, none for the solver


def test_a_loaded_disc_cut_loose_is_a_singular_stiffness(plate_factory):
    """A disc of the loaded top row with all its bonds broken: the specimen has come apart."""
    sp = plate_factory(4e-3)
    top = int(np.flatnonzero(sp.load[:, 1] > 0)[3])
    solver = ImplicitSolver.for_specimen(sp)
    with pytest.raises(SingularStiffness, match="carrying load"):
        solver.set_damage(bonds_of(sp.packing, [top]), 1.0)


@pytest.fixture(scope="module")
def plate_cut_in_two():
    """A 50 x 100 disc square plate in tension (constraints at the bottom corners), every bond
    of its crack plane broken: the 2,500 discs above the plane, loaded, are cut off."""
    from demfat.specimen import square_plate

    sp = square_plate(0.1, 0.2, 1.0, 2e-3, 0.012, 1e6, 1e10, 1e10)
    points = sp.packing.contact_points
    y = np.median(points[sp.damage0 >= 1.0, 1])
    plane = np.flatnonzero(np.abs(points[:, 1] - y) < 1e-9)
    return sp, plane, np.flatnonzero(sp.packing.positions[:, 1] > y)


def test_the_search_from_broken_bonds_finds_a_part_up_to_its_limit(plate_cut_in_two):
    """The part cut off is the set of discs above the plane (geometry) when the limit exceeds
    its size, and is taken as attached when it does not."""
    sp, plane, above = plate_cut_in_two
    damage = sp.damage0.copy()
    damage[plane] = 1.0
    graph = bond_graph(sp.packing.contacts, sp.packing.n_particles)
    constrained = set(sp.constraints[:, 0].tolist())
    assert len(above) > LIMIT
    found = detached_near(graph, damage, constrained, plane, limit=len(above) + 1)
    assert np.array_equal(found, above)
    assert not len(detached_near(graph, damage, constrained, plane))


def test_a_specimen_come_apart_beyond_the_limit_ends_in_one_line_error(plate_cut_in_two):
    """The crack plane's ligament broken at once: the loaded half, larger than the search's
    limit, is not pinned, and the equilibrium is refused as a singular stiffness."""
    sp, plane, _ = plate_cut_in_two
    solver = ImplicitSolver.for_specimen(sp)
    with pytest.raises(SingularStiffness, match="singular: part of the specimen is free") as exc:
        solver.set_damage(plane[sp.damage0[plane] < 1.0], 1.0)
        assert not len(solver.pinned)
        solver.commit()
    assert "\n" not in str(exc.value)


def test_the_search_from_broken_bonds_agrees_with_the_components_of_the_whole_graph(
        random_plate):
    """Bonds of the random plate broken in random groups of 1-3: after each group, the discs
    the local search cuts off are those of the components of the whole intact graph
    (scipy.sparse.csgraph) that hold no constrained particle, the parts found before counted
    as constrained (pinned)."""
    sp, _ = random_plate
    pk = sp.packing
    graph = bond_graph(pk.contacts, pk.n_particles)
    rng = np.random.default_rng(7)
    order = rng.permutation(np.flatnonzero(sp.damage0 < 1.0))[:pk.n_contacts // 2]
    damage = sp.damage0.copy()
    constrained = set(sp.constraints[:, 0].tolist())
    constrained |= set(detached(pk, damage, np.array(sorted(constrained))).tolist())
    found = 0
    for group in np.split(order, np.cumsum(rng.integers(1, 4, len(order)))):
        damage[group] = 1.0
        local = detached_near(graph, damage, constrained, group)
        assert np.array_equal(local, detached(pk, damage, np.array(sorted(constrained))))
        constrained |= set(local.tolist())
        found += len(local)
    assert found > 20


@pytest.mark.parametrize("state", ["pending", "refactorised", "spring"])
def test_a_checkpoint_after_a_free_body_restores_bit_for_bit(random_plate, state):
    """A disc left on one bond and committed: its pin a spring, a factorisation with it fixed
    under way ("pending"); ``refold.LAG`` commits later that factorisation in use
    ("refactorised"); then a second disc left on one bond, a spring not committed
    ("spring"). A fresh solver restored from a checkpoint in each state has the same
    factorisation damage, pins, springs, G0 and equilibrium, bit for bit, and goes on the
    same, through its own switch to the pending factorisation too."""
    from demfat.solvers import refold

    sp, disc = random_plate
    pk = sp.packing
    bonds = bonds_of(pk, [disc])
    solver = broken_solver(sp, bonds[1:])
    assert solver._pending is not None and not solver._refolded
    second = int(np.argmin(((pk.positions - pk.positions[disc] - [0.004, 0.0]) ** 2).sum(1)))
    others = bonds_of(pk, [second])
    solver.set_damage(others[2:], 1.0)
    solver.commit()
    if state != "pending":
        for _ in range(refold.LAG):
            solver.commit()
        assert solver._pending is None and solver._refolded
    if state == "spring":
        solver.set_damage(others[1:2], 1.0)
        assert len(solver._bodies.springs()) == 1
    restored = ImplicitSolver.for_specimen(sp)
    restored.restore(solver.checkpoint())

    def assert_same():
        assert np.array_equal(solver._ref.d0, restored._ref.d0)
        assert np.array_equal(solver.pinned, restored.pinned)
        for name in ("g0", "rb", "damage"):
            assert np.array_equal(getattr(solver._base, name), getattr(restored._base, name))

    assert_same()
    if state == "pending":
        for s in (solver, restored):
            for _ in range(refold.LAG):
                s.commit()
            assert s._pending is None and s._refolded
        assert_same()
    query = np.concatenate([bonds[:1], others[:1]])
    for s in (solver, restored):
        s.set_damage(others[:1], 0.5)
    assert restored.delta_bar() == solver.delta_bar()
    for x, y in zip(solver.contact_displacements(query), restored.contact_displacements(query)):
        assert np.array_equal(x, y)


def test_the_factorisation_for_a_free_body_is_taken_at_a_count_of_commits(random_plate,
                                                                           monkeypatch):
    """The factorisation started for a disc left on one bond replaces K0 at the
    ``refold.LAG``-th commit after, not when its thread ends: with the thread held back
    0.3 s the solver's factorisation, base and equilibrium are bit for bit those of a
    solver whose thread was not; before that commit K0 is the initial one."""
    import time

    from demfat.solvers import refold

    sp, disc = random_plate
    bonds = bonds_of(sp.packing, [disc])
    quick = broken_solver(sp, bonds[1:])
    real = refold.Reference
    monkeypatch.setattr(refold, "Reference",
                        lambda *a: time.sleep(0.3) or real(*a))
    slow = broken_solver(sp, bonds[1:])
    initial = ImplicitSolver.for_specimen(sp)._ref.d0
    for k in range(refold.LAG):
        for s in (quick, slow):
            assert np.array_equal(s._ref.d0[:len(initial)], initial) and s._pending is not None
            s.commit()
    for s in (quick, slow):
        assert s._pending is None and s._ref.d0[bonds[1:]].min() == 1.0
    for name in ("g0", "rb", "damage"):
        assert np.array_equal(getattr(quick._base, name), getattr(slow._base, name))
    assert quick.delta_bar() == slow.delta_bar()


def test_a_factorisation_whose_pin_no_longer_holds_is_dropped(random_plate):
    """A disc left on one bond, committed (a factorisation with its pin under way), then one
    of its bonds restored: the pin goes, and at the due commit the factorisation is dropped,
    K0 unchanged; delta_bar within 1.5e-14 of a solver built at that damage (measured
    4.7e-15)."""
    from demfat.solvers import refold

    sp, disc = random_plate
    bonds = bonds_of(sp.packing, [disc])
    solver = broken_solver(sp, bonds[1:])
    assert len(solver._bodies.springs()) == 1
    solver.set_damage(bonds[1:2], 0.0)
    assert not len(solver._bodies.springs())
    for _ in range(refold.LAG):
        solver.commit()
    assert solver._pending is None and not solver._refolded
    fresh = ImplicitSolver.for_specimen(
        dataclasses.replace(sp, damage0=solver.damage()))
    assert solver.delta_bar() == pytest.approx(fresh.delta_bar(), rel=1.5e-14, abs=0)


def test_the_pins_depend_on_the_broken_bonds_only_and_a_repeated_search_is_remembered(
        random_plate, monkeypatch):
    """A disc left on one bond: the same pin whatever the damage (< 1) of the intact bonds;
    a tip's trials that leave it so again and again search once around the bond and once in
    the whole packing (when the bond heals)."""
    from demfat import mechanisms
    from demfat.bond_graph import bond_graph

    sp, disc = random_plate
    pk = sp.packing
    bonds = bonds_of(pk, [disc])
    graph = bond_graph(pk.contacts, pk.n_particles)
    held = np.unique(3 * sp.constraints[:, 0] + sp.constraints[:, 1])
    damage = sp.damage0.copy()
    damage[bonds[1:]] = 1.0
    found = []
    intact = damage < 1.0
    for values in (0.0, 0.9 * np.random.default_rng(3).random(intact.sum()), 0.0):
        d = damage.copy()
        d[intact] = values
        if len(found) == 2:
            d[bonds[0]] = 1.0 - 1e-12  # the disc's last bond nearly broken, yet intact
        found.append(mechanisms.hinged_modes(pk, graph, sp.kn, sp.ks, d, held, [disc],
                                             sp.load.ravel()))
    assert len(found[0]) == 1
    assert all(np.array_equal(found[0], f) for f in found[1:])
    calls = []
    real = mechanisms.free_body_dofs
    monkeypatch.setattr(mechanisms, "free_body_dofs", lambda *a: calls.append(1) or real(*a))
    solver = broken_solver(sp, bonds[2:])
    calls.clear()
    for value in (1.0, 0.5, 1.0, 0.5, 1.0):
        solver.set_damage(bonds[1:2], value)
    assert len(calls) == 2 and len(solver._bodies.springs()) == 1


def test_a_neighbourhood_the_graph_test_holds_rigidly_has_no_null_space(random_plate):
    """The graph test (``mechanisms._held_rigidly``: a disc with two bonds to held discs is
    held) against the eigenvalues of the neighbourhood's stiffness, on 300 random sets of
    broken bonds within two bonds of the central disc (each broken with probability 0.1 to
    0.7: discs and pairs left on one bond, arcs cut loose): every neighbourhood it holds
    rigidly (101 of them) has its smallest eigenvalue far above NULL_TOL of its largest, and
    the eigensolver finds zero-energy modes in most of the others (164 of 199); without shear
    springs it holds nothing."""
    from demfat import mechanisms
    from demfat.bond_graph import neighbourhood

    sp, disc = random_plate
    pk = sp.packing
    graph = bond_graph(pk.contacts, pk.n_particles)
    near = neighbourhood(graph, sp.damage0, [disc], 2)
    bonds = np.setdiff1d(bonds_of(pk, near), np.flatnonzero(sp.damage0 >= 1.0))
    rng = np.random.default_rng(7)
    rigid_ratios, mechanisms_found = [], 0
    for trial in range(300):
        damage = sp.damage0.copy()
        damage[bonds[rng.random(len(bonds)) < 0.1 + 0.6 * (trial % 4) / 3]] = 1.0
        region = neighbourhood(graph, damage, [disc], mechanisms.HOPS)
        _, k = mechanisms.region_stiffness(pk, graph, sp.kn, sp.ks, damage, [], region)
        values = np.linalg.eigvalsh(k)
        ratio = values.min() / max(values.max(), 1e-300)  # a disc alone: k = 0
        if mechanisms._held_rigidly(graph, sp.kn, sp.ks, damage, region):
            rigid_ratios.append(ratio)
        else:
            mechanisms_found += ratio < mechanisms.NULL_TOL
    assert len(rigid_ratios) > 60 and mechanisms_found > 60
    assert min(rigid_ratios) > 2.5e-3  # a third of the smallest measured, 7.6e-3
    # Without shear springs a bond pins nothing (every disc turns freely): never held.
    region = neighbourhood(graph, sp.damage0, [disc], mechanisms.HOPS)
    assert not mechanisms._held_rigidly(graph, sp.kn, 0.0 * sp.ks, sp.damage0, region)
