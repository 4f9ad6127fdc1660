"""Where a tip move's time and work go: `demfat run` in this process with the solver's tip-move
calls timed, and the work of the couplings' dots counted.

Prints per tip move the medians and totals (wall time, ms) of the next-tip search
(``TipSearch.next_tips``), the flexibilities of the candidates weighed (``breaks.
flexibilities``) with their batched forward solves (``SparseFactor.split_many``) and their
couplings to the broken bonds (``Base.couplings``), and the candidates' openings (the
forward combination ``partial_solve`` and the restricted back-substitutions ``solve_at``);
then the candidates weighed per move, how many were new to the factors and how many had been
weighed at the move before, and the work of the couplings' dots (entries of the base's
columns read times right-hand sides). The counts are exact; the times are as noisy as the
machine.

    python benchmarks/tip_moves.py CASE.toml [demfat run options, e.g. -o OUT.h5 --force]
    python benchmarks/tip_moves.py --diameter 0.25     # the Sec. 4.1 plate at d (mm)
"""

import collections
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from demfat import tipsearch  # noqa: E402
from demfat.solvers import breaks, factor, implicit, low_rank  # noqa: E402

LABELS = ["next-tip search", "flexibilities", "forward solves (split_many)", "couplings",
          "openings: forward combination", "openings: back-substitutions"]
TIMES = collections.defaultdict(list)
COUNTS = {"dots": 0, "weighed": [], "new": [], "again": []}


def timed(owner, name, label):
    """Replace ``owner.name`` by the same call, its wall time appended to TIMES[label]."""
    plain = getattr(owner, name)

    def call(*args, **kwargs):
        start = time.perf_counter()
        try:
            return plain(*args, **kwargs)
        finally:
            TIMES[label].append(time.perf_counter() - start)

    setattr(owner, name, call)
    return call


def counted_dots(plain):
    """``SparseColumns.dots_many`` adding its entries read x right-hand sides to COUNTS."""
    def dots_many(self, dense, start=0):
        COUNTS["dots"] += int(self._offsets[self._count] - self._offsets[start]) * dense.shape[1]
        return plain(self, dense, start)
    return dots_many


def counted_flexibilities(plain):
    """``breaks.flexibilities`` counting the candidates weighed, new and weighed before."""
    previous = set()  # the contacts weighed at the move before

    def flexibilities(ref, base, contacts):
        COUNTS["weighed"].append(len(contacts))
        COUNTS["new"].append(sum(c not in ref._split for c in contacts))
        COUNTS["again"].append(len(previous & set(contacts)))
        previous.clear()
        previous.update(contacts)
        return plain(ref, base, contacts)
    return flexibilities


def instrument():
    low_rank.SparseColumns.dots_many = counted_dots(low_rank.SparseColumns.dots_many)
    implicit.flexibilities = counted_flexibilities(breaks.flexibilities)
    implicit.flexibilities = timed(implicit, "flexibilities", "flexibilities")
    timed(tipsearch.TipSearch, "next_tips", "next-tip search")
    timed(factor.SparseFactor, "split_many", "forward solves (split_many)")
    timed(low_rank.Base, "couplings", "couplings")
    timed(factor.SparseFactor, "partial_solve", "openings: forward combination")
    timed(factor.SparseFactor, "solve_at", "openings: back-substitutions")


def report():
    moves = len(TIMES["next-tip search"])
    print(f"\n{moves} tip moves; per move: median and total (ms), calls")
    for label in LABELS:
        ms = 1e3 * np.asarray(TIMES[label])
        per_move = ms.sum() / max(moves, 1)
        median = np.median(ms) if len(ms) else 0.0
        print(f"  {label:32s} {per_move:8.2f} ms a move (median call {median:7.2f}, "
              f"total {ms.sum():9.1f}, {len(ms)} calls)")
    if COUNTS["weighed"]:
        print(f"  candidates weighed a move {np.mean(COUNTS['weighed']):.1f}, new to the factors "
              f"{np.mean(COUNTS['new']):.1f}, weighed at the move before "
              f"{np.mean(COUNTS['again']):.1f}")
    print(f"  couplings' dots: {COUNTS['dots']:.3e} entries read x right-hand sides")


def main():
    args = sys.argv[1:]
    with tempfile.TemporaryDirectory() as tmp:
        if args[:1] == ["--diameter"]:
            sys.path.insert(0, str(ROOT / "benchmarks"))
            from scale import case_file

            args = [str(case_file(tmp, float(args[1]))), "-o", str(Path(tmp) / "out.h5"),
                    *args[2:]]
        instrument()
        from demfat.cli import main as cli

        sys.argv = ["demfat", "run", *args]
        try:
            cli()
        except SystemExit as exc:
            if exc.code:
                raise
        report()


if __name__ == "__main__":
    main()
