"""The pressure-controlled wall: walls that move at run time, and the compress protocol's servo piston.

Oracles:
- a moving wall's contact sees the relative velocity only: a disk pressed into a floor that
  moves at u has the force of its Galilean twin (the disk at v - u on a fixed floor), and at
  v = u the elastic Hertz force alone, 4/3 Y* sqrt(r) delta^{3/2} (R* = r for a wall), with no
  tangential force;
- a world that may move its walls, with every wall at rest, steps a pour to the same bits as
  one that may not (and the moving-wall code steps the same bits serially, on persistent
  threads and launch by launch);
- force balance: in a frictionless, gravity-free box the bed's Love-Weber mean stress
  sigma_yy over the box up to the piston equals minus the piston's pressure (the internal
  contacts cancel pairwise, the floor's lie at y = 0, the piston's at its height h:
  sigma_yy W h = -F h), and the servo holds the pressure within its tolerance over a long
  window once the bed is packed.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from conftest import init_taichi
from helpers import explicit_tree, make_run, packed_then_held, resumed_piston_matches
from workbench import physics, preset
from workbench.errors import PresetError
from workbench.measure import love_stress

R, Y, NU, RHO = 2.5e-3, 6.5e6, 0.25, 2600.0
DELTA = 1e-2 * R          # the disk's overlap with the floor, m
FLOOR = 0.01              # the floor's height, m


def floor_disk(v, u=None, friction=0.0):
    """A disk pressed DELTA into a floor at velocity v, the floor moving at u (None: fixed):
    the force on the disk from the floor at the priming, (2,)."""
    tree = explicit_tree([[0.05, FLOOR + R - DELTA]], velocities=[list(v)], radius=R, gravity=(0.0, 0.0),
                         walls=[], young=Y, poisson=NU, density=RHO, friction=friction,
                         contact={"tangential": "mindlin"})
    tree["container"]["segments"] = [[0.0, FLOOR, 0.1, FLOOR]]   # (a grain may not start below y = 0)
    run = make_run(tree)
    if u is not None:
        run.world.allow_moving_walls([0])
        run.world.set_wall_velocity(0, u)
    run.start()
    pairs, forces, _ = run.world.contact_forces()
    assert pairs.tolist() == [[0, -1]]
    return forces[0]


@pytest.mark.parametrize("friction", [0.0, 0.5])
def test_a_moving_wall_contact_sees_the_relative_velocity(ti_cpu, friction):
    u, rel = np.array([0.1, 0.05]), np.array([0.2, -0.25])
    moving = floor_disk(u + rel, u, friction)
    twin = floor_disk(rel, None, friction)
    np.testing.assert_allclose(moving, twin, rtol=1e-13, atol=0.0)
    along = floor_disk(u, u, friction)   # no relative motion: the spring alone
    y_eff = physics.effective_young(Y, NU, Y, NU)
    assert along[0] == 0.0
    assert along[1] == pytest.approx(4.0 / 3.0 * y_eff * math.sqrt(R) * DELTA ** 1.5, rel=1e-12)
    assert moving[1] > 1.5 * along[1]           # the approach's dashpot, at the relative 0.25 m/s
    if friction:
        assert moving[0] < 0.0                  # the tangential dashpot against the relative slip


def _box_pour(**engine):
    tree = explicit_tree([[0.01 + 0.0061 * (k % 8), 0.006 + 0.0061 * (k // 8)] for k in range(40)],
                         velocities=[[0.01 * math.sin(k), -0.02] for k in range(40)], radius=R,
                         gravity=(0.0, -9.81), walls=["left", "right", "floor", "top"], width=0.06, height=0.04,
                         friction=0.3, young=Y, max_time=1.0, contact={"tangential": "mindlin"},
                         engine=engine)
    return make_run(tree)


def test_fixed_walls_step_the_same_bits_where_walls_may_move(ti_cpu):
    ref = _box_pour()
    ref.start()
    ref.world.step(3000)
    run = _box_pour()
    run.world.allow_moving_walls(range(4))   # every wall allowed to move, all at rest
    run.start()
    run.world.step(3000)
    assert ref.world.rebuilds == run.world.rebuilds and ref.world.contact_steps == run.world.contact_steps > 1000
    a, b = ref.world.state(), run.world.state()
    for k in ("cluster_position", "cluster_velocity", "cluster_omega"):
        assert np.array_equal(a[k], b[k]), k
    assert np.array_equal(ref.world.wall_segments(), run.world.wall_segments())


def test_a_moving_wall_steps_the_same_bits_on_every_path(ti_cpu):
    """The top wall pressed down into a pouring bed, serially, on two persistent threads and
    launch by launch: the same state and the same wall, bit for bit, with the rebuilds a
    moving wall asks for."""
    states = {}
    for stepping in ("serial", "threads", "launches"):
        init_taichi("f64", 2)
        run = _box_pour(stepping=stepping)
        run.world.allow_moving_walls([3])
        run.world.set_wall_velocity(3, (0.0, -0.5))
        run.start()
        run.world.step(4000)
        assert run.world.stepping == stepping
        states[stepping] = run.world.state(), run.world.wall_segments(), run.world.rebuilds
    ref = states["serial"]
    dt = 4000 * float(run.world.dt[None])
    np.testing.assert_allclose(ref[1][3, :, 1], 0.04 - 0.5 * dt, rtol=1e-9)   # the wall went down
    for stepping, got in states.items():
        assert got[2] == ref[2], stepping
        assert np.array_equal(got[1], ref[1]), stepping
        for k in ("cluster_position", "cluster_velocity", "cluster_omega"):
            assert np.array_equal(got[0][k], ref[0][k]), (stepping, k)


def test_a_wall_moving_past_the_skin_rebuilds_its_lists(ti_cpu):
    """A floor rising under a disk at rest: the disk's wall list is rebuilt before the floor
    reaches it, so the contact appears (listed at the build that found it within the skin)."""
    tree = explicit_tree([[0.05, 0.02]], radius=R, gravity=(0.0, 0.0), walls=["floor"], young=Y)
    run = make_run(tree)
    run.world.allow_moving_walls([0])
    run.world.set_wall_velocity(0, (0.0, 0.5))
    run.start()
    dt = float(run.world.dt[None])
    steps = int(math.ceil((0.02 - R + 0.1 * R) / (0.5 * dt)))   # until the floor is 0.1 r into the disk
    built = run.world.rebuilds
    run.world.step(steps)
    assert run.world.rebuilds > built + 2          # a rebuild each half skin the floor rose
    assert run.world.contacts().tolist() == [[0, -1]]


# ------------------------------------------------------------------ the compress protocol
P_TARGET = 10.0   # Pa


def compress_tree(n=60, pressure=P_TARGET, inertial_number=0.05, max_time=4.0, **compress):
    r1, r2, width = 0.0015, 0.0021, 0.03
    height = n / 2 * math.pi * (r1 ** 2 + r2 ** 2) / (width * 0.33)
    return {"name": "servo", "seed": 1, "gravity": 9.81,
            "container": {"width": width, "height": height, "walls": ["left", "right", "floor", "top"]},
            "material": {"density": RHO, "young": 6.5e7, "poisson": NU, "restitution": 0.2, "friction": 0.0},
            "grains": [{"shape": "disk", "count": n, "placement": "random",
                        "radius": {"distribution": "discrete", "sizes": [r1, r2], "fractions": [0.5, 0.5]}}],
            "mixing": {"solid_fraction": 0.35},
            "protocol": {"kind": "compress",
                         "compress": {"pressure": pressure, "inertial_number": inertial_number, **compress}},
            "stop": {"max_time": max_time, "when_packed": True,
                     "packed": {"energy_ratio": 1e-7, "drift": 1e-3, "window": 0.05}},
            "measure": {"every": 0.01}}


@pytest.mark.parametrize("periodic", [False, True])
def test_the_servo_holds_its_pressure_and_the_bed_balances_it(ti_cpu, periodic):
    """In a box (side walls) and over a periodic x (floor and piston only; the grains start at
    rest: frictionless walls conserve the x momentum a jitter would give the whole bed)."""
    tree = compress_tree()
    if periodic:
        tree["container"].update(walls=["floor", "top"], periodic=["x"])
        tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    top = run.protocol.piston.wall
    last, err = packed_then_held(run, 0.4)
    assert abs(last.readings.piston_pressure - P_TARGET) <= 0.01 * P_TARGET
    assert last.readings.piston_position < 0.5 * run.bed.walls[top, 0, 1]    # it compressed the bed
    assert len(err) >= 35
    assert np.max(err) <= 0.01, f"the piston's pressure left its tolerance: {np.max(err):.3g}"
    # force balance: the Love-Weber sigma_yy over the box up to the piston is -P (t = 1 m)
    st = run.world.state()
    pairs, forces, points = run.world.contact_forces()
    h = float(run.world.wall_segments()[top, 0, 1])
    stress = love_stress(pairs, forces, points, run.bed.topology.element_cluster, st["cluster_position"],
                         (0.0, 0.0, run.p.container.width, h), run.bed.period)
    p_wall = run.protocol.readings(run.ctl).piston_pressure
    # the piston's load read back is the sum of its contacts' forces, reversed (its contacts in order)
    on_piston = pairs[:, 1] == -1 - top
    load = run.world.wall_loads()[top]
    assert load[2] == np.sum(on_piston) > 3
    np.testing.assert_allclose(load[:2], -forces[on_piston].sum(axis=0), rtol=1e-12, atol=1e-15)
    assert -stress.yy == pytest.approx(p_wall, rel=1e-3)
    # final.npz's walls: the piston where it stands
    assert run.final_arrays(contacts=False)["walls"][top, 0, 1] == h
    # the summary carries the piston
    summary = run.summary()
    assert summary["piston"]["pressure_target"] == P_TARGET
    assert abs(summary["piston"]["pressure"] - P_TARGET) <= 0.01 * P_TARGET


def test_the_speed_cap_holds_the_inertial_number_against_the_height_the_bed_has_now(ti_cpu):
    """The cap is I = (v / H) d sqrt(rho / P_target) with H the piston's height now, not where it
    started: the piston slows as it closes on the bed (a cap from the starting height lets it meet
    a bed a tenth as tall at ten times the asked I). Every row's speed within 2 % of that bound
    (the cap is set at each chunk's start, the piston then moves on for one chunk)."""
    I = 0.05
    run = make_run(compress_tree(inertial_number=I, max_time=0.3))
    d = float(np.mean(2.0 * run.bed.cluster_semi_axes[:, 0]))
    run.start()
    run.begin()
    while not run.done:
        run.advance()
    rows = [r.readings for r in run.s.rows if r.readings.piston_contacts == 0]
    h0 = float(run.bed.walls[run.protocol.piston.wall, 0, 1])
    assert len(rows) > 5 and rows[-1].piston_position < 0.8 * h0     # it closed in on the bed
    bound = np.array([I * r.piston_position * math.sqrt(P_TARGET / RHO) / d for r in rows])
    speed = np.array([r.piston_velocity for r in rows])
    assert np.all(speed <= 1.02 * bound), f"the cap exceeded I {I} by {np.max(speed / bound):.3g}x"
    assert np.all(speed[1:] >= 0.98 * bound[1:])     # and without contacts the cap is the speed


def _row_under_piston(height: float, inertial_number: float, factor: float) -> dict:
    """A row of 10 disks of radius R on the floor, a periodic x, no gravity, under the piston at
    `height` x R, compressed to 200 Pa at `inertial_number`, at `factor` x the step."""
    n = 10
    tree = explicit_tree([[(2 * k + 1) * R, R] for k in range(n)], radius=R, width=2 * n * R, height=height * R,
                         walls=["floor", "top"], max_time=0.03, young=Y, density=RHO, poisson=NU)
    tree["container"]["periodic"] = ["x"]
    tree["protocol"] = {"kind": "compress", "compress": {"pressure": 200.0, "inertial_number": inertial_number}}
    tree["timestep"] = {"factor": factor}
    return tree


def _servo_response_time(factor: float) -> float:
    """A row of 10 disks on the floor under the piston, no gravity, a periodic x: the simulated time
    from the first contact on the piston to the first row within 20 % of the target pressure.
    Inertial number 1: the cap never binds once the piston touches, the servo alone sets the pace."""
    tree = _row_under_piston(2.1, 1.0, factor)
    tree["measure"] = {"every": 2e-5}
    run = make_run(tree)
    run.start()
    run.begin()
    while not run.done:
        run.advance()
    rows = [(r.t, r.readings) for r in run.s.rows]
    touched = next(t for t, g in rows if g.piston_contacts > 0)
    return next(t for t, g in rows if g.piston_error < 0.2) - touched


def test_the_servo_takes_the_same_time_to_its_pressure_at_any_step(ti_cpu):
    """The servo's gain is a physical rate: the piston reaches its pressure in the same simulated
    time at a quarter of the step. (A gain per chunk of steps, alpha A / (K x chunk_steps x dt),
    reaches it in a quarter of the time, and the bed's preparation follows the step.)"""
    full, quarter = _servo_response_time(1.0), _servo_response_time(0.25)
    assert quarter == pytest.approx(full, rel=0.15), (full, quarter)


@pytest.mark.parametrize("factor", [1.0, 0.25])
def test_the_piston_sets_off_at_the_first_step(ti_cpu, factor):
    """The servo's speed is set from the primed bed at t = 0, not after the first chunk: with no
    grain on it, the piston starts at its cap, rate x H0, so after the first chunk of T seconds it
    stands at H0 - rate H0 T, at any step. (A piston at rest for its first chunk lags by a
    chunk's travel, and a chunk's length follows the step.)"""
    run = make_run(_row_under_piston(4.0, 0.05, factor))
    run.start()
    run.begin()
    pc = run.protocol.piston
    h0 = pc.height(run.world.wall_segments()[pc.wall])
    assert run.protocol.velocity == pytest.approx(pc.rate * h0, rel=1e-12)
    t0 = run.engine.t
    run.advance()
    h1 = pc.height(run.world.wall_segments()[pc.wall])
    assert run.world.wall_loads()[pc.wall][2] == 0      # still clear of the grains
    assert h1 == pytest.approx(h0 - pc.rate * h0 * (run.engine.t - t0), rel=1e-9)


def test_the_packed_criterion_waits_for_the_pressure(ti_cpu):
    """A tolerance the servo cannot reach in the time given keeps the bed from being called packed
    although it is quiet: the pressure is part of the criterion."""
    run = make_run(compress_tree(gain=0.01, max_time=1.0, tolerance=1e-6))
    run.start()
    run.begin()
    while not run.done:
        run.advance()
    assert run.s.packed_time is None
    assert run.s.rows[-1].readings.piston_error > 1e-6


@pytest.mark.parametrize("change, key, words", [
    ({"protocol": {"kind": "compress"}}, "protocol.compress.pressure", "target pressure"),
    ({"protocol": {"kind": "compress", "compress": {"pressure": -5.0}}}, "protocol.compress.pressure", "positive"),
    ({"protocol": {"kind": "compress", "compress": {"pressure": 5.0, "tolerance": 0.0}}},
     "protocol.compress.tolerance", "(0.0, 1.0)"),
    ({"protocol": {"kind": "compress", "compress": {"pressure": 5.0, "gain": 1.5}}}, "protocol.compress.gain", "(0.0, 1.0]"),
    ({"protocol": {"kind": "compress", "compress": {"presure": 5.0}}}, "protocol.compress.presure", ""),
    ({"container": {"width": 0.03, "height": 0.06, "walls": ["left", "right", "floor"]}}, "container.walls", "top"),
])
def test_bad_compress_keys_say_which_in_one_line(change, key, words):
    tree = compress_tree()
    tree.update(change)
    with pytest.raises(PresetError) as info:
        preset.from_tree(tree, "<test>")
    msg = str(info.value)
    assert key in msg and words in msg and "\n" not in msg, msg


def test_the_lammps_deck_refuses_the_servo_in_one_line(ti_cpu):
    from workbench.exports.deck import _unsupported
    from workbench.exports.final import ExportError
    run = make_run(compress_tree())
    with pytest.raises(ExportError) as info:
        _unsupported(run.p, run.protocol.plan, "<run>")
    msg = str(info.value)
    assert "protocol.kind = 'compress'" in msg and "servo" in msg and "\n" not in msg


def test_a_compress_run_resumes_where_its_checkpoint_was_taken(ti_cpu, tmp_path):
    """The piston's position, speed and last build position travel in the checkpoint (the
    controls' part: the world's own holds the fixed walls only): the resumed run steps on to
    the same bits as the run that went on."""
    p = preset.from_tree(compress_tree(), "<test>")
    resumed_piston_matches(p, tmp_path, lambda run: run.bed.walls[3, 0, 1])


def test_the_time_series_carries_the_piston_where_the_rows_do(tmp_path):
    """timeseries.csv: the piston's pressure and position after the common columns in a compress
    run's file; no such columns in another protocol's."""
    import csv

    from workbench import rundir
    from workbench.protocols.compress import PistonReadings
    from workbench.rows import Row
    row = Row(**{k: 0.0 for k in rundir.TIMESERIES_COLUMNS})
    piston = PistonReadings(piston_pressure=12.5, piston_position=0.05, piston_velocity=0.0, piston_error=0.0,
                            piston_contacts=0)
    rundir.write_timeseries(tmp_path / "a.csv", [dataclasses.replace(row, readings=piston)])
    rundir.write_timeseries(tmp_path / "b.csv", [row])
    with open(tmp_path / "a.csv") as f:
        (got,) = list(csv.DictReader(f))
    assert list(got)[-2:] == ["piston_pressure", "piston_position"] and float(got["piston_pressure"]) == 12.5
    with open(tmp_path / "b.csv") as f:
        assert list(csv.DictReader(f).fieldnames) == rundir.TIMESERIES_COLUMNS


def test_the_love_weber_stress_takes_branch_vectors_across_a_periodic_seam():
    """Two grains touching across the seam of a period L = 1 m (x = 0.02 and 0.98, the contact at
    x = 0 = L), pushed apart by F: sigma_xx A = -(branch length 0.04 m) F, as for the same pair
    away from the seam, not the +0.96 F the raw positions give (a periodic bed's sigma_xx then
    sums to its walls' share only: zero without side walls)."""
    pairs = np.array([[0, 1]])
    forces = np.array([[2.0, 0.0]])                 # on grain 0 from grain 1, N
    points = np.array([[0.0, 0.5]])
    pos = np.array([[0.02, 0.5], [0.98, 0.5]])
    window = (0.0, 0.0, 1.0, 1.0)
    s = love_stress(pairs, forces, points, np.array([0, 1]), pos, window, period=1.0)
    assert s.xx == pytest.approx(-0.04 * 2.0) and s.yy == 0.0 and s.xy == 0.0
    inside = love_stress(pairs, forces, np.array([[0.5, 0.5]]), np.array([0, 1]),
                         np.array([[0.52, 0.5], [0.48, 0.5]]), window)
    assert s.xx == pytest.approx(inside.xx)
