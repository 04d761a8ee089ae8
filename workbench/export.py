"""Exports of a finished run's packing (``final.npz``) for the tools people already use.

Three formats, each written atomically into its own folder (``RUN/export/FORMAT`` by
default):

- ``lammps``: ``packing.data`` for ``read_data``, ``packing.rigid`` (the exact mass,
  centre and inertia of every multi-element grain, for ``fix rigid/small ... infile``)
  and ``in.packing.lammps``, an input script that runs the packing on.  Checked
  against LAMMPS 29 Sep 2021 (Debian's ``lmp``); every LAMMPS fact relied on is stated
  where it is used.
- ``vtk``: VTK XML PolyData for ParaView: ``packing.vtp`` (elements), ``clusters.vtp``
  (grains) and ``walls.vtp`` (wall segments).
- ``csv``: ``clusters.csv`` and ``elements.csv``, floats in shortest round-trip form.
- ``lammps-deck``: ``in.deck.lammps``, ``deck.data`` (and ``deck.rigid`` for ellipses): the
  run's whole *protocol* (pour, SAA by gravity, ICA, ICA+SAA) from the bed's initial state,
  for LAMMPS on a cluster; it prints ``PACKING_FRACTION <phi>`` at the end (see
  :func:`_deck_files`).  Needs the run's ``config.resolved.yaml``, not its ``final.npz``.

All quantities are SI (m, s, kg, rad).  Exporters only read the run; they never
change it.
"""
from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import yaml

from workbench.atomic import write_text
from workbench.errors import WorkbenchError

FORMATS = ("lammps", "vtk", "csv", "lammps-deck")
SHAPE_NAMES = ("disk", "ellipse")          # index = the cluster_shape code
MASS_MODELS = ("spheres", "lamina")

# final.npz contents: key -> expected shape, "n" clusters, "m" elements, "k" walls.
FINAL_LAYOUT: dict[str, tuple] = {
    "cluster_position": ("n", 2), "cluster_angle": ("n",), "cluster_velocity": ("n", 2),
    "cluster_omega": ("n",), "cluster_mass": ("n",), "cluster_inertia": ("n",),
    "cluster_shape": ("n",), "cluster_semi_axes": ("n", 2), "cluster_area": ("n",),
    "cluster_start": ("n",), "cluster_end": ("n",),
    "element_position": ("m", 2), "element_radius": ("m",), "element_cluster": ("m",),
    "element_offset": ("m", 2), "element_coat": ("m",), "element_velocity": ("m", 2),
    "container": (2,), "walls": ("k", 2, 2),
    "t": (), "density": (), "mass_model": (), "thickness": (),
}
INTEGER_KEYS = ("cluster_shape", "cluster_start", "cluster_end", "element_cluster")

# Material used by in.packing.lammps when the run has no config.resolved.yaml:
# the paper's glass (Y, e) with a typical glass Poisson ratio and friction.
PLACEHOLDER_MATERIAL = {"young": 6.5e10, "poisson": 0.25, "restitution": 0.2,
                        "friction": 0.5, "gravity": 9.81}

LAMMPS_VERSION = "29 Sep 2021 - Update 2"
TYPE_SINGLE, TYPE_RIGID = 1, 2            # LAMMPS atom types (see _lammps_data)


class ExportError(WorkbenchError, ValueError):
    """Bad export input: unknown format, or a missing, unreadable or malformed run file.

    A WorkbenchError, so the CLI prints its one-line message and exits 2 without a traceback.
    """


# --------------------------------------------------------------------------- loading

def load_final(path: str | Path) -> dict:
    """Read and check a run's ``final.npz``.

    Returns a dict with every key of :data:`FINAL_LAYOUT`: NumPy arrays (SI units; the
    integer keys as int64) and, for the 0-d entries, Python scalars (``t``,
    ``density``, ``thickness`` as float, ``mass_model`` as str).  Raises
    :class:`ExportError` naming the file when it is missing or unreadable, lacks a
    key, or its arrays disagree in shape, shape codes, mass model or cluster ranges.
    """
    path = Path(path)
    raw = _read_npz(path)
    missing = [key for key in FINAL_LAYOUT if key not in raw]
    if missing:
        raise ExportError(f"{path}: missing arrays {', '.join(missing)}")
    _check_shapes(raw, path)
    final = {key: raw[key] for key in FINAL_LAYOUT}
    for key in INTEGER_KEYS:
        final[key] = final[key].astype(np.int64)
    for key in ("t", "density", "thickness"):
        final[key] = float(final[key])
    final["mass_model"] = str(final["mass_model"])
    _check_contents(final, path)
    return final


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of the .npz archive at ``path``; ExportError when it is missing or not one."""
    if not path.is_file():
        raise ExportError(f"{path}: no such file: export needs the run's final packing "
                          "(final.npz, written at the end of a run)")
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("a single array, not an .npz archive")
        with data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ExportError(f"{path}: cannot read the run's final packing "
                          f"(a NumPy .npz archive is required): {exc}") from None


def _check_shapes(raw: dict, path: Path) -> None:
    """Raise ExportError unless there is a grain and every array has its FINAL_LAYOUT shape
    and kind (integers for INTEGER_KEYS, a string for mass_model, numbers otherwise)."""
    sizes = {dim: np.shape(raw[key])[0] if np.ndim(raw[key]) else -1
             for dim, key in (("n", "cluster_position"), ("m", "element_position"),
                              ("k", "walls"))}
    if sizes["n"] < 1:
        raise ExportError(f"{path}: the packing holds no grains (cluster_position is empty)")
    for key, layout in FINAL_LAYOUT.items():
        expected = tuple(sizes.get(dim, dim) for dim in layout)
        if raw[key].shape != expected:
            raise ExportError(f"{path}: {key} has shape {raw[key].shape}, expected {expected}")
        kind = (np.integer if key in INTEGER_KEYS else np.str_ if key == "mass_model"
                else np.number)
        if not np.issubdtype(raw[key].dtype, kind):
            raise ExportError(f"{path}: {key} has dtype {raw[key].dtype}, expected "
                              f"{kind.__name__}")


def _check_contents(final: dict, path: Path) -> None:
    """Raise ExportError on unknown shape codes or mass model, or broken cluster ranges.

    Elements must be stored cluster by cluster: cluster c owns the half-open range
    [cluster_start[c], cluster_end[c]) and element_cluster names that cluster.
    """
    codes = set(np.unique(final["cluster_shape"]).tolist())
    if not codes <= set(range(len(SHAPE_NAMES))):
        raise ExportError(f"{path}: cluster_shape codes {sorted(codes)}: allowed are "
                          f"0 ({SHAPE_NAMES[0]}) and 1 ({SHAPE_NAMES[1]})")
    if final["mass_model"] not in MASS_MODELS:
        raise ExportError(f"{path}: mass_model = {final['mass_model']!r}: allowed are "
                          f"{', '.join(MASS_MODELS)}")
    start, end = final["cluster_start"], final["cluster_end"]
    counts = end - start
    owners = np.repeat(np.arange(start.size), np.maximum(counts, 0))
    contiguous = start[0] == 0 and np.all(start[1:] == end[:-1])
    if (np.any(counts < 1) or not contiguous
            or not np.array_equal(owners, final["element_cluster"])):
        raise ExportError(f"{path}: cluster_start/cluster_end/element_cluster disagree: "
                          "each cluster must own a non-empty, contiguous element range")


# --------------------------------------------------------------------------- entry point

def export_run(run_dir: str | Path, fmt: str, out_dir: str | Path | None = None) -> list[Path]:
    """Export the packing in ``run_dir/final.npz`` as ``fmt`` (one of :data:`FORMATS`).

    Files go to ``out_dir`` (default ``run_dir/export/fmt``), created if needed, each
    written atomically.  Returns the written paths.  Raises :class:`ExportError` for an
    unknown format or a missing/unreadable/malformed ``final.npz`` (and, for
    ``lammps``, a malformed ``config.resolved.yaml``).  ``lammps-deck`` reads only
    ``run_dir/config.resolved.yaml`` (and ``summary.json`` if present): it rebuilds the
    bed's initial state and writes the whole protocol (:func:`_deck_files`).
    """
    run_dir = Path(run_dir)
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}: allowed are {', '.join(FORMATS)}")
    out = Path(out_dir) if out_dir is not None else run_dir / "export" / fmt
    if fmt == DECK_FORMAT:     # the protocol from the initial bed: config.resolved.yaml only
        return [write_text(out / name, text) for name, text in _deck_files(run_dir)]
    final = load_final(run_dir / "final.npz")
    return [write_text(out / name, text) for name, text in EXPORTERS[fmt](final, run_dir)]


# --------------------------------------------------------------------------- formatting

def _num(value) -> str:
    """Shortest decimal text that reads back as exactly the same float64."""
    return repr(float(value))


def _cells(column: np.ndarray) -> list[str]:
    """Text cells of one column: integers as integers, floats by :func:`_num`, else str."""
    column = np.asarray(column)
    if np.issubdtype(column.dtype, np.integer):
        return [str(int(v)) for v in column]
    if np.issubdtype(column.dtype, np.floating):
        return [_num(v) for v in column]
    return [str(v) for v in column]


def _lines(columns: Iterable[np.ndarray], sep: str = " ") -> str:
    """Equal-length columns as text, one row per line, cells joined by ``sep``."""
    return "".join(sep.join(row) + "\n" for row in zip(*(_cells(c) for c in columns)))


# --------------------------------------------------------------------------- CSV

CLUSTER_COLUMNS = ("id", "shape", "x", "y", "angle", "vx", "vy", "omega", "mass",
                   "inertia", "a", "b", "area")
ELEMENT_COLUMNS = ("id", "cluster", "x", "y", "radius", "coat", "offset_x", "offset_y")


def _csv_files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """``clusters.csv`` (SI; shape by name) and ``elements.csv`` (id = element index)."""
    n, m = final["cluster_mass"].size, final["element_radius"].size
    clusters = _lines([
        np.arange(n), np.array(SHAPE_NAMES)[final["cluster_shape"]],
        *final["cluster_position"].T, final["cluster_angle"], *final["cluster_velocity"].T,
        final["cluster_omega"], final["cluster_mass"], final["cluster_inertia"],
        *final["cluster_semi_axes"].T, final["cluster_area"]], sep=",")
    elements = _lines([
        np.arange(m), final["element_cluster"], *final["element_position"].T,
        final["element_radius"], final["element_coat"], *final["element_offset"].T], sep=",")
    return [("clusters.csv", ",".join(CLUSTER_COLUMNS) + "\n" + clusters),
            ("elements.csv", ",".join(ELEMENT_COLUMNS) + "\n" + elements)]


# --------------------------------------------------------------------------- VTK

def _vtk_array(name: str, values: np.ndarray) -> str:
    """One ascii ``<DataArray>``; a 2-D ``values`` gives one component per column."""
    values = np.asarray(values)
    kind = "Int64" if np.issubdtype(values.dtype, np.integer) else "Float64"
    ncomp = 1 if values.ndim == 1 else values.shape[1]
    return (f'        <DataArray type="{kind}" Name="{name}" NumberOfComponents="{ncomp}" '
            f'format="ascii">\n          {" ".join(_cells(values.ravel()))}\n'
            '        </DataArray>\n')


def _xyz(xy: np.ndarray) -> np.ndarray:
    """(k, 2) in-plane vectors as (k, 3) with z = 0."""
    return np.column_stack([xy, np.zeros(len(xy))])


def _vtp(points: np.ndarray, cell_kind: str, cell_size: int, t: float,
         point_data: dict[str, np.ndarray]) -> str:
    """A VTK XML PolyData document (file format version 0.1, ascii).

    ``points`` are (k, 2) positions in m, placed at z = 0; each run of ``cell_size``
    consecutive points forms one cell of ``cell_kind`` ("Verts" or "Lines").  The first
    point array is marked as the active scalars, a 3-component "velocity" as the active
    vectors.  The simulated time ``t`` (s) is the ``TIME`` field ParaView reads.
    """
    k = len(points)
    ncells = k // cell_size
    piece = {"NumberOfPoints": k, "NumberOfVerts": 0, "NumberOfLines": 0,
             "NumberOfStrips": 0, "NumberOfPolys": 0, f"NumberOf{cell_kind}": ncells}
    active = {"Scalars": next(iter(point_data))}
    if "velocity" in point_data:
        active["Vectors"] = "velocity"
    cells = (_vtk_array("connectivity", np.arange(k))
             + _vtk_array("offsets", cell_size * np.arange(1, ncells + 1)))
    return ('<?xml version="1.0"?>\n'
            '<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">\n'
            '  <PolyData>\n'
            '    <FieldData>\n'
            '      <DataArray type="Float64" Name="TIME" NumberOfTuples="1" '
            f'format="ascii">{_num(t)}</DataArray>\n'
            '    </FieldData>\n'
            f'    <Piece {_xml_attributes(piece)}>\n'
            f'      <PointData {_xml_attributes(active)}>\n'
            + "".join(_vtk_array(name, v) for name, v in point_data.items())
            + '      </PointData>\n'
            '      <Points>\n' + _vtk_array("Points", _xyz(points)) + '      </Points>\n'
            f'      <{cell_kind}>\n' + cells + f'      </{cell_kind}>\n'
            '    </Piece>\n'
            '  </PolyData>\n'
            '</VTKFile>\n')


def _xml_attributes(attributes: dict) -> str:
    """``key="value"`` pairs for an XML start tag (values free of markup characters)."""
    return " ".join(f'{key}="{value}"' for key, value in attributes.items())


def _vtk_files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """``packing.vtp`` (element centres), ``clusters.vtp`` (mass centres), ``walls.vtp``.

    Element arrays: radius (real, m), coat (m), cluster_id, velocity (m/s, 3 comps).
    Cluster arrays: angle (rad), velocity (m/s, 3 comps), omega (rad/s), mass (kg),
    inertia (kg m^2), area (m^2), semi_axes (m, [a, b]), shape (0 disk, 1 ellipse).
    """
    t = final["t"]
    elements = _vtp(final["element_position"], "Verts", 1, t, {
        "radius": final["element_radius"], "coat": final["element_coat"],
        "cluster_id": final["element_cluster"], "velocity": _xyz(final["element_velocity"])})
    clusters = _vtp(final["cluster_position"], "Verts", 1, t, {
        "angle": final["cluster_angle"], "velocity": _xyz(final["cluster_velocity"]),
        "omega": final["cluster_omega"], "mass": final["cluster_mass"],
        "inertia": final["cluster_inertia"], "area": final["cluster_area"],
        "semi_axes": final["cluster_semi_axes"], "shape": final["cluster_shape"]})
    walls = _vtp(final["walls"].reshape(-1, 2), "Lines", 2, t, {
        "wall_id": np.repeat(np.arange(len(final["walls"])), 2)})
    return [("packing.vtp", elements), ("clusters.vtp", clusters), ("walls.vtp", walls)]


# --------------------------------------------------------------------------- LAMMPS

@dataclass(frozen=True)
class LammpsMaterial:
    """Contact and load parameters written into in.packing.lammps."""
    young: float                  # Young's modulus Y, Pa
    poisson: float                # Poisson ratio nu, 1
    restitution: float            # coefficient of restitution e asked for, 1
    friction: float               # Coulomb friction coefficient mu, 1
    gravity: tuple[float, float]  # (gx, gy), m/s^2
    source: str                   # where the values came from, for the script's header


def _lammps_material(run_dir: Path) -> LammpsMaterial:
    """Material and gravity from ``run_dir/config.resolved.yaml``, else placeholders.

    Reads ``material.young``, ``material.poisson``, ``material.restitution``,
    ``material.friction`` and ``gravity`` (a downward magnitude, or [gx, gy]).  Raises
    ExportError naming the file and dotted key when one is missing or not a number.
    """
    path = run_dir / "config.resolved.yaml"
    if not path.is_file():
        p = PLACEHOLDER_MATERIAL
        return LammpsMaterial(p["young"], p["poisson"], p["restitution"], p["friction"],
                              (0.0, -p["gravity"]), "placeholders (no config.resolved.yaml "
                              "in the run): edit them")
    try:
        config = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as exc:
        raise ExportError(f"{path}: cannot read the resolved configuration: {exc}") from None
    material = config.get("material") if isinstance(config, dict) else None
    values = [_config_number(path, f"material.{key}",
                             material.get(key) if isinstance(material, dict) else None)
              for key in ("young", "poisson", "restitution", "friction")]
    gravity = config.get("gravity") if isinstance(config, dict) else None
    if isinstance(gravity, (list, tuple)) and len(gravity) == 2:
        g = tuple(_config_number(path, f"gravity[{i}]", v) for i, v in enumerate(gravity))
    else:
        g = (0.0, -_config_number(path, "gravity", gravity))
    return LammpsMaterial(*values, g, f"{path.name} of the run")


def _config_number(path: Path, key: str, value) -> float:
    """``value`` as a float; ExportError naming ``path`` and ``key`` when it is not a number."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ExportError(f"{path}: {key} = {value!r}: must be a number")
    return float(value)


def _rigid_mask(final: dict) -> np.ndarray:
    """(n,) True for grains of more than one element: LAMMPS holds those by fix rigid/small.

    LAMMPS 29 Sep 2021 refuses single-particle rigid bodies ("One or more rigid bodies
    are a single particle"), so one-element grains are integrated as free spheres.
    """
    return (final["cluster_end"] - final["cluster_start"]) > 1


def _atom_density(final: dict) -> np.ndarray:
    """(m,) the density column of packing.data, kg/m^3.

    LAMMPS read_data (atom_style sphere) sets mass = density * 4/3 pi r^3 also when
    ``dimension 2`` (checked in LAMMPS 29 Sep 2021 and its current source), so each
    grain's elements get the density that makes their masses sum to the grain's mass:
    density = m_grain / sum(4/3 pi r_i^3).  A disk's atom thus has its grain's mass
    under either mass model.
    """
    volume = 4.0 / 3.0 * math.pi * final["element_radius"] ** 3
    grain_volume = np.bincount(final["element_cluster"], weights=volume,
                               minlength=final["cluster_mass"].size)
    return (final["cluster_mass"] / grain_volume)[final["element_cluster"]]


def _lammps_box(final: dict) -> np.ndarray:
    """(3, 2) box bounds [[xlo, xhi], [ylo, yhi], [zlo, zhi]], m.

    The container [0, width] x [0, height] and every element, widened by the largest
    element radius r_max so that nothing sits on the edge; z spans [-r_max, r_max]
    (a 2-D LAMMPS box must be periodic in z and contain z = 0).
    """
    pos, r = final["element_position"], final["element_radius"]
    margin = float(r.max())
    lo = np.minimum(0.0, (pos - r[:, None]).min(axis=0)) - margin
    hi = np.maximum(final["container"], (pos + r[:, None]).max(axis=0)) + margin
    return np.array([[lo[0], hi[0]], [lo[1], hi[1]], [-margin, margin]])


def _lammps_data_header(final: dict, run_dir: Path) -> str:
    """The title line and the comment block of packing.data: how to read it, what it holds."""
    m, n = final["element_radius"].size, final["cluster_mass"].size
    coat = float(final["element_coat"].max())
    return (
        f"LAMMPS data file: packing of {run_dir.name}, t = {_num(final['t'])} s, "
        f"{n} grains, {m} elements (packing workbench)\n"
        "# SI units, 2-D (dimension 2, every z = 0).  Read it as in.packing.lammps does:\n"
        "#   atom_style sphere / atom_modify map array / fix mol all property/atom mol ghost yes\n"
        "#   read_data packing.data fix mol NULL Molecules\n"
        "# One atom per element; diameter = 2 x the element's real radius"
        + (f" (imaginary coats, up to {_num(coat)} m, left out)" if coat > 0 else "") + ".\n"
        f"# Type {TYPE_SINGLE}: one-element grains (disks), free spheres.\n"
        f"# Type {TYPE_RIGID}: elements of multi-element grains (ellipses), one rigid body per "
        "molecule (packing.rigid).\n"
        "# Molecule ID = grain index + 1, unique per grain, disks included.\n"
        "# Density column: LAMMPS read_data sets mass = density * 4/3 pi r^3 even in 2-D, so "
        "it is\n"
        "#   m_grain / sum(4/3 pi r_i^3) over the grain's elements, not the material density "
        f"({_num(final['density'])} kg/m^3):\n"
        "#   a disk atom has its grain's mass and a grain's elements sum to its mass "
        f"(mass model {final['mass_model']!r}).\n"
        "# Velocities: each element's velocity; angular velocity (0, 0, omega of its grain).\n")


def _lammps_data(final: dict, run_dir: Path) -> str:
    """packing.data: one atom per element, atom_style sphere plus a Molecules section."""
    m = final["element_radius"].size
    owner = final["element_cluster"]
    types = np.where(_rigid_mask(final)[owner], TYPE_RIGID, TYPE_SINGLE)
    ids, zeros = np.arange(1, m + 1), np.zeros(m)
    return (_lammps_data_header(final, run_dir)
            + f"\n{m} atoms\n2 atom types\n\n"
            + "".join(f"{_num(lo)} {_num(hi)} {axis}lo {axis}hi\n"
                      for (lo, hi), axis in zip(_lammps_box(final), "xyz"))
            + "\nAtoms # sphere\n\n"
            + _lines([ids, types, 2.0 * final["element_radius"], _atom_density(final),
                      *final["element_position"].T, zeros])
            + "\nVelocities\n\n"
            + _lines([ids, *final["element_velocity"].T, zeros, zeros, zeros,
                      final["cluster_omega"][owner]])
            + "\nMolecules\n\n"
            + _lines([ids, owner + 1]))


def _planar_inertia(final: dict, rigid: np.ndarray) -> np.ndarray:
    """(r, 4) inertia tensor parts [ixx, iyy, izz, ixy] of the rigid grains, kg m^2.

    izz is the grain's own moment of inertia.  Only izz enters a 2-D run; the in-plane
    moments split it as a planar ellipse does (perpendicular-axis theorem, I about the
    major axis : I about the minor axis = b^2 : a^2), major axis along the grain's
    angle, so z stays the largest principal axis and the body axes follow the grain.
    ixy is the tensor component (-sum m x y), as LAMMPS expects.
    """
    izz = final["cluster_inertia"][rigid]
    a, b = final["cluster_semi_axes"][rigid].T
    i_major, i_minor = izz * b**2 / (a**2 + b**2), izz * a**2 / (a**2 + b**2)
    c, s = np.cos(final["cluster_angle"][rigid]), np.sin(final["cluster_angle"][rigid])
    ixx = i_major * c**2 + i_minor * s**2
    iyy = i_major * s**2 + i_minor * c**2
    ixy = (i_major - i_minor) * s * c
    return np.column_stack([ixx, iyy, izz, ixy])


def _lammps_rigid(final: dict, run_dir: Path) -> str:
    """packing.rigid: the ``infile`` of fix rigid/small for every multi-element grain.

    The elements of a grain overlap, so the mass and inertia LAMMPS would sum from them
    are wrong; this file gives the grain's own (from final.npz): mass, mass centre,
    inertia, centre velocity and angular momentum L_z = I omega.
    """
    rigid = _rigid_mask(final)
    ids = np.flatnonzero(rigid) + 1
    count = ids.size
    zeros = np.zeros(count)
    izz = final["cluster_inertia"][rigid]
    ixx, iyy, _, ixy = _planar_inertia(final, rigid).T
    return (f"# fix rigid/small infile for the packing of {run_dir.name}: {count} rigid grains.\n"
            "# ID = molecule ID.  Columns: ID masstotal xcm ycm zcm ixx iyy izz ixy ixz iyz "
            "vxcm vycm vzcm lx ly lz ixcm iycm izcm\n"
            "# izz is the grain's moment of inertia; ixx, iyy, ixy split it as a planar "
            "ellipse does and do not enter 2-D runs.\n"
            f"{count}\n"
            + _lines([ids, final["cluster_mass"][rigid], *final["cluster_position"][rigid].T,
                      zeros, ixx, iyy, izz, ixy, zeros, zeros,
                      *final["cluster_velocity"][rigid].T, zeros, zeros, zeros,
                      izz * final["cluster_omega"][rigid],
                      np.zeros(count, np.int64), np.zeros(count, np.int64),
                      np.zeros(count, np.int64)]))


def _box_sides(final: dict) -> tuple[np.ndarray, dict[str, bool]]:
    """Which wall segments lie on a side of the open-top box, and which sides have one.

    Returns a (k,) mask of segments on the lines x = 0 ("left"), x = width ("right") or
    y = 0 ("floor"), and for each of those sides whether some segment lies on it.
    """
    walls = final["walls"]
    width = final["container"][0]
    tol = 1e-12 * float(np.max(final["container"]))
    on = {"left": np.all(np.abs(walls[:, :, 0]) <= tol, axis=1),
          "right": np.all(np.abs(walls[:, :, 0] - width) <= tol, axis=1),
          "floor": np.all(np.abs(walls[:, :, 1]) <= tol, axis=1)}
    return on["left"] | on["right"] | on["floor"], {side: bool(np.any(m)) for side, m in on.items()}


CONTACT_LAW = "tangential mindlin NULL 1.0 ${mu} damping tsuji"


def _lammps_settings(final: dict, run_dir: Path, mat: LammpsMaterial) -> str:
    """The script's header and its variables: material, time step, step count."""
    return (
        f"# LAMMPS input: run on the packing of {run_dir.name} (t = {_num(final['t'])} s), "
        "exported by the packing workbench.\n"
        f"# Checked with LAMMPS {LAMMPS_VERSION}:  lmp -in in.packing.lammps [-var nsteps N]\n"
        f"# Material: {mat.source}.\n\n"
        f"variable E       equal {_num(mat.young)}   # Young's modulus, Pa\n"
        f"variable nu      equal {_num(mat.poisson)}   # Poisson ratio\n"
        f"variable e       equal {_num(mat.restitution)}   # restitution given to damping tsuji; "
        "LAMMPS 29 Sep 2021 realises more\n"
        "#   (measured head-on: 0.2 gives 0.343, 0.0704 gives 0.200): calibrate for your version\n"
        f"variable mu      equal {_num(mat.friction)}   # Coulomb friction coefficient\n"
        "variable E_wall  equal ${E}/(1+${nu})   # fix wall/gran takes E/(2(1-nu)) where pairs "
        "take E/(2(1-nu^2))\n"
        f"variable rho     equal {_num(final['density'])}   # material density, kg/m^3 "
        "(for the time step)\n"
        f"variable rmin    equal {_num(final['element_radius'].min())}   # smallest element "
        "radius, m\n"
        "variable G       equal ${E}/(2*(1+${nu}))\n"
        "variable dt      equal 0.2*PI*${rmin}*sqrt(${rho}/${G})/(0.1631*${nu}+0.8766)"
        "   # 0.2 x Rayleigh time, s\n"
        "variable nsteps  index 1000\n")


def _lammps_system() -> str:
    """Reading packing.data: 2-D, SI, spheres with molecule IDs, open top."""
    return ("units           si\n"
            "dimension       2\n"
            "atom_style      sphere\n"
            "atom_modify     map array       # fix rigid/small needs an atom map\n"
            "boundary        f fm p          # open top: the upper y bound follows the grains\n"
            "comm_modify     vel yes\n"
            "fix             mol all property/atom mol ghost yes\n"
            "read_data       packing.data fix mol NULL Molecules\n")


def _lammps_contacts(final: dict) -> str:
    """Hertz/Mindlin/Tsuji between grains and with the run's walls on the box sides.

    Walls on x = 0, x = width and y = 0 become fix wall/gran planes (they share the
    grains' material); any other segment (hopper, slope) is only noted.
    """
    wall = f"wall/gran granular hertz/material ${{E_wall}} ${{e}} ${{nu}} {CONTACT_LAW}"
    on_box, sides = _box_sides(final)
    text = ("pair_style      granular\n"
            f"pair_coeff      * * hertz/material ${{E}} ${{e}} ${{nu}} {CONTACT_LAW}\n"
            "neigh_modify    exclude molecule/intra all   # elements of one grain never interact\n"
            "neighbor        ${rmin} bin\n")
    if sides["left"] or sides["right"]:
        lo = "0" if sides["left"] else "NULL"
        hi = _num(final["container"][0]) if sides["right"] else "NULL"
        text += f"fix             side_walls all {wall} xplane {lo} {hi}\n"
    if sides["floor"]:
        text += f"fix             floor all {wall} yplane 0 NULL\n"
    extra = int(np.count_nonzero(~on_box))
    if extra:
        text += (f"# {extra} wall segments of the run off the box sides are not represented.\n")
    return text


def _lammps_motion(final: dict, mat: LammpsMaterial) -> str:
    """Gravity, and the integrators: free spheres for disks, rigid bodies for ellipses.

    A disk's inertia follows the run's mass model: 2/5 m r^2 (``spheres``, fix
    nve/sphere) or m r^2 / 2 (``lamina``, fix nve/sphere disc).  Rigid grains take
    gravity through fix rigid/small's ``gravity`` keyword, which applies each body's
    weight at its mass centre whatever its elements' masses.
    """
    rigid = _rigid_mask(final)
    g = math.hypot(*mat.gravity)
    lamina = final["mass_model"] == "lamina"
    text = (f"group           single type {TYPE_SINGLE}\n"
            f"group           rigid type {TYPE_RIGID}\n")
    if g > 0:
        text += (f"fix             weight single gravity {_num(g)} vector "
                 f"{_num(mat.gravity[0])} {_num(mat.gravity[1])} 0\n")
    if np.any(~rigid):
        text += ("fix             move_single single "
                 + ("nve/sphere disc   # disk inertia m r^2/2 (lamina)\n" if lamina
                    else "nve/sphere   # disk inertia 2/5 m r^2 (spheres)\n")
                 + "compute         ke_single single ke\n"
                 "compute         erot_single single erotate/sphere\n")
    if np.any(rigid):
        text += ("# Ellipses: exact mass and inertia from packing.rigid.  LAMMPS 29 Sep 2021 "
                 "leaves gravity out of\n# a body's first half-step (its velocity lags g dt/2).\n"
                 "fix             move_rigid rigid rigid/small molecule infile packing.rigid"
                 + (" gravity weight\n" if g > 0 else "\n")
                 + "compute         ke_rigid all ke/rigid move_rigid\n"
                 "compute         erot_rigid all erotate/rigid move_rigid\n")
    return text


def _lammps_run(final: dict) -> str:
    """Plane constraint, time step, energies on the thermo line (J), and the run."""
    rigid = _rigid_mask(final)
    energies = ((" c_ke_single c_erot_single" if np.any(~rigid) else "")
                + (" c_ke_rigid c_erot_rigid" if np.any(rigid) else ""))
    return ("fix             plane all enforce2d\n"
            "timestep        ${dt}\n"
            f"thermo_style    custom step time atoms{energies}\n"
            "thermo          100\n"
            "run             ${nsteps}\n")


def _lammps_input(final: dict, run_dir: Path) -> str:
    """in.packing.lammps: reads the packing and runs it on (``-var nsteps N``, default 1000)."""
    mat = _lammps_material(run_dir)
    return "\n".join([_lammps_settings(final, run_dir, mat), _lammps_system(),
                      _lammps_contacts(final), _lammps_motion(final, mat), _lammps_run(final)])


def _lammps_files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """packing.data, packing.rigid (only when some grain has several elements), the input."""
    files = [("packing.data", _lammps_data(final, run_dir))]
    if np.any(_rigid_mask(final)):
        files.append(("packing.rigid", _lammps_rigid(final, run_dir)))
    files.append(("in.packing.lammps", _lammps_input(final, run_dir)))
    return files


EXPORTERS: dict[str, Callable[[dict, Path], list[tuple[str, str]]]] = {
    "lammps": _lammps_files, "vtk": _vtk_files, "csv": _csv_files}
