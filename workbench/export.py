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

import dataclasses
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import yaml

from workbench import physics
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


def _atoms_sections(state: dict) -> str:
    """Counts, box, Atoms (sphere: diameter = 2 x real radius, grain-mass density) and Velocities."""
    m = state["element_radius"].size
    owner = state["element_cluster"]
    types = np.where(_rigid_mask(state)[owner], TYPE_RIGID, TYPE_SINGLE)
    ids, zeros = np.arange(1, m + 1), np.zeros(m)
    return (f"\n{m} atoms\n2 atom types\n\n"
            + "".join(f"{_num(lo)} {_num(hi)} {axis}lo {axis}hi\n"
                      for (lo, hi), axis in zip(_lammps_box(state), "xyz"))
            + "\nAtoms # sphere\n\n"
            + _lines([ids, types, 2.0 * state["element_radius"], _atom_density(state),
                      *state["element_position"].T, zeros])
            + "\nVelocities\n\n"
            + _lines([ids, *state["element_velocity"].T, zeros, zeros, zeros,
                      state["cluster_omega"][owner]]))


def _lammps_data(final: dict, run_dir: Path) -> str:
    """packing.data: one atom per element, atom_style sphere plus a Molecules section."""
    ids = np.arange(1, final["element_radius"].size + 1)
    return (_lammps_data_header(final, run_dir) + _atoms_sections(final)
            + "\nMolecules\n\n" + _lines([ids, final["element_cluster"] + 1]))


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


# --------------------------------------------------------------------------- LAMMPS deck
#
# The run's protocol, not its end state: the bed the run started from (rebuilt from
# config.resolved.yaml exactly as workbench.run.Run builds it) and every stage of the
# protocol as LAMMPS commands.  Facts about LAMMPS 29 Sep 2021 (Debian's lmp) relied on
# here, each checked with that binary:
#  - pair granular `damping tsuji` does not take the restitution e: it takes a number c
#    and uses alpha = P(c) (Tsuji's polynomial, TSUJI_POLYNOMIAL) in
#    F_d = -alpha sqrt(m* k_n) v_n with k_n = 4/3 Y* sqrt(R* delta).  The workbench's
#    tsuji law (exact COR e, unclipped) is alpha = sqrt(5) |beta(e)|, so the deck passes
#    c = P^-1(sqrt(5) |beta(e)|): e = 0.2 gives c = 0.0704 (c = 0.2 would realise 0.343),
#    e = 0.02 gives c = -0.0867 (P is monotone on [-1, 1] and LAMMPS accepts c < 0; no
#    c >= 0 reaches a COR below 0.114).  Head-on disks realise 0.2000 and 0.0200.
#  - fix wall/gran applies that polynomial in its init(), i.e. again at EVERY `run`: a
#    wall fix that lives through two runs realises e = 0.51 on the second when asked
#    0.2.  The deck therefore re-creates the wall fixes before every run (their contact
#    history restarts then; pair contacts keep theirs).
#  - fix wall/gran hertz/material takes E/(2(1-nu)) as Y*, pairs take E/(2(1-nu^2)): the
#    wall gets E_wall = 2 (1-nu) Y*_wall (like materials: E/(1+nu)).  Its Mindlin `NULL`
#    stiffness is not 8 G* (a compliance, 4(2-nu)(1+nu)/E, is used), so every Mindlin
#    stiffness is given explicitly: k_t = 8 G* a.
#  - changing diameters during a run needs `atom_style sphere 1`; `fix adapt N atom
#    diameter v_s scale yes mass no reset yes` scales every diameter by v_s from the
#    value the atom had when the fix was defined, keeps each mass, and restores the
#    original diameters at the end of the run.
#  - read_data takes one `fix` section here: molecule ID and grain area share one
#    fix property/atom (mol d_parea) and one "Properties" section.

DECK_FORMAT = "lammps-deck"
DECK_INPUT, DECK_DATA, DECK_RIGID = "in.deck.lammps", "deck.data", "deck.rigid"
TSUJI_POLYNOMIAL = (1.2728, -4.2783, 11.087, -22.348, 27.467, -18.022, 4.8218)


def tsuji_polynomial(c: float) -> float:
    """LAMMPS's damping prefactor alpha for a `damping tsuji` coefficient c (pair granular)."""
    return sum(k * c**i for i, k in enumerate(TSUJI_POLYNOMIAL))


def lammps_tsuji_coefficient(alpha: float) -> float:
    """The c in [-1, 1] with tsuji_polynomial(c) = alpha (bisection; P falls monotonically).

    alpha <= P(1) (about 3e-4: no damping) gives 1.  Raises ExportError above P(-1).
    """
    lo, hi = -1.0, 1.0
    if alpha <= tsuji_polynomial(hi):
        return hi
    if alpha > tsuji_polynomial(lo):
        raise ExportError(f"damping prefactor {alpha:.4g} is beyond LAMMPS's tsuji "
                          f"polynomial on [-1, 1] (at most {tsuji_polynomial(lo):.4g})")
    return physics.solve_monotone(tsuji_polynomial, alpha, lo, hi, 100)


def lammps_damping_coefficient(restitution: float, clip_tensile: bool = False) -> float:
    """The `damping tsuji` coefficient that makes LAMMPS 29 Sep 2021 realise ``restitution``.

    The workbench's damping is alpha = sqrt(5) |beta| with beta = contact_beta(e, clip)
    (clip: calibrated for a force clipped at 0, LAMMPS's `limit_damping`).
    """
    return lammps_tsuji_coefficient(math.sqrt(5.0) * abs(physics.contact_beta(restitution,
                                                                              clip_tensile)))


@dataclass(frozen=True)
class _DeckContact:
    """One Hertz-Mindlin-Tsuji law in LAMMPS's terms (a pair_coeff or a fix wall/gran)."""
    modulus: float        # E given to hertz/material, Pa (a wall: 2 (1-nu) Y*)
    poisson: float        # nu given to hertz/material
    restitution: float    # the COR asked for (realised), 1
    damping: float        # the `damping tsuji` coefficient that realises it
    kt: float             # Mindlin 8 G*, Pa (k_t = kt a)
    xt: float             # tangential damping / normal damping prefactor
    mu: float             # friction coefficient

    def args(self, tangential: str, clip: bool) -> str:
        law = (f"tangential mindlin {_num(self.kt)} {_num(self.xt)} {_num(self.mu)}"
               if tangential == "mindlin" else
               f"tangential linear_nohistory {_num(self.xt)} {_num(self.mu)}")
        return (f"hertz/material {_num(self.modulus)} {_num(self.damping)} {_num(self.poisson)} "
                f"{law} damping tsuji" + (" limit_damping" if clip else ""))


@dataclass(frozen=True)
class _DeckStage:
    """One stage of the protocol: its contact parameters, time step and end."""
    name: str             # pour, saa, coated, shrinking, released
    young: float          # grains' Young's modulus, Pa
    restitution: float    # grain-grain COR, 1
    dt: float             # s
    end: str              # LAMMPS expression of the stage's end time, s
    note: str             # one comment line


def _deck_preset(run_dir: Path):
    """The run's resolved preset; ExportError when it is missing or invalid."""
    from workbench import preset as presets
    from workbench.errors import PresetError
    path = run_dir / "config.resolved.yaml"
    if not path.is_file():
        raise ExportError(f"{path}: no such file: the lammps-deck export needs the run's "
                          "resolved preset (config.resolved.yaml, written when a run starts)")
    try:
        return presets.load(path)
    except PresetError as exc:
        raise ExportError(f"{path}: not a valid resolved preset: {exc}") from None


def _deck_unsupported(p, path: Path) -> None:
    """ExportError for what the deck cannot run as the workbench does."""
    if p.contact.damping != "tsuji":
        raise ExportError(
            f"{path}: contact.damping = {p.contact.damping!r}: the lammps-deck export needs "
            "tsuji (LAMMPS's delta^1/2 `viscoelastic` damping takes one coefficient per "
            "type pair, the workbench's depends on every contact's R* and m*)")
    if p.protocol.kind in ("saa", "ica+saa") and p.protocol.saa.variant != "gravity":
        raise ExportError(
            f"{path}: protocol.saa.variant = {p.protocol.saa.variant!r}: the lammps-deck "
            "export runs the gravity variant only (a stiffness ramp would need the pair "
            "coefficients redefined in steps)")
    if p.container.segments:
        raise ExportError(
            f"{path}: container.segments: the lammps-deck export represents the box walls "
            "(left, right, floor, top) only, as fix wall/gran planes")


def _deck_bed(p):
    """The run's initial bed, protocol, bed depth D (m), coat ratio d_c/r and window.

    Exactly as workbench.run.Run builds them (same coat-aware placement clearance).
    """
    from workbench.bed import auto_window, build_bed
    from workbench.protocols import make_protocol
    protocol = make_protocol(p)
    g = float(np.hypot(*p.gravity))
    ica = p.protocol.ica

    def depth_of(area: float) -> float:
        return ica.bed_depth if ica.bed_depth is not None else area / (p.container.width
                                                                       * ica.expected_packing)

    bed = build_bed(p, lambda area: protocol.coat_ratio(g, depth_of(area)))
    depth = depth_of(float(np.sum(bed.cluster_area)))
    ratio = protocol.coat_ratio(g, depth)
    window = tuple(p.measure.window or auto_window(bed, depth))
    return bed, protocol, depth, ratio, window


def _deck_state(bed, p) -> dict:
    """The bed at t = 0 in the layout of final.npz (FINAL_LAYOUT), for the data writers."""
    topo = bed.topology
    owner = topo.element_cluster
    ang = bed.angle[owner]
    off = topo.element_offset
    d = np.column_stack([np.cos(ang) * off[:, 0] - np.sin(ang) * off[:, 1],
                         np.sin(ang) * off[:, 0] + np.cos(ang) * off[:, 1]])
    w = bed.omega[owner]
    return {
        "cluster_position": bed.position, "cluster_angle": bed.angle,
        "cluster_velocity": bed.velocity, "cluster_omega": bed.omega,
        "cluster_mass": topo.cluster_mass, "cluster_inertia": topo.cluster_inertia,
        "cluster_shape": bed.cluster_shape, "cluster_semi_axes": bed.cluster_semi_axes,
        "cluster_area": bed.cluster_area, "cluster_start": topo.cluster_start,
        "cluster_end": topo.cluster_end,
        "element_position": bed.position[owner] + d, "element_radius": topo.element_radius,
        "element_cluster": owner, "element_offset": off,
        "element_coat": np.zeros(topo.n_elements),
        "element_velocity": bed.velocity[owner] + w[:, None] * np.column_stack([-d[:, 1], d[:, 0]]),
        "container": np.array(bed.container, float), "walls": bed.walls, "t": 0.0,
        "density": p.material.density, "mass_model": p.material.mass_model,
        "thickness": p.material.thickness,
    }


def _host_area(state: dict) -> np.ndarray:
    """(m,) each grain's area on its host element (the one at the mass centre), 0 elsewhere.

    The paper's packing fraction counts a grain's whole area when its centre lies in the
    window; the host element's position is that centre (disks: the only element).
    """
    out = np.zeros(state["element_radius"].size)
    dist = np.hypot(*state["element_offset"].T)
    for c, (a, b) in enumerate(zip(state["cluster_start"], state["cluster_end"])):
        out[a + int(np.argmin(dist[a:b]))] = state["cluster_area"][c]
    return out


def _deck_timestep(p, bed, young: float, gravity_factor: float = 1.0,
                   v_expected: float | None = None) -> float:
    """The rule's time step of workbench.run.Controls.retime for this Y and speed estimate, s."""
    ts, m, topo = p.timestep, p.material, bed.topology
    if ts.v_max is not None:
        v_max = ts.v_max
    elif v_expected is not None:
        v_max = v_expected
    else:
        top = float(np.max(bed.position[:, 1] + bed.cluster_semi_axes[:, 0]))
        v0 = float(np.max(np.hypot(bed.velocity[:, 0], bed.velocity[:, 1])))
        v_max = v0 + math.sqrt(2.0 * float(np.hypot(*p.gravity)) * gravity_factor * max(top, 0.0))
    m_point = float(np.min(physics.contact_point_mass(topo.cluster_mass, topo.cluster_inertia,
                                                      topo.element_offset, topo.element_cluster)))
    info = physics.stable_time_step(float(np.min(topo.element_radius)), m_point, m.density, young,
                                    m.poisson, v_max, ts.rayleigh_fraction, ts.steps_per_contact)
    # The engine also keeps dt within the dashpots' measured stability limit, which a
    # fixed-step LAMMPS deck cannot follow: the deck uses the rule's dt x timestep.factor.
    return ts.dt if ts.dt is not None else ts.factor * info["dt"]


def _coulomb_xt(p, radius: float, depth: float, y_eff: float, alpha: float, m_eff: float,
                r_eff: float, mu: float) -> float:
    """x_gamma,t of LAMMPS's `linear_nohistory` standing in for the workbench's `coulomb`.

    The workbench ramps |F_t| = mu F_n min(1, v_t / v_reg) (slope mu F_n / v_reg, resolved
    by its step); LAMMPS gives min(mu F_n, x_t eta_n v_t).  x_t is set so that both
    slopes agree at the bed's bottom contact (the column load of the ICA paper's Eq. (7)
    on an element of mean ``radius``; R*, m* of that contact): an approximation,
    the two regularisations of Coulomb's law differ.
    """
    if mu <= 0.0:
        return 0.0
    force = physics.column_force(radius, p.material.density, depth, float(np.hypot(*p.gravity)))
    delta = physics.hertz_static_overlap(force, r_eff, y_eff)
    eta_n = alpha * math.sqrt(m_eff * 4.0 / 3.0 * y_eff * math.sqrt(r_eff * delta))
    slope = mu * force / p.contact.slip_velocity
    return slope / eta_n if eta_n > 0 else 0.0


def _deck_contacts(p, bed, depth: float, young: float, restitution: float,
                   dt: float) -> tuple[_DeckContact, _DeckContact]:
    """(grain-grain, grain-wall) laws of one stage, as workbench.run.Controls.set_material."""
    m, w, clip = p.material, p.container.material, p.contact.clip_tensile
    topo = bed.topology
    mass, inertia = float(np.mean(topo.cluster_mass)), float(np.mean(topo.cluster_inertia))
    r = float(np.mean(topo.element_radius))
    laws = []
    for wall in (False, True):
        wy = (w.young if w.young is not None else young) if wall else young
        wn = (w.poisson if w.poisson is not None else m.poisson) if wall else m.poisson
        e = (w.restitution if w.restitution is not None else restitution) if wall else restitution
        mu = (w.friction if w.friction is not None else m.friction) if wall else m.friction
        y_eff = physics.effective_young(young, m.poisson, wy, wn)
        g_eff = physics.effective_shear(young, m.poisson, wy, wn)
        alpha = math.sqrt(5.0) * abs(physics.contact_beta(e, clip))
        m_eff, r_eff = (mass, r) if wall else (0.5 * mass, 0.5 * r)
        m_t = 1.0 / ((1 if wall else 2) * (1.0 / mass + r * r / inertia))
        # the engine's tangential dashpot is sqrt(k_t m_t) against the normal one's sqrt(S_n m_n)
        # (contact-point masses; a disk's m_n is its m*): LAMMPS scales its normal one by xt
        xt = (math.sqrt(4.0 * g_eff / y_eff * m_t / m_eff) if p.contact.tangential == "mindlin" else
              _coulomb_xt(p, r, depth, y_eff, alpha, m_eff, r_eff, mu))
        laws.append(_DeckContact(2.0 * (1.0 - m.poisson) * y_eff if wall else young, m.poisson,
                                 e, lammps_tsuji_coefficient(alpha), 8.0 * g_eff, xt, mu))
    return laws[0], laws[1]


def _lmp_min(a: str, b: str) -> str:
    """A LAMMPS formula for min(a, b) (the 2021 formulas have no min())."""
    return f"(({a})<({b}))*({a})+(({a})>=({b}))*({b})"


def _deck_release(p, run_dir: Path) -> tuple[float, str]:
    """When the deck releases the coats, s, and where that time comes from."""
    import json
    rel, kind = p.protocol.ica.release, p.protocol.kind
    summary = run_dir / "summary.json"
    ran = None
    if summary.is_file():
        try:
            ran = json.loads(summary.read_text(encoding="utf-8")).get("release_time_s")
        except (OSError, ValueError):
            ran = None
    if rel.time is not None:
        t, why = rel.time, "protocol.ica.release.time"
    elif isinstance(ran, (int, float)) and ran > 0:
        t, why = float(ran), ("the run's own release (summary.json release_time_s: its "
                              "settling criterion fired then; the deck does not evaluate it)")
    elif rel.max_time is not None:
        t, why = rel.max_time, ("protocol.ica.release.max_time (release.time unset; the "
                                "settling criterion is not evaluated by the deck)")
    else:
        t, why = 0.5 * p.stop.max_time, ("half of stop.max_time (release.time and "
                                         "release.max_time unset; the settling criterion "
                                         "is not evaluated by the deck)")
    if kind == "ica+saa" and t < p.protocol.saa.ramp_time:
        t, why = p.protocol.saa.ramp_time, why + "; ica+saa waits for the ramp's end"
    return t, why


def _run_time_steps(run_dir: Path) -> dict:
    """Smallest dt the run took in each of its stages (timeseries.csv), s; {} without one.

    The engine keeps dt within the measured stability limit of its dashpots, which a
    fixed-step deck cannot follow: the deck takes the smallest step the run needed.
    """
    import csv
    path = run_dir / "timeseries.csv"
    if not path.exists():
        return {}
    out: dict = {}
    with path.open(encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            try:
                dt = float(row["dt"])
            except (KeyError, ValueError):
                continue
            if math.isfinite(dt) and dt > 0:
                out[row["stage"]] = min(out.get(row["stage"], math.inf), dt)
    return out


RUN_STAGES = {"pour": ("pour",), "saa": ("ramp", "hold"), "coated": ("coated",),
              "shrinking": ("shrinking",), "released": ("released",)}   # deck stage -> run stages


def _deck_stages(p, bed, depth: float, ratio: float, release: float,
                 run_dt: dict | None = None) -> list[_DeckStage]:
    """The protocol's stages, in order, as the workbench's protocols drive its world.

    run_dt: the run's smallest dt per stage (`_run_time_steps`); each deck stage
    steps at the smaller of it and the rule's dt.
    """
    stages = _deck_stage_plan(p, bed, depth, ratio, release)
    run_dt = run_dt or {}
    return [dataclasses.replace(st, dt=min([st.dt, *(run_dt[k] for k in RUN_STAGES[st.name] if k in run_dt)]))
            for st in stages]


def _deck_stage_plan(p, bed, depth: float, ratio: float, release: float) -> list[_DeckStage]:
    from workbench.protocols import drop_speed
    m, kind, ica = p.material, p.protocol.kind, p.protocol.ica
    k0 = p.protocol.saa.gravity_factor if kind in ("saa", "ica+saa") else 1.0
    g = float(np.hypot(*p.gravity))
    if kind in ("pour", "saa"):
        dt = _deck_timestep(p, bed, m.young, gravity_factor=k0)
        note = ("real parameters throughout" if kind == "pour" else
                f"gravity {_num(k0)} g -> 1 g over {_num(p.protocol.saa.ramp_time)} s, then held")
        return [_DeckStage(kind, m.young, m.restitution, dt, "v_t_end", note)]
    y_stage = ica.young if ica.young is not None else m.young
    dt_coated = _deck_timestep(p, bed, y_stage, gravity_factor=k0)
    dt_real = _deck_timestep(p, bed, m.young,
                             v_expected=max(drop_speed(depth, ratio, g), 0.01))
    stages = [_DeckStage("coated", y_stage, ica.restitution, dt_coated,
                         _lmp_min("v_t_release", "v_t_end"),
                         f"coats d_c = {_num(ratio)} r, e = {_num(ica.restitution)}, "
                         f"Y = {_num(y_stage)} Pa")]
    if ica.removal == "shrink":
        stages.append(_DeckStage("shrinking", m.young, m.restitution, dt_real,
                                 _lmp_min(f"v_t_released+{_num(ica.shrink_time)}", "v_t_end"),
                                 f"coats shrink linearly to 0 over {_num(ica.shrink_time)} s, "
                                 "real e and Y"))
    stages.append(_DeckStage("released", m.young, m.restitution, dt_real, "v_t_end",
                             "coats off, real e and Y"))
    return stages


def _deck_walls(p, bed, wall: _DeckContact) -> list[tuple[str, str]]:
    """(fix ID, fix wall/gran arguments) for each box side of the run."""
    names = set(p.container.walls)
    W, H = bed.container
    law = f"wall/gran granular {wall.args(p.contact.tangential, p.contact.clip_tensile)}"
    fixes = []
    if names & {"left", "right"}:
        lo = "0" if "left" in names else "NULL"
        hi = _num(W) if "right" in names else "NULL"
        fixes.append(("wall_x", f"all {law} xplane {lo} {hi}"))
    if names & {"floor", "top"}:
        lo = "0" if "floor" in names else "NULL"
        hi = _num(H) if "top" in names else "NULL"
        fixes.append(("wall_y", f"all {law} yplane {lo} {hi}"))
    return fixes


def _deck_data(state: dict, run_dir: Path, area: np.ndarray) -> str:
    """deck.data: the initial bed, one atom per element, with molecule IDs and grain areas."""
    m = state["element_radius"].size
    owner = state["element_cluster"]
    ids = np.arange(1, m + 1)
    return (f"LAMMPS data file: initial bed of {run_dir.name}, {owner.max() + 1} grains, {m} "
            "elements (packing workbench, lammps-deck)\n"
            "# SI, 2-D.  Read by in.deck.lammps:  fix props all property/atom mol d_parea ghost "
            "yes\n#   read_data deck.data fix props NULL Properties\n"
            "# Diameter: 2 x the element's real radius (the deck adds coats itself).  Density: "
            "m_grain / sum(4/3 pi r^3)\n#   over the grain's elements (read_data's mass is "
            "density * 4/3 pi r^3 also in 2-D), so each atom has its grain's mass.\n"
            f"# Type {TYPE_SINGLE}: disks (free spheres); type {TYPE_RIGID}: elements of "
            "ellipses (one rigid body per molecule, deck.rigid).\n"
            "# Properties: molecule ID (grain + 1) and d_parea, the grain's area (m^2) on the "
            "element at its centre, 0 elsewhere.\n"
            + _atoms_sections(state)
            + "\nProperties\n\n"
            + _lines([ids, owner + 1, area]))


def _deck_window(window, disks_only: bool) -> str:
    """Atom-style variables and the reduce compute of the packing fraction in the window.

    Paper's rule: the whole area of every grain whose centre lies in [x0, x1) x [y0, y1).
    Disk beds also get the clipped ("exact") fraction: each disk's area inside the
    window, the product of its fractions inside in x and in y (exact unless it holds a
    window corner).  Areas are the real ones (d_parea), whatever the coats.
    """
    x0, y0, w, h = (float(v) for v in window)
    x1, y1 = x0 + w, y0 + h
    text = (f"variable win_area equal {_num(w * h)}   # window [{_num(x0)}, {_num(x1)}) x "
            f"[{_num(y0)}, {_num(y1)}), m\n"
            "compute parea all property/atom d_parea\n"
            f"variable in_window atom (x>={_num(x0)})*(x<{_num(x1)})*(y>={_num(y0)})*"
            f"(y<{_num(y1)})\n"
            "variable area_paper atom c_parea*v_in_window\n")
    reduce = "v_area_paper"
    if disks_only:
        for side, dist in (("l", f"x-{_num(x0)}"), ("r", f"{_num(x1)}-x"),
                           ("b", f"y-{_num(y0)}"), ("t", f"{_num(y1)}-y")):
            text += (f"variable s_{side} atom ({dist})/sqrt(c_parea/PI)\n"
                     f"variable c_{side} atom (v_s_{side}>1)-(v_s_{side}<-1)"
                     f"+(v_s_{side}>=-1)*(v_s_{side}<=1)*v_s_{side}\n"
                     f"variable f_{side} atom (acos(-v_c_{side})+v_c_{side}*"
                     f"sqrt(1-v_c_{side}*v_c_{side}))/PI\n")
        text += "variable area_exact atom c_parea*(v_f_l+v_f_r-1)*(v_f_b+v_f_t-1)\n"
        reduce += " v_area_exact"
    text += (f"compute phi all reduce sum {reduce}\n"
             f"variable phi_paper equal {'c_phi[1]' if disks_only else 'c_phi'}/v_win_area\n")
    if disks_only:
        text += "variable phi_exact equal c_phi[2]/v_win_area\n"
    return text


def _deck_input(p, run_dir: Path, bed, state, stages, depth, ratio, release, window) -> str:
    """in.deck.lammps: the protocol, stage by stage (see _deck_files)."""
    m, kind, ica = p.material, p.protocol.kind, p.protocol.ica
    tangential, clip = p.contact.tangential, p.contact.clip_tensile
    rigid = _rigid_mask(state)
    disks_only = not np.any(rigid)
    coats = kind in ("ica", "ica+saa")
    ramp = kind in ("saa", "ica+saa")
    gx, gy = (float(v) for v in p.gravity)
    g = math.hypot(gx, gy)
    lamina = m.mass_model == "lamina"
    r = state["element_radius"]
    skin = (p.neighbour.skin if p.neighbour.skin is not None else 0.25 * float(np.mean(r)))
    skin += 2.0 * ratio * float(np.max(r))
    release_t, release_why = release
    out = [
        f"# LAMMPS input: the {kind} protocol of the packing workbench's run {run_dir.name}, "
        "from its initial bed.\n"
        f"# Checked with LAMMPS {LAMMPS_VERSION} (GRANULAR):  lmp -in {DECK_INPUT} "
        "[-var t_end SECONDS]   (also under mpirun)\n"
        f"# Prints PACKING_FRACTION <phi> (the paper's centre rule in the run's window"
        + (", and PACKING_FRACTION_EXACT, areas clipped to it" if disks_only else "")
        + ") and writes final.dump.\n"
        f"# Preset: {run_dir / 'config.resolved.yaml'}; {bed.n_clusters} grains, "
        f"{bed.n_elements} elements; mass model {m.mass_model!r}.\n"
        "# Contact: Hertz (Y* = Y/(2(1-nu^2))), Tsuji damping with the COR asked for, "
        + ("Mindlin tangential spring k_t = 8 G* a capped at mu F_n (as the workbench's "
           "mindlin).\n" if tangential == "mindlin" else
           "Coulomb friction mu F_n: LAMMPS linear_nohistory, a viscous ramp up to mu F_n "
           "standing in\n#   for the workbench's regularised coulomb (x_gamma,t matched at "
           "the bed's bottom contact): an approximation.\n")
        + ("# Forces are clipped at 0 (limit_damping), the damping calibrated for it "
           "(contact.clip_tensile).\n" if clip else "")
        + "# LAMMPS 29 Sep 2021 quirks handled here: `damping tsuji` takes a polynomial "
        "coefficient, not e (c = P^-1(sqrt(5)|beta(e)|));\n"
        "#   fix wall/gran re-applies that polynomial at every run (walls re-created before "
        "each run) and reads E/(2(1-nu))\n"
        "#   as Y* (E_wall = 2(1-nu) Y*); its Mindlin NULL stiffness is wrong (given "
        "explicitly).\n",
        "\n# ---- protocol times, s\n"
        f"variable t_end     index {_num(p.stop.max_time)}   # stop.max_time (the deck runs "
        "it all; override: -var t_end T)\n",
    ]
    if coats:
        out.append(f"variable t_release index {_num(release_t)}   # release time: "
                   f"{release_why}\n"
                   f"variable coat_scale equal {_num(1.0 + ratio)}   # coated diameter / real "
                   "= 1 + d_c/r (d_c = coat_factor x delta_max, per element)\n")
    out.append(
        "\n# ---- system: SI, 2-D, spheres with molecule IDs and grain areas\n"
        "units           si\n"
        "dimension       2\n"
        + ("atom_style      sphere 1        # 1: diameters change during runs (coats)\n"
           if coats else "atom_style      sphere\n")
        + "atom_modify     map array\n"
        "boundary        f fm p          # open top: the upper y bound follows the grains\n"
        + ("comm_modify     vel yes\n" if disks_only else
           f"comm_modify     vel yes cutoff "
           f"{_num(2.0 * float(np.max(bed.cluster_semi_axes[:, 0])) * (1 + ratio) + skin)}"
           "   # ghosts cover a whole ellipse\n")
        + "fix             props all property/atom mol d_parea ghost yes\n"
        f"read_data       {DECK_DATA} fix props NULL Properties\n"
        "pair_style      granular\n"
        # pair_coeff must exist before the first run; each stage sets its own.
        "neigh_modify    exclude molecule/intra all delay 0 every 1 check yes   # a grain's "
        "elements never interact\n"
        f"neighbor        {_num(skin)} bin   # skin: the workbench's plus 2 x the largest coat\n"
        f"group           single type {TYPE_SINGLE}\n"
        f"group           rigid type {TYPE_RIGID}\n")
    if ramp:
        saa = p.protocol.saa
        k0, T = float(saa.gravity_factor), float(saa.ramp_time)
        factor = ("1" if T <= 0 else
                  f"(time<{_num(T)})*({_num(k0)}+({_num(1.0 - k0)})*time/{_num(T)})+(time>={_num(T)})")
        out.append("\n# ---- gravity: SAA ramp k0 g -> g at a uniform rate over ramp_time, "
                   "then held (equal-style, of elapsed time)\n"
                   f"variable ramp    equal {factor}\n"
                   f"variable g_mag   equal {_num(g)}*v_ramp\n"
                   "fix             weight single gravity v_g_mag vector "
                   f"{_num(gx)} {_num(gy)} 0\n")
    elif g > 0:
        out.append("\n# ---- gravity\n"
                   f"fix             weight single gravity {_num(g)} vector {_num(gx)} {_num(gy)} 0\n")
    out.append("\n# ---- integration\n")
    if np.any(~rigid):
        out.append("fix             move_single single "
                   + ("nve/sphere disc   # disk inertia m r^2/2 (lamina)\n" if lamina
                      else "nve/sphere   # disk inertia 2/5 m r^2 (spheres)\n"))
    if np.any(rigid):
        out.append("fix             move_rigid rigid rigid/small molecule infile "
                   f"{DECK_RIGID}" + (" gravity weight" if (g > 0 or ramp) else "")
                   + "   # exact grain mass and inertia\n")
    if coats:
        out.append("# Coats keep every mass (fix adapt mass no); nve/sphere takes a disk's "
                   "inertia from its current, coated\n#   radius (2/5 m (r + d_c)^2: "
                   f"{_num((1 + ratio) ** 2 - 1)} relative more than the workbench's) while "
                   "coated; rigid bodies keep theirs.\n")
    out.append("\n# ---- packing fraction in the run's measurement window (real areas)\n"
               + _deck_window(window, disks_only))
    energies = ""
    if np.any(~rigid):
        out.append("compute         ke_single single ke   # J (no thermo `ke`: rigid bodies "
                   "leave it negative degrees of freedom)\n"
                   "compute         erot_single single erotate/sphere\n")
        energies += " c_ke_single c_erot_single"
    if np.any(rigid):
        out.append("compute         ke_rigid all ke/rigid move_rigid\n"
                   "compute         erot_rigid all erotate/rigid move_rigid\n")
        energies += " c_ke_rigid c_erot_rigid"
    out.append(f"thermo_style    custom step time{energies} v_phi_paper"
               + (" v_phi_exact" if disks_only else "") + (" v_ramp" if ramp else "") + "\n"
               "thermo_modify   norm no\n")
    for i, st in enumerate(stages):
        pair, wall = _deck_contacts(p, bed, depth, st.young, st.restitution, st.dt)
        every = max(1, int(round(p.measure.every / st.dt)))
        out.append(f"\n# ---- stage {i + 1}: {st.name}: {st.note}; until t = {st.end}\n")
        if st.name == "released" and coats and ica.removal == "instant":
            out.append("# (the coated run's end restored the real diameters: fix coat has "
                       "reset yes; coats removed at once, as the paper)\n")
        if i > 0 and stages[i - 1].name == "coated":
            out.append("variable t_released equal $(time)\n"
                       'print "RELEASE at t = ${t_released} s"\n')
        out.append(f"# grain-grain: e = {_num(st.restitution)} (tsuji coefficient "
                   f"{_num(pair.damping)}), Y = {_num(st.young)} Pa; walls: e = "
                   f"{_num(wall.restitution)}, E_wall = {_num(wall.modulus)}\n"
                   f"pair_coeff      * * {pair.args(tangential, clip)}\n")
        if i > 0:
            out.append("".join(f"unfix           {fid}\n" for fid, _ in _deck_walls(p, bed, wall))
                       + "unfix           plane\n")
        out.append("".join(f"fix             {fid} {args}\n"
                           for fid, args in _deck_walls(p, bed, wall))
                   + "fix             plane all enforce2d\n")
        if st.name == "coated":
            out.append("fix             coat all adapt 0 atom diameter v_coat_scale scale yes "
                       "mass no reset yes\n")
        if st.name == "shrinking":
            out.append(f"variable shrink_f equal (time-v_t_released)/{_num(ica.shrink_time)}\n"
                       f"variable shrink_scale equal 1+{_num(ratio)}*(1-({_lmp_min('v_shrink_f', '1')}))\n"
                       "fix             shrink all adapt 1 atom diameter v_shrink_scale scale yes "
                       "mass no reset yes\n")
        out.append(f"timestep        {_num(st.dt)}   # the workbench's: min(0.2 Rayleigh time, "
                   "Hertz contact time / 50)\n"
                   f"thermo          {every}\n"
                   f"variable n_{st.name} equal round((({st.end})-time>0)*(({st.end})-time)/dt)\n"
                   f'print "STAGE {st.name} from t = $(time) s: ${{n_{st.name}}} steps"\n'
                   f"run             ${{n_{st.name}}}\n")
        if st.name == "coated":
            out.append("unfix           coat\n")
        if st.name == "shrinking":
            out.append("unfix           shrink   # reset yes: exactly the real diameters\n")
    out.append("\n# ---- results\n"
               'print "PACKING_FRACTION $(v_phi_paper:%.10f)"\n'
               + ('print "PACKING_FRACTION_EXACT $(v_phi_exact:%.10f)"\n' if disks_only else "")
               + "write_dump      all custom final.dump id mol type x y vx vy radius d_parea "
               "modify sort id format float %.17g\n")
    return "".join(out)


def _deck_files(run_dir: Path) -> list[tuple[str, str]]:
    """The ``lammps-deck`` export: in.deck.lammps, deck.data and, for ellipses, deck.rigid.

    From ``run_dir/config.resolved.yaml`` the bed is rebuilt exactly as the run built it
    (build_bed, same seed and coat-aware placement) and the protocol written stage by
    stage, with the workbench's own time step for each stage and the same contact laws:

    - ``pour``: real parameters, run for stop.max_time;
    - ``saa`` (gravity variant): fix gravity with the equal-style v_ramp of elapsed
      time, k0 g -> g over ramp_time, then held;
    - ``ica``: coated stage (diameters 2 (r + d_c) at fixed mass by fix adapt, the
      stage's restitution and Young's modulus); release at protocol.ica.release.time
      (else the run's own release time from summary.json, else release.max_time, else
      half of stop.max_time, said in the deck): real restitution and modulus, coats off
      at once (fix adapt reset yes) or shrunk over shrink_time; run on to stop.max_time;
    - ``ica+saa``: both, the release waiting for the ramp's end.

    The deck ends by printing ``PACKING_FRACTION <phi>`` (paper's centre rule, real
    areas, the run's window; disk beds also ``PACKING_FRACTION_EXACT``) and writing
    ``final.dump``.  ``-var t_end T`` shortens (or lengthens) it.  Raises ExportError for
    what it cannot reproduce (kuwabara_kono damping, the SAA stiffness variant, extra
    wall segments) and for a missing or invalid config.resolved.yaml.
    """
    p = _deck_preset(run_dir)
    _deck_unsupported(p, run_dir / "config.resolved.yaml")
    bed, _protocol, depth, ratio, window = _deck_bed(p)
    state = _deck_state(bed, p)
    release = _deck_release(p, run_dir) if p.protocol.kind in ("ica", "ica+saa") else (0.0, "")
    stages = _deck_stages(p, bed, depth, ratio, release[0], _run_time_steps(run_dir))
    files = [(DECK_DATA, _deck_data(state, run_dir, _host_area(state)))]
    if np.any(_rigid_mask(state)):
        files.append((DECK_RIGID, _lammps_rigid(state, run_dir)))
    files.append((DECK_INPUT, _deck_input(p, run_dir, bed, state, stages, depth, ratio,
                                          release, window)))
    return files
