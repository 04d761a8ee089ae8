"""Exports of a run's final packing: LAMMPS (read back by the real ``lmp``), VTK XML (read back by
VTK's own reader), CSV.

The packing is synthetic and made here: three disks and two 3-element ellipses
(a host element at the mass centre plus two slaves on the major axis), element
positions and velocities consistent with each grain's pose and motion.
"""
from __future__ import annotations

import csv
import math
import re
import shutil
import subprocess
import time
from functools import partial
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from vtkmodules.vtkCommonDataModel import VTK_LINE, VTK_VERTEX

from helpers import read_vtp
from workbench import rundir as wb_rundir
from workbench import physics
from workbench import preset as wb_preset
from workbench.exports import ExportError, export_run, load_final
from workbench.exports.lammps import (TSUJI_POLYNOMIAL, lammps_damping_coefficient, lammps_tsuji_coefficient,
                                      tsuji_polynomial)

RHO = 2600.0                     # kg/m^3
CONTAINER = (0.1, 0.08)          # m
GRAVITY = 9.81                   # m/s^2, the placeholder of in.packing.lammps
REL = 1e-9                       # relative tolerance for values read back from LAMMPS

# (centre m, radius m, angle rad, velocity m/s, omega rad/s)
DISKS = [((0.01, 0.01), 0.003, 0.1, (0.02, -0.01), 1.5),
         ((0.03, 0.012), 0.0025, 0.0, (0.0, 0.0), 0.0),
         ((0.05, 0.02), 0.004, -0.4, (-0.01, 0.03), -2.0)]
# (centre m, semi-axes [a, b] m, angle rad, velocity m/s, omega rad/s)
ELLIPSES = [((0.07, 0.03), (0.0075, 0.0025), 0.3, (0.005, -0.002), 0.7),
            ((0.04, 0.05), (0.006, 0.002), -1.1, (0.0, 0.01), -3.0)]


class Grain(NamedTuple):
    """One synthetic grain; lengths m, angle rad, velocity m/s, omega rad/s, SI otherwise."""
    shape: int                   # 0 disk, 1 ellipse
    semi_axes: tuple             # (a, b)
    centre: tuple
    angle: float
    velocity: tuple
    omega: float
    offsets: list                # element offsets in the body frame
    radii: list                  # element radii
    mass: float
    inertia: float
    area: float

    def elements(self) -> tuple[np.ndarray, np.ndarray]:
        """Element positions x_c + R(angle) d and velocities v + omega e_z x R(angle) d."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        d = np.asarray(self.offsets, float) @ np.array([[c, -s], [s, c]]).T
        return (np.asarray(self.centre) + d,
                np.asarray(self.velocity) + self.omega * np.column_stack([-d[:, 1], d[:, 0]]))


def _grains(disks, ellipses, mass_model: str) -> list[Grain]:
    """Disks (one element) and 3-element ellipses with the run's mass convention."""
    spheres = mass_model == "spheres"
    grains = []
    for centre, r, angle, v, w in disks:
        m = RHO * 4 / 3 * math.pi * r**3 if spheres else RHO * math.pi * r**2
        grains.append(Grain(0, (r, r), centre, angle, v, w, [(0.0, 0.0)], [r], m,
                            (0.4 if spheres else 0.5) * m * r**2, math.pi * r**2))
    for centre, (a, b), angle, v, w in ellipses:
        m = RHO * 4 / 3 * math.pi * a * b**2 if spheres else RHO * math.pi * a * b
        slave = a - 0.6 * b
        grains.append(Grain(1, (a, b), centre, angle, v, w,
                            [(0.0, 0.0), (slave, 0.0), (-slave, 0.0)], [b, 0.6 * b, 0.6 * b],
                            m, m * (a**2 + b**2) / (5 if spheres else 4), math.pi * a * b))
    return grains


def _field(grains: list[Grain], name: str, dtype=float) -> np.ndarray:
    """One field of every grain as an array."""
    return np.array([getattr(g, name) for g in grains], dtype)


def make_final(path: Path, disks=DISKS, ellipses=ELLIPSES, mass_model="spheres",
               walls=None) -> dict:
    """Write a consistent final.npz at ``path`` and return its arrays.

    ``walls`` defaults to the open-top box of CONTAINER.
    """
    grains = _grains(disks, ellipses, mass_model)
    column = partial(_field, grains)
    counts = np.array([len(g.radii) for g in grains])
    end = np.cumsum(counts)
    positions, velocities = zip(*(g.elements() for g in grains))
    width, height = CONTAINER
    box = [[[0, 0], [width, 0]], [[0, 0], [0, height]], [[width, 0], [width, height]]]
    arrays = dict(
        cluster_position=column("centre"), cluster_angle=column("angle"),
        cluster_velocity=column("velocity"), cluster_omega=column("omega"),
        cluster_mass=column("mass"), cluster_inertia=column("inertia"),
        cluster_shape=column("shape", np.int64), cluster_semi_axes=column("semi_axes"),
        cluster_area=column("area"), cluster_start=end - counts, cluster_end=end,
        element_position=np.concatenate(positions),
        element_radius=np.concatenate([g.radii for g in grains]).astype(float),
        element_cluster=np.repeat(np.arange(len(grains)), counts),
        element_offset=np.concatenate([g.offsets for g in grains]).astype(float),
        element_coat=np.linspace(0.0, 1e-5, int(end[-1])),
        element_velocity=np.concatenate(velocities),
        container=np.array(CONTAINER), walls=np.array(box if walls is None else walls, float),
        t=np.array(1.25), density=np.array(RHO), mass_model=np.array(mass_model),
        thickness=np.array(0.0 if mass_model == "spheres" else 0.001))
    np.savez(path, **arrays)
    return arrays


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    """A run directory holding only the synthetic final.npz."""
    make_final(tmp_path / "final.npz")
    return tmp_path


@pytest.fixture
def final(run_dir: Path) -> dict:
    """The arrays of the run's final.npz."""
    with np.load(run_dir / "final.npz") as npz:
        return dict(npz)


# --------------------------------------------------------------------------- errors

def test_unknown_format_names_it_and_the_allowed_ones(run_dir):
    with pytest.raises(ExportError, match=r"'xyz'.*lammps, vtk, csv"):
        export_run(run_dir, "xyz")


def test_missing_final_names_the_path(tmp_path):
    with pytest.raises(ExportError, match="no such file") as info:
        export_run(tmp_path / "nowhere", "csv")
    assert str(tmp_path / "nowhere" / "final.npz") in str(info.value)


def test_unreadable_final_names_the_path(tmp_path):
    (tmp_path / "final.npz").write_text("not an archive")
    with pytest.raises(ExportError, match="cannot read") as info:
        export_run(tmp_path, "vtk")
    assert str(tmp_path / "final.npz") in str(info.value)


def test_missing_array_and_broken_ranges_are_named(tmp_path, final):
    path = tmp_path / "bad.npz"
    np.savez(path, **{k: v for k, v in final.items() if k != "element_coat"})
    with pytest.raises(ExportError, match="missing arrays element_coat"):
        load_final(path)
    np.savez(path, **{**final, "cluster_end": final["cluster_end"] + 1})
    with pytest.raises(ExportError, match="cluster_start/cluster_end/element_cluster"):
        load_final(path)
    np.savez(path, **{**final, "cluster_shape": final["cluster_shape"] + 2})
    with pytest.raises(ExportError, match="cluster_shape codes"):
        load_final(path)
    np.savez(path, **{**final, "element_radius": final["element_radius"][:-1]})
    with pytest.raises(ExportError, match=r"element_radius has shape \(8,\), expected \(9,\)"):
        load_final(path)


def test_load_final_returns_arrays_and_scalars(run_dir, final):
    loaded = load_final(run_dir / "final.npz")
    assert loaded["mass_model"] == "spheres" and loaded["t"] == 1.25
    assert loaded["cluster_shape"].dtype == np.int64
    assert np.array_equal(loaded["element_position"], final["element_position"])


# --------------------------------------------------------------------------- CSV

def _read_csv(path: Path) -> tuple[list[str], dict[str, np.ndarray]]:
    """Header and columns (as text) of a CSV file."""
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], {name: np.array([row[i] for row in rows[1:]])
                     for i, name in enumerate(rows[0])}


def _floats(columns: dict[str, np.ndarray], *names: str) -> np.ndarray:
    """The named text columns parsed as float64, stacked as columns when several."""
    values = [columns[name].astype(float) for name in names]
    return values[0] if len(values) == 1 else np.column_stack(values)


def test_csv_round_trips_exactly(run_dir, final):
    paths = export_run(run_dir, "csv")
    assert [p.name for p in paths] == ["clusters.csv", "elements.csv"]
    assert all(p.parent == run_dir / "export" / "csv" for p in paths)
    header, c = _read_csv(paths[0])
    assert header == ["id", "shape", "x", "y", "angle", "vx", "vy", "omega", "mass",
                      "inertia", "a", "b", "area"]
    assert np.array_equal(c["id"].astype(int), np.arange(5))
    assert c["shape"].tolist() == ["disk"] * 3 + ["ellipse"] * 2
    for names, key in [(("x", "y"), "cluster_position"), (("vx", "vy"), "cluster_velocity"),
                       (("a", "b"), "cluster_semi_axes"), (("angle",), "cluster_angle"),
                       (("omega",), "cluster_omega"), (("mass",), "cluster_mass"),
                       (("inertia",), "cluster_inertia"), (("area",), "cluster_area")]:
        assert np.array_equal(_floats(c, *names), final[key]), names
    header, e = _read_csv(paths[1])
    assert header == ["id", "cluster", "x", "y", "radius", "coat", "offset_x", "offset_y"]
    assert np.array_equal(e["id"].astype(int), np.arange(9))
    assert np.array_equal(e["cluster"].astype(int), final["element_cluster"])
    for names, key in [(("x", "y"), "element_position"), (("radius",), "element_radius"),
                       (("coat",), "element_coat"),
                       (("offset_x", "offset_y"), "element_offset")]:
        assert np.array_equal(_floats(e, *names), final[key]), names


def test_out_dir_is_honoured_and_no_temporary_files_remain(run_dir, tmp_path):
    out = tmp_path / "elsewhere"
    paths = export_run(run_dir, "csv", out_dir=out)
    assert sorted(p.name for p in out.iterdir()) == ["clusters.csv", "elements.csv"]
    assert all(p.is_file() for p in paths)


# --------------------------------------------------------------------------- VTK

# Read back by VTK itself (vtkXMLPolyDataReader, what ParaView is built on), not by a parser
# of our own: what VTK reads is what a ParaView user gets.

def _check_vtk_header(vtp, n_points: int, verts: int, lines: int) -> None:
    """The root element, the TIME field and the cell counts VTK read."""
    root = vtp.root
    assert root.GetName() == "VTKFile"
    assert {root.GetAttributeName(i): root.GetAttributeValue(i) for i in range(root.GetNumberOfAttributes())} \
        == {"type": "PolyData", "version": "0.1", "byte_order": "LittleEndian"}
    assert vtp.field_data["TIME"].tolist() == [1.25], "the simulated time ParaView shows"
    poly = vtp.poly
    assert poly.GetNumberOfPoints() == n_points
    assert (poly.GetNumberOfVerts(), poly.GetNumberOfLines(), poly.GetNumberOfPolys(), poly.GetNumberOfStrips()) \
        == (verts, lines, 0, 0)


def test_vtk_elements_clusters_and_walls(run_dir, final):
    paths = export_run(run_dir, "vtk")
    assert [p.name for p in paths] == ["packing.vtp", "clusters.vtp", "walls.vtp"]
    m, n = len(final["element_radius"]), len(final["cluster_mass"])

    vtp = read_vtp(paths[0])
    _check_vtk_header(vtp, m, verts=m, lines=0)
    a = vtp.point_data
    assert list(a) == ["radius", "coat", "cluster_id", "velocity"]
    assert vtp.poly.GetPointData().GetScalars().GetName() == "radius"
    assert vtp.poly.GetPointData().GetVectors().GetName() == "velocity"
    assert np.array_equal(vtp.points, np.column_stack([final["element_position"], np.zeros(m)]))
    assert np.array_equal(a["radius"], final["element_radius"])
    assert np.array_equal(a["coat"], final["element_coat"])
    assert np.array_equal(a["cluster_id"], final["element_cluster"]) and a["cluster_id"].dtype == np.int64
    assert np.array_equal(a["velocity"], np.column_stack([final["element_velocity"], np.zeros(m)]))
    assert vtp.cell_types == [VTK_VERTEX] * m, "one vertex cell per element"
    assert vtp.cell_points == [[k] for k in range(m)]

    vtp = read_vtp(paths[1])
    _check_vtk_header(vtp, n, verts=n, lines=0)
    a = vtp.point_data
    assert list(a) == ["angle", "velocity", "omega", "mass", "inertia", "area", "semi_axes", "shape"]
    assert np.array_equal(vtp.points[:, :2], final["cluster_position"]) and np.all(vtp.points[:, 2] == 0.0)
    assert np.array_equal(a["velocity"][:, :2], final["cluster_velocity"])
    assert a["velocity"].shape == (n, 3) and a["semi_axes"].shape == (n, 2)
    for name, key in [("angle", "cluster_angle"), ("omega", "cluster_omega"),
                      ("mass", "cluster_mass"), ("semi_axes", "cluster_semi_axes"),
                      ("shape", "cluster_shape"), ("inertia", "cluster_inertia"), ("area", "cluster_area")]:
        assert np.array_equal(a[name], final[key]), name
    assert vtp.cell_types == [VTK_VERTEX] * n and vtp.cell_points == [[k] for k in range(n)]

    vtp = read_vtp(paths[2])
    _check_vtk_header(vtp, 6, verts=0, lines=3)
    assert np.array_equal(vtp.points[:, :2], final["walls"].reshape(-1, 2)) and np.all(vtp.points[:, 2] == 0.0)
    assert vtp.cell_types == [VTK_LINE] * 3, "one line cell per wall segment"
    assert vtp.cell_points == [[0, 1], [2, 3], [4, 5]], "each line runs from a wall's p0 to its p1"
    assert np.array_equal(vtp.point_data["wall_id"], [0, 0, 1, 1, 2, 2])


def test_vtk_reader_refuses_a_broken_file(run_dir, tmp_path):
    """The reader helper fails on a file VTK cannot read (so the test above can fail)."""
    path = export_run(run_dir, "vtk")[0]
    broken = tmp_path / "broken.vtp"
    broken.write_text(path.read_text().replace("</PolyData>", ""))
    with pytest.raises(AssertionError, match="VTK's reader reported"):
        read_vtp(broken)


# --------------------------------------------------------------------------- LAMMPS

LMP = shutil.which("lmp")
needs_lmp = pytest.mark.skipif(LMP is None, reason="LAMMPS (lmp) is not on PATH")

READ_BACK = """\
units si
dimension 2
atom_style sphere
atom_modify map array
boundary f f p
fix mol all property/atom mol ghost yes
read_data packing.data fix mol NULL Molecules
run 0
write_dump all custom atoms.dump id type mol mass radius x y z vx vy omegaz &
    modify sort id format float %.17g
"""

# Runs in.packing.lammps for ${nsteps} steps, then dumps the rigid bodies and the atoms.
AFTER_RUN = """\
include in.packing.lammps
print "TIME $(time:%.17g)"
compute bodies all rigid/local move_rigid mol mass x y vx vy inertiax inertiay inertiaz &
    angmomz omegaz quatw quati quatj quatk
dump bodies all local 1 bodies.dump c_bodies[*]
dump_modify bodies format float %.17g
dump atoms all custom 1 atoms.dump id mass x y vx vy omegaz
dump_modify atoms sort id format float %.17g
run 0
"""


def _lmp(cwd: Path, script: str, *args: str) -> str:
    """Run LAMMPS serially on ``script`` in ``cwd``; return its screen output, fail on error."""
    (cwd / "in.test").write_text(script)
    done = subprocess.run([LMP, "-in", "in.test", "-log", "none", "-echo", "none", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "ERROR" not in done.stdout, done.stdout + done.stderr
    return done.stdout


def _dump_rows(path: Path) -> np.ndarray:
    """The rows after the last 'ITEM: ATOMS'/'ITEM: ENTRIES' line of a LAMMPS text dump."""
    lines = path.read_text().splitlines()
    start = max(i for i, line in enumerate(lines) if line.startswith(("ITEM: ATOMS",
                                                                      "ITEM: ENTRIES")))
    return np.array([line.split() for line in lines[start + 1:]], dtype=float)


def _close(actual, expected, scale=None) -> bool:
    """Equal within REL relative to |expected| (or to ``scale`` where given)."""
    expected = np.asarray(expected, float)
    atol = 0.0 if scale is None else REL * scale
    return np.allclose(actual, expected, rtol=REL, atol=atol)


@needs_lmp
def test_lammps_reads_the_data_file_back(run_dir, final):
    paths = export_run(run_dir, "lammps")
    assert [p.name for p in paths] == ["packing.data", "packing.rigid", "in.packing.lammps"]
    out = paths[0].parent
    _lmp(out, READ_BACK)
    atoms = _dump_rows(out / "atoms.dump")
    m = len(final["element_radius"])
    owner = final["element_cluster"]
    assert atoms.shape == (m, 11), "one atom per element"
    assert np.array_equal(atoms[:, 0], np.arange(1, m + 1))
    assert np.array_equal(atoms[:, 1], np.where(owner >= 3, 2, 1)), "type 1 disks, 2 ellipses"
    assert np.array_equal(atoms[:, 2], owner + 1), "molecule ID = grain + 1"
    assert _close(atoms[:, 4], final["element_radius"])
    assert _close(atoms[:, 5:7], final["element_position"])
    assert np.all(atoms[:, 7] == 0.0)
    assert _close(atoms[:, 8:10], final["element_velocity"], scale=0.03)
    assert _close(atoms[:, 10], final["cluster_omega"][owner], scale=3.0)
    # LAMMPS's own mass of each atom: a disk atom weighs its grain, an ellipse's sum to it
    grain_mass = np.bincount(owner, weights=atoms[:, 3])
    assert _close(grain_mass, final["cluster_mass"])
    assert _close(atoms[:3, 3], final["cluster_mass"][:3])


@needs_lmp
@pytest.mark.parametrize("mass_model", ["spheres", "lamina"])
def test_lammps_rigid_bodies_carry_the_grains_state(tmp_path, mass_model):
    final = make_final(tmp_path / "final.npz", mass_model=mass_model)
    out = export_run(tmp_path, "lammps")[0].parent
    disk_fix = "nve/sphere disc" if mass_model == "lamina" else "nve/sphere   #"
    assert f"move_single single {disk_fix}" in (out / "in.packing.lammps").read_text(), (
        "disk inertia m r^2/2 (lamina) needs nve/sphere disc, 2/5 m r^2 (spheres) plain")
    _lmp(out, AFTER_RUN, "-var", "nsteps", "0")
    bodies = _dump_rows(out / "bodies.dump")
    rigid = final["cluster_shape"] == 1
    assert np.array_equal(bodies[:, 0], np.flatnonzero(rigid) + 1)
    assert _close(bodies[:, 1], final["cluster_mass"][rigid])
    assert _close(bodies[:, 2:4], final["cluster_position"][rigid])
    assert _close(bodies[:, 4:6], final["cluster_velocity"][rigid], scale=0.01)
    izz = final["cluster_inertia"][rigid]
    principal = np.sort(bodies[:, 6:9], axis=1)
    assert _close(principal[:, 2], izz), "z is the largest principal axis, I_zz the grain's"
    assert _close(principal[:, 0] + principal[:, 1], izz), "perpendicular-axis theorem"
    assert _close(bodies[:, 9], izz * final["cluster_omega"][rigid])
    assert _close(bodies[:, 10], final["cluster_omega"][rigid])
    # The body axis of least inertia (LAMMPS's quaternion) is the grain's major axis.
    for moments, (w, x, y, z), angle in zip(bodies[:, 6:9], bodies[:, 11:15],
                                            final["cluster_angle"][rigid]):
        rot = np.array([[1 - 2 * (y*y + z*z), 2 * (x*y - w*z), 2 * (x*z + w*y)],
                        [2 * (x*y + w*z), 1 - 2 * (x*x + z*z), 2 * (y*z - w*x)],
                        [2 * (x*z - w*y), 2 * (y*z + w*x), 1 - 2 * (x*x + y*y)]])
        major = rot[:, np.argmin(moments)]
        assert abs(major @ [math.cos(angle), math.sin(angle), 0.0]) == pytest.approx(1.0)
    atoms = _dump_rows(out / "atoms.dump")
    assert _close(atoms[:, 2:4], final["element_position"], scale=0.1), "bodies keep their pose"
    assert _close(atoms[:, 4:6], final["element_velocity"], scale=0.03)
    assert _close(atoms[:, 6], final["cluster_omega"][final["element_cluster"]], scale=3.0)


@needs_lmp
def test_lammps_input_runs_ellipses_longer_than_the_ghost_cutoff(tmp_path):
    """Ellipses 15 mm long beside 1 mm disks: LAMMPS's default ghost cutoff (largest element
    diameter plus the skin, 6.2 mm) is shorter than a grain, and fix rigid/small stops
    ("Rigid body extent > ghost cutoff") unless the deck widens it."""
    make_final(tmp_path / "final.npz", disks=[((0.01, 0.01), 0.001, 0.0, (0.0, 0.0), 0.0)])
    out = export_run(tmp_path, "lammps")[0].parent
    assert "for 5 steps with 7 atoms" in _lmp(out, AFTER_RUN, "-var", "nsteps", "5")


@needs_lmp
def test_lammps_input_runs_and_grains_fall_freely(run_dir, final):
    out = export_run(run_dir, "lammps")[0].parent
    script = (out / "in.packing.lammps").read_text()
    assert "dimension       2" in script and "rigid/small molecule infile packing.rigid" in script
    steps = 50
    screen = _lmp(out, AFTER_RUN, "-var", "nsteps", str(steps))
    assert f"for {steps} steps with 9 atoms" in screen
    assert "WARNING" not in screen, screen
    t = float(screen.split("TIME ")[-1].split()[0])
    dt = t / steps
    assert 0 < dt < 1e-6, "0.2 x the Rayleigh time of a 1.2 mm glass element is ~2.6e-7 s"
    fall = np.array([0.0, -GRAVITY * t])
    # The disks touch nothing: velocity Verlet under gravity alone is exact.
    atoms = _dump_rows(out / "atoms.dump")
    assert _close(atoms[:3, 4:6], final["cluster_velocity"][:3] + fall, scale=0.03)
    assert _close(atoms[:3, 6], final["cluster_omega"][:3], scale=3.0)
    # The ellipses fall as bodies and keep spinning; LAMMPS 29 Sep 2021 leaves gravity
    # out of a body's first half-step, so its velocity lags by g dt / 2.
    bodies = _dump_rows(out / "bodies.dump")
    rigid = final["cluster_shape"] == 1
    lag = np.array([0.0, GRAVITY * dt / 2])
    assert np.allclose(bodies[:, 4:6], final["cluster_velocity"][rigid] + fall + lag,
                       rtol=0, atol=1e-3 * GRAVITY * dt)
    assert _close(bodies[:, 10], final["cluster_omega"][rigid])


NO_LEFT_WALL = [[[0, 0], [CONTAINER[0], 0]], [[CONTAINER[0], 0], list(CONTAINER)],
                [[0, 0.06], [0.04, 0.07]]]


@needs_lmp
@pytest.mark.parametrize("disks, ellipses, walls", [(DISKS, [], None), ([], ELLIPSES, None),
                                                    (DISKS, ELLIPSES, NO_LEFT_WALL)],
                         ids=["disks only", "ellipses only", "no left wall"])
def test_lammps_input_runs_for_other_beds(tmp_path, disks, ellipses, walls):
    make_final(tmp_path / "final.npz", disks=disks, ellipses=ellipses, walls=walls)
    paths = export_run(tmp_path, "lammps")
    assert ("packing.rigid" in [p.name for p in paths]) == bool(ellipses)
    screen = _lmp(paths[0].parent, "include in.packing.lammps\n", "-var", "nsteps", "20")
    n_atoms = len(disks) + 3 * len(ellipses)
    assert f"for 20 steps with {n_atoms} atoms" in screen


def test_lammps_material_comes_from_the_resolved_config(run_dir):
    """in.packing.lammps takes the run's laws (workbench.laws): the calibrated tsuji
    coefficient for the restitution, and walls with E_wall = 2 (1 - nu) Y* and k_t = 8 G*."""
    tree = {"gravity": [0.0, -3.5], "grains": [{"shape": "disk", "radius": 0.003}],
            "material": {"density": 2600, "young": 1.0e9, "poisson": 0.3, "restitution": 0.4,
                         "friction": 0.25}}
    wb_rundir.write_config(run_dir / "config.resolved.yaml", wb_preset.from_tree(tree, "<test>"))
    script = next(p for p in export_run(run_dir, "lammps") if p.suffix == ".lammps").read_text()
    c = lammps_damping_coefficient(0.4)
    y_star = physics.effective_young(1e9, 0.3, 1e9, 0.3)
    g_star = physics.effective_shear(1e9, 0.3, 1e9, 0.3)
    for line in ["variable E       equal 1000000000.0", "variable nu      equal 0.3",
                 "variable e       equal 0.4", "variable mu      equal 0.25",
                 "gravity 3.5 vector 0.0 -3.5 0",
                 f"pair_coeff      * * hertz/material 1000000000.0 {c!r} 0.3 tangential mindlin "
                 f"{8 * g_star!r} ",
                 f"wall/gran granular hertz/material {2 * (1 - 0.3) * y_star!r} {c!r} 0.3 "
                 f"tangential mindlin {8 * g_star!r} "]:
        assert line in script, line
    assert "placeholders" not in script and "NULL 1.0" not in script


def test_lammps_bad_config_value_is_named(run_dir):
    (run_dir / "config.resolved.yaml").write_text(
        "gravity: 9.81\nmaterial: {young: stiff, poisson: 0.3, restitution: 0.4, friction: 0.2}\n")
    with pytest.raises(ExportError, match=r"config\.resolved\.yaml: material\.young = 'stiff'"):
        export_run(run_dir, "lammps")


def test_lammps_walls_follow_the_runs_segments(tmp_path):
    make_final(tmp_path / "final.npz", walls=NO_LEFT_WALL)
    script = next(p for p in export_run(tmp_path, "lammps") if p.suffix == ".lammps").read_text()
    assert f"xplane NULL {CONTAINER[0]}" in script, "a right wall only"
    assert "yplane 0 NULL" in script, "the floor"
    assert "# 1 wall segments of the run off the box sides are not represented" in script


# --------------------------------------------------------------------------- LAMMPS deck
#
# The lammps-deck export writes the run's whole protocol for LAMMPS.  The end-to-end
# tests run the workbench on a small disk bed, export the deck, run it with the real lmp
# and compare packing fractions; the others check the LAMMPS quirks it corrects for and
# its refusals.

# 300 soft disks (Y = 6.5e6 Pa, r uniform in [1.5, 2.5] mm, polydisperse so that the
# bed does not crystallise) poured from a lattice into a 0.08 m wide box: the bed is
# ~0.058 m deep.  The window lies 4 grain diameters from the side walls, 3 above the
# floor and 4 below the free surface ("far from walls and free surface", as the paper's).
DECK_WINDOW = [0.016, 0.012, 0.048, 0.030]


def deck_tree(kind: str, **protocol) -> dict:
    """A small disk-bed preset tree for the deck tests (Mindlin friction: LAMMPS's own law)."""
    return {"name": f"deck_{kind}", "seed": 1, "gravity": 9.81,
            "container": {"width": 0.08, "height": 0.2},
            "material": {"density": 2600.0, "young": 6.5e6, "poisson": 0.25,
                         "restitution": 0.2, "friction": 0.3},
            "contact": {"tangential": "mindlin"},
            "grains": [{"shape": "disk", "count": 300, "radius": [0.0015, 0.0025],
                        "placement": "lattice"}],
            "protocol": {"kind": kind, **protocol},
            "stop": {"max_time": 0.5, "when_packed": False},
            "measure": {"every": 0.02, "window": DECK_WINDOW},
            "checkpoint": {"enabled": False}}


def config_only_run(path: Path, tree: dict) -> Path:
    """A run directory holding only the resolved preset (all the deck export needs)."""
    path.mkdir(parents=True, exist_ok=True)
    wb_rundir.write_config(path / "config.resolved.yaml", wb_preset.from_tree(tree, "<test>"))
    return path


def run_deck(deck_dir: Path, *args: str, timeout: float = 120) -> tuple[str, float]:
    """Run in.deck.lammps in its folder; its screen output and wall seconds."""
    start = time.perf_counter()
    done = subprocess.run([LMP, "-in", "in.deck.lammps", "-log", "none", "-echo", "none", *args],
                          cwd=deck_dir, capture_output=True, text=True, timeout=timeout)
    wall = time.perf_counter() - start
    assert done.returncode == 0 and "ERROR" not in done.stdout, done.stdout[-3000:] + done.stderr
    assert "WARNING" not in done.stdout, done.stdout[-3000:]
    return done.stdout, wall


def printed(screen: str, key: str, tail: str = "") -> float:
    """The value of the deck's last ``KEY value[tail]`` line."""
    return float(re.findall(rf"^{re.escape(key)} (\S+){re.escape(tail)}$", screen, re.M)[-1])


def test_tsuji_coefficient_inverts_lammps_polynomial():
    assert tsuji_polynomial(0.0) == TSUJI_POLYNOMIAL[0]
    for e in (0.9, 0.5, 0.2, 0.05, 0.02, 0.01):
        c = lammps_damping_coefficient(e)
        assert tsuji_polynomial(c) == pytest.approx(
            math.sqrt(5.0) * abs(physics.beta_of_restitution(e)), rel=1e-12)
    # the colleague's measurement: 0.0704 realises 0.2; e = 0.02 needs a coefficient < 0
    assert lammps_damping_coefficient(0.2) == pytest.approx(0.0704, abs=1e-3)
    assert lammps_damping_coefficient(0.02) == pytest.approx(-0.0867, abs=1e-3)
    assert lammps_tsuji_coefficient(0.0) == 1.0
    with pytest.raises(ExportError, match="beyond LAMMPS's tsuji polynomial"):
        lammps_tsuji_coefficient(100.0)


HEAD_ON = """\
units si
dimension 2
atom_style sphere
atom_modify map array
boundary f f p
comm_modify vel yes
region box block -0.02 0.02 -0.001 0.03 -0.005 0.005
create_box 1 box
create_atoms 1 single -0.003 0.01 0
create_atoms 1 single 0.003 0.01 0
create_atoms 1 single 0.012 0.0026 0
set atom * diameter 0.005
set atom * density 2600
velocity all set 0 0 0
set atom 1 vx 0.5
set atom 2 vx -0.5
set atom 3 vy -0.5
pair_style granular
pair_coeff * * hertz/material 6.5e6 ${c} 0.25 tangential mindlin NULL 1.0 0.5 damping tsuji ${lim}
neighbor 0.001 bin
fix 1 all nve/sphere
fix 2 all enforce2d
fix floor all wall/gran granular hertz/material $(6.5e6/1.25) ${c} 0.25 &
    tangential mindlin NULL 1.0 0.5 damping tsuji ${lim} yplane 0 NULL
timestep 1e-7
run 60000
print "PAIR $(vx[2]/0.5:%.6f) WALL $(vy[3]/0.5:%.6f)"
set atom 3 y 0.0026 vy -0.5
unfix floor
fix floor all wall/gran granular hertz/material $(6.5e6/1.25) ${c} 0.25 &
    tangential mindlin NULL 1.0 0.5 damping tsuji ${lim} yplane 0 NULL
run 60000
print "WALL2 $(vy[3]/0.5:%.6f)"
"""


@needs_lmp
@pytest.mark.parametrize("e, clip", [(0.2, False), (0.02, False), (0.3, True)])
def test_lammps_realises_the_restitution_the_deck_asks_for(tmp_path, e, clip):
    """Head-on disk-disk and disk-floor collisions with the deck's tsuji coefficient.

    The realised COR is e within 0.3 % (a time step of ~1/250 of the contact); a wall
    fix re-created before the second run (as the deck does before every run) realises
    it again (a wall fix kept across runs would not: LAMMPS re-converts its damping).
    """
    c = lammps_damping_coefficient(e, clip)
    screen = _lmp(tmp_path, HEAD_ON, "-var", "c", repr(c),
                  "-var", "lim", "limit_damping" if clip else "")
    pair, wall = (float(v) for v in re.findall(r"^PAIR (\S+) WALL (\S+)$", screen, re.M)[0])
    wall2 = float(re.findall(r"^WALL2 (\S+)$", screen, re.M)[0])
    assert pair == pytest.approx(e, rel=3e-3)
    assert wall == pytest.approx(e, rel=3e-3)
    assert wall2 == pytest.approx(e, rel=3e-3)


@needs_lmp
@pytest.mark.parametrize("kind, protocol", [
    ("pour", {}),
    ("ica", {"ica": {"restitution": 0.02, "release": {"time": 0.3}}}),
])
def test_lammps_deck_packs_as_the_workbench_does(tmp_path, ti_cpu, kind, protocol):
    """The workbench run and its exported deck: the same protocol, two realisations.

    Tolerances: the paper's centre rule counts whole grains, each 0.3-0.9 % of the
    window, so it moves in steps; shifting the window of one and the same packing by
    up to a grain radius changes it by sd 0.013-0.019 (measured on these beds), so
    two realisations of the same protocol agree to about 0.02 by that rule: we allow
    0.05 (below).  The clipped (exact) fraction has no such steps, but it scatters between
    realisations of one protocol: four workbench runs of this ica bed at dt x 1, 0.999,
    0.998, 0.997 gave 0.8201, 0.8265, 0.8169, 0.8258 (sd 0.0046), so two single
    realisations differ by sd ~0.0065: we allow 0.02 (3 sd).  Measured differences
    (LAMMPS 29 Sep 2021, this window, the deck stepping at the run's smallest dt per
    stage; paper's rule and exact), over several realisations of both sides: pour 0.0023
    and 0.0052, 0.019 and 0.0027; ica 0.0104 and 0.0038, 0.035 and 0.0019, 0.0062 and
    0.0163.
    """
    from workbench.run import Run
    run_dir = tmp_path / kind
    start = time.perf_counter()
    summary = Run(wb_preset.from_tree(deck_tree(kind, **protocol), "<test>"), run_dir).run()
    wb_wall = time.perf_counter() - start
    paths = export_run(run_dir, "lammps-deck")
    assert [p.name for p in paths] == ["deck.data", "in.deck.lammps"]
    deck = paths[-1].read_text()
    if kind == "ica":
        assert summary["release_time_s"] == pytest.approx(0.3, abs=0.021)
        assert "fix             coat all adapt 0 atom diameter v_coat_scale scale yes mass no " \
               "reset yes" in deck
        assert "variable t_release index 0.3   # release time: protocol.ica.release.time" in deck
    screen, lmp_wall = run_deck(paths[0].parent)
    phi, phi_exact = printed(screen, "PACKING_FRACTION"), printed(screen, "PACKING_FRACTION_EXACT")
    print(f"{kind}: workbench {wb_wall:.1f} s phi_paper {summary['packing_fraction_paper']:.4f} "
          f"exact {summary['packing_fraction']:.4f}; LAMMPS {lmp_wall:.1f} s phi_paper "
          f"{phi:.4f} exact {phi_exact:.4f}")
    # (0.05: up to 2.6 sd of the centre rule's window scatter; one ica realisation gave
    # 0.8360 / 0.8012 by the centre rule while the exact fractions agreed to 0.0019)
    assert phi == pytest.approx(summary["packing_fraction_paper"], abs=0.05)
    assert phi_exact == pytest.approx(summary["packing_fraction"], abs=0.02)
    if kind == "ica":
        assert printed(screen, "RELEASE at t =", " s") == pytest.approx(0.3, abs=1e-4)
    # the end state: every atom has its real radius and stays in the box
    atoms = _dump_rows(paths[0].parent / "final.dump")
    assert atoms.shape[0] == summary["n_elements"]
    assert np.allclose(math.pi * atoms[:, 7] ** 2, atoms[:, 8], rtol=1e-12), "radius is real"
    assert np.all((atoms[:, 3] > 0) & (atoms[:, 3] < 0.08) & (atoms[:, 4] > 0))


@needs_lmp
def test_lammps_deck_ramps_gravity_for_saa(tmp_path):
    """SAA: fix gravity follows v_ramp = k0 + (1 - k0) t / T, then 1 (checked at t_end)."""
    tree = deck_tree("saa", saa={"variant": "gravity", "gravity_factor": 5.0, "ramp_time": 0.3})
    out = export_run(config_only_run(tmp_path / "saa", tree), "lammps-deck")[0].parent
    deck = (out / "in.deck.lammps").read_text()
    assert "variable ramp    equal (time<0.3)*(5.0+(-4.0)*time/0.3)+(time>=0.3)" in deck
    assert "fix             weight single gravity v_g_mag vector 0.0 -9.81 0" in deck
    screen, _ = run_deck(out, "-var", "t_end", "0.06")
    header = next(line.split() for line in screen.splitlines() if line.startswith("Step Time"))
    last = [line.split() for line in screen.splitlines()
            if re.match(r"^\s+\d+ ", line) and len(line.split()) == len(header)][-1]
    t, ramp = float(last[header.index("Time")]), float(last[header.index("v_ramp")])
    assert t == pytest.approx(0.06, abs=1e-4)
    assert ramp == pytest.approx(5.0 - 4.0 * t / 0.3, rel=1e-9)


@needs_lmp
@pytest.mark.parametrize("removal", ["instant", "shrink"])
def test_lammps_deck_runs_ica_on_ellipses(tmp_path, removal):
    """ICA on 40 five-element ellipses (rigid/small) through both stages, shortened."""
    tree = wb_preset.read_tree(Path(__file__).parents[1] / "presets" / "tiny_ica.yaml")
    tree["protocol"]["ica"]["removal"] = removal
    tree["protocol"]["ica"]["shrink_time"] = 0.005
    paths = export_run(config_only_run(tmp_path / "ell", tree), "lammps-deck")
    assert [p.name for p in paths] == ["deck.data", "deck.rigid", "in.deck.lammps"]
    deck = paths[-1].read_text()
    assert "release time: protocol.ica.release.max_time" in deck
    assert "rigid/small molecule infile deck.rigid gravity weight" in deck
    screen, _ = run_deck(paths[0].parent, "-var", "t_release", "0.004", "-var", "t_end", "0.012")
    assert printed(screen, "RELEASE at t =", " s") == pytest.approx(0.004, abs=1e-5)
    assert ("STAGE shrinking" in screen) == (removal == "shrink")
    phi = printed(screen, "PACKING_FRACTION")
    assert 0.5 < phi < 0.9
    dump = _dump_rows(paths[0].parent / "final.dump")     # id mol type x y vx vy radius d_parea
    radii = dump[:, 7]
    assert radii.max() <= 0.0015 * (1 + 1e-12), "coats are off at the end"
    # The printed fraction is the paper's centre rule in the run's window, re-derived from the
    # atoms LAMMPS wrote: the whole area pi a b of every grain whose host atom (the one that
    # carries the grain's area) lies in [x0, x1) x [y0, y1). The window: tiny_ica's box (W = 0.06 m)
    # has no square 3 grain sizes (3 x 2a) clear of walls and surface, so it is the whole expected
    # bed, D = 40 pi a b / (W x 0.82) deep.
    window = re.findall(r"^variable win_area equal (\S+) +# window \[(\S+), (\S+)\) x \[(\S+), (\S+)\), m$",
                        deck, re.M)
    assert len(window) == 1, "the deck states its window once"
    area, x0, x1, y0, y1 = (float(v) for v in window[0])
    a, b = tree["grains"][0]["semi_axes"]
    depth = 40 * math.pi * a * b / (0.06 * 0.82)
    assert [x0, x1, y0, y1] == pytest.approx([0.0, 0.06, 0.0, depth], rel=1e-12, abs=1e-15)
    assert area == pytest.approx(0.06 * depth, rel=1e-12)
    host = dump[:, 8] > 0.0
    assert sorted(dump[host, 1]) == list(range(1, 41)), "one host atom per grain (molecule)"
    assert np.allclose(dump[host, 8], math.pi * a * b, rtol=1e-12, atol=0.0), "a host carries pi a b"
    x, y = dump[host, 3], dump[host, 4]
    inside = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
    assert 0 < inside.sum() < 40, "the check needs grains on both sides of the window's top"
    want = float(np.sum(dump[host, 8][inside])) / area
    assert phi == pytest.approx(want, abs=1e-9), \
        f"PACKING_FRACTION {phi:.10f}, expected {want:.10f} ({inside.sum()} of 40 grains centred in the window)"


def test_lammps_deck_refuses_what_it_cannot_reproduce(tmp_path):
    with pytest.raises(ExportError, match="config.resolved.yaml: no such file"):
        export_run(tmp_path / "empty", "lammps-deck")
    for name, change, message in [
            ("kk", {"contact": {"damping": "kuwabara_kono", "tangential": "mindlin"}},
             "contact.damping = 'kuwabara_kono'"),
            ("stiff", {"protocol": {"kind": "saa", "saa": {"variant": "stiffness",
                                                           "young_start": 1e6}}},
             "protocol.saa.variant = 'stiffness'"),
            ("hopper", {"container": {"width": 0.08, "height": 0.2,
                                      "segments": [[0.0, 0.1, 0.03, 0.08]]}},
             "container.segments"),
            ("live", {"schedule": [{"t": 0.1, "action": "gravity_factor", "value": 2.0}]}, "schedule")]:
        run_dir = config_only_run(tmp_path / name, {**deck_tree("pour"), **change})
        with pytest.raises(ExportError, match=re.escape(message)):
            export_run(run_dir, "lammps-deck")


def test_lammps_deck_release_time_fallbacks(tmp_path):
    """release.time, else the run's own release (summary.json), else max_time, else half."""
    tree = deck_tree("ica", ica={"release": {"max_time": 0.25}})
    run_dir = config_only_run(tmp_path / "r", tree)
    deck = export_run(run_dir, "lammps-deck")[-1].read_text()
    assert "variable t_release index 0.25   # release time: protocol.ica.release.max_time" in deck
    (run_dir / "summary.json").write_text('{"release_time_s": 0.18}')
    deck = export_run(run_dir, "lammps-deck")[-1].read_text()
    assert "variable t_release index 0.18   # release time: the run's own release" in deck
    (run_dir / "summary.json").unlink()
    run_dir = config_only_run(tmp_path / "h", deck_tree("ica"))
    deck = export_run(run_dir, "lammps-deck")[-1].read_text()
    assert "variable t_release index 0.25   # release time: half of stop.max_time" in deck
