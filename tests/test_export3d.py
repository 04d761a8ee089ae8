"""Exports of a 3-D packing: CSV (read back by NumPy), VTK XML (read back by VTK's own reader), LAMMPS
(read back and run by the real ``lmp``) and LIGGGHTS templates.

The packings are synthetic and made here: spheres on a lattice in an open box of five
planes, and spheres beside prolate 5-sphere clumps (workbench.shapes3d.make_prolate) with
uniformly random orientations in a cylinder on a floor; element positions are x_c + q d q*,
rotated here by the quaternion product, apart from the code's rotation matrices.
"""
from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from vtkmodules.vtkCommonDataModel import VTK_VERTEX

from helpers import read_vtp
from workbench.exports import ExportError, export_run, load_final3d, load_packing
from workbench.shapes3d import make_prolate, make_sphere

RHO = 2500.0                      # kg/m^3
PROLATE = (3e-3, 1e-3, 5)         # a, b (m), elements
G = 9.81                          # m/s^2, the placeholder preset's gravity
LMP, LIGGGHTS = shutil.which("lmp"), shutil.which("liggghts")
needs_lmp = pytest.mark.skipif(LMP is None, reason="LAMMPS (lmp) is not on PATH")


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q (0, v) q* by the Hamilton product, for rows q (n, 4) = (w, x, y, z) and v (n, 3)."""
    w, u = q[:, :1], q[:, 1:]
    return (w * w - np.sum(u * u, axis=1, keepdims=True)) * v + 2 * np.sum(u * v, axis=1, keepdims=True) * u \
        + 2 * w * np.cross(u, v)


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """Uniform random unit quaternions (Shoemake 1992, Graphics Gems III)."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1 - u1), np.sqrt(u1)
    q = np.column_stack([a * np.sin(2 * np.pi * u2), a * np.cos(2 * np.pi * u2),
                         b * np.sin(2 * np.pi * u3), b * np.cos(2 * np.pi * u3)])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def plane(p, u) -> list[float]:
    return [0.0, *p, *u, 0.0]


def make_final3d(path: Path, shapes: list, centres, walls, seed: int = 1, still: bool = False) -> dict:
    """A consistent 3-D final.npz at ``path`` of grains ``shapes`` (GrainShape3D) at ``centres``."""
    rng = np.random.default_rng(seed)
    n = len(shapes)
    q = random_quaternions(rng, n)
    v = np.zeros((n, 3)) if still else rng.uniform(-0.05, 0.05, (n, 3))
    w = np.zeros((n, 3)) if still else rng.uniform(-3.0, 3.0, (n, 3))
    counts = np.array([s.n_elements for s in shapes])
    end = np.cumsum(counts)
    owner = np.repeat(np.arange(n), counts)
    offset = np.concatenate([s.offsets for s in shapes])
    centres = np.asarray(centres, float)
    arrays = dict(
        cluster_position=centres, cluster_orientation=q, cluster_velocity=v, cluster_omega=w,
        cluster_mass=np.array([s.mass for s in shapes]), cluster_inertia=np.array([s.inertia for s in shapes]),
        cluster_start=end - counts, cluster_end=end,
        element_position=centres[owner] + quat_rotate(q[owner], offset),
        element_radius=np.concatenate([s.radii for s in shapes]), element_cluster=owner,
        element_offset=offset, element_coat=np.linspace(0.0, 2e-5, int(end[-1])),
        walls=np.array(walls, float), t=np.array(0.75), density=np.array(RHO))
    np.savez(path, **arrays)
    return arrays


BOX = (0.03, 0.024)               # the open box's x and y extents, m
BOX_WALLS = [plane((0, 0, 0), (1, 0, 0)), plane((BOX[0], 0, 0), (-1, 0, 0)), plane((0, 0, 0), (0, 1, 0)),
             plane((0, BOX[1], 0), (0, -1, 0)), plane((0, 0, 0), (0, 0, 1))]


def lattice_bed(path: Path) -> dict:
    """18 spheres, radii 1.5-2.5 mm, on a 3 x 3 x 2 lattice of pitch 7 mm in the open box."""
    radii = np.linspace(1.5e-3, 2.5e-3, 18)
    grid = np.stack(np.meshgrid(np.arange(3), np.arange(3), np.arange(2), indexing="ij"), -1).reshape(-1, 3)
    centres = 4e-3 + 7e-3 * grid * [1.0, 0.8, 1.0]
    return make_final3d(path, [make_sphere(r, RHO) for r in radii], centres, BOX_WALLS)


CYLINDER = 0.02                   # m, the cylinder container's radius


def clump_bed(path: Path, axis=(0.0, 0.0), still: bool = False) -> dict:
    """Four prolate 5-sphere clumps and four 1.2 mm spheres in a cylinder about the vertical axis
    through ``axis`` (x, y) on the floor z = 0, 8 mm apart on a ring, 5 and 12 mm up."""
    a, b, k = PROLATE
    shapes = [make_prolate(a, b, RHO, n_elements=k) for _ in range(4)] + [make_sphere(1.2e-3, RHO)] * 4
    angle = np.pi / 4 * np.arange(8)
    centres = np.column_stack([axis[0] + 8e-3 * np.cos(angle), axis[1] + 8e-3 * np.sin(angle),
                               np.where(np.arange(8) % 2 == 0, 5e-3, 12e-3)])
    walls = [[1.0, *axis, 0.0, 0.0, 0.0, 1.0, CYLINDER], plane((0, 0, 0), (0, 0, 1))]
    return make_final3d(path, shapes, centres, walls, seed=7, still=still)


def analytic_mass(final: dict) -> float:
    """rho 4/3 pi r^3 for every sphere grain, rho 4/3 pi a b^2 for every prolate one (the target shape)."""
    a, b, _ = PROLATE
    single = final["cluster_end"] - final["cluster_start"] == 1
    r = final["element_radius"][final["cluster_start"][single]]
    return float(RHO * 4 / 3 * math.pi * (np.sum(r ** 3) + np.count_nonzero(~single) * a * b * b))


@pytest.fixture
def lattice(tmp_path) -> dict:
    return lattice_bed(tmp_path / "final.npz")


@pytest.fixture
def clumps(tmp_path) -> dict:
    return clump_bed(tmp_path / "final.npz")


# --------------------------------------------------------------------------- reading final.npz

def test_a_3d_final_is_read_whole_and_bad_rows_are_named(tmp_path, clumps):
    loaded = load_packing(tmp_path / "final.npz")
    assert list(loaded) == list(clumps) and all(np.array_equal(loaded[k], clumps[k]) for k in clumps)
    bad = tmp_path / "bad"
    bad.mkdir()
    for change, message in [
            ({"cluster_orientation": clumps["cluster_orientation"] * [[1.0]] * 1.001},
             r"cluster_orientation\[0\] has norm 1.001.*unit quaternion"),
            ({"walls": np.array([[2.0, 0, 0, 0, 0, 0, 1, 0]])}, r"walls\[0\] kind = 2.0: allowed are 0 \(plane\), "
                                                                  r"1 \(cylinder\)"),
            ({"walls": np.array([[0.0, 0, 0, 0, 0, 0, 2, 0]])}, r"walls\[0\] direction .* not a unit vector"),
            ({"walls": np.array([[1.0, 0, 0, 0, 0, 0, 1, 0]])}, r"walls\[0\] is a cylinder of radius 0.0"),
            ({"cluster_inertia": clumps["cluster_inertia"][:, :2]}, r"cluster_inertia has shape \(8, 2\), "
                                                                    r"expected \(8, 3\)")]:
        np.savez(bad / "final.npz", **{**clumps, **change})
        with pytest.raises(ExportError, match=message) as info:
            export_run(bad, "csv")
        assert str(bad / "final.npz") in str(info.value) and "\n" not in str(info.value)
    np.savez(bad / "final.npz", **{k: v for k, v in clumps.items() if k != "element_offset"})
    with pytest.raises(ExportError, match="missing arrays element_offset"):
        load_final3d(bad / "final.npz")


# --------------------------------------------------------------------------- CSV

def _csv(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True, dtype=None, encoding="utf-8")


def test_csv3d_round_trips_exactly(tmp_path, clumps):
    paths = export_run(tmp_path, "csv")
    assert [p.name for p in paths] == ["clusters.csv", "elements.csv"]
    c = _csv(paths[0])
    n = len(clumps["cluster_mass"])
    assert c["id"].tolist() == list(range(n)) and c["elements"].tolist() == [5] * 4 + [1] * 4
    for cols, key in [(("x", "y", "z"), "cluster_position"), (("qw", "qx", "qy", "qz"), "cluster_orientation"),
                      (("vx", "vy", "vz"), "cluster_velocity"), (("omega_x", "omega_y", "omega_z"), "cluster_omega"),
                      (("mass",), "cluster_mass"), (("i1", "i2", "i3"), "cluster_inertia")]:
        assert np.array_equal(np.column_stack([c[k] for k in cols]).squeeze(), clumps[key]), cols
    major = np.column_stack([c["major_x"], c["major_y"], c["major_z"]])
    e_x = quat_rotate(clumps["cluster_orientation"], np.tile([1.0, 0.0, 0.0], (n, 1)))
    np.testing.assert_allclose(major, e_x, rtol=0, atol=1e-15)
    # a clump's major axis runs through its end spheres
    ends = clumps["element_position"][clumps["cluster_start"][:4] + 4] - clumps["element_position"][clumps["cluster_start"][:4]]
    np.testing.assert_allclose(np.abs(np.sum(major[:4] * ends, axis=1)), np.linalg.norm(ends, axis=1), rtol=1e-12)
    e = _csv(paths[1])
    assert e["cluster"].tolist() == clumps["element_cluster"].tolist()
    for cols, key in [(("x", "y", "z"), "element_position"), (("radius",), "element_radius"),
                      (("coat",), "element_coat"), (("offset_x", "offset_y", "offset_z"), "element_offset")]:
        assert np.array_equal(np.column_stack([e[k] for k in cols]).squeeze(), clumps[key]), cols
    # element velocity as a point of the rigid grain: v + omega x (x_e - x_c)
    owner = clumps["element_cluster"]
    want = clumps["cluster_velocity"][owner] + np.cross(clumps["cluster_omega"][owner],
                                                        clumps["element_position"] - clumps["cluster_position"][owner])
    np.testing.assert_allclose(np.column_stack([e["vx"], e["vy"], e["vz"]]), want, rtol=0, atol=1e-16)


# --------------------------------------------------------------------------- VTK

def test_vtk3d_points_radii_orientations_and_walls(tmp_path, clumps):
    paths = export_run(tmp_path, "vtk")
    assert [p.name for p in paths] == ["packing.vtp", "clusters.vtp", "walls.vtp"]
    m, n = len(clumps["element_radius"]), len(clumps["cluster_mass"])
    owner = clumps["element_cluster"]
    vtp = read_vtp(paths[0])
    assert vtp.field_data["TIME"].tolist() == [0.75]
    assert np.array_equal(vtp.field_data["WALLS"], clumps["walls"])
    assert vtp.cell_types == [VTK_VERTEX] * m and vtp.cell_points == [[k] for k in range(m)]
    a = vtp.point_data
    assert list(a) == ["radius", "diameter", "coat", "cluster_id", "velocity", "orientation", "director"]
    assert vtp.poly.GetPointData().GetVectors().GetName() == "velocity"
    assert np.array_equal(vtp.points, clumps["element_position"])
    assert np.array_equal(a["radius"], clumps["element_radius"]) and np.array_equal(a["diameter"], 2 * a["radius"])
    assert np.array_equal(a["cluster_id"], owner) and np.array_equal(a["coat"], clumps["element_coat"])
    assert np.array_equal(a["orientation"], clumps["cluster_orientation"][owner])
    e_x = quat_rotate(clumps["cluster_orientation"], np.tile([1.0, 0.0, 0.0], (n, 1)))
    np.testing.assert_allclose(a["director"], e_x[owner], rtol=0, atol=1e-15)

    vtp = read_vtp(paths[1])
    a = vtp.point_data
    assert list(a) == ["orientation", "director", "velocity", "omega", "mass", "inertia", "elements"]
    assert np.array_equal(vtp.points, clumps["cluster_position"])
    for name, key in [("orientation", "cluster_orientation"), ("velocity", "cluster_velocity"),
                      ("omega", "cluster_omega"), ("mass", "cluster_mass"), ("inertia", "cluster_inertia")]:
        assert np.array_equal(a[name], clumps[key]), name
    assert a["elements"].tolist() == [5] * 4 + [1] * 4

    vtp = read_vtp(paths[2])
    assert np.array_equal(vtp.points, clumps["walls"][:, 1:4])
    assert vtp.point_data["kind"].tolist() == [1, 0]
    assert np.array_equal(vtp.point_data["direction"], clumps["walls"][:, 4:7])
    assert vtp.point_data["radius"].tolist() == [CYLINDER, 0.0]


# --------------------------------------------------------------------------- LAMMPS

READ_BACK = """\
units si
dimension 3
atom_style sphere
atom_modify map array
boundary f f fm
fix mol all property/atom mol ghost yes
read_data packing.data fix mol NULL Molecules
run 0
print "MASS $(mass(all):%.17g)"
write_dump all custom atoms.dump id type mol mass radius x y z vx vy vz omegax omegay omegaz &
    modify sort id format float %.17g
"""

# in.packing.lammps for ${nsteps} steps, then the rigid bodies and the atoms.
AFTER_RUN = """\
include in.packing.lammps
print "TIME $(time:%.17g)"
dump atoms all custom 1 atoms.dump id x y z vx vy vz
dump_modify atoms sort id format float %.17g
"""
BODIES = """\
compute bodies all rigid/local move_rigid mol mass x y z vx vy vz inertiax inertiay inertiaz &
    quatw quati quatj quatk omegax omegay omegaz
dump bodies all local 1 bodies.dump c_bodies[*]
dump_modify bodies format float %.17g
"""


def _lmp(cwd: Path, script: str, *args: str, warnings: bool = False) -> str:
    """LAMMPS run serially on ``script`` in ``cwd``: its screen output; fails on an error, and on a
    warning unless ``warnings`` (READ_BACK has no pair style: LAMMPS warns of its zero cutoff)."""
    (cwd / "in.test").write_text(script)
    done = subprocess.run([LMP, "-in", "in.test", "-log", "none", "-echo", "none", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "ERROR" not in done.stdout, done.stdout[-3000:] + done.stderr
    assert warnings or "WARNING" not in done.stdout, done.stdout[-3000:]
    return done.stdout


def _rows(path: Path) -> np.ndarray:
    """The rows after the last 'ITEM: ATOMS'/'ITEM: ENTRIES' line of a LAMMPS text dump."""
    text = path.read_text().splitlines()
    start = max(i for i, line in enumerate(text) if line.startswith(("ITEM: ATOMS", "ITEM: ENTRIES")))
    return np.array([line.split() for line in text[start + 1:]], dtype=float).reshape(-1, len(text[start].split()) - 2)


@needs_lmp
@pytest.mark.parametrize("bed", ["lattice", "clumps"])
def test_lammps_reads_the_data_file_back(tmp_path, bed):
    final = (lattice_bed if bed == "lattice" else clump_bed)(tmp_path / "final.npz")
    paths = export_run(tmp_path, "lammps")
    assert [p.name for p in paths] == (["packing.data", "in.packing.lammps"] if bed == "lattice" else
                                       ["packing.data", "packing.rigid", "in.packing.lammps"])
    # the box: the container the wall rows bound (the open box's planes; the cylinder's x, y extent and
    # its floor) and the grains' top, r_max wider on every side
    r_max = float(final["element_radius"].max())
    container = ([[0.0, BOX[0]], [0.0, BOX[1]]] if bed == "lattice" else [[-CYLINDER, CYLINDER]] * 2)
    top = float(np.max(final["element_position"][:, 2] + final["element_radius"]))
    want = np.array([*container, [0.0, top]]) + [-r_max, r_max]
    box = re.findall(r"^(\S+) (\S+) ([xyz])lo [xyz]hi$", paths[0].read_text(), re.M)
    assert [b[2] for b in box] == ["x", "y", "z"]
    np.testing.assert_allclose([[float(b[0]), float(b[1])] for b in box], want, rtol=1e-15, atol=1e-18)
    screen = _lmp(paths[0].parent, READ_BACK, warnings=True)
    m = len(final["element_radius"])
    atoms = _rows(paths[0].parent / "atoms.dump")
    owner = final["element_cluster"]
    assert atoms.shape == (m, 14), "one atom per element"
    single = (final["cluster_end"] - final["cluster_start"] == 1)[owner]
    assert np.array_equal(atoms[:, 1], np.where(single, 1, 2)), "type 1 spheres, 2 clump elements"
    assert np.array_equal(atoms[:, 2], owner + 1), "molecule ID = grain + 1"
    np.testing.assert_allclose(atoms[:, 4], final["element_radius"], rtol=1e-15)
    np.testing.assert_allclose(atoms[:, 5:8], final["element_position"], rtol=1e-15)
    mass = analytic_mass(final)
    assert float(re.findall(r"^MASS (\S+)$", screen, re.M)[0]) == pytest.approx(mass, rel=1e-13)
    np.testing.assert_allclose(np.bincount(owner, weights=atoms[:, 3]), final["cluster_mass"], rtol=1e-13)
    arm = final["element_position"] - final["cluster_position"][owner]
    v = final["cluster_velocity"][owner] + np.cross(final["cluster_omega"][owner], arm)
    np.testing.assert_allclose(atoms[:, 8:11], v, rtol=0, atol=1e-15)
    np.testing.assert_allclose(atoms[:, 11:14], final["cluster_omega"][owner], rtol=0, atol=1e-14)


@needs_lmp
def test_lammps_rigid_bodies_carry_the_clumps_mass_inertia_and_motion(tmp_path, clumps):
    out = export_run(tmp_path, "lammps")[0].parent
    screen = _lmp(out, AFTER_RUN + BODIES + "run 0\n", "-var", "nsteps", "0")
    assert "4 rigid bodies with 20 atoms" in screen
    bodies = _rows(out / "bodies.dump")   # mol mass x y z vx vy vz I1 I2 I3 qw qi qj qk wx wy wz
    bodies = bodies[np.argsort(bodies[:, 0])]
    assert bodies[:, 0].tolist() == [1, 2, 3, 4]
    a, b, k = PROLATE
    shape = make_prolate(a, b, RHO, n_elements=k)
    np.testing.assert_allclose(bodies[:, 1], RHO * 4 / 3 * math.pi * a * b * b, rtol=1e-13)
    np.testing.assert_allclose(bodies[:, 2:5], clumps["cluster_position"][:4], rtol=0, atol=1e-17)
    np.testing.assert_allclose(bodies[:, 5:8], clumps["cluster_velocity"][:4], rtol=0, atol=1e-15)
    # the spheroid's principal moments m/5 (2 b^2, a^2 + b^2, a^2 + b^2), shapes3d's, not the spheres' sum
    m = shape.mass
    want = np.sort(m / 5 * np.array([2 * b * b, a * a + b * b, a * a + b * b]))
    np.testing.assert_allclose(np.sort(shape.inertia), want, rtol=1e-14)
    np.testing.assert_allclose(np.sort(bodies[:, 8:11], axis=1), np.tile(want, (4, 1)), rtol=1e-9)
    np.testing.assert_allclose(bodies[:, 15:18], clumps["cluster_omega"][:4], rtol=1e-9, atol=1e-12)
    # LAMMPS's body axis of least inertia is the clump's major axis
    for moments, q, major in zip(bodies[:, 8:11], bodies[:, 11:15],
                                 quat_rotate(clumps["cluster_orientation"][:4], np.tile([1.0, 0, 0], (4, 1)))):
        axis = quat_rotate(q[None], np.eye(3)[np.argmin(moments)][None])[0]
        assert abs(axis @ major) == pytest.approx(1.0, abs=1e-12)
    atoms = _rows(out / "atoms.dump")
    np.testing.assert_allclose(atoms[:, 1:4], clumps["element_position"], rtol=0, atol=1e-16)


@needs_lmp
@pytest.mark.parametrize("bed", ["lattice", "clumps", "off-axis cylinder"])
def test_lammps_input_runs_and_grains_fall_freely(tmp_path, bed):
    """50 steps from rest, nothing touching: v = -g t for every sphere; a body's velocity lags by
    g dt / 2 (LAMMPS 29 Sep 2021 leaves gravity out of its first half-step, as in 2-D)."""
    final = (lattice_bed(tmp_path / "final.npz") if bed == "lattice" else
             clump_bed(tmp_path / "final.npz", axis=(0.01, -0.005) if bed != "clumps" else (0.0, 0.0), still=True))
    out = export_run(tmp_path, "lammps")[0].parent
    script = (out / "in.packing.lammps").read_text()
    if bed == "lattice":
        assert script.count("xplane") == 2 and script.count("yplane") == 2 and "zplane 0.0 NULL" in script
    else:
        assert ("zcylinder 0.02" in script) == (bed == "clumps")
        assert ("region          wall_0 cylinder z 0.01 -0.005 0.02 INF INF side in" in script) == (bed != "clumps")
    steps = 50
    screen = _lmp(out, AFTER_RUN + ("" if bed == "lattice" else BODIES) + "run 0\n", "-var", "nsteps", str(steps))
    t = float(screen.split("TIME ")[-1].split()[0])
    dt = t / steps
    assert 0 < dt < 1e-6, "0.2 x the Rayleigh time of a 1.2 mm glass element is ~2.6e-7 s"
    single = final["cluster_end"] - final["cluster_start"] == 1
    atoms = _rows(out / "atoms.dump")
    first = final["cluster_start"][single]
    fall = final["cluster_velocity"][single] + [0.0, 0.0, -G * t]
    np.testing.assert_allclose(atoms[first, 4:7], fall, rtol=0, atol=1e-12)
    if bed != "lattice":
        bodies = _rows(out / "bodies.dump")
        np.testing.assert_allclose(bodies[:, 5:8], [[0.0, 0.0, -G * t + G * dt / 2]] * 4, rtol=0, atol=1e-3 * G * dt)


def test_lammps_input_says_which_wall_it_cannot_represent(tmp_path):
    """A cylinder about a tilted axis has no LAMMPS wall: the script says so, the other walls stay."""
    tilted = [1.0, 0, 0, 0, 0.0, 0.6, 0.8, CYLINDER]
    make_final3d(tmp_path / "final.npz", [make_sphere(1.2e-3, RHO)], [(0.0, 0.0, 0.005)],
                 [tilted, plane((0, 0, 0), (0, 0, 1))])
    script = next(p for p in export_run(tmp_path, "lammps") if p.suffix == ".lammps").read_text()
    assert "# walls[0]: a cylinder about a tilted axis, not represented\n" in script
    assert "wall_0" not in script and "fix             wall_1 all wall/gran granular" in script
    assert script.count("wall/gran") == 1


# --------------------------------------------------------------------------- LIGGGHTS templates

def test_liggghts_templates_hold_each_shape_in_its_body_frame(tmp_path, clumps):
    paths = export_run(tmp_path, "liggghts")
    assert [p.name for p in paths] == ["clump1.multisphere", "in.templates.liggghts"]
    a, b, k = PROLATE
    shape = make_prolate(a, b, RHO, n_elements=k)
    spheres = np.loadtxt(paths[0], comments="#")
    assert np.array_equal(spheres[:, :3], shape.offsets) and np.array_equal(spheres[:, 3], shape.radii)
    script = paths[1].read_text()
    fixes = re.findall(r"^fix +(\S+) all (\S+) (\d+) (.*)$", script, re.M)
    assert [f[:2] for f in fixes] == [("tpl1", "particletemplate/multisphere"), ("tpl2", "particletemplate/sphere"),
                                      ("pdd", "particledistribution/discrete")]
    seeds = [int(f[2]) for f in fixes]
    assert len(set(seeds)) == 3 and all(s > 10000 and all(s % d for d in range(2, int(s ** 0.5) + 1)) for s in seeds)
    ms = fixes[0][3].split()
    assert ms[ms.index("nspheres") + 1] == "5" and ms[ms.index("file") + 1] == "clump1.multisphere"
    assert float(ms[ms.index("mass") + 1]) == shape.mass
    tensor = [float(v) for v in ms[ms.index("inertia_tensor") + 1:ms.index("inertia_tensor") + 7]]
    assert tensor == [shape.inertia[0], 0, 0, shape.inertia[1], 0, shape.inertia[2]], "Ixx Ixy Ixz Iyy Iyz Izz"
    assert "use_density" in ms and float(ms[ms.index("constant") + 1]) == RHO
    assert fixes[1][3].endswith("radius constant 0.0012")
    dist = fixes[2][3].split()
    m_sphere = RHO * 4 / 3 * math.pi * 1.2e-3 ** 3
    assert dist[0] == "2" and dist[1] == "tpl1" and dist[3] == "tpl2"
    assert float(dist[2]) == pytest.approx(shape.mass / (shape.mass + m_sphere), rel=1e-12), "mass fractions"
    assert float(dist[2]) + float(dist[4]) == pytest.approx(1.0, abs=1e-15)


def test_liggghts_templates_of_a_polydisperse_bed_are_one_per_size(tmp_path, lattice):
    """18 sphere radii: 18 sphere templates, their fractions the spheres' mass fractions (r^3 / sum r^3)."""
    paths = export_run(tmp_path, "liggghts")
    assert [p.name for p in paths] == ["in.templates.liggghts"]
    script = paths[0].read_text()
    radii = [float(v) for v in re.findall(r"particletemplate/sphere \d+ .* radius constant (\S+)$", script, re.M)]
    assert radii == lattice["element_radius"].tolist()
    dist = re.findall(r"particledistribution/discrete \d+ 18 (.*)$", script, re.M)[0].split()
    assert dist[0::2] == [f"tpl{k}" for k in range(1, 19)]
    r3 = lattice["element_radius"] ** 3
    np.testing.assert_allclose([float(f) for f in dist[1::2]], r3 / r3.sum(), rtol=1e-13)


def test_liggghts_export_of_a_2d_run_is_one_clear_error(tmp_path):
    from test_export import make_final
    make_final(tmp_path / "final.npz")
    with pytest.raises(ExportError, match=r"final.npz: the liggghts export writes the multisphere templates of a "
                                          r"3-D packing; this run is 2-D"):
        export_run(tmp_path, "liggghts")


# a sphere 0.05 mm from one wall, moving at 0.2 m/s along its inward normal n (outward: -n)
BOUNCE_WALLS = {
    "zcylinder": ([1.0, 0, 0, 0, 0, 0, 1, CYLINDER], (CYLINDER - 1.25e-3, 0.0, 0.01), (1.0, 0.0, 0.0)),
    "region cylinder": ([1.0, 0.01, -0.005, 0, 0, 0, 1, CYLINDER],
                        (0.01, -0.005 + CYLINDER - 1.25e-3, 0.01), (0.0, 1.0, 0.0)),
    "xplane": (plane((0.03, 0, 0), (-1, 0, 0)), (0.03 - 1.25e-3, 0.01, 0.01), (1.0, 0.0, 0.0)),
    "tilted plane": (plane((0, 0, 0.005), (0.0, 0.6, 0.8)), (0.0, 0.6 * 1.25e-3, 0.005 + 0.8 * 1.25e-3),
                     (0.0, -0.6, -0.8)),
}


@needs_lmp
@pytest.mark.parametrize("wall", list(BOUNCE_WALLS))
def test_lammps_walls_bounce_a_sphere_with_the_wall_restitution(tmp_path, wall):
    """Each wall row becomes a LAMMPS wall on its side: a 1.2 mm sphere sent at it, without gravity,
    comes back along the normal at e x its speed (the run's wall law, config.resolved.yaml's e = 0.3,
    realised by the calibrated tsuji coefficient: at the rule's step LAMMPS 29 Sep 2021 gives 0.2953
    on the planes and 0.2967 on the cylinders, at a tenth of it 0.2996 on all four: we allow 2 %),
    with no tangential speed."""
    from workbench import preset, rundir
    from workbench.laws import contact_laws
    row, centre, towards = BOUNCE_WALLS[wall]
    tree = {"gravity": [0.0, 0.0], "grains": [{"shape": "disk", "radius": 1.2e-3}],
            "material": {"density": RHO, "young": 6.5e10, "poisson": 0.25, "restitution": 0.3, "friction": 0.5}}
    p = preset.from_tree(tree, "<test>")
    rundir.write_config(tmp_path / "config.resolved.yaml", p)
    final = make_final3d(tmp_path / "final.npz", [make_sphere(1.2e-3, RHO)], [centre], [row], still=True)
    final["cluster_velocity"] = 0.2 * np.array(towards)[None]
    np.savez(tmp_path / "final.npz", **final)
    out = export_run(tmp_path, "lammps")[0].parent
    script = (out / "in.packing.lammps").read_text()
    assert ("wall/gran/region" in script) == wall.startswith(("region", "tilted")) and "gravity" not in script
    e = contact_laws(p.material, p.container.material, p.contact, p.material.young, 0.3).wall.restitution
    assert e == 0.3
    _lmp(out, AFTER_RUN + "run 0\n", "-var", "nsteps", "3000")
    v = _rows(out / "atoms.dump")[0, 4:7]
    n = -np.array(towards)
    assert v @ n == pytest.approx(0.2 * e, rel=0.02), f"rebound {v @ n / 0.2:.4f} of the speed, want e = {e}"
    assert np.linalg.norm(v - (v @ n) * n) < 1e-12, "no tangential speed"


# LIGGGHTS 3.8 inserts the templates (soft glass: it refuses Y > 1e9 Pa without hard_particles) and
# dumps each multisphere body's mass and principal moments.
LIGGGHTS_INSERT = """\
atom_style granular
atom_modify map array
boundary f f f
newton off
communicate single vel yes
units si
region reg block -0.05 0.05 -0.05 0.05 0.0 0.1 units box
create_box 1 reg
neighbor 0.001 bin
neigh_modify delay 0
fix m1 all property/global youngsModulus peratomtype 5e6
fix m2 all property/global poissonsRatio peratomtype 0.25
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.3
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history
pair_coeff * *
timestep 1e-6
include in.templates.liggghts
fix ms all multisphere
fix integr all nve/sphere
region ins block -0.03 0.03 -0.03 0.03 0.01 0.09 units box
fix ins all insert/pack seed 49979687 distributiontemplate pdd insert_every once overlapcheck yes all_in yes &
    particles_in_region 40 region ins
run 1
compute bm all multisphere property masstotal
compute bi all multisphere property inertia
dump d all local 1 bodies.dump c_bm c_bi[1] c_bi[2] c_bi[3]
dump_modify d format "%.17g %.17g %.17g %.17g"
run 0
"""


@pytest.mark.skipif(LIGGGHTS is None, reason="LIGGGHTS (liggghts) is not on PATH")
def test_liggghts_inserts_the_templates_with_the_grains_mass_and_inertia(tmp_path, clumps):
    """40 grains inserted from the templates: by the bed's mass fractions (4 clumps, 4 spheres) as
    many clumps as spheres, each clump a body of the prolate's mass and principal moments
    (shapes3d's, not LIGGGHTS's Monte Carlo estimate of the spheres)."""
    out = export_run(tmp_path, "liggghts")[0].parent
    (out / "in.test").write_text(LIGGGHTS_INSERT)
    done = subprocess.run([LIGGGHTS, "-in", "in.test", "-echo", "none", "-log", "none"], cwd=out,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "ERROR" not in done.stdout, done.stdout[-3000:] + done.stderr
    a, b, k = PROLATE
    shape = make_prolate(a, b, RHO, n_elements=k)
    bodies = _rows(out / "bodies.dump")
    assert "for 1 steps with 120 atoms" in done.stdout and bodies.shape == (20, 4), \
        "20 clumps of 5 spheres and 20 spheres"
    np.testing.assert_allclose(bodies[:, 0], shape.mass, rtol=1e-14)
    np.testing.assert_allclose(np.sort(bodies[:, 1:], axis=1), np.tile(np.sort(shape.inertia), (20, 1)), rtol=1e-12)
    total = 20 * (shape.mass + RHO * 4 / 3 * math.pi * 1.2e-3 ** 3)
    inserted = float(re.findall(r"inserted 40 particle templates \(mass (\S+)\)", done.stdout)[0])
    assert inserted == pytest.approx(total, rel=1e-6), "the printed mass has 7 digits"
