"""The tangential laws at a contact: frictionless contacts, the Coulomb cap, the regularised creep.

Oracles:
- mu = 0: no tangential force at all, so a disk sliding on a frictionless floor or
  past a frictionless disk keeps its tangential velocity and never turns
  (ICA paper Eq. (5) with mu = 0; PHYSICS.md "Tangential force").
- |F_t| <= mu F_n at every contact, the tangential dashpot included (PHYSICS.md:
  the cap; a sticking contact's dashpot must not push it beyond).
- Regularised Coulomb, |F_t| = mu F_n |v_t| / v_reg below the slip speed v_reg:
  a block on an incline with tan th < mu creeps at the steady speed where the ramp
  balances the downhill load, mu (m g cos th) v / v_reg = m g sin th, so
  v = v_reg tan th / mu, for any split of the load between its contacts
  (each carries mu N_k v / v_reg, the N_k sum to m g cos th).
- The ramp integrated implicitly per contact: that steady speed at any step, the
  rule's included, where the ramp's slope mu F_n / v_reg over the contact point's
  mass exceeds 1 / dt many times; and the ramp adds nothing to the step's demand,
  which is then the normal dashpot's alone for a disk resting on a floor.
"""
import math

import numpy as np
import pytest

from helpers import explicit_tree, make_run
from workbench import shapes

G = 9.81
R, RHO, Y, NU = 2.5e-3, 2500.0, 5.0e7, 0.3


def _floor_disk(tangential, mu, v0, **sections):
    """One disk resting (at its Hertz overlap, settled first) on a floor, then given v0 along the floor."""
    tree = explicit_tree([[0.05, R]], radius=R, young=Y, restitution=0.2, density=RHO, poisson=NU,
                         friction=mu, gravity=(0.0, -G), walls=["floor"], width=1.0, height=0.05,
                         contact={"tangential": tangential}, **sections)
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    w = run.world
    dt = run.ctl.timestep.dt
    w.step(int(round(0.05 / dt)))              # settle on the floor
    s = w.state()
    w.set_state(s["cluster_position"], s["cluster_angle"], np.array([[v0, 0.0]]), np.zeros(1))
    return run


@pytest.mark.parametrize("tangential", ["coulomb", "mindlin"])
def test_frictionless_disk_slides_on_a_frictionless_floor(ti_cpu, tangential):
    """mu = 0: a disk sliding at 0.01 m/s on the floor keeps v_x and omega = 0 exactly, and
    contact_forces() reports no tangential force (the floor's normal is exactly +y)."""
    v0 = 0.01
    run = _floor_disk(tangential, 0.0, v0)
    w = run.world
    pairs, f, _ = w.contact_forces()           # the first evaluation, at the sliding start
    assert pairs.tolist() == [[0, -1]], f"the disk must touch the floor only: {pairs.tolist()}"
    assert f[0, 0] == 0.0, f"{tangential}, mu = 0: tangential force {f[0, 0]:.3e} N at the first evaluation"
    for _ in range(5):
        w.step(200)
        s = w.state()
        assert s["cluster_velocity"][0, 0] == v0, \
            f"{tangential}, mu = 0: v_x = {s['cluster_velocity'][0, 0]!r}, expected exactly {v0} (a_x = 0)"
        assert s["cluster_omega"][0] == 0.0, f"{tangential}, mu = 0: omega = {s['cluster_omega'][0]!r}, expected 0"
        _, f, _ = w.contact_forces()
        assert f[0, 0] == 0.0, f"{tangential}, mu = 0: tangential force {f[0, 0]:.3e} N, expected 0"
        assert f[0, 1] > 0.0


@pytest.mark.parametrize("tangential", ["coulomb", "mindlin"])
def test_frictionless_disks_slide_past_each_other(ti_cpu, tangential):
    """mu = 0, no gravity: two overlapping disks sliding past each other at 0.01 m/s exchange
    only normal force: no torque (omega stays ~0), tangential force ~0 to rounding."""
    d = 2.0 * R - 2.0e-5
    tree = explicit_tree([[0.04, 0.025], [0.04 + d, 0.025]], velocities=[[0.0, 0.0], [0.0, 0.01]],
                         radius=R, young=Y, restitution=0.2, density=RHO, poisson=NU, friction=0.0,
                         width=0.1, height=0.05, contact={"tangential": tangential})
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    w = run.world
    m = float(run.bed.topology.cluster_mass[0])
    for _ in range(6):
        pairs, f, _ = w.contact_forces()
        if len(pairs) == 0:
            break
        s = w.state()
        x = s["element_position"]
        n = (x[0] - x[1]) / np.linalg.norm(x[0] - x[1])
        ft = f[0, 0] * -n[1] + f[0, 1] * n[0]
        fn = f[0] @ n
        assert abs(ft) <= 1e-12 * abs(fn), f"{tangential}, mu = 0: tangential force {ft:.3e} N beside F_n = {fn:.3e} N"
        w.step(5)
    s = w.state()
    # a dashpot 2 sqrt(5/6) |beta| sqrt(k_t m_t) would turn them at ~1e2 rad/s within these steps
    spin = np.abs(s["cluster_omega"]).max()
    assert spin < 1e-9, f"{tangential}, mu = 0: the disks turned, omega = {spin:.3e} rad/s, expected ~0"
    p = m * s["cluster_velocity"].sum(axis=0)
    assert p[1] == pytest.approx(m * 0.01, rel=1e-12), "momentum is conserved"


def test_mindlin_dashpot_keeps_the_force_within_mu_fn(ti_cpu):
    """mu = 0.1: a disk set sliding at 0.01 m/s on the floor (history 0, dashpot ~12 m/s^2 x m
    beside the cap mu g m ~1 m/s^2 x m): |F_t| <= mu F_n at every evaluation."""
    mu = 0.1
    run = _floor_disk("mindlin", mu, 0.01)
    w = run.world
    dt = run.ctl.timestep.dt
    worst = 0.0
    for _ in range(int(round(0.002 / dt))):
        _, f, _ = w.contact_forces()
        worst = max(worst, abs(f[0, 0]) / (mu * f[0, 1]))
        w.step(1)
    assert worst <= 1.0 + 1e-12, f"|F_t| / (mu F_n) reached {worst:.4f}: the dashpot pushed it past the cap"


# ------------------------------------------------------------------ the regularised Coulomb creep
ELL_A, ELL_B, INC_Y, INC_RHO, INC_NU = 6.0e-3, 2.0e-3, 5.0e7, 2200.0, 0.3
V_REG = 1.0e-4


def _creep(theta, mu, v_reg=V_REG):
    """A 3-element glued ellipse on a floor tilted by theta, resting on its centre and downhill
    end elements, coulomb at slip speed v_reg, at the rule's step: its mean downhill speed over 0.1 s after settling
    0.15 s, the run and the largest contact slope over m_t times dt."""
    off, rad = shapes.inscribed_elements(ELL_A, ELL_B, 3)
    tilt = math.asin((rad[1] - rad[2]) / off[2])      # centre and +x end element both on the floor
    gravity = (G * math.sin(theta), -G * math.cos(theta))
    tree = explicit_tree([[0.05, 2.46e-3]], shape="ellipse", semi_axes=[ELL_A, ELL_B], elements=3,
                         angles=[-tilt], young=INC_Y, restitution=0.2, density=INC_RHO,
                         poisson=INC_NU, friction=mu, gravity=gravity, walls=["floor"],
                         width=2.0, height=0.05,
                         contact={"tangential": "coulomb", "slip_velocity": v_reg})
    run = make_run(tree)
    run.start()
    w = run.world
    dt = run.ctl.timestep.dt
    w.step(int(round(0.15 / dt)))
    s1 = w.state()
    n = int(round(0.1 / dt))
    w.step(n)
    s2 = w.state()
    pairs, f, _ = w.contact_forces()
    assert np.all(pairs[:, 1] < 0) and len(pairs) == 2, f"two floor contacts expected, got {pairs.tolist()}"
    topo = run.bed.topology
    m, inertia = float(topo.cluster_mass[0]), float(topo.cluster_inertia[0])
    # the steepest ramp: mu F_n / v_reg over the contact point's tangential mass (floor: t = x)
    arms = [s2["element_position"][i] - s2["cluster_position"][0] for i in pairs[:, 0]]
    x_max = max(mu * fk[1] / v_reg * (1.0 / m + (r[1] - rad[i]) ** 2 / inertia) * dt
                for fk, r, i in zip(f, arms, pairs[:, 0]))
    speed = (s2["cluster_position"][0, 0] - s1["cluster_position"][0, 0]) / (n * dt)
    turn = abs(s2["cluster_angle"][0] - s1["cluster_angle"][0])
    return speed, turn, run, x_max


@pytest.mark.parametrize("theta_deg", [8.0, 16.0])
def test_coulomb_creep_speed_is_v_reg_tan_theta_over_mu(ti_cpu, theta_deg):
    """tan th < mu: the regularised block creeps at v_reg tan th / mu (0.5 %; measured: exact to 1e-5),
    without turning."""
    th, mu = math.radians(theta_deg), 0.5
    assert math.tan(th) < mu
    speed, turn, _, _ = _creep(th, mu)
    expected = V_REG * math.tan(th) / mu
    assert speed == pytest.approx(expected, rel=0.005), \
        f"creep at {theta_deg} deg: {speed:.5e} m/s, expected v_reg tan th / mu = {expected:.5e} m/s +- 0.5 %"
    assert turn < 1e-4, f"the block must creep without turning: {turn:.3e} rad in 0.1 s"


def test_coulomb_creep_is_exact_at_steps_beyond_the_explicit_ramp(ti_cpu):
    """v_reg = 2 um/s: at the rule's step dt x mu F_n / (v_reg m_t) >> 1 (an explicit ramp's
    limit is about 1), and the implicit ramp still gives the steady creep v_reg tan th / mu (0.5 %)."""
    th, mu, v_reg = math.radians(12.0), 0.5, 2.0e-6
    speed, turn, run, x_max = _creep(th, mu, v_reg)
    assert x_max > 10.0, f"the step must be far beyond the explicit ramp's: dt x slope / m_t = {x_max:.3g}"
    expected = v_reg * math.tan(th) / mu
    assert speed == pytest.approx(expected, rel=0.005), \
        f"creep at dt x slope / m_t = {x_max:.3g}: {speed:.5e} m/s, expected v_reg tan th / mu = {expected:.5e} m/s +- 0.5 %"
    assert turn < 1e-5, f"the block must creep without turning: {turn:.3e} rad in 0.1 s"
    assert run.world.guarded_contact_steps == 0, "the last-resort guard must not act"


def test_coulomb_ramp_adds_nothing_to_the_step_demand(ti_cpu):
    """A coulomb disk resting on a floor: the step's damping demand is the normal dashpot's
    c_n / m alone, c_n = 2 sqrt(5/6) |beta| sqrt(2 Y* m) (R* delta)^(1/4) (tsuji, R* = r, the
    contact point's normal mass m: the lever r x n is 0), not the ramp's mu F_n / (v_reg m_t)."""
    run = _floor_disk("coulomb", 0.5, 0.0)
    w = run.world
    w.step(1000)
    w.stability()
    w.step(100)
    damp, _ = w.stability()
    s = w.state()
    delta = R - s["element_position"][0, 1]
    m = float(run.bed.topology.cluster_mass[0])
    law = run.ctl.laws.wall
    c_n = 2.0 * math.sqrt(5.0 / 6.0) * abs(law.beta) * math.sqrt(2.0 * law.y_eff * m) * (R * delta) ** 0.25
    assert damp == pytest.approx(c_n / m, rel=1e-3), \
        f"damping demand {damp:.5g} 1/s, expected the normal dashpot's c_n / m = {c_n / m:.5g} 1/s"


@pytest.mark.slow
def test_a_coulomb_bed_far_beyond_the_explicit_ramp_packs_in_force_balance(ti_cpu):
    """tiny_ica with coulomb (v_reg = 1e-4 m/s) at its rule's step, where dt x a body's sum of
    ramp slopes c / m_t (Lambda) is ~80: it packs at rest in force balance (Yade's unbalanced
    force, workbench.measure), the guard idle. With each contact answering only for its own
    slope (z = dt c / m_t) the ramps of one body over-correct it together: the bed chattered
    (unbalanced force 0.18 at 1.2 s) and never packed."""
    from workbench.run import Run
    from workbench import preset
    run = Run(preset.load("presets/tiny_ica.yaml", ["contact.tangential=coulomb"]), None)
    s = run.run()
    lam_dt = s["timestep"]["dt"] * float(np.max(run.world.ramp_prev.to_numpy()))
    assert lam_dt > 10.0, f"the bed must be far beyond an explicit ramp's step: dt x Lambda = {lam_dt:.3g}"
    assert s["packed"], f"not packed by {s['sim_time_s']:.2f} s (unbalanced force {s['unbalanced_force']:.3g})"
    assert s["unbalanced_force"] < 0.03, f"unbalanced force {s['unbalanced_force']:.3g}, expected < 0.03"
    assert s["guarded_contact_steps"] == 0
