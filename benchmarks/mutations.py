"""Mutation check of the test suite: is a deliberately wrong model caught by a fast test?

Each mutation is one model error, written as exact text replacements in the package's
sources. It is applied to a copy of the checkout (package, tests, cases, project file) in a
temporary directory, never to the working tree; the non-slow suite then runs on that copy with
``-x``, the test files in order of their cost, and the first failing test is the one that
caught the error. Where a formula exists twice (the compiled paper step in
``demfat/stepping.py`` calls the kernels of ``demfat/damage.py``; the consistent scheme of
``demfat/fatigue.py`` measures p and G itself) every copy is changed alike.

    python benchmarks/mutations.py                  # all mutations, first catch of each
    python benchmarks/mutations.py --only a c1      # some of them
    python benchmarks/mutations.py --list           # what each one changes
    python benchmarks/mutations.py --none           # the unchanged copy must pass
    python benchmarks/mutations.py --only a --files tests/test_schemes.py   # other catchers

Each copy compiles its numba kernels afresh (its own cache directory inside the copy), which
adds about a minute per mutation. Prints one table row per mutation: the error, the test that
failed first and the seconds the suite ran until then ("SURVIVED" if the whole fast suite
passed).
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: What a copy needs to run the suite: the package, its tests and cases, the pytest settings
#: (pyproject.toml) and what the README tests read.
COPIED = ("demfat", "tests", "cases", "benchmarks", ".ci", "pyproject.toml", "README.md")
#: Test files in order of cost, so that a caught error stops the suite early.
ORDER = ("test_damage.py", "test_contact.py", "test_theory.py", "test_tip_rule.py",
         "test_energy_rule.py",
         "test_energy.py", "test_compliance.py", "test_lattice.py", "test_linalg.py",
         "test_stepping.py", "test_schemes.py", "test_beam.py", "test_plate_runs.py",
         "test_compare.py")


@dataclass(frozen=True)
class Mutation:
    key: str
    title: str
    #: (file relative to ROOT, old text, new text, how many times old occurs)
    edits: tuple


MUTATIONS = (
    Mutation("a", "Paris law 2 % fast: C -> 1.02 C (Eq. 16)", (
        ("demfat/damage.py", "    return c * (g * modulus / (k_ref * k_ref)) ** (0.5 * m)",
         "    return 1.02 * c * (g * modulus / (k_ref * k_ref)) ** (0.5 * m)", 1),)),
    Mutation("b", "Eq. 14 with the wrong sign: (1 - p a_c/d)^2 in the denominator", (
        ("demfat/damage.py", "    x = 1.0 + p * a_c / length",
         "    x = 1.0 - p * a_c / length", 1),)),
    Mutation("c1", "G 5 % high: U_c / (w da_c) x 1.05 (Eq. 8), both schemes", (
        ("demfat/damage.py", "released_energy(delta_prev[i], force_prev[i], delta[i], force[i]) / (",
         "1.05 * released_energy(delta_prev[i], force_prev[i], delta[i], force[i]) / (", 1),
        ("demfat/schemes.py", "g = 0.5 * np.abs(", "g = 1.05 * 0.5 * np.abs(", 1),
        ("demfat/tips.py", "tips.g_init[new] = 0.5 * np.abs(",
         "tips.g_init[new] = 1.05 * 0.5 * np.abs(", 1))),
    Mutation("c2", "G twice too high: U_c / (w da_c) x 2 (Eq. 8), both schemes", (
        ("demfat/damage.py", "released_energy(delta_prev[i], force_prev[i], delta[i], force[i]) / (",
         "2.0 * released_energy(delta_prev[i], force_prev[i], delta[i], force[i]) / (", 1),
        ("demfat/schemes.py", "g = 0.5 * np.abs(", "g = 2.0 * 0.5 * np.abs(", 1),
        ("demfat/tips.py", "tips.g_init[new] = 0.5 * np.abs(",
         "tips.g_init[new] = 2.0 * 0.5 * np.abs(", 1))),
    Mutation("c3", "G 5 % high in the consistent scheme only (its own U_c / (w da_c))", (
        ("demfat/schemes.py", "g = 0.5 * np.abs(", "g = 1.05 * 0.5 * np.abs(", 1),
        ("demfat/tips.py", "tips.g_init[new] = 0.5 * np.abs(",
         "tips.g_init[new] = 1.05 * 0.5 * np.abs(", 1))),
    Mutation("d1", "tip search radius 2 d instead of 4 d (Sec. 3.2)", (
        ("demfat/tipsearch.py", "SEARCH_RADIUS = 4.0", "SEARCH_RADIUS = 2.0", 1),)),
    Mutation("d2", "next tip: the nearest intact contact instead of the largest tensile force", (
        ("demfat/tipsearch.py", "        tied = np.flatnonzero(score >= best * (1 - TIE))\n",
         "        tied = np.flatnonzero(score > 0)\n", 1),)),
    Mutation("g1", "energy tip rule: the break's Woodbury term with the wrong sign, "
                   "(S^-1 + F)^-1 in place of (S^-1 - F)^-1", (
        ("demfat/solvers/breaks.py", "np.linalg.eigh(s_inv - flex[i])",
         "np.linalg.eigh(s_inv + flex[i])", 1),)),
    Mutation("g2", "energy tip rule: the candidates ranked by U_c, not U_c / l_c", (
        ("demfat/tipsearch.py",
         "        return energy / extension_length(self.packing, cand, np.asarray(direction, float))",
         "        return energy", 1),)),
    Mutation("h1", "batched sparse factors: each contact given the union's reach and values, "
                   "not its own", (
        ("demfat/solvers/factor.py", "        own = _own(f, idx, f._perm_r[d])",
         "        own = np.arange(len(idx))", 1),)),
    Mutation("h2", "tips moving together: the second may take the contact the first just took", (
        ("demfat/tipsearch.py", "                tips[k] = out[-1]", "                pass", 1),)),
    Mutation("h3", "tip displacements: the active update of the old set kept after the tips "
                   "become the active set", (
        ("demfat/solvers/active.py",
         "            self.reset(dict.fromkeys(contacts))\n            self.forget()",
         "            self.reset(dict.fromkeys(contacts))", 1),)),
    Mutation("d3", "a bridge is the next tip however small its force (the share rule dropped)", (
        ("demfat/tipsearch.py", "BRIDGE_SHARE = 0.1", "BRIDGE_SHARE = 0.0", 1),)),
    Mutation("f", "consistent scheme: the crack extension past l_c (the landing bound dropped)", (
        ("demfat/damage.py",
         "    target = min(damage - damage0 + damage_from_crack(a_c0 / length, p), 1.0)",
         "    target = damage - damage0 + damage_from_crack(a_c0 / length, p)", 1),)),
    Mutation("e", "p from the wrong pair of points: (0, 0) and (delta_i, F_i), the triangle's "
                  "other side, in place of (delta_i-1, F_i-1) and (delta_i, F_i) (Sec. 3.2 a), "
                  "in all four places p is measured", (
        ("demfat/damage.py",
         "force_release(k0[i], delta_prev[i], force_prev[i], delta[i], force[i])",
         "force_release(k0[i], 0.0, 0.0, delta[i], force[i])", 1),
        ("demfat/tips.py", "p_model = (-k0 * (delta - delta0) / (force - force0))[k]",
         "p_model = (-k0 * delta / force)[k]", 1),
        ("demfat/tips.py", "p1 = -k0[new] * (delta[new] - delta0) / (force[new] - force0)",
         "p1 = -k0[new] * delta[new] / force[new]", 1),
        ("demfat/schemes.py", "p = -k0 * (d1 - d0) / (f1 - f0)", "p = -k0 * d1 / f1", 1))),
    Mutation("e2", "p and G from a pair of states that straddles another tip's move (the stale "
                   "flag ignored, Sec. 3.2 a): changes N by 2e-6 (up to 7e-4 near final fracture) only, since U_c = "
                   "k0 dD delta_i-1 delta_i / 2 holds across the move", (
        ("demfat/damage.py", "        if stale[i]:\n", "        if False:\n", 1),)),
)


def apply(copy: Path, mutation: Mutation):
    for rel, old, new, count in mutation.edits:
        path = copy / rel
        text = path.read_text()
        found = text.count(old)
        if found != count:
            raise SystemExit(f"mutation {mutation.key}: {rel} holds {old!r} {found} times, "
                             f"expected {count}; update benchmarks/mutations.py")
        path.write_text(text.replace(old, new))


def make_copy(base: Path) -> Path:
    copy = base / "src"
    copy.mkdir()
    for name in COPIED:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, copy / name, ignore=shutil.ignore_patterns(
                "__pycache__", "*.pyc", ".pytest_cache"))
        elif src.exists():
            shutil.copy2(src, copy / name)
    return copy


def test_files(copy: Path):
    present = sorted(p.name for p in (copy / "tests").glob("test_*.py"))
    first = [name for name in ORDER if name in present]
    return [f"tests/{name}" for name in first + [n for n in present if n not in first]]


def run_suite(copy: Path, timeout: float, files=None):
    """The fast suite (or ``files`` of it) on the copy with -x; returns (first failing test
    or None, seconds, the failure's message)."""
    env = dict(os.environ, PYTHONPATH=str(copy), NUMBA_CACHE_DIR=str(copy / ".numba"))
    probe = subprocess.run([sys.executable, "-c", "import demfat; print(demfat.__file__)"],
                           cwd=copy, env=env, capture_output=True, text=True, check=True)
    if not probe.stdout.strip().startswith(str(copy)):
        raise SystemExit(f"the copy's demfat is not the one imported: {probe.stdout.strip()}")
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                           *(files or test_files(copy))], cwd=copy, env=env, capture_output=True,
                          text=True, timeout=timeout)
    seconds = time.perf_counter() - start
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", proc.stdout, re.MULTILINE)
    if proc.returncode == 0:
        return None, seconds, ""
    if not failed:
        raise SystemExit(f"pytest exited {proc.returncode} without a failing test:\n"
                         + proc.stdout[-3000:] + proc.stderr[-3000:])
    reason = re.search(r"^(?:FAILED|ERROR) \S+ - (.*)$", proc.stdout, re.MULTILINE)
    return failed[0], seconds, reason.group(1)[:100] if reason else ""


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", metavar="KEY", help="mutations to run")
    parser.add_argument("--list", action="store_true", help="print the edits and stop")
    parser.add_argument("--none", action="store_true",
                        help="run the unchanged copy (it must pass) instead")
    parser.add_argument("--files", nargs="+", metavar="TEST_FILE",
                        help="run only these test files (paths relative to the checkout)")
    parser.add_argument("--timeout", type=float, default=1800.0, help="per suite run, s")
    args = parser.parse_args(argv)
    chosen = [m for m in MUTATIONS if not args.only or m.key in args.only]
    if args.list:
        for m in chosen:
            print(f"{m.key}: {m.title}")
            for rel, old, new, _ in m.edits:
                print(f"    {rel}: {old.strip()!r} -> {new.strip()!r}")
        return 0
    runs = [Mutation("none", "unchanged sources", ())] if args.none else chosen
    print("| mutation | model error | first failing non-slow test | s |")
    print("| --- | --- | --- | --- |")
    survived = 0
    for m in runs:
        with tempfile.TemporaryDirectory(prefix=f"demfat-mutation-{m.key}-") as tmp:
            copy = make_copy(Path(tmp))
            apply(copy, m)
            caught, seconds, reason = run_suite(copy, args.timeout, args.files)
        if caught is None:
            survived += m.key != "none"
        shown = f"`{caught}`" + (f" ({reason})" if reason else "") if caught else (
            "passed" if m.key == "none" else "SURVIVED")
        print(f"| {m.key} | {m.title} | {shown} | {seconds:.0f} |", flush=True)
    if args.none:
        return 0 if caught is None else 1
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
