"""Binary collisions against a high-accuracy ODE reference and PHYSICS.md's oracles.

Parameter values differ from PHYSICS.md's table on purpose (unequal radii,
another Y, rho and speed): the engine must reproduce the physics, not a table.
"""
import math

import numpy as np
import pytest

from helpers import collision_reference, explicit_tree, make_run
from workbench import physics, preset

R1, R2, RHO, Y, NU, V = 2.0e-3, 1.5e-3, 2500.0, 2.0e7, 0.3, 0.7


def _collide(e, clip=False, damping="tsuji", v=V, young=Y, steps_per_contact=50, dt=None, gap=1e-7, out=None,
             friction=0.0):
    """COR, contact time, m* and R* of a head-on collision of two disks (R1 moving at v onto R2).

    dt: a fixed step instead of the rule's; out: a dict that receives the world's
    explicit-step demand over the collision (`World.stability`) and its guarded contact-steps.
    """
    x1, x2 = 0.05 - R1 - gap, 0.05 + R2 + gap
    timestep = {"v_max": v, "steps_per_contact": steps_per_contact} if dt is None else {"dt": dt}
    tree = explicit_tree([[x1, 0.05], [x2, 0.05]], [[v, 0.0], [0.0, 0.0]], radius=R1,
                         young=young, restitution=e, density=RHO, poisson=NU, friction=friction,
                         contact={"clip_tensile": clip, "damping": damping}, timestep=timestep)
    tree["grains"][0]["radii"] = [R1, R2]
    del tree["grains"][0]["radius"]
    run = make_run(tree)
    run.start()
    w = run.world
    dt = float(w.dt[None])
    t, t_in, t_out, prev = 0.0, None, None, -2 * gap
    for _ in range(20000):
        w.step(1)
        t += dt
        p = w.state()["element_position"]
        delta = R1 + R2 - float(np.hypot(*(p[1] - p[0])))
        if prev <= 0.0 < delta and t_in is None:
            t_in = t - dt * delta / (delta - prev)
        if t_in is not None and prev > 0.0 >= delta:
            t_out = t - dt * delta / (delta - prev)
            break
        prev = delta
    assert t_out is not None, "the contact did not end"
    w.step(5)
    if out is not None:
        out["damping_rate"], out["spring_rate2"] = w.stability()
        out["guarded"] = w.guarded_contact_steps
    vel = w.state()["cluster_velocity"]
    cor = -(vel[0, 0] - vel[1, 0]) / v
    m1 = RHO * 4 / 3 * math.pi * R1 ** 3
    m2 = RHO * 4 / 3 * math.pi * R2 ** 3
    return cor, t_out - t_in, m1 * m2 / (m1 + m2), R1 * R2 / (R1 + R2)


@pytest.mark.parametrize("e", [0.02, 0.2, 0.9])
@pytest.mark.parametrize("clip", [False, True])
def test_restitution_and_contact_time(ti_cpu, e, clip):
    if clip and e < physics.CLIPPED_COR_FLOOR:
        with pytest.raises(ValueError, match="clip_tensile"):
            physics.calibrated_beta_clipped(e)
        return
    cor, tc, m_eff, r_eff = _collide(e, clip)
    y_eff = physics.effective_young(Y, NU, Y, NU)
    beta = physics.contact_beta(e, clip)
    ref_cor, ref_tc = collision_reference(m_eff, r_eff, y_eff, beta, V, clip=clip)
    assert ref_cor == pytest.approx(e, rel=2e-3), "the reference itself must realise e"
    assert cor == pytest.approx(e, rel=0.02), f"realised COR {cor:.5f}, asked {e}"
    assert tc == pytest.approx(ref_tc, rel=0.03), f"contact time {tc:.4e} s, reference {ref_tc:.4e} s"


@pytest.mark.parametrize("e", [0.02, 0.2])
def test_restitution_at_the_damping_limit(ti_cpu, e):
    """At the largest step the run allows a dashpot (timestep.damping_number / sum c/m), e is still realised.

    In a dense bed the step is that limit, not the contact-time rule's (PHYSICS.md
    "Stability is per body"). The collision's own demand sum c/m (normal and Mindlin
    tangential dashpots, at the contact point's masses: friction 0.5, as in a frictional
    bed; head-on, the tangential dashpot counts but exerts nothing) is measured at a small step;
    then the same collision runs at dt = damping_number / (sum c/m), entering contact
    at four phases of a step. Measured: 0.1963-0.2035 for 0.2 and 0.0197-0.0205 for
    0.02 at the default 0.3; at 0.5, the guard's threshold, the guard acted in two phases.
    """
    demand = {}
    _collide(e, steps_per_contact=200, out=demand, friction=0.5)
    dn = preset.Timestep().damping_number
    dt = dn / demand["damping_rate"]
    assert dt * math.sqrt(demand["spring_rate2"]) < 0.5, "the spring limit must not be the one tested"
    for phase in (0.0, 0.25, 0.5, 0.75):
        got = {}
        cor, *_ = _collide(e, dt=dt, gap=1e-9 + phase * V * dt / 2, out=got, friction=0.5)
        assert got["guarded"] == 0, "the last-resort guard must not act at the damping limit"
        assert got["damping_rate"] * dt == pytest.approx(dn, rel=0.05), "the collision ran at the limit"
        assert cor == pytest.approx(e, rel=0.03), f"phase {phase}: realised COR {cor:.5f} at dt x sum c/m = {dn}, asked {e}"


def test_contact_time_matches_physics_md_factors(ti_cpu):
    """Elastic t_c = 2.8683 (m*^2/(R* Y*^2 v))^(1/5); e = 0.2 lengthens it x 1.2959 (PHYSICS.md)."""
    cor, tc, m_eff, r_eff = _collide(0.2, steps_per_contact=200)
    t_el = physics.hertz_contact_time(m_eff, r_eff, physics.effective_young(Y, NU, Y, NU), V)
    assert tc == pytest.approx(1.2959 * t_el, rel=0.01)


def test_kuwabara_kono_restitution_depends_on_speed(ti_cpu):
    """delta^1/2 damping (the paper's Eq. (4), zeta = 0.5): e is far above what was asked, falling with v."""
    slow, _, m_eff, r_eff = _collide(0.2, damping="kuwabara_kono", v=0.1)
    fast, _, _, _ = _collide(0.2, damping="kuwabara_kono", v=2.0)
    y_eff = physics.effective_young(Y, NU, Y, NU)
    beta = physics.beta_of_restitution(0.2)
    ref_slow = collision_reference(m_eff, r_eff, y_eff, beta, 0.1, damping="kuwabara_kono")[0]
    ref_fast = collision_reference(m_eff, r_eff, y_eff, beta, 2.0, damping="kuwabara_kono")[0]
    assert slow == pytest.approx(ref_slow, rel=0.02)
    assert fast == pytest.approx(ref_fast, rel=0.02)
    assert fast > 0.5 and slow > fast + 0.01, (slow, fast)


def test_single_precision_agrees(ti_cpu32):
    cor, tc, *_ = _collide(0.2)
    assert cor == pytest.approx(0.2, rel=0.02)
