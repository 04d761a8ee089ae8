"""What the engine is built from: its options, the clusters' topology, its errors.

Plain Python and NumPy; nothing here touches Taichi, so the run layer can build
these before `ti.init`.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EngineOptions:
    precision: str = "f64"             # "f64" or "f32": float type of every field
    damping: str = "tsuji"             # "tsuji" (delta^1/4 damping) or "kuwabara_kono" (delta^1/2)
    tangential: str = "coulomb"        # "coulomb" (regularised sliding) or "mindlin" (history spring)
    clip_tensile: bool = False         # clip the normal force at zero
    max_neighbours: int = 48           # neighbour-list slots per element (every neighbour, both ways)
    skin: float = 1e-4                 # Verlet skin, m
    slip_velocity: float = 1e-4        # Coulomb regularisation speed, m/s
    max_contact_radius: float = 0.0    # largest element radius + coat the grid must serve, m
    serial_below: int = 1000           # beds with at most this many elements step in one serial kernel
                                       # per chunk (no launch overhead; one thread); larger beds step
                                       # on every thread (CPU) or the GPU
    stepping: str = "auto"             # "auto" (by serial_below and the backend), or force "serial",
                                       # "threads" (CPU) or "launches" (tests and benchmarks)


@dataclass(frozen=True)
class Topology:
    """Clusters and elements built in NumPy (workbench.bed), uploaded once."""
    cluster_start: np.ndarray     # (n,) first element of each cluster
    cluster_end: np.ndarray       # (n,) one past the last element (half-open)
    cluster_mass: np.ndarray      # (n,) kg
    cluster_inertia: np.ndarray   # (n,) kg m^2
    element_cluster: np.ndarray   # (m,) owning cluster
    element_offset: np.ndarray    # (m, 2) body-frame offset from the mass centre, m
    element_radius: np.ndarray    # (m,) real radius, m

    @property
    def n_clusters(self) -> int:
        return int(self.cluster_start.shape[0])

    @property
    def n_elements(self) -> int:
        return int(self.element_cluster.shape[0])


class NeighbourOverflow(RuntimeError):
    """The neighbour list ran out of slots; raise `neighbour.max_per_element`."""


# The last-resort guard: a body whose explicit demands (the sum the contact law reports,
# ContactLaw.guards: its dashpots' c/m) came to dt * sum c/m above this in the previous
# force pass has them all scaled down by one factor, to this (the explicit step diverges
# near dt * sum c/m = 1 of all of them together, PHYSICS.md "Stability is per body"). The
# time step is chosen below it (timestep.damping_number, whose preset range ends here) so
# that it never binds; World.guarded_contact_steps counts the contact-steps it changed.
GUARD_DEMAND = 0.5
