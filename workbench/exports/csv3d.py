"""The ``csv`` export of a 3-D packing: ``clusters.csv`` and ``elements.csv``, SI, floats in shortest
round-trip form (orientation the unit quaternion w, x, y, z, body -> world; omega in the world frame)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .rigid3d import director, element_velocity
from .text import lines

CLUSTER_COLUMNS = ("id", "elements", "x", "y", "z", "qw", "qx", "qy", "qz", "major_x", "major_y", "major_z",
                   "vx", "vy", "vz", "omega_x", "omega_y", "omega_z", "mass", "i1", "i2", "i3")
ELEMENT_COLUMNS = ("id", "cluster", "x", "y", "z", "radius", "coat", "offset_x", "offset_y", "offset_z",
                   "vx", "vy", "vz")


def files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """``clusters.csv`` (elements: the grain's element count; major: its body x axis in the world;
    i1 i2 i3: principal moments about the body x, y, z axes) and ``elements.csv`` (id = element
    index; offset in the body frame; velocity as a point of its rigid grain)."""
    n, m = final["cluster_mass"].size, final["element_radius"].size
    clusters = lines([
        np.arange(n), final["cluster_end"] - final["cluster_start"], *final["cluster_position"].T,
        *final["cluster_orientation"].T, *director(final).T, *final["cluster_velocity"].T,
        *final["cluster_omega"].T, final["cluster_mass"], *final["cluster_inertia"].T], sep=",")
    elements = lines([
        np.arange(m), final["element_cluster"], *final["element_position"].T, final["element_radius"],
        final["element_coat"], *final["element_offset"].T, *element_velocity(final).T], sep=",")
    return [("clusters.csv", ",".join(CLUSTER_COLUMNS) + "\n" + clusters),
            ("elements.csv", ",".join(ELEMENT_COLUMNS) + "\n" + elements)]
