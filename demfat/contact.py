"""Bonded contact model, Eq. 1-7 of the paper (numba kernels on plain arrays).

Particle i has degrees of freedom (u_x, u_y, theta) in m, m, rad. A contact p -> q with unit
normal n, tangent t = (-n_y, n_x) and arms l_p, l_q (centre to contact point) has

    delta_n = (u_q - u_p) . n
    delta_s = (u_q - u_p) . t - (l_p theta_p + l_q theta_q)

and carries F_n = (1 - D) k_n0 delta_n, F_s = (1 - D) k_s0 delta_s (Eq. 1-2, static part); it
transmits no moment. The solvers use the scaled rotation phi_i = r_i theta_i (m) as the third
degree of freedom so that every stiffness entry has units N/m.
"""

import math

import numpy as np

from demfat._jit import JIT, njit

#: Viscous damping ratio of the paper's dashpots: c = 0.141 sqrt(k_n m) (Sec. 2.1).
DAMPING_RATIO = 0.141


@njit(**JIT)
def damping_coefficient(kn, mass):
    """Eq. 1 dashpot coefficient c_n = c_s = 0.141 sqrt(k_n m), N s/m (k_n in N/m, m in kg)."""
    return DAMPING_RATIO * math.sqrt(kn * mass)


def contact_b_vectors(contacts, normals, arms, radii, ids):
    """Rows of the contact kinematics (Eq. 1 delta_n, delta_s) in scaled dofs.

    Returns (dofs, bn, bs), each (len(ids), 6): the global dofs 3p, 3p+1, 3p+2, 3q, 3q+1, 3q+2
    and the coefficients such that delta_n = bn . x[dofs], delta_s = bs . x[dofs] where x holds
    (u_x, u_y, phi = r theta) per particle. Plain numpy: assembly needs no compiled kernel, so
    a factorisation can start while numba is still loading.
    """
    ids = np.asarray(ids, np.int64)
    p, q = contacts[ids, 0], contacts[ids, 1]
    nx, ny = normals[ids, 0], normals[ids, 1]
    dofs = np.empty((len(ids), 6), np.int64)
    dofs[:, :3] = 3 * p[:, None] + np.arange(3)
    dofs[:, 3:] = 3 * q[:, None] + np.arange(3)
    bn = np.zeros((len(ids), 6))
    bs = np.zeros((len(ids), 6))
    bn[:, 0], bn[:, 1], bn[:, 3], bn[:, 4] = -nx, -ny, nx, ny
    # t = (-n_y, n_x)
    bs[:, 0], bs[:, 1], bs[:, 3], bs[:, 4] = ny, -nx, -ny, nx
    bs[:, 2] = -arms[ids, 0] / radii[p]
    bs[:, 5] = -arms[ids, 1] / radii[q]
    return dofs, bn, bs


def stiffness_triplets(contacts, normals, arms, radii, kn, ks, damage):
    """COO triplets (rows, cols, values) of the lattice stiffness (N/m) in scaled dofs, Eq. 1-2
    with (1 - D): each contact adds the 6 x 6 block (1 - D)(k_n bn bn^T + k_s bs bs^T)."""
    dofs, bn, bs = contact_b_vectors(contacts, normals, arms, radii, np.arange(len(contacts)))
    s = 1.0 - np.asarray(damage, float)
    block = ((s * kn)[:, None, None] * bn[:, :, None] * bn[:, None, :]
             + (s * ks)[:, None, None] * bs[:, :, None] * bs[:, None, :])
    rows = np.repeat(dofs, 6, axis=1).ravel()
    cols = np.tile(dofs, (1, 6)).ravel()
    return rows, cols, block.ravel()


@njit(**JIT)
def contact_displacements(u, contacts, normals, arms, ids):
    """Relative displacements delta_n, delta_s (m) of contacts ``ids`` from u = (u_x, u_y, theta)."""
    m = len(ids)
    dn = np.empty(m)
    ds = np.empty(m)
    for k in range(m):
        c = ids[k]
        p = contacts[c, 0]
        q = contacts[c, 1]
        nx = normals[c, 0]
        ny = normals[c, 1]
        dux = u[q, 0] - u[p, 0]
        duy = u[q, 1] - u[p, 1]
        dn[k] = dux * nx + duy * ny
        ds[k] = -dux * ny + duy * nx - (arms[c, 0] * u[p, 2] + arms[c, 1] * u[q, 2])
    return dn, ds


@njit(**JIT)
def contact_forces(dn, ds, kn, ks, damage):
    """Eq. 1-2 (static part): F_n = (1 - D) k_n0 delta_n, F_s = (1 - D) k_s0 delta_s, in N."""
    s = 1.0 - damage
    return s * kn * dn, s * ks * ds


@njit(**JIT)
def _resultant_one(fn, fs, dn, ds):
    """Eq. 3-5 for one contact: (F, theta, delta); see ``resultant``."""
    theta = math.atan2(fn, fs)
    return math.sqrt(fn * fn + fs * fs), theta, dn * math.sin(theta) + ds * math.cos(theta)


@njit(**JIT)
def resultant(fn, fs, dn, ds):
    """Eq. 3-5: resultant force F (N), its angle theta to the tangent (rad) and the projected
    displacement delta = delta_n sin(theta) + delta_s cos(theta) (m).

    theta = atan2(F_n, F_s), the quadrant-aware form of Eq. 4.
    """
    m = len(fn)
    force = np.empty(m)
    theta = np.empty(m)
    delta = np.empty(m)
    for k in range(m):
        force[k], theta[k], delta[k] = _resultant_one(fn[k], fs[k], dn[k], ds[k])
    return force, theta, delta


@njit(**JIT)
def resultant_stiffness(kn0, ks0, theta):
    """Eq. 7: intact stiffness along the resultant, k_0 = k_n0 k_s0 / (k_n0 cos^2 + k_s0 sin^2), N/m."""
    c = np.cos(theta)
    s = np.sin(theta)
    return kn0 * ks0 / (kn0 * c * c + ks0 * s * s)


@njit(**JIT)
def tip_state(dn, ds, kn0, ks0, damage):
    """Resultant force F (N), projected displacement delta (m) and k_0 (N/m) of tip contacts.

    Chains Eq. 1-2, 3-5 and 7 contact by contact (contiguous arrays: one compiled layout).
    theta is taken from the intact force components (k_n0 delta_n, k_s0 delta_s): the same
    angle as Eq. 4 for D < 1, where (1 - D) cancels, and still defined for a broken contact
    (D = 1, F = 0), whose delta is then its opening.
    """
    m = len(dn)
    force = np.empty(m)
    delta = np.empty(m)
    k0 = np.empty(m)
    for k in range(m):
        fn0, fs0 = contact_forces(dn[k], ds[k], kn0[k], ks0[k], 0.0)
        force0, theta, delta[k] = _resultant_one(fn0, fs0, dn[k], ds[k])
        force[k] = (1.0 - damage[k]) * force0
        k0[k] = resultant_stiffness(kn0[k], ks0[k], theta)
    return force, delta, k0
