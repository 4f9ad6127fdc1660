"""Ensemble of random DENT plates beside the square and hex plates: life, compliance, theory.

The paper's plate (2b = 100 mm, h = 160 mm, a0 = 12 mm, C = 1e-12, M = 1.25, sigma = 1 MPa)
at mean diameter ``--diameter`` on ``--seeds`` random packings (E = 10 GPa, nu = 0.2), on the
square lattice (nu = 0) and on the hex lattice (nu = 0.2), consistent scheme, run to
a/b = 0.5. Each result is compared with its own compliance integration (`demfat compare
compliance`) and with Eq. 17-20 (`demfat compare theory`) at a/b = 0.5; the table gives N,
both relative differences, the random ensemble's mean and coefficient of variation and the
spread of the three packings' lives. The random crack paths are drawn in one figure
(`demfat plot crack`). At most ``--jobs`` (2) processes run at once; results already in
``--out`` are kept (delete them to rerun).

    python benchmarks/ensemble.py [--seeds 10] [--diameter 1e-3] [--out outputs/ensemble]
"""

import argparse
import json
import statistics
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from random_plate import A0, CASE, HEIGHT, WIDTH, write_case

ROOT = Path(__file__).resolve().parents[1]
A_REL = 0.5
DEMFAT = [sys.executable, "-m", "demfat"]


def lattice_case(folder, kind, d):
    """The plate of random_plate.CASE on a square (nu = 0, not given) or hex (nu = 0.2)
    lattice."""
    name = f"{kind}_d{d * 1e3:g}mm".replace(".", "p")
    text = CASE.format(name=name, d=d, seed=0, width=WIDTH, height=HEIGHT, a0=A0, M=1.25,
                       a_rel=A_REL)
    text = text.replace('kind = "random"', f'kind = "{kind}"').replace("seed = 0\n", "")
    if kind == "square":  # nu = 0 by construction (k_s = k_n)
        text = text.replace("nu = 0.2\n", "")
    path = Path(folder) / f"{name}.toml"
    path.write_text(text)
    return path


def at_half(comparison):
    """(a/b, N_dem, N_ref) of a `compare --json` entry's row at a/b = 0.5, or at the largest
    a/b below it that the entry holds (the compliance integration ends at the middle of the
    last broken bond's extension)."""
    rows = [r for r in comparison["rows"] if r["a_rel"] <= A_REL + 1e-9]
    row = max(rows, key=lambda r: r["a_rel"])
    return row["a_rel"], row["N_dem"], row["N_ref"]


def demfat(*args):
    """stdout of a demfat command, or raise RuntimeError with its error line."""
    proc = subprocess.run(DEMFAT + [str(a) for a in args], capture_output=True, text=True)
    if proc.returncode:
        raise RuntimeError(f"demfat {args[0]} {args[1]}: {proc.stderr.strip()}")
    return proc.stdout


def run_one(case):
    """Run a case (unless its result exists) and compare it: a dict of the figures, or of the
    failure (``error``)."""
    out = case.with_suffix(".h5")
    row = dict(name=case.stem, path=out)
    try:
        if not out.exists():
            demfat("run", case, "-o", out, "--quiet")
        row["a_rel"], row["N"], row["N_theory"] = at_half(json.loads(demfat(
            "compare", "theory", "--json", out))[0])
        comp = json.loads(demfat("compare", "compliance", "--json", out))[0]
        row["a_compliance"], n_at, n_comp = at_half(comp["dem_vs_compliance"])
        row["compliance"] = n_at / n_comp - 1
    except RuntimeError as exc:
        row["error"] = str(exc)
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--diameter", type=float, default=1e-3)
    parser.add_argument("--out", type=Path, default=ROOT / "outputs" / "ensemble")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    d = args.diameter
    cases = [write_case(args.out, d, seed, a_rel=A_REL) for seed in range(1, args.seeds + 1)]
    cases += [lattice_case(args.out, kind, d) for kind in ("square", "hex")]
    with ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(run_one, cases))
    print(f"{'result':<22}{'a/b':>6}{'N':>10}{'vs theory':>11}{'vs compliance (at a/b)':>24}")
    for r in rows:
        text = f"{r['name']:<22}"
        if "N" in r:
            text += (f"{r['a_rel']:6.2f}{r['N']:10.6g}"
                     f"{100 * (r['N'] / r['N_theory'] - 1):+10.2f}%")
        if "compliance" in r:
            text += f"{100 * r['compliance']:+15.3f}% ({r['a_compliance']:.2f})"
        print(text + (f"  {r['error']}" if "error" in r else ""))
    reached = [r for r in rows if "N" in r and r["a_rel"] >= A_REL - 1e-9]
    short = [r["name"] for r in rows[:args.seeds] if r not in reached]
    random = [r["N"] for r in rows[:args.seeds] if r in reached]
    mean = statistics.fmean(random)
    cv = statistics.stdev(random) / mean if len(random) > 1 else float("nan")
    theory = reached[0]["N_theory"]
    square, hexagonal = (r["N"] if r in reached else float("nan") for r in rows[-2:])
    lives = [square, hexagonal, mean]
    if short:
        print(f"stopped before a/b = {A_REL} (left out of the ensemble): {', '.join(short)}")
    print(f"random ensemble ({len(random)} seeds reaching a/b = {A_REL}): mean N {mean:.6g}, "
          f"{100 * (mean / theory - 1):+.2f} % of theory ({theory:.6g}), coefficient of "
          f"variation {100 * cv:.2f} %")
    print(f"transferability: square {square:.6g}, hex {hexagonal:.6g}, random mean {mean:.6g}; "
          f"largest / smallest - 1 = {100 * (max(lives) / min(lives) - 1):.2f} %")
    demfat("plot", "crack", *[r["path"] for r in rows[:args.seeds] if "error" not in r],
           "-o", args.out)
    print(f"crack paths of the random plates: {args.out}/")


if __name__ == "__main__":
    main()
