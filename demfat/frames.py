"""Frames: the whole field of the lattice at chosen moments of a run (``[output] frames = K``).

A frame is one equilibrium: the displacement u_x, u_y (m) and rotation theta (rad) of every
particle, and the damage D, normal force F_n and shear force F_s (N) of every bond (Eq. 1-2).
A run with frames takes one at the start, one after each tip move that completes another K
bonds broken by the run, and one at the end. Frames are what `demfat export vtk` turns into
ParaView files; the fatigue loop only calls ``FrameRecorder`` after each tip move.
"""

from dataclasses import dataclass

import numpy as np

from demfat.contact import contact_displacements, contact_forces


@dataclass(frozen=True)
class Frame:
    """The field at one equilibrium, SI units."""

    n_cycles: float  #: N, cycles
    a: float  #: crack length, mean of the tips, m
    broken: int  #: bonds broken by the run so far
    displacement: np.ndarray  #: (n_particles, 2) u_x, u_y, m
    rotation: np.ndarray  #: (n_particles,) theta, rad
    damage: np.ndarray  #: (n_contacts,) D
    force_n: np.ndarray  #: (n_contacts,) F_n = (1 - D) k_n0 delta_n, N (Eq. 1)
    force_s: np.ndarray  #: (n_contacts,) F_s = (1 - D) k_s0 delta_s, N (Eq. 2)


#: Datasets of a frame: name -> (Frame attribute, units, description).
FIELDS = {
    "displacement": ("displacement", "m", "particle displacement u_x, u_y"),
    "rotation": ("rotation", "rad", "particle rotation theta"),
    "damage": ("damage", "1", "damage D of each bond"),
    "force_n": ("force_n", "N", "normal force F_n = (1 - D) k_n0 delta_n of each bond (Eq. 1)"),
    "force_s": ("force_s", "N", "shear force F_s = (1 - D) k_s0 delta_s of each bond (Eq. 2)"),
}


def bond_forces(packing, kn, ks, u, damage):
    """F_n, F_s (N) of every bond from the particle field u = (u_x, u_y, theta) (Eq. 1-2)."""
    ids = np.arange(packing.n_contacts, dtype=np.int64)
    dn, ds = contact_displacements(np.ascontiguousarray(u, float), packing.contacts,
                                   packing.normals, packing.arms, ids)
    return contact_forces(dn, ds, np.asarray(kn, float), np.asarray(ks, float),
                          np.asarray(damage, float))


def frame_of(specimen, solver, n_cycles, a, broken) -> Frame:
    """The field of ``solver``'s current equilibrium (one full solve with the implicit
    solver)."""
    u = np.array(solver.displacement(), float)
    damage = np.asarray(solver.damage(), float)
    fn, fs = bond_forces(specimen.packing, specimen.kn, specimen.ks, u, damage)
    return Frame(float(n_cycles), float(a), int(broken), u[:, :2].copy(), u[:, 2].copy(),
                 damage, fn, fs)


def initial_crack_length(specimen) -> float:
    """Mean crack length of the tips at N0: a0 plus a partly cracked tip's a_c0, m."""
    a_c0 = specimen.initial_a_c
    return float(np.mean(specimen.a0) + (np.mean(a_c0) if a_c0 is not None else 0.0))


class FrameRecorder:
    """Decides when a frame is due and hands it to ``sink(frame)`` (the results writer).

    Call ``start`` before the loop, pass the recorder as the loop's ``on_tip_move``, and
    call ``finish`` after a run that completed.
    """

    def __init__(self, specimen, every: int, sink):
        if every < 1:
            raise ValueError("frames every K broken bonds needs K >= 1")
        self.specimen, self.every, self.sink = specimen, int(every), sink
        self.count = 0
        self.last = None  # (N, broken) of the last frame

    def take(self, solver, n_cycles, a, broken):
        self.sink(frame_of(self.specimen, solver, n_cycles, a, broken))
        self.count += 1
        self.last = (float(n_cycles), int(broken))

    def start(self, solver, n_start):
        self.take(solver, n_start, initial_crack_length(self.specimen), 0)

    def state(self) -> dict:
        """What a resumed run needs to go on taking frames (attributes of /state)."""
        n, broken = self.last if self.last else (np.nan, -1)
        return dict(frames=self.count, frames_last_N=n, frames_last_broken=broken)

    def restore(self, attrs):
        """Back to a ``state``."""
        self.count = int(attrs.get("frames", 0))
        broken = int(attrs.get("frames_last_broken", -1))
        self.last = None if broken < 0 else (float(attrs["frames_last_N"]), broken)

    def __call__(self, broken, n_cycles, a, solver):
        """The loop's tip-move callback: a frame when another K bonds have broken."""
        done = self.last[1] if self.last else 0
        if broken // self.every > done // self.every:
            self.take(solver, n_cycles, a, broken)

    def finish(self, solver, n_cycles, a, broken):
        """The final frame, unless the last one already is this state."""
        if self.last != (float(n_cycles), int(broken)):
            self.take(solver, n_cycles, a, broken)
