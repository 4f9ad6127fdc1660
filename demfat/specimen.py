"""Specimens: a packing with its loads, rigid-body constraints, initial crack and crack tips.

The double-edge-cracked plate of Sec. 4.1 (Fig. 5a): width 2b, height h, thickness w, a square
packing of diameter d, a crack line at mid-height made of the vertical contacts between the two
middle rows, initial cracks of length a0 (broken contacts, D = 1) from both edges, and the
maximum stress sigma of the 0 -> sigma cycle applied as forces sigma d w on every top-row
particle (up) and bottom-row particle (down).
"""

from dataclasses import dataclass

import numpy as np

from demfat.packing import Packing, square_packing


@dataclass(frozen=True)
class Specimen:
    """Everything a solver and the fatigue loop need to know about the structure."""

    kind: str  #: "plate"
    packing: Packing
    kn: np.ndarray  #: (n_contacts,) intact normal stiffness k_n0, N/m
    ks: np.ndarray  #: (n_contacts,) intact shear stiffness k_s0, N/m
    load: np.ndarray  #: (n_particles, 3) applied force x, y (N) and moment (N m)
    constraints: np.ndarray  #: (k, 2) fixed (particle, dof) pairs, dof 0 = u_x, 1 = u_y, 2 = theta
    measure: np.ndarray  #: (n_particles, 3) weights of the displacement measure delta_bar
    damage0: np.ndarray  #: (n_contacts,) damage at N = 0 (initial cracks at D = 1)
    tips: np.ndarray  #: (n_tips,) contact of each crack tip at N = 0
    crack_lines: np.ndarray  #: (n_tips, n) contacts of each tip's straight crack line, edge first
    a0: float  #: initial crack length of each tip, m
    ref_length: float  #: length that normalises a (b for the plate), m
    thickness: float  #: w, m
    diameter: float  #: d, m
    n_cols: int
    n_rows: int
    total_load: float  #: resultant of the load on one side, F = sigma 2b w, N

    @property
    def n_tips(self) -> int:
        return len(self.tips)

    def intact_delta_bar(self) -> float:
        """Closed form of the intact lattice: delta_bar = (n_rows - 1) F / (n_cols k_n), m.

        Each of the n_cols vertical contact columns carries F / n_cols through n_rows - 1
        contacts in series (Eq. 1, no lateral coupling since nu = 0 for k_s = k_n).
        """
        return (self.n_rows - 1) * self.total_load / (self.n_cols * float(self.kn[0]))


def plate(width: float, height: float, thickness: float, diameter: float, crack_length: float,
          sigma: float, kn: float, ks: float) -> Specimen:
    """Double-edge-cracked plate of Sec. 4.1 (all inputs SI; dimensions whole multiples of d)."""
    d = float(diameter)
    n_cols = int(round(width / d))
    n_rows = int(round(height / d))
    n0 = int(round(crack_length / d))
    if n_rows < 2 or n_cols < 2 * n0 + 1:
        raise ValueError("plate needs at least 2 rows and an intact ligament")
    packing = square_packing(n_cols, n_rows, d)
    n_h = n_rows * (n_cols - 1)  # horizontal contacts come first in square_packing
    # Vertical contacts between rows r0 and r0 + 1 (the crack line) have index n_h + r0 n_cols + col.
    r0 = n_rows // 2 - 1
    line = n_h + r0 * n_cols + np.arange(n_cols)
    left = line
    right = line[::-1]
    damage0 = np.zeros(packing.n_contacts)
    damage0[left[:n0]] = 1.0
    damage0[right[:n0]] = 1.0
    half = (n_cols + 1) // 2
    crack_lines = np.array([left[:half], right[:half]])
    tips = np.array([left[n0], right[n0]])

    top = np.arange((n_rows - 1) * n_cols, n_rows * n_cols)
    bottom = np.arange(n_cols)
    force = sigma * d * thickness
    load = np.zeros((packing.n_particles, 3))
    load[top, 1] = force
    load[bottom, 1] = -force
    measure = np.zeros((packing.n_particles, 3))
    measure[top, 1] = 1.0 / n_cols
    measure[bottom, 1] = -1.0 / n_cols
    # The load is self-equilibrated and moment-free, so these four constraints (two translations,
    # the rigid rotation and the checkerboard rotation mode theta_i = +-1 of the lattice) carry no
    # reaction.
    constraints = np.array([[0, 0], [0, 1], [0, 2], [n_cols - 1, 1]])
    m = packing.n_contacts
    return Specimen(
        kind="plate", packing=packing, kn=np.full(m, float(kn)), ks=np.full(m, float(ks)),
        load=load, constraints=constraints, measure=measure, damage0=damage0, tips=tips,
        crack_lines=crack_lines, a0=n0 * d, ref_length=width / 2, thickness=thickness,
        diameter=d, n_cols=n_cols, n_rows=n_rows, total_load=sigma * width * thickness,
    )
