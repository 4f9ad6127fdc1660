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

#: det(S^-1 - F) below this share of det(S^-1): the break frees part of the specimen.
MECHANISM = 1e-12


def flexibilities(ref, base, contacts):
    """F_c = U_c^T K_b^-1 U_c of each of ``contacts`` on the committed ``base``, (k, 2, 2) in
    m/N (rows and columns delta_n, delta_s)."""
    k = len(contacts)
    out = np.empty((k, 2, 2))
    p = np.empty((2 * len(base.ids), 2 * k))
    for i, c in enumerate(contacts):
        vn, vs, wn, ws = ref.factors(c)
        own = SparseColumns()
        own.extend([wn, ws])
        for j, v in enumerate((vn, vs)):
            out[i, :, j] = own.dots(ref.k0.scatter(v))
            ref.k0.clear(v)
        if len(base.ids):
            p[:, 2 * i:2 * i + 2] = base.coupling(c)
    out = 0.5 * (out + out.transpose(0, 2, 1))  # symmetric up to round-off
    if base.lu is not None:
        q = base.w[:, None] * sla.lu_solve(base.lu, p)  # W C^-1 P
        for i in range(k):
            cols = slice(2 * i, 2 * i + 2)
            out[i] += p[:, cols].T @ q[:, cols]
    return out


def released_energies(flex, delta_n, delta_s, kn, ks, damage):
    """U_c (J) of breaking each contact alone: delta^T (S^-1 - F)^-1 delta / 2 for
    flexibilities ``flex`` (k, 2, 2), openings (m), stiffnesses (N/m) and damage; inf where
    the break would leave a mechanism, 0 for a contact already broken."""
    out = np.zeros(len(flex))
    for i in range(len(flex)):
        keep = 1.0 - damage[i]
        if not keep > 0.0:
            continue
        s_inv = np.diag([1.0 / (keep * kn[i]), 1.0 / (keep * ks[i])])
        m = s_inv - flex[i]
        if not np.linalg.det(m) > MECHANISM * np.linalg.det(s_inv):
            out[i] = np.inf
            continue
        d = np.array([delta_n[i], delta_s[i]])
        out[i] = 0.5 * float(d @ np.linalg.solve(m, d))
    return out
