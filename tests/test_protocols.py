"""Each protocol's schedule, as it appears in the time series (SPEC.md "Protocols").

The ICA tests read what `workbench run` writes (timeseries.csv, summary.json,
final.npz, config.resolved.yaml) and re-derive from it, by SPEC.md's and
PHYSICS.md's formulas, what the run must have done: when the release criterion
and the packed criterion first held (`steady_time`), the coat, and the time step
the rule gives after the release (`rule_time_step`).
"""
import math

import numpy as np
import pytest

from helpers import run_to_files
from workbench import physics, preset
from workbench.laws import lightest_contact_point
from workbench.protocols.base import DEFAULT_PACKING
from workbench.run import Run

G = 9.81


def _rows(path, overrides):
    run = Run(preset.load(path, overrides), None)
    run.run()
    return run, run.s.rows


def _col(rows, k):
    return np.array([getattr(r, k) for r in rows])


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
    rayleigh = 0.2 * run.ctl.timestep.rayleigh_time
    assert np.all(dt <= rayleigh * (1 + 1e-12)), "the Rayleigh limit still caps dt"
    assert rule[-1] > 1.25 * rule[0], f"the settled bed should step faster: dt {rule[0]:.3g} -> {rule[-1]:.3g} s"
    fixed, _ = _rows("presets/tiny_disks.yaml", [])
    assert run.s.packed_time is not None and fixed.s.packed_time is not None
    phi, phi_fixed = rows[-1].packing_fraction, fixed.s.rows[-1].packing_fraction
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
    assert np.all(_col(rows, "dt_rule") == rows[0].dt_rule)
    assert np.all(_col(rows, "dt") <= rows[0].dt_rule * (1 + 1e-12))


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
    topo, v_max = run.bed.topology, run.ctl.timestep.v_max
    for young, got in ((y[0], dt[0]), (y[-1], dt[-1])):
        want = physics.stable_time_step(topo.element_radius.min(), lightest_contact_point(topo), 2600.0,
                                        young, 0.25, v_max)["dt"]
        assert got == pytest.approx(want, rel=1e-12), f"the rule's dt at Y = {young:.3g} Pa"
    assert dt[0] / dt[-1] > 5.0


# ------------------------------------------------------------------ ICA, from the run's files
def steady_time(t, ratio, phi, energy_ratio, drift, window, unbalanced=None, balance=None):
    """SPEC.md's steady criterion re-derived over measurements (t, E_k / E_ref, phi), oldest first:
    the first t_k at which E_k / E_ref < energy_ratio at every measurement from the newest one
    at or before t_k - window up to t_k, and phi's range over them < drift, and (the packed
    criterion, `balance` the rows' unbalanced force) balance[k] < unbalanced; None if never."""
    t, ratio, phi = (np.asarray(a, dtype=float) for a in (t, ratio, phi))
    for k in range(len(t)):
        back = np.flatnonzero(t[:k + 1] <= t[k] - window + 1e-12)
        balanced = unbalanced is None or balance[k] < unbalanced
        if len(back) and np.all(ratio[back[-1]:k + 1] < energy_ratio) and np.ptp(phi[back[-1]:k + 1]) < drift \
                and balanced:
            return float(t[k])
    return None


def _ratio(f):
    """E_k / E_ref per row; E_ref = sum m g d, d the equivalent diameter 2 sqrt(A / pi) (SPEC.md "Packed")."""
    e_ref = float(np.sum(f.final["cluster_mass"] * G * 2.0 * np.sqrt(f.final["cluster_area"] / math.pi)))
    assert f.summary["reference_energy"] == pytest.approx(e_ref, rel=1e-12), "E_ref = sum m g d"
    return f.col("kinetic_energy") / f.summary["reference_energy"]


def rule_time_step(f, young, v_max):
    """PHYSICS.md's rule dt = min(0.2 dt_R, t_c,el / 50) for the run's bed at Young's modulus `young`
    (0.2 and 50: the run's timestep.rayleigh_fraction and timestep.steps_per_contact).

    dt_R = pi r_min sqrt(rho / G) / (0.1631 nu + 0.8766), G = Y / (2 (1 + nu)); t_c the elastic
    Hertz contact 2.8683 (m*^2 / (R* Y*^2 v))^(1/5) of the two lightest contact points meeting
    at v_max through the smallest real radii: R* = r_min / 2, m* = m_pt / 2, m_pt = min over
    grains of 1 / (1/m + o_max^2 / I) (o_max its farthest element centre), Y* = Y / (2 (1 - nu^2)).
    """
    fin, mat, ts = f.final, f.config["material"], f.config["timestep"]
    rho, nu = mat["density"], mat["poisson"]
    r_min = float(np.min(fin["element_radius"]))
    reach2 = np.zeros(len(fin["cluster_mass"]))
    np.maximum.at(reach2, fin["element_cluster"], np.sum(fin["element_offset"] ** 2, axis=1))
    m_pt = float(np.min(1.0 / (1.0 / fin["cluster_mass"] + reach2 / fin["cluster_inertia"])))
    t_r = math.pi * r_min * math.sqrt(rho / (young / (2.0 * (1.0 + nu)))) / (0.1631 * nu + 0.8766)
    y_eff = young / (2.0 * (1.0 - nu ** 2))
    t_c = 2.8683 * ((0.5 * m_pt) ** 2 / (0.5 * r_min * y_eff ** 2 * v_max)) ** 0.2
    return {"rayleigh_time": t_r, "contact_time": t_c,
            "dt": min(ts["rayleigh_fraction"] * t_r, t_c / ts["steps_per_contact"])}


def _coat_ratio(f, young):
    """d_c / r = coat_factor x delta / r, delta the corrected Eq. (6)-(7) overlap at the bed depth D:
    delta = (3 F / (4 Y*))^(2/3) (r/2)^(-1/3), F = 2/3 pi r^2 rho D g (so d_c / r is the same for every r)."""
    mat, ica = f.config["material"], f.config["protocol"]["ica"]
    y_eff = young / (2.0 * (1.0 - mat["poisson"] ** 2))
    force = 2.0 / 3.0 * math.pi * mat["density"] * f.summary["bed_depth"] * G     # at r = 1 m
    return ica["coat_factor"] * (3.0 * force / (4.0 * y_eff)) ** (2.0 / 3.0) * 0.5 ** (-1.0 / 3.0)


def _check_release_time_step(f, young_real):
    """The rows after the release step by the rule at the real Young's modulus, for the speed of
    the bed's top after falling through the removed coats, v = sqrt(2 g (d_c / r) D) (>= 0.01 m/s)."""
    stages = f.col("stage")
    v_drop = max(math.sqrt(2.0 * G * _coat_ratio(f, f.col("young")[0]) * f.summary["bed_depth"]), 0.01)
    want = rule_time_step(f, young_real, v_drop)
    ts = f.summary["timestep"]           # the rule's last evaluation: the release's
    assert ts["v_max"] == pytest.approx(v_drop, rel=1e-12), \
        f"the release times the bed for the coat-gap drop speed {v_drop:.5g} m/s, got v_max = {ts['v_max']:.5g}"
    for key in ("rayleigh_time", "contact_time"):
        assert ts[key] == pytest.approx(want[key], rel=1e-12), \
            f"{key} after the release: {ts[key]:.6g} s, expected {want[key]:.6g} s at Y = {young_real:.3g} Pa"
    released = stages == "released"
    dt_rule, dt = f.col("dt_rule")[released], f.col("dt")[released]
    assert np.all(dt_rule == pytest.approx(want["dt"], rel=1e-12)), \
        f"dt_rule after the release {np.unique(dt_rule)}, expected min(0.2 dt_R, t_c / steps_per_contact) = {want['dt']:.6g} s"
    assert np.all(dt <= dt_rule * (1 + 1e-12)), "the step taken never exceeds the rule's"
    assert np.all(f.col("young")[released] == young_real), "the real Young's modulus from the release on"


@pytest.fixture(scope="module")
def tiny_ica(tmp_path_factory):
    """presets/tiny_ica.yaml as it stands: its coated bed settles and is released by the criterion, then packs."""
    return run_to_files(tmp_path_factory.mktemp("tiny_ica") / "run", "presets/tiny_ica.yaml")


def test_ica_coated_stage_then_release(tiny_ica):
    f = tiny_ica
    stages, e, coat = f.col("stage"), f.col("restitution"), f.col("coat_max")
    coated = stages == "coated"
    assert coated[0] and not coated[-1] and stages[-1] == "released"
    assert np.all(e[coated] == 0.02) and np.all(e[~coated] == 0.2)
    assert np.all(coat[~coated] == 0.0)
    # the coat on the largest element: 3 x delta_max(b) at the estimated depth (corrected Eq. (6)-(7))
    cfg = f.config
    packing = cfg["protocol"]["ica"]["expected_packing"] or DEFAULT_PACKING   # (unset: the protocol's default)
    depth = float(np.sum(f.final["cluster_area"])) / (cfg["container"]["width"] * packing)
    assert f.summary["bed_depth"] == pytest.approx(depth, rel=1e-12), "D = total grain area / (width x expected phi)"
    expected = 3.0 * physics.column_overlap(0.0015, 2600, depth, 9.81, 6.5e6, 0.25)
    assert coat[0] == pytest.approx(expected, rel=1e-9)
    assert float(np.max(f.final["element_radius"])) == 0.0015
    assert coat[0] == pytest.approx(_coat_ratio(f, 6.5e6) * 0.0015, rel=1e-12), "d_c = 3 delta(r) of PHYSICS.md"
    c = f.final["element_coat"]
    assert np.all(c == 0.0)
    s = f.summary
    assert s["release_time_s"] is not None and s["release_time_s"] <= 0.6 + 0.011


def test_ica_release_fires_when_the_coated_bed_settles(tiny_ica):
    """release: {energy_ratio: 1e-3, drift: 5e-3, window: 0.05, max_time: 0.6}: the bed is released
    at the first measurement at which the criterion holds over the coated stage's rows, well
    before max_time (so a criterion that never fires, or fires at any other time, fails)."""
    f, s = tiny_ica, tiny_ica.summary
    rel = f.config["protocol"]["ica"]["release"]
    t, stages, phi, ratio = f.col("t"), f.col("stage"), f.col("packing_fraction"), _ratio(f)
    coated = stages == "coated"
    want = steady_time(t[coated], ratio[coated], phi[coated], rel["energy_ratio"], rel["drift"], rel["window"])
    assert want is not None and want < rel["max_time"] - 0.1, \
        f"the tiny_ica bed must settle well before release.max_time = {rel['max_time']} s: criterion at {want}"
    assert s["release_time_s"] == want, \
        f"released at {s['release_time_s']} s, the criterion first held at {want} s"
    assert t[coated][-1] == want, "the release measurement is the coated stage's last"
    assert stages[np.flatnonzero(t > want)[0]] == "released", "the next measurement is of the released bed"


def test_ica_release_restores_the_real_time_step(tiny_ica):
    """After the release the rule's dt is re-derived (PHYSICS.md) for the real Young's modulus and the
    drop speed through the removed coats; the smallest element is 'rayleigh'-bound here, so the
    contact time (which carries the drop speed) is checked from summary.json's timestep."""
    _check_release_time_step(tiny_ica, 6.5e6)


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


def test_packed_only_in_the_final_stage(tmp_path):
    """A packed criterion as loose as the release's and a late fixed release (0.45 s): the coated
    bed meets the criterion long before it is released, but only the released bed's measurements
    count: packed at the first time the criterion holds over the 'released' rows, and the run stops there."""
    packed = {"energy_ratio": 1e-3, "drift": 5e-3, "window": 0.05}
    f = run_to_files(tmp_path / "run", "presets/tiny_ica.yaml",
                     ["protocol.ica.release.time=0.45"] + [f"stop.packed.{k}={v}" for k, v in packed.items()])
    s = f.summary
    t, stages, phi, ratio = f.col("t"), f.col("stage"), f.col("packing_fraction"), _ratio(f)
    coated, released = stages == "coated", stages == "released"
    early = steady_time(t[coated], ratio[coated], phi[coated], **packed)
    assert early is not None and early < 0.45 - 0.1, \
        f"the check needs a coated bed that meets the packed criterion before the release: {early}"
    # a timed release comes at the end of the chunk that reaches it, before that time's measurement
    assert s["release_time_s"] == pytest.approx(0.45, abs=f.col("dt").max()) and t[released][0] == s["release_time_s"]
    assert t[coated][-1] < s["release_time_s"]
    limit = f.config["stop"]["packed"]["unbalanced"]
    assert limit is not None, "the packed criterion asks for force balance by default"
    want = steady_time(t[released], ratio[released], phi[released], **packed, unbalanced=limit,
                       balance=f.col("unbalanced_force")[released])
    assert s["packed"], "tiny_ica packs within stop.max_time = 1.2 s"
    assert s["time_to_packed_s"] > s["release_time_s"]
    assert s["time_to_packed_s"] == want, \
        f"packed at {s['time_to_packed_s']} s; the criterion first held over the released rows at {want} s"
    assert s["sim_time_s"] == want and t[-1] == want, "stop.when_packed: the run ends at the packed time"
    assert 0.0 < s["wall_to_packed_s"] <= s["wall_time_s"]


def test_ica_softened_stage(tmp_path):
    """protocol.ica.young = 6.5e5 Pa (a tenth of the real 6.5e6): the coated stage runs at the soft
    modulus with coats sized for the soft overlap and the soft rule's time step; at the release
    (a set time) the real modulus and the real rule's time step return.

    timestep.steps_per_contact = 20 puts both stages' rule on its Rayleigh limit for any speed the
    bed can reach (checked below), so the coated stage's dt needs no free-fall speed from the test.
    """
    y_soft, y_real = 6.5e5, 6.5e6
    f = run_to_files(tmp_path / "run", "presets/tiny_ica.yaml", [
        f"protocol.ica.young={y_soft}", "protocol.ica.release.time=0.1", "stop.max_time=0.15",
        "timestep.steps_per_contact=20"])
    stages, young, coat, dt_rule = f.col("stage"), f.col("young"), f.col("coat_max"), f.col("dt_rule")
    coated = stages == "coated"
    assert coated[0] and stages[-1] == "released" and f.summary["release_time_s"] == pytest.approx(0.1, abs=0.011)
    assert np.all(young[coated] == y_soft), f"coated stage at Y = {y_soft:g} Pa: {np.unique(young[coated])}"
    assert np.all(f.col("restitution")[coated] == 0.02) and np.all(f.col("restitution")[~coated] == 0.2)
    r_max = float(np.max(f.final["element_radius"]))
    assert np.all(coat[coated] == pytest.approx(_coat_ratio(f, y_soft) * r_max, rel=1e-12)), \
        "coats sized for the softened stage's overlap"
    assert _coat_ratio(f, y_soft) / _coat_ratio(f, y_real) == pytest.approx(10.0 ** (2.0 / 3.0), rel=1e-12)
    soft = rule_time_step(f, y_soft, math.sqrt(2.0 * G * f.config["container"]["height"]) + 0.1)
    assert soft["contact_time"] / 20 > 0.2 * soft["rayleigh_time"], "the contact limit cannot bind"
    assert np.all(dt_rule[coated] == pytest.approx(0.2 * soft["rayleigh_time"], rel=1e-12)), \
        f"coated dt_rule {np.unique(dt_rule[coated])}, expected the soft Rayleigh limit {0.2 * soft['rayleigh_time']:.6g} s"
    assert np.all(f.col("dt")[coated] <= dt_rule[coated] * (1 + 1e-12))
    _check_release_time_step(f, y_real)
    assert dt_rule[coated][0] / dt_rule[~coated][0] == pytest.approx(math.sqrt(10.0), rel=1e-12), \
        "dt_R scales as 1 / sqrt(Y)"
