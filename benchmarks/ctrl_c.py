"""Ctrl-C latency of `demfat run` on the Sec. 4.1 plate: SIGINT sent at several delays after
CHOLMOD's factorisation starts (a line on stderr marks the moment: marked_run.py) or after
the process starts (``--from start``: any point of the run, the fatigue loop included), and
the seconds from the signal to the process's exit. Each delay runs in a fresh process of the
tree given (its demfat is imported from there), so two trees are interleaved in one command.

    python benchmarks/ctrl_c.py [--diameter 0.25] [--delays 0.2 1 2 4] [--trees . /other/tree]
        [--repeat 1] [--from factorisation|start]

Printed per run: tree, delay (s after that moment), latency (s), exit code,
and whether the factorisation had ended before the signal (not known with ``--from start``).
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import tomli_w

MARKED_RUN = Path(__file__).with_name("marked_run.py")


def one(tree, case, out, delay, since="factorisation"):
    """(latency s, exit code, factorisation ended before the signal) of one run."""
    env = dict(os.environ, PYTHONPATH=str(tree))  # the tree's demfat, not the installed one
    # From the start: the plain command (the markers' imports would come before its own).
    command = [str(MARKED_RUN)] if since == "factorisation" else ["-m", "demfat"]
    proc = subprocess.Popen([sys.executable, *command, "run", str(case), "-o", str(out), "-q",
                             "--force"], cwd=tree, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    while since == "factorisation" and "marker: factorising" not in proc.stderr.readline():
        if proc.poll() is not None:
            raise SystemExit(f"{tree}: the run ended before its factorisation")
    time.sleep(delay)
    sent = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=600)
    return time.monotonic() - sent, proc.returncode, "marker: factorised" in err


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--diameter", type=float, default=0.25, help="mm")
    parser.add_argument("--delays", type=float, nargs="+", default=[0.2, 1.0, 2.0, 4.0])
    parser.add_argument("--trees", nargs="+", default=["."])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--from", dest="since", choices=["factorisation", "start"],
                        default="factorisation")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from demfat.paper import plate_case

    case = plate_case(1)
    case["packing"]["diameter"] = args.diameter * 1e-3
    case["case"]["name"] = "ctrl_c"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ctrl_c.toml"
        path.write_text(tomli_w.dumps(case))
        print(f"{'tree':<24} {'delay s':>8} {'latency s':>10} {'exit':>5}  factorisation")
        for _ in range(args.repeat):
            for delay in args.delays:
                for tree in args.trees:
                    latency, code, ended = one(Path(tree).resolve(), path,
                                               Path(tmp) / "out.h5", delay, args.since)
                    where = ("-" if args.since == "start" else
                             "ended before" if ended else "running")
                    print(f"{str(tree)[-24:]:<24} {delay:8.2f} {latency:10.3f} {code:5d}  "
                          f"{where}", flush=True)


if __name__ == "__main__":
    main()
