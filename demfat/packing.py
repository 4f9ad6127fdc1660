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
    facets: np.ndarray  #: (n_contacts, 2, 2) end points of each bond's facet: the edge its two particles' Laguerre cells share, m

    @property
    def n_particles(self) -> int:
        return len(self.radii)

    @property
    def n_contacts(self) -> int:
        return len(self.contacts)

    @property
    def facet_length(self) -> np.ndarray:
        """(n_contacts,) length of each bond's facet, m."""
        return np.linalg.norm(self.facets[:, 1] - self.facets[:, 0], axis=1)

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
    Each facet (the shared edge of the two square cells) has length d along t = (-n_y, n_x),
    centred on the contact point.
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
    mid = positions[contacts[:, 0]] + normals * (d / 2)
    half = np.column_stack([-normals[:, 1], normals[:, 0]]) * (d / 2)
    facets = np.stack([mid - half, mid + half], axis=1)
    return Packing(positions, radii, contacts, normals, arms, facets)
