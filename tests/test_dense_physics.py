"""Contact physics of clumps and dense beds: what isolated head-on disk pairs do not show.

- Damping sized with the contact point's effective mass: a rigid clump realises
  Newton's restitution e at its contact point for any impact geometry.
- The step rule's contact time uses that mass (tip-tip contacts get their 50 steps).
- Priming the forces at t uses the current velocities and adds no history increment.
- The blow-up guard's energy budget follows the gravity vector.
- A default run resolves every dashpot: the last-resort guard does not bind.
"""
import math

import numpy as np
import pytest

from helpers import explicit_tree, make_run
from workbench import physics, shapes
from workbench.engine import gravity_work_bound

A, B, N_EL = 7.5e-3, 2.5e-3, 9          # the paper's grain
RHO, Y, NU = 2600.0, 6.5e10, 0.25     # real glass: contacts short enough to be impulsive
V0 = 0.01                                # approach speed, m/s: slow, so the contact is impulsive (see below)
GAP = 2e-7                               # initial clearance, m


def _elements(pos, angle, offsets):
    c, s = math.cos(angle), math.sin(angle)
    return np.asarray(pos) + offsets @ np.array([[c, s], [-s, c]])


def _touch_distance(angles, lateral, direction, offsets, radii):
    """Separation s along `direction` (unit) at which body 2, at s * direction + lateral, first touches body 1."""
    d = np.asarray(direction, dtype=float)
    p1 = _elements([0.0, 0.0], angles[0], offsets)

    def gap(s):
        p2 = _elements(s * d + np.asarray(lateral), angles[1], offsets)
        dist = np.hypot(*(p1[:, None, :] - p2[None, :, :]).transpose(2, 0, 1))
        return float(np.min(dist - radii[:, None] - radii[None, :]))

    lo, hi = 0.0, 4.0 * A
    assert gap(hi) > 0.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if gap(mid) > 0.0:
            hi = mid
        else:
            lo = mid
    return hi


def _contact_point_cor(run, walls):
    """Step until the bodies separate; the contact-point COR from the momentum change alone.

    A frictionless impulse J n gives dp_i = +-J n and dL_i = +-J (r_i x n), so n and the
    lever terms (r_i x n) = dL_i / (n . dp_i) come out of the before/after velocities
    exactly; u = sum_i sign_i (n . v_i + omega_i (r_i x n)) is the contact point's normal
    relative velocity, before and after (PHYSICS.md "Clumps respond with the contact
    point's mass"). That is Newton's COR of the impulsive limit; over a contact of finite
    duration the bodies turn and the contact point moves (centripetal terms ~ omega^2 r),
    an error that falls as V0^0.8 (measured: tip-tip at e = 0.02, Y = 6.5e10 Pa: -9.4 %
    at 0.1 m/s, -3.8 % at 0.03 m/s), hence hard glass at 0.01 m/s.
    """
    w, m, inertia = run.world, run.bed.topology.cluster_mass, run.bed.topology.cluster_inertia
    s0 = w.state()
    touched, free, steps_in_contact = False, 0, 0
    for _ in range(40000):
        w.step(1)
        n_touch = len(w.contacts())
        if n_touch:
            touched, free = True, 0
            steps_in_contact += 1
            assert n_touch == 1, "one element contact at a time, or the impulse is not at one point"
        elif touched:
            free += 1
            if free >= 20:
                break
    assert touched and free >= 20, "the bodies must collide and separate"
    s1 = w.state()
    dp = m[:, None] * (s1["cluster_velocity"] - s0["cluster_velocity"])
    dl = inertia * (s1["cluster_omega"] - s0["cluster_omega"])
    n = dp[0] / np.hypot(*dp[0])
    lever = dl / (dp @ n)

    def u(s):
        pt = s["cluster_velocity"] @ n + s["cluster_omega"] * lever
        return pt[0] if walls else pt[0] - pt[1]

    return -u(s1) / u(s0), steps_in_contact, float(np.max(np.abs(lever)))


def _body_mass_cor(e, m_body_eff, m_point_eff):
    """The contact-point COR a dashpot sized with the bodies' m* gives (PHYSICS.md): exp(-pi z / sqrt(1 - z^2)),
    z = |beta| sqrt(m* / m_n) -- what the engine did before; shown to differ, so the test can fail."""
    z = min(abs(physics.beta_of_restitution(e)) * math.sqrt(m_body_eff / m_point_eff), 0.999999)
    return math.exp(-math.pi * z / math.sqrt(1.0 - z * z))


GEOMETRIES = {
    # name: (angles, approach direction of body 2 towards body 1, lateral offset of body 2)
    "tip-tip off-axis": ((0.0, 0.0), (math.cos(0.6), math.sin(0.6)), (2.0 * 6.6667e-3, 0.0)),
    "tip-side off-centre": ((0.0, math.pi / 2), (1.0, 0.0), (0.0, -3.3e-3)),
    "side-side crossed": ((0.0, 0.5), (0.0, 1.0), (4.0e-3, 0.0)),
}


@pytest.mark.parametrize("e", [0.02, 0.2, 0.7])
@pytest.mark.parametrize("geometry", sorted(GEOMETRIES))
def test_clump_impact_realises_e_at_the_contact_point(ti_cpu, geometry, e):
    angles, direction, lateral = GEOMETRIES[geometry]
    offsets, radii = shapes.inscribed_elements(A, B, N_EL)
    offsets = np.column_stack([offsets, np.zeros_like(offsets)])
    s = _touch_distance(angles, lateral, direction, offsets, radii)
    c1 = np.array([0.05, 0.05])
    c2 = c1 + (s + GAP) * np.asarray(direction) + np.asarray(lateral)
    vel = [[0.0, 0.0], list(-V0 * np.asarray(direction))]
    tree = explicit_tree([c1, c2], vel, shape="ellipse", semi_axes=[A, B], elements=N_EL, angles=list(angles),
                         young=Y, restitution=e, density=RHO, poisson=NU, friction=0.0, walls=[],
                         timestep={"v_max": V0})
    run = make_run(tree)
    run.start()
    cor, steps, lever = _contact_point_cor(run, walls=False)
    assert lever > 1e-3, f"{geometry}: the impact must be eccentric (lever {lever:.2e} m) to test the clump mass"
    assert cor == pytest.approx(e, rel=0.02), \
        f"{geometry}: contact-point COR {cor:.5f}, asked {e} (within 2 %); {steps} steps in contact"
    m, inertia = run.bed.topology.cluster_mass, run.bed.topology.cluster_inertia
    m_n = 1.0 / np.sum(1.0 / m + lever ** 2 / inertia)
    assert abs(_body_mass_cor(e, 0.5 * m[0], m_n) - e) > 0.1 * e, "body-mass damping would fail this test"


@pytest.mark.parametrize("e", [0.02, 0.2, 0.7])
def test_tilted_ellipse_on_the_floor_realises_e(ti_cpu, e):
    """An ellipse at 35 degrees falls onto the floor on its lower tip: COR e at the contact point."""
    angle = math.radians(35.0)
    offsets, radii = shapes.inscribed_elements(A, B, N_EL)
    lowest = float(np.min(-np.sin(angle) * np.abs(offsets) - radii))   # the lower tip element's bottom
    y = 0.02
    tree = explicit_tree([[0.05, y]], [[0.0, -V0]], shape="ellipse", semi_axes=[A, B],
                         elements=N_EL, angles=[angle], young=Y, restitution=e, density=RHO, poisson=NU,
                         friction=0.0, walls=[], timestep={"v_max": V0})
    floor = y + lowest - GAP
    tree["container"]["segments"] = [[0.0, floor, 0.1, floor]]
    run = make_run(tree)
    run.start()
    cor, steps, lever = _contact_point_cor(run, walls=True)
    assert lever > 4e-3
    assert cor == pytest.approx(e, rel=0.02), f"ellipse on the floor: contact-point COR {cor:.5f}, asked {e}"
    m, inertia = run.bed.topology.cluster_mass[0], run.bed.topology.cluster_inertia[0]
    assert abs(_body_mass_cor(e, m, 1.0 / (1.0 / m + lever ** 2 / inertia)) - e) > 0.1 * e


def test_contact_point_mass_of_the_paper_grain():
    """Tip element touched on its side: 1/m_pt = 1/m + x_tip^2 / I (PHYSICS.md: about m / 4.5)."""
    g = shapes.make_ellipse(A, B, N_EL, RHO)
    offsets, _ = shapes.inscribed_elements(A, B, N_EL)
    m_pt = physics.contact_point_mass(np.array([g.mass]), np.array([g.inertia]),
                                      np.column_stack([offsets, 0 * offsets]), np.zeros(N_EL, dtype=int))[0]
    x_tip = (A * A - B * B) / A
    assert m_pt == pytest.approx(1.0 / (1.0 / g.mass + x_tip ** 2 / g.inertia), rel=1e-12)
    assert 4.4 < g.mass / m_pt < 4.7


def test_tip_tip_contact_gets_its_steps(ti_cpu):
    """The rule's contact time uses the lightest contact points: a tip-tip impact at v_max lasts >= 50 steps
    (with the bodies' m* / 2 it would not)."""
    angles, direction, lateral = GEOMETRIES["tip-tip off-axis"]
    offsets, radii = shapes.inscribed_elements(A, B, N_EL)
    offsets2 = np.column_stack([offsets, 0 * offsets])
    s = _touch_distance(angles, lateral, direction, offsets2, radii)
    c1 = np.array([0.05, 0.05])
    c2 = c1 + (s + GAP) * np.asarray(direction) + np.asarray(lateral)
    tree = explicit_tree([c1, c2], [[0.0, 0.0], list(-V0 * np.asarray(direction))], shape="ellipse",
                         semi_axes=[A, B], elements=N_EL, angles=list(angles), young=Y, restitution=1.0,
                         density=RHO, poisson=NU, friction=0.0, walls=[],
                         timestep={"v_max": V0, "rayleigh_fraction": 1.0})
    run = make_run(tree)
    run.start()
    ts = run.ctl.timestep
    assert ts.limit == "contact"
    cor, steps, lever = _contact_point_cor(run, walls=False)
    assert steps >= 50, f"a tip-tip contact at v_max lasted {steps} steps, the rule promises 50"
    assert cor == pytest.approx(1.0, abs=2e-3)
    topo = run.bed.topology
    y_eff = physics.effective_young(Y, NU, Y, NU)
    dt_body_mass = physics.hertz_contact_time(0.5 * topo.cluster_mass.min(), 0.5 * topo.element_radius.min(),
                                              y_eff, V0) / 50.0
    assert steps * ts.dt / dt_body_mass < 50, "the body-mass rule gives fewer steps (the test can fail)"


# ------------------------------------------------------------------ priming
FLOOR = 0.01   # a floor segment this high, so that a grain may start pressed into it inside the box


# Each stepping path primes in its own code: the CPU's serial and threaded kernels as a step -1
# of their chunk, the launches in kernels of their own (World.prime).
PATHS = ["serial", "threads", "launches"]


def _resting_disk(tangential, vx=0.0, vy=0.0, overlap=2e-5, restitution=0.2, friction=0.5, stepping="auto"):
    r = 2.5e-3
    tree = explicit_tree([[0.05, FLOOR + r - overlap]], [[vx, vy]], radius=r, young=6.5e6,
                         restitution=restitution, friction=friction, gravity=(0.0, -9.81), walls=[],
                         contact={"tangential": tangential})
    tree["container"]["segments"] = [[0.0, FLOOR, 0.1, FLOOR]]
    tree["engine"] = {"stepping": stepping}
    run = make_run(tree)
    run.start()
    assert stepping == "auto" or run.world.stepping == stepping
    return run, r


@pytest.mark.parametrize("stepping", PATHS)
def test_prime_damps_with_the_current_velocity(ti_cpu, stepping):
    """Forces at t = 0 of a disk pressed into the floor and moving down: Hertz + Tsuji damping at v, not 0."""
    overlap, vy = 2e-5, -0.05
    run, r = _resting_disk("mindlin", vy=vy, overlap=overlap, stepping=stepping)
    m = run.bed.topology.cluster_mass[0]
    y_eff = physics.effective_young(6.5e6, 0.25, 6.5e6, 0.25)
    beta = physics.beta_of_restitution(0.2)
    delta = overlap
    fn = 4.0 / 3.0 * y_eff * math.sqrt(r) * delta ** 1.5
    eta = -2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(2.0 * y_eff * math.sqrt(r) * m) * delta ** 0.25
    want = (fn - eta * vy) / m - 9.81
    acc = run.world.acc.to_numpy()[0]
    assert acc[1] == pytest.approx(want, rel=1e-9), f"a_y at t = 0: {acc[1]:.6g}, expected {want:.6g} m/s^2"


@pytest.mark.parametrize("stepping", PATHS)
def test_prime_adds_no_mindlin_increment(ti_cpu, stepping):
    """A disk sliding on the floor from t = 0: the history is 0 after priming, v_t,1/2 dt after one step."""
    vx = 0.01
    run, _ = _resting_disk("mindlin", vx=vx, stepping=stepping)
    w = run.world
    assert np.allclose(w.wall_hist.to_numpy(), 0.0), "priming must not add a tangential increment"
    # at t = 0 only the tangential dashpot acts, -gamma_t v_t with the contact point's m_t
    # (lever r - delta/2 to the shared contact point: m_t ~ m / 3.5)
    m, inertia = run.bed.topology.cluster_mass[0], run.bed.topology.cluster_inertia[0]
    r, delta = 2.5e-3, 2e-5
    m_t = 1.0 / (1.0 / m + (r - 0.5 * delta) ** 2 / inertia)
    kt = 8.0 * physics.effective_shear(6.5e6, 0.25, 6.5e6, 0.25) * math.sqrt(r * delta)
    gt = -2.0 * math.sqrt(5.0 / 6.0) * physics.beta_of_restitution(0.2) * math.sqrt(kt * m_t)
    assert w.acc.to_numpy()[0, 0] == pytest.approx(-gt * vx / m, rel=1e-9)
    w.step(1)
    dt = float(w.dt[None])
    h = w.wall_hist.to_numpy()[0]
    # the contact point's half-step slip: vx + dt/2 F_t / m_t, F_t = -gamma_t vx (omega = 0 at t = 0)
    want = (vx - 0.5 * dt * gt * vx / m_t) * dt
    assert np.hypot(*h[0]) == pytest.approx(want, rel=1e-6), \
        f"history after one step {np.hypot(*h[0]):.6e} m, expected v_t,1/2 dt = {want:.6e} m (one increment)"


# ------------------------------------------------------------------ the blow-up guard
def test_gravity_work_bound_follows_the_gravity_vector(ti_cpu):
    """A disk at rest on the floor of a 2 m box under gravity tilted 30 deg downhill (+x)."""
    th, g = math.radians(30.0), 9.81
    tree = explicit_tree([[0.05, 2.5e-3]], radius=2.5e-3, gravity=(g * math.sin(th), -g * math.cos(th)),
                         walls=["left", "right", "floor"], width=2.0, height=0.05)
    run = make_run(tree)
    m = run.bed.topology.cluster_mass[0]
    down = np.array([math.sin(th), -math.cos(th)])
    corners = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 0.05], [2.0, 0.05]])
    want = m * g * (np.max(corners @ down) - np.array([0.05, 2.5e-3]) @ down)
    assert gravity_work_bound(run.bed, np.array([g * math.sin(th), -g * math.cos(th)])) == pytest.approx(want)
    assert want > 10 * m * g * 2.5e-3, "the budget is the fall along g, not the height above the floor"


def test_tilted_gravity_run_is_not_stopped_by_the_guard(ti_cpu):
    """A disk rolling down an inclined floor for 0.4 s gains energy along g, far more than m g y."""
    th, g = math.radians(30.0), 9.81
    tree = explicit_tree([[0.05, 2.5e-3]], radius=2.5e-3, gravity=(g * math.sin(th), -g * math.cos(th)),
                         walls=["floor"], width=2.0, height=0.05, friction=0.5, max_time=0.4,
                         contact={"tangential": "mindlin"})
    run = make_run(tree)
    summary = run.run()
    v = run.world.state()["cluster_velocity"][0, 0]
    assert summary["sim_time_s"] == pytest.approx(0.4, rel=1e-3)
    assert v == pytest.approx(5.0 / 7.0 * g * math.sin(th) * 0.4, rel=0.02), "it rolled at 5/7 g sin th"


# ------------------------------------------------------------------ a default run
def test_default_run_resolves_every_dashpot(ti_cpu):
    """tiny_ica as shipped: the guard binds on under 0.1 % of contact-steps in every stage, and
    dt = min(the rule, the measured stability limit) at every measurement."""
    from workbench import preset
    from workbench.run import Run
    run = Run(preset.load("presets/tiny_ica.yaml"), None)
    summary = run.run()
    assert summary["contact_steps"] > 100_000
    for stage, frac in summary["guarded_fraction_by_stage"].items():
        assert frac < 1e-3, f"stage {stage}: the guard bound on {frac:.3%} of contact-steps"
    from fields.world import GUARD_DEMAND
    for row in run.s.rows[1:]:
        limit = min(row.dt_rule, row.dt_stability)
        assert row.dt == pytest.approx(limit, rel=1e-12)
        # measured at the dt each chunk ran with: never where the guard would have to act
        assert row.damping_number < GUARD_DEMAND, f"t = {row.t:.3f} s: dt x sum c/m = {row.damping_number:.3f}"
    assert max(row.damping_number for row in run.s.rows) > 0.5 * run.p.timestep.damping_number, \
        "the stability limit is what sets dt in this bed"


# ------------------------------------------------------------------ convergence in dt
def _bed_tree(shape, tangential, seed, factor):
    grain = ({"shape": "disk", "count": 80, "radius": [0.0015, 0.0025], "placement": "lattice"}
             if shape == "disk" else
             {"shape": "ellipse", "count": 40, "semi_axes": [0.004, 0.0015], "elements": 5, "placement": "lattice"})
    return {"name": f"conv_{shape}", "seed": seed, "gravity": 9.81,
            "container": {"width": 0.05, "height": 0.12},
            "material": {"density": 2600, "young": 6.5e6, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
            # coulomb: a slip speed of 5 mm/s (a physical input)
            "contact": {"tangential": tangential, "slip_velocity": 5e-3},
            "grains": [grain], "protocol": {"kind": "pour"},
            "stop": {"max_time": 0.45, "when_packed": False},
            # one fixed window over the whole bed below its surface (~0.024 m): the default window on a
            # bed only six grains deep is a layer or two thick, and its phi scatters more between beds
            "measure": {"every": 0.015, "window": [0.0, 0.0, 0.05, 0.02]},
            "timestep": {"factor": factor}, "checkpoint": {"enabled": False}}


@pytest.mark.slow
@pytest.mark.parametrize("shape, tangential", [("disk", "mindlin"), ("ellipse", "mindlin"), ("ellipse", "coulomb")])
def test_packed_bed_does_not_depend_on_the_time_step(ti_cpu, shape, tangential):
    """The same beds poured to rest at the default step and at a quarter of it: the bed-wide
    coordination and the packing fraction agree, averaged over two seeds (random beds of this
    size scatter by ~0.1 in z and ~0.01 in phi). Without the capped dashpots and the step's
    stability limit the default step moved the mean phi by 0.02 and z by 0.4."""
    from workbench import preset
    from workbench.run import Run
    got = {1.0: [], 0.25: []}
    for seed in (1, 2):
        for factor in got:
            run = Run(preset.from_tree(_bed_tree(shape, tangential, seed, factor), "<test>"), None)
            s = run.run()
            # (Coulomb's ramp lets loaded grains creep at up to its slip speed: settled, not at rest)
            rest = 1e-2 if tangential == "mindlin" else 0.2
            assert s["e_star"] < rest, f"seed {seed}, factor {factor}: not settled (E* = {s['e_star']:.3g})"
            assert max(s["guarded_fraction_by_stage"].values()) < 1e-3
            got[factor].append((s["coordination"], s["packing_fraction"]))
    (z1, p1), (z4, p4) = (np.mean(got[f], axis=0) for f in (1.0, 0.25))
    print(f"{shape}/{tangential}: z {z1:.3f} / {z4:.3f}, phi {p1:.4f} / {p4:.4f} (dt / dt/4)")
    assert z4 == pytest.approx(z1, abs=0.15), f"{shape}/{tangential}: z {z1:.3f} at dt, {z4:.3f} at dt/4"
    assert p4 == pytest.approx(p1, abs=0.01), f"{shape}/{tangential}: phi {p1:.4f} at dt, {p4:.4f} at dt/4"
