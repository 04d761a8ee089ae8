"""The ``csv`` export: ``clusters.csv`` and ``elements.csv``, SI, floats in shortest round-trip form."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.finalnpz import SHAPE_NAMES

from .text import lines

CLUSTER_COLUMNS = ("id", "shape", "x", "y", "angle", "vx", "vy", "omega", "mass",
                   "inertia", "a", "b", "area")
ELEMENT_COLUMNS = ("id", "cluster", "x", "y", "radius", "coat", "offset_x", "offset_y")


def files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """``clusters.csv`` (SI; shape by name) and ``elements.csv`` (id = element index)."""
    n, m = final["cluster_mass"].size, final["element_radius"].size
    clusters = lines([
        np.arange(n), np.array(SHAPE_NAMES)[final["cluster_shape"]],
        *final["cluster_position"].T, final["cluster_angle"], *final["cluster_velocity"].T,
        final["cluster_omega"], final["cluster_mass"], final["cluster_inertia"],
        *final["cluster_semi_axes"].T, final["cluster_area"]], sep=",")
    elements = lines([
        np.arange(m), final["element_cluster"], *final["element_position"].T,
        final["element_radius"], final["element_coat"], *final["element_offset"].T], sep=",")
    return [("clusters.csv", ",".join(CLUSTER_COLUMNS) + "\n" + clusters),
            ("elements.csv", ",".join(ELEMENT_COLUMNS) + "\n" + elements)]


