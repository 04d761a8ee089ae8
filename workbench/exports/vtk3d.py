"""The ``vtk`` export of a 3-D packing: VTK XML PolyData for ParaView's Glyph filter.

``packing.vtp`` (element centres), ``clusters.vtp`` (grain mass centres) and ``walls.vtp``
(one point per wall row), ascii, SI, the simulated time as the ``TIME`` field and the wall
rows as the ``WALLS`` field (k x 8: kind, p, u, radius; k x 9 with a hopper's cone, its half angle
the ninth) of every file.  Spheres at their
size: Glyph, glyph type Sphere, Scale Array ``diameter``, scale factor 1 (the sphere glyph
has radius 0.5); grains' axes: Glyph, glyph type Arrow (or Cylinder), Orientation Array
``director`` on clusters.vtp.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .rigid3d import director, element_velocity
from .vtkxml import field_array, vtp_document


def files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """``packing.vtp``, ``clusters.vtp`` and ``walls.vtp``.

    Element arrays: radius (real, m), diameter (2 radius, m), coat (m), cluster_id,
    velocity (m/s, as a point of its rigid grain), orientation (its grain's unit quaternion
    w, x, y, z, body -> world), director (its grain's major axis, the body x axis, unit).
    Cluster arrays: orientation, director, velocity (m/s), omega (rad/s, world frame),
    mass (kg), inertia (kg m^2, principal moments about the body x, y, z axes), elements
    (the grain's element count). Wall arrays: kind (0 plane, 1 cylinder, 2 cone), direction (the
    plane's normal into the bed, the cylinder's axis, the cone's opening from its apex, the point),
    radius (m; 0 for a plane; a cone's outlet radius) and, where there is a cone, half_angle (rad;
    0 for the other kinds).
    """
    t, walls = final["t"], final["walls"]
    walls = walls.reshape(-1, walls.shape[-1] if walls.ndim == 2 and walls.shape[-1] == 9 else 8)
    fields = field_array("WALLS", walls)
    owner = final["element_cluster"]
    q, axis = final["cluster_orientation"], director(final)
    elements = vtp_document(final["element_position"], "Verts", 1, t, {
        "radius": final["element_radius"], "diameter": 2.0 * final["element_radius"],
        "coat": final["element_coat"], "cluster_id": owner, "velocity": element_velocity(final),
        "orientation": q[owner], "director": axis[owner]}, fields)
    clusters = vtp_document(final["cluster_position"], "Verts", 1, t, {
        "orientation": q, "director": axis, "velocity": final["cluster_velocity"],
        "omega": final["cluster_omega"], "mass": final["cluster_mass"], "inertia": final["cluster_inertia"],
        "elements": final["cluster_end"] - final["cluster_start"]}, fields)
    cone = {"half_angle": walls[:, 8]} if walls.shape[1] == 9 else {}
    wall_points = vtp_document(walls[:, 1:4].reshape(-1, 3), "Verts", 1, t, {
        "kind": walls[:, 0].astype(np.int64), "direction": walls[:, 4:7].reshape(-1, 3),
        "radius": walls[:, 7], **cone}, fields)
    return [("packing.vtp", elements), ("clusters.vtp", clusters), ("walls.vtp", wall_points)]
