"""Exact quasi-static equilibrium: one sparse factorisation, then low-rank updates.

K(D) = sum_c (1 - D_c)(k_n bn bn^T + k_s bs bs^T) is factorised once, K0 = P^T L D L^T P
(CHOLMOD, or SuperLU where cvxopt is missing: ``demfat.solvers.factor``), at the damage D0
given at construction (the initial crack).
A change of damage on a set S of contacts is the rank-2|S| update K = K0 - U diag(w) U^T with
w = (D - D0)(k_n, k_s) per contact, solved by the Woodbury identity through a small capacitance
matrix. Two levels keep each fatigue step cheap:

* the *base* holds every contact whose damage differed from D0 at the last ``commit`` (broken
  contacts): K_b^-1 = K0^-1 + Z0 W C^-1 Z0^T, Z0 = K0^-1 U_b, C = I - U_b^T Z0 W;
* the *active* contacts (damage changed since the commit, the crack tips) form a second update
  on K_b whose capacitance system has 2 rows per active contact.

No column of Z0 is stored. Every entry the updates need is a bilinear form
u^T K0^-1 v = (U^-T Pc^T u) . (L^-1 Pr v) of two contact vectors, and a contact vector is local,
so both factors are sparse triangular solves that visit only the few thousand nodes reachable
from the contact (Gilbert-Peierls). The equilibrium of the base is kept as
x_b = x0 + K0^-1 U_b r_b, never formed in full: the displacements of other contacts (the
next-tip search) come from a back-substitution restricted to the nodes they depend on, and a
full backward solve is done only when the whole field is asked for (output). A step costs one
2|S| x 2|S| capacitance solve and a tip move a few sparse solves, both independent of n to
first order.

Degrees of freedom are (u_x, u_y, phi = r theta) per particle, constrained ones removed.
The parts: K0 and the contact vectors (``reference``), the base (``low_rank``), the active
update and the field (``active``), the free-body pins (``pins``: fixed in K0, or springs in
the updates until a factorisation with them fixed replaces K0: ``refold``), the state saved
for ``--resume`` (``checkpoint``);
``ImplicitSolver`` composes them behind the Solver protocol.
"""


import numpy as np
import scipy.sparse as sp

from demfat.contact import stiffness_triplets
from demfat.solvers.breaks import flexibilities, released_energies
from demfat.solvers.checkpoint import checkpoint, rebuild_base
from demfat.solvers.pins import FreeBodies
from demfat.solvers.refold import (add_springs, install, pending_state, reference,
                                   restore_pending, set_springs, start_refold, take_refold)


class ImplicitSolver:
    """Direct sparse Cholesky with two-level Woodbury updates for damage changes: a
    ``Reference`` factorisation, its ``Base`` of committed changes, the ``ActiveUpdate`` of
    the tips, the ``Field`` read from them and the ``FreeBodies`` pins."""

    name = "implicit"
    tolerance = None  #: exact equilibrium

    def __init__(self, packing, kn, ks, load, constraints, measure, damage):
        self._packing = packing
        self._kn = np.asarray(kn, float)
        self._ks = np.asarray(ks, float)
        # scale = d(physical dof)/d(solver dof): 1 for u_x, u_y and 1/r for theta = phi / r;
        # generalised forces are physical ones times scale (M -> M / r).
        self._scale = np.column_stack([np.ones(packing.n_particles), np.ones(packing.n_particles),
                                       1.0 / packing.radii]).ravel()
        self._load = np.asarray(load, float).ravel() * self._scale  # moments M -> M / r
        self._measure = np.asarray(measure, float).ravel() * self._scale
        held = np.unique(3 * constraints[:, 0] + constraints[:, 1])  # the specimen's
        damage = np.array(damage, float)
        self._m = len(damage)
        self._bodies = FreeBodies(packing, self._kn, self._ks, self._load, held, damage)
        #: stiffness of the pins' springs (N/m): a bond's, for a well-conditioned update
        positive = self._kn[self._kn > 0.0]
        self._spring_k = float(np.median(positive)) if len(positive) else 1.0
        self._springs: dict[int, int] = {}  # full dof -> its spring's id (Reference)
        self._refolded = False  # factorised again since the construction
        self._pending = None  # a factorisation under way (``demfat.solvers.refold``)
        _factorise(self, damage)

    @property
    def pinned(self) -> np.ndarray:
        """(k, 2) (particle, dof) pairs the solver fixed to remove free bodies."""
        pins = self._bodies.pins
        return np.column_stack([pins // 3, pins % 3])

    @classmethod
    def for_specimen(cls, specimen):
        return cls(specimen.packing, specimen.kn, specimen.ks, specimen.load,
                   specimen.constraints, specimen.measure, specimen.damage0)

    # -- Solver interface -------------------------------------------------------------------
    def damage(self):
        return self._d[:self._m].copy()

    def set_damage(self, contacts, damage):
        contacts = np.atleast_1d(np.asarray(contacts, np.int64))
        before = self._d[contacts]
        self._d[contacts] = damage
        self._state_changed()
        if self._bodies.update(self._d[:self._m], contacts, before):
            if self._bodies.released():  # a pin of K0 no longer holds: K0 itself changes
                _refold(self)
                return
            contacts = np.concatenate([contacts, set_springs(self)])
        self._active.track(contacts, self._d)

    def commit(self):
        """Move every damage change into the base (x_b = the current equilibrium); check the
        base for singularity. Costs the base's capacitance factorisation, no full solve.
        Where pins are springs (new free bodies), a factorisation with them fixed starts in a
        worker thread, to replace K0 at a later commit (``demfat.solvers.refold``)."""
        take_refold(self)
        if self._active.contacts:
            self._active.state(self._d)
            self._base.absorb(self._active, self._d)
        self._base.damage = self._d.copy()
        self._active.reset({})
        self._state_changed()
        self._base.factor()
        start_refold(self)

    def checkpoint(self):
        """What the solver carries between steps, as arrays (``demfat.solvers.checkpoint``);
        ``restore`` rebuilds the same arithmetic from them."""
        return dict(checkpoint(self._d, self._base, self._active.contacts, self._bodies,
                               self._ref.spring_dofs, self._ref.d0[:self._m] if self._refolded
                               else None), **pending_state(self))

    def restore(self, state):
        """Back to a ``checkpoint`` of a solver built for the same specimen (at its initial
        damage, nothing committed): the springs, G0, its factorisation and x_b are those of
        the run that was checkpointed, bit for bit."""
        _restore(self, state)

    def _state_changed(self):
        """Forget what was solved at the previous damage (the active update, the partial
        back-substitution)."""
        self._active.forget()
        self._field.forget()

    def expect(self, contacts):
        """The sparse factors of ``contacts``, computed together (``Reference.prefetch``)."""
        self._ref.prefetch(np.asarray(contacts, np.int64).tolist())

    def take_sweeps(self):
        """No iterations: a direct solver."""
        return 0

    def stats(self):
        return {}

    def tip_system(self, contacts, as_active=False):
        """The update of ``contacts`` (the crack tips) on the base as plain arrays, for a
        compiled loop that changes only them (``tip_arrays``; ``as_active``: in the active
        set's order, ``active_arrays``); None if other contacts have changed since the last
        commit."""
        contacts = np.asarray(contacts, np.int64)
        return active_arrays(self, contacts) if as_active else tip_arrays(self, contacts)

    def contact_displacements(self, contacts):
        if not (isinstance(contacts, np.ndarray) and contacts.dtype == np.int64):
            contacts = np.atleast_1d(np.asarray(contacts, np.int64))
        ids, w, z = self._active.state(self._d)
        if len(ids) >= len(contacts):  # the fatigue loop's query: the active tips, any order
            at = _positions(ids, contacts)
            if at is not None:
                return z[0::2][at], z[1::2][at]
        dofs, bn, bs = self._ref.rows(contacts)
        x = self._field.at(dofs.ravel(), self._d).reshape(dofs.shape)
        return (bn * x).sum(1), (bs * x).sum(1)

    def tip_displacements(self, contacts):
        """``contact_displacements`` of the tips, made the active set first
        (``ActiveUpdate.extend_to``): from the capacitance system, not a back-substitution
        over all their paths."""
        contacts = np.atleast_1d(np.asarray(contacts, np.int64))
        self._active.extend_to(contacts.tolist())
        return self.contact_displacements(contacts)

    def break_energy(self, contacts):
        """Energy (J) the specimen would release under its constant load if each of
        ``contacts`` broke alone (``demfat.solvers.breaks``); needs the damage committed."""
        return _break_energies(self, np.atleast_1d(np.asarray(contacts, np.int64)))

    def delta_bar(self):
        ids, w, z = self._active.state(self._d)
        value = self._base.gxb
        if len(ids):
            value += self._active.gza @ (w * z)
        return float(value)

    def displacement(self):
        x = np.zeros(3 * self._packing.n_particles)
        x[self._ref.free] = self._field.full(self._d)
        return (x * self._scale).reshape(-1, 3)  # theta = phi / r

    def reactions(self):
        """Support reactions at the constrained dofs (``support_reactions``)."""
        return support_reactions(self)


def tip_arrays(solver, contacts):
    """(G_a, y_a, g^T K_b^-1 U_a, g^T x_b, D_b of the contacts) of the tips ``contacts`` made
    the active set, in their order. With w = (D - D_b)(k_n, k_s) and
    z = (I - G_a diag(w))^-1 y_a the contacts' (delta_n, delta_s) are z and
    delta_bar = g^T x_b + (g^T K_b^-1 U_a)(w z). None if other contacts are active."""
    active = solver._active
    if not set(active.contacts) <= set(contacts.tolist()):
        return None
    if list(active.contacts) != contacts.tolist():
        active.reset(dict.fromkeys(contacts.tolist()))  # in the tips' order
        solver._state_changed()
    active.state(solver._d)
    return active.ga, active.ya, active.gza, solver._base.gxb, solver._base.damage[contacts]


def active_arrays(solver, contacts):
    """(order, G_a, y_a, g^T K_b^-1 U_a, g^T x_b, D_b of the contacts) of the tips
    ``contacts`` as the active set holds them, tip order[j] at its position j (``tip_arrays``
    without reordering it: the capacitance system the step-by-step path solves, bit for
    bit). None unless the active contacts are the tips, all of them, and no tip contact is a
    bond the free-body pins rest on (a change of its damage searches again)."""
    active = solver._active
    at = {c: t for t, c in enumerate(contacts.tolist())}
    if len(active.contacts) != len(at) or set(active.contacts) != set(at):
        return None
    if solver._bodies.pin_bonds[contacts].any():
        return None
    active.state(solver._d)
    order = np.array([at[c] for c in active.contacts], np.int64)
    return (order, active.ga, active.ya, active.gza, solver._base.gxb,
            solver._base.damage[contacts])


def _break_energies(solver, contacts):
    """``ImplicitSolver.break_energy``: the flexibilities on the committed base (active
    contacts, if any, at their committed damage)."""
    if any(solver._d[c] != solver._base.damage[c] for c in solver._active.contacts):
        raise RuntimeError("break_energy needs every damage change committed")
    dn, ds = solver.contact_displacements(contacts)
    flex = flexibilities(solver._ref, solver._base, contacts.tolist())
    return released_energies(flex, dn, ds, solver._kn[contacts], solver._ks[contacts],
                             solver._d[contacts])


def _positions(ids, contacts):
    """Positions of ``contacts`` in ``ids`` (both int64, distinct entries), or None when some
    contact is not there: the active contacts are kept in the order they changed, which after
    one tip of several has moved is not the tips' order, and may hold the pins' springs."""
    if len(ids) == len(contacts) and (ids == contacts).all():
        return slice(None)
    order = np.argsort(ids, kind="stable")
    at = order[np.minimum(np.searchsorted(ids[order], contacts), len(ids) - 1)]
    return at if (ids[at] == contacts).all() else None


def _factorise(solver, damage):
    """Factorise K(damage) with the specimen's constraints and the free-body pins fixed
    (``FreeBodies.fixed_pins``) and ``install`` it."""
    install(solver, reference(solver, solver._bodies.fixed(), damage))


def _refold(solver):
    """A new factorisation at the current damage with every pin fixed in it, at once (a pin
    of K0 no longer holds): the springs and the base start anew, a pending factorisation
    is dropped."""
    solver._pending = None
    solver._bodies.fixed_pins = solver._bodies.pins
    solver._refolded = True
    _factorise(solver, solver._d[:solver._m].copy())


def _restore(solver, state):
    """``ImplicitSolver.restore``: the pins and springs, then the base, its damage and the
    active contacts of the checkpoint ``state``."""
    _restore_pins(solver, state)
    rebuild_base(solver._base, solver._active, state)
    solver._d = np.array(state["damage"], float)
    solver._base.factor()
    solver._active.reset(dict.fromkeys(np.asarray(state["active"], np.int64).tolist()))
    solver._state_changed()
    restore_pending(solver, state)


def _restore_pins(solver, state):
    """The factorisation (where the run factorised again for a free body), the pins and the
    springs of a ``checkpoint``, before its base is rebuilt."""
    if "reference_damage" in state:
        solver._bodies.fixed_pins = np.asarray(state["fixed_pins"], np.int64)
        solver._refolded = True
        _factorise(solver, np.array(state["reference_damage"], float))
    if "pins" in state:
        solver._bodies.restore(state["fixed_pins"], state["pins"], state["pin_bonds"])
    add_springs(solver, np.asarray(state.get("spring_dofs", ()), np.int64).tolist())


def support_reactions(solver):
    """Support reactions K u - f at the constrained dofs and the pins (N, N, N m), in dof
    order; zero when they only remove rigid-body modes of a self-equilibrated load."""
    p = solver._packing
    rows, cols, vals = stiffness_triplets(p.contacts, p.normals, p.arms, p.radii,
                                          solver._kn, solver._ks, solver.damage())
    n3 = 3 * p.n_particles
    k = sp.coo_matrix((vals, (rows, cols)), shape=(n3, n3)).tocsr()
    x = np.zeros(n3)
    x[solver._ref.free] = solver._field.full(solver._d)
    r = (k @ x - solver._load) / solver._scale
    fixed = np.union1d(np.setdiff1d(np.arange(n3), solver._ref.free), solver._bodies.springs())
    return r[fixed]
