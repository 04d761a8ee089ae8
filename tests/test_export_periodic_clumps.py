"""LAMMPS exports of glued-sphere clumps in a box periodic along x (or x and y), some across its seams.

LAMMPS builds each rigid body of ``fix rigid/small`` from its atoms' unwrapped coordinates
(x + image L) and places the body's centre at the infile's xcm + image L; a clump whose
elements reach across the seam must come out in one piece about its centre, whatever the
final packing holds: its elements as the engine keeps them (centre in the period, elements at
x_c + R d, reaching beyond it), each element wrapped into the period on its own, or a centre
outside the period. The checks read LAMMPS's own bodies (compute rigid/local), the centres of
mass of its molecules (compute com/chunk, unwrapped), its atoms' unwrapped positions and
velocities, and set them against the grains: centre (to the period), turned offsets R d, the
prolate's length 2a and principal moments (workbench.shapes3d). The beds are built here
from explicit centres and quaternions; one is a workbench run whose grains cross the seam.
"""
from __future__ import annotations

import hashlib
import math
import re
from pathlib import Path

import numpy as np
import pytest

from lammps_bodies import chunk_centres, dump_rows, needs_lmp, run_check
from workbench.exports import export_run
from workbench.shapes3d import make_prolate, make_sphere

RHO = 2500.0                      # kg/m^3
A, B, K = 3e-3, 1e-3, 5           # the prolate's semi-axes (m) and elements
L = 0.02                          # m, the x period
DEPTH = 0.016                     # m, between the y walls (the y period where y wraps)


def _about(axis, angle: float) -> list[float]:
    """The unit quaternion (w, x, y, z) of a turn by `angle` (rad) about the unit `axis`."""
    u = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    return [math.cos(angle / 2), *(float(math.sin(angle / 2) * c) for c in u)]


def turn(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rows v (n, 3) turned by the unit quaternions q (n, 4): q (0, v) q*, the Hamilton product
    written out (v + 2 w (u x v) + 2 u x (u x v)), apart from the exporter's rotation matrices."""
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


# grains: 0 along x across the seam at x = 0; 1 turned about z, reaching past x = L; 2 tilted in x-z
# across x = 0; 3 inside the period; 4 a sphere across the seam. Centres, quaternions, velocities, spins.
CENTRES = np.array([[0.0006, 0.004, 0.003], [0.0195, 0.011, 0.003], [0.0012, 0.011, 0.008],
                    [0.010, 0.008, 0.006], [0.0199, 0.004, 0.008]])
QUATS = np.array([[1.0, 0.0, 0.0, 0.0], _about([0, 0, 1], math.pi / 6), _about([0, 1, 0], -math.pi / 5),
                  _about([1, 2, 3], 1.1), [1.0, 0.0, 0.0, 0.0]])
VELOCITY = np.array([[0.05, -0.02, 0.01], [-0.03, 0.04, 0.0], [0.0, 0.0, -0.06], [0.02, 0.02, 0.02], [0.1, 0, 0]])
OMEGA = np.array([[0.0, 3.0, 0.0], [1.0, -2.0, 4.0], [0.0, 0.0, -5.0], [2.0, 0.0, 1.0], [0.0, 7.0, 0.0]])


def _walls(periodic: str) -> np.ndarray:
    """Planes (kind 0, point, inward normal, 0): the floor, the y sides unless y is in ``periodic``, the
    x sides unless x is."""
    planes = [((0, 0, 0), (0, 0, 1))]
    if "y" not in periodic:
        planes += [((0, 0, 0), (0, 1, 0)), ((0, DEPTH, 0), (0, -1, 0))]
    if "x" not in periodic:
        planes += [((-0.004, 0, 0), (1, 0, 0)), ((L + 0.004, 0, 0), (-1, 0, 0))]
    return np.array([[0.0, *p, *u, 0.0] for p, u in planes])


def write_final(run: Path, stored: str = "as run", periodic: str = "x") -> dict:
    """A 3-D final.npz in the folder ``run``: four prolates and a sphere (CENTRES ...), periodic along the
    axes of ``periodic`` ("x": by L; "xy": and by DEPTH along y, grain 1 across the y seam too; "":
    walled); ``stored`` how its elements are kept: "as run" (x_c + R d, the engine's), "wrapped" (each
    element wrapped into the period on its own) or "centre outside" (grain 1's centre and elements one
    x period down, its centre below x = 0)."""
    shapes = [make_prolate(A, B, RHO, n_elements=K) for _ in range(4)] + [make_sphere(1.2e-3, RHO)]
    counts = np.array([s.n_elements for s in shapes])
    end = np.cumsum(counts)
    owner = np.repeat(np.arange(len(shapes)), counts)
    offset = np.concatenate([s.offsets for s in shapes])
    centres = CENTRES.copy()
    period = np.array([L if "x" in periodic else 0.0, DEPTH if "y" in periodic else 0.0, 0.0])
    if "y" in periodic:
        centres[1, 1] = 0.0005
    if stored == "centre outside":
        centres[1, 0] -= L
    element = centres[owner] + turn(QUATS[owner], offset)
    if stored == "wrapped":
        element[:, :2] = np.where(period[:2] > 0, np.mod(element[:, :2], np.where(period[:2] > 0, period[:2], 1.0)),
                                  element[:, :2])
    arrays = dict(cluster_position=centres, cluster_orientation=QUATS, cluster_velocity=VELOCITY,
                  cluster_omega=OMEGA, cluster_mass=np.array([s.mass for s in shapes]),
                  cluster_inertia=np.array([s.inertia for s in shapes]), cluster_start=end - counts, cluster_end=end,
                  element_position=element, element_radius=np.concatenate([s.radii for s in shapes]),
                  element_cluster=owner, element_offset=offset, element_coat=np.zeros(int(end[-1])),
                  walls=_walls(periodic), t=np.array(0.25), density=np.array(RHO),
                  period=period)
    run.mkdir(parents=True, exist_ok=True)
    np.savez(run / "final.npz", **arrays)
    return arrays


# --------------------------------------------------------------------------- LAMMPS's view of the bodies

CHECK = """\
include in.packing.lammps
compute bodies all rigid/local move_rigid mol mass x y z inertiax inertiay inertiaz
dump bodies all local 1 bodies.dump c_bodies[*]
dump_modify bodies format float %.17g
compute grain all chunk/atom molecule
compute com all com/chunk grain
fix com all ave/time 1 1 1 c_com[*] mode vector file com.txt format " %.17g"
dump atoms all custom 1 atoms.dump id mol radius xu yu zu vx vy vz
dump_modify atoms sort id format float %.17g
run 0
"""


def _to_period(x: np.ndarray, period: np.ndarray) -> np.ndarray:
    """x (.., 3) wrapped into [0, L) along each axis of period L > 0."""
    out = np.array(x, dtype=np.float64)
    for axis in np.flatnonzero(period > 0):
        out[..., axis] -= period[axis] * np.floor(out[..., axis] / period[axis])
    return out


def assert_one_piece(out: Path, final: dict) -> None:
    """LAMMPS's bodies and atoms of the export in ``out`` against the grains of ``final``: each rigid
    body's centre the grain's (in the period), its molecule's unwrapped centre of mass the grain's centre
    to a whole period, each atom at that centre plus its turned offset R d (unwrapped), no atom farther
    than a from its body's centre and the body 2a long along its axis (the prolates' a = A), the grain's
    mass and principal moments, and every atom moving as a point of its grain, v + omega x R d."""
    screen = run_check(out, CHECK)
    n, m = final["cluster_mass"].size, final["element_radius"].size
    rigid = final["cluster_end"] - final["cluster_start"] > 1
    counts = final["cluster_end"] - final["cluster_start"]
    assert f"{int(rigid.sum())} rigid bodies with {int(counts[rigid].sum())} atoms" in screen
    reach = float(re.findall(r"(\S+) = max distance from body owner to body atom", screen)[0])
    assert reach <= 2 * A, "a body no longer than the grain, not across the box"
    bodies = dump_rows(out / "bodies.dump")            # mol mass x y z I1 I2 I3
    bodies = bodies[np.argsort(bodies[:, 0])]
    assert bodies[:, 0].tolist() == (np.flatnonzero(rigid) + 1).tolist()
    np.testing.assert_allclose(bodies[:, 1], final["cluster_mass"][rigid], rtol=1e-13)
    np.testing.assert_allclose(bodies[:, 2:5], _to_period(final["cluster_position"][rigid], final["period"]), rtol=0, atol=1e-17)
    np.testing.assert_allclose(np.sort(bodies[:, 5:8], axis=1), np.sort(final["cluster_inertia"][rigid], axis=1),
                               rtol=1e-9)
    com = chunk_centres(out / "com.txt", 3)
    assert com.shape == (n, 3)
    wraps = final["period"] > 0
    shift = (com[:, wraps] - final["cluster_position"][:, wraps]) / final["period"][wraps]
    np.testing.assert_allclose(shift, np.round(shift), rtol=0, atol=1e-13)
    np.testing.assert_allclose(com[:, ~wraps], final["cluster_position"][:, ~wraps], rtol=0, atol=1e-17)
    atoms = dump_rows(out / "atoms.dump")              # id mol radius xu yu zu vx vy vz
    assert atoms.shape == (m, 9)
    owner = final["element_cluster"]
    assert np.array_equal(atoms[:, 1], owner + 1)
    arm = turn(final["cluster_orientation"][owner], final["element_offset"])
    np.testing.assert_allclose(atoms[:, 3:6] - com[owner], arm, rtol=0, atol=1e-16)
    np.testing.assert_allclose(atoms[:, 6:9], final["cluster_velocity"][owner]
                               + np.cross(final["cluster_omega"][owner], arm), rtol=1e-9, atol=1e-15)
    axis = turn(final["cluster_orientation"], np.tile([1.0, 0.0, 0.0], (n, 1)))[owner]
    along = np.sum((atoms[:, 3:6] - com[owner]) * axis, axis=1)
    for c in np.flatnonzero(rigid):
        mine = owner == c
        assert np.max(np.linalg.norm(atoms[mine, 3:6] - com[c], axis=1) + atoms[mine, 2]) <= A * (1 + 1e-12)
        length = np.max(along[mine] + atoms[mine, 2]) - np.min(along[mine] - atoms[mine, 2])
        assert length == pytest.approx(2 * A, rel=1e-12), f"grain {c}: 2a long"


@needs_lmp
@pytest.mark.parametrize("periodic", ["x", "xy"])
@pytest.mark.parametrize("stored", ["as run", "wrapped", "centre outside"])
def test_clumps_across_the_seams_are_compact_rigid_bodies_in_lammps(tmp_path, stored, periodic):
    final = write_final(tmp_path / "bed", stored, periodic)
    paths = export_run(tmp_path / "bed", "lammps")
    assert [p.name for p in paths] == ["packing.data", "packing.rigid", "in.packing.lammps"]
    assert f"\nboundary        p {'p' if 'y' in periodic else 'f'} fm " in paths[2].read_text()
    # packing.data's own velocities: each element as a point of its grain, v + omega x R d
    data = paths[0].read_text()
    rows = np.array([line.split() for line in data[data.index("Velocities\n\n") + 12:
                                                   data.index("\nMolecules")].strip().splitlines()], dtype=float)
    owner = final["element_cluster"]
    arm = turn(final["cluster_orientation"][owner], final["element_offset"])
    np.testing.assert_allclose(rows[:, 1:4], final["cluster_velocity"][owner]
                               + np.cross(final["cluster_omega"][owner], arm), rtol=0, atol=1e-15)
    assert_one_piece(paths[0].parent, final)


def _infile_rows(path: Path) -> np.ndarray:
    """The numeric rows of a fix rigid/small infile (after its comments and count line)."""
    rows = [line.split() for line in path.read_text().splitlines() if line and not line.startswith("#")]
    return np.array(rows[1:], dtype=float)


@pytest.mark.parametrize("stored", ["as run", "wrapped", "centre outside"])
def test_the_rigid_infile_holds_each_centre_in_the_period_with_its_image(tmp_path, stored):
    """xcm in [0, L) and ixcm the whole periods to the grain's centre (xcm + ixcm L = x_c): the frame
    of the atoms' unwrapped coordinates in packing.data; iycm, izcm 0 (walled axes)."""
    final = write_final(tmp_path / "bed", stored)
    rows = _infile_rows(export_run(tmp_path / "bed", "lammps")[1])
    rigid = final["cluster_end"] - final["cluster_start"] > 1
    centre = final["cluster_position"][rigid]
    assert np.all((rows[:, 2] >= 0.0) & (rows[:, 2] < L))
    np.testing.assert_allclose(rows[:, 2] + rows[:, 17] * L, centre[:, 0], rtol=0, atol=1e-17)
    assert np.array_equal(rows[:, 3:5], centre[:, 1:]) and np.all(rows[:, 18:] == 0)
    assert rows[:, 17].tolist() == ([0, -1, 0, 0] if stored == "centre outside" else [0, 0, 0, 0])


def test_a_centre_goes_into_the_box_by_whole_periods_and_its_image_counts_them():
    """x in [0, L) and k with x + k L = x_c: a rounding below 0 is 0 (not L), L is 0 of the next period;
    a walled axis (y) keeps its coordinate, image 0."""
    from workbench.exports.rigid3d import centre_images
    x_c = np.array([[-1e-20, 0.3, 0.0], [L, -0.2, 0.0], [2.5 * L, 0.0, 0.0], [-0.25 * L, 5.0, 0.0], [0.7 * L, 0.0, 0.0]])
    centre, image = centre_images({"cluster_position": x_c, "period": np.array([L, 0.0, 0.0])})
    np.testing.assert_allclose(centre[:, 0], [0.0, 0.0, 0.5 * L, 0.75 * L, 0.7 * L], rtol=1e-15, atol=0)
    assert image[:, 0].tolist() == [0, 1, 2, -1, 0] and not image[:, 1:].any()
    assert np.array_equal(centre[:, 1:], x_c[:, 1:]) and centre[4, 0] == x_c[4, 0], "inside: bit for bit"


# --------------------------------------------------------------------------- unchanged where nothing wraps

# sha256 of each file the exports give write_final's walled bed in a folder named "bed": fixed (nothing
# wraps, so nothing moves); the templates are the grains' body frames, the same for the periodic bed.
REFERENCE = {
    "lammps": {"packing.data": "e84a6ef2dcd60fec1e19d7f11c58440b502eead55ae63c1ff94fd963111fd1d7",
               "packing.rigid": "e9427b1631856d2033180fb1eaea6014003477e6a69355af3a3da798b3d0afd8",
               "in.packing.lammps": "a0adb86e91f0049ae20337f3e8928aa59b3c0dabb6dfc20c24ab2198dec0dbd4"},
    "liggghts": {"clump1.multisphere": "bb328ed7dc5d2b3f2a56ad9ec26d7ce12b04bd92f3ca124a60cd43859053d98a",
                 "in.templates.liggghts": "807528db4fee3f4fc68d7f6116a782b39fc276546e52fd0870ba3b36b9a82f43"},
}
# the periodic bed as the engine keeps it (its bodies whole already): sha256 of packing.data from its
# Atoms section on and of packing.rigid's rows (its comments aside)
PERIODIC_SECTIONS = ("d249187a1066d571a07c3e9ccbc0d0afc93e5d7c5a541620a5fd786780439692",
                     "fddf279b37f557f779058f1773d0707711e15913cdbfd47dff9bf3109694f137")


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


@pytest.mark.parametrize("fmt", ["lammps", "liggghts"])
def test_a_walled_beds_export_is_byte_for_byte_the_reference(tmp_path, fmt):
    write_final(tmp_path / "bed", "as run", periodic="")
    got = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in export_run(tmp_path / "bed", fmt)}
    assert got == REFERENCE[fmt]


def test_a_periodic_beds_atoms_and_bodies_as_the_engine_keeps_them_are_the_reference(tmp_path):
    write_final(tmp_path / "bed", "as run")
    data, rigid, _ = (p.read_text() for p in export_run(tmp_path / "bed", "lammps"))
    rows = "".join(line + "\n" for line in rigid.splitlines() if not line.startswith("#"))
    assert (_sha(data[data.index("\nAtoms"):]), _sha(rows)) == PERIODIC_SECTIONS


@pytest.mark.parametrize("stored", ["as run", "wrapped", "centre outside"])
def test_liggghts_templates_are_the_body_frames_wherever_the_grains_lie(tmp_path, stored):
    """A multisphere template holds body-frame offsets about the mass centre and no world position
    or image: a periodic bed's, however its elements are kept, is the walled bed's, byte for byte."""
    write_final(tmp_path / "bed", stored)
    templates = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in export_run(tmp_path / "bed", "liggghts")}
    assert templates == REFERENCE["liggghts"]


@needs_lmp
def test_a_run_whose_clumps_cross_the_seam_exports_them_whole(tmp_path):
    """A workbench run in a box periodic along x: one prolate across the seam from the start, one
    moving through it (its centre wrapped into the period, its elements x_c + R d past x = 0 at the
    end), one turned inside; `workbench export --format lammps` gives LAMMPS the three whole."""
    from helpers import run_to_files
    from workbench import cli
    tree = {"dimension": 3, "seed": 5, "gravity": 9.81,
            "container": {"shape": "box", "width": L, "depth": DEPTH, "height": 0.03, "periodic": ["x"]},
            "material": {"density": RHO, "young": 6.5e6, "poisson": 0.25, "restitution": 0.3, "friction": 0.3},
            "contact": {"damping": "tsuji", "tangential": "mindlin"},
            "grains": [{"shape": "prolate", "semi_axes": [A, B], "elements": K, "count": 3, "placement": "explicit",
                        "positions": [[0.0006, 0.004, 0.004], [0.0185, 0.011, 0.004], [0.010, 0.008, 0.008]],
                        "orientations": [[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], _about([1, 2, 3], 1.1)],
                        "velocities": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                        "omegas": [[0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [1.0, -1.0, 0.5]]}],
            "protocol": {"kind": "pour"}, "timestep": {"dt": 2e-5},
            "stop": {"max_time": 0.004, "when_packed": False}, "measure": {"every": 0.002}}
    final = run_to_files(tmp_path / "run", tree).final
    x = final["cluster_position"][:, 0]
    assert np.all((x >= 0) & (x < L)) and x[1] < 0.003, "grain 1 crossed the seam: its centre wrapped"
    assert np.all(final["element_position"][final["element_cluster"] == 1, 0].min() < 0.0 < x[1])
    assert cli.main(["export", str(tmp_path / "run"), "--format", "lammps"]) == 0
    assert_one_piece(tmp_path / "run" / "export" / "lammps", final)
