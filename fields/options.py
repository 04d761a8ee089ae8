"""What the engine is built from: its options, the clusters' topology, its errors.

Plain Python and NumPy; nothing here touches Taichi, so the run layer can build
these before `ti.init`.
"""

from dataclasses import dataclass

import numpy as np


# The product's defaults where the preset leaves a key unset (workbench.run._engine_options
# resolves every EngineOptions field; the preset's `validate --keys` text states these).
SKIN_PER_RADIUS = 0.25   # neighbour.skin unset: the Verlet skin is this x the mean element radius
SLOTS_MULTI = 96         # neighbour.max_per_element unset, some grain of several elements
SLOTS_SINGLE = 32        # neighbour.max_per_element unset, every grain one element
SERIAL_BELOW = 1000      # engine.serial_below unset, CPU: beds up to this many elements step serially


# Field capacities. Taichi compiles every field's shape into every kernel, and its offline cache
# keys a kernel by its source and the shapes of the fields (Taichi 1.7), so the fields are
# allocated in buckets of a geometric ladder (2^k and 3 * 2^(k-1): steps of 1.5 and 1.33, about
# sqrt 2 on average) and the kernels loop over the live counts, read from 0-d fields at run time
# (fields/state.py): every bed whose counts fall in the same buckets runs the same compiled
# kernels. The spare capacity is never read (tests/test_capacity.py).
CAPACITY_LEAST = 64        # the smallest bucket of clusters, elements and grid cells
WALL_CAPACITY_LEAST = 8    # ... of wall segments


def capacity(count: int, least: int = CAPACITY_LEAST) -> int:
    """The bucket `count` items are allocated in: the smallest 2^k or 3 * 2^(k-1) that holds
    them, at least `least` (a power of two)."""
    size = least
    while size < count:
        if size * 3 // 2 >= count and size % 2 == 0:
            return size * 3 // 2
        size *= 2
    return size


def default_skin(element_radius) -> float:
    """The Verlet skin of a bed whose preset leaves neighbour.skin unset, m."""
    return SKIN_PER_RADIUS * float(np.mean(element_radius))


def default_slots(multi_element: bool) -> int:
    """Neighbour-list slots per element (full lists: both directions) where the preset leaves
    neighbour.max_per_element unset; `multi_element`: some grain has several elements."""
    return SLOTS_MULTI if multi_element else SLOTS_SINGLE


@dataclass(frozen=True)
class EngineOptions:
    """Every choice the engine is built with, all resolved by the run layer (no defaults here:
    the product's are the preset's and the constants above)."""
    precision: str             # "f64" or "f32": float type of every field
    normal: str                # the normal law's kernel (fields/laws.py): "hertz" or "hooke"
    damping: str               # hertz: "tsuji" (delta^1/4 damping) or "kuwabara_kono" (delta^1/2)
    tangential: str            # "coulomb" (regularised sliding) or "mindlin" (history spring)
    clip_tensile: bool         # clip the normal force at zero
    max_neighbours: int        # neighbour-list slots per element (every neighbour, both ways)
    skin: float                # Verlet skin, m
    slip_velocity: float       # Coulomb regularisation speed, m/s
    max_contact_radius: float  # largest element radius + coat the grid must serve, m
    serial_below: int          # beds with at most this many elements step in one serial kernel
                               # per chunk (no launch overhead; one thread); larger beds step
                               # on every thread (CPU) or the GPU
    stepping: str              # "auto" (by serial_below and the backend), or force "serial",
                               # "threads" (CPU) or "launches" (tests and benchmarks)
    room: int                  # clusters, elements and grid cells the fields' capacity buckets
                               # hold beyond the bed's own (capacity): a later pour's grains


@dataclass(frozen=True)
class Topology:
    """Clusters and elements built in NumPy (workbench.bed), uploaded once."""
    cluster_start: np.ndarray     # (n,) first element of each cluster
    cluster_end: np.ndarray       # (n,) one past the last element (half-open)
    cluster_mass: np.ndarray      # (n,) kg
    cluster_inertia: np.ndarray   # (n,) kg m^2; 3-D: (n, 3) principal moments
    element_cluster: np.ndarray   # (m,) owning cluster
    element_offset: np.ndarray    # (m, dim) body-frame offset from the mass centre, m (3-D: principal frame)
    element_radius: np.ndarray    # (m,) real radius, m

    @property
    def dim(self) -> int:
        """The bed's dimension, from the offsets' columns: 2 or 3."""
        return int(np.shape(self.element_offset)[1])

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
