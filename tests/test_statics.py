"""Statics and slow dynamics on a floor: a resting column and bodies on an incline.

Oracles (PHYSICS.md): Hertz static inversion delta = (3F / (4 Y* sqrt(R*)))^(2/3)
(the corrected ICA paper Eq. (6)-(7)) for a column whose contact k from the
top carries k m g; on an incline (gravity tilted by theta) a sliding
non-rotating contact accelerates at g (sin th - mu cos th), a free disk rolls
at 5/7 g sin th (sphere-convention inertia 2/5 m r^2) or 2/3 g sin th
(lamina, I = m r^2 / 2), and a body with tan th < mu stays put only with a
tangential spring (mindlin); the regularised coulomb law creeps.

Walls of their own material (container.material) enter the same law with
Y* = [(1 - nu^2)/Y + (1 - nu_w^2)/Y_w]^-1 (Johnson, Contact Mechanics, Eq. 4.22;
like materials: Y / (2 (1 - nu^2)), PHYSICS.md) and R* = r, and with their own
restitution and friction. Extra wall segments (container.segments) are walls like
the box's: a frictionless disk in a V of two segments at alpha carries
N = m g / (2 cos alpha) on each; a disk across a gap between two segments rests
on their ends; a disk rolls down an inclined segment at 5/7 g sin alpha pressed
in by N = m g cos alpha.

Parameter values differ from PHYSICS.md's tables on purpose (other radius,
Y, rho, nu), so the engine is checked, not a table.
"""
import math

import numpy as np
import pytest

from helpers import explicit_tree, floor_rebound, make_run
from workbench import physics, shapes

G = 9.81


# ------------------------------------------------------------------ the column
COL_R, COL_RHO, COL_Y, COL_NU, COL_E, COL_N = 2.0e-3, 2500.0, 2.0e7, 0.3, 0.2, 10


def test_static_column_overlaps_follow_hertz(ti_cpu):
    """10 disks stacked on the floor: overlap k from the top = Hertz inversion of k m g (1 %)."""
    r, n = COL_R, COL_N
    x0 = 0.01
    tree = explicit_tree([[x0, r + 2.0 * r * k] for k in range(n)], radius=r, young=COL_Y,
                         restitution=COL_E, density=COL_RHO, poisson=COL_NU, friction=0.0,
                         gravity=(0.0, -G), walls=["floor"], width=0.02, height=0.1)
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    w = run.world
    dt = run.ctl.timestep.dt
    m = COL_RHO * 4.0 / 3.0 * math.pi * r ** 3
    e_ref = n * m * G * r
    ek = float("inf")
    for _ in range(40):                      # at most 0.4 s of simulated time
        w.step(int(round(0.01 / dt)))
        ek = sum(w.kinetic_energy())
        if ek < 1e-9 * e_ref:
            break
    assert ek < 1e-9 * e_ref, f"the column is not at rest: E_k = {ek:.3e} J, expected < {1e-9 * e_ref:.3e} J"

    st = w.state()
    p = st["element_position"]
    assert np.max(np.abs(p[:, 0] - x0)) < 1e-12, \
        f"a frictionless vertical column stays vertical: |x - x0| = {np.max(np.abs(p[:, 0] - x0)):.3e} m, expected < 1e-12 m"
    y_eff = physics.effective_young(COL_Y, COL_NU, COL_Y, COL_NU)
    assert y_eff == pytest.approx(COL_Y / (2.0 * (1.0 - COL_NU ** 2)), rel=1e-12)
    order = np.argsort(p[:, 1])                # bottom to top
    y = p[order, 1]
    for k in range(1, n):                      # contact k from the top carries k m g
        delta = 2.0 * r - (y[n - k] - y[n - k - 1])
        ref = physics.hertz_static_overlap(k * m * G, 0.5 * r, y_eff)
        ref_closed = (3.0 * k * m * G / (4.0 * y_eff * math.sqrt(0.5 * r))) ** (2.0 / 3.0)
        assert ref == pytest.approx(ref_closed, rel=1e-12)
        assert delta == pytest.approx(ref, rel=0.01), \
            f"contact {k} from the top (load {k} m g): overlap {delta:.6e} m, expected {ref:.6e} m +- 1 %"
    delta_floor = r - y[0]
    ref_floor = physics.hertz_static_overlap(n * m * G, r, y_eff)   # wall: R* = r, load 10 m g
    assert delta_floor == pytest.approx(ref_floor, rel=0.01), \
        f"floor contact (R* = r, load {n} m g): overlap {delta_floor:.6e} m, expected {ref_floor:.6e} m +- 1 %"

    # the engine's own contact forces (World.contact_forces): contact k from the top pushes the
    # upper body up with k m g, the floor the bottom one with n m g. At E_k = 1e-9 E_ref the
    # column still breathes by ~0.2 % in force; settled further, it holds to 1e-6.
    for _ in range(60):
        w.step(int(round(0.01 / dt)))
        if sum(w.kinetic_energy()) < 1e-20 * e_ref:
            break
    pairs, forces, points = w.contact_forces()
    assert len(pairs) == n, f"{n - 1} pairs and the floor: got {pairs.tolist()}"
    rank = np.empty(n, int)
    rank[order] = np.arange(n)                 # 0 = bottom
    for (i, j), f, cp in zip(pairs, forces, points):
        if j < 0:
            load, lower = n, None
            assert rank[i] == 0
        else:
            upper, lower = (i, j) if rank[i] > rank[j] else (j, i)
            load = n - rank[upper]
            f = f if i == upper else -f       # the force on the upper body
        assert f[1] == pytest.approx(load * m * G, rel=1e-6), f"contact carrying {load} m g: {f}"
        assert abs(f[0]) < 1e-9 * m * G
        ref_point = y[0] - r if lower is None else 0.5 * (p[upper, 1] + p[lower, 1])
        assert cp[1] == pytest.approx(ref_point, abs=0.5 * r * 1e-2)


# ------------------------------------------------------------------ the incline
INC_R, INC_RHO, INC_Y, INC_NU = 3.0e-3, 2200.0, 5.0e7, 0.3
LAMINA_T = 4.0e-3   # lamina thickness, m (keeps the floor overlap physical: m = rho pi r^2 t)


def _incline_run(theta, mu, tangential, mass_model="spheres", wall=None):
    """One disk resting on a long floor under gravity tilted by theta (downhill = +x);
    `wall`: the floor's own material (container.material)."""
    gravity = (G * math.sin(theta), -G * math.cos(theta))
    tree = explicit_tree([[0.05, INC_R]], radius=INC_R, young=INC_Y, restitution=0.2,
                         density=INC_RHO, poisson=INC_NU, friction=mu, gravity=gravity,
                         walls=["floor"], width=2.0, height=0.05,
                         contact={"tangential": tangential})
    if wall:
        tree["container"]["material"] = dict(wall)
    tree["material"]["mass_model"] = mass_model
    tree["material"]["thickness"] = LAMINA_T
    run = make_run(tree)
    run.start()
    return run


def _acceleration(run, t1=0.02, t2=0.1):
    """Downhill acceleration of the centre from the velocity change between t1 and t2 (after the transient)."""
    w = run.world
    dt = run.ctl.timestep.dt
    n1, n2 = int(round(t1 / dt)), int(round(t2 / dt))
    w.step(n1)
    s1 = w.state()
    w.step(n2 - n1)
    s2 = w.state()
    span = (n2 - n1) * dt
    a = (s2["cluster_velocity"][0] - s1["cluster_velocity"][0]) / span
    return a, s2


@pytest.mark.parametrize("tangential", ["coulomb", "mindlin"])
def test_incline_sliding_disk(ti_cpu, tangential):
    """mu = 0.1, th = 30 deg (tan th > 3.5 mu): the centre accelerates at g (sin th - mu cos th)."""
    th, mu = math.radians(30.0), 0.1
    assert math.tan(th) > 3.5 * mu
    run = _incline_run(th, mu, tangential)
    a, s = _acceleration(run)
    expected = G * (math.sin(th) - mu * math.cos(th))
    assert a[0] == pytest.approx(expected, rel=0.01), \
        f"sliding ({tangential}): a = {a[0]:.5f} m/s^2, expected g (sin th - mu cos th) = {expected:.5f} +- 1 %"
    assert abs(a[1]) < 1e-3, f"the disk must stay on the floor: a_y = {a[1]:.3e} m/s^2, expected ~0"
    slip = s["cluster_velocity"][0, 0] + s["cluster_omega"][0] * INC_R
    assert slip > 0.1, f"the contact point must still slip downhill: {slip:.4f} m/s, expected > 0.1 m/s"


@pytest.mark.parametrize("tangential,tol", [("mindlin", 0.01), ("coulomb", 0.02)])
def test_incline_rolling_disk_spheres(ti_cpu, tangential, tol):
    """mu = 0.5, th = 30 deg (tan th <= 3.5 mu): a sphere-convention disk rolls at 5/7 g sin th."""
    th, mu = math.radians(30.0), 0.5
    assert math.tan(th) <= 3.5 * mu
    run = _incline_run(th, mu, tangential)
    a, s = _acceleration(run)
    expected = 5.0 / 7.0 * G * math.sin(th)
    assert a[0] == pytest.approx(expected, rel=tol), \
        f"rolling ({tangential}): a = {a[0]:.5f} m/s^2, expected 5/7 g sin th = {expected:.5f} +- {tol:.0%}"
    v = s["cluster_velocity"][0, 0]
    slip = v + s["cluster_omega"][0] * INC_R
    assert abs(slip) < 1e-3 * v, \
        f"rolling without gross slip: contact-point speed {slip:.3e} m/s, expected < 1e-3 x v = {1e-3 * v:.3e}"


def test_incline_rolling_disk_lamina(ti_cpu):
    """mass_model lamina (I = m r^2 / 2): the disk rolls at 2/3 g sin th (mindlin)."""
    th, mu = math.radians(30.0), 0.5
    assert math.tan(th) <= 3.0 * mu
    run = _incline_run(th, mu, "mindlin", mass_model="lamina")
    m = run.bed.topology.cluster_mass[0]
    assert m == pytest.approx(INC_RHO * math.pi * INC_R ** 2 * LAMINA_T, rel=1e-12)
    a, _ = _acceleration(run)
    expected = 2.0 / 3.0 * G * math.sin(th)
    assert a[0] == pytest.approx(expected, rel=0.01), \
        f"rolling lamina: a = {a[0]:.5f} m/s^2, expected 2/3 g sin th = {expected:.5f} +- 1 %"


# ------------------------------------------------------------------ sticking
ELL_A, ELL_B = 6.0e-3, 2.0e-3


def _ellipse_on_incline(tangential, theta=math.radians(15.0), mu=0.5):
    """A 3-element glued ellipse tilted so that its centre and downhill elements can both touch the floor."""
    off, rad = shapes.inscribed_elements(ELL_A, ELL_B, 3)
    tilt = math.asin((rad[1] - rad[2]) / off[2])      # centre and +x end element both on the floor
    gravity = (G * math.sin(theta), -G * math.cos(theta))
    # the placement check uses the target ellipse's bounding box; the union sits 0.45 mm above the floor
    tree = explicit_tree([[0.05, 2.46e-3]], shape="ellipse", semi_axes=[ELL_A, ELL_B], elements=3,
                         angles=[-tilt], young=INC_Y, restitution=0.2, density=INC_RHO,
                         poisson=INC_NU, friction=mu, gravity=gravity, walls=["floor"],
                         width=2.0, height=0.05, contact={"tangential": tangential})
    run = make_run(tree)
    run.start()
    w = run.world
    dt = run.ctl.timestep.dt
    w.step(int(round(0.15 / dt)))             # fall 0.45 mm, settle
    s1 = w.state()
    contacts = w.contacts()
    w.step(int(round(0.2 / dt)))
    s2 = w.state()
    return s1, s2, contacts


def test_glued_ellipse_sticks_with_mindlin_and_creeps_with_coulomb(ti_cpu):
    """tan th < mu: with the tangential spring the ellipse rests on two elements and stays put;
    the regularised coulomb law (no spring) lets it creep downhill."""
    th, mu = math.radians(15.0), 0.5
    assert math.tan(th) < mu
    s1, s2, contacts = _ellipse_on_incline("mindlin", th, mu)
    assert np.all(contacts[:, 1] < 0), f"only floor contacts expected, got {contacts.tolist()}"
    touching = sorted(int(i) for i in contacts[:, 0])
    ex = s1["element_position"][:, 0]
    downhill_end = 0 if ex[0] > ex[2] else 2
    assert touching == sorted([1, downhill_end]), \
        f"the ellipse must rest on its centre element 1 and its downhill end {downhill_end}: touching {touching}"
    speed = float(np.hypot(*s1["cluster_velocity"][0]))
    assert speed < 1e-6, f"at rest after settling: |v| = {speed:.3e} m/s, expected < 1e-6 m/s"
    disp_mindlin = float(np.hypot(*(s2["cluster_position"][0] - s1["cluster_position"][0])))
    assert disp_mindlin < 1e-6, \
        f"mindlin: the centre moved {disp_mindlin:.3e} m in 0.2 s, expected < 1e-6 m (static friction)"
    turn = abs(s2["cluster_angle"][0] - s1["cluster_angle"][0])
    assert turn < 1e-6, f"mindlin: the ellipse turned {turn:.3e} rad in 0.2 s, expected < 1e-6 rad"

    s1, s2, contacts = _ellipse_on_incline("coulomb", th, mu)
    dx = s2["cluster_position"][0] - s1["cluster_position"][0]
    disp_coulomb = float(np.hypot(*dx))
    assert dx[0] > 0.0, f"coulomb: the creep must go downhill (+x): dx = {dx[0]:.3e} m"
    assert disp_coulomb > 5e-6 and disp_coulomb > 10.0 * max(disp_mindlin, 1e-7), \
        (f"coulomb (regularised, no spring) must creep measurably: {disp_coulomb:.3e} m in 0.2 s, "
         f"expected > 5e-6 m and > 10 x mindlin's {disp_mindlin:.3e} m")


# ------------------------------------------------------------------ walls of their own material
WALL_Y, WALL_NU = 4.0e8, 0.2     # a floor 20 x stiffer than the grain (COL_Y, COL_NU), other Poisson's ratio


def _settle(run, e_ref, max_time=0.5):
    """Step 10 ms at a time until E_k < 1e-9 e_ref (at most max_time); the state then."""
    w = run.world
    n = int(round(0.01 / run.ctl.timestep.dt))
    ek = float("inf")
    for _ in range(int(round(max_time / 0.01))):
        w.step(n)
        ek = sum(w.kinetic_energy())
        if ek < 1e-9 * e_ref:
            break
    assert ek < 1e-9 * e_ref, f"not at rest: E_k = {ek:.3e} J, expected < {1e-9 * e_ref:.3e} J"
    return w.state()


def test_wall_young_and_poisson_set_the_floor_overlap(ti_cpu):
    """A disk at rest on a floor of its own Y_w, nu_w: delta = (3 m g / (4 Y* sqrt(r)))^(2/3) with the
    mixed Y*; the grain's own modulus would give an overlap 1.5 x larger, the grain's Poisson's ratio
    one 0.17 % smaller. At rest the Hertz force balances the load exactly (no velocity, no damping),
    so the overlap is Hertz's to rounding (measured 1e-14): tolerance 1e-9."""
    r = COL_R
    tree = explicit_tree([[0.01, r]], radius=r, young=COL_Y, restitution=COL_E, density=COL_RHO,
                         poisson=COL_NU, gravity=(0.0, -G), walls=["floor"], width=0.02, height=0.05)
    tree["container"]["material"] = {"young": WALL_Y, "poisson": WALL_NU}
    run = make_run(tree)
    run.start()
    m = COL_RHO * 4.0 / 3.0 * math.pi * r ** 3
    st = _settle(run, m * G * r)
    y_mixed = 1.0 / ((1.0 - COL_NU ** 2) / COL_Y + (1.0 - WALL_NU ** 2) / WALL_Y)
    want = (3.0 * m * G / (4.0 * y_mixed * math.sqrt(r))) ** (2.0 / 3.0)
    like = (3.0 * m * G / (4.0 * COL_Y / (2.0 * (1.0 - COL_NU ** 2)) * math.sqrt(r))) ** (2.0 / 3.0)
    assert like / want > 1.5, "the check tells the wall's modulus from the grain's"
    delta = r - float(st["element_position"][0, 1])
    assert delta == pytest.approx(want, rel=1e-9), \
        (f"floor of Y = {WALL_Y:g} Pa, nu = {WALL_NU}: overlap {delta:.9e} m, expected {want:.9e} m +- 1e-9 "
         f"(with the grain's modulus: {like:.6e} m)")


def test_wall_restitution_is_the_walls(ti_cpu):
    """container.material.restitution = 0.6 with grains of 0.2: a disk thrown at the floor
    rebounds with v_out / v_in = 0.6 (1 %, 200 steps per contact, PHYSICS.md: the COR is exact)."""
    r, e_wall, v0 = 3.0e-3, 0.6, 0.7
    tree = explicit_tree([[0.01, r + 5e-4]], [[0.0, -v0]], radius=r, young=1e7, restitution=0.2,
                         density=2300.0, poisson=0.3, gravity=(0.0, -G), walls=["floor"], width=0.02,
                         height=0.05, timestep={"steps_per_contact": 200})
    tree["container"]["material"] = {"restitution": e_wall}
    run = make_run(tree)
    run.start()
    v_in, v_out, _, touching = floor_rebound(run.world)
    assert v_in is not None and not touching, "the disk must hit the floor and leave it"
    cor = v_out / v_in
    assert cor == pytest.approx(e_wall, rel=0.01), \
        f"realised COR on the floor {cor:.4f}, expected the wall's restitution {e_wall} +- 1 % (grains: 0.2)"


def test_wall_friction_is_the_walls(ti_cpu):
    """container.material.friction = 0.1 under grains of mu = 0.5, th = 30 deg: the disk slides on
    the floor at g (sin th - 0.1 cos th) (with mu = 0.5 it would roll at 5/7 g sin th)."""
    th, mu_wall = math.radians(30.0), 0.1
    run = _incline_run(th, 0.5, "mindlin", wall={"friction": mu_wall})
    a, s = _acceleration(run)
    expected = G * (math.sin(th) - mu_wall * math.cos(th))
    assert abs(expected - 5.0 / 7.0 * G * math.sin(th)) > 0.1 * expected
    assert a[0] == pytest.approx(expected, rel=0.01), \
        f"floor friction {mu_wall}: a = {a[0]:.5f} m/s^2, expected g (sin th - mu_w cos th) = {expected:.5f} +- 1 %"


# ------------------------------------------------------------------ extra wall segments
SEG_R, SEG_Y, SEG_RHO, SEG_NU = 2.5e-3, 3.0e7, 2400.0, 0.28


def _normal_overlaps(centre, segments, r):
    """r - distance from the centre to each segment's line (the centre's foot lies on the segment), m."""
    out = []
    for x0, y0, x1, y1 in segments:
        u = np.array([x1 - x0, y1 - y0])
        length = float(np.hypot(*u))
        u /= length
        rel = np.asarray(centre) - np.array([x0, y0])
        assert 0.0 < rel @ u < length, "the contact must be on the segment, not at an end"
        out.append(r - abs(float(rel[0] * u[1] - rel[1] * u[0])))
    return np.array(out)


def _settled_on_segments(centre, segments, walls):
    """One frictionless disk (SEG_*) at `centre` on extra wall `segments` (and box `walls`), settled:
    (run, its mass, its state)."""
    tree = explicit_tree([centre], radius=SEG_R, young=SEG_Y, restitution=0.2, density=SEG_RHO,
                         poisson=SEG_NU, friction=0.0, gravity=(0.0, -G), walls=walls)
    tree["container"]["segments"] = segments
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    m = SEG_RHO * 4.0 / 3.0 * math.pi * SEG_R ** 3
    return run, m, _settle(run, m * G * SEG_R)


def test_disk_rests_in_a_v_of_two_segments(ti_cpu):
    """A frictionless disk in a V of two extra segments at alpha = 30 deg, above the box's floor:
    it settles on the V's axis pressed into each face by N = m g / (2 cos alpha), overlap
    (3 N / (4 Y* sqrt(r)))^(2/3) (1e-9: at rest, exact to rounding); its only contacts are the
    segments, walls 3 and 4 after the box's left, right and floor."""
    alpha, r, arm, xv, yv = math.radians(30.0), SEG_R, 0.03, 0.05, 0.02
    ca, sa = math.cos(alpha), math.sin(alpha)
    segments = [[xv - arm * ca, yv + arm * sa, xv, yv], [xv, yv, xv + arm * ca, yv + arm * sa]]
    run, m, st = _settled_on_segments([xv, yv + r / ca], segments, ["left", "right", "floor"])
    c = st["cluster_position"][0]
    assert abs(c[0] - xv) < 1e-9, f"the disk must stay on the V's axis: x = {c[0]:.12f} m, expected {xv}"
    assert sorted(map(tuple, run.world.contacts().tolist())) == [(0, -1 - 4), (0, -1 - 3)], \
        f"contacts {run.world.contacts().tolist()}, expected the two segments (walls 3, 4) only"
    y_eff = SEG_Y / (2.0 * (1.0 - SEG_NU ** 2))
    want = (3.0 * m * G / (2.0 * ca) / (4.0 * y_eff * math.sqrt(r))) ** (2.0 / 3.0)
    got = _normal_overlaps(c, segments, r)
    assert got == pytest.approx([want, want], rel=1e-9), \
        f"overlaps with the two faces {got} m, expected (3 N / (4 Y* sqrt r))^(2/3) = {want:.9e} m +- 1e-9"


def test_disk_rests_across_a_slot_on_two_segment_ends(ti_cpu):
    """Two collinear extra segments with a gap of one radius between them and no box floor: the disk
    over the gap rests on the two inner ends (the closest point of each segment is its end), each
    pressed in along the line to the centre by N with 2 N cos(b) = m g, sin(b) = (gap / 2) / (r - delta),
    N = 4/3 Y* sqrt(r) delta^(3/2) (the wall law, R* = r) (1e-9: at rest, exact to rounding)."""
    r, y, xc = SEG_R, 0.01, 0.05
    half = 0.5 * r
    segments = [[0.0, y, xc - half, y], [xc + half, y, 0.1, y]]
    run, m, st = _settled_on_segments([xc, y + math.sqrt(r * r - half * half)], segments, [])
    c = st["cluster_position"][0]
    y_eff = SEG_Y / (2.0 * (1.0 - SEG_NU ** 2))
    want = 0.0
    for _ in range(50):                      # the equilibrium by fixed-point iteration
        cos_b = math.sqrt(1.0 - (half / (r - want)) ** 2)
        want = (3.0 * m * G / (2.0 * cos_b) / (4.0 * y_eff * math.sqrt(r))) ** (2.0 / 3.0)
    got = [r - float(np.hypot(*(c - np.array(end)))) for end in ((xc - half, y), (xc + half, y))]
    assert abs(c[0] - xc) < 1e-9, f"the disk must stay centred over the gap: x = {c[0]:.12f} m"
    assert sorted(map(tuple, run.world.contacts().tolist())) == [(0, -2), (0, -1)]
    assert got == pytest.approx([want, want], rel=1e-9), \
        f"overlaps with the two segment ends {got} m, expected {want:.9e} m +- 1e-9"


def test_disk_rolls_down_an_inclined_segment(ti_cpu):
    """One extra segment at alpha = 20 deg and no box walls, gravity straight down, mu = 0.5, mindlin:
    tan alpha <= 3.5 mu, so the disk rolls along the segment at 5/7 g sin alpha (1e-3; measured
    1.4e-4) without slip, its overlap that of N = m g cos alpha (no acceleration across the segment:
    1e-9, measured 1e-14)."""
    alpha, r, mu = math.radians(20.0), SEG_R, 0.5
    assert math.tan(alpha) <= 3.5 * mu
    u, nrm = np.array([math.cos(alpha), -math.sin(alpha)]), np.array([math.sin(alpha), math.cos(alpha)])
    p0 = np.array([0.01, 0.2])
    seg = [*p0, *(p0 + 0.3 * u)]
    start = p0 + 0.02 * u + r * nrm
    tree = explicit_tree([start.tolist()], radius=r, young=SEG_Y, restitution=0.2, density=SEG_RHO,
                         poisson=SEG_NU, friction=mu, gravity=(0.0, -G), walls=[], width=0.3, height=0.25,
                         contact={"tangential": "mindlin"})
    tree["container"]["segments"] = [seg]
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    dv, s = _acceleration(run)
    a_along, a_across = float(dv @ u), float(dv @ nrm)
    expected = 5.0 / 7.0 * G * math.sin(alpha)
    assert a_along == pytest.approx(expected, rel=1e-3), \
        f"rolling down the segment: a = {a_along:.5f} m/s^2, expected 5/7 g sin alpha = {expected:.5f} +- 1e-3"
    assert abs(a_across) < 1e-3, f"the disk must stay on the segment: a_n = {a_across:.3e} m/s^2"
    v = float(s["cluster_velocity"][0] @ u)
    slip = v + float(s["cluster_omega"][0]) * r      # the contact point's speed along u: v + (omega e_z x -r n) . u
    assert v > 0.1 and abs(slip) < 1e-3 * v, f"rolling without slip: contact-point speed {slip:.3e} m/s, v = {v:.4f} m/s"
    m = SEG_RHO * 4.0 / 3.0 * math.pi * r ** 3
    y_eff = SEG_Y / (2.0 * (1.0 - SEG_NU ** 2))
    want = (3.0 * m * G * math.cos(alpha) / (4.0 * y_eff * math.sqrt(r))) ** (2.0 / 3.0)
    got = _normal_overlaps(s["cluster_position"][0], [seg], r)[0]
    assert got == pytest.approx(want, rel=1e-9), \
        f"overlap while rolling {got:.9e} m, expected that of m g cos alpha = {want:.9e} m +- 1e-9"
