"""The core on a packing it knows only by its arrays: a hexagonal plate built here from the
particle positions alone (neighbours from a k-d tree), beside the square one."""

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import PLATE, StepByStep
from demfat.cracks import extension_length, segment_crack
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.packing import Packing, square_packing
from demfat.simulation import intact_delta_bar
from demfat.solvers.implicit import ImplicitSolver
from demfat.specimen import outline, plate


def hex_packing(n_cols, n_rows, d):
    """Triangular lattice of equal discs (rows along x, odd rows shifted by d/2): contacts
    between centres one diameter apart; each facet, the edge two hexagonal Voronoi cells
    share, is d / sqrt(3) long, centred on the contact point along the tangent."""
    i, j = np.meshgrid(np.arange(n_cols), np.arange(n_rows))
    x = (i + 0.5 * (j % 2) + 0.5) * d
    y = j * d * math.sqrt(3) / 2 + 0.5 * d
    positions = np.column_stack([x.ravel(), y.ravel()])
    contacts = cKDTree(positions).query_pairs(1.001 * d, output_type="ndarray")
    contacts = contacts[np.lexsort(contacts.T[::-1])].astype(np.int64)
    branch = positions[contacts[:, 1]] - positions[contacts[:, 0]]
    normals = branch / np.linalg.norm(branch, axis=1)[:, None]
    arms = np.full((len(contacts), 2), d / 2)
    mid = positions[contacts[:, 0]] + normals * (d / 2)
    half = (d / (2 * math.sqrt(3))) * np.column_stack([-normals[:, 1], normals[:, 0]])
    facets = np.stack([mid - half, mid + half], axis=1)
    return Packing(positions, np.full(len(positions), d / 2), contacts, normals, arms, facets)


def _plate_on(packing, crack_length):
    x0, y0, x1, y1 = outline(packing)
    return plate(packing, x1 - x0, y1 - y0, PLATE["thickness"], crack_length, PLATE["sigma"],
                 PLATE["kn"], PLATE["ks"])


def test_hex_crack_length_is_its_projection():
    """A straight crack along the rows of a hex packing crosses bonds at +-60 degrees whose
    facets (d / sqrt 3) project on it to d / 2 each. From the edge, the first half diameter
    holds no bond; the crack of 10 d then breaks 19 bonds and reaches a0 = d/2 + 19 d/2 =
    10 d, where the raw facet lengths would add up to (2 / sqrt 3) 9.5 d."""
    d = 2e-3
    pk = hex_packing(30, 20, d)
    crack = segment_crack(pk, (0.0, outline(pk)[3] / 2), (10 * d, outline(pk)[3] / 2))
    assert len(crack.broken) == 19
    assert crack.a0 == pytest.approx(10 * d, rel=1e-12)
    assert pk.facet_length[crack.broken].sum() == pytest.approx(19 * d / math.sqrt(3))
    assert extension_length(pk, [crack.tip], crack.direction)[0] == pytest.approx(d / 2)


def test_square_extension_length_is_d(plate_factory):
    """On the square lattice a bond across the crack line extends the crack by exactly d,
    so a0 is n d to the last bit (the histories of the paper's plates do not change)."""
    sp = plate_factory(2e-3)
    assert np.array_equal(sp.a0, [6 * 2e-3, 6 * 2e-3])
    broken = np.flatnonzero(sp.damage0)
    assert np.all(extension_length(sp.packing, broken, (1.0, 0.0)) == 2e-3)


def test_hex_plate_loads_and_constraints():
    """The plate's geometric selections on a hex packing: the top and bottom layers carry
    sigma 2b w each way with no couple (odd and even rows are shifted by d/2), the three
    rigid-body constraints then carry no reaction (no zero-energy rotation mode with
    k_s > 0), and the intact plate's modulus converges, at first order in d/W, to the hex
    closed form E = 2 sqrt(3) k_n (k_n + k_s) / [t (3 k_n + k_s)] (docs/packings.md; k_s = k_n:
    nu = 0, E = sqrt(3) k_n / t). Measured: -2.70 % at 40 and -1.31 % at 80 particles wide,
    extrapolated +0.09 %."""
    deviation = []
    for n_cols in (40, 80):
        sp = _plate_on(hex_packing(n_cols, n_cols + 6, 2e-3), 1e-9)
        load = sp.load[:, 1]
        assert load[load > 0].sum() == pytest.approx(sp.total_load, rel=1e-12)
        assert load.sum() == pytest.approx(0.0, abs=1e-9 * sp.total_load)
        assert len(sp.constraints) == 3
        solver = ImplicitSolver.for_specimen(dataclass_intact(sp))
        assert np.abs(solver.reactions()).max() < 1e-9 * sp.total_load
        top, bottom = sp.measure[:, 1] > 0, sp.measure[:, 1] < 0
        pos = sp.packing.positions
        gauge = pos[top, 1].mean() - pos[bottom, 1].mean()
        modulus = PLATE["sigma"] * gauge / solver.delta_bar()
        deviation.append(modulus / (math.sqrt(3) * PLATE["kn"] / PLATE["thickness"]) - 1)
    assert 1.7 < deviation[0] / deviation[1] < 2.4  # first order
    assert abs(2 * deviation[1] - deviation[0]) < 0.003


def dataclass_intact(sp):
    import dataclasses

    return dataclasses.replace(sp, damage0=np.zeros_like(sp.damage0))


@pytest.mark.parametrize("kind", ["square", "hex"])
def test_compiled_and_step_by_step_paths_agree(kind):
    """The paper scheme's compiled steps and its step-by-step path share one implementation
    (damage.paper_step and the stepping kernels): on a square and on a hex packing both give
    the same rows to round-off, the same crack paths and stop."""
    d = 4e-3
    packing = square_packing(25, 30, d) if kind == "square" else hex_packing(24, 30, d)
    sp = _plate_on(packing, 3 * d)
    settings = FatigueSettings(10e9, 1e-12, 1.25, 1.0, dD_max=0.02, scheme="paper",
                               step_control="fixed", a_rel_max=0.5)
    out = {}
    for name, solver in (("fast", ImplicitSolver.for_specimen(sp)),
                         ("slow", StepByStep(ImplicitSolver.for_specimen(sp)))):
        rows = []
        outcome = run_fatigue(sp, solver, settings, intact_delta_bar(solver, sp),
                              on_records=rows.append, chunk=150)
        out[name] = outcome, {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    (fast, hf), (slow, hs) = out["fast"], out["slow"]
    assert fast.stop_reason == slow.stop_reason and fast.steps == slow.steps > 100
    assert fast.crack_paths == slow.crack_paths and len(fast.crack_paths[0]) >= 3
    for k in hs:
        if k in ("tip_contact", "sweeps"):
            assert np.array_equal(hf[k], hs[k]), k
        else:  # the same arithmetic; the tips' displacements by two routes (measured 4e-16)
            np.testing.assert_allclose(hf[k], hs[k], rtol=2e-15, atol=0, err_msg=k)


def test_unequal_discs_use_their_arms():
    """Discs of radii 1 and 3 mm, bonded at their touching point (arms l_p = 1, l_q = 3 mm):
    the solvers' kinematics (stiffness rows in phi = r theta) and the tip kinematics (on
    theta) both give delta_s = (u_q - u_p) . t - (l_p theta_p + l_q theta_q) (Eq. 1)."""
    from demfat.contact import contact_b_vectors, contact_displacements

    r = np.array([1e-3, 3e-3])
    pk = Packing(np.array([[0.0, 0.0], [4e-3, 0.0]]), r, np.array([[0, 1]]),
                 np.array([[1.0, 0.0]]), np.array([[1e-3, 3e-3]]),
                 np.array([[[1e-3, -1e-3], [1e-3, 1e-3]]]))
    u = np.array([[1e-6, 2e-6, 0.01], [4e-6, -3e-6, -0.02]])  # u_x, u_y, theta
    expected_s = (-3e-6 - 2e-6) - (1e-3 * 0.01 + 3e-3 * -0.02)
    dn, ds = contact_displacements(u, pk.contacts, pk.normals, pk.arms, np.array([0]))
    assert dn[0] == pytest.approx(3e-6) and ds[0] == pytest.approx(expected_s)
    dofs, bn, bs = contact_b_vectors(pk.contacts, pk.normals, pk.arms, r, np.array([0]))
    x = np.column_stack([u[:, :2], u[:, 2] * r]).ravel()  # phi = r theta
    assert bs[0] @ x[dofs[0]] == pytest.approx(expected_s)
    assert pk.facet_length[0] == pytest.approx(2e-3)


def test_hex_lattice_g_matches_lefm_per_projected_length():
    """The DENT plate (2b = 100 mm, a0 = 12 mm) on a hex packing, d = 2 mm, k_s = k_n
    (nu = 0, E = sqrt(3) k_n / t): breaking the bonds across mid-height one pair at a time,
    G per unit l_c (the facet projected on the crack) is K^2/E of Eq. 17 within 5 % for
    0.28 <= a/b <= 0.78. Measured 0.973-1.023; per unit raw facet length it would be
    sqrt(3)/2 of that (docs/packings.md measured 0.953-0.992 at nu = 0.2)."""
    from conftest import crack_line
    from demfat.compliance import break_sequence
    from demfat.theory import plate_k

    d = 2e-3
    sp = _plate_on(hex_packing(50, 92, d), 0.012)
    b, n0 = sp.ref_length, int(sp.damage0.sum()) // 2
    assert np.allclose(sp.a0, 0.012, rtol=1e-12)  # half a d without a bond, then 11 bonds
    paths = [crack_line(sp, k)[n0:int(0.8 * b / (d / 2))] for k in range(2)]
    cc = break_sequence(ImplicitSolver.for_specimen(sp), sp, paths)
    modulus = math.sqrt(3) * PLATE["kn"] / PLATE["thickness"]
    ratio = cc.g / (plate_k(cc.a_mid, b, PLATE["sigma"]) ** 2 / modulus)
    window = (cc.a_mid / b >= 0.28) & (cc.a_mid / b <= 0.78)
    assert window.sum() >= 24 and np.all(cc.length == pytest.approx(d / 2))
    assert np.all(np.abs(ratio[window] - 1) < 0.05), ratio[window]
