"""Wall segments joined into polylines: an element meets a joint once.

A disk at the joint of two segments touches both at their shared vertex, and near a joint it
touches one segment's face and the other's vertex. Counting each as a contact doubles the
normal force there (a floor of two collinear segments holds a disk at the joint with two
contacts of 2^(-2/3) of the single overlap, and one sliding across it is kicked upwards).
The walls keep one contact per joint (fields/grid.py, as mesh-wall DEM codes do): a vertex
contact is dropped where the element lies in a joined segment's face region, a vertex touched
through two segments counts once, and where the segments are nearly collinear (a bend below
JOINT_SMOOTH_DEGREES) only the nearer face counts. The oracle is the same disk on a single
straight segment: Hertz's static overlap delta_0 under m g (PHYSICS.md, R* = r for a wall).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fields.grid import JOINT_SMOOTH_DEGREES
from helpers import explicit_tree, make_run
from workbench import physics

R, RHO, Y, NU, G = 2.5e-3, 2600.0, 6.5e6, 0.25, 9.81
MASS = RHO * 4.0 / 3.0 * math.pi * R ** 3
Y_EFF = physics.effective_young(Y, NU, Y, NU)
DELTA0 = physics.hertz_static_overlap(MASS * G, R, Y_EFF)
YF, XJ, W = 0.01, 0.05, 0.1     # the floor's height at the joint, the joint's x, the box width, m


def floor(bend_degrees: float | None) -> list:
    """The floor as container segments: one straight segment (None), or two joined at (XJ, YF),
    each rising (bend > 0: a concave crease) or falling (< 0: a convex ridge) away from the joint."""
    if bend_degrees is None:
        return [[0.0, YF, W, YF]]
    rise = XJ * math.tan(math.radians(bend_degrees))
    return [[0.0, YF + rise, XJ, YF], [XJ, YF, W, YF + rise]]


def disk_run(segments, x, y, vx=0.0, friction=0.0, tangential="coulomb", stepping="auto"):
    tree = explicit_tree([[x, y]], velocities=[[vx, 0.0]], radius=R, gravity=(0.0, -G), walls=[],
                         young=Y, friction=friction, restitution=0.2, max_time=1.0,
                         contact={"tangential": tangential}, engine={"stepping": stepping})
    tree["container"]["segments"] = segments
    run = make_run(tree)
    run.start()
    return run


def wall_contacts(run):
    pairs, forces, _ = run.world.contact_forces()
    wall = pairs[:, 1] < 0
    return int(np.sum(wall)), forces[wall].sum(axis=0)


def test_the_joint_of_two_segments_is_one_vertex():
    """A joint's walls know each other: the shared end and whether the bend is below the smooth limit."""
    from fields.grid import joint_partners
    walls = np.array(floor(0.5) + [[W, YF + 1.0, W, YF + XJ * math.tan(math.radians(0.5))]]).reshape(-1, 2, 2)
    walls = np.concatenate([walls, [[[0.0, 0.0], [0.0, 0.2]]]])      # a segment touching none
    joints = joint_partners(walls)
    assert joints[0] == [[], [(1, 0, True)]] and joints[1] == [[(0, 1, True)], [(2, 1, False)]]
    assert joints[2] == [[], [(1, 1, False)]] and joints[3] == [[], []]


@pytest.mark.parametrize("bend", [0.0, 0.5, -0.5, -30.0])
def test_a_disk_resting_on_a_joint_sits_as_on_one_segment(ti_cpu, bend):
    """Dropped onto the joint from touching, it settles at delta_0 with one contact carrying m g:
    bit for bit as on one segment where the joint is straight or a ridge (one vertex contact at
    the same place), within the crease's tilt where it is a slight crease."""
    ref = disk_run(floor(None), XJ, YF + R)
    ref.world.step(8000)
    y_ref = ref.world.state()["cluster_position"][0, 1]
    assert YF + R - y_ref == pytest.approx(DELTA0, rel=1e-6), "the single segment holds it at delta_0"
    run = disk_run(floor(bend), XJ, YF + R)
    run.world.step(8000)
    st = run.world.state()
    n, force = wall_contacts(run)
    assert n == 1, f"{n} wall contacts at the joint"
    assert force[1] == pytest.approx(MASS * G, rel=1e-6 if bend <= 0.0 else 1e-4)   # (a crease rocks a little)
    if bend == 0.0:
        assert st["cluster_position"][0, 1] == y_ref, "a straight joint's vertex is the flat floor's contact point"
    elif bend < 0.0:
        assert st["cluster_position"][0, 1] == pytest.approx(y_ref, rel=1e-12), "a ridge's vertex holds it so too"
    else:
        # one face, tilted by the bend: F cos(bend) = m g, delta = delta_0 cos(bend)^(-2/3)
        c, s = math.cos(math.radians(bend)), math.sin(math.radians(bend))
        dx, dy = st["cluster_position"][0] - np.array([XJ, YF])
        nearer = dy * c - abs(dx) * s            # the centre's distance from the nearer face
        assert R - nearer == pytest.approx(DELTA0 * c ** (-2.0 / 3.0), rel=2e-3)


@pytest.mark.parametrize("bend", [0.0, 0.2, -0.2])
def test_a_disk_sliding_across_a_joint_feels_no_bump(ti_cpu, bend):
    """Frictionless, at rest on the first segment at delta_0 and sliding at 5 cm/s across the
    joint: one wall contact all the way, its force m g cos(bend) within 0.2 % plus what the bend
    itself does (turning the path by the bend at speed v is an impact at v sin(bend) on a
    contact of stiffness k = 3/2 m g / delta_0 and dashpot c: a force change up to
    (k / omega + c) v sin(bend), omega = sqrt(k / m)). A second contact at the joint is a jump of
    the order of m g."""
    v, th = 0.05, math.radians(bend)
    foot = np.array([XJ - 2e-3 * math.cos(th), YF + 2e-3 * math.sin(th)])
    p = foot + (R - DELTA0) * np.array([math.sin(th), math.cos(th)])
    run = disk_run(floor(bend), *p, vx=v)
    run.world.set_state(p[None], np.zeros(1), v * np.array([[math.cos(th), -math.sin(th)]]), np.zeros(1))
    forces, counts, steps = [], [], 40
    dt = float(run.world.dt[None])
    for _ in range(int(4e-3 / v / dt / steps)):
        run.world.step(steps)
        n, f = wall_contacts(run)
        counts.append(n)
        forces.append(np.hypot(*f))
    assert run.world.state()["cluster_position"][0, 0] > XJ + 1.5e-3, "it crossed the joint"
    assert max(counts) == 1 and min(counts) == 1, counts
    beta = physics.beta_of_restitution(0.2)
    c = -2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(2.0 * Y_EFF * MASS) * (R * DELTA0) ** 0.25   # fields/laws.py
    omega = math.sqrt(1.5 * G / DELTA0)
    allowed = 2e-3 + v * abs(math.sin(th)) * (omega + c / MASS) / G
    worst = float(np.max(np.abs(np.array(forces) / (MASS * G * math.cos(th)) - 1.0)))
    assert worst < allowed, f"the wall's force strayed by {worst:.2%} of m g (allowed {allowed:.2%})"


@pytest.mark.parametrize("stepping", ["threads", "launches"])
def test_every_stepping_path_meets_a_joint_alike(ti_cpu, stepping):
    """Sliding with friction across a slight crease: the threads' and the launches' (the GPU's)
    passes give the serial one's state bit for bit."""
    states = []
    for path in ("serial", stepping):
        run = disk_run(floor(0.3), XJ - 1e-3, YF + R + 1e-6, vx=0.05, friction=0.5, stepping=path)
        run.world.step(3000)
        states.append(run.world.state())
    for k in ("cluster_position", "cluster_velocity", "cluster_omega"):
        assert np.array_equal(states[0][k], states[1][k]), k
    assert states[0]["cluster_position"][0, 0] > XJ, "it crossed the joint"


def test_too_many_segments_at_one_point_is_a_preset_error(ti_cpu):
    """Four segments meeting at one point: one line naming container.segments and the point."""
    from workbench.errors import PresetError
    fan = [[0.05, 0.05, 0.02 + 0.01 * k, 0.09] for k in range(4)]
    tree = explicit_tree([[0.05, 0.01]], radius=R, walls=["floor"])
    tree["container"]["segments"] = fan
    with pytest.raises(PresetError) as err:
        make_run(tree)
    msg = str(err.value)
    assert msg.startswith("<test>: container.segments = ") and msg.endswith(
        ": 4 wall segments meet at (0.05, 0.05) m; at most 3 may share an end point"), msg
