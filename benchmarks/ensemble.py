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
    """The plate of random_plate.CASE on a square (nu = 0) or hex (nu = 0.2) lattice."""
    name = f"{kind}_d{d * 1e3:g}mm".replace(".", "p")
    text = CASE.format(name=name, d=d, seed=0, width=WIDTH, height=HEIGHT, a0=A0, M=1.25,
                       a_rel=A_REL)
    text = text.replace('kind = "random"', f'kind = "{kind}"').replace("seed = 0\n", "")
    if kind == "square":
        text = text.replace("nu = 0.2", "nu = 0.0")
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


def run_one(case):
    """Run a case (unless its result exists) and compare it; a dict of the figures."""
    out = case.with_suffix(".h5")
    if not out.exists():
        subprocess.run(DEMFAT + ["run", str(case), "-o", str(out), "--quiet"], check=True)
    comp = json.loads(subprocess.run(DEMFAT + ["compare", "compliance", "--json", str(out)],
                                     capture_output=True, text=True, check=True).stdout)[0]
    theory = json.loads(subprocess.run(DEMFAT + ["compare", "theory", "--json", str(out)],
                                       capture_output=True, text=True, check=True).stdout)[0]
    a_comp, n_at, n_comp = at_half(comp["dem_vs_compliance"])
    _, n_dem, n_theory = at_half(theory)
    return dict(name=case.stem, path=out, N=n_dem, N_theory=n_theory, a_compliance=a_comp,
                compliance=n_at / n_comp - 1)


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
    print(f"{'result':<22}{'N(a/b=0.5)':>11}{'vs theory':>11}{'vs compliance (at a/b)':>24}")
    for r in rows:
        print(f"{r['name']:<22}{r['N']:11.6g}{100 * (r['N'] / r['N_theory'] - 1):+10.2f}%"
              f"{100 * r['compliance']:+15.3f}% ({r['a_compliance']:.2f})")
    random = [r["N"] for r in rows[:args.seeds]]
    mean = statistics.fmean(random)
    cv = statistics.stdev(random) / mean if len(random) > 1 else float("nan")
    theory = rows[0]["N_theory"]
    square, hexagonal = rows[-2]["N"], rows[-1]["N"]
    lives = [square, hexagonal, mean]
    print(f"random ensemble ({len(random)} seeds): mean N {mean:.6g}, {100 * (mean / theory - 1):+.2f} "
          f"% of theory ({theory:.6g}), coefficient of variation {100 * cv:.2f} %")
    print(f"transferability: square {square:.6g}, hex {hexagonal:.6g}, random mean {mean:.6g}; "
          f"largest / smallest - 1 = {100 * (max(lives) / min(lives) - 1):.2f} %")
    subprocess.run(DEMFAT + ["plot", "crack", *[str(r["path"]) for r in rows[:args.seeds]],
                             "-o", str(args.out)], check=True)
    print(f"crack paths of the random plates: {args.out}/")


if __name__ == "__main__":
    main()
