"""Particle packings: centres, radii and the list of bonded contacts.

A contact joins particles p -> q; its unit normal n points from p to q and its contact point
lies on the segment between the centres, at distance ``arm[:, 0]`` from p and ``arm[:, 1]``
from q. All lengths in metres.
"""

from dataclasses import dataclass, field
from functools import cached_property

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

    @cached_property
    def facet_length(self) -> np.ndarray:
        """(n_contacts,) length of each bond's facet, m (computed once: the tips read it at
        every move)."""
        return np.linalg.norm(self.facets[:, 1] - self.facets[:, 0], axis=1)

    @property
    def contact_points(self) -> np.ndarray:
        """(n_contacts, 2) contact points, m."""
        p = self.contacts[:, 0]
        return self.positions[p] + self.normals * self.arms[:, :1]

    @property
    def tangents(self) -> np.ndarray:
        """(n_contacts, 2) unit tangents t = (-n_y, n_x), the direction of each facet."""
        return np.column_stack([-self.normals[:, 1], self.normals[:, 0]])

    @cached_property
    def mean_diameter(self) -> float:
        """Mean particle diameter, 2 r averaged over the particles, m (computed once: the
        crack fronts read it at every tip move)."""
        return float(2.0 * np.mean(self.radii))

    #: (k, 2) (particle, dof) pairs whose fixing removes the packing's zero-energy modes
    #: other than the rigid-body ones (dof 2 = theta): the square lattice's checkerboard
    #: rotation; none for packings whose shear bonds resist every rotation pattern.
    zero_modes: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))


def square_packing(n_cols: int, n_rows: int, diameter: float) -> Packing:
    """Regular square packing of ``n_cols`` x ``n_rows`` discs of one diameter (m).

    Particle (row, col) has index ``row * n_cols + col`` and centre ((col + 1/2) d, (row + 1/2) d),
    so the packing fills [0, n_cols d] x [0, n_rows d]. Contacts join horizontal neighbours
    (normal +x) first, then vertical neighbours (normal +y); the contact point is the midpoint.
    Each facet (the edge the two square Voronoi cells share) has length d, centred on the
    contact point along t = (-n_y, n_x). With free rotations and no contact moment the lattice
    has a zero-energy rotation mode besides the rigid ones, the checkerboard theta_i = +-1
    (every r (theta_p + theta_q) vanishes): fixing theta of particle 0 removes it.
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
    points = positions[contacts[:, 0]] + normals * (d / 2)
    half = 0.5 * d * np.column_stack([-normals[:, 1], normals[:, 0]])
    facets = np.stack([points - half, points + half], axis=1)
    return Packing(positions, radii, contacts, normals, arms, facets,
                   zero_modes=np.array([[0, 2]], np.int64))
