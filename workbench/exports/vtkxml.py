"""The ``vtk`` export: VTK XML PolyData for ParaView.

``packing.vtp`` (element centres), ``clusters.vtp`` (grain mass centres) and
``walls.vtp`` (wall segments), ascii, SI units, the simulated time as the
``TIME`` field ParaView reads.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .text import cells, num

def vtk_array(name: str, values: np.ndarray) -> str:
    """One ascii ``<DataArray>``; a 2-D ``values`` gives one component per column."""
    values = np.asarray(values)
    kind = "Int64" if np.issubdtype(values.dtype, np.integer) else "Float64"
    ncomp = 1 if values.ndim == 1 else values.shape[1]
    return (f'        <DataArray type="{kind}" Name="{name}" NumberOfComponents="{ncomp}" '
            f'format="ascii">\n          {" ".join(cells(values.ravel()))}\n'
            '        </DataArray>\n')


def _xyz(xy: np.ndarray) -> np.ndarray:
    """(k, 2) in-plane vectors as (k, 3) with z = 0."""
    return np.column_stack([xy, np.zeros(len(xy))])


def box_fields(final: dict) -> str:
    """FieldData arrays of the container: BOX [x0, y0, x1, y1] (m, the box [0, width] x [0, height])
    and PERIODIC [x, y] (1 where that axis wraps, its period the box's extent: final.npz's period)."""
    width, height = (float(v) for v in final["container"])
    period = float(final.get("period", 0.0))
    return ('      <DataArray type="Float64" Name="BOX" NumberOfTuples="1" NumberOfComponents="4" '
            f'format="ascii">0 0 {num(width)} {num(height)}</DataArray>\n'
            '      <DataArray type="Int32" Name="PERIODIC" NumberOfTuples="1" NumberOfComponents="2" '
            f'format="ascii">{int(period > 0.0)} 0</DataArray>\n')


def vtp_document(points: np.ndarray, cell_kind: str, cell_size: int, t: float,
         point_data: dict[str, np.ndarray], box: str = "") -> str:
    """A VTK XML PolyData document (file format version 0.1, ascii).

    ``points`` are (k, 3) positions in m, or (k, 2) placed at z = 0; each run of ``cell_size``
    consecutive points forms one cell of ``cell_kind`` ("Verts" or "Lines").  The first
    point array is marked as the active scalars, a 3-component "velocity" as the active
    vectors.  The simulated time ``t`` (s) is the ``TIME`` field ParaView reads; ``box``: more
    FieldData arrays (box_fields).
    """
    k = len(points)
    ncells = k // cell_size
    piece = {"NumberOfPoints": k, "NumberOfVerts": 0, "NumberOfLines": 0,
             "NumberOfStrips": 0, "NumberOfPolys": 0, f"NumberOf{cell_kind}": ncells}
    active = {"Scalars": next(iter(point_data))}
    if "velocity" in point_data:
        active["Vectors"] = "velocity"
    cells = (vtk_array("connectivity", np.arange(k))
             + vtk_array("offsets", cell_size * np.arange(1, ncells + 1)))
    return ('<?xml version="1.0"?>\n'
            '<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">\n'
            '  <PolyData>\n'
            '    <FieldData>\n'
            '      <DataArray type="Float64" Name="TIME" NumberOfTuples="1" '
            f'format="ascii">{num(t)}</DataArray>\n'
            + box +
            '    </FieldData>\n'
            f'    <Piece {_xml_attributes(piece)}>\n'
            f'      <PointData {_xml_attributes(active)}>\n'
            + "".join(vtk_array(name, v) for name, v in point_data.items())
            + '      </PointData>\n'
            '      <Points>\n' + vtk_array("Points", points if points.shape[1] == 3 else _xyz(points))
            + '      </Points>\n'
            f'      <{cell_kind}>\n' + cells + f'      </{cell_kind}>\n'
            '    </Piece>\n'
            '  </PolyData>\n'
            '</VTKFile>\n')


def field_array(name: str, values: np.ndarray) -> str:
    """One ascii FieldData ``<DataArray>``: a (tuples, components) or (tuples,) array."""
    values = np.asarray(values)
    kind = "Int64" if np.issubdtype(values.dtype, np.integer) else "Float64"
    ncomp = 1 if values.ndim == 1 else values.shape[1]
    return (f'      <DataArray type="{kind}" Name="{name}" NumberOfTuples="{len(values)}" '
            f'NumberOfComponents="{ncomp}" format="ascii">{" ".join(cells(values.ravel()))}</DataArray>\n')


def _xml_attributes(attributes: dict) -> str:
    """``key="value"`` pairs for an XML start tag (values free of markup characters)."""
    return " ".join(f'{key}="{value}"' for key, value in attributes.items())


def files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """``packing.vtp`` (element centres), ``clusters.vtp`` (mass centres), ``walls.vtp``.

    Element arrays: radius (real, m), coat (m), cluster_id, velocity (m/s, 3 comps).
    Every file's FieldData: TIME, BOX and PERIODIC (box_fields).
    Cluster arrays: angle (rad), velocity (m/s, 3 comps), omega (rad/s), mass (kg),
    inertia (kg m^2), area (m^2), semi_axes (m, [a, b]), shape (0 disk, 1 ellipse).
    """
    t, box = final["t"], box_fields(final)
    elements = vtp_document(final["element_position"], "Verts", 1, t, {
        "radius": final["element_radius"], "coat": final["element_coat"],
        "cluster_id": final["element_cluster"], "velocity": _xyz(final["element_velocity"])}, box)
    clusters = vtp_document(final["cluster_position"], "Verts", 1, t, {
        "angle": final["cluster_angle"], "velocity": _xyz(final["cluster_velocity"]),
        "omega": final["cluster_omega"], "mass": final["cluster_mass"],
        "inertia": final["cluster_inertia"], "area": final["cluster_area"],
        "semi_axes": final["cluster_semi_axes"], "shape": final["cluster_shape"]}, box)
    walls = vtp_document(final["walls"].reshape(-1, 2), "Lines", 2, t, {
        "wall_id": np.repeat(np.arange(len(final["walls"])), 2)}, box)
    return [("packing.vtp", elements), ("clusters.vtp", clusters), ("walls.vtp", walls)]


