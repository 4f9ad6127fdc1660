"""The fatigue loop of Sec. 3.2, per crack tip, with one global cycle count N.

Each tip holds its contact, damage D, sub-particle extension a_c and the last two states
(delta, F) of its contact. Per step:

(a)-(e) p, U_c, G (Eq. 8), da_c/dN (Eq. 16) and dD/dN (Eq. 14) for every tip;
        the cycle increment dN is the largest for which no tip's dD exceeds ``dD_max`` and no
        tip passes D = 1 (the step that ends a contact lands on D = 1);
(f)     D += dD, a_c += da_c;
(g)     a new quasi-static solve gives the next (delta, F).

A contact starts (Sec. 3.2) by recording (delta_0, F_0) at D = 0, imposing D_1, solving and
taking p from the two points and a_c1 from Eq. 12. A partial initial crack (the beam of
Sec. 4.2: a0 = n d + a_c0) starts its tip the same way with the initial damage D = Eq. 13
(a_c0, p) in place of D_1, p being the case's ``initial_p`` or the model's own p measured by a
D_1 start; a_c then follows from Eq. 12 with the model's p (a_c0 itself when that is the p
used). When D reaches 1 the contact is broken, the crack gains one diameter, and the next tip
is the intact contact of largest tensile normal force within 4 d of the old tip. The crack length of a tip is a = a0 + (contacts broken) d + a_c.

Two schemes integrate this (``[fatigue] scheme``):

"paper" is (a)-(g) as written: dD = da_c (1 + p) / (d (1 + p a_c/d)^2) (Eq. 14). D(a_c) is
concave, so the first-order increment over-predicts dD for the Paris da_c; U_c, and with it the
next G = U_c / (w da_c), are then too large and the crack runs fast, by an error of first order
in the step.

"consistent" removes that error. When only tip contacts change, the rest of the lattice acts
on a tip contact as one linear spring, so p is constant inside the contact (tested), and the
exact solution of Eq. 14 through the current state (a_c,i, D_i) is Eq. 13 shifted,

    D = D_i + D13(a_c) - D13(a_c,i),    D13(a_c) = 1 - (1 - a_c/d) / (1 + p a_c/d).

Along it the contact's point moves on the line of slope -k0/p of Eq. 11 and releases
U_c = (k0/2) dD delta_a delta_b between two states (Eq. 6 and the triangle of Sec. 3.2 b);
divided by w da_c from the exact relation this is G = k0 delta_0^2 (1 + p) / (2 w d) for every
step, the contact's compliance G (Eq. 9-12). Each step therefore (i) advances a_c by
C (sqrt(G E)/K_ref)^M dN (Eq. 16) with the current p and G, (ii) sets D from the shifted
Eq. 13, (iii) solves, and (iv) takes the step's own secant p and G from the two points
(Sec. 3.2 a-c); if they differ from the values used by more than ``rtol`` the step is repeated
with them (a predictor-corrector, which accounts for p and G drifting when several tips
interact). With adaptive control the next dN grows or shrinks with the predictor's error.
"""

import time
from dataclasses import dataclass, field

import numpy as np

from demfat import stepping
from demfat.contact import tip_state
from demfat.damage import consistent_increment, damage_from_crack, first_extension, paper_step
from demfat.errors import SingularStiffness, SolverFailure
from demfat.linalg import DET_MIN

#: Unbalanced-force ratio of the explicit solver fine enough for the Sec. 3.2 differences of
#: equilibria (the paper scheme's plate_d4 then matches the implicit run to 0.1 %).
EXPLICIT_TOLERANCE = 1e-8
#: A tip whose damage comes within this of 1 after a step is broken (round-off of the landing).
BREAK_TOLERANCE = 1e-9
#: Consistent scheme: a step with a smaller damage increment keeps the tip's p and G.
MIN_MEASURED_DD = 1e-3
#: Radius of the tip search, in diameters (Sec. 3.2, "Crack tips identification").
SEARCH_RADIUS = 4.0

#: Datasets of the history, one row per step: name -> (per tip, units, description).
HISTORY = {
    "N": (False, "cycles", "number of loading cycles"),
    "dN": (False, "cycles", "cycle increment of the step"),
    "a": (False, "m", "crack length, mean of the tips"),
    "a_rel": (False, "1", "a / b (plate) or a / H (beam)"),
    "delta_bar": (False, "m", "displacement measure: mean top minus mean bottom row (plate); "
                              "load-point deflection relative to the supports (beam)"),
    "delta_ratio": (False, "1", "delta_bar of the intact model / delta_bar"),
    "tip_a": (True, "m", "crack length of each tip, a0 + broken d + a_c"),
    "tip_D": (True, "1", "damage D of each tip contact after the step"),
    "tip_a_c": (True, "m", "sub-particle crack extension a_c of each tip after the step"),
    "tip_p": (True, "1", "force release variable p used for the step (Sec. 3.2 a)"),
    "tip_G": (True, "J/m^2", "energy release rate G used for the step (Sec. 3.2 c, Eq. 8)"),
    "tip_contact": (True, "index", "contact of each tip during the step"),
    "sweeps": (False, "sweeps", "explicit solver sweeps spent on the step (0: implicit)"),
}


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
    wall_time: float = 0.0
    initial_tip: dict = field(default_factory=dict)  #: a partial initial crack's start


class _History:
    """Fixed-size row buffer handed to ``on_records`` when full and at the end."""

    def __init__(self, n_tips, size, sink):
        self.size, self.sink, self.n = size, sink, 0
        self.data = {k: np.zeros((size, n_tips) if per_tip else size,
                                 np.int64 if k in ("tip_contact", "sweeps") else float)
                     for k, (per_tip, _, _) in HISTORY.items()}

    def row(self):
        """Index of the next row; the caller fills ``data[name][index]``."""
        if self.n == self.size:
            self.flush()
        self.n += 1
        return self.n - 1

    def flush(self):
        if self.n and self.sink is not None:
            self.sink({k: v[: self.n].copy() for k, v in self.data.items()})
        self.n = 0


def run_fatigue(specimen, solver, settings: FatigueSettings, delta_bar_intact: float,
                on_records=None, on_progress=None, chunk: int = 4096,
                should_stop=None) -> FatigueOutcome:
    """Run the Sec. 3.2 loop on ``specimen`` with ``solver`` until a stop limit.

    ``on_records(dict of arrays)`` receives the history in blocks of rows; ``on_progress(steps,
    N, a_rel)`` is called every few hundred steps; ``should_stop()``, if given, after every
    step. Ctrl-C (KeyboardInterrupt) or ``should_stop()`` ends the run with status
    "interrupted"; a solver failure ends it with status "failed". Rows computed before either
    are delivered.
    """
    loop = _Loop(specimen, solver, settings, delta_bar_intact, on_progress, should_stop)
    history = _History(specimen.n_tips, chunk, on_records)
    start = time.perf_counter()
    try:
        status, reason = "complete", loop.run(history)
    except SolverFailure as exc:
        status, reason = "failed", str(exc)
    except _FinalFracture as exc:
        status, reason = "complete", str(exc)
    except KeyboardInterrupt:
        status, reason = "interrupted", "interrupted by the user"
    finally:
        history.flush()
    return FatigueOutcome(status, reason, loop.steps, loop.n_cycles, loop.a_rel(),
                          solver.damage(), [list(p) for p in loop.paths],
                          [list(c) for c in loop.contact_steps], time.perf_counter() - start,
                          loop.tip_move_time, loop.tip_moves, loop.initial_tip)


class _FinalFracture(Exception):
    """A tip's contact no longer sheds force as it is damaged: the ligament fails."""


class _Loop:
    def __init__(self, specimen, solver, settings, delta_bar_intact, on_progress,
                 should_stop=None):
        self.sp, self.solver, self.s = specimen, solver, settings
        self.should_stop = should_stop
        self.dbar0 = delta_bar_intact
        self.on_progress = on_progress
        n = specimen.n_tips
        self.tips = specimen.tips.astype(np.int64).copy()
        self.D = np.zeros(n)
        self.a_c = np.zeros(n)
        self.broken = np.zeros(n, np.int64)
        self.prev_delta, self.prev_force = np.zeros(n), np.zeros(n)
        self.delta, self.force, self.k0 = np.zeros(n), np.zeros(n), np.zeros(n)
        self.da_c = np.zeros(n)
        self.p, self.g = np.full(n, np.nan), np.full(n, np.nan)
        self.stale = np.zeros(n, np.bool_)
        self.any_stale = False
        self.n_cycles, self.steps = float(settings.n_start), 0
        self.paths = [[] for _ in range(n)]
        self.contact_steps = [[] for _ in range(n)]
        self.steps_here = np.zeros(n, np.int64)  # steps on the current contact of each tip
        self.dn_next = np.inf  # adaptive step of the consistent scheme
        self.fresh = np.zeros(n, np.bool_)  # tips on their first step of a contact
        self.p_init, self.g_init = np.full(n, np.nan), np.full(n, np.nan)
        self.p_secant, self.g_secant = np.full(n, np.nan), np.full(n, np.nan)
        self.points = specimen.packing.contact_points
        # Contact points sorted by x: the next-tip search looks only at a slab of them.
        self.by_x = np.argsort(self.points[:, 0], kind="stable")
        self.sorted_x = self.points[self.by_x, 0]
        self.take_sweeps = getattr(solver, "take_sweeps", None)
        self.tip_move_time, self.tip_moves = 0.0, 0
        a_c0 = specimen.initial_a_c
        self.partial = np.zeros(n, np.bool_) if a_c0 is None else np.asarray(a_c0) > 0
        self.d_init = np.zeros(n)
        self.initial_tip = {}
        self.a_name = "a/H" if specimen.kind == "beam" else "a/b"
        if self.partial.any():
            self.init_partial()

    def init_partial(self):
        """Put the partly cracked tips at their initial state, so that the first row of the
        history is the initial crack at N = N0.

        The damage is Eq. 13 at a_c0 with the given p (the paper: 2.85), or with the model's
        own p when none is given. As in the start of Sec. 3.2, the model's p, measured between
        the intact contact and that damage, then places the damage on the contact's own Eq. 12:
        a_c = d D / (1 + p (1 - D)). This equals a_c0 when p is the model's; with another p the
        two differ slightly, and starting from a_c0 instead would put the tip off its own
        Eq. 13 curve, so that every later step's G = U_c / (w da_c) would be biased.
        """
        k, d = self.partial, self.sp.diameter
        a_c0 = np.asarray(self.sp.initial_a_c, float)[k]
        given = np.isfinite(self.sp.initial_p)
        force0, delta0, k0 = self.measure()
        trial = np.zeros(len(self.tips))
        trial[k] = damage_from_crack(a_c0 / d, self.sp.initial_p) if given else self.s.d1
        self.solver.set_damage(self.tips, trial)
        force, delta, _ = self.measure(trial)
        p_model = (-k0 * (delta - delta0) / (force - force0))[k]
        p = np.full(k.sum(), self.sp.initial_p) if given else p_model
        self.d_init[k] = damage_from_crack(a_c0 / d, p)
        self.D[k] = self.d_init[k]
        self.a_c[k] = first_extension(self.d_init[k], p_model, d)
        self.solver.set_damage(self.tips, self.D)
        self.initial_tip = dict(a_c0=float(a_c0[0]), p=float(p[0]),
                                p_source="given" if given else "measured",
                                D=float(self.d_init[k][0]), p_model=float(p_model[0]),
                                a_c=float(self.a_c[k][0]))

    def a_tip(self):
        return self.sp.a0 + self.broken * self.sp.diameter + self.a_c

    def a_rel(self):
        return float(self.a_tip().mean() / self.sp.ref_length)

    def measure(self, damage=None):
        """(F, delta, k0) of every tip contact (Eq. 1-7) at the solver's equilibrium, with the
        tips' damage ``damage`` (default: the loop's current D)."""
        t = self.tips
        dn, ds = self.solver.contact_displacements(t)
        # Contiguous, so that the kernel is compiled for one layout only (first run).
        return tip_state(np.ascontiguousarray(dn), np.ascontiguousarray(ds), self.sp.kn[t],
                         self.sp.ks[t],
                         self.D if damage is None else damage)

    def record(self, history, dn_step):
        """Append the current state as a history row; returns a / b."""
        a_tip = self.a_tip()
        a = float(np.add.reduce(a_tip)) / len(a_tip)
        dbar = self.solver.delta_bar()
        i, h = history.row(), history.data
        h["N"][i], h["dN"][i], h["a"][i] = self.n_cycles, dn_step, a
        h["a_rel"][i] = a / self.sp.ref_length
        h["delta_bar"][i], h["delta_ratio"][i] = dbar, self.dbar0 / dbar
        h["tip_a"][i], h["tip_D"][i], h["tip_a_c"][i] = a_tip, self.D, self.a_c
        h["tip_p"][i], h["tip_G"][i], h["tip_contact"][i] = self.p, self.g, self.tips
        h["sweeps"][i] = self.take_sweeps() if self.take_sweeps is not None else 0
        return a / self.sp.ref_length

    def start(self, new):
        """Sec. 3.2 initialisation of the tips ``new`` (boolean mask), all at D = 0; a partly
        cracked initial tip takes its initial damage in place of D_1 (``init_partial``)."""
        pre = new & self.partial
        if pre.any():
            intact = np.where(pre, 0.0, self.D)
            self.solver.set_damage(self.tips, intact)
            self.force, self.delta, self.k0 = self.measure(intact)
        force0, delta0 = self.force[new].copy(), self.delta[new].copy()
        d_start = np.where(pre, self.d_init, self.s.d1)[new]
        self.D[new] = d_start
        self.solver.set_damage(self.tips[new], d_start)
        force, delta, k0 = self.measure()
        p1 = -k0[new] * (delta[new] - delta0) / (force[new] - force0)
        self.a_c[new] = first_extension(d_start, p1, self.sp.diameter)
        self.partial &= ~new
        self.da_c[new] = self.a_c[new]
        # The same first G as Sec. 3.2 (a)-(c) will compute from these two points.
        self.fresh[new] = True
        self.dn_next = np.inf
        self.p_init[new] = p1
        self.g_init[new] = 0.5 * np.abs(delta0 * force[new] - delta[new] * force0) / (
            self.sp.thickness * self.a_c[new])
        self.prev_delta[new], self.prev_force[new] = delta0, force0
        self.stale = ~new  # the other tips moved without a change of their own damage
        self.any_stale = bool(self.stale.any())
        self.delta, self.force, self.k0 = delta, force, k0

    def paper_step(self):
        """Sec. 3.2 (a)-(f) as written: explicit rates, Eq. 14 increment."""
        s, d, w = self.s, self.sp.diameter, self.sp.thickness
        rtol = s.rtol if s.step_control == "adaptive" else 0.0
        out = paper_step(self.prev_delta, self.prev_force, self.delta, self.force, self.k0,
                         self.da_c, self.a_c, self.D, self.stale, self.p, self.g, w, d,
                         s.modulus, s.paris_c, s.paris_m, s.k_ref, s.dD_max,
                         s.n_max - self.n_cycles, rtol)
        if not out[0] >= 0:
            raise _FinalFracture(self.unstable_reason(out[1], out[2]))
        return out

    def consistent_step(self):
        """One step of the consistent scheme (module docstring); leaves the solved state in
        ``self.force_new``."""
        s, d, w = self.s, self.sp.diameter, self.sp.thickness
        p_use, g_use = self.p_estimate(), self.g_estimate()
        dn_target = min(self.dn_next, s.n_max - self.n_cycles)
        last_err = np.inf
        for attempt in range(12):
            dn, d_new, da_c, lands = consistent_increment(
                self.a_c, self.D, p_use, g_use, d, s.modulus, s.paris_c, s.paris_m, s.k_ref,
                s.dD_max, dn_target)
            if not dn >= 0:
                raise _FinalFracture(self.unstable_reason(p_use, g_use))
            d_new[lands] = 1.0
            self.solver.set_damage(self.tips, d_new)
            force, delta, k0 = self.measure(d_new)
            p_new = -k0 * (delta - self.delta) / (force - self.force)  # Sec. 3.2 (a)
            g_new = 0.5 * np.abs(self.delta * force - delta * self.force) / (w * da_c)  # (b), (c)
            # A step too small to measure on (a tip finishing its contact) keeps the values
            # it used: its secant p and G would be the solver's round-off or residual.
            small = d_new - self.D < MIN_MEASURED_DD
            p_new[small], g_new[small] = p_use[small], g_use[small]
            err = max(np.max(np.abs(g_new - g_use) / g_use),
                      np.max(np.abs(p_new - p_use) / (1.0 + np.abs(p_use))))
            if not np.isfinite(err) or np.any(p_new <= -1.0):
                raise _FinalFracture(self.unstable_reason(p_new, g_new))
            if attempt == 0:
                first_err = err
            if err <= s.rtol:
                break
            diverging = err > last_err
            if diverging or (attempt % 4 == 3 and s.step_control == "adaptive"):
                dn_target = 0.5 * dn  # the secant values do not settle: a smaller step
            elif attempt % 4 == 3:
                break  # fixed steps: accept the converged-as-far-as-it-goes corrector
            last_err = err
            p_use, g_use = p_new, g_new  # corrector: the step's own secant p and G
        self.force_new = (force, delta, k0)
        # Shrink the next step only when the predictor missed; otherwise dD_max and the
        # landing size it (a short landing step must not shrink the next contact's steps).
        if s.step_control == "adaptive" and first_err > s.rtol:
            self.dn_next = dn * max(0.2, 0.9 * s.rtol / first_err)
        else:
            self.dn_next = np.inf
        self.p_secant, self.g_secant = p_new, g_new
        self.fresh[:] = False
        return dn, p_use, g_use, d_new, da_c

    def p_estimate(self):
        """p for the next step: the last step's secant value (the init value on a new contact)."""
        return np.where(self.fresh, self.p_init, self.p_secant)

    def g_estimate(self):
        return np.where(self.fresh, self.g_init, self.g_secant)

    def unstable_reason(self, p, g):
        bad = np.flatnonzero(~(np.isfinite(p) & np.isfinite(g) & (g > 0) & (p > -1)))
        if len(bad):
            k = int(bad[0])
            reason = (f"final fracture: the force of tip {k}'s contact ({self.tips[k]}) no "
                      f"longer drops as its damage grows (p = {p[k]:.4g}, G = {g[k]:.4g} "
                      "J/m^2); the remaining ligament cannot shed load and Sec. 3.2 does not "
                      "apply beyond here")
        else:  # p and G admissible, yet Eq. 13-14 admit no further damage increment
            reason = ("final fracture: with the measured p = "
                      + ", ".join(f"{v:.4g}" for v in p) + " and G = "
                      + ", ".join(f"{v:.4g}" for v in g) + " J/m^2 of the tips, Eq. 13-14 "
                      "admit no positive damage increment; Sec. 3.2 does not apply beyond here")
        tol = getattr(self.solver, "tolerance", None)
        if tol is not None and tol > EXPLICIT_TOLERANCE:
            # p and G come from differences of successive equilibria (Sec. 3.2 b, c): an
            # equilibrium converged to tol can fake this at an early step.
            reason += (f" (or the explicit solver's [solver] tolerance = {tol:g} is too loose "
                       f"for Sec. 3.2's differences of equilibria: try {EXPLICIT_TOLERANCE:g})")
        return reason

    def next_tip(self, old, taken):
        """Intact contact of largest tensile normal force within 4 d of contact ``old``."""
        radius = SEARCH_RADIUS * self.sp.diameter * (1 + 1e-9)
        centre = self.points[old]
        lo = np.searchsorted(self.sorted_x, centre[0] - radius, side="left")
        hi = np.searchsorted(self.sorted_x, centre[0] + radius, side="right")
        slab = self.by_x[lo:hi]
        near = slab[np.linalg.norm(self.points[slab] - centre, axis=1) <= radius]
        cand = np.setdiff1d(near[self.damage[near] == 0.0], taken)
        if not len(cand):
            return None
        dn, _ = self.solver.contact_displacements(cand)
        fn = self.sp.kn[cand] * dn
        best = int(np.argmax(fn))
        return int(cand[best]) if fn[best] > 0 else None

    def run(self, history):
        s = self.s
        self.force, self.delta, self.k0 = self.measure()
        self.record(history, 0.0)
        self.start(np.ones(len(self.tips), np.bool_))
        self.last_report = 0
        compiled = s.scheme == "paper" and hasattr(self.solver, "tip_system")
        while True:
            event = self.compiled_steps(history) if compiled else None
            if event is None:  # no compiled path for this solver or state: one step here
                event = self.python_step(history)
            if event == stepping.CONTINUE:
                continue
            if event == stepping.A_REL_MAX:
                return f"{self.a_name} reached a_rel_max = {s.a_rel_max:g}"
            if event == stepping.N_MAX:
                return f"N reached N_max = {s.n_max:g}"
            if event == stepping.MAX_STEPS:
                return f"step count reached max_steps = {s.max_steps}"
            reason = self.advance_tips(self.ends)
            if reason:
                return reason

    def after_step(self):
        """Progress report and the cooperative stop, between steps."""
        if self.on_progress is not None and self.steps - self.last_report >= 200:
            self.last_report = self.steps
            self.on_progress(self.steps, self.n_cycles, self.a_rel())
        if self.should_stop is not None and self.should_stop():
            raise KeyboardInterrupt

    def limit_event(self, a_rel):
        """The stop limit reached after a step, if any (the codes of ``stepping``)."""
        if a_rel >= self.s.a_rel_max:
            return stepping.A_REL_MAX
        if self.n_cycles >= self.s.n_max:
            return stepping.N_MAX
        if self.steps >= self.s.max_steps:
            return stepping.MAX_STEPS
        return None

    def python_step(self, history):
        """One step of either scheme through the solver interface; returns an event code."""
        s, d = self.s, self.sp.diameter
        if s.scheme == "consistent":
            dn_step, p, g, d_new, da_c = self.consistent_step()
        else:
            dn_step, p, g, d_new, da_c = self.paper_step()
        ends = 1.0 - d_new <= BREAK_TOLERANCE
        any_end = bool(ends.any())
        if any_end:
            d_new[ends] = 1.0
        self.da_c = da_c
        self.a_c = self.a_c + self.da_c
        self.D = d_new
        if s.scheme != "consistent" or any_end:
            self.solver.set_damage(self.tips, d_new)
            self.force_new = self.measure()
        force, delta, k0 = self.force_new
        self.prev_delta, self.prev_force = self.delta, self.force
        self.delta, self.force, self.k0 = delta, force, k0
        if self.any_stale:
            self.stale[:] = False
            self.any_stale = False
        self.p, self.g = p, g
        self.steps_here += 1
        self.n_cycles += dn_step
        self.steps += 1
        if any_end:
            self.a_c[ends] = d
            self.close_contacts(ends)
        a_rel = self.record(history, dn_step)
        if a_rel >= s.a_rel_max:
            return stepping.A_REL_MAX
        self.after_step()
        event = self.limit_event(a_rel)
        if event is not None:
            return event
        return stepping.TIP_BREAKS if any_end else stepping.CONTINUE

    def close_contacts(self, ends):
        """Bookkeeping of the tips whose contact reached D = 1 in the last step."""
        self.ends = ends
        for k in np.flatnonzero(ends):
            self.paths[k].append(int(self.tips[k]))
            self.contact_steps[k].append(int(self.steps_here[k]))
        self.steps_here[ends] = 0

    def compiled_steps(self, history):
        """Paper-scheme steps in ``stepping.paper_steps`` until an event; None when the
        solver offers no tip system in this state."""
        system = self.solver.tip_system(self.tips)
        if system is None:
            return None
        ga, ya, gza, gxb, d_base = system
        s, sp_, t = self.s, self.sp, self.tips
        state = np.array([self.prev_delta, self.prev_force, self.delta, self.force, self.k0,
                          self.da_c, self.a_c, self.D, self.stale, self.p, self.g], float)
        counters = np.concatenate([[self.n_cycles, self.steps], self.steps_here]).astype(float)
        params = np.array([sp_.thickness, sp_.diameter, s.modulus, s.paris_c, s.paris_m,
                           s.k_ref, s.dD_max, s.n_max, s.rtol if s.step_control == "adaptive"
                           else 0.0, sp_.ref_length, self.dbar0, s.a_rel_max,
                           float(s.max_steps)])
        h = history.data
        rows = tuple(h[k] for k in ("N", "dN", "a", "a_rel", "delta_bar", "delta_ratio"))
        tip_rows = tuple(h[k] for k in ("tip_a", "tip_D", "tip_a_c", "tip_p", "tip_G"))
        kn, ks = sp_.kn[t], sp_.ks[t]
        a0 = np.broadcast_to(np.asarray(sp_.a0, float), len(t)).copy()
        event = stepping.CONTINUE
        while event == stepping.CONTINUE:
            if history.n == history.size:
                history.flush()
            stop = min(history.size, history.n + 2000)  # back here for progress and Ctrl-C
            event, count = stepping.paper_steps(
                state, counters, t, ga, ya, gza, gxb, d_base, kn, ks, a0, self.broken, params,
                rows, tip_rows, h["tip_contact"], history.n, stop, DET_MIN, BREAK_TOLERANCE)
            history.n += count
            (self.prev_delta, self.prev_force, self.delta, self.force, self.k0, self.da_c,
             self.a_c, self.D) = (r.copy() for r in state[:8])
            self.p, self.g = state[9].copy(), state[10].copy()
            self.n_cycles, self.steps = float(counters[0]), int(counters[1])
            self.steps_here = counters[2:].astype(np.int64)
            if event == stepping.UNSTABLE:
                raise _FinalFracture(self.unstable_reason(self.p, self.g))
            if event == stepping.SINGULAR:
                raise SingularStiffness("stiffness matrix became singular: part of the "
                                        "specimen is free to move (tip update)")
            self.after_step()
        self.stale[:] = False
        self.any_stale = False
        self.solver.set_damage(t, self.D)
        ends = self.D == 1.0  # only a contact broken in the last step has D = 1 here
        if ends.any():
            self.close_contacts(ends)
        return event

    def advance_tips(self, ends):
        """Break the tip contacts that reached D = 1 and start the next ones."""
        start = time.perf_counter()
        try:
            return self.move_tips(ends)
        finally:
            self.tip_move_time += time.perf_counter() - start
            self.tip_moves += 1

    def move_tips(self, ends):
        self.broken[ends] += 1
        self.a_c[ends] = 0.0
        self.solver.commit()
        self.damage = self.solver.damage()
        for k in np.flatnonzero(ends):
            taken = np.delete(self.tips, k)
            tip = self.next_tip(int(self.tips[k]), taken)
            if tip is None:
                return (f"no intact contact in tension within {SEARCH_RADIUS:g} d of tip {k} "
                        "(specimen separated)")
            self.tips[k] = tip
        self.D[ends] = 0.0
        self.force, self.delta, self.k0 = self.measure()
        self.start(ends)
        return None
