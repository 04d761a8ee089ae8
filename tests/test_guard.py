"""The time step's stability limit and the last-resort guard (PHYSICS.md "Stability is per body").

A disk resting on a floor at its static Hertz overlap is the oracle throughout: at rest its
contact's demands are closed-form (the contact point's masses: m_n = m through the centre,
1 / m_t = 1 / m + l^2 / I with the lever l = r - delta / 2), so the step the run must take and
the point where the guard must act are known before the run.
"""
from __future__ import annotations

import math

import pytest

from fields.options import GUARD_DEMAND
from helpers import explicit_tree, make_run
from workbench import physics, preset
from workbench.errors import PresetError, SimulationError
from workbench.computes import GUARD_WARN, GUARD_WARN_SAMPLE

R, RHO, Y, NU, G = 2.5e-3, 2600.0, 6.5e6, 0.25, 9.81
MASS = RHO * 4.0 / 3.0 * math.pi * R ** 3
Y_EFF = physics.effective_young(Y, NU, Y, NU)
DELTA0 = physics.hertz_static_overlap(MASS * G, R, Y_EFF)   # the wall: R* = r, m* = m


def resting_demands(e: float, mindlin: bool) -> tuple[float, float]:
    """(lam, om2) of the resting disk's floor contact (fields/laws.py): the explicit dashpots'
    sum of c / m (tsuji normal, with m_n = m; Mindlin's tangential while it sticks, with m_t) and
    the springs' k / m. The contact point lies r - delta / 2 below the centre, so
    1 / m_t = 1 / m + (r - delta / 2)^2 / I."""
    beta = physics.beta_of_restitution(e)
    eta = -2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(2.0 * Y_EFF * MASS) * (R * DELTA0) ** 0.25
    lam, om2 = eta / MASS, 2.0 * Y_EFF * math.sqrt(R * DELTA0) / MASS
    if mindlin:
        inv_mt = 1.0 / MASS + (R - 0.5 * DELTA0) ** 2 / (0.4 * MASS * R * R)
        kt = 8.0 * physics.effective_shear(Y, NU, Y, NU) * math.sqrt(R * DELTA0)
        lam += -2.0 * math.sqrt(5.0 / 6.0) * beta * math.sqrt(kt / inv_mt) * inv_mt
        om2 += kt * inv_mt
    return lam, om2


def resting_tree(e: float = 0.2, mu: float = 0.0, tangential: str = "coulomb", max_time: float = 0.02,
                 **sections):
    """The disk at rest on a floor segment at y = DELTA0 (explicit grains may not overlap the box's
    own floor), its centre at y = r: it starts at its static overlap, as a `placement: file` bed does."""
    tree = explicit_tree([[0.05, R]], radius=R, gravity=(0.0, -G), walls=[], friction=mu, young=Y,
                         restitution=e, max_time=max_time, contact={"tangential": tangential}, **sections)
    tree["container"]["segments"] = [[0.0, DELTA0, 0.1, DELTA0]]
    return tree


def test_the_first_chunk_runs_within_the_stability_limit(ti_cpu):
    """The priming's measured demand sets the first chunk's step: dt = min(rule, damping_number /
    lam, 0.5 / sqrt(om2)) from the closed-form demands, and the guard never binds. (e = 0.02 and
    a relaxed rule, so that the rule's own step would put dt x lam past GUARD_DEMAND.)"""
    tree = resting_tree(e=0.02, timestep={"v_max": 0.01, "steps_per_contact": 5.0, "rayleigh_fraction": 0.9})
    run = make_run(tree)
    run.start()
    run.begin()
    lam, om2 = resting_demands(0.02, mindlin=False)
    dn = run.p.timestep.damping_number
    rule = run.ctl.timestep.dt_rule
    assert rule * lam > GUARD_DEMAND, "the oracle must be one where the rule's step would need the guard"
    want = min(rule, dn / lam, 0.5 / math.sqrt(om2))
    assert float(run.world.dt[None]) == pytest.approx(want, rel=1e-6)
    assert want == pytest.approx(dn / lam, rel=1e-12), "the damping limit is the one that binds"
    assert run.ctl.damping_number == pytest.approx(dn, rel=1e-6), "the first chunk's dt x sum c/m"
    run.advance()
    assert run.world.contact_steps == run.s.steps > 0
    assert run.world.guarded_contact_steps == 0, "the guard bound in the first chunk"


def test_damping_number_cannot_exceed_the_guard():
    tree = resting_tree(timestep={"damping_number": 0.7})
    with pytest.raises(PresetError) as err:
        preset.from_tree(tree, "<test>")
    assert str(err.value) == f"<test>: timestep.damping_number = 0.7: must be in [0.01, {GUARD_DEMAND}]"
    preset.from_tree(resting_tree(timestep={"damping_number": GUARD_DEMAND}), "<test>")


@pytest.mark.parametrize("demand", [0.9, 1.4])
def test_the_guard_binds_past_its_threshold_and_warns_once(ti_cpu, capsys, demand):
    """A Mindlin disk at rest stepped at a forced dt with dt x (normal + tangential dashpots) =
    `demand` x GUARD_DEMAND: the guard binds on every contact-step past the threshold, and the
    stage's warning is printed once (and listed in the summary); on none below it, unwarned."""
    lam, om2 = resting_demands(0.2, mindlin=True)
    dt = demand * GUARD_DEMAND / lam
    assert dt * math.sqrt(om2) < 1.0, "the springs stay resolved"
    tree = resting_tree(mu=0.5, tangential="mindlin", max_time=400 * dt, timestep={"dt": dt},
                        measure={"every": 100 * dt})
    run = make_run(tree)
    summary = run.run()
    assert summary["contact_steps"] == summary["steps"] >= 400
    err = capsys.readouterr().err
    warned = [w for w in summary["warnings"] if "guard" in w]
    if demand > 1.0:
        assert summary["guarded_fraction_by_stage"] == {"pour": 1.0}
        assert err.count("last-resort damping guard") == 1 and "stage 'pour'" in err, err
        assert warned == [err.split("warning: ")[-1].strip()]
    else:
        assert summary["guarded_fraction_by_stage"] == {"pour": 0.0}
        assert "damping guard" not in err and warned == []


def test_a_safe_run_never_guards_nor_warns(ti_cpu, capsys):
    """The same disk, Mindlin, at the run's own step: no contact-step guarded, no warning."""
    run = make_run(resting_tree(mu=0.5, tangential="mindlin", max_time=0.03))
    summary = run.run()
    assert summary["contact_steps"] > 1000
    assert summary["guarded_fraction_by_stage"] == {"pour": 0.0}
    assert "guard" not in capsys.readouterr().err and summary["warnings"] == []


def test_the_warning_waits_for_a_meaningful_sample_or_the_stage_end(ti_cpu, capsys):
    """A high guarded fraction over a few contact-steps (the first impacts) is not warned about;
    the fraction is warned about once the stage has GUARD_WARN_SAMPLE contact-steps, or at the
    stage's end, and only when it is still above GUARD_WARN."""
    run = make_run(resting_tree())
    w = run.world
    w.contact_total, w.guarded_total = 200, 170          # 85 % of the first impacts
    run.guard.count("pour")
    assert "guard" not in capsys.readouterr().err
    w.contact_total = int(2 * 170 / GUARD_WARN)          # the same 170, now half the threshold's fraction
    assert w.contact_total >= GUARD_WARN_SAMPLE
    run.guard.count("pour")
    run.guard.end_stage("pour")
    assert "guard" not in capsys.readouterr().err
    w.contact_total, w.guarded_total = w.contact_total + GUARD_WARN_SAMPLE, 170 + GUARD_WARN_SAMPLE // 10
    run.guard.count("pour")
    err = capsys.readouterr().err
    assert err.count("last-resort damping guard") == 1 and "stage 'pour'" in err, err
    run.guard.count("pour")
    run.guard.end_stage("pour")
    assert "guard" not in capsys.readouterr().err, "one warning a stage"
    # a short stage that ends with a high fraction is warned about at its end
    w.contact_total, w.guarded_total = w.contact_total + 100, w.guarded_total + 90
    run.guard.count("hold")
    assert "guard" not in capsys.readouterr().err
    run.guard.end_stage("hold")
    err = capsys.readouterr().err
    assert err.count("last-resort damping guard") == 1 and "stage 'hold'" in err and "90.00%" in err, err


def test_step_limit_messages_quote_the_preset(ti_cpu, capsys):
    """The unsafe-dt warning and the blow-up message give timestep.rayleigh_fraction and
    steps_per_contact as set, not the defaults."""
    tree = resting_tree(timestep={"dt": 1e-3, "rayleigh_fraction": 0.15, "steps_per_contact": 80.0})
    run = make_run(tree)
    run.start()
    ts = run.ctl.timestep
    warned = run.ctl.warnings[0]
    rule = min(0.15 * ts.rayleigh_time, ts.contact_time / 80.0)
    assert ts.dt_rule == pytest.approx(rule, rel=1e-12)
    assert "0.15 x Rayleigh time" in warned and " / 80 at " in warned, warned
    assert "0.2 x" not in warned and "/ 50" not in warned
    with pytest.raises(SimulationError) as err:
        run.meter.unphysical("a test")
    msg = str(err.value)
    assert f"0.15 x Rayleigh time {0.15 * ts.rayleigh_time:.4g} s" in msg, msg
    assert f"contact time / 80 = {ts.contact_time / 80.0:.4g} s" in msg, msg


def test_progress_line_of_a_bed_at_rest_has_no_nan(ti_cpu):
    """E* = E_k / E_k(0) is undefined for a bed that starts at rest: the line says so ("E* = -")
    and gives E_k itself, in J."""
    run = make_run(resting_tree())
    run.start()
    run.begin()
    row = run.s.rows[-1]
    assert row.kinetic_energy == 0.0
    line = run.progress_line(row)
    assert "nan" not in line and "E* = -" in line and "E_k = 0 J" in line, line
    run.advance()
    run._on_measure()
    line = run.progress_line(run.s.rows[-1])
    assert f"E_k = {run.s.rows[-1].kinetic_energy:.3g} J" in line, line
    moving = make_run(explicit_tree([[0.05, 0.05]], velocities=[[0.1, 0.0]]))
    moving.start()
    moving.begin()
    assert "E* = 1  " in moving.progress_line(moving.s.rows[-1])
