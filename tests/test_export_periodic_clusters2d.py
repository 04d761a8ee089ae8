"""LAMMPS exports of 2-D ellipses (glued-disk clusters) in a bed periodic along x, some across its seam.

LAMMPS builds each rigid body of ``fix rigid/small`` from its atoms' unwrapped coordinates
(x + image L) and places the body's centre at the infile's xcm + ixcm L; an ellipse whose
elements reach across the seam must come out in one piece about its centre, whatever the
final packing holds: its elements as the engine keeps them (centre in the period, elements at
x_c + R d, reaching beyond it), each element wrapped into the period on its own (a final.npz of
another tool), or a centre outside the period. The checks read LAMMPS's own bodies (compute
rigid/local), the centres of mass of its molecules (compute com/chunk, unwrapped) and its atoms'
unwrapped positions, and set them against the grains: centre (to the period), turned offsets
R d, the ellipse's length 2a along its major axis, its mass and moment of inertia. The beds are
built here from explicit centres and angles; one is a workbench run whose grain crosses the seam.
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

RHO = 2600.0                      # kg/m^3
A, B = 7.5e-3, 2.5e-3             # the ellipses' semi-axes, m
SLAVE = A - 0.6 * B               # the two slave elements' distance from the host, m (radius 0.6 b)
R_DISK = 2e-3                     # m
L = 0.05                          # m, the x period (the container's width)
H = 0.04                          # m, the container's height

# grains 0-3 ellipses: 0 across the seam at x = 0 (an element at x < 0), 1 reaching past x = L, 2 inside
# the period, 3 turned across x = 0; 4 a disk across x = L. Centres, angles, velocities, spins.
CENTRES = np.array([[0.002, 0.006], [L - 0.001, 0.015], [0.025, 0.010], [0.0003, 0.024], [L - 0.0005, 0.033]])
ANGLES = np.array([0.0, 0.4, -1.1, 2.8, 0.3])
VELOCITY = np.array([[0.05, -0.02], [-0.03, 0.04], [0.0, -0.06], [0.02, 0.02], [0.1, 0.0]])
OMEGA = np.array([3.0, -2.0, 4.0, -5.0, 7.0])
N_ELLIPSES = 4


def _turn(angle: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Rows d (m, 2) turned by the angles (m,), rad: R(angle) d."""
    c, s = np.cos(angle), np.sin(angle)
    return np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]])


def write_final(run: Path, stored: str = "as run", periodic: bool = True) -> dict:
    """A 2-D final.npz (finalnpz.FINAL_LAYOUT) in the folder ``run``: four 3-element ellipses (a host of
    radius b at the centre, two slaves of 0.6 b on the major axis, reaching to a) and a disk (CENTRES
    ...), mass model spheres. Periodic along x by L (the floor's segment across three periods, as a
    run writes it), or walled (``periodic`` False: the grains moved 10 mm right in a box L + 20 mm
    wide with side walls). ``stored``: how its elements are kept: "as run" (x_c + R d, the engine's),
    "wrapped" (each element wrapped into [0, L) on its own) or "centre outside" (grain 1 one period
    down, its centre below x = 0, and grain 2 one period up, each with its elements about it)."""
    n = len(CENTRES)
    counts = np.array([3] * N_ELLIPSES + [1])
    end = np.cumsum(counts)
    owner = np.repeat(np.arange(n), counts)
    offset = np.concatenate([[[0.0, 0.0], [SLAVE, 0.0], [-SLAVE, 0.0]]] * N_ELLIPSES + [[[0.0, 0.0]]])
    radius = np.concatenate([[B, 0.6 * B, 0.6 * B]] * N_ELLIPSES + [[R_DISK]])
    ellipse = np.arange(n) < N_ELLIPSES
    mass = np.where(ellipse, RHO * 4 / 3 * math.pi * A * B**2, RHO * 4 / 3 * math.pi * R_DISK**3)
    inertia = np.where(ellipse, mass * (A**2 + B**2) / 5, 0.4 * mass * R_DISK**2)
    centres = CENTRES.copy()
    width = L
    if not periodic:
        centres[:, 0] += 0.01
        width = L + 0.02
    if stored == "centre outside":
        centres[1, 0] -= L
        centres[2, 0] += L
    arm = _turn(ANGLES[owner], offset)
    element = centres[owner] + arm
    if stored == "wrapped":
        element[:, 0] = np.mod(element[:, 0], L)
    walls = ([[[-L, 0.0], [2 * L, 0.0]]] if periodic else
             [[[0.0, 0.0], [width, 0.0]], [[0.0, 0.0], [0.0, H]], [[width, 0.0], [width, H]]])
    arrays = dict(
        cluster_position=centres, cluster_angle=ANGLES, cluster_velocity=VELOCITY, cluster_omega=OMEGA,
        cluster_mass=mass, cluster_inertia=inertia, cluster_shape=ellipse.astype(np.int64),
        cluster_semi_axes=np.where(ellipse[:, None], [A, B], [R_DISK, R_DISK]),
        cluster_area=np.where(ellipse, math.pi * A * B, math.pi * R_DISK**2),
        cluster_start=end - counts, cluster_end=end,
        element_position=element, element_radius=radius, element_cluster=owner, element_offset=offset,
        element_coat=np.zeros(int(end[-1])),
        element_velocity=VELOCITY[owner] + OMEGA[owner, None] * np.column_stack([-arm[:, 1], arm[:, 0]]),
        container=np.array([width, H]), walls=np.array(walls), t=np.array(0.25), density=np.array(RHO),
        mass_model=np.array("spheres"), thickness=np.array(0.0), period=np.array(L if periodic else 0.0))
    run.mkdir(parents=True, exist_ok=True)
    np.savez(run / "final.npz", **arrays)
    return arrays


# --------------------------------------------------------------------------- LAMMPS's view of the bodies

CHECK = """\
include in.packing.lammps
compute bodies all rigid/local move_rigid mol mass x y inertiax inertiay inertiaz vx vy omegaz
dump bodies all local 1 bodies.dump c_bodies[*]
dump_modify bodies format float %.17g
compute grain all chunk/atom molecule
compute com all com/chunk grain
fix com all ave/time 1 1 1 c_com[*] mode vector file com.txt format " %.17g"
dump atoms all custom 1 atoms.dump id mol radius xu yu vx vy
dump_modify atoms sort id format float %.17g
run 0
"""


def lammps_view(out: Path) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
    """LAMMPS's screen, bodies (mol mass x y I1 I2 I3 vx vy omegaz, by molecule), molecule centres of mass
    (n, 2) and atoms (id mol radius xu yu vx vy) of the export in ``out``."""
    screen = run_check(out, CHECK)
    bodies = dump_rows(out / "bodies.dump")
    return screen, bodies[np.argsort(bodies[:, 0])], chunk_centres(out / "com.txt", 2), dump_rows(out / "atoms.dump")


def assert_one_piece(out: Path, final: dict) -> None:
    """LAMMPS's bodies and atoms of the export in ``out`` against the grains of ``final``: each rigid
    body's centre the grain's (in the period), its molecule's unwrapped centre of mass the grain's centre
    to a whole period, each atom at that centre plus its turned offset R d (unwrapped), no atom edge
    farther than a from its body's centre and the body 2a long along its major axis, the grain's mass,
    moment of inertia (the largest principal one, about z), velocity and spin."""
    screen, bodies, com, atoms = lammps_view(out)
    n, m = final["cluster_mass"].size, final["element_radius"].size
    counts = final["cluster_end"] - final["cluster_start"]
    rigid = counts > 1
    assert f"{int(rigid.sum())} rigid bodies with {int(counts[rigid].sum())} atoms" in screen
    reach = float(re.findall(r"(\S+) = max distance from body owner to body atom", screen)[0])
    assert reach <= 2 * A, "a body no longer than the grain, not across the box"
    period = float(final["period"])
    assert bodies[:, 0].tolist() == (np.flatnonzero(rigid) + 1).tolist()
    np.testing.assert_allclose(bodies[:, 1], final["cluster_mass"][rigid], rtol=1e-13)
    centre = final["cluster_position"][rigid]
    np.testing.assert_allclose(bodies[:, 2], np.mod(centre[:, 0], period), rtol=0, atol=1e-17)
    np.testing.assert_allclose(bodies[:, 3], centre[:, 1], rtol=0, atol=1e-17)
    np.testing.assert_allclose(np.max(bodies[:, 4:7], axis=1), final["cluster_inertia"][rigid], rtol=1e-9)
    np.testing.assert_allclose(bodies[:, 7:9], final["cluster_velocity"][rigid], rtol=1e-12)
    np.testing.assert_allclose(bodies[:, 9], final["cluster_omega"][rigid], rtol=1e-12)
    assert com.shape == (n, 2)
    shift = (com[:, 0] - final["cluster_position"][:, 0]) / period
    np.testing.assert_allclose(shift, np.round(shift), rtol=0, atol=1e-13)
    np.testing.assert_allclose(com[:, 1], final["cluster_position"][:, 1], rtol=0, atol=1e-17)
    assert atoms.shape == (m, 7)
    owner = final["element_cluster"]
    assert np.array_equal(atoms[:, 1], owner + 1)
    arm = _turn(final["cluster_angle"][owner], final["element_offset"])
    np.testing.assert_allclose(atoms[:, 3:5] - com[owner], arm, rtol=0, atol=1e-16)
    np.testing.assert_allclose(atoms[:, 5:7], final["element_velocity"], rtol=1e-12, atol=1e-15)
    axis = np.column_stack([np.cos(final["cluster_angle"]), np.sin(final["cluster_angle"])])[owner]
    along = np.sum((atoms[:, 3:5] - com[owner]) * axis, axis=1)
    for c in np.flatnonzero(rigid):
        mine = owner == c
        assert np.max(np.hypot(*(atoms[mine, 3:5] - com[c]).T) + atoms[mine, 2]) <= A * (1 + 1e-12)
        length = np.max(along[mine] + atoms[mine, 2]) - np.min(along[mine] - atoms[mine, 2])
        assert length == pytest.approx(2 * A, rel=1e-12), f"grain {c}: 2a long"


@needs_lmp
@pytest.mark.parametrize("stored", ["as run", "wrapped", "centre outside"])
def test_ellipses_across_the_seam_are_compact_rigid_bodies_in_lammps(tmp_path, stored):
    final = write_final(tmp_path / "bed", stored)
    paths = export_run(tmp_path / "bed", "lammps")
    assert [p.name for p in paths] == ["packing.data", "packing.rigid", "in.packing.lammps"]
    assert "\nboundary        p fm p " in paths[2].read_text()
    assert_one_piece(paths[0].parent, final)


@needs_lmp
def test_a_wrapped_bed_gives_lammps_the_bodies_and_atoms_of_the_same_bed_stored_whole(tmp_path):
    """The same ellipses, their elements stored whole (x_c + R d) and wrapped one by one into the period:
    LAMMPS's bodies (mass, centre, moments, motion) and its atoms' unwrapped positions agree, to the
    rounding of wrapping (x mod L - L against x, a few ulp of L)."""
    views = []
    for stored in ("as run", "wrapped"):
        write_final(tmp_path / stored, stored)
        views.append(lammps_view(export_run(tmp_path / stored, "lammps")[0].parent))
    (_, whole_bodies, whole_com, whole_atoms), (_, wrapped_bodies, wrapped_com, wrapped_atoms) = views
    ulp = 4 * np.spacing(L)
    np.testing.assert_allclose(wrapped_bodies, whole_bodies, rtol=1e-15, atol=ulp)
    np.testing.assert_allclose(wrapped_com, whole_com, rtol=0, atol=ulp)
    np.testing.assert_allclose(wrapped_atoms, whole_atoms, rtol=0, atol=ulp)


def _infile_rows(path: Path) -> np.ndarray:
    """The numeric rows of a fix rigid/small infile (after its comments and count line)."""
    rows = [line.split() for line in path.read_text().splitlines() if line and not line.startswith("#")]
    return np.array(rows[1:], dtype=float)


def _atoms(path: Path) -> np.ndarray:
    """packing.data's Atoms rows: id type diameter density x y z."""
    text = path.read_text()
    body = text[text.index("Atoms # sphere\n\n") + 16:text.index("\nVelocities")]
    return np.array([line.split() for line in body.strip().splitlines()], dtype=float)


@pytest.mark.parametrize("stored", ["as run", "wrapped", "centre outside"])
def test_the_rigid_infile_holds_each_centre_in_the_period_with_its_image(tmp_path, stored):
    """xcm in [0, L) and ixcm the whole periods to the grain's centre (xcm + ixcm L = x_c): the frame of
    the atoms' unwrapped coordinates in packing.data; ycm as stored; iycm, izcm 0 (y walled, z the plane)."""
    final = write_final(tmp_path / "bed", stored)
    rows = _infile_rows(export_run(tmp_path / "bed", "lammps")[1])
    centre = final["cluster_position"][:N_ELLIPSES]
    assert np.all((rows[:, 2] >= 0.0) & (rows[:, 2] < L))
    np.testing.assert_allclose(rows[:, 2] + rows[:, 17] * L, centre[:, 0], rtol=0, atol=1e-17)
    assert np.array_equal(rows[:, 3], centre[:, 1]) and np.all(rows[:, 4] == 0) and np.all(rows[:, 18:] == 0)
    assert rows[:, 17].tolist() == ([0, -1, 1, 0] if stored == "centre outside" else [0, 0, 0, 0])


@pytest.mark.parametrize("stored", ["wrapped", "centre outside"])
def test_the_data_file_holds_each_grain_whole_about_its_centre(tmp_path, stored):
    """packing.data's atoms: each at its grain's centre plus R d (within the rounding of the wrap: the
    element moved back by whole periods), the bed stored whole's to that rounding; y as stored."""
    final = write_final(tmp_path / stored, stored)
    atoms = _atoms(export_run(tmp_path / stored, "lammps")[0])
    owner = final["element_cluster"]
    whole = final["cluster_position"][owner] + _turn(final["cluster_angle"][owner], final["element_offset"])
    np.testing.assert_allclose(atoms[:, 4], whole[:, 0], rtol=0, atol=4 * np.spacing(L))
    assert np.array_equal(atoms[:, 5], final["element_position"][:, 1]) and np.all(atoms[:, 6] == 0)
    if stored == "wrapped":
        assert np.any(final["element_position"][:, 0] != whole[:, 0]), "the bed's elements are torn"


# --------------------------------------------------------------------------- unchanged where nothing wraps

# sha256 of packing.data and packing.rigid that the lammps export gives write_final's beds in a folder
# named "bed": walled, and periodic as the engine keeps it (every element at x_c + R d, the centres in
# the period): nothing of either moves. (in.packing.lammps does not hold the positions.)
REFERENCE = {
    "walled": {"packing.data": "698797f23498a12a7d6e02a52d15c000cf4fbc3c3ffc40b037a228eed6017d18",
               "packing.rigid": "7d1b172ce3d7ee199f1d7daf3cbba73bf202362e2caf4438c425f4e435e2b290"},
    "periodic": {"packing.data": "18c05490369aa9e8e15b122a4b62c7c14c03e68674aaad38d6a484da3fd0916a",
                 "packing.rigid": "cf70880d7940181c9b76b891e9c23b1b66433c2f99f928bee9cf45345c570abf"},
}


@pytest.mark.parametrize("bed", ["walled", "periodic"])
def test_a_walled_or_engine_kept_beds_export_is_byte_for_byte_the_reference(tmp_path, bed):
    write_final(tmp_path / "bed", "as run", periodic=bed == "periodic")
    got = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in export_run(tmp_path / "bed", "lammps")
           if p.name != "in.packing.lammps"}
    assert got == REFERENCE[bed]


def test_the_deck_writes_the_initial_bed_as_the_engine_builds_it(tmp_path):
    """lammps-deck: deck.data holds the rebuilt bed's element positions (x_c + R d, past the seam where an
    ellipse crosses it) bit for bit, deck.rigid its centres in the period with image flags 0."""
    from helpers import explicit_tree
    from workbench import preset, rundir
    from workbench.bed import build_bed
    from workbench.exports.deck import initial_state
    tree = explicit_tree([[0.002, 0.008], [L - 0.003, 0.02], [0.025, 0.012]], shape="ellipse", semi_axes=[A, B],
                         elements=5, angles=[0.0, 0.3, 1.1], width=L, height=H, walls=["floor"],
                         gravity=(0.0, -9.81))
    tree["container"]["periodic"] = ["x"]
    p = preset.from_tree(tree, "<test>")
    rundir.write_config(tmp_path / "config.resolved.yaml", p)
    paths = {q.name: q for q in export_run(tmp_path, "lammps-deck")}
    state = initial_state(build_bed(p), p)
    assert state["element_position"][:, 0].min() < 0.0 < state["cluster_position"][0, 0]
    atoms = _atoms(paths["deck.data"])
    assert np.array_equal(atoms[:, 4:6], state["element_position"])
    rows = _infile_rows(paths["deck.rigid"])
    assert np.array_equal(rows[:, 2:4], state["cluster_position"]) and np.all(rows[:, 17:] == 0)


@needs_lmp
def test_a_run_whose_ellipse_crosses_the_seam_exports_it_as_stored_and_whole(tmp_path):
    """A workbench run in a bed periodic along x: one ellipse across the seam from the start, one moving
    through it (its centre wrapped into the period, its elements x_c + R d past x = 0 at the end), one
    turned inside; `workbench export --format lammps` writes the stored element positions and centres
    bit for bit (image flags 0) and gives LAMMPS the three whole."""
    from helpers import explicit_tree, run_to_files
    from workbench import cli
    tree = explicit_tree([[0.002, 0.008], [L - 0.003, 0.02], [0.025, 0.012]], [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]],
                         shape="ellipse", semi_axes=[A, B], elements=5, angles=[0.0, 0.0, 1.1],
                         omegas=[2.0, 0.0, -1.0], width=L, height=H, walls=["floor"], max_time=0.006,
                         timestep={"dt": 2e-5})
    tree["container"]["periodic"] = ["x"]
    final = run_to_files(tmp_path / "run", tree).final
    x = final["cluster_position"][:, 0]
    assert np.all((x >= 0) & (x < L)) and x[1] < 0.004, "grain 1 crossed the seam: its centre wrapped"
    assert final["element_position"][final["element_cluster"] == 1, 0].min() < 0.0 < x[1]
    assert cli.main(["export", str(tmp_path / "run"), "--format", "lammps"]) == 0
    out = tmp_path / "run" / "export" / "lammps"
    atoms = _atoms(out / "packing.data")
    assert np.array_equal(atoms[:, 4:6], final["element_position"]), "the run's own positions, bit for bit"
    rows = _infile_rows(out / "packing.rigid")
    assert np.array_equal(rows[:, 2:4], final["cluster_position"]) and np.all(rows[:, 17:] == 0)
    assert_one_piece(out, final)
