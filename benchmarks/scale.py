"""Wall time, its split and peak memory of `demfat run` on the Sec. 4.1 plate from d = 4 mm
(1,000 particles) to d = 0.125 mm (1,024,000 particles).

The cases are the paper's plate (2b = 100 mm, h = 160 mm, a0 = 12 mm, paper scheme, fixed
dD = 1e-3) at each diameter. Each runs as `python -m demfat run` in a fresh process after one
warm-up run of the d = 4 mm case (numba caches warm). Printed per size: process wall time and
peak RSS, the split reported by the run (build, solver set-up = assembly + factorisation,
fatigue loop, of which tip moves, output), steps, time per step between tip moves, and time
per tip move; with --compliance also the wall time and peak RSS of `demfat compare
compliance` on the run's result (every contact of the path broken again with exact solves).
Rows are appended to a CSV (with the git revision) so that revisions can be compared with
--table. The 1M-particle case needs about 5 GiB: run it alone on a shared machine.

    python benchmarks/scale.py [--sizes 4 2 1 0.5 0.25 0.125] [--compliance] [--csv FILE]
    python benchmarks/scale.py --table [--revisions OLD NEW]   # Markdown, side by side
"""

import argparse
import csv
import datetime
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import tomli_w

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from demfat.paper import plate_case  # noqa: E402

FIELDS = ["revision", "date", "d_mm", "particles", "steps", "tip_moves", "wall_s", "peak_MiB",
          "build_s", "setup_s", "loop_s", "tip_move_s", "output_s", "step_us", "per_move_ms",
          "compliance_s", "compliance_MiB"]
SPLIT = re.compile(r"build ([\d.]+) s, solver set-up ([\d.]+) s, loop ([\d.]+) s \(([\d.]+) s "
                   r"in tip moves\), output ([\d.]+) s")


def case_file(folder, d_mm):
    case = plate_case(1)
    case["case"]["name"] = f"plate_d{d_mm:g}".replace(".", "p")
    case["case"]["description"] = f"Sec. 4.1 plate, square packing d = {d_mm:g} mm"
    case["packing"]["diameter"] = d_mm * 1e-3
    path = Path(folder) / f"{case['case']['name']}.toml"
    path.write_text(tomli_w.dumps(case))
    return path


def run(case, out):
    """Process wall time (s), peak RSS (MiB) and the run's own summary text."""
    return timed([sys.executable, "-m", "demfat", "run", str(case), "-o", str(out), "--force"])


def timed(cmd):
    """Wall time (s), peak RSS (MiB) and standard output of one process."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    text = proc.stdout.read()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(cmd)}\n{proc.stderr.read()}")
    return wall, usage.ru_maxrss / 1024, text


def measure(folder, d_mm, revision, compliance=False):
    case = case_file(folder, d_mm)
    wall, mem, text = run(case, Path(folder) / "out.h5")
    c_wall = c_mem = ""
    if compliance:
        c_wall, c_mem, _ = timed([sys.executable, "-m", "demfat", "compare", "compliance",
                                  str(Path(folder) / "out.h5")])
        c_wall, c_mem = round(c_wall, 3), round(c_mem)
    split = [float(x) for x in SPLIT.search(text).groups()]
    build, setup, loop, moves, output = split
    steps = int(re.search(r"steps\s+(\d+)", text).group(1))
    particles = int(re.search(r"(\d+) particles", text).group(1))
    import h5py

    with h5py.File(Path(folder) / "out.h5") as f:
        n_moves = int(f.attrs["tip_moves"])
    return dict(revision=revision, date=datetime.date.today().isoformat(), d_mm=d_mm,
                particles=particles, steps=steps, tip_moves=n_moves, wall_s=round(wall, 3),
                peak_MiB=round(mem), build_s=build, setup_s=setup, loop_s=loop,
                tip_move_s=moves, output_s=output,
                step_us=round(1e6 * (loop - moves) / steps, 2),
                per_move_ms=round(1e3 * moves / max(n_moves, 1), 1), compliance_s=c_wall,
                compliance_MiB=c_mem)


COLUMNS = [("wall (s)", "wall_s", "{:.2f}"), ("peak RSS (MiB)", "peak_MiB", "{:,.0f}"),
           ("set-up (s)", "setup_s", "{:.2f}"), ("per step (µs)", "step_us", "{:.1f}"),
           ("per tip move (ms)", "per_move_ms", "{:.1f}"),
           ("compare compliance (s)", "compliance_s", "{:.2f}")]


def table(path, revisions=None):
    """Markdown table: per size, each quantity for each revision side by side (the last row
    of a revision and size counts)."""
    rows = list(csv.DictReader(open(path)))
    revisions = revisions or list(dict.fromkeys(r["revision"] for r in rows))[-2:]
    sizes = sorted({float(r["d_mm"]) for r in rows if r["revision"] in revisions},
                   reverse=True)
    last = {(r["revision"], float(r["d_mm"])): r for r in rows}
    head = ["d (mm)", "particles"] + [f"{name} {rev[:7]}" for name, _, _ in COLUMNS
                                      for rev in revisions]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for d in sizes:
        got = [last.get((rev, d)) for rev in revisions]
        n = next(int(r["particles"]) for r in got if r)
        cells = [f"{d:g}", f"{n:,}"]
        for _, key, fmt in COLUMNS:
            for r in got:
                cells.append(fmt.format(float(r[key])) if r and r.get(key) else "–")
        print("| " + " | ".join(cells) + " |")


def upgrade_csv(path):
    """Create the CSV, or rewrite one with fewer columns under today's header."""
    if path.exists():
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames == FIELDS:
                return
            rows = list(reader)
    else:
        rows = []
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS, restval="")
        writer.writeheader()
        writer.writerows(rows)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="*", default=[4, 2, 1, 0.5, 0.25, 0.125])
    parser.add_argument("--compliance", action="store_true",
                        help="also time `demfat compare compliance` on each result")
    parser.add_argument("--revisions", nargs="*", help="revisions for --table (default the "
                        "last two in the CSV)")
    parser.add_argument("--csv", type=Path, default=ROOT / "benchmarks" / "scale.csv")
    parser.add_argument("--revision", help="label of the rows (default: git describe of this "
                        "tree; set it when PYTHONPATH points the runs at another checkout)")
    parser.add_argument("--table", action="store_true", help="print the CSV by revision")
    args = parser.parse_args()
    if args.table:
        return table(args.csv, args.revisions)
    revision = args.revision or subprocess.run(
        ["git", "-C", str(ROOT), "describe", "--always", "--dirty"], capture_output=True,
        text=True).stdout.strip() or "unknown"
    upgrade_csv(args.csv)
    with tempfile.TemporaryDirectory() as tmp, open(args.csv, "a", newline="") as fh:
        writer = csv.DictWriter(fh, FIELDS)
        run(case_file(tmp, 4), Path(tmp) / "warm.h5")  # the numba caches of these runs
        print(f"{'d mm':>6}{'particles':>10}{'steps':>8}{'wall s':>8}{'MiB':>7}{'build':>7}"
              f"{'setup':>7}{'loop':>7}{'moves':>7}{'out':>6}{'us/step':>9}{'ms/move':>9}")
        results = []
        for d in args.sizes:
            r = measure(tmp, d, revision, args.compliance)
            results.append(r)
            writer.writerow(r)
            fh.flush()
            print(f"{d:6g}{r['particles']:10d}{r['steps']:8d}{r['wall_s']:8.2f}"
                  f"{r['peak_MiB']:7.0f}{r['build_s']:7.2f}{r['setup_s']:7.2f}{r['loop_s']:7.2f}"
                  f"{r['tip_move_s']:7.2f}{r['output_s']:6.2f}{r['step_us']:9.2f}"
                  f"{r['per_move_ms']:9.1f}", flush=True)
    if len(results) >= 3:
        n = np.array([r["particles"] for r in results], float)
        wall = np.array([r["wall_s"] for r in results])
        big = n >= 4000
        slope = np.polyfit(np.log(n[big]), np.log(wall[big]), 1)[0] if big.sum() >= 2 else np.nan
        print(f"wall time ~ n^{slope:.2f} (fit over n >= 4000)")


if __name__ == "__main__":
    main()
