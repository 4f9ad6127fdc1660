"""Bond stiffnesses from the macroscopic plane-stress targets E, nu, for each packing.

Every packing uses the parallel-bond form (Potyondy & Cundall 2004, "A bonded-particle model
for rock", Int. J. Rock Mech. Min. Sci. 41:1329-1364):

    k_n = E_c t 2 R / (r_p + r_q),  R = min(r_p, r_q),  k_s = kappa k_n,

with the bond modulus E_c and the stiffness ratio kappa chosen per packing:

* square (docs/packings.md): E_c = E, kappa = 1, hence k_n = k_s = E t and nu = 0;
* hex (docs/packings.md, the affine solution is exact): E = 2 sqrt(3) k_n (k_n + k_s) / [t (3 k_n +
  k_s)], nu = (k_n - k_s) / (3 k_n + k_s); inversely k_n = E t / [sqrt(3) (1 - nu)], k_s = k_n
  (1 - 3 nu) / (1 + nu), reachable for 0 <= nu < 1/3 (k_s = 0 leaves the rotations free);
* random (docs/packings.md): virtual uniaxial tests on reference samples of the packing's
  statistics (``calibration_samples``) or on the packing itself. E is linear in E_c at fixed
  kappa and nu depends on kappa only, so one root find of nu(kappa) and one scaling of E_c.

Explicit k_n, k_s (N/m) stand for the stiffnesses of a bond between equal discs: E_c = k_n / t,
kappa = k_s / k_n; E and nu are then measured, not targeted.
"""

import math
from dataclasses import dataclass

import numpy as np

from demfat.errors import InputError, SingularStiffness
from demfat.facets import clip_segments

#: Reachable plane-stress Poisson's ratios (lowest, highest; the highest excluded for hex).
#: random: inside nu(kappa) over KAPPA_RANGE, 0.031-0.657 measured on a 200 x 200 packing with
#: d_max/d_min = 1.5 and the default gap tolerance (docs/packings.md); the packing's own
#: range is checked again when it is calibrated.
NU_RANGE = {"square": (0.0, 0.0), "hex": (0.0, 1.0 / 3.0), "random": (0.05, 0.6)}
#: Shear-to-normal stiffness ratios searched for a random packing.
KAPPA_RANGE = (0.02, 1.0)
#: nu(kappa) of a random packing, the starting guess of the root find (central 150 x 150
#: window of a 160 x 160 packing, seed 5, d_max/d_min = 1.5, gap tolerance 0.15).
KAPPA_GUESS = np.array([[0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0],
                        [0.655, 0.586, 0.505, 0.394, 0.315, 0.252, 0.201, 0.158, 0.087, 0.032]])
#: Side of the central square window a random packing's virtual test is run on, in mean
#: diameters (about 23,000 discs at d_max/d_min = 1.5): E_c and kappa depend on the packing's
#: statistics only, so a larger packing is not factorised whole (docs/packings.md).
WINDOW = 150


@dataclass(frozen=True)
class Calibration:
    """Bond stiffnesses of a packing and the elastic constants they give."""

    kn: np.ndarray  #: (n_contacts,) intact normal stiffness k_n0, N/m
    ks: np.ndarray  #: (n_contacts,) intact shear stiffness k_s0, N/m
    E_c: float  #: bond modulus, Pa
    kappa: float  #: k_s / k_n
    E_model: float  #: plane-stress Young's modulus of the model, Pa
    nu_model: float  #: plane-stress Poisson's ratio of the model
    targeted: bool  #: True if E_c, kappa were chosen to meet the targets E, nu


def parallel_bond(packing, E_c, kappa, thickness):
    """k_n = E_c t 2 min(r_p, r_q) / (r_p + r_q) and k_s = kappa k_n of every bond, N/m
    (Potyondy & Cundall 2004). E_c in Pa, thickness t in m."""
    r = packing.radii[packing.contacts]
    kn = E_c * thickness * 2 * r.min(axis=1) / r.sum(axis=1)
    return kn, kappa * kn


def hex_moduli(kn, ks, thickness):
    """Plane-stress E (Pa) and nu of the triangular lattice of equal discs (docs/packings.md)."""
    E = 2 * math.sqrt(3) * kn * (kn + ks) / (thickness * (3 * kn + ks))
    return E, (kn - ks) / (3 * kn + ks)


def hex_stiffness(E, nu, thickness):
    """Inverse of ``hex_moduli``: k_n = E t / [sqrt(3) (1 - nu)], k_s = k_n (1 - 3 nu)/(1 + nu),
    N/m, for 0 <= nu < 1/3."""
    kn = E * thickness / (math.sqrt(3) * (1 - nu))
    return kn, kn * (1 - 3 * nu) / (1 + nu)


def check_nu(kind, nu, where="[material] nu"):
    """InputError naming the reachable range if the packing cannot have Poisson's ratio nu."""
    lo, hi = NU_RANGE[kind]
    if kind == "square":
        ok, reach = nu == 0, "nu = 0 only (k_s = k_n)"
    elif kind == "hex":
        ok, reach = lo <= nu < hi, "0 <= nu < 1/3 (nu = 1/3 is k_s = 0: a mechanism)"
    else:
        ok, reach = lo <= nu <= hi, f"{lo:g} <= nu <= {hi:g}"
    if not ok:
        raise InputError(f"{where} = {nu:g}: out of reach of a {kind} packing; reachable "
                         f"{reach}")


def _box(packing):
    r = packing.radii[:, None]
    return np.r_[(packing.positions - r).min(0), (packing.positions + r).max(0)]


def uniaxial_test(packing, kn, ks, thickness, central=0.5):
    """Plane-stress E (Pa) and nu of a packing from two virtual uniaxial tests, x and y (see
    ``box_response``)."""
    return isotropic_fit(box_response(packing, kn, ks, thickness, central))


def box_response(packing, kn, ks, thickness, central=0.5):
    """Mean stress and strain (s_xx, s_yy, eps_xx, eps_yy) in the central box of a packing
    under unit uniaxial loads in x and in y (two rows), Pa and 1.

    A uniform traction on the discs whose centre lies within one mean diameter of the top and
    bottom (test y) or left and right (test x) of the packing, shared in proportion to the
    diameters; the three rigid-body modes fixed by dofs that carry no reaction, so one
    factorisation serves both tests. In the central box (the middle ``central`` fraction of
    width and height, away from the loaded and free edges) the stress is the mean traction
    on the cuts through the box: sigma = sum_bonds f (x) l_in / (A t), f the bond's force on
    p (Eq. 1-2) and l_in the part of its branch vector p -> q inside the box (Love-Weber
    average, Bagi 1996, "Stress and strain in granular assemblies", Mech. Mater. 22:165-177);
    the strain is the least-squares affine fit of the centres' displacements in the box.
    """
    pos = packing.positions
    x0, y0, x1, y1 = _box(packing)
    d = 2 * packing.radii
    band = d.mean()
    loads = np.zeros((2, packing.n_particles, 3))
    for test, axis, lo, hi in ((0, 0, x0, x1), (1, 1, y0, y1)):
        for side, sign in ((pos[:, axis] < lo + band, -1.0), (pos[:, axis] > hi - band, 1.0)):
            loads[test, side, axis] = sign * d[side] / d[side].sum()
    x = _solve_free(packing, kn, ks, loads.reshape(2, -1).T)
    margin = (1 - central) / 2
    box = (x0 + margin * (x1 - x0), y0 + margin * (y1 - y0),
           x1 - margin * (x1 - x0), y1 - margin * (y1 - y0))
    inside = ((pos[:, 0] > box[0]) & (pos[:, 0] < box[2]) & (pos[:, 1] > box[1])
              & (pos[:, 1] < box[3]))
    basis = np.column_stack([np.ones(inside.sum()), pos[inside]])
    from demfat.contact import contact_b_vectors  # numba: not needed to check a case

    dofs, bn, bs = contact_b_vectors(packing.contacts, packing.normals, packing.arms,
                                     packing.radii, np.arange(packing.n_contacts))
    t = np.column_stack([-packing.normals[:, 1], packing.normals[:, 0]])
    p, q = packing.contacts[:, 0], packing.contacts[:, 1]
    a, b, keep = clip_segments(pos[p], pos[q], box)
    branch = (b - a) * keep[:, None]
    area = (box[2] - box[0]) * (box[3] - box[1])
    response = []
    for test in range(2):
        u = x[:, test]
        grad = np.linalg.lstsq(basis, np.column_stack([u[0::3], u[1::3]])[inside],
                               rcond=None)[0]
        eps_xx, eps_yy = grad[1, 0], grad[2, 1]
        fn = kn * (bn * u[dofs]).sum(1)
        fs = ks * (bs * u[dofs]).sum(1)
        force = fn[:, None] * packing.normals + fs[:, None] * t
        s_xx = (force[:, 0] * branch[:, 0]).sum() / (area * thickness)
        s_yy = (force[:, 1] * branch[:, 1]).sum() / (area * thickness)
        response.append((s_xx, s_yy, eps_xx, eps_yy))
    return response


def isotropic_fit(response):
    """Least-squares plane-stress E (Pa), nu from rows (s_xx, s_yy, eps_xx, eps_yy):
    E eps_xx + nu s_yy = s_xx and E eps_yy + nu s_xx = s_yy."""
    a = [[e_xx, s_yy] for s_xx, s_yy, e_xx, e_yy in response]
    a += [[e_yy, s_xx] for s_xx, s_yy, e_xx, e_yy in response]
    b = [r[0] for r in response] + [r[1] for r in response]
    scale = np.abs(b).max()
    E, nu = np.linalg.lstsq(np.array(a) / scale, np.array(b) / scale, rcond=None)[0]
    return float(E), float(nu)


def _solve_free(packing, kn, ks, forces):
    """Displacements (3 n, k) in scaled dofs (u_x, u_y, r theta) under k self-equilibrated
    force columns, the rigid-body modes removed by holding the two discs farthest apart
    (u_x, u_y of one, the transverse component of the other). SingularStiffness if the
    packing has a mechanism. One sparse Cholesky factorisation (``SparseFactor``) for all
    columns."""
    import scipy.sparse as sp

    from demfat.contact import stiffness_triplets
    from demfat.solvers.factor import SparseFactor

    n = packing.n_particles
    pos = packing.positions
    first = int(np.argmin(pos.sum(1)))
    second = int(np.argmax(pos.sum(1)))
    branch = np.abs(pos[second] - pos[first])
    fixed = np.array([3 * first, 3 * first + 1, 3 * second + int(branch[0] >= branch[1])])
    rows, cols, vals = stiffness_triplets(packing.contacts, packing.normals, packing.arms,
                                          packing.radii, kn, ks, np.zeros(packing.n_contacts))
    k = sp.coo_matrix((vals, (rows, cols)), shape=(3 * n, 3 * n)).tocsc()
    free = np.setdiff1d(np.arange(3 * n), fixed)
    k_ff = k[free][:, free].tocsc()
    x = np.zeros((3 * n, forces.shape[1]))
    failure = SingularStiffness("virtual test: the packing's stiffness is singular (a "
                                "mechanism)")
    try:
        factor = SparseFactor(k_ff)
    except (RuntimeError, ArithmeticError):
        raise failure from None
    x[free] = factor.solve(forces[free])
    residual = np.linalg.norm(k_ff @ x[free] - forces[free]) / np.linalg.norm(forces[free])
    if not np.isfinite(x).all() or residual > 1e-6:
        raise failure
    return x



def calibrate(packing, kind, thickness, E, nu=None, kn=None, ks=None, tol_nu=1e-4,
              statistics=None):
    """Bond stiffnesses of ``packing`` (kind "square", "hex" or "random") for the plane-stress
    targets E (Pa) and nu, or from explicit k_n, k_s (N/m; E and nu then measured).

    random: nu(kappa) of the virtual uniaxial tests is solved for kappa (to ``tol_nu`` in
    nu), then E_c = E / E(kappa) at E_c = 1; the tests run on the reference samples of the
    packing's ``statistics`` (size_ratio, gap_tolerance), or, where none are given, on the
    packing's own central window. InputError if nu is outside what the packings reach over
    KAPPA_RANGE (the message gives that range).
    """
    if kn is not None or ks is not None:
        kn = kn if kn is not None else E * thickness
        ks = ks if ks is not None else kn
        E_c, kappa = kn / thickness, ks / kn
        bond_n, bond_s = parallel_bond(packing, E_c, kappa, thickness)
        if kind == "square":
            E_m, nu_m = kn / thickness, 0.0
        elif kind == "hex":
            E_m, nu_m = hex_moduli(kn, ks, thickness)
        else:
            window = central_window(packing, WINDOW * packing.mean_diameter)
            E_m, nu_m = uniaxial_test(window, *parallel_bond(window, E_c, kappa, thickness),
                                      thickness)
        return Calibration(bond_n, bond_s, E_c, kappa, E_m, nu_m, False)
    nu = 0.0 if nu is None else nu
    check_nu(kind, nu)
    if kind == "square":
        E_c, kappa, E_m, nu_m = E, 1.0, E, 0.0
    elif kind == "hex":
        k_n, k_s = hex_stiffness(E, nu, thickness)
        E_c, kappa = k_n / thickness, k_s / k_n
        E_m, nu_m = hex_moduli(k_n, k_s, thickness)
    else:
        E_c, kappa, E_m, nu_m = _random_targets(packing, thickness, E, nu, tol_nu,
                                                statistics)
    bond_n, bond_s = parallel_bond(packing, E_c, kappa, thickness)
    return Calibration(bond_n, bond_s, E_c, kappa, E_m, nu_m, True)


def central_window(packing, side):
    """The discs of ``packing`` whose centre lies in the central square of side ``side`` (m;
    the whole width or height where the packing is narrower), with the bonds among them, less
    the discs the cut leaves loose (``random_packing.rigid_body``). Facets are not cut."""
    from demfat.packing import Packing
    from demfat.random_packing import rigid_body

    x0, y0, x1, y1 = _box(packing)
    mid = np.array([x0 + x1, y0 + y1]) / 2
    keep = (np.abs(packing.positions - mid) <= side / 2).all(axis=1)
    if keep.all():
        return packing
    inner = keep[packing.contacts].all(axis=1)
    index = np.cumsum(keep) - 1
    contacts = index[packing.contacts[inner]]
    held = rigid_body(int(keep.sum()), contacts,
                      int(np.argmin(np.abs(packing.positions[keep] - mid).sum(1))))
    both = held[contacts].all(axis=1)
    renumber = np.cumsum(held) - 1
    chosen = np.flatnonzero(inner)[both]
    return Packing(packing.positions[keep][held], packing.radii[keep][held],
                   renumber[contacts[both]], packing.normals[chosen], packing.arms[chosen],
                   packing.facets[chosen])


def _random_targets(packing, thickness, E, nu, tol_nu, statistics=None):
    """(E_c, kappa, E_model, nu_model) of a random packing: from the reference samples of its
    ``statistics`` (size_ratio, gap_tolerance; ``calibration_samples``), or, without them,
    from its own central window (WINDOW)."""
    if statistics is None:
        window = central_window(packing, WINDOW * packing.mean_diameter)
        kappa, ratio, nu_m = fit_targets([window], thickness, nu, tol_nu)
    else:
        from demfat.calibration_samples import reference_constants

        kappa, ratio, nu_m = reference_constants(*statistics, nu, tol_nu)
    E_c = E / ratio
    return E_c, kappa, E_c * ratio, nu_m


def fit_targets(samples, thickness, nu, tol_nu):
    """(kappa, E / E_c, nu_model) of the packings ``samples`` together: one root find on kappa
    of the least-squares fit to all their virtual tests (E is linear in E_c at fixed kappa,
    so E / E_c is that of E_c = 1).

    The root find starts with secant steps from KAPPA_GUESS (three or four virtual tests of
    each sample); should they leave KAPPA_RANGE or stall, Brent's method on the whole range
    decides, and refuses a nu the packings cannot reach."""
    seen = {}

    def test(kappa):
        if kappa not in seen:
            rows = []
            for sample in samples:
                rows += box_response(sample, *parallel_bond(sample, 1.0, kappa, thickness),
                                     thickness)
            seen[kappa] = isotropic_fit(rows)
        return seen[kappa]

    nu_of = lambda k: test(k)[1]  # noqa: E731
    kappa = _secant(nu_of, nu, tol_nu)
    if kappa is None:
        kappa = _bracketed(nu_of, nu, tol_nu)
    ratio, nu_m = test(kappa)
    return kappa, ratio, nu_m


def _secant(nu_of, nu, tol, steps=5):
    """kappa with |nu_of(kappa) - nu| < tol by secant steps from the root of KAPPA_GUESS
    (interpolated) and a point 5 % from it, or None if a step leaves KAPPA_RANGE or
    ``steps`` do not reach tol."""
    lo, hi = KAPPA_RANGE
    k_b = float(np.interp(-nu, -KAPPA_GUESS[1], KAPPA_GUESS[0]))
    k_a = 1.05 * k_b if k_b < 0.95 * hi else 0.95 * k_b
    r_a = nu_of(k_a) - nu
    for _ in range(steps):
        r_b = nu_of(k_b) - nu
        if abs(r_b) < tol:
            return k_b
        if r_b == r_a:
            return None
        k_a, k_b, r_a = k_b, k_b - r_b * (k_b - k_a) / (r_b - r_a), r_b
        if not lo <= k_b <= hi:
            return None
    return None


def _bracketed(nu_of, nu, tol):
    """kappa in KAPPA_RANGE with nu_of(kappa) = nu to tol by Brent's method; InputError
    naming the packing's reachable range if nu lies outside it."""
    from scipy.optimize import brentq

    lo, hi = KAPPA_RANGE
    nu_hi, nu_lo = nu_of(lo), nu_of(hi)
    if not nu_lo <= nu <= nu_hi:
        raise InputError(f"[material] nu = {nu:g}: out of reach of this random packing; "
                         f"reachable {nu_lo:.3f} <= nu <= {nu_hi:.3f} (k_s/k_n from {hi:g} "
                         f"down to {lo:g})")
    # nu falls with kappa; brentq's xtol on kappa from the mean slope gives tol in nu.
    slope = abs(nu_hi - nu_lo) / (hi - lo)
    return brentq(lambda k: nu_of(k) - nu, lo, hi, xtol=tol / (4 * slope), rtol=1e-10)
