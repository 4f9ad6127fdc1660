"""`demfat run`: a case file in, a results file out."""

import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from demfat import ahead, interrupt
from demfat.case import Case, CaseError
from demfat.damage import paris_rate
from demfat.fatigue import FatigueSettings, run_fatigue
from demfat.files import result_lock, temporary
from demfat.frames import FrameRecorder
from demfat.results import ResultWriter, check_output
from demfat.resume import check_resumable
from demfat.solvers import make_solver
from demfat.errors import InputError, SolverFailure
from demfat.specimen import Specimen, square_beam, square_plate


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
    written: bool = True  #: False: the run ended before its first step and wrote nothing
    model: dict = None  #: packing figures and elastic calibration (Specimen.model)

    def model_text(self) -> str:
        """Packing figures and the elastic constants reached, for the summary."""
        m = self.model or {}
        if not m:
            return ""
        text = (f"{m['packing']} packing, fraction {m['packing_fraction']:.3f}, coordination "
                f"{m['coordination']:.2f}, {m['n_bonds']} bonds")
        if m.get("rattlers"):
            text += f", {m['rattlers']} rattlers removed"
        text += f"; E = {m['E_model'] / 1e9:.4g} GPa, nu = {m['nu_model']:.4f}"
        if "E_target" in m:
            text += f" (targets {m['E_target'] / 1e9:.4g} GPa, {m['nu_target']:.4g})"
        return text

    def timing_text(self) -> str:
        t = self.timing or {}
        if not t:
            return ""
        return (f"build {t['build']:.2f} s, solver set-up {t['setup']:.2f} s, loop "
                f"{t['loop']:.2f} s ({t['tip_moves']:.2f} s in tip moves), output "
                f"{t['output']:.2f} s")


def build_specimen(case: Case) -> Specimen:
    """The specimen a case describes (the plate of Sec. 4.1 or the beam of Sec. 4.2) on the
    case's packing, with bond stiffnesses calibrated to the case's E and nu; the case's
    [[crack]] tables, when given, replace its built-in initial crack."""
    specimen = _built_in_specimen(case)
    if case.cracks:
        from demfat.crackspec import apply_cracks

        specimen = apply_cracks(specimen, case.cracks)
    return specimen


def _built_in_specimen(case: Case) -> Specimen:
    """The specimen a case describes (the plate of Sec. 4.1 or the beam of Sec. 4.2) on the
    case's packing, with bond stiffnesses calibrated to the case's E and nu."""
    from dataclasses import replace

    sp, pk = case.specimen, case.packing
    if pk.kind == "square" and sp.kind in ("plate", "beam"):
        if case.is_beam:
            p = np.nan if sp.initial_p is None else sp.initial_p
            specimen = square_beam(sp.depth, sp.span, sp.length, sp.thickness, pk.diameter,
                                   sp.crack_length, case.loading.force, case.kn, case.ks,
                                   case.platen_width, p)
        else:
            specimen = square_plate(sp.width, sp.height, sp.thickness, pk.diameter,
                                    sp.crack_length, case.loading.sigma, case.kn, case.ks,
                                    sp.crack_edges)
        n = specimen.packing.n_particles
        model = dict(packing="square", n_bonds=specimen.packing.n_contacts,
                     coordination=2 * specimen.packing.n_contacts / n,
                     packing_fraction=float(np.pi / 4), E_model=case.kn / sp.thickness,
                     nu_model=0.0, E_target=case.material.E, nu_target=0.0)
        return replace(specimen, model=model)
    return _general_specimen(case)


def _general_specimen(case: Case) -> Specimen:
    """A specimen on a packing filling the specimen's box (hexagonal or random; square for
    the kinds other than the plate and beam), its bonds calibrated to E and nu
    (demfat.calibration)."""
    from dataclasses import replace

    from demfat.calibration import calibrate
    from demfat.generators import build_packing
    from demfat.specimen import beam, outline, plate

    sp, mat = case.specimen, case.material
    from demfat.specimens import specimen_of

    packing, stats = build_packing(case.packing, *case.box)
    pk = case.packing
    statistics = (pk.size_ratio, pk.gap_tolerance) if pk.kind == "random" else None
    cal = calibrate(packing, pk.kind, sp.thickness, mat.E, mat.nu, mat.kn, mat.ks,
                    statistics=statistics)
    x0, y0, x1, y1 = outline(packing)
    if sp.kind not in ("plate", "beam"):  # calibrated on the whole box, then shaped
        specimen, stats = specimen_of(case, packing, stats, cal.kn, cal.ks)
    elif case.is_beam:
        p = np.nan if sp.initial_p is None else sp.initial_p
        specimen = beam(packing, y1 - y0, sp.span, x1 - x0, sp.thickness, sp.crack_length,
                        case.loading.force, cal.kn, cal.ks, case.platen_width, p)
    else:
        specimen = plate(packing, x1 - x0, y1 - y0, sp.thickness, sp.crack_length,
                         case.loading.sigma, cal.kn, cal.ks, sp.crack_edges)
    model = dict(packing=stats.kind, n_bonds=stats.n_bonds, coordination=stats.coordination,
                 packing_fraction=stats.packing_fraction, rattlers=stats.rattlers,
                 E_model=cal.E_model, nu_model=cal.nu_model, E_c=cal.E_c, kappa=cal.kappa,
                 calibrated=cal.targeted)
    if cal.targeted:
        model.update(E_target=mat.E, nu_target=mat.nu)
    if stats.seed is not None:
        model["seed"] = stats.seed
    return replace(specimen, model=model)


def fatigue_settings(case: Case) -> FatigueSettings:
    fa, pa = case.fatigue, case.paris
    return FatigueSettings(modulus=case.material.E, paris_c=pa.C, paris_m=pa.M, k_ref=pa.K_ref,
                           d1=fa.D1, dD_max=fa.step_cap, scheme=fa.scheme,
                           step_control=fa.step_control, rtol=fa.rtol, a_rel_max=fa.a_rel_max,
                           n_max=fa.N_max, max_steps=fa.max_steps, n_start=fa.N0,
                           tip_radius=fa.tip_radius, tip_rule=fa.tip_rule,
                           spectrum=case.spectrum)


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


def check_first_rate(case: Case) -> None:
    """Refuse a case whose Paris rate (Eq. 16) at the initial crack is not a usable float:
    with G = K^2/E of the LEFM formula at a0 + d/2 (Eq. 17; beam: Guinea et al.), the rate must
    be finite and the cycles to cross the first contact, d / rate, finite (each key may be
    within its bounds and the combination still overflow: C, M, K_ref, the load and E); under
    a spectrum, the rate of its largest block too."""
    from demfat.specimens import k_solution, stress_intensity
    from demfat.theory import beam_k, plate_k

    sp, d = case.specimen, case.packing.diameter
    if sp.kind == "polygon":  # no K solution to estimate the first rate with
        return
    a = sp.crack_length + d / 2
    if case.is_beam:
        k = beam_k(a, case.ref_length, sp.span, sp.thickness, case.loading.force)
    elif k_solution(case):
        k = stress_intensity(case, a)
    else:
        k = plate_k(a, case.ref_length, case.loading.sigma)
    pa, modulus = case.paris, case.material.E
    with np.errstate(all="ignore"):
        k, modulus = np.float64(k), np.float64(modulus)  # numpy floats overflow to inf
        rate = float(paris_rate.py_func(k * k / modulus, modulus, pa.C, pa.M, pa.K_ref))
        cycles = d / rate if rate > 0 else np.inf
        spectrum = case.spectrum  # its largest block multiplies the rate by phi_max
        fastest = rate * float(np.max(spectrum.rate_factor)) if spectrum else rate
    if np.isfinite(rate) and rate > 0 and np.isfinite(cycles) and not np.isfinite(fastest):
        raise CaseError(f"{case.source}: [loading] the largest block of the spectrum multiplies "
                        f"the Paris rate (Eq. 16) at the initial crack, {rate:g} m/cycle, by "
                        f"(s g(R))^M and gives {fastest:g}: not a number the loop can step "
                        "with; check the blocks' max against the reference load, and M")
    if not (np.isfinite(rate) and rate > 0 and np.isfinite(cycles)):
        raise CaseError(f"{case.source}: [paris] C = {pa.C:g}, M = {pa.M:g}, K_ref = "
                        f"{pa.K_ref:g} with the load give a Paris rate (Eq. 16) of {rate:g} "
                        f"m/cycle at the initial crack (K = {float(k):.4g} Pa m^0.5): not a "
                        "number the loop can step with; check C, M, K_ref and the load")


def run_case(case: Case, output=None, force=False, on_progress=None,
             should_stop=None, resume=None, stop_after=None) -> RunSummary:
    """Build the lattice, run the Sec. 3.2 fatigue loop and write the results file.

    The output is locked for the run's life (a second writer is refused) and written to a
    unique temporary file renamed over it at the end. ``should_stop()`` is polled during the
    set-up (every 0.1 s, the set-up running in a worker thread) and once per step; when it
    returns True the run ends with status interrupted, keeping what it computed. A run that
    ends before its first history row (interrupted or failed in the set-up) writes nothing:
    an earlier result stays as it was.

    ``resume``: a result of this case whose run was interrupted (``demfat.resume``); the run
    goes on from its loop state and is written to ``output`` or, by default, over ``resume``
    itself (atomically, under its lock), the history identical to an uninterrupted run's.
    ``stop_after`` = K: the run stops as on Ctrl-C after its step K.
    """
    source = None if resume is None else Path(resume)
    path = Path(output) if output is not None else source or case.output_path
    in_place = source is not None and path.exists() and path.samefile(source)
    if not in_place:
        check_output(path, force, case.source)
    if source is not None:
        check_resumable(case, source)  # refused before any set-up
    check_first_rate(case)
    case.spectrum  # a history's CSV is read and checked before any file is written
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{path}: cannot create its folder ({exc.strerror})") from None
    with ExitStack() as locks:
        locks.enter_context(result_lock(path))
        if not in_place:
            check_output(path, force, case.source)  # again: a run may have ended meanwhile
        previous = None
        if source is not None:
            if not in_place:
                locks.enter_context(result_lock(source))
            previous = check_resumable(case, source)  # again, under the lock
        tmp = temporary(path)
        try:
            return _run_locked(case, path, tmp, on_progress, should_stop, previous,
                               stop_after)
        finally:
            tmp.unlink(missing_ok=True)


def _set_up(case):
    """The specimen, its solver (the factorisation) and the intact delta_bar, with times."""
    start = time.perf_counter()
    ahead.start_for(case)  # a first run: its compiled steps compile meanwhile on another core
    specimen = build_specimen(case)
    t_build = time.perf_counter() - start
    solver = make_solver(case.solver.kind, specimen, case.solver, case.material.density)
    t_setup = time.perf_counter() - start - t_build
    # The plate's closed form equals its intact solve to round-off (tested), and costs
    # nothing; intact_delta_bar() is the general route (the beam).
    dbar0 = specimen.delta_bar_intact
    if dbar0 is None:
        dbar0 = intact_delta_bar(solver, specimen)
    return specimen, solver, dbar0, t_build, t_setup


def _ended_early(case, path, status, reason, wall):
    """The summary of a run that ended before its first history row (nothing written)."""
    reason += "; no result written" + (" (the earlier result is unchanged)" if path.exists()
                                       else "")
    return RunSummary(case.case.name, path, status, reason, 0, 0.0, float("nan"), float("nan"),
                      float("nan"), case.n_particles, 0, case.solver.kind, wall, written=False)


def _run_locked(case, path, tmp, on_progress, should_stop, previous=None, stop_after=None):
    """The run (``previous``: the Result, state arrays and attributes it resumes from)."""
    start = time.perf_counter()
    try:
        specimen, solver, dbar0, t_build, t_setup = interrupt.call(
            _set_up, case, should_stop=should_stop)
    except SolverFailure as exc:
        return _ended_early(case, path, "failed", str(exc), time.perf_counter() - start)
    except KeyboardInterrupt:
        return _ended_early(case, path, "interrupted", "interrupted by the user during the "
                            "set-up", time.perf_counter() - start)
    if previous is None:
        writer = ResultWriter(path, case, specimen, specimen.n_tips, tmp)
        writer.set_lattice_attrs(delta_bar_intact=dbar0)
        last, resume, resumes = {}, None, 0
    else:
        result, arrays, attrs = previous
        writer = ResultWriter.continuing(path, result.path, specimen, tmp, attrs["rows"],
                                         attrs.get("frames", 0))
        rows = attrs["rows"]
        last = {k: v[rows - 1] for k, v in result.history.items()}
        last["first_ratio"] = result.history["delta_ratio"][0]
        resume, resumes = (arrays, attrs), int(result.attrs.get("resumes", 0)) + 1

    def on_records(rows):
        writer.append(rows)
        last.update({k: v[-1] for k, v in rows.items()})
        last.setdefault("first_ratio", rows["delta_ratio"][0])

    if should_stop is not None and should_stop():
        writer.discard()
        return _ended_early(case, path, "interrupted", "interrupted by the user during the "
                            "set-up", time.perf_counter() - start)
    try:
        frames = None
        if case.output.frames:
            frames = FrameRecorder(specimen, case.output.frames, writer.add_frame)
            if resume is None:
                frames.start(solver, case.fatigue.N0)
            else:
                frames.restore(resume[1])

        def on_state(arrays, attrs):
            writer.write_state(arrays, dict(attrs, **(frames.state() if frames else {})))

        outcome = run_fatigue(specimen, solver, fatigue_settings(case), dbar0,
                              on_records=on_records, on_progress=on_progress,
                              should_stop=should_stop, on_tip_move=frames, on_state=on_state,
                              resume=resume, stop_after=stop_after)
        if frames is not None and outcome.status == "complete":
            frames.finish(solver, outcome.n_cycles, outcome.a_rel * specimen.ref_length,
                          sum(len(p) for p in outcome.crack_paths))
    except BaseException:
        writer.discard()
        raise
    if not last:  # no history row: nothing computed worth keeping
        writer.discard()
        return _ended_early(case, path, outcome.status, outcome.stop_reason,
                            time.perf_counter() - start)
    t_finish = time.perf_counter()
    per_contact = [n for tip in outcome.contact_steps for n in tip]
    stats = solver.stats()
    info = (f"{stats['sweeps_total']} sweeps in {stats['solves']} solves "
            f"({stats['sweeps_total'] / max(stats['solves'], 1):.0f} per solve), last "
            f"unbalanced-force ratio {stats['last_ratio']:.2g}") if stats else ""
    tip = outcome.initial_tip
    tip_text = (f"a_c0 = {1e3 * tip['a_c0']:.4g} mm, p = {tip['p']:.4g} ({tip['p_source']}) "
                f"-> D = {tip['D']:.4f}; the model's own p = {tip['p_model']:.4g} places it at "
                f"a_c = {1e3 * tip['a_c']:.4g} mm (Eq. 12)" if tip else "")
    tip_attrs = {f"initial_tip_{k}": v for k, v in tip.items()} if tip else {}
    writer.finish(outcome.status, outcome.stop_reason, outcome.damage, outcome.crack_paths,
                  outcome.contact_steps, events=outcome.events,
                  **{f"solver_{k}": v for k, v in stats.items()},
                  **tip_attrs, resumes=resumes,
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
                      specimen.kind, specimen.dimensions, tip_text, timing,
                      model=specimen.model)
