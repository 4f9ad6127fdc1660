"""The kink and turn measures of benchmarks/kink.py (docs/cracks.md, "Measured: a 45° centre
crack") on straight synthetic paths whose angles are known by construction."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

SPEC = importlib.util.spec_from_file_location(
    "kink", Path(__file__).resolve().parents[1] / "benchmarks" / "kink.py")
kink = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(kink)

D = 1e-3


def straight(origin, degrees, length=12 * D, pieces=24):
    """A polyline from ``origin`` along ``degrees`` (from +x, counter-clockwise)."""
    u = np.array([math.cos(math.radians(degrees)), math.sin(math.radians(degrees))])
    return origin + np.linspace(0, length, pieces + 1)[:, None] * u


def test_maximum_tangential_stress_kink_is_53_1_degrees():
    """Erdogan & Sih (1963) for K_I = K_II: theta = 2 atan((1 - 3) / 4) = -53.13 degrees."""
    assert abs(kink.MTS_KINK) == pytest.approx(53.130, abs=3.1e-4)  # 53.1301 exactly


@pytest.mark.parametrize("start, turn, expected", [
    (45.0, -53.13, 53.13),  # tip 0 (up-right) turned toward the plane normal to the load
    (225.0, -53.13, 53.13),  # tip 1 (down-left), the same turn
    (45.0, 20.0, -20.0),  # turned away from it
])
def test_kink_is_signed_toward_the_plane_normal_to_the_load(start, turn, expected):
    origin = np.array([0.06, 0.06])
    e0 = np.array([math.cos(math.radians(start)), math.sin(math.radians(start))])
    line = np.vstack([origin, straight(origin, start + turn, length=24 * D, pieces=48)[1:]])
    k, late, after = kink.measure_tip(origin, e0, line, D)
    assert k == pytest.approx(expected, abs=3e-13)  # measured 8.5e-14 degrees
    off = abs(start + turn) % 180
    assert late == pytest.approx(min(off, 180 - off), abs=4.5e-13)  # measured 1.4e-13
    assert after == pytest.approx(min(off, 180 - off), abs=1.1e-13)  # measured 3.6e-14


def test_path_short_of_the_distance_is_not_measured():
    origin = np.zeros(2)
    line = straight(origin, 0.0, length=8 * D)
    k, late, after = kink.measure_tip(origin, np.array([1.0, 0.0]), line, D)
    assert k == pytest.approx(0.0, abs=1e-15) and math.isnan(late) and math.isnan(after)
    line = straight(origin, 0.0, length=15 * D)  # reaches 10 d, not 20 d
    assert math.isnan(kink.measure_tip(origin, np.array([1.0, 0.0]), line, D)[2])


def test_leaving_point_is_on_the_circle_within_the_crossing_segment():
    origin = np.zeros(2)
    line = np.array([[0.0, 0.0], [2.0, 0.5], [2.5, 3.5], [6.0, 1.0]]) * D
    p = kink.leaving(line, origin, 3 * D)
    assert np.linalg.norm(p) == pytest.approx(3 * D, rel=4e-16)  # measured 1.1e-16
    a, b = line[1], line[2]  # the first segment that leaves the circle
    t = (p - a) @ (b - a) / ((b - a) @ (b - a))
    assert 0 < t < 1 and np.linalg.norm(a + t * (b - a) - p) < 1e-15
