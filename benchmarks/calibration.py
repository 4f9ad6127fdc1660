"""The random-packing calibration against packings it was not fitted to (docs/packings.md).

Fits E_c and kappa for the targets ``--E`` and ``--nu`` to the reference samples
(`demfat.calibration_samples`, timed, with an empty cache unless ``--keep-cache``), then
measures E and nu of larger packings of other seeds with those constants (the virtual test
of `demfat.calibration.uniaxial_test`: stress and strain in the central box) and prints their
deviations from the targets. Also prints each reference sample's own E / E_c and nu at the
fitted kappa, and their scatter.

    python benchmarks/calibration.py [--checks 300:7 250:8 300:9] [--nu 0.2]
"""

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from demfat.calibration import calibrate, parallel_bond, uniaxial_test  # noqa: E402
from demfat.calibration_samples import reference_packings  # noqa: E402
from demfat.random_packing import random_packing  # noqa: E402

D = 1e-3


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checks", nargs="*", default=["300:7", "250:8", "300:9"],
                        help="check packings as SIDE:SEED, side in mean diameters")
    parser.add_argument("--E", type=float, default=10e9)
    parser.add_argument("--nu", type=float, default=0.2)
    parser.add_argument("--size-ratio", type=float, default=1.5)
    parser.add_argument("--gap", type=float, default=0.15)
    parser.add_argument("--keep-cache", action="store_true")
    args = parser.parse_args()
    stats = (args.size_ratio, args.gap)
    with tempfile.TemporaryDirectory() as tmp:
        if not args.keep_cache:
            os.environ["DEMFAT_CACHE_DIR"] = tmp
        small, _ = random_packing(0.01, 0.01, D, *stats[:1], 0, stats[1])
        start = time.perf_counter()
        cal = calibrate(small, "random", 1.0, args.E, args.nu, statistics=stats)
        print(f"reference fit: E_c = {cal.E_c / 1e9:.4f} GPa, kappa = {cal.kappa:.5f}, "
              f"nu_model = {cal.nu_model:.5f}, {time.perf_counter() - start:.1f} s")
    own = []
    for seed, sample in enumerate(reference_packings(*stats), 1):
        E, nu = uniaxial_test(sample, *parallel_bond(sample, 1.0, cal.kappa, 1.0), 1.0)
        own.append(E)
        print(f"  reference seed {seed}: {sample.n_particles} discs, E/E_c = {E:.5f}, "
              f"nu = {nu:.4f}")
    print(f"  scatter of E/E_c: {statistics.stdev(own) / statistics.mean(own) * 100:.2f} %")
    for check in args.checks:
        side, seed = (float(v) for v in check.split(":"))
        pk, _ = random_packing(side * D, side * D, D, args.size_ratio, int(seed), args.gap)
        E, nu = uniaxial_test(pk, *parallel_bond(pk, cal.E_c, cal.kappa, 1.0), 1.0)
        print(f"check {side:g} x {side:g}, seed {int(seed)}, {pk.n_particles} discs: "
              f"E {(E / args.E - 1) * 100:+.2f} %, nu {nu - args.nu:+.4f}", flush=True)


if __name__ == "__main__":
    main()
