"""The ten data-loss and crash reproductions of the reliability issue, run as a user runs
them (the installed ``demfat`` command, a fresh folder): each prints its exit code, the
number of lines demfat wrote to stderr, whether any was a traceback, and whether the earlier
result is still readable where one existed.

    python benchmarks/bad_inputs.py [--keep FOLDER] [--read-only FOLDER]

A folder without write permission does not stop root: as root, give ``--read-only`` a
folder on a read-only filesystem holding a copy of a result as ``good.h5`` (e.g. a tmpfs
mounted, the file copied in, then remounted with ``-o remount,ro``).

Item 7 (Ctrl-C during the set-up of 256k particles) is ``benchmarks/ctrl_c.py``; it takes
minutes and is not repeated here.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import tomli_w

ROOT = Path(__file__).resolve().parents[1]
DEMFAT = [sys.executable, "-m", "demfat"]


def demfat(*args, cwd, **kwargs):
    """(exit code, stderr lines, traceback seen, stdout) of one ``demfat`` command."""
    done = subprocess.run(DEMFAT + [str(a) for a in args], cwd=cwd, capture_output=True,
                          text=True, stdin=subprocess.DEVNULL, **kwargs)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    return done.returncode, lines, "Traceback" in done.stderr + done.stdout, done.stdout


def readable(path):
    """Whether ``demfat info`` reads ``path`` without complaint."""
    code, _, _, _ = demfat("info", path, cwd=path.parent)
    return code == 0


def case_file(folder, name, edits, base="plate_d1.toml"):
    data = tomllib.loads((ROOT / "cases" / base).read_text())
    for key, value in edits.items():
        table, field = key.split(".")
        data.setdefault(table, {})[field] = value
    path = folder / f"{name}.toml"
    path.write_text(tomli_w.dumps(data))
    return path


def report(item, what, code, lines, traceback, extra=""):
    print(f"{item:>3} {what:48s} exit {code}  stderr lines {len(lines)}  traceback "
          f"{'yes' if traceback else 'no'}  {extra}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="work in this folder and keep it")
    parser.add_argument("--read-only", type=Path,
                        help="a folder on a read-only filesystem holding good.h5")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="demfat-bad-"))
    folder.mkdir(parents=True, exist_ok=True)

    mid = case_file(folder, "mid", {"packing.diameter": 0.0005})
    same = folder / "same.h5"
    first = subprocess.Popen(DEMFAT + ["run", str(mid), "-o", str(same), "--quiet"], cwd=folder,
                             stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)
    code, lines, tb, _ = demfat("run", mid, "-o", same, cwd=folder)
    first_err = first.communicate()[1]
    report(1, "second writer of one output", code, lines, tb,
           f"first exit {first.returncode}, traceback "
           f"{'yes' if 'Traceback' in first_err else 'no'}, result readable {readable(same)}")

    good = folder / "good.h5"
    demfat("run", ROOT / "cases" / "plate_d4.toml", "-o", good, "--quiet", cwd=folder)
    for key in ("specimen.width", "specimen.height", "specimen.crack_length",
                "specimen.thickness", "loading.sigma", "material.E", "paris.C",
                "fatigue.N0", "fatigue.initial_p"):
        bad = case_file(folder, "inf", {key: float("inf")}, "plate_d4.toml")
        code, lines, tb, _ = demfat("validate", bad, cwd=folder)
        report(2, f"{key} = inf, validate", code, lines, tb)
        code, lines, tb, _ = demfat("run", bad, "-o", good, "--force", cwd=folder)
        report(2, f"{key} = inf, run --force over a result", code, lines, tb,
               f"result readable {readable(good)}")
    for key, value in (("paris.M", 1000.0), ("fatigue.D1", 1e-300), ("loading.sigma", 1e300)):
        bad = case_file(folder, "absurd", {key: value}, "plate_d4.toml")
        code, lines, tb, _ = demfat("run", bad, "-o", folder / "absurd.h5", cwd=folder)
        report(2, f"{key} = {value:g}, run", code, lines, tb)
    beam = case_file(folder, "beam_inf", {"specimen.span": float("inf")}, "beam_bazant_xu.toml")
    code, lines, tb, _ = demfat("validate", beam, cwd=folder)
    report(2, "specimen.span = inf (beam), validate", code, lines, tb)

    readonly = args.read_only
    if readonly is None:
        readonly = folder / "readonly"
        readonly.mkdir()
        (readonly / "good.h5").write_bytes(good.read_bytes())
        os.chmod(readonly, 0o500)
    plain = folder / "plain_file"
    plain.write_text("")
    for where in (readonly, plain, Path("/proc")):
        name = where.name
        code, lines, tb, _ = demfat("run", ROOT / "cases" / "plate_d4.toml", "-o",
                                    where / "r.h5", cwd=folder)
        report(3, f"run -o {name}/r.h5", code, lines, tb)
        code, lines, tb, _ = demfat("plot", "ratio", good, "-o", where, cwd=folder)
        report(3, f"plot -o {name}", code, lines, tb)
        code, lines, tb, _ = demfat("reproduce", "plate", "-o", where / "rep", cwd=folder)
        report(3, f"reproduce -o {name}/rep", code, lines, tb)
        code, lines, tb, _ = demfat("calibrate", ROOT / "cases" / "plate_d4.toml",
                                    ROOT / "cases" / "beam_history.csv", "-o",
                                    where / "c.toml", cwd=folder)
        report(3, f"calibrate -o {name}/c.toml", code, lines, tb)
    before = (readonly / "good.h5").read_bytes()
    code, lines, tb, _ = demfat("compare", "theory", readonly / "good.h5", cwd=folder)
    report(3, "compare theory on a result in a read-only folder", code, lines, tb,
           f"result unchanged {(readonly / 'good.h5').read_bytes() == before}")
    if args.read_only is None:
        os.chmod(readonly, 0o700)

    long = case_file(folder, "long", {"case.name": "x" * 252}, "plate_d4.toml")
    code, lines, tb, _ = demfat("validate", long, cwd=folder)
    report(4, "[case] name of 252 characters, validate", code, lines, tb)

    garbled = folder / "garbled.h5"
    garbled.write_bytes(good.read_bytes())
    with open(garbled, "r+b") as f:
        f.seek(good.stat().st_size // 2)
        f.write(os.urandom(5000))
    before = garbled.read_bytes()
    for command in (["info"], ["compare", "theory"], ["plot", "ratio"]):
        code, lines, tb, _ = demfat(*command, garbled, cwd=folder)
        report(5, f"{' '.join(command)} on 5,000 garbage bytes", code, lines, tb,
               f"file unchanged {garbled.read_bytes() == before}")

    own = folder / "own.toml"
    own.write_bytes((ROOT / "cases" / "plate_d4.toml").read_bytes())
    code, lines, tb, _ = demfat("run", own, "-o", own, "--force", cwd=folder)
    report(6, "run case.toml -o case.toml --force", code, lines, tb,
           f"case file unchanged {own.read_bytes() == (ROOT / 'cases/plate_d4.toml').read_bytes()}")

    code, lines, tb, out = demfat("run", ROOT / "cases" / "plate_d4.toml", "-o",
                                  folder / "steps.h5", cwd=folder)
    summary = [line.split()[-1] for line in out.splitlines() if line.strip().startswith("steps")]
    _, _, _, info = demfat("info", folder / "steps.h5", cwd=folder)
    shown = [line for line in info.splitlines() if "steps" in line.lower()][:1]
    report(8, "step count: run summary, info", code, lines, tb, f"{summary} / {shown}")

    csv = folder / "below.csv"
    csv.write_text("N,a\n0,0.001\n100,0.002\n200,0.003\n")  # a0 = 12 mm
    code, lines, tb, _ = demfat("calibrate", ROOT / "cases" / "plate_d4.toml", csv, cwd=folder)
    report(9, "calibrate with data below a0", code, lines, tb, lines[-1][:70] if lines else "")

    code, lines, tb, out = demfat("run", "--help", cwd=folder)
    default = [line.strip() for line in out.splitlines() if "default" in line][:2]
    report(10, "run --help", code, lines, tb, " ".join(default)[:90])
    print(f"folder {folder}")


if __name__ == "__main__":
    main()
