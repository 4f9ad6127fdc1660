"""The intact lattice against closed forms: plate displacement and patch tests
(docs/validation.md)."""

import numpy as np
import pytest

from conftest import E, PLATE, crack_line, rel
from demfat.packing import square_packing
from demfat.simulation import intact_delta_bar
from demfat.solvers.implicit import ImplicitSolver


@pytest.mark.parametrize("d", [4e-3, 2e-3])
def test_intact_plate_displacement(plate_factory, d):
    """Top-to-bottom displacement of the intact plate is (n_rows - 1) d sigma / E, to 1e-9."""
    sp = plate_factory(d)
    solver = ImplicitSolver(sp.packing, sp.kn, sp.ks, sp.load, sp.constraints, sp.measure,
                            np.zeros(sp.packing.n_contacts))
    n_rows = round(PLATE["height"] / d)
    expected = (n_rows - 1) * d * PLATE["sigma"] / E
    assert rel(solver.delta_bar(), expected) < 1e-9
    # The specimen's closed form, which the runs use, against the solve (not against the
    # same formula written again).
    assert rel(sp.delta_bar_intact, solver.delta_bar()) < 1e-9
    # The four constraints only remove rigid-body modes: no reaction.
    assert np.abs(solver.reactions()).max() < 1e-9 * PLATE["sigma"] * d


@pytest.mark.parametrize("d", [4e-3, 2e-3])
def test_low_rank_restore_matches_intact_solve(plate_factory, d):
    """Restoring the initial crack by a Woodbury update gives the intact displacement."""
    sp = plate_factory(d)
    solver = ImplicitSolver.for_specimen(sp)
    cracked = solver.delta_bar()
    assert rel(intact_delta_bar(solver, sp), sp.delta_bar_intact) < 1e-9
    assert rel(solver.delta_bar(), cracked) < 1e-12  # and the crack is back


def _block(n_cols, n_rows, d, w=1.0, k=1e10):
    pk = square_packing(n_cols, n_rows, d)
    m = pk.n_contacts
    index = np.arange(pk.n_particles).reshape(n_rows, n_cols)
    return pk, np.full(m, k), np.full(m, k), index


def _solve(pk, kn, ks, load, index):
    n_cols = index.shape[1]
    constraints = np.array([[index[0, 0], 0], [index[0, 0], 1], [index[0, 0], 2],
                            [index[0, n_cols - 1], 1]])
    solver = ImplicitSolver(pk, kn, ks, load, constraints, np.zeros_like(load),
                            np.zeros(pk.n_contacts))
    assert np.abs(solver.reactions()).max() < 1e-9 * np.abs(load).max()
    return solver.displacement()


def test_patch_uniaxial_stress_has_no_lateral_strain():
    """k_s = k_n: uniaxial stress sigma_yy gives E = k_n / w and nu = 0, to 1e-9."""
    d, w, k, sigma = 1e-3, 1.0, 1e10, 2e6
    pk, kn, ks, index = _block(10, 14, d, w, k)
    load = np.zeros((pk.n_particles, 3))
    load[index[-1], 1] = sigma * d * w
    load[index[0], 1] = -sigma * d * w
    u = _solve(pk, kn, ks, load, index)
    eps_yy = (u[index[-1], 1].mean() - u[index[0], 1].mean()) / (13 * d)
    eps_xx = (u[index[:, -1], 0].mean() - u[index[:, 0], 0].mean()) / (9 * d)
    assert rel(sigma / eps_yy, k / w) < 1e-9
    assert abs(eps_xx / eps_yy) < 1e-9


def test_patch_pure_shear_modulus_is_half_e():
    """Pure shear tau on all four edges (tractions acting on the particles' outer surface,
    i.e. force plus moment r x F at the centre) gives G = tau / gamma = E / 2, to 1e-9."""
    d, w, k, tau = 1e-3, 1.0, 1e10, 1e6
    r = d / 2
    pk, kn, ks, index = _block(12, 8, d, w, k)
    f = tau * d * w
    load = np.zeros((pk.n_particles, 3))
    for side, force, arm in (
        (index[-1], (f, 0.0), (0.0, r)), (index[0], (-f, 0.0), (0.0, -r)),
        (index[:, -1], (0.0, f), (r, 0.0)), (index[:, 0], (0.0, -f), (-r, 0.0)),
    ):
        load[side, 0] += force[0]
        load[side, 1] += force[1]
        load[side, 2] += arm[0] * force[1] - arm[1] * force[0]
    u = _solve(pk, kn, ks, load, index)
    gamma = ((u[index[-1], 0].mean() - u[index[0], 0].mean()) / (7 * d)
             + (u[index[:, -1], 1].mean() - u[index[:, 0], 1].mean()) / (11 * d))
    assert rel(tau / gamma, (k / w) / 2) < 1e-9


def test_full_field_and_low_rank_paths_agree_with_rotation(plate_factory):
    """Regression: displacement() returned theta scaled by r^2 instead of 1. On an asymmetric
    crack (a rigid rotation in the solution, shear in the contacts) the three routes to contact
    displacements must agree: full field, low-rank update, fresh factorisation."""
    import dataclasses

    sp = plate_factory(4e-3)
    right = crack_line(sp, 1)
    damage0 = sp.damage0.copy()
    damage0[right[2]] = 0.0  # right crack one contact shorter than the left one
    sp = dataclasses.replace(sp, damage0=damage0, tips=np.array([sp.tips[0], right[2]]))
    probe = np.concatenate([sp.tips, np.arange(0, sp.packing.n_contacts, 97)])
    solver = ImplicitSolver.for_specimen(sp)
    solver.set_damage(sp.tips, 0.3)
    dn_low, ds_low = solver.contact_displacements(sp.tips)
    dn_full, ds_full = solver.contact_displacements(probe)
    damage = damage0.copy()
    damage[sp.tips] = 0.3
    fresh = ImplicitSolver(sp.packing, sp.kn, sp.ks, sp.load, sp.constraints, sp.measure,
                           damage)
    dn_ref, ds_ref = fresh.contact_displacements(probe)
    scale = np.abs(dn_ref).max()
    assert np.abs(ds_ref).max() > 1e-3 * scale  # the test has shear to get right
    np.testing.assert_allclose(dn_full, dn_ref, atol=1e-9 * scale)
    np.testing.assert_allclose(ds_full, ds_ref, atol=1e-9 * scale)
    np.testing.assert_allclose(np.r_[dn_low, ds_low], np.r_[dn_ref[:2], ds_ref[:2]],
                               atol=1e-9 * scale)


def test_active_tips_in_another_order_take_the_low_rank_route(plate_factory):
    """The tips' displacements come from the active update (no solve) whatever order the
    active contacts changed in: damaged in the order (tip 1, tip 0) and queried as (tip 0,
    tip 1), they equal the restricted back-substitution's at the same damage, and no
    back-substitution is done for the query."""
    sp = plate_factory(4e-3)
    solver = ImplicitSolver.for_specimen(sp)
    tips = np.asarray(sp.tips, np.int64)
    solver.set_damage(tips[1:], 0.4)
    solver.set_damage(tips[:1], 0.2)
    solver._field.at = None  # the query must not reach the back-substitution
    dn, ds = solver.contact_displacements(tips)
    del solver._field.at
    probe = np.concatenate([tips, [tips[0] + 1]])  # not the active set: the restricted solve
    dn_ref, ds_ref = solver.contact_displacements(probe)
    scale = np.abs(dn_ref).max()
    np.testing.assert_allclose(np.r_[dn, ds], np.r_[dn_ref[:2], ds_ref[:2]], rtol=0,
                               atol=2.5e-15 * scale)  # measured 8.1e-16
