"""The compress protocol in 3-D: the box's lid as the servo piston.

Oracles:
- a moving plane wall in 3-D: a sphere pressed into a floor that moves at u has the force of
  its Galilean twin (the sphere at v - u on a fixed floor), at v = u the elastic Hertz force
  alone, 4/3 Y* sqrt(r) delta^{3/2} (R* = r for a wall), and the plane has moved u t;
- a static oracle: one layer of equal spheres on the square lattice of a periodic box, squeezed
  between the floor and the lid at P: each sphere carries F = P x its cell's area (the period's
  area over the spheres) at both walls, and stands the Hertz overlap of F at each,
  delta = (3 F / (4 Y* sqrt r))^{2/3};
- the servo on a bidisperse bed: the lid's pressure reaches P_target within the tolerance and
  holds it over a long window; frictionless and without gravity, the floor's load balances the
  lid's; summary.json, the time series, final.npz and the drawn container carry the lid where
  it ended; the energy budget holds the lid's work P W D H;
- bad input (a cylinder, a box without its lid) gets one line naming the key;
- 2-D compress steps the same bits as it did before the protocol learnt 3-D (digests).
"""
from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from helpers import make_run, packed_then_held, read_run, resumed_piston_matches
from test_engine3d import NU as NU_WORLD, Y as Y_WORLD, plane, sphere, world3d
from test_servo import compress_tree
from workbench import physics, preset
from workbench.errors import PresetError

RHO, Y, NU = 2600.0, 1.0e7, 0.25


# ------------------------------------------------------------------ moving plane walls in 3-D
R3, DELTA3 = 1.0e-3, 1.0e-5   # the sphere's radius and its overlap with the floor, m


def _floor_sphere(v, u=None, mu=0.0, steps=0):
    """A sphere DELTA3 into the floor z = 0 at velocity v, the floor moving at u (None: fixed):
    the force on the sphere from the floor at the priming (3,), and the floor's point after `steps`."""
    w = world3d([sphere(R3)], [[0.0, 0.0, R3 - DELTA3]], walls=[plane((0.0, 0.0, 0.0), (0.0, 0.0, 1.0))],
                velocity=[list(v)], mu=mu, tangential="mindlin")
    if u is not None:
        w.allow_moving_walls([0])
        w.set_wall_velocity(0, u)
    w.prime()
    pairs, forces, _ = w.contact_forces()
    assert pairs.tolist() == [[0, -1]]
    f = forces[0].copy()
    if steps:
        w.step(steps)
    return f, w.wall_segments()[0, 0], float(w.dt[None])


@pytest.mark.parametrize("friction", [0.0, 0.5])
def test_a_moving_plane_in_3d_sees_the_relative_velocity(ti_cpu, friction):
    u, rel = np.array([0.1, -0.05, 0.02]), np.array([0.2, 0.1, -0.25])
    moving, _, _ = _floor_sphere(u + rel, u, friction)
    twin, _, _ = _floor_sphere(rel, None, friction)
    np.testing.assert_allclose(moving, twin, rtol=1e-13, atol=0.0)
    along, at, dt = _floor_sphere(u, u, friction, steps=10)
    y_eff = physics.effective_young(Y_WORLD, NU_WORLD, Y_WORLD, NU_WORLD)   # world3d's material
    assert along[0] == 0.0 and along[1] == 0.0
    assert along[2] == pytest.approx(4.0 / 3.0 * y_eff * math.sqrt(R3) * DELTA3 ** 1.5, rel=1e-12)
    assert moving[2] > 1.5 * along[2]       # the approach's dashpot at the relative 0.25 m/s
    np.testing.assert_allclose(at, 10 * dt * u, rtol=1e-12, atol=0.0)   # the plane went u t


# ------------------------------------------------------------------ the lid as a piston
def _tree3d(grains, width, height, pressure, periodic=("x", "y"), max_time=2.0, packed=None, **compress):
    return {"name": "compress3d", "dimension": 3, "seed": 2, "gravity": 9.81,
            "container": {"shape": "box", "width": width, "depth": width, "height": height, "lid": True,
                          "periodic": list(periodic)},
            "material": {"density": RHO, "young": Y, "poisson": NU, "restitution": 0.2, "friction": 0.0},
            "contact": {"tangential": "coulomb"},
            "grains": grains,
            "protocol": {"kind": "compress", "compress": {"pressure": pressure, **compress}},
            "stop": {"max_time": max_time, "when_packed": True,
                     "packed": packed or {"energy_ratio": 1e-9, "drift": 1e-3, "window": 0.02}},
            "measure": {"every": 0.002}}


R, P_LAYER = 1.0e-3, 200.0   # the layer's spheres, m; its pressure, Pa


@pytest.mark.parametrize("gravity_factor", [0.0, 1.0])
def test_a_layer_of_spheres_carries_p_times_its_cell_at_the_hertz_overlap(ti_cpu, gravity_factor):
    """3 x 3 spheres of radius r on the square lattice of a 7.5 r x 7.5 r periodic box (cells of
    2.5 r a side, no sphere touching another), the lid starting 2.4 r over the floor. With
    gravity (gravity_factor 1) the floor carries each sphere's weight m g besides."""
    width = 7.5 * R
    tree = _tree3d([{"shape": "sphere", "count": 9, "radius": R, "jitter": 0.0}], width, 2.4 * R, P_LAYER,
                   tolerance=1e-5, inertial_number=0.05, gravity_factor=gravity_factor)
    run = make_run(tree)
    lid = run.protocol.piston.wall
    assert run.bed.walls[lid, 4:7].tolist() == [0.0, 0.0, -1.0]
    run.start()
    run.begin()
    while not run.done:
        run.advance()
    assert run.s.packed_time is not None, "the layer did not come to rest at the target pressure"
    cell = (width / 3) ** 2
    f_target = P_LAYER * cell
    weight = gravity_factor * 9.81 * run.bed.topology.cluster_mass
    assert gravity_factor == 0.0 or 0.05 < weight[0] / f_target < 0.2
    pairs, forces, _ = run.world.contact_forces()
    assert sorted(pairs[:, 1].tolist()) == [-1 - lid] * 9 + [-1] * 9   # the floor (wall 0) and the lid only
    on_lid, on_floor = forces[pairs[:, 1] == -1 - lid], forces[pairs[:, 1] == -1]
    np.testing.assert_allclose(-on_lid[:, 2], f_target, rtol=1e-5)     # P x the cell, each sphere
    np.testing.assert_allclose(on_floor[:, 2], -on_lid[:, 2] + weight, rtol=1e-6)
    assert np.max(np.abs(forces[:, :2])) <= 1e-12 * f_target
    reading = run.protocol.readings(run.ctl)
    assert reading.piston_pressure == pytest.approx(-on_lid[:, 2].sum() / width ** 2, rel=1e-12)
    assert reading.piston_error <= 1e-5
    # the Hertz overlap of F at the lid and of F + m g at the floor
    y_eff = physics.effective_young(Y, NU, Y, NU)

    def hertz(f):
        return (3.0 * f / (4.0 * y_eff * math.sqrt(R))) ** (2.0 / 3.0)
    delta, delta_floor = hertz(f_target), hertz(f_target + weight)
    assert 1e-3 < delta / R < 1e-2
    z = run.world.state()["cluster_position"][:, 2]
    h = float(run.world.wall_segments()[lid, 0, 2])
    assert reading.piston_position == h
    np.testing.assert_allclose(R - z, delta_floor, rtol=2e-5)   # at the floor
    np.testing.assert_allclose(R - (h - z), delta, rtol=2e-5)   # at the lid
    np.testing.assert_allclose(2.0 * R - h, delta + delta_floor, rtol=2e-5)   # the lid below the layer's 2 r


# ------------------------------------------------------------------ the servo on a random bed
P_BED = 100.0   # Pa


def bed_tree(**kw):
    """80 bidisperse frictionless spheres (1 : 1.4) in a 10 x 10 mm box, the lid at 30 mm, every
    wall frictionless. Side walls, not periodic ones: between frictionless floor and lid a
    periodic bed keeps the momentum its jitter gives it, sliding and rolling along for ever."""
    grains = [{"shape": "sphere", "count": 80, "jitter": 0.02,
               "radius": {"distribution": "discrete", "sizes": [1.0e-3, 1.4e-3], "fractions": [0.5, 0.5]}}]
    return _tree3d(grains, 0.01, 0.03, P_BED, periodic=(), inertial_number=0.02, max_time=3.0,
                   packed={"energy_ratio": 1e-6, "drift": 1e-3, "window": 0.05}, **kw)


def test_the_servo_brings_the_lid_to_its_pressure_and_holds_it(ti_cpu, tmp_path):
    from workbench import rundir
    from workbench.render3d import container_from_walls
    from workbench.run import Run
    p = preset.from_tree(bed_tree(), "<test>")
    run = Run(p, tmp_path)
    lid, pc = run.protocol.piston.wall, run.protocol.piston
    height = float(run.bed.walls[lid, 3])
    mass = float(np.sum(run.bed.topology.cluster_mass))
    assert run.protocol.work_bound(run.bed) == pytest.approx(
        P_BED * 0.01 * 0.01 * height + 2.0 * mass * pc.max_speed ** 2, rel=1e-12)
    _, err = packed_then_held(run, 0.2)
    assert len(err) >= 90
    assert np.max(err) <= 0.01, f"the lid's pressure left its tolerance: {np.max(err):.3g}"
    loads = run.world.wall_loads()
    assert loads[lid, 3] > 5     # contacts on the lid
    assert loads[0, 2] + loads[lid, 2] == pytest.approx(0.0, abs=2e-3 * abs(loads[lid, 2]))   # floor balances lid
    assert loads[lid, 2] / 1e-4 == pytest.approx(run.protocol.readings(run.ctl).piston_pressure, rel=1e-12)
    h = float(run.world.wall_segments()[lid, 0, 2])
    assert h < 0.5 * height
    summary = run.finish()
    rundir.write_config(tmp_path / "config.resolved.yaml", p)   # (Run.run writes it as it starts)
    files = read_run(tmp_path)
    assert files.summary["piston"]["pressure_target"] == P_BED
    assert abs(files.summary["piston"]["pressure"] - P_BED) <= 0.01 * P_BED
    last = run.s.rows[-1].readings   # (the last measurement's; the lid has gone on since by less than 1e-6)
    assert files.summary["piston"]["position"] == last.piston_position == summary["piston"]["position"]
    assert last.piston_position == pytest.approx(h, rel=1e-6)
    assert "width x depth" in files.summary["piston"]["units"]
    assert files.col("piston_pressure")[-1] == pytest.approx(files.summary["piston"]["pressure"], rel=1e-12)
    assert files.col("piston_position")[-1] == pytest.approx(last.piston_position, rel=1e-12)
    walls = files.final["walls"]
    assert walls.shape == run.bed.walls.shape and walls[lid, 3] == h         # the lid where it ended
    np.testing.assert_array_equal(np.delete(walls, lid, axis=0), np.delete(run.bed.walls, lid, axis=0))
    outline = container_from_walls(walls, files.final["element_position"], files.final["element_radius"])
    assert outline.height == pytest.approx(h, rel=1e-12)   # drawn at the lid's final height
    assert run.snapshot().walls[lid, 3] == h   # a frame's walls likewise
    from workbench.exports import export_run
    from workbench.exports.text import num
    (deck,) = [f for f in export_run(tmp_path, "lammps") if f.name == "in.packing.lammps"]
    assert f"zplane NULL {num(h)}\n" in deck.read_text()   # the packing's LAMMPS walls: the lid where it ended
    phi = files.summary["packing_fraction"]
    assert 0.5 < phi < 0.72


def test_a_3d_compress_run_resumes_where_its_checkpoint_was_taken(ti_cpu, tmp_path):
    """The lid's position, speed and last build position travel in the controls' checkpoint:
    the resumed run steps on to the same bits as the run that went on."""
    p = preset.from_tree(bed_tree(), "<test>")
    resumed_piston_matches(p, tmp_path, lambda run: run.bed.walls[run.protocol.piston.wall, 3])


def test_the_shipped_3d_compress_preset_drives_its_lid():
    """presets/compress_spheres3d: the periodic box's lid is the piston, of the period's area."""
    from workbench.bed import build_bed
    from workbench.protocols import make_protocol
    p = preset.load("compress_spheres3d")
    protocol = make_protocol(p)
    bed = build_bed(p, protocol.clearance_ratio)
    protocol.prepare(bed)
    pc = protocol.piston
    assert p.dimension == 3 and p.protocol.kind == "compress" and bed.periods[:2] == (0.015, 0.015)
    assert bed.walls.shape == (2, 8) and pc.wall == 1 and pc.normal == (0.0, 0.0, -1.0)
    assert pc.area == 0.015 * 0.015 and pc.pressure == 100.0 and p.material.friction == 0.0
    assert p.protocol.compress.gravity_factor == 0.0


@pytest.mark.render
@pytest.mark.skipif(not __import__("workbench.render", fromlist=["vulkan_available"]).vulkan_available(),
                    reason="no Vulkan driver")
def test_frames_draw_the_lid_where_it_stands_in_the_first_frames_framing(ti_cpu, tmp_path):
    """Renderer3D frames the container on its first frame; a later frame whose lid has come down
    draws the box's edges up to the lid where it stands, in the same framing (the movie does
    not zoom as the lid moves)."""
    from types import SimpleNamespace

    from workbench.bed3d import box_walls
    from workbench.render3d import Renderer3D
    pos = np.array([[0.005, 0.005, 0.002], [0.003, 0.006, 0.006]])

    def snapshot(walls):
        return SimpleNamespace(element_position=pos, element_radius=np.full(2, 1e-3),
                               element_cluster=np.arange(2), cluster_velocity=np.zeros((2, 3)), walls=walls)
    start = box_walls((0.0, 0.0, 0.0), (0.01, 0.01, 0.03), lid=True)
    moved = start.copy()
    moved[-1, 3] = 0.012
    with Renderer3D(size=(64, 64)) as renderer:
        renderer.save(snapshot(start), tmp_path / "a.png")
        first = renderer.container
        assert np.max(first.edges[:, :, 2]) == 0.03
        renderer.save(snapshot(moved), tmp_path / "b.png")
        now = renderer.container
    assert np.max(now.edges[:, :, 2]) == 0.012 and np.min(now.edges[:, :, 2]) == 0.0
    np.testing.assert_array_equal(now.lo, first.lo)
    np.testing.assert_array_equal(now.hi, first.hi)
    np.testing.assert_array_equal(now.hull, first.hull)
    from workbench.render3d import section_outline     # the cut-away's outline stops at the lid too
    point, normal = np.array([0.005, 0.005, 0.0]), np.array([1.0, 0.0, 0.0])
    assert np.max(section_outline(first, point, normal)[:, :, 2]) == 0.03
    section = section_outline(now, point, normal)
    assert np.max(section[:, :, 2]) == 0.012 and np.min(section[:, :, 2]) == 0.0


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("change, key, words", [
    ({"shape": "cylinder", "radius": 0.01, "width": None, "depth": None, "periodic": None},
     "container.shape", "box"),
    ({"lid": False}, "container.lid", "lid: true"),
])
def test_bad_3d_compress_input_says_which_in_one_line(change, key, words):
    tree = bed_tree()
    c = tree["container"]
    for k, v in change.items():
        if v is None:
            c.pop(k, None)
        else:
            c[k] = v
    with pytest.raises(PresetError) as info:
        preset.from_tree(tree, "<test>")
    msg = str(info.value)
    assert key in msg and words in msg and "\n" not in msg, msg


def test_a_3d_compress_deck_is_refused_in_one_line(ti_cpu, tmp_path):
    from workbench import rundir
    from workbench.exports.deck import files
    from workbench.exports.final import ExportError
    p = preset.from_tree(bed_tree(), "<test>")
    rundir.write_config(tmp_path / "config.resolved.yaml", p)
    with pytest.raises(ExportError) as info:
        files(None, tmp_path)
    msg = str(info.value)
    assert "dimension = 3" in msg and "\n" not in msg


# ------------------------------------------------------------------ 2-D: the same bits
def _digest(run) -> str:
    h = hashlib.sha256()
    st = run.world.state()
    last = run.s.rows[-1].readings
    for a in (st["cluster_position"], st["cluster_velocity"], st["cluster_omega"], run.world.wall_segments(),
              np.array([run.protocol.velocity, run.engine.e_budget, last.piston_pressure, last.piston_position])):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("thickness, digest", [(None, "eea9f4191341fd8d"), (0.02, "8d0f218b65268c50")])
def test_2d_compress_steps_the_same_bits(ti_cpu, thickness, digest):
    """test_servo's box of 60 disks, 1500 chunks (the servo at work on its contacts), with the
    default spheres mass model and with laminae 0.02 m thick (the piston's area L t)."""
    tree = compress_tree()
    if thickness is not None:
        tree["material"].update(mass_model="lamina", thickness=thickness)
    run = make_run(tree)
    run.start()
    run.begin()
    for _ in range(1500):
        run.advance()
    assert run.s.rows[-1].readings.piston_contacts > 3
    assert _digest(run) == digest


def test_the_window_is_measured_on_the_compressed_bed_not_the_gas_before_it(ti_cpu):
    """80 spheres rained in at rest over the lower 3/4 of a box 4 x taller than their bed: quiet
    long before the lid reaches them (no gravity). The window the packed criterion watches is measured on the bed
    once the lid holds its pressure, so it lies under the lid and reads the bed's phi; measured
    on the still gas it would reach far above the packed lid and read the gas's."""
    grains = [{"shape": "sphere", "count": 80, "placement": "rain",
               "radius": {"distribution": "discrete", "sizes": [1.0e-3, 1.4e-3], "fractions": [0.5, 0.5]},
               "rain": {"rate": 1.0e9, "every": 1.0, "velocity": [0.0, 0.0, 0.0],
                        "region": [0.0, 0.01, 0.0, 0.01, 0.0, 0.03]}}]
    tree = _tree3d(grains, 0.01, 0.04, P_BED, inertial_number=0.05, max_time=3.0,
                   packed={"energy_ratio": 1e-6, "drift": 1e-3, "window": 0.05})
    run = make_run(tree)
    run.start()
    run.begin()
    while len(run.s.rows) < 2:
        run.advance()
    assert run.s.rows[-1].kinetic_energy == 0.0        # the gas at rest: quiet, but the lid is far off
    assert run.meter.window_source == "expected"
    while not run.done:
        run.advance()
    assert run.s.packed_time is not None and run.bed.n_clusters == 80
    lid = float(run.world.wall_segments()[run.protocol.piston.wall, 0, 2])
    x0, y0, z0, w, d, h = run.meter.window
    assert run.meter.window_source == "measured" and z0 + h < lid, (run.meter.window, lid)
    assert run.s.rows[-1].packing_fraction > 0.55
