"""Kink and turn of a 45-degree centre crack in random packings, per seed, and each run's N
against its own `demfat compare compliance` (docs/cracks.md, "Measured: a 45° centre crack").

The case is cases/inclined_random.toml (d = 1 mm, half-length a0 = 10 mm at 45 degrees to
uniaxial tension along y) on a square plate ``--width`` wide with the crack at its centre and
the packing's seed set; ``a_rel_max`` keeps the same crack length (a_rel_max * W / 2 = 30 mm).
Each tip's path runs from the end of the initial crack through the contact points of the
bonds the tip broke; P(r) is where the path first leaves the circle of radius r about that
end (interpolated on the segment crossing it). Reported per tip:

- reach: the largest distance of the path from that end, in d;
- kink: the angle from the initial crack direction to the chord end -> P(3 d), positive
  toward the plane normal to the load; maximum tangential stress (Erdogan & Sih 1963,
  J. Basic Eng. 85:519-525, K_I = K_II) gives 53.1 degrees;
- at 10 d: the angle between the chord P(7 d) -> P(10 d) and the plane normal to the load;
- 10 to 20 d: the same for the chord P(10 d) -> P(20 d), the path after 10 d of growth;
- dN/N: (N of the run - N of the compliance) / N of the compliance at the tip's last broken
  bond, and the median and largest |dN/N| over all bonds of the run.

    python benchmarks/kink.py [--width 0.12] [--seeds 0 1 2 3 4] [--keep DIR [--reuse]]
"""

import argparse
import math
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import h5py
import numpy as np
import tomli_w

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from demfat.packing import Packing  # noqa: E402
from demfat.results import open_result  # noqa: E402

CASE = ROOT / "cases" / "inclined_random.toml"
#: Maximum tangential stress kink of a crack with K_I = K_II (Erdogan & Sih 1963), degrees.
MTS_KINK = math.degrees(2 * math.atan((1 - math.sqrt(1 + 8)) / 4))


def case_text(width, seed):
    """The inclined case on a ``width`` (m) square plate with packing ``seed``."""
    case = tomllib.loads(CASE.read_text())
    old = case["specimen"]["width"]
    case["specimen"]["width"] = case["specimen"]["height"] = width
    case["packing"]["seed"] = seed
    case["fatigue"]["a_rel_max"] *= old / width
    shift = 0.5 * (width - old)
    crack = case["crack"][0]
    crack["start"] = [v + shift for v in crack["start"]]
    crack["end"] = [v + shift for v in crack["end"]]
    case["case"]["name"] = f"inclined_w{width * 1e3:.0f}_s{seed}"
    return tomli_w.dumps(case), crack


def leaving(line, origin, r):
    """First point where the polyline ``line`` (n, 2) leaves the circle of radius r about
    ``origin``; None if it never does."""
    dist = np.linalg.norm(line - origin, axis=1)
    out = np.flatnonzero(dist >= r)
    if not len(out):
        return None
    j = int(out[0])
    if j == 0:
        return line[0]
    a, b = line[j - 1] - origin, line[j] - origin
    d = b - a  # solve |a + t d| = r for t in [0, 1]
    qa, qb, qc = d @ d, 2 * (a @ d), a @ a - r * r
    t = (-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    return origin + a + t * d


def angle(u, v):
    """Signed angle from u to v, degrees (counter-clockwise positive)."""
    return math.degrees(math.atan2(u[0] * v[1] - u[1] * v[0], u @ v))


def tip_paths(result, crack):
    """Per tip: (origin, initial direction, polyline) of ``result`` (a read Result)."""
    start, end = np.asarray(crack["start"]), np.asarray(crack["end"])
    centre = 0.5 * (start + end)
    lat = result.lattice
    points = Packing(lat["positions"], lat["radii"], lat["contacts"], lat["normals"],
                     lat["arms"], None).contact_points
    out = []
    for k, bonds in enumerate(result.crack_paths):
        first = points[result.history["tip_contact"][0, k]]
        origin = min((start, end), key=lambda e: np.linalg.norm(e - first))
        e0 = (origin - centre) / np.linalg.norm(origin - centre)
        out.append((origin, e0, np.vstack([origin, points[bonds]])))
    return out


def measure_tip(origin, e0, line, d):
    """(kink, angle at 10 d, angle after 10 d) in degrees, NaN where the path is too short."""
    p3, p7, p10, p20 = (leaving(line, origin, r * d) for r in (3, 7, 10, 20))
    toward = -math.copysign(1.0, e0[0] * e0[1])  # rotation sense toward the x axis
    kink = toward * angle(e0, p3 - origin) if p3 is not None else math.nan
    return kink, _to_plane(p7, p10), _to_plane(p10, p20)


def _to_plane(a, b):
    """Angle (degrees) of the chord a -> b to the x axis, the plane normal to the load."""
    if a is None or b is None:
        return math.nan
    c = b - a
    return math.degrees(math.atan2(abs(c[1]), abs(c[0])))


def compliance(result):
    """Per tip dN/N at its last bond; the median and largest |dN/N| over all bonds (NaN
    when the run broke too few bonds to compare)."""
    done = subprocess.run([sys.executable, "-m", "demfat", "compare", "compliance",
                           str(result)], capture_output=True, text=True)
    if done.returncode == 2:  # fewer than 2 bonds broken: a one-line refusal
        return [math.nan, math.nan], math.nan, math.nan, 0
    done.check_returncode()
    with h5py.File(result, "r") as f:
        c = f["compliance"]
        tip, n, n_dem = c["tip"][...], c["N"][...], c["N_dem"][...]
    rel = (n_dem - n) / n
    last = [float(rel[np.flatnonzero(tip == k)[-1]]) if np.any(tip == k) else math.nan
            for k in range(int(tip.max()) + 1)]
    return last, float(np.median(np.abs(rel))), float(np.max(np.abs(rel))), len(rel)


def run_seed(width, seed, folder, reuse=False):
    """Run (or, with ``reuse``, read back) one seed and measure it."""
    text, crack = case_text(width, seed)
    case, result = folder / f"inclined_{seed}.toml", folder / f"inclined_{seed}.h5"
    if not (reuse and result.exists()):
        case.write_text(text)
        subprocess.run([sys.executable, "-m", "demfat", "run", "-q", str(case), "--output",
                        str(result), "--force"], check=True)
    r = open_result(result, require_complete=False)
    row = dict(seed=seed, wall=float(r.attrs["wall_time"]), reason=str(r.attrs["stop_reason"]),
               n=float(r.history["N"][-1]), a_rel=float(r.history["a_rel"][-1]),
               discs=len(r.lattice["radii"]))
    d = float(2 * np.mean(r.lattice["radii"]))
    row["tips"] = [measure_tip(o, e, line, d) + (np.linalg.norm(line - o, axis=1).max() / d,)
                   for o, e, line in tip_paths(r, crack)]
    row["last"], row["median"], row["largest"], row["bonds"] = compliance(result)
    return row


def report(rows, width):
    print(f"45-degree centre crack, a0 = 10 d, plate {width * 1e3:.0f} mm "
          f"({rows[0]['discs']} discs); MTS kink {abs(MTS_KINK):.1f} deg")
    print("seed | kink tip 0, 1 (deg) | at 10 d tip 0, 1 (deg) | 10 to 20 d tip 0, 1 (deg) | "
          "reach tip 0, 1 (d) | dN/N last bond tip 0, 1 | |dN/N| median, largest (bonds) | "
          "N, a/b | run wall s | stop")
    for r in rows:
        (k0, l0, f0, e0), (k1, l1, f1, e1) = r["tips"]
        print(f"{r['seed']} | {k0:.1f}, {k1:.1f} | {l0:.1f}, {l1:.1f} | {f0:.1f}, {f1:.1f} | "
              f"{e0:.1f}, {e1:.1f} | "
              f"{100 * r['last'][0]:+.2f} %, {100 * r['last'][1]:+.2f} % | "
              f"{100 * r['median']:.2f} %, {100 * r['largest']:.0f} % ({r['bonds']}) | "
              f"{r['n']:.0f}, {r['a_rel']:.3f} | {r['wall']:.0f} | {r['reason'][:70]}")
    kinks = [t[0] for r in rows for t in r["tips"]]
    print(f"mean kink {np.nanmean(kinks):.1f} deg over {np.sum(np.isfinite(kinks))} tips "
          f"(range {np.nanmin(kinks):.1f} to {np.nanmax(kinks):.1f})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--width", type=float, default=0.120, help="plate side, m")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--keep", type=Path, help="folder for the cases and results")
    parser.add_argument("--reuse", action="store_true",
                        help="measure the results already in --keep instead of running")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        rows = [run_seed(args.width, s, folder, args.reuse) for s in args.seeds]
    report(rows, args.width)


if __name__ == "__main__":
    main()
