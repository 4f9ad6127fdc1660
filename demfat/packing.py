"""Particle packings: centres, radii and the list of bonded contacts.

A contact joins particles p -> q; its unit normal n points from p to q and its contact point
lies on the segment between the centres, at distance ``arm[:, 0]`` from p and ``arm[:, 1]``
from q. All lengths in metres.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Packing:
    """An assembly of discs and the contacts that bond them."""

    positions: np.ndarray  #: (n_particles, 2) centres, m
    radii: np.ndarray  #: (n_particles,) radii, m
    contacts: np.ndarray  #: (n_contacts, 2) particle indices p, q
    normals: np.ndarray  #: (n_contacts, 2) unit normals p -> q
    arms: np.ndarray  #: (n_contacts, 2) centre-to-contact-point distances of p and q, m

    @property
    def n_particles(self) -> int:
        return len(self.radii)

    @property
    def n_contacts(self) -> int:
        return len(self.contacts)

    @property
    def contact_points(self) -> np.ndarray:
        """(n_contacts, 2) contact points, m."""
        p = self.contacts[:, 0]
        return self.positions[p] + self.normals * self.arms[:, :1]


def square_packing(n_cols: int, n_rows: int, diameter: float) -> Packing:
    """Regular square packing of ``n_cols`` x ``n_rows`` discs of one diameter (m).

    Particle (row, col) has index ``row * n_cols + col`` and centre ((col + 1/2) d, (row + 1/2) d),
    so the packing fills [0, n_cols d] x [0, n_rows d]. Contacts join horizontal neighbours
    (normal +x) first, then vertical neighbours (normal +y); the contact point is the midpoint.
    """
    if n_cols < 1 or n_rows < 1 or diameter <= 0:
        raise ValueError("square_packing needs n_cols, n_rows >= 1 and diameter > 0")
    d = float(diameter)
    col, row = np.meshgrid(np.arange(n_cols), np.arange(n_rows))
    index = (row * n_cols + col).ravel()
    positions = np.empty((n_cols * n_rows, 2))
    positions[index, 0] = (col.ravel() + 0.5) * d
    positions[index, 1] = (row.ravel() + 0.5) * d
    grid = np.arange(n_cols * n_rows).reshape(n_rows, n_cols)
    horizontal = np.column_stack([grid[:, :-1].ravel(), grid[:, 1:].ravel()])
    vertical = np.column_stack([grid[:-1, :].ravel(), grid[1:, :].ravel()])
    contacts = np.vstack([horizontal, vertical]).astype(np.int64)
    normals = np.vstack([np.tile([1.0, 0.0], (len(horizontal), 1)),
                         np.tile([0.0, 1.0], (len(vertical), 1))])
    radii = np.full(n_cols * n_rows, d / 2)
    arms = np.full((len(contacts), 2), d / 2)
    return Packing(positions, radii, contacts, normals, arms)
