"""`demfat run`: a case file in, a results file out."""

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from demfat.case import Case
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.frames import FrameRecorder
from demfat.results import ResultWriter, check_output
from demfat.solvers import make_solver
from demfat.errors import SolverFailure
from demfat.specimen import Specimen, beam, plate


@dataclass
class RunSummary:
    """What the command line prints after a run."""

    case_name: str
    path: Path
    status: str
    stop_reason: str
    steps: int
    n_cycles: float
    a_rel: float
    delta_ratio_initial: float
    delta_ratio_final: float
    n_particles: int
    n_contacts: int
    solver: str
    wall_time: float
    solver_info: str = ""  #: explicit solver: sweeps and convergence
    kind: str = "plate"
    dimensions: dict = None  #: effective dimensions after rounding to whole particles, m
    initial_tip: str = ""  #: the partial initial crack's tip: a_c0, p used and D
    timing: dict = None  #: s: build, solver set-up (factorisation), loop, tip moves, output

    def timing_text(self) -> str:
        t = self.timing or {}
        if not t:
            return ""
        return (f"build {t['build']:.2f} s, solver set-up {t['setup']:.2f} s, loop "
                f"{t['loop']:.2f} s ({t['tip_moves']:.2f} s in tip moves), output "
                f"{t['output']:.2f} s")


def build_specimen(case: Case) -> Specimen:
    """The specimen a case describes (the plate of Sec. 4.1 or the beam of Sec. 4.2)."""
    sp = case.specimen
    if case.is_beam:
        p = np.nan if sp.initial_p is None else sp.initial_p
        return beam(sp.depth, sp.span, sp.length, sp.thickness, case.packing.diameter,
                    sp.crack_length, case.loading.force, case.kn, case.ks, case.platen_width,
                    p)
    return plate(sp.width, sp.height, sp.thickness, case.packing.diameter, sp.crack_length,
                 case.loading.sigma, case.kn, case.ks)


def fatigue_settings(case: Case) -> FatigueSettings:
    fa, pa = case.fatigue, case.paris
    return FatigueSettings(modulus=case.material.E, paris_c=pa.C, paris_m=pa.M, k_ref=pa.K_ref,
                           d1=fa.D1, dD_max=fa.step_cap, scheme=fa.scheme,
                           step_control=fa.step_control, rtol=fa.rtol, a_rel_max=fa.a_rel_max,
                           n_max=fa.N_max, max_steps=fa.max_steps, n_start=fa.N0)


def intact_delta_bar(solver, specimen) -> float:
    """The model's own delta_bar with every contact intact (the initial crack restored),
    solved through the solver's low-rank update."""
    cracked = np.flatnonzero(specimen.damage0)
    if not len(cracked):
        return solver.delta_bar()
    solver.set_damage(cracked, 0.0)
    value = solver.delta_bar()
    solver.set_damage(cracked, specimen.damage0[cracked])
    return value


def run_case(case: Case, output=None, force=False, on_progress=None,
             should_stop=None) -> RunSummary:
    """Build the lattice, run the Sec. 3.2 fatigue loop and write the results file.

    ``should_stop()`` is polled once per step (and after the set-up); when it returns True the
    run ends with status interrupted, keeping what it computed.
    """
    path = Path(output) if output is not None else case.output_path
    check_output(path, force)
    start = time.perf_counter()
    specimen = build_specimen(case)
    writer = ResultWriter(path, case, specimen, specimen.n_tips)
    last = {}

    def on_records(rows):
        writer.append(rows)
        last.update({k: v[-1] for k, v in rows.items()})
        last.setdefault("first_ratio", rows["delta_ratio"][0])

    t_build = time.perf_counter() - start
    try:
        solver = make_solver(case.solver.kind, specimen, case.solver, case.material.density)
        t_setup = time.perf_counter() - start - t_build
        # The plate's closed form equals its intact solve to round-off (tested), and costs
        # nothing; intact_delta_bar() is the general route (the beam).
        dbar0 = specimen.intact_delta_bar()
        if dbar0 is None:
            dbar0 = intact_delta_bar(solver, specimen)
        writer.set_lattice_attrs(delta_bar_intact=dbar0)
        if should_stop is not None and should_stop():
            raise KeyboardInterrupt
        frames = None
        if case.output.frames:
            frames = FrameRecorder(specimen, case.output.frames, writer.add_frame)
            frames.start(solver, case.fatigue.N0)
        outcome = run_fatigue(specimen, solver, fatigue_settings(case), dbar0,
                              on_records=on_records, on_progress=on_progress,
                              should_stop=should_stop, on_tip_move=frames)
        if frames is not None and outcome.status == "complete":
            frames.finish(solver, outcome.n_cycles, outcome.a_rel * specimen.ref_length,
                          sum(len(p) for p in outcome.crack_paths))
    except (SolverFailure, KeyboardInterrupt) as exc:
        wall = time.perf_counter() - start
        status, reason = ("failed", str(exc)) if isinstance(exc, SolverFailure) else (
            "interrupted", "interrupted by the user before the first step")
        writer.finish(status, reason, wall_time=wall)
        return RunSummary(case.case.name, path, status, reason, 0, 0.0, float("nan"),
                          float("nan"), float("nan"), specimen.packing.n_particles,
                          specimen.packing.n_contacts, case.solver.kind, wall)
    except BaseException:
        writer.discard()
        raise
    t_finish = time.perf_counter()
    per_contact = [n for tip in outcome.contact_steps for n in tip]
    stats = {k: getattr(solver, k) for k in ("sweeps_total", "solves", "dt", "last_ratio")
             if hasattr(solver, k)}
    info = (f"{stats['sweeps_total']} sweeps in {stats['solves']} solves "
            f"({stats['sweeps_total'] / max(stats['solves'], 1):.0f} per solve), last "
            f"unbalanced-force ratio {stats['last_ratio']:.2g}") if stats else ""
    tip = outcome.initial_tip
    tip_text = (f"a_c0 = {1e3 * tip['a_c0']:.4g} mm, p = {tip['p']:.4g} ({tip['p_source']}) "
                f"-> D = {tip['D']:.4f}; the model's own p = {tip['p_model']:.4g} places it at "
                f"a_c = {1e3 * tip['a_c']:.4g} mm (Eq. 12)" if tip else "")
    tip_attrs = {f"initial_tip_{k}": v for k, v in tip.items()} if tip else {}
    writer.finish(outcome.status, outcome.stop_reason, outcome.damage, outcome.crack_paths,
                  outcome.contact_steps, **{f"solver_{k}": v for k, v in stats.items()},
                  **tip_attrs,
                  wall_time=t_finish - start, time_build=t_build, time_setup=t_setup,
                  time_loop=outcome.wall_time, time_tip_moves=outcome.tip_move_time,
                  tip_moves=outcome.tip_moves, final_N=outcome.n_cycles,
                  final_a_rel=outcome.a_rel,
                  steps_per_contact=float(np.mean(per_contact)) if per_contact else np.nan)
    wall = time.perf_counter() - start
    timing = dict(build=t_build, setup=t_setup, loop=outcome.wall_time,
                  tip_moves=outcome.tip_move_time, n_tip_moves=outcome.tip_moves,
                  output=wall - (t_finish - start))
    return RunSummary(case.case.name, path, outcome.status, outcome.stop_reason, outcome.steps,
                      outcome.n_cycles, outcome.a_rel, float(last.get("first_ratio", np.nan)),
                      float(last.get("delta_ratio", np.nan)), specimen.packing.n_particles,
                      specimen.packing.n_contacts, case.solver.kind, wall, info,
                      specimen.kind, specimen.dimensions, tip_text, timing)
