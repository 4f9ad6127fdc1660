"""Energy identity and constant p inside one contact (docs/model.md) on the cracked plate."""

import numpy as np
import pytest

from conftest import rel
from demfat.contact import tip_state
from demfat.damage import force_release, released_energy
from demfat.solvers.implicit import ImplicitSolver


def _tip_states(solver, sp, tip, damages):
    out = []
    for dmg in damages:
        solver.set_damage([tip], dmg)
        dn, ds = solver.contact_displacements(np.array([tip]))
        force, delta, k0 = tip_state(dn, ds, sp.kn[[tip]], sp.ks[[tip]], np.array([dmg]))
        out.append((float(delta[0]), float(force[0]), float(k0[0]), solver.delta_bar()))
    return out


@pytest.mark.parametrize("d", [4e-3, 2e-3])
def test_energy_identity(plate_factory, d):
    """One contact going from k1 to k2 under load control: the Sec. 3.2 triangle U_c equals
    (k1 - k2) delta_{i-1} delta_i / 2 and the structure's released energy F d(delta_bar) / 2."""
    sp = plate_factory(d)
    solver = ImplicitSolver.for_specimen(sp)
    tip = int(sp.tips[0])  # only the left tip changes
    (d1, f1, k0, u1), (d2, f2, _, u2) = _tip_states(solver, sp, tip, [0.30, 0.37])
    u_c = released_energy(d1, f1, d2, f2)
    k1, k2 = k0 * (1 - 0.30), k0 * (1 - 0.37)
    assert rel(u_c, 0.5 * (k1 - k2) * d1 * d2) < 1e-9
    assert rel(u_c, 0.5 * sp.total_load * (u2 - u1)) < 1e-9


def test_p_constant_inside_one_contact(plate_factory):
    """With only the tip contact changing, the rest of the lattice acts on it as one linear
    spring: p is the same from every pair of states and F(delta) is a straight line."""
    sp = plate_factory(2e-3)
    solver = ImplicitSolver.for_specimen(sp)
    states = _tip_states(solver, sp, int(sp.tips[0]), [0.0, 1e-4, 0.1, 0.35, 0.6, 0.9, 0.99])
    ps = [force_release(a[2], a[0], a[1], b[0], b[1]) for a, b in zip(states, states[1:])]
    assert max(ps) - min(ps) < 1e-9 * np.mean(ps)
    assert 1.0 < np.mean(ps) < 10.0
    delta, force = np.array([s[0] for s in states]), np.array([s[1] for s in states])
    slope = np.diff(force) / np.diff(delta)
    np.testing.assert_allclose(slope, -states[0][2] / np.mean(ps), rtol=1e-9)
