"""Rolling resistance (fields/laws.py ContactLaw.rolling): the constant directional torque
mu_r R* F_n against the relative rolling, regularised below the slip speed, against analytic
results of rigid-body mechanics.

A solid sphere (I = 2/5 m r^2) rolling without slip on a plane, resisted by the couple
M = mu_r r N (R* = r at a wall), with the friction F at the contact point, lever arm l:
    m a = F + m g sin(th),   I alpha = -F l - M,   a = alpha l   (rolling)
gives a = (m l^2 g sin(th) - M l) / (I + m l^2): on a level plane (th = 0, N = m g)
a = -5/7 mu_r g for l = r, the sphere stopping after v0^2 / (2 |a|); on an incline
(N = m g cos th) a = 5/7 g (sin th - mu_r cos th) where tan th > mu_r. Below (tan th < mu_r)
the couple holds it but for its regularisation's creep: R* |w| = (1 + z) v_reg tan th / mu_r,
z = dt mu_r R*^2 N / (v_reg I) (the couple's ramp, implicit). Off (mu_r = 0): 5/7 g sin th.
"""
import math

import numpy as np
import pytest

from test_engine3d import NU, RHO, Y, plane, sphere, world3d
from workbench import physics

R, G, MU_R = 2.0e-3, 9.81, 0.1
MASS = RHO * 4.0 / 3.0 * math.pi * R ** 3


def _on_plane(theta, mu_r, slip=1e-3):
    """One sphere resting (settled) on the plane z = 0 under gravity tilted by theta along x."""
    grav = (G * math.sin(theta), 0.0, -G * math.cos(theta))
    static = physics.hertz_static_overlap(MASS * G * math.cos(theta), R, physics.effective_young(Y, NU, Y, NU))
    w = world3d([sphere(R)], [[0.0, 0.0, R - static]], walls=[plane([0, 0, 0], [0, 0, 1])],
                bounds=(-0.01, -0.01, -0.01, 0.2, 0.01, 0.01), e=0.3, mu=0.5, gravity=grav,
                tangential="mindlin", slip_velocity=slip)
    w.set_rolling(mu_r, [mu_r])
    return w


def _lever(w):
    """The contact point's lever arm, r - delta / 2, m."""
    z = w.state()["cluster_position"][0, 2]
    return R - 0.5 * (R - z)


def test_sphere_rolling_on_a_level_plane_stops_at_the_analytic_distance(ti_cpu):
    """Spin-matched v0 = omega r on a level plane: the speed falls at 5/7 mu_r g (l/r corrected)
    and the sphere stops v0^2 / (2 |a|) on; the spin follows v / l throughout."""
    v0 = 0.05
    w = _on_plane(0.0, MU_R)
    dt = float(w.dt[None])
    w.step(int(0.005 / dt))                  # settle onto the plane
    s = w.state()
    lever = _lever(w)
    w.set_state(s["cluster_position"], s["cluster_orientation"], np.array([[v0, 0.0, 0.0]]),
                np.array([[0.0, v0 / lever, 0.0]]))
    x0 = s["cluster_position"][0, 0]
    a_ref = -MU_R * R * MASS * G * lever / (2.0 / 5.0 * MASS * R ** 2 + MASS * lever ** 2)
    assert a_ref == pytest.approx(-5.0 / 7.0 * MU_R * G, rel=1e-3)
    t_stop = v0 / -a_ref
    chunk = int(0.1 * t_stop / dt)
    times, speeds = [], []
    for k in range(8):                       # while it rolls: v(t) against a straight line
        w.step(chunk)
        st = w.state()
        times.append((k + 1) * chunk * dt)
        speeds.append(st["cluster_velocity"][0, 0])
        assert st["cluster_omega"][0, 1] * lever == pytest.approx(speeds[-1], rel=2e-3, abs=1e-5)
    slope = np.polyfit(times, speeds, 1)[0]
    assert slope == pytest.approx(a_ref, rel=5e-3)
    w.step(int(0.5 * t_stop / dt))           # well past the stop
    st = w.state()
    assert abs(st["cluster_velocity"][0, 0]) < 1e-4 * v0
    assert st["cluster_position"][0, 0] - x0 == pytest.approx(v0 ** 2 / (2.0 * -a_ref), rel=5e-3)


@pytest.mark.parametrize("tan_ratio", [1.5, 3.0])
def test_sphere_rolls_down_an_incline_steeper_than_mu_r(ti_cpu, tan_ratio):
    """tan th = 1.5 and 3 mu_r: the sphere rolls down at 5/7 g (sin th - mu_r cos th), spinning at v / l."""
    theta = math.atan(tan_ratio * MU_R)
    w = _on_plane(theta, MU_R)
    dt = float(w.dt[None])
    w.step(int(0.01 / dt))
    s0 = w.state()
    steps = int(0.04 / dt)
    w.step(steps)
    s1 = w.state()
    a = (s1["cluster_velocity"][0, 0] - s0["cluster_velocity"][0, 0]) / (steps * dt)
    assert a == pytest.approx(5.0 / 7.0 * G * (math.sin(theta) - MU_R * math.cos(theta)), rel=0.01)
    assert s1["cluster_omega"][0, 1] * _lever(w) == pytest.approx(s1["cluster_velocity"][0, 0], rel=2e-3)


@pytest.mark.parametrize("tan_ratio", [0.3, 0.7])
def test_sphere_on_an_incline_below_mu_r_is_held(ti_cpu, tan_ratio):
    """tan th = 0.3 and 0.7 mu_r: the couple holds the sphere; it creeps at the regularisation's
    steady R* w = (1 + z) v_reg tan th / mu_r, z = dt mu_r R*^2 N / (v_reg I), not accelerating."""
    theta, slip = math.atan(tan_ratio * MU_R), 1e-4
    w = _on_plane(theta, MU_R, slip=slip)
    dt = float(w.dt[None])
    w.step(int(0.02 / dt))
    s0 = w.state()
    steps = int(0.02 / dt)
    w.step(steps)
    s1 = w.state()
    z = dt * MU_R * R ** 2 * MASS * G * math.cos(theta) / (slip * 2.0 / 5.0 * MASS * R ** 2)
    creep = (1.0 + z) * slip * math.tan(theta) / MU_R
    assert s1["cluster_omega"][0, 1] * R == pytest.approx(creep, rel=0.01)
    moved = s1["cluster_position"][0, 0] - s0["cluster_position"][0, 0]
    assert moved == pytest.approx(creep * steps * dt * _lever(w) / R, rel=0.01)
    # without the couple it would have rolled 5/7 g sin th t^2 / 2 by now: 3 orders more
    assert moved < 1e-2 * 5.0 / 7.0 * G * math.sin(theta) * 0.04 ** 2 / 2


def test_without_rolling_resistance_the_sphere_rolls_at_five_sevenths_g_sin(ti_cpu):
    """mu_r = 0 everywhere (the couple not compiled in): 5/7 g sin th below the old threshold too."""
    theta = math.atan(0.5 * MU_R)
    w = _on_plane(theta, 0.0)
    assert not w.rolling
    dt = float(w.dt[None])
    w.step(int(0.01 / dt))
    s0 = w.state()
    steps = int(0.04 / dt)
    w.step(steps)
    a = (w.state()["cluster_velocity"][0, 0] - s0["cluster_velocity"][0, 0]) / (steps * dt)
    assert a == pytest.approx(5.0 / 7.0 * G * math.sin(theta), rel=0.01)


def test_pair_couples_keep_the_angular_momentum(ti_cpu):
    """Two spinning spheres colliding off-centre with friction and rolling resistance: every
    contact's couple is equal and opposite, so the total angular momentum about the origin,
    sum of x x m v + I w, is kept (to the rounding of the step), while the spins are changed."""
    r1, r2 = 2.0e-3, 1.5e-3
    w = world3d([sphere(r1), sphere(r2)], [[0.0, 0.0, 0.0], [3.4e-3, 0.6e-3, 0.3e-3]],
                velocity=[[0.3, 0.0, 0.0], [-0.2, 0.05, 0.0]], omega=[[0.0, 0.0, 400.0], [300.0, -200.0, 0.0]],
                mu=0.5, tangential="mindlin", e=0.5)
    w.set_rolling(0.3, [])

    def momentum(st):
        out = np.zeros(3)
        for k, r in enumerate((r1, r2)):
            m = RHO * 4.0 / 3.0 * math.pi * r ** 3
            out += m * np.cross(st["cluster_position"][k], st["cluster_velocity"][k])
            out += 2.0 / 5.0 * m * r * r * st["cluster_omega"][k]
        return out
    st0 = w.state()
    w.step(4000)
    st1 = w.state()
    assert not np.allclose(st0["cluster_omega"], st1["cluster_omega"], rtol=0.05)   # they met
    scale = float(np.linalg.norm(momentum(st0)))
    assert np.linalg.norm(momentum(st1) - momentum(st0)) < 1e-9 * scale


def test_rolling_coefficients_are_checked(ti_cpu):
    w = _on_plane(0.0, 0.0)
    with pytest.raises(ValueError, match="mu_r >= 0"):
        w.set_rolling(-0.1, [0.0])
    with pytest.raises(ValueError, match="1 walls"):
        w.set_rolling(0.1, [])
    w.step(10)
    with pytest.raises(RuntimeError, match="before the first step"):
        w.set_rolling(0.1, [0.1])


def _floor_disk_run(mu_r, v0):
    """A 2-D run (contact.rolling cdt) of one disk settled on a floor, then given v0 along it, spin matched."""
    from helpers import explicit_tree, make_run
    rolling = {"model": "cdt", "friction": mu_r} if mu_r else {}
    tree = explicit_tree([[0.05, 2.5e-3]], radius=2.5e-3, young=5.0e7, restitution=0.2, density=2500.0,
                         poisson=0.3, friction=0.5, gravity=(0.0, -G), walls=["floor"], width=1.0, height=0.05,
                         contact={"tangential": "mindlin", "slip_velocity": 1e-4, "rolling": rolling})
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    w = run.world
    dt = run.ctl.timestep.dt
    w.step(int(round(0.02 / dt)))
    s = w.state()
    lever = 2.5e-3 - 0.5 * (2.5e-3 - s["cluster_position"][0, 1])
    w.set_state(s["cluster_position"], s["cluster_angle"], np.array([[v0, 0.0]]), np.array([-v0 / lever]))
    return run, dt, lever, s["cluster_position"][0, 0]


def test_disk_rolling_on_a_floor_stops_at_the_analytic_distance(ti_cpu):
    """2-D, a preset's contact.rolling {model: cdt, friction: 0.1}: a disk rolling on the floor
    decelerates at mu_r g m r l / (I + m l^2) (its own mass model's I) and stops v0^2 / (2 |a|) on."""
    v0, mu_r, r = 0.03, 0.1, 2.5e-3
    run, dt, lever, x0 = _floor_disk_run(mu_r, v0)
    assert run.world.rolling
    topo = run.bed.topology
    m, inertia = float(topo.cluster_mass[0]), float(np.ravel(topo.cluster_inertia)[0])
    a_ref = -mu_r * r * m * G * lever / (inertia + m * lever ** 2)
    t_stop = v0 / -a_ref
    chunk = int(0.1 * t_stop / dt)
    times, speeds = [], []
    for k in range(8):
        run.world.step(chunk)
        times.append((k + 1) * chunk * dt)
        speeds.append(run.world.state()["cluster_velocity"][0, 0])
    assert np.polyfit(times, speeds, 1)[0] == pytest.approx(a_ref, rel=5e-3)
    run.world.step(int(0.5 * t_stop / dt))
    st = run.world.state()
    assert abs(st["cluster_velocity"][0, 0]) < 1e-4 * v0
    assert st["cluster_position"][0, 0] - x0 == pytest.approx(v0 ** 2 / (2.0 * -a_ref), rel=5e-3)


def test_rolling_preset_keys_are_checked():
    from workbench import preset
    from workbench.errors import PresetError

    grains = [{"count": 10, "radius": 1e-3}]

    def load(rolling):
        return preset.from_tree({"grains": grains, "contact": {"rolling": rolling}}, "<test>")
    p = load({"model": "cdt", "friction": 0.1})
    from workbench.contact_laws import rolling_coefficients
    assert rolling_coefficients(p.contact) == (0.1, 0.1)
    assert rolling_coefficients(load({"model": "cdt", "friction": 0.1, "wall_friction": 0.3}).contact) == (0.1, 0.3)
    assert rolling_coefficients(preset.from_tree({"grains": grains}, "<test>").contact) == (0.0, 0.0)
    cases = [({"model": "epsd"}, "contact.rolling.model"),
             ({"model": "cdt", "friction": -0.1}, "contact.rolling.friction"),
             ({"model": "cdt"}, "contact.rolling.friction"),
             ({"friction": 0.1}, "contact.rolling.friction"),
             ({"model": "cdt", "friction": 0.1, "spin": 1}, "contact.rolling.spin")]
    for rolling, key in cases:
        with pytest.raises(PresetError) as err:
            load(rolling)
        text = str(err.value)
        assert key in text and "\n" not in text, text


def test_the_lammps_deck_refuses_rolling_resistance():
    """The deck translates the engine's own laws; LAMMPS has no constant directional torque."""
    from workbench import preset
    from workbench.errors import WorkbenchError
    from workbench.exports.lammps import lammps_laws
    p = preset.from_tree({"grains": [{"count": 10, "radius": 1e-3}],
                          "contact": {"rolling": {"model": "cdt", "friction": 0.1}}}, "<test>")
    with pytest.raises(WorkbenchError, match="contact.rolling.model = cdt"):
        lammps_laws(p, None, 0.01, p.material.young, p.material.restitution)
    for export in ("lammps", "lammps-deck"):    # refused with the preset, before the run
        with pytest.raises(WorkbenchError, match="output.exports") as err:
            preset.from_tree({"grains": [{"count": 10, "radius": 1e-3}], "output": {"exports": [export]},
                              "contact": {"rolling": {"model": "cdt", "friction": 0.1}}}, "<test>")
        assert "\n" not in str(err.value)


def test_stepping_paths_give_the_same_bits_with_rolling_resistance(ti_cpu):
    """Serial, threads and launches with the rolling couples at pairs and walls: the same state,
    bit for bit (each pair's couple is summed in the one order of its force, on both sides)."""
    from test_engine3d import _random_bed
    shapes, pos, q, v, om, walls, bounds = _random_bed(80)
    states = []
    for stepping in ("serial", "threads", "launches"):
        w = world3d(shapes, pos, walls=walls, velocity=v, omega=om, orientation=q, bounds=bounds,
                    gravity=(0, 0, -9.81), mu=0.3, tangential="mindlin", stepping=stepping)
        w.set_rolling(0.2, [0.3] * len(walls))
        w.step(20000)   # (0.07 s: the lowest layer on the floor, the bed colliding)
        pairs = w.contact_forces()[0]
        assert np.any(pairs[:, 1] >= 0) and np.any(pairs[:, 1] < 0)   # touching pairs and walls
        states.append({**w.state(), "L": w.live(w.ang_mom)})
    for k in states[0]:
        for other in states[1:]:
            assert np.array_equal(states[0][k], other[k]), k
