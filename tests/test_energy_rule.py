"""The next-tip rule by energy (demfat.tipsearch, "energy"): the energy a bond's break
releases against independent solves, and the rule's choice against the force rule."""

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from demfat.calibration import calibrate
from demfat.contact import stiffness_triplets
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.hexagonal import hex_packing
from demfat.packing import square_packing
from demfat.random_packing import random_packing
from demfat.simulation import intact_delta_bar
from demfat.solvers.explicit import ExplicitSolver
from demfat.solvers.implicit import ImplicitSolver
from demfat.specimen import outline, plate
from demfat.tipsearch import ENERGY_SHARE, TipSearch

D = 1e-3


@pytest.fixture(scope="module")
def random_plate():
    """A 14 x 14 mm random DENT plate (d = 1 mm, E = 10 GPa, nu = 0.2), edge cracks 3 mm."""
    pk, _ = random_packing(0.014, 0.014, D, 1.5, 2, 0.15)
    cal = calibrate(pk, "random", 1.0, 10e9, 0.2, None, None)
    x0, y0, x1, y1 = outline(pk)
    return plate(pk, x1 - x0, y1 - y0, 1.0, 0.003, 1e6, cal.kn, cal.ks)


def _direct_energy(spec, solver, damage, broken, pinned=()):
    """f^T (x' - x) / 2 of direct sparse solves of K(D) x = f and K(D') x' = f, D' = D with
    ``broken`` at 1 and the dofs ``pinned`` (full numbering) fixed as well, in the implicit
    solver's reduced dofs (J)."""
    p = spec.packing
    free, f = solver._ref.free, solver._load

    def solve(d, dofs):
        rows, cols, vals = stiffness_triplets(p.contacts, p.normals, p.arms, p.radii,
                                              spec.kn, spec.ks, d)
        n3 = 3 * p.n_particles
        k = sp.csc_matrix((vals, (rows, cols)), shape=(n3, n3))
        x = np.zeros(n3)
        x[dofs] = spla.spsolve(k[dofs][:, dofs], f[dofs])
        return x

    after = damage.copy()
    after[broken] = 1.0
    kept = np.setdiff1d(free, pinned)
    return 0.5 * float(f @ (solve(after, kept) - solve(damage, free)))


def _committed(spec, solver):
    """The solver with both tips at D = 0.4 and one more bond broken, all committed; the
    damage and a few intact bonds in tension near tip 0."""
    tips = spec.tips.tolist()
    solver.set_damage(np.array(tips), 0.4)
    solver.commit()
    search = TipSearch(spec)
    near = search.near(tips[0])
    damage = solver.damage()
    cand = near[damage[near] == 0.0]
    dn, _ = solver.contact_displacements(cand)
    cand = cand[np.argsort(-dn)][:6]
    solver.set_damage(cand[-1:], 1.0)
    solver.commit()
    return solver.damage(), cand[:-1]


def test_break_energy_is_the_direct_solves_energy(random_plate):
    """U_c from the factors (Sherman-Morrison-Woodbury on the committed base, tips partly
    damaged, a bond broken) equals 1/2 f . (x' - x) of two direct solves for each of five
    bonds (measured 1.9e-13 relative: round-off)."""
    solver = ImplicitSolver.for_specimen(random_plate)
    damage, cand = _committed(random_plate, solver)
    energy = solver.break_energy(cand)
    direct = [_direct_energy(random_plate, solver, damage, c) for c in cand]
    assert np.all(energy > 0)
    np.testing.assert_allclose(energy, direct, rtol=6e-13)


def test_a_break_that_leaves_a_disc_hanging_releases_what_pinning_it_does(random_plate):
    """Breaking one of the two bonds of a disc leaves it on one bond, free to turn about it
    (S^-1 - F singular). Without load on the disc the mode carries none: the energy is that
    of the direct solves with the disc's rotation fixed, as the solver pins it (measured
    8.2e-11 relative, the pinned direct solve's round-off). A disc of the loaded top layer
    would be torn off: inf."""
    solver = ImplicitSolver.for_specimen(random_plate)
    damage, _ = _committed(random_plate, solver)
    contacts = random_plate.packing.contacts
    intact, held = damage == 0.0, damage < 1.0
    count = np.bincount(contacts[held].ravel(), minlength=random_plate.packing.n_particles)
    loaded = (random_plate.load != 0).any(axis=1)
    for disc, expect_finite in ((np.flatnonzero((count == 2) & ~loaded)[0], True),
                                (np.flatnonzero((count == 2) & loaded)[0], False)):
        bond = int(np.flatnonzero(intact & (contacts == disc).any(axis=1))[0])
        energy = solver.break_energy([bond])[0]
        assert np.isfinite(energy) == expect_finite
        if expect_finite:
            direct = _direct_energy(random_plate, solver, damage, bond,
                                    pinned=[3 * disc + 2])
            assert energy > 0 and energy == pytest.approx(direct, rel=2.5e-10, abs=0)


@pytest.mark.explicit
def test_explicit_break_energy_agrees_with_the_implicit(random_plate):
    """The explicit solver's trial relaxations give the same energies (tolerance 1e-10;
    measured 1.5e-9 relative) and leave its state as it was."""
    imp = ImplicitSolver.for_specimen(random_plate)
    damage, cand = _committed(random_plate, imp)
    exp = ExplicitSolver.for_specimen(dataclasses.replace(random_plate, damage0=damage))
    before = exp.delta_bar()
    np.testing.assert_allclose(exp.break_energy(cand[:3]), imp.break_energy(cand[:3]),
                               rtol=5e-9)
    assert exp.delta_bar() == before and np.array_equal(exp.damage(), damage)


class _Candidates:
    """A solver stand-in: given tensile forces (k_n = 1) and break energies per contact."""

    def __init__(self, force, energy):
        self.force, self.energy = force, energy

    def contact_displacements(self, contacts):
        return self.force[contacts], np.zeros(len(contacts))

    def break_energy(self, contacts):
        return self.energy[contacts]


def test_energy_rule_takes_the_bond_that_releases_most(random_plate):
    """Among the bonds of at least ENERGY_SHARE of the largest force, the energy rule takes
    the one of largest U_c / l_c, the force rule the most stretched one; a bond below the
    share is not weighed however much it would release."""
    spec = dataclasses.replace(random_plate, kn=np.ones(random_plate.packing.n_contacts))
    old = int(spec.tips[0])
    search = {r: TipSearch(spec, rule=r) for r in ("energy", "force")}
    near = search["force"].near(old)
    a, b, c = (int(k) for k in near[near != old][:3])
    force, energy = np.zeros(spec.packing.n_contacts), np.zeros(spec.packing.n_contacts)
    force[[a, b, c]] = 1.0, 0.7, 0.9 * ENERGY_SHARE
    energy[[a, b, c]] = 1.0, 50.0, 1e4
    solver, damage = _Candidates(force, energy), np.zeros(spec.packing.n_contacts)
    assert search["force"].next_tip(solver, damage, old, []) == a
    assert search["energy"].next_tip(solver, damage, old, []) == b
    energy[a] = 1e3
    assert search["energy"].next_tip(solver, damage, old, []) == a


def test_energy_rule_weighs_the_energy_per_unit_crack_extension(random_plate):
    """Of two bonds, the one of larger U_c / l_c wins (l_c the facet projected on the crack
    direction) even where the other releases more energy in all."""
    from demfat.cracks import extension_length

    spec = dataclasses.replace(random_plate, kn=np.ones(random_plate.packing.n_contacts))
    search = TipSearch(spec)
    old, e = int(spec.tips[0]), np.array([1.0, 0.0])
    near = search.near(old)
    near = near[(near != old) & ((search.points[near] - search.points[old]) @ e > 0)]
    ell = extension_length(spec.packing, near, e)
    short, long_ = int(near[np.argmin(ell)]), int(near[np.argmax(ell)])
    ratio = ell.max() / ell.min()
    assert ratio > 1.5
    force, energy = np.zeros(spec.packing.n_contacts), np.zeros(spec.packing.n_contacts)
    force[[short, long_]] = 1.0, 0.9
    energy[short], energy[long_] = 1.0, 0.5 * (1.0 + ratio)  # more in all, less per length
    solver, damage = _Candidates(force, energy), np.zeros(spec.packing.n_contacts)
    assert search.next_tip(solver, damage, old, [], e) == short


def _dent_on(packing, a0):
    x0, y0, x1, y1 = outline(packing)
    return plate(packing, x1 - x0, y1 - y0, 1.0, a0, 1e6, 1e10, 0.4e10)


@pytest.mark.parametrize("kind", ["square", "hex"])
def test_lattice_cracks_take_the_same_bonds_under_both_rules(kind):
    """On the DENT plate of a square and of a hex lattice the energy rule breaks the bonds
    the force rule breaks, in the same order, and the histories are the same bit for bit."""
    d = 4e-3
    packing = square_packing(25, 30, d) if kind == "square" else hex_packing(25 * d, 30 * d, d)
    spec = _dent_on(packing, 3 * d)
    out = {}
    for rule in ("force", "energy"):
        settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, a_rel_max=0.7, tip_rule=rule)
        solver = ImplicitSolver.for_specimen(spec)
        rows = []
        out[rule] = run_fatigue(spec, solver, settings, intact_delta_bar(solver, spec),
                                on_records=rows.append), rows
    (force, hf), (energy, he) = out["force"], out["energy"]
    assert force.crack_paths == energy.crack_paths and len(force.crack_paths[0]) >= 5
    assert force.steps == energy.steps
    for k in hf[0]:
        assert np.array_equal(np.concatenate([r[k] for r in hf]),
                              np.concatenate([r[k] for r in he]), equal_nan=True), k


class _Counting(_Candidates):
    """``_Candidates`` that records each call of ``break_energy``."""

    def __init__(self, force, energy):
        super().__init__(force, energy)
        self.calls = []

    def break_energy(self, contacts):
        self.calls.append(np.asarray(contacts).tolist())
        return super().break_energy(contacts)


def test_tips_moving_together_weigh_their_candidates_in_one_call(random_plate):
    """``next_tips`` of two tips takes what ``next_tip`` takes for each in turn (the second
    not taking the first's new contact) and asks the solver for the energies of all their
    candidates once, each contact once."""
    spec = dataclasses.replace(random_plate, kn=np.ones(random_plate.packing.n_contacts))
    search = TipSearch(spec)
    first = int(spec.tips[0])
    tips = np.array([first, search.near(first)[3]], np.int64)  # two tips side by side
    rng = np.random.default_rng(4)
    m = spec.packing.n_contacts
    force, energy = rng.uniform(0.5, 1.0, m), rng.uniform(1.0, 2.0, m)  # all within the share
    damage = np.zeros(m)
    damage[tips] = 0.5
    # the first tip's best candidate is the second's too: the second must take another
    both = np.intersect1d(search.near(int(tips[0])), search.near(int(tips[1])))
    both = both[damage[both] == 0.0]
    assert len(both) > 3
    energy[both[0]] = 1e3
    solver = _Counting(force, energy)
    one = [search.next_tip(solver, damage, int(tips[0]), tips[1:])]
    moved = tips.copy()
    moved[0] = one[0]
    one.append(search.next_tip(solver, damage, int(tips[1]), moved[:1]))
    solver.calls.clear()
    got = search.next_tips(solver, damage, tips, [0, 1], [None, None], [(), ()])
    assert got == one and got[0] != got[1]
    weighed = [c for call in solver.calls for c in call]
    assert len(solver.calls) == 1 and len(weighed) == len(set(weighed))
