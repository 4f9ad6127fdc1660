"""The fatigue loop of Sec. 3.2, per crack tip, with one global cycle count N: the driver.

Each tip holds its contact, damage D, sub-particle extension a_c and the last two states
(delta, F) of its contact (``demfat.tips``). Per step:

(a)-(e) p, U_c, G (Eq. 8), da_c/dN (Eq. 16) and dD/dN (Eq. 14) for every tip;
        the cycle increment dN is the largest for which no tip's dD exceeds ``dD_max`` and no
        tip passes D = 1 (the step that ends a contact lands on D = 1);
(f)     D += dD, a_c += da_c;
(g)     a new quasi-static solve gives the next (delta, F).

The two schemes that integrate this are in ``demfat.schemes``; both run compiled between tip
moves when the solver offers its tips' system (``demfat.compiled_steps``, with the kernels of
``demfat.stepping`` and ``demfat.consistent_steps``). A contact starts (Sec. 3.2) by recording
(delta_0, F_0) at D = 0, imposing D_1, solving and taking p from the two points and a_c1 from
Eq. 12 (``tips.start_contacts``); a partial initial crack (the beam of Sec. 4.2) starts from
its initial damage (``tips.init_partial``). When D reaches 1 the contact is broken, the crack
gains the contact's extension length l_c (its facet projected on the crack direction; d on the
square lattice), and the next tip is the intact contact of largest tensile normal force within
4 mean diameters of the old tip (``demfat.tipsearch``). The crack length of a tip is a = a0 +
(l_c of the contacts broken) + a_c.

Under a loading spectrum (``FatigueSettings.spectrum``, docs/spectra.md) each step runs in one
block (``demfat.blocks``): C times the block's rate factor, the step ending at the block's
boundary, tips below dK_th not growing; the compiled paper-scheme steps are not used then.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from demfat import loopstate, schemes, stepping
from demfat.compiled_steps import (BREAK_TOLERANCE, compiled_consistent_steps,
                                   compiled_steps, step_columns, tip_columns)
from demfat.crackfront import CrackFronts, initiate
from demfat.blocks import Blocks, SpectrumStop
from demfat.errors import SingularStiffness, SolverFailure
from demfat.schemes import FinalFracture
from demfat.tips import TipState, init_partial, start_contacts
from demfat.tipsearch import TipSearch

#: s of wall time at least between two states stored after blocks of rows (the first step and
#: a stop always store one): a short run does not pay for checkpoints it would never resume.
STATE_INTERVAL = 1.0

#: Datasets of the history, one row per step: name -> (per tip, units, description).
HISTORY = {
    "N": (False, "cycles", "number of loading cycles"),
    "dN": (False, "cycles", "cycle increment of the step"),
    "a": (False, "m", "crack length, mean of the tips"),
    "a_rel": (False, "1", "a / b (plate) or a / H (beam)"),
    "delta_bar": (False, "m", "displacement measure: mean top minus mean bottom row (plate); "
                              "load-point deflection relative to the supports (beam)"),
    "delta_ratio": (False, "1", "delta_bar of the intact model / delta_bar"),
    "tip_a": (True, "m", "crack length of each tip, a0 + broken l_c + a_c"),
    "tip_D": (True, "1", "damage D of each tip contact after the step"),
    "tip_a_c": (True, "m", "sub-particle crack extension a_c of each tip after the step"),
    "tip_p": (True, "1", "force release variable p used for the step (Sec. 3.2 a)"),
    "tip_G": (True, "J/m^2", "energy release rate G used for the step (Sec. 3.2 c, Eq. 8)"),
    "tip_contact": (True, "index", "contact of each tip during the step"),
    "sweeps": (False, "sweeps", "explicit solver sweeps spent on the step (0: implicit)"),
    "block": (False, "index", "block of the loading spectrum the step ran in (0: constant "
                              "amplitude)"),
    "load_factor": (False, "1", "peak load of that block / the reference load (the state "
                                "and G of the other rows are those of the reference load)"),
}
#: History datasets of integers.
INTEGER_HISTORY = ("tip_contact", "sweeps", "block")


@dataclass(frozen=True)
class FatigueSettings:
    """Parameters of the loop (SI): Paris law (Eq. 16), D_1, step cap and stop limits."""

    modulus: float  #: E, Pa
    paris_c: float  #: C, m/cycle at sqrt(GE) = K_ref
    paris_m: float  #: M
    k_ref: float  #: K_ref, Pa m^0.5
    d1: float = 1e-4
    dD_max: float = 0.2
    scheme: str = "consistent"  #: "consistent" or "paper" (Sec. 3.2 as written)
    step_control: str = "adaptive"  #: "adaptive" (local error <= rtol) or "fixed" (dD_max)
    rtol: float = 1e-3
    a_rel_max: float = 0.8
    n_max: float = float("inf")
    max_steps: int = 10_000_000
    n_start: float = 0.0  #: N at the initial crack
    tip_radius: float = 4.0  #: radius of the tip search, mean diameters (Sec. 3.2: 4)
    tip_rule: str = "energy"  #: next-tip choice, ``demfat.tipsearch.TIP_RULES``
    spectrum: object = None  #: demfat.spectrum.Spectrum; None: the reference 0 -> max cycle


@dataclass
class FatigueOutcome:
    """How a run ended and the state it ended in."""

    status: str  #: "complete", "failed" or "interrupted"
    stop_reason: str
    steps: int
    n_cycles: float
    a_rel: float
    damage: np.ndarray
    crack_paths: list = field(default_factory=list)  #: broken contacts of each tip, in order
    contact_steps: list = field(default_factory=list)  #: steps spent on each broken contact
    wall_time: float = 0.0  #: s, the whole loop
    tip_move_time: float = 0.0  #: s of wall_time spent moving tips (full solves, tip search)
    tip_moves: int = 0  #: number of tip moves (steps that broke at least one contact)
    initial_tip: dict = field(default_factory=dict)  #: a partial initial crack's start
    events: list = field(default_factory=list)  #: crackfront.Event of the run, in order


class _History:
    """Fixed-size row buffer handed to ``on_records`` when full and at the end."""

    def __init__(self, n_tips, size, sink, rows=0):
        self.size, self.sink, self.n = size, sink, 0
        self.written = rows  #: rows handed to the sink so far
        self.flushed = True  #: rows handed to the sink since the loop's last state
        self.data = {k: np.zeros((size, n_tips) if per_tip else size,
                                 np.int64 if k in INTEGER_HISTORY else float)
                     for k, (per_tip, _, _) in HISTORY.items()}
        self.data["load_factor"][:] = 1.0  # rows of the compiled steps: the reference load

    def row(self):
        """Index of the next row; the caller fills ``data[name][index]``."""
        if self.n == self.size:
            self.flush()
        self.n += 1
        return self.n - 1

    def flush(self):
        if self.n and self.sink is not None:
            self.sink({k: v[: self.n].copy() for k, v in self.data.items()})
            self.written += self.n
            self.flushed = True
        self.n = 0


def run_fatigue(specimen, solver, settings: FatigueSettings, delta_bar_intact: float,
                on_records=None, on_progress=None, chunk: int = 4096,
                should_stop=None, on_tip_move=None, on_state=None,
                resume=None, stop_after=None) -> FatigueOutcome:
    """Run the Sec. 3.2 loop on ``specimen`` with ``solver`` until a stop limit.

    ``on_records(dict of arrays)`` receives the history in blocks of rows; ``on_progress(steps,
    N, a_rel)`` is called every few hundred steps; ``should_stop()``, if given, after every
    step. Ctrl-C (KeyboardInterrupt) or ``should_stop()`` ends the run with status
    "interrupted"; a solver failure ends it with status "failed", except a stiffness that
    becomes singular as the cracks grow: the specimen has come apart, a final fracture
    (status "complete"). Rows computed before either are delivered. ``on_tip_move(bonds
    broken since the start, N, mean a (m), solver)`` is called after each tip move, with the
    solver at the new tips' start.

    ``on_state(arrays, attrs)`` (``demfat.loopstate.capture``) receives the loop's state
    between two steps, after the history rows up to it have gone to ``on_records``: at the
    first step, after a block of rows once STATE_INTERVAL has passed since the last state,
    and when the run stops on ``should_stop``.
    ``resume`` = (arrays, attrs) of such a state, and the loop goes on from there, with the
    solver built as for a new run: the rows that follow are those the run would have written.
    A stop request ends the run at the next such point (after a tip move in progress);
    ``stop_after`` = K requests it after step K exactly (what Ctrl-C there does).
    """
    loop = _Loop(specimen, solver, settings, delta_bar_intact, on_progress, should_stop,
                 on_tip_move, on_state)
    loop.stop_after = stop_after
    rows = 0 if resume is None else int(resume[1]["rows"])
    history = _History(specimen.n_tips, chunk, on_records, rows)
    start = time.perf_counter()
    try:
        status, reason = "complete", loop.run(history, resume)
    except SingularStiffness as exc:  # the cracks have cut the specimen through
        status, reason = "complete", _apart_reason(loop, exc)
    except SolverFailure as exc:
        status, reason = "failed", str(exc)
    except FinalFracture as exc:
        status, reason = "complete", _fracture_reason(loop, exc)
    except SpectrumStop as exc:
        status, reason = "complete", str(exc)
    except KeyboardInterrupt:
        status, reason = "interrupted", "interrupted by the user"
    finally:
        history.flush()
    t = loop.t
    return FatigueOutcome(status, reason, t.steps, t.n_cycles, t.a_rel(), solver.damage(),
                          [list(p) for p in t.paths], [list(c) for c in t.contact_steps],
                          time.perf_counter() - start, loop.tip_move_time, loop.tip_moves,
                          t.initial_tip, loop.fronts.events)


class _Loop:
    """The driver: steps, stop limits, history rows and tip moves."""

    def __init__(self, specimen, solver, settings, delta_bar_intact, on_progress,
                 should_stop=None, on_tip_move=None, on_state=None):
        self.sp, self.solver, self.s, self.dbar0 = specimen, solver, settings, delta_bar_intact
        self.should_stop, self.on_progress = should_stop, on_progress
        self.on_tip_move, self.on_state = on_tip_move, on_state
        self.stop_requested, self.stop_after = False, None
        self.t = TipState(specimen, settings.n_start)
        self.search = TipSearch(specimen, settings.tip_radius, settings.tip_rule)
        self.fronts = CrackFronts(specimen, self.search)
        self.consistent = schemes.Consistent(settings)
        self.blocks = None if settings.spectrum is None else Blocks(settings.spectrum, settings)
        self.tip_move_time, self.tip_moves, self.last_report = 0.0, 0, 0
        self.ends = np.zeros(specimen.n_tips, np.bool_)
        self.last_state = -np.inf  #: perf_counter() when the last state was stored

    def record(self, history, dn_step):
        """Append the current state as a history row; returns a / ref_length."""
        t, i, h = self.t, history.row(), history.data
        h["sweeps"][i] = self.solver.take_sweeps()
        if self.blocks is not None:
            h["block"][i], h["load_factor"][i] = self.blocks.row()
        return stepping.write_row(t.state, t.counters, t.base, t.tips, dn_step,
                                  self.solver.delta_bar(), self.dbar0, self.sp.ref_length,
                                  step_columns(h), tip_columns(h), h["tip_contact"], i)

    def start(self, history):
        """The initial crack: the first history row and the start of every tip's contact."""
        s, t = self.s, self.t
        if t.partial.any():
            init_partial(t, self.solver, s.d1)
        for k in initiate(t, self.solver, self.sp):
            self.fronts.restart(k, int(t.tips[k]))
        t.force, t.delta, t.k0 = t.measure(self.solver)
        self.record(history, 0.0)
        start_contacts(t, self.solver, np.ones(self.sp.n_tips, np.bool_), s.d1)

    def run(self, history, resume=None):
        s = self.s
        if resume is None:
            self.start(history)
        else:
            loopstate.restore(self, *resume)
            history.flushed = False  # the state resumed from is the file's
        compiled = None
        if self.blocks is None:
            compiled = compiled_steps if s.scheme == "paper" else compiled_consistent_steps
        while True:
            self.checkpoint(history)
            event = compiled(self, history) if compiled else None
            if event is None:  # no compiled path for this solver or state: one step here
                event = self.python_step(history)
            if event == stepping.CONTINUE:
                continue
            if event != stepping.TIP_BREAKS:
                return _limit_reason(event, self.sp, s)
            reason = self.advance_tips(self.ends)
            if reason:
                return reason

    def checkpoint(self, history):
        """Between two steps: a full row buffer goes to the sink; the state goes to
        ``on_state`` after rows went out since the last one if STATE_INTERVAL has passed
        since it, and when a stop was asked for (which then ends the run:
        KeyboardInterrupt)."""
        if history.n == history.size:
            history.flush()
        if self.on_state is not None and (history.flushed or self.stop_requested):
            now = time.perf_counter()
            if self.stop_requested or now - self.last_state >= STATE_INTERVAL:
                history.flush()
                self.on_state(*loopstate.capture(self, history.written))
                self.last_state = now
            history.flushed = False
        if self.stop_requested:
            raise KeyboardInterrupt

    def after_step(self):
        """Progress report and the cooperative stop request, between steps."""
        t = self.t
        if self.on_progress is not None and t.steps - self.last_report >= 200:
            self.last_report = t.steps
            self.on_progress(t.steps, t.n_cycles, t.a_rel())
        if self.should_stop is not None and self.should_stop():
            self.stop_requested = True
        if self.stop_after is not None and t.steps >= self.stop_after:
            self.stop_requested = True

    def python_step(self, history):
        """One step of either scheme through the Solver interface; returns an event code."""
        s, t, b = self.s, self.t, self.blocks
        if b is not None and not b.enter(t):  # no tip grows in this block: pass it
            return self.end_step(history, b.pass_block(t), False)
        if s.scheme == "consistent":
            dn, p, g, d_new, da_c, solved = self.consistent.step(t, self.solver, b)
        else:
            dn, p, g, d_new, da_c, solved = schemes.paper(t, self.solver, s, b)
        ends, any_end = stepping.mark_ends(d_new, BREAK_TOLERANCE)
        if solved is None or any_end:
            self.solver.set_damage(t.tips, d_new)
            solved = t.measure(self.solver, d_new)
        stepping.advance(t.state, t.counters, t.ell, d_new, da_c, p, g, dn, *solved, ends)
        if b is not None:
            b.after_step(t)
        if any_end:
            self.ends = ends
            t.close(ends)
        return self.end_step(history, dn, any_end)

    def end_step(self, history, dn, any_end):
        """The history row of a step, the stop limits and the event after it."""
        s, t = self.s, self.t
        a_rel = self.record(history, dn)
        if a_rel >= s.a_rel_max:
            return stepping.A_REL_MAX
        self.after_step()
        event = stepping.limit(t.counters, a_rel, s.a_rel_max, s.n_max, s.max_steps)
        if event != stepping.CONTINUE:
            return event
        return stepping.TIP_BREAKS if any_end else stepping.CONTINUE

    def advance_tips(self, ends):
        """Break the tip contacts that reached D = 1 and start the next ones."""
        start = time.perf_counter()
        try:
            reason = self.move_tips(ends)
        finally:
            self.tip_move_time += time.perf_counter() - start
            self.tip_moves += 1
        if reason is None and self.on_tip_move is not None:
            self.on_tip_move(int(sum(len(p) for p in self.t.paths)), self.t.n_cycles,
                             float(self.t.a_tip().mean()), self.solver)
        return reason

    def move_tips(self, ends):
        t = self.t
        t.extend(ends)
        try:
            self.solver.commit()
        except SingularStiffness as exc:  # the bonds just broken cut the specimen apart
            return _parted_reason(self, ends, exc)
        damage = self.solver.damage()
        for k in np.flatnonzero(ends):
            event = self.fronts.broken(k, int(t.tips[k]), t.n_cycles)
            if event is not None:
                return _event_reason(event)
        reason = _move_to_next_tips(self, np.flatnonzero(ends), damage)
        if reason is not None:
            return reason
        t.force, t.delta, t.k0 = t.measure(self.solver)
        start_contacts(t, self.solver, ends, self.s.d1)
        self.consistent.reset()
        return None


def _move_to_next_tips(loop, moving, damage):
    """Move each tip of ``moving`` to its next bond (``TipSearch.next_tips``, docs/cracks.md);
    the stop reason where one has none, else None."""
    t = loop.t
    paths = [t.path_of(k) for k in moving]
    # a tip that initiated has no faces behind its first bond: any side
    directions = [t.direction_of(k) if len(p) > 1 else None for k, p in zip(moving, paths)]
    tips = loop.search.next_tips(loop.solver, damage, t.tips, moving, directions, paths)
    for k, tip in zip(moving, tips):
        if tip is None:
            return (f"no intact contact in tension within {loop.s.tip_radius:g} mean "
                    f"diameters of tip {k} (specimen separated)")
        t.move(k, tip)
    return None


def _parted_reason(loop, ends, exc):
    """The stop reason when the bonds the ``ends`` tips just broke cut the specimen apart: a
    coalescence where one lies within the tip search radius of another crack's broken bonds
    (``CrackFronts.ligament``); otherwise the singular stiffness goes on up."""
    t = loop.t
    for k in np.flatnonzero(ends):
        event = loop.fronts.ligament(k, int(t.tips[k]), t.n_cycles)
        if event is not None:
            return f"{_event_reason(event)}, the specimen coming apart ({exc})"
    raise exc


def _apart_reason(loop, exc):
    """The stop reason when the stiffness becomes singular within a step (the tips' damage
    rising together): a coalescence where the most damaged tip near another crack's broken
    bonds (``CrackFronts.ligament``) holds the ligament that failed; final fracture else."""
    t = loop.t
    for k in np.argsort(-t.D, kind="stable"):
        event = loop.fronts.ligament(int(k), int(t.tips[k]), t.n_cycles)
        if event is not None:
            return f"{_event_reason(event)}, the specimen coming apart ({exc})"
    return f"final fracture: the specimen came apart ({exc})"


def _fracture_reason(loop, exc):
    """The stop reason of a final fracture; a coalescence where the ligament that fails is the
    one between the failing tip's crack and another (``CrackFronts.ligament``)."""
    if exc.tip is None:
        return str(exc)
    t = loop.t
    event = loop.fronts.ligament(exc.tip, int(t.tips[exc.tip]), t.n_cycles)
    if event is None:
        return str(exc)
    return f"{_event_reason(event)}, the ligament between them failing ({exc})"


def _event_reason(event):
    """The stop reason of a run ended by an event: the loop keeps every tip on a contact, so
    a tip that ends (coalescence, through) ends the run (docs/cracks.md)."""
    if event.kind == "coalescence":
        return (f"coalescence: tip {event.tip} (crack {event.crack}) met crack {event.other} "
                f"at N = {event.n_cycles:.6g}")
    return f"through: tip {event.tip} (crack {event.crack}) reached the free boundary at N = " \
           f"{event.n_cycles:.6g}"


def _limit_reason(event, specimen, s):
    """The stop reason of a stop limit's event."""
    if event == stepping.A_REL_MAX:
        return f"{specimen.a_rel_name} reached a_rel_max = {s.a_rel_max:g}"
    if event == stepping.N_MAX:
        return f"N reached N_max = {s.n_max:g}"
    return f"step count reached max_steps = {s.max_steps}"
