"""The calibration of random packings on reference samples (demfat.calibration_samples)."""

import json

import numpy as np
import pytest

import demfat.calibration_samples as samples
from demfat.calibration import calibrate, fit_targets
from demfat.random_packing import random_packing


@pytest.fixture
def small_references(monkeypatch, tmp_path):
    """Two reference samples of 20 x 20 diameters, the cache in a fresh folder."""
    monkeypatch.setattr(samples, "SAMPLES", 2)
    monkeypatch.setattr(samples, "SIDE", 20.0)
    monkeypatch.setenv("DEMFAT_CACHE_DIR", str(tmp_path))
    return tmp_path


def test_reference_constants_are_the_joint_fit_and_cached(small_references, monkeypatch):
    """The constants are the joint fit to the reference samples (seeds 1, 2), the same for
    any packing of those statistics, and a second call reads them from the cache file."""
    pk, _ = random_packing(0.01, 0.01, 1e-3, 1.5, 7, 0.15)
    cal = calibrate(pk, "random", 2.0, 10e9, 0.25, statistics=(1.5, 0.15))
    refs = [random_packing(20.0, 20.0, 1.0, 1.5, s, 0.15)[0] for s in (1, 2)]
    kappa, ratio, nu_m = fit_targets(refs, 1.0, 0.25, 1e-4)
    assert (cal.kappa, cal.E_c, cal.nu_model) == (kappa, 10e9 / ratio, nu_m)
    assert abs(cal.E_model - 10e9) < 1e-6 * 10e9 and abs(cal.nu_model - 0.25) < 1e-4
    assert len(json.loads(samples.cache_file().read_text())) == 1
    monkeypatch.setattr("demfat.calibration.fit_targets", lambda *a: pytest.fail("refit"))
    other, _ = random_packing(0.02, 0.01, 1e-3, 1.5, 3, 0.15)
    again = calibrate(other, "random", 1.0, 20e9, 0.25, statistics=(1.5, 0.15))
    assert again.kappa == cal.kappa and again.E_c == 2 * cal.E_c
    np.testing.assert_allclose(again.ks / again.kn, cal.kappa, rtol=1e-15)


def test_a_damaged_or_unwritable_cache_is_recomputed(small_references, monkeypatch):
    """A cache file that does not parse is replaced; a cache that cannot be written (its
    folder would lie under a regular file) leaves the constants computed all the same."""
    pk, _ = random_packing(0.01, 0.01, 1e-3, 1.5, 7, 0.15)
    samples.cache_file().write_text("{not json")
    first = calibrate(pk, "random", 1.0, 10e9, 0.2, statistics=(1.5, 0.15))
    assert len(json.loads(samples.cache_file().read_text())) == 1
    blocker = small_references / "file"
    blocker.write_text("")
    monkeypatch.setenv("DEMFAT_CACHE_DIR", str(blocker / "cache"))
    second = calibrate(pk, "random", 1.0, 10e9, 0.2, statistics=(1.5, 0.15))
    assert second.kappa == first.kappa and second.E_c == first.E_c
    assert blocker.read_text() == ""
