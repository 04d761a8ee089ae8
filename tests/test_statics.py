"""Statics and slow dynamics on a floor: a resting column and bodies on an incline.

Oracles (PHYSICS.md): Hertz static inversion delta = (3F / (4 Y* sqrt(R*)))^(2/3)
(the corrected ICA paper Eq. (6)-(7)) for a column whose contact k from the
top carries k m g; on an incline (gravity tilted by theta) a sliding
non-rotating contact accelerates at g (sin th - mu cos th), a free disk rolls
at 5/7 g sin th (sphere-convention inertia 2/5 m r^2) or 2/3 g sin th
(lamina, I = m r^2 / 2), and a body with tan th < mu stays put only with a
tangential spring (mindlin); the regularised coulomb law creeps.

Parameter values differ from PHYSICS.md's tables on purpose (other radius,
Y, rho, nu), so the engine is checked, not a table.
"""
import math

import numpy as np
import pytest

from helpers import explicit_tree, make_run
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
    dt = run.ctl.timestep["dt"]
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


def _incline_run(theta, mu, tangential, mass_model="spheres"):
    """One disk resting on a long floor under gravity tilted by theta (downhill = +x)."""
    gravity = (G * math.sin(theta), -G * math.cos(theta))
    tree = explicit_tree([[0.05, INC_R]], radius=INC_R, young=INC_Y, restitution=0.2,
                         density=INC_RHO, poisson=INC_NU, friction=mu, gravity=gravity,
                         walls=["floor"], width=2.0, height=0.05,
                         contact={"tangential": tangential})
    tree["material"]["mass_model"] = mass_model
    tree["material"]["thickness"] = LAMINA_T
    run = make_run(tree)
    run.start()
    return run


def _acceleration(run, t1=0.02, t2=0.1):
    """Downhill acceleration of the centre from the velocity change between t1 and t2 (after the transient)."""
    w = run.world
    dt = run.ctl.timestep["dt"]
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
    dt = run.ctl.timestep["dt"]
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
