"""A read-only picture of the simulation at one instant: what renderers and writers consume.

The run loop copies state out of the Taichi fields into a :class:`Snapshot`
(NumPy arrays, SI units); renderers, plots, the viewer and exporters only ever
read snapshots, so they can never change the physics.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Snapshot:
    t: float                          # simulated time, s
    stage: str                        # protocol stage label, e.g. "coated", "released", "ramp"
    gravity_factor: float             # current gravity / nominal gravity, 1
    element_position: np.ndarray      # (m, 2) element centres, m; 3-D: (m, 3)
    element_radius: np.ndarray        # (m,) real radii, m
    element_coat: np.ndarray          # (m,) imaginary-coat thickness d_c, m (0 when no coat)
    element_cluster: np.ndarray       # (m,) owning cluster id, int
    cluster_position: np.ndarray      # (n, 2) mass centres, m
    cluster_angle: np.ndarray         # (n,) rad; 3-D: (n, 4) unit quaternions (w, x, y, z), body -> world
    cluster_velocity: np.ndarray      # (n, 2) m/s; 3-D: (n, 3)
    cluster_omega: np.ndarray         # (n,) rad/s; 3-D: (n, 3)
    cluster_contacts: np.ndarray      # (n,) number of element contacts (particles and walls)
    walls: np.ndarray                 # (k, 2, 2) wall segments [[x0, y0], [x1, y1]], m; 3-D: (k, 8) rows
                                      # [kind, px, py, pz, ux, uy, uz, radius] (workbench.render3d)
    container: object                 # (width, height), m, the box [0, width] x [0, height]; 3-D: the bed's Container3D
    window: tuple                     # measurement window (x0, y0, w, h), m; 3-D: (x0, y0, z0, w, d, h)
    packing_fraction: float           # exact, in the window (nan before the first measurement)
    e_star: float                     # E_k(t) / E_k(0) (nan before the first measurement)
    history: dict = field(default_factory=dict)  # time series so far: column name -> 1-D array

    @property
    def dimension(self) -> int:
        """2 or 3: the number of coordinates of an element's position."""
        return int(self.element_position.shape[1]) if self.element_position.ndim == 2 else 2

    @property
    def n_clusters(self) -> int:
        return int(self.cluster_position.shape[0])

    @property
    def n_elements(self) -> int:
        return int(self.element_position.shape[0])
