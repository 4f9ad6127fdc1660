"""Loading spectra without the lattice: rate factors, block bookkeeping, the block-by-block
LEFM integration, rainflow counting of a history, and the case keys."""

import math

import numpy as np
import pytest

from conftest import CASES
from demfat.case import CaseError, load_case, parse_case
from demfat.errors import InputError
from demfat.loadhistory import count_cycles, read_history_csv
from demfat.spectrum import Spectrum
from demfat.theory import beam_theory, plate_k, plate_theory

SMOKE = (CASES / "smoke.toml").read_text()
M = 1.25
PLATE = dict(b=0.05, h=0.16, sigma=1e6, modulus=10e9, a0=0.012, a_end=0.045, paris_c=1e-12,
             paris_m=M)


def _loading(extra):
    return parse_case(SMOKE.replace("sigma = 1e6", "sigma = 1e6\n" + extra), "case.toml")


@pytest.mark.parametrize("ratio", [0.0, 0.1, 0.5, 0.9])
def test_effective_range_is_one_minus_r_not_g_max_minus_g_min(ratio):
    """dK = (1 - R) K_max, so with M = 2 the rate factor is dG_eff / G_max = (1 - R)^2, not
    (G_max - G_min) / G_max = 1 - R^2 (docs/spectra.md)."""
    phi = Spectrum.constant(ratio, 2.0).rate_factor[0]
    assert phi == pytest.approx((1 - ratio) ** 2, rel=1e-15)
    if ratio > 0:
        assert abs(phi - (1 - ratio**2)) > 0.1 * ratio


def test_walker_and_negative_ratio():
    """Walker: g = (1 - R)^gamma; R < 0: g = 1 (crack closed) unless the compressive part is
    counted, then g = (1 - R)^gamma."""
    walker = Spectrum.constant(0.5, M, walker_gamma=0.6)
    assert walker.rate_factor[0] == pytest.approx(0.5 ** (M * 0.6), rel=1e-15)
    closed = Spectrum(np.ones(2), np.ones(2), np.array([-1.0, -0.5]), M)
    np.testing.assert_array_equal(closed.range_factor, [1.0, 1.0])
    counted = Spectrum(np.ones(2), np.ones(2), np.array([-1.0, -0.5]), M, walker_gamma=0.5,
                       count_compression=True)
    np.testing.assert_allclose(counted.range_factor, [2**0.5, 1.5**0.5], rtol=1e-15)


def test_block_boundaries():
    """Blocks of 10 and 10 cycles: boundaries at 10, 20, 30 ...; a count within round-off
    of a boundary is at it; one block until failure has none; a finite repeat ends."""
    sp = Spectrum(np.array([10.0, 10.0]), np.array([1.0, 0.7]), np.zeros(2), M)
    assert [sp.next_boundary(n) for n in (0, 5, 10, 19.5, 20, 35)] == [10, 10, 20, 20, 30, 40]
    assert sp.block_at(10 - 1e-12) == 1 and sp.next_boundary(10 - 1e-12) == 20
    assert [sp.block_at(n) for n in (0, 9.9, 10, 20, 1e6 + 15)] == [0, 0, 1, 0, 1]
    assert Spectrum.constant(0.3, M).next_boundary(123.4) == math.inf
    short = Spectrum(np.array([10.0, 10.0]), np.ones(2), np.zeros(2), M, repeat=3)
    assert short.end == 60 and short.next_boundary(55) == 60


def test_equivalent_level():
    """s_eq = (sum n s^M / sum n)^(1/M) (docs/spectra.md), written out for two blocks."""
    sp = Spectrum(np.array([10.0, 30.0]), np.array([1.0, 0.7]), np.zeros(2), M)
    assert sp.equivalent_level == pytest.approx(((10 + 30 * 0.7**M) / 40) ** (1 / M), 1e-15)


def _brute_cycles(sp, psi_targets, onset):
    """Cycle by cycle: psi += phi_i per cycle of block i when psi >= onset_i at its start."""
    out, psi, n, t = [], 0.0, 0.0, 0
    targets = list(psi_targets)
    while t < len(targets):
        for i, (cycles, phi) in enumerate(zip(sp.cycles, sp.rate_factor)):
            grows = phi > 0 and psi >= onset[i]
            for _ in range(int(cycles)):
                step = phi if grows else 0.0
                while t < len(targets) and psi + step >= targets[t] and step > 0:
                    out.append(n + (targets[t] - psi) / phi)
                    t += 1
                psi, n = psi + step, n + 1
    return np.array(out)


def test_cycles_to_against_cycle_by_cycle():
    """The bulk-pass integration equals a cycle-by-cycle count, with a block that starts to
    grow only after psi = 40 (a threshold) and one that never grows."""
    sp = Spectrum(np.array([3.0, 5.0, 2.0]), np.array([1.0, 0.6, 0.8]), np.zeros(3), 2.0)
    onset = np.array([-np.inf, 40.0, np.inf])
    psi = np.linspace(0.5, 300.0, 97)
    np.testing.assert_allclose(sp.cycles_to(psi, onset), _brute_cycles(sp, psi, onset),
                               rtol=1e-12)


@pytest.mark.parametrize("ratio, gamma", [(0.1, None), (0.5, None), (0.5, 0.6)])
def test_theory_constant_ratio_factor(ratio, gamma):
    """LEFM under constant R: N(a) - N0 is (1 - R)^(-M gamma) times that of R = 0, plate and
    beam (docs/spectra.md)."""
    g = 1.0 if gamma is None else gamma
    sp = Spectrum.constant(ratio, M, walker_gamma=g)
    base, run = plate_theory(**PLATE), plate_theory(**PLATE, spectrum=sp)
    np.testing.assert_allclose(run.n_cycles, base.n_cycles * (1 - ratio) ** (-M * g),
                               rtol=1e-12)
    beam = dict(depth=0.152, span=0.38, thickness=0.0381, force=4147.4, modulus=27.12e9,
                a0=0.0323, a_end=0.12, paris_c=1e-5, paris_m=9.27, delta_bar_uncracked=1e-5,
                k_ref=1e6, n_start=10.0)
    sp = Spectrum.constant(ratio, 9.27, walker_gamma=g)
    base, run = beam_theory(**beam), beam_theory(**beam, spectrum=sp)
    np.testing.assert_allclose(run.n_cycles - 10, (base.n_cycles - 10) * (1 - ratio) ** (
        -9.27 * g), rtol=1e-12)


def test_theory_blocks_match_equivalent_amplitude():
    """Two-level blocks (10 at 1.0, 10 at 0.7) against the 0 -> s_eq sigma cycle: the blocks
    are short against the life (4000 cycles), so N agrees to a block's share, < 0.05 %."""
    sp = Spectrum(np.array([10.0, 10.0]), np.array([1.0, 0.7]), np.zeros(2), M)
    blocks = plate_theory(**PLATE, spectrum=sp)
    eq = plate_theory(**dict(PLATE, sigma=1e6 * sp.equivalent_level))
    for x in (0.5, 0.8):
        assert abs(blocks.n_at(x) / eq.n_at(x) - 1) < 5e-4


def test_theory_threshold_and_toughness():
    """Below dK_th at a0 in every block: the theory stays at a0, N = 0 (arrest). K_c: the
    curve ends where K_max reaches it."""
    k0 = float(plate_k(0.012, 0.05, 1e6))
    arrest = plate_theory(**PLATE, spectrum=Spectrum.constant(0.0, M, threshold=1.01 * k0))
    assert list(arrest.a) == [0.012] and list(arrest.n_cycles) == [0.0]
    brittle = Spectrum.constant(0.0, M, toughness=2 * k0)
    th = plate_theory(**PLATE, spectrum=brittle)
    assert plate_k(th.a[-1], 0.05, 1e6) < 2 * k0 <= plate_k(th.a[-1] + 1e-5, 0.05, 1e6)


def test_rainflow_count_equals_the_library():
    """10^4 random points: the blocks hold every cycle rainflow counts (total, and the
    count-weighted sums of range and mean), in 16 x 16 range-mean classes at most."""
    import rainflow

    load = np.random.default_rng(7).uniform(0.0, 1e6, 10_000)
    count = count_cycles(load)
    lib = rainflow.count_cycles(load)
    cycles = list(rainflow.extract_cycles(load))
    assert count.cycles.sum() == pytest.approx(sum(n for _, n in lib), rel=1e-12)
    assert np.sum(count.cycles * count.range) == pytest.approx(sum(r * n for r, n in lib), 1e-12)
    assert np.sum(count.cycles * count.mean) == pytest.approx(
        sum(c[1] * c[2] for c in cycles), rel=1e-12)
    assert count.extracted == len(cycles) and len(count.cycles) <= 256
    np.testing.assert_allclose(count.ratio, (count.mean - count.range / 2) / count.peak)


@pytest.mark.parametrize("text, message", [
    ("time, load\n0, 1\n1, 2\n", r"2 point\(s\); a load history needs at least 3"),
    ("time, load\n0, 1\n1, 2\n1, 3\n", r"line 4: time 1 does not increase"),
    ("time, load\n0, 1\n1, x\n2, 3\n", r"line 3: expected two numbers time, load"),
    ("0, 1, 5\n1, 2, 5\n2, 3, 5\n", r"line 1: expected two columns time, load"),
])
def test_bad_history_csv(tmp_path, text, message):
    """A CSV that is not two numeric columns, with time not increasing, or with fewer than 3
    points: one InputError naming the file and the line."""
    path = tmp_path / "h.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=rf"h\.csv: {message}"):
        read_history_csv(path)


@pytest.mark.parametrize("extra, message", [
    ("R = 1.0", r"\[loading\] R: expected a value < 1"),
    ("R = -inf", r"\[loading\] R: expected a finite number"),
    ("R = nan", r"\[loading\] R: expected a finite number"),
    ("walker_gamma = 1.5", r"\[loading\] walker_gamma: expected a value <= 1"),
    ("repeat = 0", r"\[loading\] repeat: expected a positive integer or 'until failure'"),
    ("block = []", r"\[\[loading.block\]\]: empty spectrum"),
    ("[[loading.block]]\ncycles = -10\nmax = 1e6", r"\[loading.block #1\] cycles: expected a "
                                                   r"value > 0"),
    ("[[loading.block]]\ncycles = 2.5\nmax = 1e6", r"\[loading.block #1\] cycles: expected an "
                                                   r"integer"),
    ("[[loading.block]]\ncycles = 2\nmax = 1e6\nR = 1.2", r"\[loading.block #1\] R: expected a "
                                                          r"value < 1"),
    ('history = "h.csv"\nR = 0.2', r"\[loading\] R = 0.2: a history gives each counted cycle"),
])
def test_bad_loading_keys(extra, message):
    """Bad spectrum keys: one CaseError naming the file and the key."""
    with pytest.raises(CaseError, match=rf"^case\.toml: {message}"):
        _loading(extra)


@pytest.mark.parametrize("extra, message", [
    ("dK_th = -1.0", r"\[paris\] dK_th: expected a value >= 0"),
    ("dK_th = 2e5\nK_c = 2e5", r"\[paris\] K_c = 200000 Pa m\^0.5 must exceed dK_th"),
])
def test_bad_threshold_keys(extra, message):
    with pytest.raises(CaseError, match=rf"^case\.toml: {message}"):
        parse_case(SMOKE.replace("M = 1.25", "M = 1.25\n" + extra), "case.toml")


def test_case_spectrum_and_resolved_round_trip():
    """Blocks take [loading] R unless they give their own; the resolved case parses back to
    the same spectrum; the default loading has none."""
    case = _loading("R = 0.2\n[[loading.block]]\ncycles = 10\nmax = 1e6\n"
                    "[[loading.block]]\ncycles = 5\nmax = 0.5e6\nR = 0.0")
    sp = case.spectrum
    np.testing.assert_array_equal(sp.ratio, [0.2, 0.0])
    np.testing.assert_array_equal(sp.level, [1.0, 0.5])
    again = parse_case(case.resolved_toml(), "resolved").spectrum
    for key, value in sp.as_dict().items():
        np.testing.assert_array_equal(getattr(again, key), value)
    assert parse_case(SMOKE).spectrum is None


def test_history_case_reads_its_csv():
    """cases/beam_history.toml: the history, relative to the case file, counted into blocks of
    force levels over F; the resolved case names it by an absolute path."""
    case = load_case(CASES / "beam_history.toml")
    sp = case.spectrum
    _, load = read_history_csv(CASES / "beam_history.csv")
    assert sp.period == pytest.approx(count_cycles(load, 4).cycles.sum())
    assert 0 < sp.level.max() <= 1.0
    assert str((CASES / "beam_history.csv").resolve()) in case.resolved_toml()
