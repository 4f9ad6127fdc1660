"""Wall time of a sweep on the embedded dask cluster against the same runs one after another.

The sweep varies one key of a case over --runs values (default: [paris] C of plate_d1 over
16 values, from 1e-12 up by 1 % each). Each repeat times, in this order and on this machine:

- ``sequential``: one `demfat run` process per run case, one after another;
- ``one worker``: `demfat sweep --workers 1` (the runs one after another in one worker);
- ``sweep``: `demfat sweep` (the default: one worker process per core);
- ``external``: the same sweep sent with ``--scheduler`` to a `dask scheduler` and two
  `dask worker --no-nanny` processes of one thread started here on 127.0.0.1; with
  ``--kill-worker`` one worker is killed (SIGKILL) once two results exist and a run is under
  way. The results are checked to open, no ``.partial`` file may be left, and the rerun
  against the scheduler (every run skipped) is timed.

It prints the medians and the ratios sweep / sequential and sweep / one worker, checks that
the three give the same N of every run bit for bit, and times the same sweep command once more
(every run skipped). Numba caches are warmed first. ``--seeds`` varies ``packing.seed`` over
1 .. --runs instead (a seed ensemble; give a random-packing case), ``--modes`` picks what is
timed.

    python benchmarks/sweep.py [--case plate_d1] [--key paris.C] [--runs 16] [--repeat 3]
        [--seeds] [--modes sequential "one worker" sweep]
    python benchmarks/sweep.py --case plate_random_d1 --seeds --modes sequential sweep
    python benchmarks/sweep.py --case plate_random_d1 --seeds --repeat 1 --modes sweep \
        external --kill-worker
"""

import argparse
import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from demfat.results import open_result  # noqa: E402
from demfat.sweep import load_sweep  # noqa: E402


def timed(cmd, ok=(0,)):
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "demfat", *map(str, cmd)],
                          capture_output=True, text=True)
    if proc.returncode not in ok:
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}\n{proc.stderr}")
    return time.perf_counter() - start


@contextlib.contextmanager
def cluster(folder):
    """A scheduler and two one-thread workers on 127.0.0.1 (free ports): (address, workers)."""
    folder.mkdir()
    dask = os.path.join(os.path.dirname(sys.executable), "dask")
    info = folder / "scheduler.json"
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", info],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)]
    try:
        while not info.exists():
            time.sleep(0.1)
        address = json.loads(info.read_text())["address"]
        logs = [folder / f"worker{k}.log" for k in range(2)]
        for log in logs:
            with open(log, "w") as f:
                procs.append(subprocess.Popen([dask, "worker", address, "--nthreads", "1",
                                               "--no-nanny", "--no-dashboard"], stdout=f,
                                              stderr=subprocess.STDOUT, start_new_session=True))
        while not all("Registered to" in log.read_text() for log in logs):
            time.sleep(0.1)
        yield address, procs[1:]
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def _kill_when_under_way(runs, worker):
    """A thread that kills ``worker`` once ``runs`` holds two results and a ``.partial``."""
    def watch():
        while not (runs.exists() and len(list(runs.glob("*.h5"))) >= 2
                   and list(runs.glob("*.partial"))):
            time.sleep(0.05)
        os.killpg(worker.pid, signal.SIGKILL)
        print("external: one worker killed mid-sweep", flush=True)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="plate_d1")
    parser.add_argument("--key", default="paris.C")
    parser.add_argument("--runs", type=int, default=16)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--seeds", action="store_true")
    parser.add_argument("--modes", nargs="+", default=["sequential", "one worker", "sweep"],
                        choices=["sequential", "one worker", "sweep", "external"])
    parser.add_argument("--kill-worker", action="store_true")
    args = parser.parse_args()
    vary = (f"packing.seed = {{ first = 1, last = {args.runs} }}" if args.seeds else
            f"{args.key} = {{start = 1e-12, stop = {1e-12 * 1.01 ** (args.runs - 1)!r}, "
            f"num = {args.runs}}}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sweep = tmp / "sweep.toml"
        sweep.write_text(f'base = "{ROOT / "cases" / args.case}.toml"\n[vary]\n{vary}\n')
        plan = load_sweep(sweep, tmp / "plan")
        cases = []
        for run in plan.runs:
            path = tmp / f"run{run.index}.toml"
            path.write_text(run.text)
            cases.append(path)
        timed(["run", cases[0], "-o", tmp / "warm.h5", "--force", "--quiet"])
        times = {mode: [] for mode in args.modes}
        lives = {}
        for k in range(args.repeat):
            if "sequential" in times:
                start = time.perf_counter()
                for i, case in enumerate(cases):
                    timed(["run", case, "-o", tmp / f"seq{i}.h5", "--force", "--quiet"])
                times["sequential"].append(time.perf_counter() - start)
                lives["sequential"] = [open_result(tmp / f"seq{i}.h5").history["N"][-1]
                                       for i in range(len(cases))]
            for label, extra in (("one worker", ["--workers", "1"]), ("sweep", [])):
                if label not in times:
                    continue
                out = tmp / f"{label.replace(' ', '_')}{k}"
                times[label].append(timed(["sweep", sweep, "-o", out, "--quiet", *extra]))
                lives[label] = [open_result(out / "runs" / r.path.name).history["N"][-1]
                                for r in plan.runs]
            if "external" in times:
                out = tmp / f"external{k}"
                with cluster(tmp / f"cluster{k}") as (address, workers):
                    killer = (_kill_when_under_way(out / "runs", workers[1])
                              if args.kill_worker else None)
                    times["external"].append(timed(["sweep", sweep, "-o", out, "--quiet",
                                                    "--scheduler", address]))
                    if killer is not None:
                        killer.join()
                    runs = [out / "runs" / r.path.name for r in plan.runs]
                    lives["external"] = [open_result(r).history["N"][-1] for r in runs]
                    left = len(list((out / "runs").glob("*.partial")))
                    rerun = timed(["sweep", sweep, "-o", out, "--quiet", "--scheduler", address])
                    print(f"external: {len(runs)} results open, .partial files left: {left}; "
                          f"rerun (all skipped) {rerun:.2f} s", flush=True)
            print(f"repeat {k}: " + ", ".join(f"{n} {t[-1]:.2f} s" for n, t in times.items()),
                  flush=True)
        first = next(iter(lives.values()))
        same = all(np.array_equal(first, v) for v in lives.values())
        med = {n: statistics.median(t) for n, t in times.items()}
        print(f"{len(cases)} runs of {args.case} over {vary.split(' =')[0]}, medians of "
              f"{args.repeat}: " + ", ".join(f"{n} {t:.2f} s" for n, t in med.items()))
        ratios = [f"{n} / {b} = {med[n] / med[b]:.3f}" for n, b in
                  (("sweep", "sequential"), ("sweep", "one worker")) if n in med and b in med]
        print("; ".join(ratios) + f"; final N identical in all: {same}")
        if "sweep" in times:
            done = tmp / f"sweep{args.repeat - 1}"
            print(f"rerun of the completed sweep (all skipped): "
                  f"{timed(['sweep', sweep, '-o', done, '--quiet'], ok=(0, 1)):.2f} s")


if __name__ == "__main__":
    main()
