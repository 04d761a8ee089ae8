"""Each protocol's schedule, as it appears in the time series (SPEC.md "Protocols")."""
import numpy as np
import pytest

from workbench import physics, preset
from workbench.laws import lightest_contact_point
from workbench.run import Run


def _rows(path, overrides):
    run = Run(preset.load(path, overrides), None)
    run.run()
    return run, run.s.rows


def _col(rows, k):
    return np.array([r[k] for r in rows])


def test_pour_holds_real_parameters(ti_cpu):
    run, rows = _rows("presets/tiny_disks.yaml", ["stop.max_time=0.1"])
    assert set(_col(rows, "stage")) == {"pour"}
    assert np.all(_col(rows, "gravity_factor") == 1.0)
    assert np.all(_col(rows, "restitution") == 0.2) and np.all(_col(rows, "coat_max") == 0.0)


def test_adaptive_time_step_follows_the_measured_speed(ti_cpu):
    """timestep.adapt: after each measurement dt is the safe step for 2 x (speed + g x interval);
    no grain outruns the speed its step was made for; the settled bed steps faster."""
    run, rows = _rows("presets/tiny_disks.yaml", ["timestep.adapt=true"])
    dt, v, rule, stab = _col(rows, "dt"), _col(rows, "speed_max"), _col(rows, "dt_rule"), _col(rows, "dt_stability")
    topo, every = run.bed.topology, 0.01
    m_point = lightest_contact_point(topo)
    assert m_point == pytest.approx(topo.cluster_mass.min(), rel=1e-12), "a disk's contact point weighs m"
    for i in range(len(rows) - 1):
        bound = 2.0 * (v[i] + 9.81 * every)
        want = physics.stable_time_step(topo.element_radius.min(), m_point, 2600.0, 6.5e6, 0.25, bound)["dt"]
        assert rule[i + 1] == pytest.approx(want, rel=1e-12), f"row {i + 1}: the rule's dt for {bound:.3g} m/s"
        assert dt[i + 1] == pytest.approx(min(want, stab[i + 1]), rel=1e-12), "dt = min(rule, stability limit)"
        assert v[i + 1] <= bound, f"row {i + 1}: a grain reached {v[i + 1]:.3g} m/s, beyond the {bound:.3g} m/s bound"
    rayleigh = 0.2 * run.ctl.timestep["rayleigh_time"]
    assert np.all(dt <= rayleigh * (1 + 1e-12)), "the Rayleigh limit still caps dt"
    assert rule[-1] > 1.25 * rule[0], f"the settled bed should step faster: dt {rule[0]:.3g} -> {rule[-1]:.3g} s"
    fixed, _ = _rows("presets/tiny_disks.yaml", [])
    assert run.s.packed_time is not None and fixed.s.packed_time is not None
    phi, phi_fixed = rows[-1]["packing_fraction"], fixed.s.rows[-1]["packing_fraction"]
    assert phi == pytest.approx(phi_fixed, abs=0.01), "the same bed packs to the same fraction"
    # (fewer steps overall is no longer promised: in the settled bed the dashpots' measured
    # stability limit, not the speed rule, sets both runs' dt)


def test_saa_gravity_ramps_uniformly_then_holds(ti_cpu):
    run, rows = _rows("presets/tiny_saa.yaml", ["stop.max_time=0.5", "stop.when_packed=false"])
    t, k = _col(rows, "t"), _col(rows, "gravity_factor")
    ramp = t < 0.3 - 0.011                 # the factor is set per chunk of steps
    expected = 5.0 + (1.0 - 5.0) * t[ramp] / 0.3
    assert np.allclose(k[ramp], expected, atol=4.0 * 0.011 / 0.3), "k(t) = k0 + (1 - k0) t / T"
    assert np.all(k[t >= 0.3 + 1e-9] == 1.0)
    stages = _col(rows, "stage")
    assert stages[0] == "ramp" and stages[-1] == "hold"
    # the rule's time step is computed for the largest gravity of the run (free fall at 5 g)
    assert np.all(_col(rows, "dt_rule") == rows[0]["dt_rule"])
    assert np.all(_col(rows, "dt") <= rows[0]["dt_rule"] * (1 + 1e-12))


def test_saa_stiffness_variant_ramps_young_geometrically(ti_cpu):
    run, rows = _rows("presets/tiny_saa.yaml", [
        "protocol.saa.variant=stiffness", "protocol.saa.young_start=6.5e4",
        "stop.max_time=0.4", "stop.when_packed=false"])
    t, y, dt = _col(rows, "t"), _col(rows, "young"), _col(rows, "dt_rule")
    assert np.all(_col(rows, "gravity_factor") == 1.0)
    mid = (t > 0.05) & (t < 0.25)
    expected = 6.5e4 * (6.5e6 / 6.5e4) ** (t[mid] / 0.3)
    assert np.allclose(y[mid], expected, rtol=0.1), "Y(t) = Y0 (Y/Y0)^(t/T)"
    assert y[-1] == 6.5e6
    assert np.all(np.diff(dt) <= 1e-15), "dt shrinks as the grains stiffen (recomputed)"
    topo, v_max = run.bed.topology, run.ctl.timestep["v_max"]
    for young, got in ((y[0], dt[0]), (y[-1], dt[-1])):
        want = physics.stable_time_step(topo.element_radius.min(), lightest_contact_point(topo), 2600.0,
                                        young, 0.25, v_max)["dt"]
        assert got == pytest.approx(want, rel=1e-12), f"the rule's dt at Y = {young:.3g} Pa"
    assert dt[0] / dt[-1] > 5.0


def test_ica_coated_stage_then_release(ti_cpu):
    run, rows = _rows("presets/tiny_ica.yaml", [])
    stages, e, coat = _col(rows, "stage"), _col(rows, "restitution"), _col(rows, "coat_max")
    coated = stages == "coated"
    assert coated[0] and not coated[-1] and stages[-1] == "released"
    assert np.all(e[coated] == 0.02) and np.all(e[~coated] == 0.2)
    assert np.all(coat[~coated] == 0.0)
    # the coat on the largest element: 3 x delta_max(b) at the estimated depth (corrected Eq. (6)-(7))
    p = run.p
    depth = float(np.sum(run.bed.cluster_area)) / (p.container.width * p.protocol.ica.expected_packing)
    expected = 3.0 * physics.column_overlap(0.0015, 2600, depth, 9.81, 6.5e6, 0.25)
    assert coat[0] == pytest.approx(expected, rel=1e-9)
    c = run.world.coat.to_numpy()
    assert np.all(c == 0.0)
    s = run.summary()
    assert s["release_time_s"] is not None and s["release_time_s"] <= 0.6 + 0.011


def test_ica_coat_thickness_follows_each_element_radius(ti_cpu):
    run = Run(preset.load("presets/tiny_ica.yaml", []), None)
    r = run.bed.topology.element_radius
    coat = run.protocol.full_coat
    assert np.ptp(r) > 0
    assert np.allclose(coat / r, coat[0] / r[0], rtol=1e-12), "d_c is proportional to each element's radius"


def test_ica_shrink_removes_coats_linearly(ti_cpu):
    run, rows = _rows("presets/tiny_ica.yaml", [
        "protocol.ica.removal=shrink", "protocol.ica.shrink_time=0.1",
        "protocol.ica.release.time=0.2", "stop.max_time=0.45", "stop.when_packed=false"])
    t, coat, stages = _col(rows, "t"), _col(rows, "coat_max"), _col(rows, "stage")
    full = coat[0]
    shrink = stages == "shrinking"
    assert shrink.sum() >= 5
    expected = full * (1.0 - (t[shrink] - 0.2) / 0.1)
    assert np.allclose(coat[shrink], expected, atol=0.05 * full)
    assert np.all(coat[t > 0.31] == 0.0) and stages[-1] == "released"
    assert np.all(_col(rows, "restitution")[shrink] == 0.2), "real restitution from the release on"


def test_ica_plus_saa_waits_for_one_g(ti_cpu):
    run, rows = _rows("presets/tiny_ica.yaml", [
        "protocol.kind=ica+saa", "protocol.saa.gravity_factor=4", "protocol.saa.ramp_time=0.3",
        "protocol.ica.release.max_time=0.05", "stop.max_time=0.5"])
    t, k, stages = _col(rows, "t"), _col(rows, "gravity_factor"), _col(rows, "stage")
    assert k[0] == 4.0 and np.all(k[t > 0.31] == 1.0)
    assert np.all(stages[t < 0.29] == "coated"), "no release before the ramp reaches 1 g"
    assert "released" in set(stages)


def test_packed_only_in_the_final_stage(ti_cpu):
    run, rows = _rows("presets/tiny_ica.yaml", [])
    s = run.summary()
    if s["packed"]:
        assert s["time_to_packed_s"] > s["release_time_s"]
