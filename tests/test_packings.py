"""Hexagonal and random packings, Laguerre facets, calibration to E and nu (docs/packings.md)."""

import hashlib
import math

import numpy as np
import pytest

from conftest import rel
from demfat.calibration import (calibrate, check_nu, hex_moduli, hex_stiffness, parallel_bond,
                                uniaxial_test)
from demfat.case import CaseError, parse_case
from demfat.errors import InputError
from demfat.facets import bond_facets, laguerre_edges
from demfat.generators import build_packing
from demfat.hexagonal import hex_packing
from demfat.packing import square_packing
from demfat.random_packing import GAP_TOLERANCE, random_packing

D = 1e-3


def test_square_facets_are_the_diameter():
    """The power diagram of the square lattice gives each bond a facet of length d along its
    tangent, the facets square_packing stores."""
    pk = square_packing(7, 5, D)
    facets = bond_facets(pk.positions, pk.radii, pk.contacts, pk.normals, pk.contact_points,
                         (0, 0, 7 * D, 5 * D))
    np.testing.assert_allclose(facets, pk.facets, atol=1e-15)
    np.testing.assert_allclose(pk.facet_length, D, rtol=1e-12)


def test_hex_lattice_neighbours_arms_and_facets():
    """Interior discs of the hex packing have six bonds at 60 degrees, arms d/2 and facets
    d/sqrt(3) centred on the contact point."""
    pk = hex_packing(0.02, 0.02, D)
    count = np.bincount(pk.contacts.ravel(), minlength=pk.n_particles)
    pos = pk.positions
    interior = ((pos[:, 0] > 2 * D) & (pos[:, 0] < 0.018) & (pos[:, 1] > 2 * D)
                & (pos[:, 1] < 0.018))
    assert (count[interior] == 6).all()
    np.testing.assert_allclose(pk.arms, D / 2, rtol=1e-12)
    angle = np.degrees(np.arctan2(pk.normals[:, 1], pk.normals[:, 0]))
    assert set(np.round(angle).astype(int)) == {0, 60, 120}
    inner = interior[pk.contacts].all(axis=1)
    np.testing.assert_allclose(pk.facet_length[inner], D / math.sqrt(3), rtol=1e-9)
    middle = pk.facets[inner].mean(axis=1)
    np.testing.assert_allclose(middle, pk.contact_points[inner], atol=1e-12)


def test_power_diagram_against_brute_force():
    """Each cell edge of unequal discs lies on the radical line of its two discs, normal to
    their centre line, where no other disc has a smaller power; interior cells close."""
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 1, (400, 2))
    r = rng.uniform(0.005, 0.02, 400)
    pairs, ends = laguerre_edges(x, r, (0, 0, 1, 1))
    mid = ends.mean(axis=1)
    power = ((mid[:, None, :] - x[None]) ** 2).sum(-1) - r**2
    own = power[np.arange(len(pairs)), pairs[:, 0]]
    assert np.allclose(own, power[np.arange(len(pairs)), pairs[:, 1]], atol=1e-12)
    assert (power.min(axis=1) >= own - 1e-12).all()
    edge = ends[:, 1] - ends[:, 0]
    length = np.linalg.norm(edge, axis=1)
    n = x[pairs[:, 1]] - x[pairs[:, 0]]
    n /= np.linalg.norm(n, axis=1)[:, None]
    assert np.abs((edge * n).sum(1)).max() < 1e-12
    closure = np.zeros_like(x)
    np.add.at(closure, pairs[:, 0], length[:, None] * n)
    np.add.at(closure, pairs[:, 1], -length[:, None] * n)
    inner = (x.min(1) > 0.15) & (x.max(1) < 0.85)
    assert np.abs(closure[inner]).max() < 1e-12 * length.mean()


@pytest.fixture(scope="module")
def sample():
    return random_packing(0.04, 0.04, D, 1.5, 11)


def test_random_packing_is_dense_bonded_and_rigid(sample):
    """Packing fraction >= 0.80, radii within d_max/d_min = 1.5 about the mean, bonds only
    below the gap tolerance, every disc with two or more bonds, one connected piece, arms
    meeting at the radical point, and the facets of interior discs closing their cells."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pk, stats = sample
    assert stats.packing_fraction >= 0.80
    r_min, r_max = 2 * D / 2 / 2.5, 1.5 * 2 * D / 2 / 2.5
    assert pk.radii.min() >= r_min and pk.radii.max() <= r_max
    assert rel(pk.radii.mean(), D / 2) < 0.02
    p, q = pk.contacts.T
    length = np.linalg.norm(pk.positions[q] - pk.positions[p], axis=1)
    assert (length - pk.radii[p] - pk.radii[q]).max() < GAP_TOLERANCE * D * (1 + 1e-6)
    assert np.bincount(pk.contacts.ravel(), minlength=pk.n_particles).min() >= 2
    graph = coo_matrix((np.ones(pk.n_contacts), (p, q)), shape=(pk.n_particles,) * 2)
    assert connected_components(graph, directed=False)[0] == 1
    np.testing.assert_allclose(pk.arms.sum(1), length, rtol=1e-12)
    power_p = pk.arms[:, 0] ** 2 - pk.radii[p] ** 2
    np.testing.assert_allclose(power_p, pk.arms[:, 1] ** 2 - pk.radii[q] ** 2,
                               atol=1e-12 * D**2)
    assert stats.n_bonds == pk.n_contacts and stats.coordination > 4
    pairs, ends = laguerre_edges(pk.positions, pk.radii, (0, 0, 0.04, 0.04))
    n = pk.positions[pairs[:, 1]] - pk.positions[pairs[:, 0]]
    n /= np.linalg.norm(n, axis=1)[:, None]
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1)[:, None]
    closure = np.zeros_like(pk.positions)
    np.add.at(closure, pairs[:, 0], length * n)
    np.add.at(closure, pairs[:, 1], -length * n)
    inner = (pk.positions.min(1) > 3 * D) & (pk.positions.max(1) < 0.037)
    assert np.abs(closure[inner]).max() < 1e-12 * D


#: sha256 of positions, radii, contacts, normals, arms, facets of random_packing(0.02, 0.02,
#: 1e-3, 1.5, seed=7), as generated on x86-64 Linux, numpy 2.4, numba 0.68, scipy 1.17.
CHECKSUM = "a6a3f5f93a4914b6d7d6b3fe8b8720ee32ac5c6191f3ea22a9ac19ce2f89c976"


def _digest(pk):
    h = hashlib.sha256()
    for a in (pk.positions, pk.radii, pk.contacts, pk.normals, pk.arms, pk.facets):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_same_seed_same_packing_bit_for_bit():
    """One seed gives identical arrays twice and the stored checksum (another machine or
    library version that changes one bit fails here); another seed differs."""
    first, _ = random_packing(0.02, 0.02, D, 1.5, 7)
    second, _ = random_packing(0.02, 0.02, D, 1.5, 7)
    for name in ("positions", "radii", "contacts", "normals", "arms", "facets"):
        assert np.array_equal(getattr(first, name), getattr(second, name)), name
    assert _digest(first) == CHECKSUM
    assert _digest(random_packing(0.02, 0.02, D, 1.5, 8)[0]) != CHECKSUM


def test_hex_closed_form_round_trip():
    """hex_stiffness inverts hex_moduli (docs/packings.md); nu = 0 gives k_s = k_n."""
    for nu in (0.0, 0.1, 0.2, 0.3):
        kn, ks = hex_stiffness(10e9, nu, 0.5)
        E, nu_back = hex_moduli(kn, ks, 0.5)
        assert rel(E, 10e9) < 1e-14 and abs(nu_back - nu) < 1e-14
    kn, ks = hex_stiffness(10e9, 0.0, 1.0)
    assert rel(ks, kn) < 1e-15


def _hex_plate(n):
    width = n * D
    height = round(1.85 * n) * D * math.sqrt(3) / 2 + D
    return hex_packing(width, height, D)


@pytest.fixture(scope="module")
def hex_plate():
    return _hex_plate(60)


@pytest.mark.parametrize("nu", [0.0, 0.2, 0.3])
def test_hex_plate_reaches_targets(hex_plate, nu):
    """Calibrated hex plate, 60 discs wide: E and nu of the virtual uniaxial tests (central
    box) against the targets. Measured: E within 0.08 %, nu within 5e-5."""
    pk = hex_plate
    cal = calibrate(pk, "hex", 1.0, 10e9, nu)
    E, nu_model = uniaxial_test(pk, cal.kn, cal.ks, 1.0)
    assert rel(E, 10e9) < 2.4e-3 and abs(nu_model - nu) < 1.5e-4
    assert rel(cal.E_model, 10e9) < 1e-14 and cal.targeted


@pytest.fixture(scope="module")
def wide_hex_plate():
    return _hex_plate(200)


@pytest.mark.slow
@pytest.mark.parametrize("nu", [0.0, 0.2, 0.3])
def test_hex_plate_200_wide_reaches_targets(wide_hex_plate, nu):
    """The same on a plate 200 discs wide (74,015 discs), within 0.5 % / 0.005. Measured:
    E -0.078 / -0.099 / -0.121 %, nu -3e-5 / +2.5e-4 / +4.5e-4."""
    pk = wide_hex_plate
    cal = calibrate(pk, "hex", 1.0, 10e9, nu)
    E, nu_model = uniaxial_test(pk, cal.kn, cal.ks, 1.0)
    assert rel(E, 10e9) < 5e-3 and abs(nu_model - nu) < 5e-3


def test_reachable_poisson_ratios():
    """nu = 1/3 (k_s = 0, a mechanism) and nu < 0 are refused for hex, nu != 0 for square."""
    for kind, nu in (("hex", 1 / 3), ("hex", -0.1), ("square", 0.2)):
        with pytest.raises(InputError, match="reachable"):
            check_nu(kind, nu)
    check_nu("hex", 0.333)


def test_parallel_bond_form():
    """k_n = E_c t 2 min(r) / (r_p + r_q), k_s = kappa k_n (Potyondy & Cundall 2004);
    square: k_n = E t."""
    pk, _ = random_packing(0.01, 0.01, D, 2.0, 1)
    kn, ks = parallel_bond(pk, 5e9, 0.4, 0.02)
    r = pk.radii[pk.contacts]
    np.testing.assert_allclose(kn, 5e9 * 0.02 * 2 * r.min(1) / r.sum(1), rtol=1e-15)
    np.testing.assert_allclose(ks, 0.4 * kn, rtol=1e-15)
    sq = square_packing(3, 3, D)
    np.testing.assert_allclose(parallel_bond(sq, 7e9, 1.0, 0.1)[0], 7e8, rtol=1e-15)


def test_virtual_test_of_a_mechanism_is_refused():
    """The virtual test's factorisation (SuperLU, symmetric mode) of a packing
    whose bonds have no shear stiffness (k_s = 0: each disc free to turn) ends in
    SingularStiffness, not in a solution."""
    from demfat.calibration import uniaxial_test
    from demfat.errors import SingularStiffness

    pk, _ = random_packing(0.01, 0.01, D, 1.5, 1)
    kn, _ = parallel_bond(pk, 1e10, 0.5, 1.0)
    with pytest.raises(SingularStiffness, match="mechanism"):
        uniaxial_test(pk, kn, np.zeros_like(kn), 1.0)
    assert uniaxial_test(pk, kn, 0.5 * kn, 1.0)[0] > 0  # the same packing, k_s > 0


@pytest.mark.slow
def test_random_calibration_transfers_to_a_larger_packing():
    """Targets E = 10 GPa, nu = 0.2 met by the fit to the six reference samples and checked on
    larger packings of other seeds (300 x 300 mean diameters, 92,488 discs, seed 7; 250 x 250,
    64,159 discs, seed 8). Measured: E -0.27 % and -0.25 %, nu -0.0019 and +0.0024; the
    bounds are the targets' 0.5 % and 0.005 (benchmarks/calibration.py)."""
    small, _ = random_packing(0.01, 0.01, D, 1.5, 0)
    cal = calibrate(small, "random", 1.0, 10e9, 0.2, statistics=(1.5, 0.15))
    assert rel(cal.E_model, 10e9) < 1e-12 and abs(cal.nu_model - 0.2) < 1e-4
    for side, seed in ((0.3, 7), (0.25, 8)):
        other, _ = random_packing(side, side, D, 1.5, seed)
        E, nu = uniaxial_test(other, *parallel_bond(other, cal.E_c, cal.kappa, 1.0), 1.0)
        assert rel(E, 10e9) < 5e-3 and abs(nu - 0.2) < 5e-3


def test_explicit_stiffnesses_are_reported_not_targeted():
    """Explicit k_n, k_s: the hex plate's E and nu follow from the closed form, untargeted."""
    pk = hex_packing(0.01, 0.01, D)
    cal = calibrate(pk, "hex", 1.0, 10e9, kn=6e9, ks=2e9)
    assert not cal.targeted and rel(cal.kn[0], 6e9) < 1e-15 and rel(cal.ks[0], 2e9) < 1e-15
    E, nu = hex_moduli(6e9, 2e9, 1.0)
    assert cal.E_model == E and cal.nu_model == nu


def test_build_packing_from_case():
    """build_packing follows [packing]; the stats count what the packing holds."""
    text = CASE.format(packing='kind = "random"\ndiameter = 0.001\nseed = 3',
                       material="E = 1e10\nnu = 0.2")
    case = parse_case(text, "c.toml")
    pk, stats = build_packing(case.packing, 0.02, 0.03)
    assert stats.kind == "random" and stats.n_particles == pk.n_particles
    assert stats.n_bonds == pk.n_contacts and stats.seed == 3
    pk, stats = build_packing(parse_case(CASE.format(packing='kind = "hex"\ndiameter = 0.001',
                                                     material="E = 1e10\nnu = 0.1"),
                                         "c.toml").packing, 0.02, 0.03)
    assert rel(stats.packing_fraction, math.pi / math.sqrt(12)) < 1e-12
    assert stats.coordination > 5.5


CASE = """schema_version = 1
[case]
name = "p"
[specimen]
kind = "plate"
width = 0.02
height = 0.03
thickness = 1.0
crack_length = 0.004
[packing]
{packing}
[material]
{material}
[paris]
C = 1e-10
M = 2.0
[loading]
sigma = 1e6
"""


@pytest.mark.parametrize("packing, material, message", [
    ('kind = "hex"\ndiameter = 0.001', "E = 1e10\nnu = 0.3333333333333333",
     r"\[material\] nu = 0.333333: out of reach of a hex packing; reachable 0 <= nu < 1/3"),
    ('kind = "hex"\ndiameter = 0.001', "E = 1e10", r"\[material\] nu: missing"),
    ('kind = "square"\ndiameter = 0.001', "E = 1e10\nnu = 0.2", r"\[material\] nu = 0.2: .*reachable nu = 0 only"),
    ('kind = "random"\ndiameter = 0.001\nsize_ratio = 0.9', "E = 1e10\nnu = 0.2",
     r"\[packing\] size_ratio: expected a value >= 1"),
    ('kind = "random"\ndiameter = 0.001\nseed = 1.5', "E = 1e10\nnu = 0.2",
     r"\[packing\] seed: expected an integer"),
    ('kind = "square"\ndiameter = 0.001\nseed = 2', "E = 1e10",
     r"\[packing\] seed: a key of kind = 'random' only"),
    ('kind = "random"\ndiameter = 0.001', "E = 1e10\nnu = 0.2\nkn = 1e10",
     r"\[material\] nu: not with kn/ks"),
])
def test_bad_packing_input(packing, material, message):
    """Packing and calibration input errors: one line naming the file and key."""
    with pytest.raises(CaseError, match=r"^c\.toml: " + message):
        parse_case(CASE.format(packing=packing, material=material), "c.toml")


def test_random_case_geometry_need_not_be_whole_diameters():
    """A hex or random plate needs no whole number of diameters; the square one does."""
    parse_case(CASE.format(packing='kind = "random"\ndiameter = 0.0013', material="E = 1e10\n"
                           "nu = 0.2"), "c.toml")
    with pytest.raises(CaseError, match="whole number"):
        parse_case(CASE.format(packing='kind = "square"\ndiameter = 0.0013',
                               material="E = 1e10"), "c.toml")


@pytest.mark.parametrize("packing, material", [
    ('kind = "random"\ndiameter = 0.001\nseed = 3', "E = 1e10\nnu = 0.2"),
    ('kind = "hex"\ndiameter = 0.001', "E = 1e10\nkn = 5e9"),
    ('kind = "square"\ndiameter = 0.001', "E = 1e10"),
])
def test_resolved_case_reads_back(packing, material):
    """The resolved case (defaults filled in) parses to the same case: no random-only key for
    a lattice, no nu beside the square's filled-in kn, ks."""
    case = parse_case(CASE.format(packing=packing, material=material), "c.toml")
    again = parse_case(case.resolved_toml(), "resolved.toml")
    assert again.resolved() == case.resolved()


def test_square_case_with_explicit_nu_reads_back():
    """A square case that states nu = 0 resolves to a case that parses again (the resolved
    case writes k_n, k_s, and nu with them would be refused)."""
    from conftest import CASES
    from demfat.case import parse_case

    text = (CASES / "smoke.toml").read_text().replace("[material]", "[material]\nnu = 0.0")
    case = parse_case(text, "smoke-nu.toml")
    again = parse_case(case.resolved_toml(), "resolved.toml")
    assert again.kn == case.kn and again.ks == case.ks
