"""Dynamic relaxation kernels: explicit time stepping with damping to quasi-static equilibrium.

Leapfrog (central difference) on plain arrays: u (n, 3) displacements and rotation (m, m, rad),
v (n, 3) velocities. A contact p -> q (normal n, tangent t = (-n_y, n_x), arms l_p, l_q)
carries, Eq. 1,

    F_n = (1 - D) k_n delta_n + c_n d(delta_n)/dt,   F_s = (1 - D) k_s delta_s + c_s d(delta_s)/dt

and pushes p by +(F_n n + F_s t), q by -(F_n n + F_s t), with moments +l_p F_s on p and +l_q F_s on
q (the derivative of the contact energy, consistent with demfat.contact). Local damping
(PFC's convention) adds -alpha |F| sign(v) per degree of freedom. Fixed degrees of freedom have
zero inverse mass. ``skn``, ``sks`` are the damaged stiffnesses (1 - D) k. The unbalanced-force
ratio is evaluated only every ``check_every`` sweeps. The kernels are self-contained (no calls
into other modules' kernels) so their caches stay valid.
"""

import math

import numpy as np
import numba
from numba import prange

from demfat._jit import JIT, njit

_INLINE = dict(JIT, inline="always")


@njit(**_INLINE)
def _contact_force(c, u, v, contacts, normals, arms, skn, sks, cn, cs):
    p = contacts[c, 0]
    q = contacts[c, 1]
    nx = normals[c, 0]
    ny = normals[c, 1]
    lp = arms[c, 0]
    lq = arms[c, 1]
    dux = u[q, 0] - u[p, 0]
    duy = u[q, 1] - u[p, 1]
    dvx = v[q, 0] - v[p, 0]
    dvy = v[q, 1] - v[p, 1]
    dn = dux * nx + duy * ny
    ds = -dux * ny + duy * nx - (lp * u[p, 2] + lq * u[q, 2])
    vn = dvx * nx + dvy * ny
    vs = -dvx * ny + dvy * nx - (lp * v[p, 2] + lq * v[q, 2])
    fn = skn[c] * dn + cn[c] * vn
    fs = sks[c] * ds + cs[c] * vs
    return p, q, fn * nx - fs * ny, fn * ny + fs * nx, fs, lp, lq, fn, fs


@njit(**_INLINE)
def _update(i, u, v, force, inv_mass, dt, alpha):
    """Local damping, then the leapfrog velocity and displacement update of particle i."""
    for k in range(3):
        f = force[i, k]
        if alpha > 0.0:
            f -= alpha * abs(f) * math.copysign(1.0, v[i, k]) * (v[i, k] != 0.0)
        v[i, k] += dt * f * inv_mass[i, k]
        u[i, k] += dt * v[i, k]


@njit(**_INLINE)
def _unbalanced(i, force, inv_mass, radii):
    """|F_unbalanced| of particle i over its free dofs, the moment counted as M / r."""
    fx = force[i, 0] if inv_mass[i, 0] > 0.0 else 0.0
    fy = force[i, 1] if inv_mass[i, 1] > 0.0 else 0.0
    fm = force[i, 2] / radii[i] if inv_mass[i, 2] > 0.0 else 0.0
    return math.sqrt(fx * fx + fy * fy + fm * fm)


@njit(**JIT)
def relax_serial(u, v, contacts, normals, arms, radii, skn, sks, cn, cs, load, inv_mass, dt,
                 alpha, tol, use_max, max_sweeps, check_every):
    """Sweep until the unbalanced-force ratio (mean or max |F_unbalanced| over the mean contact
    force) is below ``tol``, or ``max_sweeps``. One thread: contact forces are scattered.
    Returns (sweeps, ratio)."""
    n = u.shape[0]
    m = contacts.shape[0]
    force = np.empty((n, 3))
    ratio = np.inf
    for sweep in range(1, max_sweeps + 1):
        check = sweep % check_every == 0 or sweep == max_sweeps
        force[:] = load
        contact_total = 0.0
        for c in range(m):
            p, q, fx, fy, fs, lp, lq, fn, fs2 = _contact_force(c, u, v, contacts, normals,
                                                               arms, skn, sks, cn, cs)
            force[p, 0] += fx
            force[p, 1] += fy
            force[p, 2] += lp * fs
            force[q, 0] -= fx
            force[q, 1] -= fy
            force[q, 2] += lq * fs
            if check:
                contact_total += math.sqrt(fn * fn + fs2 * fs2)
        if check:
            total = 0.0
            worst = 0.0
            for i in range(n):
                unb = _unbalanced(i, force, inv_mass, radii)
                total += unb
                worst = max(worst, unb)
        for i in range(n):
            _update(i, u, v, force, inv_mass, dt, alpha)
        if check:
            mean_contact = contact_total / m if m else 1.0
            ratio = (worst if use_max else total / n) / max(mean_contact, 1e-300)
            if ratio < tol:
                return sweep, ratio
    return max_sweeps, ratio


@njit(**dict(JIT, parallel=True))
def relax_parallel(u, v, contacts, normals, arms, radii, skn, sks, cn, cs, load, inv_mass, dt,
                   alpha, tol, use_max, max_sweeps, check_every, start, incident, side):
    """As ``relax_serial`` on several threads, without write races: contact forces in
    parallel over contacts into per-contact arrays, then each particle gathers its own
    contacts' forces (CSR lists ``start``, ``incident``; ``side`` +1 where it is p, -1 for q)."""
    n = u.shape[0]
    m = contacts.shape[0]
    force = np.empty((n, 3))
    cf = np.empty((m, 4))  # force x, y on p; moment on p; moment on q
    mag = np.zeros(m)
    unb = np.empty(n)
    ratio = np.inf
    for sweep in range(1, max_sweeps + 1):
        check = sweep % check_every == 0 or sweep == max_sweeps
        for c in prange(m):
            p, q, fx, fy, fs, lp, lq, fn, fs2 = _contact_force(c, u, v, contacts, normals,
                                                               arms, skn, sks, cn, cs)
            cf[c, 0] = fx
            cf[c, 1] = fy
            cf[c, 2] = lp * fs
            cf[c, 3] = lq * fs
            if check:
                mag[c] = math.sqrt(fn * fn + fs2 * fs2)
        for i in prange(n):
            fx = load[i, 0]
            fy = load[i, 1]
            mz = load[i, 2]
            for j in range(start[i], start[i + 1]):
                c = incident[j]
                if side[j] > 0:
                    fx += cf[c, 0]
                    fy += cf[c, 1]
                    mz += cf[c, 2]
                else:
                    fx -= cf[c, 0]
                    fy -= cf[c, 1]
                    mz += cf[c, 3]
            force[i, 0] = fx
            force[i, 1] = fy
            force[i, 2] = mz
            if check:
                unb[i] = _unbalanced(i, force, inv_mass, radii)
            _update(i, u, v, force, inv_mass, dt, alpha)
        if check:
            mean_contact = mag.sum() / m if m else 1.0
            value = unb.max() if use_max else unb.sum() / n
            ratio = value / max(mean_contact, 1e-300)
            if ratio < tol:
                return sweep, ratio
    return max_sweeps, ratio


def incidence(contacts, n_particles):
    """CSR list of the contacts of every particle: (start, incident, side), side +1 where the
    particle is the contact's p, -1 where it is q."""
    ends = contacts.ravel()
    order = np.argsort(ends, kind="stable")
    counts = np.bincount(ends, minlength=n_particles)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    side = np.where(order % 2 == 0, 1, -1).astype(np.int64)
    return start, (order // 2).astype(np.int64), side


def set_threads(threads: int) -> None:
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
