"""The energy a bond's complete break would release, from the implicit solver's factors.

Breaking contact c removes its stiffness S_c = (1 - D_c) diag(k_n, k_s) from K. Under the
specimen's constant load the potential then falls by (Clapeyron, Sherman-Morrison-Woodbury)

    U_c = f^T (K'^-1 - K^-1) f / 2 = delta_c^T (S_c^-1 - F_c)^-1 delta_c / 2,

with delta_c = (delta_n, delta_s) the contact's opening at the current equilibrium and
F_c = U_c^T K^-1 U_c its 2 x 2 flexibility, read from the contact's sparse factors on the
committed base like an active contact's (``ActiveUpdate.prepare``): no solve of the whole
field, nothing changed in the solver.
"""

import numpy as np
import scipy.linalg as sla

from demfat.solvers.low_rank import SparseColumns

#: An eigenvalue of S^-1 - F below this share of the largest: the break frees a mode.
MECHANISM = 1e-12
#: A freed mode whose share of the opening delta is below this carries no load (a disc left
#: hanging on one bond, which the solver pins, ``demfat.mechanisms``); above it the break
#: separates a loaded part of the specimen.
UNLOADED = 1e-6


def flexibilities(ref, base, contacts):
    """F_c = U_c^T K_b^-1 U_c of each of ``contacts`` on the committed ``base``, (k, 2, 2) in
    m/N (rows and columns delta_n, delta_s)."""
    k = len(contacts)
    out = np.empty((k, 2, 2))
    p = np.empty((2 * len(base.ids), 2 * k))
    ref.prefetch(contacts)
    for i, c in enumerate(contacts):
        vn, vs, wn, ws = ref.factors(c)
        own = SparseColumns()
        own.extend([wn, ws])
        for j, v in enumerate((vn, vs)):
            out[i, :, j] = own.dots(ref.k0.scatter(v))
            ref.k0.clear(v)
    if len(base.ids):
        for i, rows in enumerate(base.couplings(contacts)):
            p[:, 2 * i:2 * i + 2] = rows
    out = 0.5 * (out + out.transpose(0, 2, 1))  # symmetric up to round-off
    if base.lu is not None:
        q = base.w[:, None] * sla.lu_solve(base.lu, p)  # W C^-1 P
        for i in range(k):
            cols = slice(2 * i, 2 * i + 2)
            out[i] += p[:, cols].T @ q[:, cols]
    return out


def released_energies(flex, delta_n, delta_s, kn, ks, damage):
    """U_c (J) of breaking each contact alone: delta^T (S^-1 - F)^-1 delta / 2 for
    flexibilities ``flex`` (k, 2, 2), openings (m), stiffnesses (N/m) and damage; 0 for a
    contact already broken.

    A break that frees a mode (an eigenvalue of S^-1 - F near 0) is taken as the solver
    takes it: a mode that carries no load (delta has no share along it: a disc left hanging,
    pinned by the solver) releases nothing and is left out; a loaded one (a part of the
    specimen separating) releases without bound, inf."""
    out = np.zeros(len(flex))
    for i in range(len(flex)):
        keep = 1.0 - damage[i]
        if not keep > 0.0:
            continue
        s_inv = np.diag([1.0 / (keep * kn[i]), 1.0 / (keep * ks[i])])
        lam, vec = np.linalg.eigh(s_inv - flex[i])
        d = np.array([delta_n[i], delta_s[i]])
        along = vec.T @ d
        free = lam <= MECHANISM * lam.max()
        if np.any(np.abs(along[free]) > UNLOADED * np.linalg.norm(d)):
            out[i] = np.inf
            continue
        out[i] = 0.5 * float(np.sum(along[~free] ** 2 / lam[~free]))
    return out
