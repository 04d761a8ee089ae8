"""The cone wall (3-D wall kind 2, fields/walls.py cone_vector): a funnel's inside, cut at its outlet.

Oracles: the closest point of the surface against a brute-force search over the surface for
random points (inside, outside, beyond the outlet's rim, on the axis); a sphere pressed on the
cone's wall by a gravity along the wall's normal rests at the Hertz overlap of m g (a wall
contact: R* = r, the cone's curvature not modelled, as the cylinder's), in the meridian plane it
started in; a sphere on the inside of an upright funnel rolls down its generator towards the
apex: the generator makes the angle 90 deg - a with the horizontal, so (solid sphere, rolling
without slip, rolling resistance mu_r at N = m g sin a) it accelerates at
5/7 g (cos a - mu_r sin a), staying in its meridian plane (rolling needs the friction
m g (2/7 cos a + 5/7 mu_r sin a) <= mu m g sin a: mu = 0.9 at a = 30 deg); and grains
poured into the funnel run out of an outlet wider than a few grains and stay above one
narrower than a grain.

A sphere exactly on the axis meets the whole circle of a cone at once, which a single contact
per wall cannot represent (the closest point is taken on one generator); the oracles keep off
the axis, as a bed's grains against the wall are.
"""
import math

import numpy as np
import pytest
import taichi as ti

from fields.walls import cone_vector
from test_engine3d import NU, RHO, Y, plane, sphere, world3d
from workbench import physics

G = 9.81


def cone(apex, axis, half_angle, outlet=0.0):
    """A cone wall's row: kind 2, apex, unit axis (the opening's direction), outlet radius, half angle (rad)."""
    return [2.0, *apex, *axis, outlet, half_angle]


@ti.kernel
def _cone_vectors(rel: ti.types.ndarray(), u: ti.types.ndarray(), numbers: ti.types.ndarray(),
                  out: ti.types.ndarray()):
    for i in range(rel.shape[0]):
        d = cone_vector(ti.Vector([rel[i, 0], rel[i, 1], rel[i, 2]]), ti.Vector([u[0], u[1], u[2]]),
                        ti.Vector([numbers[0], numbers[1], numbers[2]]))
        for k in ti.static(range(3)):
            out[i, k] = d[k]


def _basis(u):
    u = np.asarray(u, float) / np.linalg.norm(u)
    a = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return u, e1, np.cross(u, e1)


def _brute_distance(p, apex, u, alpha, s_out, s_max):
    """The least distance from p to the surface points apex + s (cos a u + sin a e(phi)),
    s_out <= s <= s_max, over a grid of s and phi refined twice about its best point."""
    u, e1, e2 = _basis(u)
    s_lo, s_hi, f_lo, f_hi = s_out, s_max, -math.pi, math.pi
    best = None
    for _ in range(3):
        s = np.linspace(s_lo, s_hi, 801)[:, None]
        f = np.linspace(f_lo, f_hi, 801)[None, :]
        e = np.cos(f)[..., None] * e1 + np.sin(f)[..., None] * e2
        q = apex + s[..., None] * (math.cos(alpha) * u + math.sin(alpha) * e)
        d = np.linalg.norm(q - p, axis=-1)
        i, j = np.unravel_index(np.argmin(d), d.shape)
        best = d[i, j] if best is None else min(best, d[i, j])
        ds, df = (s_hi - s_lo) / 800, (f_hi - f_lo) / 800
        s_c, f_c = s[i, 0], f[0, j]
        s_lo, s_hi = max(s_out, s_c - 4 * ds), min(s_max, s_c + 4 * ds)
        f_lo, f_hi = f_c - 4 * df, f_c + 4 * df
    return best


def test_cone_closest_point_matches_brute_force(ti_cpu):
    """Random points about a tilted funnel (half angle 25 deg, outlet radius 4 mm): the kernel's
    vector has the brute-force least distance to the surface (to 1e-9 m) and its foot lies on
    the surface, at or above the outlet."""
    rng = np.random.default_rng(7)
    apex = np.array([0.01, -0.02, 0.005])
    u = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    alpha, outlet = math.radians(25.0), 4e-3
    s_out = outlet / math.sin(alpha)
    uu, e1, e2 = _basis(u)
    z = rng.uniform(-0.01, 0.05, 60)
    rho = rng.uniform(0.0, 0.035, 60)
    phi = rng.uniform(-math.pi, math.pi, 60)
    pts = apex + z[:, None] * uu + rho[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    pts = np.vstack([pts, apex + 0.02 * uu, apex - 0.004 * uu])   # on the axis: above the outlet, below it
    numbers = np.array([math.cos(alpha), math.sin(alpha), s_out])
    out = np.zeros_like(pts)
    _cone_vectors(np.ascontiguousarray(pts - apex), u, numbers, out)
    for p, d in zip(pts, out):
        foot = p - d
        rel = foot - apex
        fz = rel @ uu
        frho = np.linalg.norm(rel - fz * uu)
        assert frho == pytest.approx(fz * math.tan(alpha), abs=1e-12)   # on the cone
        assert fz * math.cos(alpha) + frho * math.sin(alpha) >= s_out - 1e-12    # at or above the outlet
        brute = _brute_distance(p, apex, u, alpha, s_out, 0.12)
        assert np.linalg.norm(d) == pytest.approx(brute, abs=1e-9)


def _on_generator(alpha, s, phi, lift, r):
    """The centre at distance `lift` from the upright cone's surface (apex at 0, axis +z) along
    the inward normal of the generator at azimuth phi and slant s; the unit normal and generator."""
    e = np.array([math.cos(phi), math.sin(phi), 0.0])
    z = np.array([0.0, 0.0, 1.0])
    gen = math.cos(alpha) * z + math.sin(alpha) * e
    n = math.sin(alpha) * z - math.cos(alpha) * e
    return s * gen + lift * n, n, gen


def test_sphere_pressed_on_the_cone_rests_at_the_hertz_overlap(ti_cpu):
    """Gravity along minus the wall's inward normal at one generator: the sphere rests at the
    Hertz overlap of m g (R* = r), where it started on the generator and in its meridian plane."""
    r, alpha, phi = 2.0e-3, math.radians(30.0), 0.8
    m = RHO * 4.0 / 3.0 * math.pi * r ** 3
    y_eff = physics.effective_young(Y, NU, Y, NU)
    p0, n, gen = _on_generator(alpha, 0.04, phi, r, r)
    w = world3d([sphere(r)], [p0], walls=[cone([0, 0, 0], [0, 0, 1], alpha, 5e-3)],
                bounds=(-0.05, -0.05, -0.01, 0.05, 0.05, 0.06), e=0.1, gravity=tuple(-G * n))
    w.set_local_damping(0.5)
    w.step(int(0.05 / float(w.dt[None])))
    p = w.state()["cluster_position"][0]
    lift = p @ n - 0.04 * (gen @ n)
    assert r - lift == pytest.approx(physics.hertz_static_overlap(m * G, r, y_eff), rel=1e-3)
    assert p @ gen == pytest.approx(0.04, abs=1e-9)                       # not moved along the generator
    assert abs(p @ np.array([-math.sin(phi), math.cos(phi), 0.0])) < 1e-9   # in its meridian plane
    assert w.wall_pairs() == {(0, 0)}


@pytest.mark.parametrize("mu_r", [0.0, 0.2])
def test_sphere_rolls_down_the_funnel_at_five_sevenths_g_cos(ti_cpu, mu_r):
    """An upright funnel of half angle 30 deg, the sphere at rest on its inside: it rolls down the
    generator towards the apex at 5/7 g (cos a - mu_r sin a) and stays in its meridian plane."""
    r, alpha, phi, s0 = 2.0e-3, math.radians(30.0), 2.1, 0.05
    m = RHO * 4.0 / 3.0 * math.pi * r ** 3
    y_eff = physics.effective_young(Y, NU, Y, NU)
    p0, n, gen = _on_generator(alpha, s0, phi, r - physics.hertz_static_overlap(m * G * math.sin(alpha), r, y_eff),
                               r)
    w = world3d([sphere(r)], [p0], walls=[cone([0, 0, 0], [0, 0, 1], alpha, 2e-3)],
                bounds=(-0.05, -0.05, -0.01, 0.05, 0.05, 0.06), e=0.3, mu=0.9, gravity=(0.0, 0.0, -G),
                tangential="mindlin")
    w.set_rolling(0.0, [mu_r])
    dt = float(w.dt[None])
    w.step(int(0.005 / dt))
    s_a = w.state()
    steps = int(0.03 / dt)
    w.step(steps)
    s_b = w.state()
    a = -((s_b["cluster_velocity"][0] - s_a["cluster_velocity"][0]) @ gen) / (steps * dt)
    assert a == pytest.approx(5.0 / 7.0 * G * (math.cos(alpha) - mu_r * math.sin(alpha)), rel=0.01)
    side = np.array([-math.sin(phi), math.cos(phi), 0.0])
    assert abs(s_b["cluster_position"][0] @ side) < 1e-9
    assert abs(s_b["cluster_velocity"][0] @ side) < 1e-9


def _pour(outlet, n=24, r=1.0e-3, seconds=0.25):
    """n spheres of radius r dropped into an upright funnel (half angle 30 deg, apex at 0, the
    outlet of radius `outlet`), a catch floor 8 mm below the outlet: the count that ran out, the
    count held inside the cone above the outlet, and the grains."""
    alpha = math.radians(30.0)
    z_out = outlet / math.tan(alpha)
    rng = np.random.default_rng(1)
    layer = [(x, y) for x in (-1, 0, 1) for y in (-1, 0, 1) if (x, y) != (0, 0)][:8]
    pos = np.array([[2.3 * r * x, 2.3 * r * y, z_out + 0.012 + 2.3 * r * k] for k in range(n // 8) for x, y in layer])
    pos[:, :2] += rng.uniform(-1e-4, 1e-4, (len(pos), 2))
    walls = [cone([0, 0, 0], [0, 0, 1], alpha, outlet), plane([0, 0, z_out - 0.008], [0, 0, 1]) + [0.0]]
    w = world3d([sphere(r)] * len(pos), pos, walls=walls, bounds=(-0.03, -0.03, z_out - 0.01, 0.03, 0.03, 0.05),
                e=0.3, mu=0.4, gravity=(0.0, 0.0, -G), tangential="mindlin")
    w.step(int(seconds / float(w.dt[None])))
    p = w.state()["cluster_position"]
    z, rho = p[:, 2], np.hypot(p[:, 0], p[:, 1])
    inside = (z > z_out) & (rho < z * math.tan(alpha))
    return int(np.sum(z < z_out)), int(np.sum(inside)), len(pos)


def test_grains_run_out_of_a_wide_outlet_and_stay_above_a_narrow_one(ti_cpu):
    """An outlet 7 grain diameters across lets all of them out; one of 0.8 r holds every grain."""
    out, held, n = _pour(7.0e-3)
    assert out == n and held == 0
    out, held, n = _pour(0.8e-3)
    assert out == 0 and held == n
