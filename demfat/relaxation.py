"""Dynamic relaxation kernels: explicit time stepping with damping to quasi-static equilibrium.

Leapfrog (central difference). A contact p -> q (normal n, tangent t = (-n_y, n_x), arms l_p,
l_q) carries, Eq. 1,

    F_n = (1 - D) k_n delta_n + c_n d(delta_n)/dt,   F_s = (1 - D) k_s delta_s + c_s d(delta_s)/dt

and pushes p by +(F_n n + F_s t), q by -(F_n n + F_s t), with moments +l_p F_s on p and +l_q F_s on
q (the derivative of the contact energy, consistent with demfat.contact). Local damping
(PFC's convention) adds -alpha |F| sign(v) per degree of freedom. Fixed degrees of freedom have
zero dt / m.

One pass per sweep. The contacts are stored in the order of a ``Layout``: grouped by their
lower particle index p < q, and particle i is integrated as soon as its group is done. All
contacts of i are then done (those to lower particles in their earlier groups), and every
contact still to come joins particles not yet integrated: each sweep evaluates every contact
once on the displacements of the previous step, as a separate force pass would, while the
state is read and written once. The state of a particle is one row of P (u, force
accumulator, v, dt / m) and a contact one row of K, so the hot loop keeps few base pointers in
registers; the load of the few loaded particles is added at the start of every sweep. Indices
are unsigned (no negative-index wraparound code) and multiply-adds may be fused
(``fastmath={"contract"}``, nothing else).

With several threads the particles are split into contiguous blocks of about equal work; the
few contacts between two blocks are evaluated first on one thread (their force on q applied,
the one on p kept and added after p's group), then every block runs its pass in parallel: one
parallel region per sweep. The blocks are contiguous and every contact runs from the lower
index, so every particle sums its forces in the order of the one-block pass, with the same
operations: any thread count gives the same state, bit for bit.

The damping kinds are separate kernels (``relax_local`` without dashpot terms,
``relax_viscous`` without the local damping, ``relax_adaptive``), all built from one contact
helper; the unbalanced-force ratio is evaluated only every ``check_every`` sweeps, by a
specialised copy of the sweep.

``relax_adaptive`` is dynamic relaxation with mass-proportional damping set every sweep to the
critical value of the slowest mode, whose frequency comes from the Rayleigh quotient of the last
velocity (Underwood's adaptive dynamic relaxation: Underwood 1983, in Belytschko & Hughes (eds.),
Computational Methods for Transient Analysis, ch. 5; Papadrakakis 1981, Comput. Methods Appl.
Mech. Eng. 25, 35). With the time step at the stability bound that is Polyak's heavy-ball
iteration (1964, USSR Comput. Math. Math. Phys. 4(5), 1) with its optimal coefficients for the
spectrum [lambda, L] of dt^2 M^-1 K:

    w = b v + a (dt / m) F,  a = 4 / (sqrt L + sqrt lambda)^2,
    b = ((sqrt L - sqrt lambda) / (sqrt L + sqrt lambda))^2,
    lambda = -v . (F_k - F_(k-1)) / sum(m v^2 / dt)  (= dt^2 v^T K v / v^T M v)

On top of it the specimen's three rigid-body motions Z (two translations, the rotation about
the centroid, zero on the fixed dofs) are balanced every sweep: a Galerkin coarse correction
u += Z c, c = (Z^T K Z)^-1 Z^T F (deflation, Nicolaides 1987, SIAM J. Numer. Anal. 24, 355),
computed from the forces of one sweep and applied in the next; K Z is non-zero only around the
fixed dofs, so it costs a few particles' forces. Without it the slowest modes are rigid motions
held at the few fixed dofs (on the plate, eigenvalues 45 times below the first elastic one).

The kernels are self-contained (no calls into other modules' kernels) so their caches stay
valid.
"""

import math

import numpy as np
import numba
from numba import prange

from demfat._jit import JIT, njit

_FAST = dict(JIT, fastmath={"contract"})
_INLINE = dict(_FAST, inline="always")
_ONE = np.uint64(1)  # unsigned indices: no negative-index wraparound in the hot loops

# Columns of the particle state P (n, 12): displacement, force accumulator, velocity and time
# step over mass (x, y, theta; zero for a fixed dof). The columns a contact reads and writes at
# its q end (u, f; v with dashpots) lie together. The load (few particles) and 1 / r (read by
# the convergence check only) are kept apart.
UX, UY, UT, FX, FY, FM, VX, VY, VT, HX, HY, HT = range(12)
N_STATE = 12
# Columns of the contact table K (m, 6): normal, arms, damaged stiffnesses; the dashpots
# c_n, c_s apart in C (m, 2), read only by the viscous kernels.
NX, NY, LP, LQ, KN, KS = range(6)
N_COEF = 6
# The adaptive kernel's scalars carried between sweeps and calls, ``dyn`` (N_DYN,): lambda and
# its bound L, the previous sweep's w . F and sum(m w^2 / dt) (valid if HAVE > 0), the pending
# rigid-body correction c (x, y, rotation).
LAM, BOUND, WF, WMW, HAVE, C0, C1, C2 = range(8)
N_DYN = 8


@njit(**_INLINE)
def _contact(c, q, ui, K, C, P, viscous):
    """Contact c from a particle with state ``ui`` = (u_x, u_y, theta, v_x, v_y, v_theta) to q,
    Eq. 1: (g_x, g_y, F_s, F_n), g the force on p."""
    ex = K[c, NX]
    ey = K[c, NY]
    dux = P[q, UX] - ui[0]
    duy = P[q, UY] - ui[1]
    fn = K[c, KN] * (dux * ex + duy * ey)
    fs = K[c, KS] * (duy * ex - dux * ey - (K[c, LP] * ui[2] + K[c, LQ] * P[q, UT]))
    if viscous:
        dvx = P[q, VX] - ui[3]
        dvy = P[q, VY] - ui[4]
        fn += C[c, 0] * (dvx * ex + dvy * ey)
        fs += C[c, 1] * (dvy * ex - dvx * ey - (K[c, LP] * ui[5] + K[c, LQ] * P[q, VT]))
    return fn * ex - fs * ey, fn * ey + fs * ex, fs, fn


@njit(**_INLINE)
def _velocity(f, v, h, alpha, local):
    """Velocity after one step under force f, h = dt / m (local damping first: f - alpha |f|
    sign(v), sign(0) = 0)."""
    if local:
        d = math.copysign(alpha * abs(f), v)
        f -= d if v != 0.0 else 0.0
    return v + h * f


@njit(**_INLINE)
def _block(lo, hi, gs, xs, cq, K, C, P, X, inv_r, Z, hb, dt, alpha, viscous, adaptive,
           check, split):
    """One sweep of particles lo..hi-1 and their groups; returns (sum |F_unb|, max |F_unb|,
    sum |F_contact|) when ``check`` (zeros otherwise) and, when ``adaptive``, the sums Z^T F,
    v . F, w . F and m w^2 / dt of the free dofs (Z: centroid-relative x, y per particle; hb:
    a, b, c0, c1, c2 of this sweep). X holds (g_x, g_y, F_s) of the contacts to later blocks,
    added after the group as the one-block pass adds them."""
    unb_sum = 0.0
    unb_max = 0.0
    mag = 0.0
    zx = 0.0
    zy = 0.0
    zt = 0.0
    vf = 0.0
    wf = 0.0
    wmw = 0.0
    for i in range(lo, hi):
        ui = (P[i, UX], P[i, UY], P[i, UT], P[i, VX], P[i, VY], P[i, VT])
        ax = P[i, FX]
        ay = P[i, FY]
        am = P[i, FM]
        for c in range(gs[i], gs[i + _ONE]):
            q = cq[c]
            gx, gy, fs, fn = _contact(c, q, ui, K, C, P, viscous)
            ax += gx
            ay += gy
            am += K[c, LP] * fs
            P[q, FX] -= gx
            P[q, FY] -= gy
            P[q, FM] += K[c, LQ] * fs
            if check:
                mag += math.sqrt(fn * fn + fs * fs)
        if split:
            for j in range(xs[i], xs[i + _ONE]):
                ax += X[j, 0]
                ay += X[j, 1]
                am += X[j, 3] * X[j, 2]
        P[i, FX] = 0.0
        P[i, FY] = 0.0
        P[i, FM] = 0.0
        if check:
            bx = ax if P[i, HX] > 0.0 else 0.0
            by = ay if P[i, HY] > 0.0 else 0.0
            bm = am * inv_r[i] if P[i, HT] > 0.0 else 0.0
            unb = math.sqrt(bx * bx + by * by + bm * bm)
            unb_sum += unb
            unb_max = max(unb_max, unb)
        if adaptive:
            hx = P[i, HX]
            hy = P[i, HY]
            ht = P[i, HT]
            fx = ax if hx > 0.0 else 0.0
            fy = ay if hy > 0.0 else 0.0
            ft = am if ht > 0.0 else 0.0
            wx = hb[1] * ui[3] + hb[0] * hx * fx
            wy = hb[1] * ui[4] + hb[0] * hy * fy
            wt = hb[1] * ui[5] + hb[0] * ht * ft
            zx += fx
            zy += fy
            zt += Z[i, 0] * fy - Z[i, 1] * fx + ft
            vf += ui[3] * fx + ui[4] * fy + ui[5] * ft
            wf += wx * fx + wy * fy + wt * ft
            wmw += ((wx * wx / hx if hx > 0.0 else 0.0) + (wy * wy / hy if hy > 0.0 else 0.0)
                    + (wt * wt / ht if ht > 0.0 else 0.0))
            P[i, VX] = wx
            P[i, VY] = wy
            P[i, VT] = wt
            P[i, UX] = ui[0] + dt * wx + (hb[2] - Z[i, 1] * hb[4] if hx > 0.0 else 0.0)
            P[i, UY] = ui[1] + dt * wy + (hb[3] + Z[i, 0] * hb[4] if hy > 0.0 else 0.0)
            P[i, UT] = ui[2] + dt * wt + (hb[4] if ht > 0.0 else 0.0)
            continue
        wx = _velocity(ax, ui[3], P[i, HX], alpha, not viscous)
        wy = _velocity(ay, ui[4], P[i, HY], alpha, not viscous)
        wt = _velocity(am, ui[5], P[i, HT], alpha, not viscous)
        P[i, VX] = wx
        P[i, VY] = wy
        P[i, VT] = wt
        P[i, UX] = ui[0] + dt * wx
        P[i, UY] = ui[1] + dt * wy
        P[i, UT] = ui[2] + dt * wt
    return unb_sum, unb_max, mag, zx, zy, zt, vf, wf, wmw


@njit(**_INLINE)
def _sweep(gs, xs, cp, cq, K, C, P, X, loaded, load, inv_r, Z, hb, bounds, cross, part, dt,
           alpha, viscous, adaptive, check, split):
    """The load, then the contacts between blocks (the force on q applied, the one on p kept in
    X), then every block (in parallel with ``split``)."""
    for j in range(loaded.shape[0]):
        i = loaded[j]
        P[i, FX] += load[j, 0]
        P[i, FY] += load[j, 1]
        P[i, FM] += load[j, 2]
    cross_mag = 0.0
    for j in range(X.shape[0]):
        c = cross + j
        p = cp[c]
        q = cq[c]
        ui = (P[p, UX], P[p, UY], P[p, UT], P[p, VX], P[p, VY], P[p, VT])
        gx, gy, fs, fn = _contact(c, q, ui, K, C, P, viscous)
        X[j, 0] = gx
        X[j, 1] = gy
        X[j, 2] = fs
        X[j, 3] = K[c, LP]
        P[q, FX] -= gx
        P[q, FY] -= gy
        P[q, FM] += K[c, LQ] * fs
        if check:
            cross_mag += math.sqrt(fn * fn + fs * fs)
    for b in prange(bounds.shape[0] - 1):
        sums = _block(bounds[b], bounds[b + 1], gs, xs, cq, K, C, P, X, inv_r, Z, hb, dt,
                      alpha, viscous, adaptive, check, split)
        for k in range(9):
            part[b, k] = sums[k]
    return cross_mag


@njit(**_INLINE)
def _coarse(dyn, part, sup, KZ, Ei, hb, P, adaptive):
    """Adaptive kernel, after a sweep: lambda from the Rayleigh quotient, the next sweep's a, b
    and rigid-body correction c = Ei Z^T F, and its force -K Z c on the particles ``sup``."""
    if not adaptive:
        return
    vf = part[:, 6].sum()
    if dyn[HAVE] > 0.0 and dyn[WMW] > 0.0:
        lam = (dyn[WF] - vf) / dyn[WMW]
        if lam > 0.0:
            dyn[LAM] = min(lam, dyn[BOUND])
    dyn[WF] = part[:, 7].sum()
    dyn[WMW] = part[:, 8].sum()
    dyn[HAVE] = 1.0
    g0 = part[:, 3].sum()
    g1 = part[:, 4].sum()
    g2 = part[:, 5].sum()
    for k in range(3):
        dyn[C0 + k] = Ei[k, 0] * g0 + Ei[k, 1] * g1 + Ei[k, 2] * g2
    _coefficients(dyn, hb)
    for j in range(sup.shape[0]):
        i = sup[j]
        for k in range(3):
            P[i, FX + k] -= KZ[j, k, 0] * hb[2] + KZ[j, k, 1] * hb[3] + KZ[j, k, 2] * hb[4]


@njit(**_INLINE)
def _coefficients(dyn, hb):
    """Heavy-ball a, b for the spectrum [lambda, L] (Polyak 1964), and the pending c."""
    sl = math.sqrt(dyn[BOUND])
    sm = math.sqrt(dyn[LAM])
    hb[0] = 4.0 / (sl + sm) ** 2
    hb[1] = ((sl - sm) / (sl + sm)) ** 2
    hb[2] = dyn[C0]
    hb[3] = dyn[C1]
    hb[4] = dyn[C2]


@njit(**_INLINE)
def _relax(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, alpha, tol,
           use_max, max_sweeps, check_every, viscous, split, adaptive, Z, sup, KZ, Ei, dyn):
    n = P.shape[0]
    m = cq.shape[0]
    X = np.empty((m - cross, 4))
    part = np.zeros((bounds.shape[0] - 1, 9))
    hb = np.zeros(5)
    if adaptive:  # the pending correction's force is in P already (added by _coarse)
        _coefficients(dyn, hb)
    ratio = np.inf
    for sweep in range(1, max_sweeps + 1):
        if sweep % check_every != 0 and sweep != max_sweeps:
            _sweep(gs, xs, cp, cq, K, C, P, X, loaded, load, inv_r, Z, hb, bounds, cross, part,
                   dt, alpha, viscous, adaptive, False, split)
            _coarse(dyn, part, sup, KZ, Ei, hb, P, adaptive)
            continue
        cross_mag = _sweep(gs, xs, cp, cq, K, C, P, X, loaded, load, inv_r, Z, hb, bounds,
                           cross, part, dt, alpha, viscous, adaptive, True, split)
        _coarse(dyn, part, sup, KZ, Ei, hb, P, adaptive)
        mean_contact = (part[:, 2].sum() + cross_mag) / m if m else 1.0
        value = part[:, 1].max() if use_max else part[:, 0].sum() / n
        ratio = value / max(mean_contact, 1e-300)
        if ratio < tol:
            return sweep, ratio
    return max_sweeps, ratio


@njit(**_FAST)
def relax_local(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, alpha, tol,
                use_max, max_sweeps, check_every):
    return _relax(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, alpha, tol,
                  use_max, max_sweeps, check_every, False, False, False, np.zeros((0, 2)),
                  np.zeros(0, np.uint32), np.zeros((0, 3, 3)), np.zeros((3, 3)),
                  np.zeros(N_DYN))


@njit(**_FAST)
def relax_viscous(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, alpha, tol,
                  use_max, max_sweeps, check_every):
    return _relax(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, alpha, tol,
                  use_max, max_sweeps, check_every, True, False, False, np.zeros((0, 2)),
                  np.zeros(0, np.uint32), np.zeros((0, 3, 3)), np.zeros((3, 3)),
                  np.zeros(N_DYN))


@njit(**dict(_FAST, parallel=True))
def relax_local_parallel(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt,
                         alpha, tol, use_max, max_sweeps, check_every):
    return _relax(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, alpha, tol,
                  use_max, max_sweeps, check_every, False, True, False, np.zeros((0, 2)),
                  np.zeros(0, np.uint32), np.zeros((0, 3, 3)), np.zeros((3, 3)),
                  np.zeros(N_DYN))


@njit(**dict(_FAST, parallel=True))
def relax_viscous_parallel(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt,
                           alpha, tol, use_max, max_sweeps, check_every):
    return _relax(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, alpha, tol,
                  use_max, max_sweeps, check_every, True, True, False, np.zeros((0, 2)),
                  np.zeros(0, np.uint32), np.zeros((0, 3, 3)), np.zeros((3, 3)),
                  np.zeros(N_DYN))


@njit(**_FAST)
def relax_adaptive(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, tol,
                   use_max, max_sweeps, check_every, Z, sup, KZ, Ei, dyn):
    return _relax(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, 0.0, tol,
                  use_max, max_sweeps, check_every, False, False, True, Z, sup, KZ, Ei, dyn)


@njit(**dict(_FAST, parallel=True))
def relax_adaptive_parallel(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt,
                            tol, use_max, max_sweeps, check_every, Z, sup, KZ, Ei, dyn):
    return _relax(gs, xs, cp, cq, K, C, P, loaded, load, inv_r, bounds, cross, dt, 0.0, tol,
                  use_max, max_sweeps, check_every, False, True, True, Z, sup, KZ, Ei, dyn)


for _kernel in (relax_local, relax_viscous, relax_local_parallel, relax_viscous_parallel,
                relax_adaptive, relax_adaptive_parallel):
    _kernel.__doc__ = """Sweep until the unbalanced-force ratio (mean or max |F_unbalanced|
    over the mean contact force) is below ``tol``, or ``max_sweeps``; returns (sweeps, ratio).
    The contacts and blocks as a ``Layout`` orders them, K the contact table, P the particle
    state (both as the column names of this module say), ``load`` the force on the particles
    ``loaded``, ``inv_r`` 1 / r (the moment counts as M / r in |F_unbalanced|). The adaptive
    kernels also take the particles' centroid-relative positions Z, the particles ``sup`` where
    K Z is non-zero with its rows KZ (particle, dof, mode), Ei = (Z^T K Z)^+ and the scalars
    ``dyn`` (columns as this module names them; updated in place)."""


class Layout:
    """The contact order of the kernels for a packing split into ``blocks`` particle blocks.

    Every contact is stored with p < q (normal and arms flipped with it, which leaves Eq. 1
    unchanged); the contacts within a block come first, grouped by p (``gs``: CSR start of
    every particle's group), then the contacts between blocks from ``cross`` on. ``order[j]``
    is the original index of stored contact j. The blocks are contiguous index ranges
    (``bounds``) of about equal work, and fewer where a block would hold less than
    ``min_contacts`` contacts.
    """

    def __init__(self, contacts, normals, arms, n_particles, blocks=1, min_contacts=0):
        contacts = np.asarray(contacts, np.int64)
        if min_contacts > 0:
            blocks = min(blocks, len(contacts) // min_contacts)
        swap = contacts[:, 0] > contacts[:, 1]
        p = np.where(swap, contacts[:, 1], contacts[:, 0])
        q = np.where(swap, contacts[:, 0], contacts[:, 1])
        normals = np.where(swap[:, None], -np.asarray(normals, float), normals)
        arms = np.where(swap[:, None], np.asarray(arms, float)[:, ::-1], arms)
        # Work of particle i: its own update plus the contacts of its group.
        work = np.cumsum(np.bincount(p, minlength=n_particles) + 1.0)
        blocks = max(1, min(int(blocks), n_particles))
        targets = work[-1] * np.arange(1, blocks) / blocks if n_particles else []
        bounds = np.concatenate([[0], np.searchsorted(work, targets) + 1, [n_particles]])
        self.bounds = np.unique(bounds).astype(np.uint64)
        block = np.searchsorted(self.bounds.astype(np.int64), np.arange(n_particles),
                                side="right") - 1
        between = block[p] != block[q]
        self.order = np.lexsort((q, p, between))
        self.cross = int(np.count_nonzero(~between))
        o = self.order
        self.cp = p[o].astype(np.uint32)
        self.cq = q[o].astype(np.uint32)
        self.normals = normals[o]
        self.arms = arms[o]
        self.gs = np.searchsorted(self.cp[:self.cross], np.arange(n_particles + 1)).astype(
            np.uint64)
        # The contacts to later blocks of every particle, counted from ``cross``.
        self.xs = np.searchsorted(self.cp[self.cross:], np.arange(n_particles + 1)).astype(
            np.uint64)


def set_threads(threads: int) -> None:
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
