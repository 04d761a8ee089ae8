"""Insertion over time (placement: rain; workbench/insertion.py, fields/insert.py): the count and
mass follow the rate, no grain is inserted overlapping anything, the grains already there keep
their state bit for bit, the new grains move at the asked velocity, until: mass / height stop
where asked, a resumed run inserts the grains an uninterrupted one does, and bad keys give one
line."""
import copy
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.helpers import make_run, resumed_rain_matches
from workbench import preset
from workbench.bed import element_positions
from workbench.errors import PresetError
from workbench.insertion import bed_top
from workbench.run import Run

ROOT = Path(__file__).resolve().parents[1]


def rain_tree(count=60, rain=None, radius=(1.0e-3, 1.5e-3), protocol=None, max_time=0.2, **grains):
    """Disks raining into a 4 cm box (soft grains: a long time step), one thread's serial stepping."""
    g = {"shape": "disk", "count": count, "radius": list(radius) if isinstance(radius, tuple) else radius,
         "placement": "rain",
         "rain": rain if rain is not None else {"rate": 1000.0, "velocity": [0.0, -0.2]}}
    g.update(grains)
    tree = {"name": "rain", "seed": 3, "gravity": 9.81,
            "container": {"width": 0.04, "height": 0.08},
            "material": {"young": 1e7, "friction": 0.3},
            "grains": [g], "engine": {"stepping": "serial"},
            "stop": {"max_time": max_time, "when_packed": False}, "measure": {"every": 0.01}}
    if protocol is not None:
        tree["protocol"] = protocol
    return tree


def _overlaps(st, radius, coat, walls, first_new, owner, period=0.0):
    """Brute force: the new elements' (index >= first_new) smallest clearance to any element of
    another grain (centre distance minus the contact radii; `owner`: each element's grain) and to
    any wall, m."""
    pos, rc = st["element_position"], radius + coat
    worst = math.inf
    for i in range(first_new, len(pos)):
        rel = pos - pos[i]
        if period:   # the minimum image across a periodic x
            rel[:, 0] -= period * np.round(rel[:, 0] / period)
        d = np.hypot(*rel.T) - rc - rc[i]
        d[owner == owner[i]] = math.inf
        worst = min(worst, float(np.min(d)))
        for (p0, p1) in walls:
            seg = p1 - p0
            s = np.clip(np.dot(pos[i] - p0, seg) / np.dot(seg, seg), 0.0, 1.0)
            worst = min(worst, float(np.hypot(*(pos[i] - p0 - s * seg)) - rc[i]))
    return worst


def _advance_to(run, t):
    while run.s.t < t - 1e-12:
        run.advance()


def _watch_insertions(monkeypatch):
    """Each insertion as (t, clusters after it, the new elements' smallest clearance, m, and their
    largest distance from where their grains' poses put them, m), taken right after it, before a
    step moves them."""
    events = []
    due = Run._rain_due

    def checked(self):
        n0, m0 = self.bed.n_clusters, self.bed.n_elements
        due(self)
        if self.bed.n_clusters > n0:
            st, bed = self.world.state(), self.bed
            placed = element_positions(bed.topology, bed.position, bed.angle)[m0:]   # from the poses asked
            events.append((self.s.t, bed.n_clusters,
                           _overlaps(st, bed.topology.element_radius, st["element_coat"], bed.walls, m0,
                                     bed.topology.element_cluster, bed.period),
                           float(np.max(np.abs(st["element_position"][m0:] - placed)))))
    monkeypatch.setattr(Run, "_rain_due", checked)
    return events


def test_inserted_count_follows_the_rate_and_nothing_overlaps(ti_cpu, monkeypatch):
    rate, every = 600.0, 0.04
    run = make_run(rain_tree(count=120, rain={"rate": rate, "every": every, "velocity": [0.0, -0.2]}))
    events = _watch_insertions(monkeypatch)
    run.start()
    run.begin()
    assert run.bed.n_clusters == math.ceil(rate * every)   # event 0 brings those due by t_1
    _advance_to(run, 0.2)
    assert len(events) >= 3 and not run.rain_warnings
    for t, n, gap, _ in events:
        k = round(t / every)
        assert abs(t - every * k) <= float(run.world.dt[None]) * 1.0001   # at the chunk its event falls in
        assert n == min(120, math.ceil(rate * every * (k + 1))), (t, n)
        assert gap >= 0.0, f"an inserted grain overlaps by {-gap:.3g} m at t = {t}"
    assert run.bed.n_clusters == 120 and not run.rain.active


def test_a_full_region_makes_grains_wait_not_overlap(ti_cpu, monkeypatch):
    """Batches due faster than the region empties: fewer enter, with one warning; none overlaps,
    and the count catches up as the region clears."""
    run = make_run(rain_tree(count=120, rain={"rate": 1500.0, "every": 0.02, "velocity": [0.0, -0.2]}))
    events = _watch_insertions(monkeypatch)
    run.start()
    run.begin()
    _advance_to(run, 0.2)
    assert len(run.rain_warnings) == 1 and "the rest wait" in run.rain_warnings[0]
    assert any(n < min(120, math.ceil(1500.0 * 0.02 * (round(t / 0.02) + 1))) for t, n, _, _ in events)
    assert all(gap >= 0.0 for _, _, gap, _ in events), events
    assert run.bed.n_clusters == 120


def test_mass_rate_and_until_mass(ti_cpu):
    mass_rate, every, stop = 0.01, 0.02, 0.9e-3
    run = make_run(rain_tree(count=80, rain={"mass_rate": mass_rate, "every": every, "until": {"mass": stop}}))
    run.start()
    run.begin()
    pool = run.rain.mass
    inserted = []
    while run.rain.active:
        inserted.append((run.rain.events, float(np.sum(run.bed.topology.cluster_mass))))
        run.advance()
    assert len({k for k, _ in inserted}) >= 3
    for k, m in inserted:   # after event k - 1 (at t_{k-1}): the mass due by t_k, within one grain
        due = min(mass_rate * k * every, stop)
        assert due * (1 - 1e-12) <= m < due + float(np.max(pool)), (k, m, due)
    total = float(np.sum(run.bed.topology.cluster_mass))
    last = float(run.bed.topology.cluster_mass[-1])
    assert total >= stop and total - last < stop, "until mass: the grain that reaches the mass is the last"
    n = run.bed.n_clusters
    _advance_to(run, run.s.t + 0.05)
    assert run.bed.n_clusters == n and run.world.n == n


def test_existing_grains_are_bit_identical_across_an_insertion(ti_cpu):
    """Two runs alike up to t = 0.05 s; one inserts a second batch there (above the first, which
    has left the region), the other stops raining after its first batch: the first batch's state
    agrees bit for bit at the event and for the steps after it (until the batches meet)."""
    rain = {"rate": 360.0, "every": 0.05, "velocity": [0.0, -0.1], "region": [0.0, 0.04, 0.05, 0.06]}
    trees = [rain_tree(count=count, rain=rain, radius=1.25e-3) for count in (40, 18)]
    for tree in trees:   # one step for both (the stability limit would follow each run's chunks)
        tree["timestep"] = {"dt": 4e-6}
    a, b = (make_run(tree) for tree in trees)   # b: event 0 brings ceil(360 x 0.05) = 18, then it is done
    for r in (a, b):
        r.start()
        r.begin()
    assert a.bed.n_clusters == b.bed.n_clusters == 18
    _advance_to(a, 0.05)
    _advance_to(b, 0.05)
    assert a.s.steps == b.s.steps
    a._rain_due()
    assert a.bed.n_clusters == 36 and b.rain.active is False
    sa, sb = a.world.state(), b.world.state()
    for k in ("cluster_position", "cluster_angle", "cluster_velocity", "cluster_omega"):
        assert np.array_equal(sa[k][:18], sb[k]), k
    for _ in range(5):   # chunks with the new grains in the world (and their list rebuild)
        a.world.step(100)
        b.world.step(100)
        sa, sb = a.world.state(), b.world.state()
        for k in ("cluster_position", "cluster_velocity", "cluster_omega"):
            assert np.array_equal(sa[k][:18], sb[k]), k
    ca, cb = a.world.checkpoint(), b.world.checkpoint()
    for k in ("world_acc", "world_alpha", "world_lam_prev"):
        assert np.array_equal(ca[k][:18], cb[k]), k


def test_new_grains_move_at_the_asked_velocity_with_the_stage_coats(ti_cpu):
    v = [0.05, -0.3]
    run = make_run(rain_tree(count=50, rain={"rate": 800.0, "every": 0.02, "velocity": v},
                             protocol={"kind": "ica"}))
    run.start()
    run.begin()
    st = run.world.state()
    n0 = run.bed.n_clusters
    assert np.array_equal(st["cluster_velocity"], np.tile(v, (n0, 1)))
    _advance_to(run, 0.02)
    run._rain_due()
    n1 = run.bed.n_clusters
    st = run.world.state()
    mass = run.bed.topology.cluster_mass[n0:n1]
    assert n1 > n0
    np.testing.assert_array_equal(st["cluster_velocity"][n0:n1], np.tile(v, (n1 - n0, 1)))
    np.testing.assert_allclose(np.sum(mass[:, None] * st["cluster_velocity"][n0:n1], axis=0),
                               np.sum(mass) * np.array(v), rtol=1e-12)
    assert np.all(st["cluster_omega"][n0:n1] == 0.0)
    # ICA's coated stage: the new elements carry d_c = ratio x r, as the grains there do
    r = run.bed.topology.element_radius
    assert run.protocol.stage == "coated" and run.protocol.ratio > 0
    np.testing.assert_allclose(st["element_coat"], run.protocol.ratio * r, rtol=1e-12)
    np.testing.assert_allclose(run.ctl.coat, run.protocol.ratio * r, rtol=1e-12)


def test_until_height_stops_when_the_bed_reaches_it(ti_cpu):
    h = 0.012
    run = make_run(rain_tree(count=400, rain={"rate": 1500.0, "every": 0.02, "velocity": [0.0, -0.2],
                                              "until": {"height": h}}, max_time=1.0))
    run.start()
    run.begin()
    tops = []
    while run.rain.active and run.s.t < 1.0:
        n = run.rain.events
        run.advance()
        if run.rain.events > n or not run.rain.active:
            st = run.world.state()
            tops.append(bed_top(run.world.contacts(), run.bed.topology.element_cluster,
                                st["cluster_position"][:, 1] + run.engine.reach))
    assert not run.rain.active, "the bed never reached the height"
    assert run.rain.inserted < 400
    assert tops[-1] >= h and all(t < h for t in tops[:-2]), tops
    n = run.bed.n_clusters
    _advance_to(run, run.s.t + 0.05)
    assert run.bed.n_clusters == n


def test_bed_top_counts_only_grains_joined_to_the_walls():
    # clusters 0-1-2 joined, 0 on the floor (wall 0); 3-4 touch each other only (falling)
    contacts = np.array([[0, -1], [0, 1], [1, 2], [3, 4]])
    tops = np.array([0.01, 0.02, 0.03, 0.09, 0.08])
    assert bed_top(contacts, np.arange(5), tops) == 0.03
    assert bed_top(np.array([[3, 4]]), np.arange(5), tops) == 0.0


def test_a_resumed_run_inserts_the_same_grains(ti_cpu, tmp_path):
    tree = rain_tree(count=90, rain={"rate": 900.0, "every": 0.02, "velocity": [0.0, -0.2]}, max_time=0.12)
    resumed_rain_matches(preset.from_tree(tree, "<test>"), tmp_path, 0.05, 90)   # 2 of 6 events still to come


def test_outputs_see_only_the_grains_inserted_so_far(ti_cpu, tmp_path):
    run = Run(preset.from_tree(rain_tree(count=200, rain={"rate": 500.0, "every": 0.02}, max_time=0.06),
                               "<test>"), tmp_path)
    summary = run.run()
    n = run.rain.inserted
    assert 0 < n < 200 and run.rain.active
    assert summary["n_clusters"] == n and summary["packed"] is False   # not packed while grains still enter
    assert summary["rain"]["inserted"] == n
    with np.load(tmp_path / "final.npz") as f:
        assert len(f["cluster_position"]) == n and np.all(np.isfinite(f["cluster_position"]))


BAD = [({"rate": 10.0, "mass_rate": 0.1}, "grains[0].rain.rate", "exactly one of rain.rate"),
       ({}, "grains[0].rain.rate", "exactly one of rain.rate"),
       ({"rate": -1.0}, "grains[0].rain.rate", "positive"),
       ({"rate": 10.0, "region": [0.0, 0.5, 0.0, 0.01]}, "grains[0].rain.region", "inside the container"),
       ({"rate": 10.0, "region": [0.0, 0.04]}, "grains[0].rain.region", ""),
       ({"rate": 10.0, "until": "forever"}, "grains[0].rain.until", "count, {mass: kg} or {height: m}"),
       ({"rate": 10.0, "until": {"mass": -2}}, "grains[0].rain.until", "positive"),
       ({"rate": 10.0, "until": {"height": 5.0}}, "grains[0].rain.until", "within the container"),
       ({"rate": 10.0, "velocity": [0, -1, 0, 0]}, "grains[0].rain.velocity", ""),
       ({"rate": 10.0, "speed": 1.0}, "grains[0].rain.speed", "unknown key")]


@pytest.mark.parametrize("rain,key,allowed", BAD)
def test_bad_rain_keys_name_the_key(rain, key, allowed):
    with pytest.raises(PresetError) as exc:
        preset.from_tree(rain_tree(rain=rain), "x.yaml")
    msg = str(exc.value)
    assert msg.startswith(f"x.yaml: {key} = ") and allowed in msg and "\n" not in msg, msg


def test_rain_keys_need_placement_rain_and_the_last_group():
    tree = rain_tree()
    tree["grains"][0]["placement"] = "random"
    with pytest.raises(PresetError, match=r"grains\[0\]\.rain = .*only with placement: rain"):
        preset.from_tree(tree, "x.yaml")
    tree = rain_tree()
    tree["grains"] = [copy.deepcopy(tree["grains"][0]), {"shape": "disk", "count": 5, "radius": 1e-3}]
    with pytest.raises(PresetError, match=r"grains\[0\]\.placement = 'rain': a rain group must be the last"):
        preset.from_tree(tree, "x.yaml")
    tree = rain_tree(jitter=0.05)   # the grains enter at rain.velocity exactly
    with pytest.raises(PresetError, match=r"grains\[0\]\.jitter = 0\.05: ignored under placement: rain"):
        preset.from_tree(tree, "x.yaml")
    tree = rain_tree(count=10, rain={"rate": 10.0, "until": {"mass": 1.0}})
    with pytest.raises(PresetError, match=r"grains\[0\]\.rain\.until = .*raise grains\[0\]\.count"):
        make_run(tree)


def test_validate_gives_one_line_for_a_bad_rain_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(rain_tree(rain={"rate": 10.0, "mass_rate": 1.0})))
    r = subprocess.run([sys.executable, "-m", "workbench", "validate", str(path)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and "grains[0].rain.rate" in lines[0], r.stderr


@pytest.mark.parametrize("stepping", ["threads", "launches"])
def test_insertion_steps_the_same_bits_serial_threads_and_launches(ti_cpu, stepping):
    """The engine's three ways to step give the same state bit for bit with grains inserted
    (the threads' ranges and the lists cover the new grains: fields/insert.py)."""
    def final(mode):
        tree = rain_tree(count=90, rain={"rate": 900.0, "every": 0.02, "velocity": [0.0, -0.2]}, max_time=0.1)
        tree["engine"] = {"stepping": mode}
        tree["timestep"] = {"dt": 5e-6}
        run = make_run(tree)
        run.run()
        assert run.rain.inserted == 90
        return run.world.state()
    a, b = final("serial"), final(stepping)
    for k in ("cluster_position", "cluster_velocity", "cluster_omega", "element_position"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.parametrize("kind", ["pour", "ica"])
def test_nothing_counts_as_settled_while_grains_still_enter(ti_cpu, kind):
    """A first batch that settles long before the next: with grains still to come the bed is not
    packed and ICA's coated stage does not end on settling; the same bed with nothing more to
    come is packed (and released) within the same time."""
    def summary(count):
        # (one region for both: the same first batch; a disk rolling on the floor keeps ~1 % of
        # the reference energy, hence the loose energy ratio)
        tree = rain_tree(count=count, rain={"rate": 10.0, "every": 0.6, "velocity": [0.0, -0.2],
                                            "region": [0.0, 0.04, 0.006, 0.016]},
                         radius=1.25e-3, max_time=0.55, protocol={"kind": kind})
        tree["stop"] = {"max_time": 0.55, "when_packed": False,
                        "packed": {"energy_ratio": 0.05, "drift": 5e-3, "window": 0.05}}
        if kind == "ica":
            tree["protocol"]["ica"] = {"release": {"energy_ratio": 0.05, "drift": 5e-3, "window": 0.05}}
        run = make_run(tree)
        s = run.run()
        assert run.bed.n_clusters == 6   # event 0: ceil(10 x 0.6)
        return s, run
    done, run_done = summary(6)
    raining, run_raining = summary(40)
    assert done["packed"] and not run_done.rain.active
    assert not raining["packed"] and run_raining.rain.active
    if kind == "ica":
        assert done["release_time_s"] is not None and raining["release_time_s"] is None
        assert run_raining.protocol.stage == "coated"


def test_ellipses_rain_in_placed_from_their_pose(ti_cpu, monkeypatch):
    """Glued-particle ellipses at random angles: each inserted element sits at its cluster's
    centre plus its offset turned by the cluster's angle (workbench.bed.element_positions), clear
    of everything, and the run's mass is its clusters' (no element summed twice)."""
    tree = rain_tree(count=40, rain={"rate": 300.0, "every": 0.04, "velocity": [0.0, -0.2]}, radius=None,
                     shape="ellipse", semi_axes=[0.003, 0.0012], elements=5, angle="random")
    del tree["grains"][0]["radius"]
    run = make_run(tree)
    events = _watch_insertions(monkeypatch)
    run.start()
    run.begin()
    _advance_to(run, 0.09)
    assert len(events) >= 2, events
    for t, n, gap, off in events:
        assert gap >= 0.0, f"an inserted ellipse overlaps by {-gap:.3g} m at t = {t}"
        assert off < 1e-15, f"inserted elements {off:.3g} m from their grains' poses at t = {t}"
    bed, st = run.bed, run.world.state()
    assert len(st["element_position"]) == bed.n_elements == 5 * bed.n_clusters
    assert len(np.unique(np.round(bed.angle, 12))) == bed.n_clusters   # drawn per grain
    # rigid since: every element's distance from its grain's centre is its offset's
    rel = st["element_position"] - st["cluster_position"][bed.topology.element_cluster]
    np.testing.assert_allclose(np.hypot(*rel.T), np.abs(bed.topology.element_offset[:, 0]), rtol=0, atol=1e-12)


def test_rain_across_a_periodic_side(ti_cpu, monkeypatch):
    """A periodic x: the default region spans the period, grains straddle the seam and none
    overlaps another's image."""
    tree = rain_tree(count=80, rain={"rate": 800.0, "every": 0.03, "velocity": [0.0, -0.2]})
    tree["container"].update(periodic=True, walls=["floor"])
    run = make_run(tree)
    events = _watch_insertions(monkeypatch)
    run.start()
    run.begin()
    _advance_to(run, 0.1)
    assert run.rain.region[:2] == (0.0, 0.04) and run.bed.n_clusters == 80
    assert all(gap >= 0.0 for _, _, gap, _ in events), events
    r = run.bed.topology.element_radius
    x = run.bed.position[:, 0]
    assert np.all((x >= 0.0) & (x < 0.04)) and np.any((x < r) | (x > 0.04 - r))   # some across the seam


def test_a_checkpoint_taken_while_raining_is_analysed_on_the_grains_in_it(ti_cpu, tmp_path):
    from workbench import analyze, rundir
    p = preset.from_tree(rain_tree(count=90, rain={"rate": 900.0, "every": 0.02}), "<test>")
    run = Run(p, tmp_path)
    run.out.mkdir(parents=True, exist_ok=True)
    rundir.write_config(run.out / "config.resolved.yaml", p)
    run.start()
    run.begin()
    _advance_to(run, 0.05)
    run.write_checkpoint()
    n = run.bed.n_clusters
    assert n < 90
    arrays, source = analyze.load_arrays(tmp_path)
    assert source == "checkpoint.npz"
    np.testing.assert_array_equal(arrays["cluster_position"], run.world.state()["cluster_position"])
    np.testing.assert_array_equal(arrays["cluster_mass"], run.bed.topology.cluster_mass)
