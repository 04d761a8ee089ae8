"""The Love-Weber stress of a bed (workbench.measure.love_stress) against statics.

A frictionless column of disks at rest on a floor: sigma_yy averaged over the column is
-rho_b g h / 2 with rho_b = m / (2r)^2 the column's bulk density (per unit length) and h its
height (each grain's stress is the weight above its centre over the column's width), and
sigma_xx = sigma_xy = 0; a hand-made pair of forces gives its tensor, principal direction
and deviator exactly.
"""
import math

import numpy as np
import pytest

from helpers import explicit_tree, make_run
from workbench.measure import Stress, love_stress, unbalanced_force

R, N, G = 2.0e-3, 8, 9.81


def test_a_column_at_rest_carries_its_weight(ti_cpu):
    x0 = 0.01
    tree = explicit_tree([[x0, R + 2.0 * R * k] for k in range(N)], radius=R, young=1e8, restitution=0.1,
                         friction=0.0, gravity=(0.0, -G), walls=["floor"], width=0.02, height=0.1)
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    w = run.world
    dt = run.ctl.timestep.dt
    topo = run.bed.topology
    for _ in range(40):                       # to static equilibrium (Yade's measure, 1e-8)
        w.step(int(round(0.01 / dt)))
        pairs, forces, points = w.contact_forces()
        if unbalanced_force(pairs, forces, topo.element_cluster, topo.cluster_mass, (0.0, -G)) < 1e-8:
            break
    assert unbalanced_force(pairs, forces, topo.element_cluster, topo.cluster_mass, (0.0, -G)) < 1e-8
    st = w.state()
    window = (x0 - R, 0.0, 2 * R, 2 * R * N)
    s = love_stress(pairs, forces, points, run.bed.topology.element_cluster, st["cluster_position"], window)
    m = float(run.bed.topology.cluster_mass[0])
    rho_b, h = m / (2 * R) ** 2, 2 * R * N
    # the contact points sit delta/2 inside each outline: a relative error of about delta / r (0.04 % here)
    assert s.yy == pytest.approx(-0.5 * rho_b * G * h, rel=2e-3)
    assert abs(s.xx) < 1e-9 * abs(s.yy) and abs(s.xy) < 1e-9 * abs(s.yy)
    assert s.pressure == pytest.approx(-0.5 * s.yy) and s.deviator == pytest.approx(-0.5 * s.yy)
    assert s.major_direction == pytest.approx(0.5 * math.pi)   # the vertical is the most compressive
    # the run's rows measure the same, in its own window
    row = run.measure()
    expect = love_stress(pairs, forces, points, run.bed.topology.element_cluster, st["cluster_position"], run.window)
    assert row.pressure == pytest.approx(expect.pressure, rel=1e-9)


def test_a_squeezed_pair_by_hand():
    # two grains (one element each) at (0, 0) and (2, 0) pressed together by 3 N along x, and the
    # first pushed down onto a floor by 1 N at (0, -1): sigma = (1/A) sum (x_c - x_p) f
    pairs = np.array([[0, 1], [0, -1]])
    forces = np.array([[-3.0, 0.0], [0.0, 1.0]])
    points = np.array([[1.0, 0.0], [0.0, -1.0]])
    s = love_stress(pairs, forces, points, np.array([0, 1]), np.array([[0.0, 0.0], [2.0, 0.0]]), (-1, -1, 4, 2))
    # grain 0: (1, 0) x (-3, 0) + (0, -1) x (0, 1); grain 1: (-1, 0) x (3, 0)
    assert (s.xx, s.yy, s.xy) == pytest.approx((-6.0 / 8, -1.0 / 8, 0.0))
    assert s.major_direction == pytest.approx(0.0)
    rot = Stress(-1.0, -1.0, -0.5)     # principal stresses -1.5 and -0.5 along the diagonals
    assert rot.major_direction == pytest.approx(math.pi / 4) and rot.deviator == pytest.approx(0.5)
