"""The calibration of random packings on reference samples of their statistics.

E_c and kappa of the parallel bond depend on a random packing's statistics (size ratio, gap
tolerance), not on its size or seed, but one sample scatters: E / E_c of 150 x 150 windows
has a standard deviation of 0.45-0.63 % between seeds, so constants fitted to one sample miss
E on another by up to about 1 % (docs/packings.md). The constants are therefore fitted to
``SAMPLES`` independent packings of ``SIDE`` x ``SIDE`` mean diameters at once (seeds 1 to
``SAMPLES``; unit mean diameter, the virtual test having no length scale), the same for every
packing of those statistics, and kept in a cache file: they depend on the statistics, the
target nu and the sources that compute them only.
"""

import hashlib
import json
import os
from pathlib import Path

#: Reference samples per calibration, and their side in mean diameters (about 23,000 discs).
SAMPLES = 6
SIDE = 150.0
#: The sources the reference constants come from: a change to one recomputes them.
SOURCES = ("calibration.py", "calibration_samples.py", "random_packing.py", "bonding.py",
           "facets.py", "contact.py", "packing.py")


def reference_packings(size_ratio, gap_tolerance):
    """The ``SAMPLES`` reference packings (unit mean diameter) of the given statistics."""
    from demfat.random_packing import random_packing

    return [random_packing(SIDE, SIDE, 1.0, size_ratio, seed, gap_tolerance)[0]
            for seed in range(1, SAMPLES + 1)]


def reference_constants(size_ratio, gap_tolerance, nu, tol_nu):
    """(kappa, E / E_c, nu_model) fitted to the reference packings for the plane-stress
    target ``nu`` (``calibration.fit_targets``), from the cache where it holds them."""
    from demfat.calibration import fit_targets

    key = json.dumps([_digest(), SAMPLES, SIDE, size_ratio, gap_tolerance, nu, tol_nu])
    cache = _read()
    if key in cache:
        return tuple(cache[key])
    kappa, ratio, nu_model = fit_targets(reference_packings(size_ratio, gap_tolerance), 1.0,
                                         nu, tol_nu)
    cache = _read()  # another process may have added its own meanwhile
    cache[key] = [kappa, ratio, nu_model]
    _write(cache)
    return kappa, ratio, nu_model


def cache_file():
    """The cache file: DEMFAT_CACHE_DIR, else $XDG_CACHE_HOME/demfat or ~/.cache/demfat."""
    base = os.environ.get("DEMFAT_CACHE_DIR")
    if base is None:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "demfat"
    return Path(base) / "calibration.json"


def _digest():
    package = Path(__file__).parent
    digest = hashlib.sha1()
    for name in SOURCES:
        digest.update((package / name).read_bytes())
    return digest.hexdigest()[:12]


def _read():
    try:
        data = json.loads(cache_file().read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write(cache):
    """Write the cache atomically (``files.write_text``); a cache that cannot be written is
    left alone: the constants are then recomputed by the next run."""
    from demfat.errors import InputError
    from demfat.files import write_text

    path = cache_file()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps(cache, indent=1))
    except (OSError, InputError):
        pass
