"""Contact model, Eq. 1-7, and the stiffness assembled from it."""

import numpy as np
import pytest

from demfat.contact import (contact_displacements, damping_coefficient, resultant,
                            resultant_stiffness, stiffness_triplets, tip_state)
from demfat.packing import square_packing


def test_resultant_obeys_eq6_for_any_direction():
    """Eq. 3-5 with Eq. 7 give F = k0 (1 - D) delta (Eq. 6), also for k_s != k_n."""
    rng = np.random.default_rng(1)
    dn, ds = rng.normal(size=50) * 1e-6, rng.normal(size=50) * 1e-6
    kn, ks = np.full(50, 1e10), np.full(50, 3e9)
    damage = rng.uniform(0, 0.9, 50)
    force, delta, k0 = tip_state(dn, ds, kn, ks, damage)
    np.testing.assert_allclose(force, k0 * (1 - damage) * delta, rtol=1e-12)
    fn, fs = (1 - damage) * kn * dn, (1 - damage) * ks * ds
    np.testing.assert_allclose(force, np.hypot(fn, fs), rtol=1e-12)


def test_resultant_stiffness_limits():
    """Eq. 7: k0 = k_n0 for a normal resultant (theta = 90 deg), k_s0 for a tangential one."""
    k = resultant_stiffness(np.array([2e9, 2e9]), np.array([5e8, 5e8]), np.array([np.pi / 2, 0]))
    np.testing.assert_allclose(k, [2e9, 5e8], rtol=1e-12)
    force, theta, delta = resultant(np.array([3.0]), np.array([0.0]), np.array([1e-9]),
                                    np.array([0.0]))
    assert theta[0] == pytest.approx(np.pi / 2) and delta[0] == pytest.approx(1e-9)


def test_damping_coefficient_of_the_paper():
    """Sec. 2.1: c = 0.141 sqrt(k_n m)."""
    assert damping_coefficient(1e10, 0.01) == pytest.approx(0.141 * np.sqrt(1e8), rel=1e-14)


def _stiffness(packing, damage, kn=1e10, ks=4e9):
    m = packing.n_contacts
    rows, cols, vals = stiffness_triplets(packing.contacts, packing.normals, packing.arms,
                                          packing.radii, np.full(m, kn), np.full(m, ks), damage)
    n = 3 * packing.n_particles
    k = np.zeros((n, n))
    np.add.at(k, (rows, cols), vals)
    return k


def test_stiffness_energy_equals_contact_energy():
    """x^T K x / 2 (scaled dofs phi = r theta) equals sum (1 - D)(k_n dn^2 + k_s ds^2) / 2."""
    pk = square_packing(4, 3, 0.002)
    rng = np.random.default_rng(2)
    damage = rng.uniform(0, 1, pk.n_contacts)
    k = _stiffness(pk, damage)
    u = rng.normal(size=(pk.n_particles, 3)) * 1e-6
    x = u.copy()
    x[:, 2] *= pk.radii
    dn, ds = contact_displacements(u, pk.contacts, pk.normals, pk.arms,
                                   np.arange(pk.n_contacts))
    energy = 0.5 * np.sum((1 - damage) * (1e10 * dn**2 + 4e9 * ds**2))
    assert 0.5 * x.ravel() @ k @ x.ravel() == pytest.approx(energy, rel=1e-12)


def test_zero_energy_modes_of_the_square_lattice():
    """Two translations, the rigid rotation and the checkerboard rotation theta = +-1 cost no
    energy; no other mode does (so four no-reaction constraints make K regular)."""
    pk = square_packing(4, 4, 0.002)
    k = _stiffness(pk, np.zeros(pk.n_contacts))
    eig = np.linalg.eigvalsh(k)
    assert np.sum(np.abs(eig) < 1e-6 * eig.max()) == 4
    x, y = pk.positions.T
    col, row = np.round(x / 0.002 - 0.5), np.round(y / 0.002 - 0.5)
    checker = np.zeros((pk.n_particles, 3))
    checker[:, 2] = np.where((col + row) % 2 == 0, 1.0, -1.0) * pk.radii  # phi = r theta
    rigid = np.column_stack([-y, x, pk.radii])  # rotation by 1 rad: theta = 1
    for mode in (checker, rigid):
        v = mode.ravel()
        assert v @ k @ v < 1e-12 * eig.max() * (v @ v)
