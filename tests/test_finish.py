"""Cundall's local non-viscous damping (Cundall 1987; Yade NewtonIntegrator.damping) and the
finishing stage that uses it.

The law: each body's force (and moment) component is reduced by F_d = -alpha |F| sign(v), v
the velocity at the half step. Oracles: under a constant force a body accelerates at
(1 - alpha) F / m along its motion and decelerates at (1 + alpha) F / m against it; a column
at rest is left as it is (F -> 0, so F_d -> 0); a linear spring oscillating about its
equilibrium loses amplitude by (A_{k+1} / A_k)^2 = (1 - alpha) / (1 + alpha) every half
cycle (loading stiffer by 1 + alpha, unloading softer by 1 - alpha), which a NumPy
integration of the same law and step reproduces to rounding.
"""
import math

import numpy as np
import pytest
import taichi as ti

from conftest import init_taichi

from helpers import explicit_tree, make_run
from workbench import preset
from workbench.errors import PresetError
from workbench.run import Run

R, RHO, Y, NU, K_N, G = 2.0e-3, 2500.0, 2.0e7, 0.3, 1.0e4, 9.81
ALPHA = 0.3


def _free_disk(v0, alpha=ALPHA):
    tree = explicit_tree([[0.05, 0.05]], [v0], radius=R, young=Y, density=RHO, poisson=NU,
                         gravity=(0.0, -G), width=0.1, height=0.1)
    run = make_run(tree)
    run.start()
    run.world.set_local_damping(alpha)
    return run.world, float(run.world.dt[None])


@pytest.mark.parametrize("alpha", [0.0, 0.2, ALPHA])
def test_constant_force_along_motion_accelerates_at_one_minus_alpha(ti_cpu, alpha):
    """Falling under gravity: v_y falls by n dt (1 - alpha) g over n steps; no force across the
    motion, no damping across (the first steps see the acceleration primed before alpha was set)."""
    w, dt = _free_disk((0.05, -0.1), alpha)
    w.step(5)
    v0 = w.state()["cluster_velocity"][0]
    n = 200
    w.step(n)
    v = w.state()["cluster_velocity"][0]
    assert v[1] - v0[1] == pytest.approx(-n * dt * (1.0 - alpha) * G, rel=1e-10)
    assert v[0] == 0.05


def test_constant_force_against_motion_decelerates_at_one_plus_alpha(ti_cpu):
    """Thrown up against gravity: v_y = v0 - n dt (1 + alpha) g while it rises, then (1 - alpha) g falling."""
    w, dt = _free_disk((0.0, 0.5))
    w.step(5)
    v0 = w.state()["cluster_velocity"][0, 1]
    n_up = int(v0 / ((1.0 + ALPHA) * G * dt)) - 2   # still rising
    w.step(n_up)
    v = w.state()["cluster_velocity"][0, 1]
    assert v - v0 == pytest.approx(-n_up * dt * (1.0 + ALPHA) * G, rel=1e-10)
    assert v > 0.0
    w.step(10)   # past the top: falling, the damping now halves less
    v1 = w.state()["cluster_velocity"][0, 1]
    w.step(100)
    v2 = w.state()["cluster_velocity"][0, 1]
    assert v2 - v1 == pytest.approx(-100 * dt * (1.0 - ALPHA) * G, rel=1e-10)


def _hooke_column(n, alpha=0.0):
    tree = explicit_tree([[0.01, R + 2.0 * R * k] for k in range(n)], radius=R, young=Y, restitution=0.2,
                         density=RHO, poisson=NU, gravity=(0.0, -G), walls=["floor"], width=0.02, height=0.1,
                         contact={"normal": "hooke", "stiffness": K_N})
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    return run


def test_column_at_rest_is_unchanged_by_the_damping(ti_cpu):
    """A column settled without damping (E_k < 1e-20 E_ref) stays put with alpha = 0.3: its forces
    balance, so F_d = alpha |F| ~ 0; positions within 1e-6 of the smallest overlap (m g / k_n),
    overlaps still k m g / k_n."""
    n = 8
    run = _hooke_column(n)
    w, dt = run.world, run.ctl.timestep.dt
    m = 1.0 / float(w.inv_mass[0])
    for _ in range(100):
        w.step(int(round(0.01 / dt)))
        if sum(w.kinetic_energy()) < 1e-20 * n * m * G * R:
            break
    before = w.state()["element_position"].copy()
    w.set_local_damping(ALPHA)
    w.step(2000)
    after = w.state()["element_position"]
    assert np.max(np.abs(after - before)) < 1e-6 * m * G / K_N
    y = np.sort(after[:, 1])
    for k in range(1, n):
        assert 2.0 * R - (y[n - k] - y[n - k - 1]) == pytest.approx(k * m * G / K_N, rel=1e-6)


def _leapfrog_reference(x0, m, k, g, alpha, dt, steps):
    """The engine's scheme in NumPy: velocity Verlet, a = F / m scaled by 1 - alpha sign(a v_half);
    x the disk's height above the floor contact (overlap r - y), F = k (r - y) - m g while touching."""
    def acc(y, v):
        a = (k * max(R - y, 0.0) / m) - g
        return a * (1.0 - alpha * np.sign(a * v))
    y, v = x0, 0.0
    a = acc(y, v)
    ys = np.empty(steps)
    for s in range(steps):
        v += 0.5 * dt * a
        y += dt * v
        a = acc(y, v)
        v += 0.5 * dt * a
        ys[s] = y
    return ys


def _extrema(y):
    """The heights at the turning points (sign changes of the discrete slope)."""
    d = np.diff(y)
    idx = np.flatnonzero(np.sign(d[1:]) != np.sign(d[:-1])) + 1
    return y[idx]


def test_oscillating_contact_loses_the_analytic_factor_per_half_cycle(ti_cpu):
    """A disk on the floor (linear spring, no dashpot) displaced by A below its equilibrium: every
    half cycle (A_{k+1} / A_k)^2 = (1 - alpha) / (1 + alpha) (within 1e-3 at ~200 steps a period), and
    the trajectory is the NumPy integration of the same law to 1e-9 of the amplitude."""
    run = _hooke_column(1)
    w = run.world
    m = 1.0 / float(w.inv_mass[0])
    for k in range(w.n_walls):   # the dashpot off: the only loss is the local damping
        w.set_wall_params(k, float(w.wall_y[k]), float(w.wall_g[k]), 0.0, float(w.wall_mu[k]))
    omega = math.sqrt(K_N / m)
    dt = 2.0 * math.pi / omega / 200
    w.set_dt(dt)
    y_eq = R - m * G / K_N
    amp = 0.5 * m * G / K_N              # stays in contact: the overlap never reaches 0
    y0 = y_eq - amp
    w.set_state(np.array([[0.01, y0]]), np.zeros(1), np.zeros((1, 2)), np.zeros(1))
    w.set_local_damping(ALPHA)
    steps = 800
    ys = np.empty(steps)
    for s in range(steps):
        w.step(1)
        ys[s] = w.state()["cluster_position"][0, 1]
    ref = _leapfrog_reference(y0, m, K_N, G, ALPHA, dt, steps)
    assert np.max(np.abs(ys - ref)) < 1e-9 * amp
    a = np.abs(_extrema(np.concatenate([[y0], ys])) - y_eq)
    assert len(a) >= 6
    ratios = (a[1:] / a[:-1]) ** 2
    assert ratios == pytest.approx(np.full(len(ratios), (1.0 - ALPHA) / (1.0 + ALPHA)), rel=1e-3)


def test_local_damping_outside_zero_to_one_is_refused(ti_cpu):
    w, _ = _free_disk((0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="0 <= alpha < 1"):
        w.set_local_damping(1.0)


# ------------------------------------------------------------------ the finishing stage (protocol.ica.finish)
FINISH = ["protocol.ica.finish.damping=0.3"]


@pytest.fixture(scope="module")
def finished():
    """presets/tiny_ica.yaml with finish.damping = 0.3 (then_relax: the default), run to packed."""
    init_taichi("f64")
    run = Run(preset.load("presets/tiny_ica.yaml", FINISH), None)
    run.run()
    yield run
    ti.reset()


def _cols(rows, *keys):
    return [np.array([getattr(r, k) for r in rows]) for k in keys]


def test_finish_damps_until_packed_then_relaxes_undamped(finished):
    """coated -> finishing (alpha = 0.3) -> released (alpha = 0): finishing ends at the first
    measurement where stop.packed's energy and drift criterion held over its rows; the bed is
    packed by the full criterion over the released rows only; the world ends undamped."""
    from test_protocols import steady_time
    run = finished
    sp = run.p.stop.packed
    assert [st.name for st in run.protocol.plan] == ["coated", "finishing", "released"]
    assert [st.local_damping for st in run.protocol.plan] == [0.0, 0.3, 0.0]
    assert [st.final for st in run.protocol.plan] == [False, False, True]
    t, stage, phi, ek, unb = _cols(run.s.rows, "t", "stage", "packing_fraction", "kinetic_energy",
                                   "unbalanced_force")
    ratio = ek / run.e_ref
    fin, rel = stage == "finishing", stage == "released"
    assert fin.any() and rel.any()
    assert np.all(np.flatnonzero(fin) < np.flatnonzero(rel)[0])
    t_fin = steady_time(t[fin], ratio[fin], phi[fin], sp.energy_ratio, sp.drift, sp.window)
    times = run.protocol.stage_times()
    assert times["released"] == t_fin, "the finishing stage ends when stop.packed's criterion holds"
    want = steady_time(t[rel], ratio[rel], phi[rel], sp.energy_ratio, sp.drift, sp.window,
                       unbalanced=sp.unbalanced, balance=unb[rel])
    assert run.s.packed_time == want and want > t_fin
    assert float(run.world.local_damping[None]) == 0.0 and run.ctl.local_damping == 0.0


def test_finish_without_relax_reports_the_damped_bed(ti_cpu):
    """then_relax: false: the release itself is damped (one final stage holding alpha)."""
    run = Run(preset.load("presets/tiny_ica.yaml", FINISH + ["protocol.ica.finish.then_relax=false"]), None)
    run.start()
    plan = run.protocol.plan
    assert [(st.name, st.local_damping, st.final) for st in plan] == [("coated", 0.0, False), ("released", 0.3, True)]
    assert float(run.world.local_damping[None]) == 0.0, "the coated stage is undamped"


def test_finish_off_leaves_the_plan_as_it_was(ti_cpu):
    run = Run(preset.load("presets/tiny_ica.yaml", []), None)
    assert run.p.protocol.ica.finish.damping == 0.0
    run.start()
    assert [(st.name, st.local_damping) for st in run.protocol.plan] == [("coated", 0.0), ("released", 0.0)]


@pytest.mark.parametrize("value", ["1.0", "-0.1"])
def test_finish_damping_outside_zero_to_one_is_one_preset_error(value):
    with pytest.raises(PresetError) as exc:
        preset.load("presets/tiny_ica.yaml", [f"protocol.ica.finish.damping={value}"])
    assert "protocol.ica.finish.damping" in str(exc.value) and "[0.0, 1.0)" in str(exc.value)


def test_lammps_deck_refuses_a_damped_stage(ti_cpu):
    """The deck does not translate the local damping: one error naming the key and the stage."""
    from pathlib import Path

    from workbench.exports import ExportError
    from workbench.exports.deck import _unsupported
    run = Run(preset.load("presets/tiny_ica.yaml", FINISH), None)
    run.start()
    with pytest.raises(ExportError, match=r"protocol.ica.finish.damping: stage 'finishing'"):
        _unsupported(run.p, run.protocol.plan, Path("run/config.resolved.yaml"))
    plain = Run(preset.load("presets/tiny_ica.yaml", []), None)
    plain.start()
    _unsupported(plain.p, plain.protocol.plan, Path("run/config.resolved.yaml"))


def _damped_pour(stepping: str, threads: int, steps: int = 600):
    from test_invariants import _dense_tree, _on_stepping
    init_taichi("f64", threads)
    run = _on_stepping(make_run(_dense_tree()), stepping)
    run.world.set_local_damping(ALPHA)
    run.world.step(steps)
    return run.world.state(), run.world.contact_steps


def test_damped_pour_is_the_same_on_every_stepping_path():
    """The damping lives in the one gather every path runs: the serial chunk, two persistent
    threads and the launches give the same damped dense pour bit for bit."""
    ref, contacts = _damped_pour("serial", 1)
    assert contacts > 1000, "the check needs contacts"
    for stepping in ("threads", "launches"):
        got, _ = _damped_pour(stepping, 2)
        for k in ref:
            assert np.array_equal(got[k], ref[k]), f"{k}: {stepping} differs from serial"
    ti.reset()
