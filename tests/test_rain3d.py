"""Insertion over time in 3-D (placement: rain, dimension: 3; workbench/insertion.py, fields/insert.py):
every grain enters, at the rate, none overlapping a grain or a wall at insertion (brute force), in
uniformly random orientations drawn from the seed, the same bits from the same seed, and the bed
at rest weighs its grains on the floor; bad keys give one line."""
import math

import numpy as np
import pytest

from tests.helpers import make_run, resumed_rain_matches
from workbench import preset
from workbench.bed3d import element_positions, wall_distance
from workbench.errors import PresetError
from workbench.run import Run


def rain3d_tree(count=40, rain=None, container=None, grains=None, max_time=0.12, seed=3):
    """Spheres raining into a 3 cm box (soft grains: a long time step), one thread's serial stepping."""
    g = {"shape": "sphere", "count": count, "radius": [1.5e-3, 2.0e-3], "placement": "rain",
         "rain": rain if rain is not None else {"rate": 1000.0, "every": 0.02, "velocity": [0.0, 0.0, -0.2]}}
    g.update(grains or {})
    return {"name": "rain3d", "dimension": 3, "seed": seed, "gravity": 9.81,
            "container": container or {"shape": "box", "width": 0.03, "depth": 0.03, "height": 0.08},
            "material": {"young": 1e7, "friction": 0.3},
            "grains": [g], "protocol": {"kind": "pour"}, "engine": {"stepping": "serial"},
            "stop": {"max_time": max_time, "when_packed": False}, "measure": {"every": 0.01}}


def _clearance(pos, rc, owner, walls, first_new, periods):
    """Brute force: the smallest clearance, m, of the elements from index first_new on to every element
    of another grain (centre distance less both contact radii, minimum image along periodic x, y) and
    to every wall (wall_distance less the contact radius)."""
    worst = math.inf
    for i in range(first_new, len(pos)):
        rel = pos - pos[i]
        for k in range(2):
            if periods[k]:
                rel[:, k] -= periods[k] * np.round(rel[:, k] / periods[k])
        d = np.linalg.norm(rel, axis=1) - rc - rc[i]
        d[owner == owner[i]] = math.inf
        worst = min(worst, float(np.min(d)))
        if len(walls):
            worst = min(worst, float(np.min(wall_distance(walls, pos[i])) - rc[i]))
    return worst


def _watch(monkeypatch):
    """Each insertion as (t, clusters after it, the smallest clearance of the new elements, m, their
    largest distance from where their grains' poses put them, m, the new grains' velocities, m/s),
    right after it, before a step."""
    events = []
    due = Run._rain_due

    def checked(self):
        n0, m0 = self.bed.n_clusters, self.bed.n_elements
        due(self)
        if self.bed.n_clusters > n0:
            st, bed = self.world.state(), self.bed
            placed = element_positions(bed.topology, bed.position, bed.orientation)[m0:]
            rc = bed.topology.element_radius + st["element_coat"]
            events.append((self.s.t, bed.n_clusters,
                           _clearance(st["element_position"], rc, bed.topology.element_cluster, bed.walls, m0,
                                      bed.periods),
                           float(np.max(np.abs(st["element_position"][m0:] - placed))),
                           st["cluster_velocity"][n0:].copy()))
    monkeypatch.setattr(Run, "_rain_due", checked)
    return events


def _advance_to(run, t):
    while run.s.t < t - 1e-12:
        run.advance()


CONTAINERS = {
    "box": {"shape": "box", "width": 0.03, "depth": 0.03, "height": 0.08},
    "cylinder": {"shape": "cylinder", "radius": 0.016, "height": 0.08},
    "periodic": {"shape": "box", "width": 0.03, "depth": 0.03, "height": 0.08, "periodic": ["x", "y"]},
}


@pytest.mark.parametrize("kind", sorted(CONTAINERS))
def test_every_grain_enters_at_the_rate_and_none_overlaps(ti_cpu, monkeypatch, kind):
    rate, every, count = 1000.0, 0.02, 40
    run = make_run(rain3d_tree(count, container=CONTAINERS[kind]))
    events = _watch(monkeypatch)
    run.start()
    run.begin()
    first = run.bed
    assert first.n_clusters == math.ceil(rate * every)   # event 0: those due by t_1
    assert _clearance(first.element_positions(), first.topology.element_radius, first.topology.element_cluster,
                      first.walls, 0, first.periods) >= 0.0
    _advance_to(run, 0.1)
    assert len(events) >= 1 and not run.rain_warnings
    for t, n, gap, moved, v in events:
        k = round(t / every)
        assert abs(t - every * k) <= float(run.world.dt[None]) * 1.0001   # in the chunk its event falls in
        assert n == min(count, math.ceil(rate * every * (k + 1))), (t, n)
        assert gap >= 0.0, f"an inserted grain overlaps by {-gap:.3g} m at t = {t}"
        assert moved < 1e-12   # the world holds them where their poses put them
        assert np.array_equal(v, np.tile([0.0, 0.0, -0.2], (len(v), 1)))   # at the asked velocity
    assert run.bed.n_clusters == count and not run.rain.active
    x0, x1, y0, y1, z0, z1 = run.rain.region
    lo, hi = run.bed.container.bounds()
    if kind == "periodic":   # across the whole period
        assert (x0, x1, y0, y1) == (lo[0], hi[0], lo[1], hi[1])
    assert z1 <= hi[2] and z0 > 0.0


def test_clusters_rain_in_clear_of_everything(ti_cpu, monkeypatch):
    """Prolate spheroids (clusters of spheres): their bounding spheres keep every element clear."""
    tree = rain3d_tree(24, grains={"shape": "prolate", "semi_axes": [3.0e-3, 1.8e-3], "elements": 3,
                                   "radius": None})
    del tree["grains"][0]["radius"]
    run = make_run(tree)
    events = _watch(monkeypatch)
    run.start()
    run.begin()
    _advance_to(run, 0.06)
    assert run.bed.n_clusters == 24 and events
    assert all(gap >= 0.0 for _, _, gap, _, _ in events), events


def test_orientations_are_uniform_quaternions_from_the_seed(ti_cpu):
    """Shoemake's quaternions: unit, and the body z axis uniform on the sphere (<z_z> = 0,
    <z_z^2> = 1/3, within 4 standard errors over the pool)."""
    tree = rain3d_tree(400, rain={"rate": 1.0e5, "every": 0.02, "velocity": [0.0, 0.0, -0.2]},
                       container={"shape": "box", "width": 0.12, "depth": 0.12, "height": 0.08},
                       grains={"radius": 1.0e-3})
    run = make_run(tree)
    run.start()
    q = run.bed.orientation
    assert len(q) == 400
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    w, x, y, z = q.T
    zz = 1.0 - 2.0 * (x * x + y * y)   # R[2, 2]
    n = len(zz)
    assert abs(np.mean(zz)) < 4.0 * math.sqrt(1 / 3 / n)
    assert abs(np.mean(zz ** 2) - 1 / 3) < 4.0 * math.sqrt((1 / 5 - 1 / 9) / n)


def test_the_same_seed_rains_the_same_bits(ti_cpu):
    def final(seed):
        run = make_run(rain3d_tree(30, max_time=0.05, seed=seed))
        run.start()
        run.begin()
        _advance_to(run, 0.05)
        st = run.world.state()
        return st["cluster_position"].copy(), st["cluster_orientation"].copy()
    a, b, c = final(3), final(3), final(4)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_the_bed_at_rest_weighs_its_grains_on_the_floor(ti_cpu):
    """After the rain, at rest: the floor's contact forces sum to the grains' weight, within 1 %."""
    tree = rain3d_tree(30, rain={"rate": 2000.0, "every": 0.01, "velocity": [0.0, 0.0, -0.1]})
    tree["material"]["restitution"] = 0.1
    run = make_run(tree)
    run.start()
    run.begin()
    _advance_to(run, 0.6)
    assert not run.rain.active and run.bed.n_clusters == 30
    pairs, forces, _ = run.world.contact_forces()
    floor = pairs[:, 1] == -1   # wall 0, the box's floor
    weight = float(np.sum(run.bed.topology.cluster_mass)) * 9.81
    assert abs(float(np.sum(forces[floor, 2])) - weight) < 0.01 * weight


@pytest.mark.parametrize("rain, key, allowed", [
    ({"rate": 100.0, "region": [0.0, 0.03, 0.0, 0.03]}, "grains[0].rain.region", "x0, x1, y0, y1, z0, z1"),
    ({"rate": 100.0, "region": [0.0, 0.03, 0.0, 0.03, 0.05, 0.09]}, "grains[0].rain.region", "inside"),
    ({"rate": 100.0, "velocity": [0.0, -0.2]}, "grains[0].rain.velocity", "vx, vy, vz"),
])
def test_bad_3d_rain_keys_name_the_key(rain, key, allowed):
    with pytest.raises(PresetError) as exc:
        preset.from_tree(rain3d_tree(10, rain=rain))
    msg = str(exc.value)
    assert key in msg and allowed in msg and "\n" not in msg


def test_a_resumed_3d_run_inserts_the_same_grains(ti_cpu, tmp_path):
    """A checkpoint between events: the resumed run inserts the grains, orientations included, and
    steps the bits an uninterrupted one does."""
    tree = rain3d_tree(60, rain={"rate": 1000.0, "every": 0.02, "velocity": [0.0, 0.0, -0.2]}, max_time=0.08)
    again, ref = resumed_rain_matches(preset.from_tree(tree, "<test>"), tmp_path, 0.03, 60)   # 1 of 3 events to come
    np.testing.assert_array_equal(again.world.state()["cluster_orientation"], ref.world.state()["cluster_orientation"])


@pytest.mark.parametrize("arrangement", ["layers", "mixed"])
def test_rain_onto_a_tower_group_keeps_clear_of_it(ti_cpu, monkeypatch, arrangement):
    """A lattice group placed at the start, then the rain group: the tower holds the first group
    only (the rain's grains off it, NaN until they enter), the region lies above the finished bed's
    expected top, and no grain enters overlapping the tower's."""
    tree = rain3d_tree(20, max_time=0.06)
    tree["grains"].insert(0, {"shape": "sphere", "count": 30, "radius": 1.5e-3})
    tree["mixing"] = {"arrangement": arrangement}
    run = make_run(tree)
    full = run.rain.full
    assert np.all(np.isfinite(full.position[:30])) and np.all(np.isnan(full.position[30:]))
    assert np.all(np.isnan(full.orientation[30:])) and np.array_equal(full.cluster_group, [0] * 30 + [1] * 20)
    depth = run.protocol.bed_depth(float(np.sum(full.cluster_volume)))
    assert run.rain.region[4] == pytest.approx(depth + 2.0 * 2.0 * float(np.max(run.rain.bound)))
    events = _watch(monkeypatch)
    run.start()
    run.begin()
    first = run.bed
    assert first.n_clusters == 30 + 20   # event 0 brings them all (1000/s x 0.02 s)
    assert _clearance(first.element_positions(), first.topology.element_radius, first.topology.element_cluster,
                      first.walls, int(first.topology.cluster_start[30]), first.periods) >= 0.0


def test_until_height_stops_a_3d_rain_when_the_bed_reaches_it(ti_cpu):
    h = 0.006
    tree = rain3d_tree(400, rain={"rate": 2000.0, "every": 0.02, "velocity": [0.0, 0.0, -0.2],
                                  "until": {"height": h}}, max_time=1.0)
    run = make_run(tree)
    run.start()
    run.begin()
    while run.rain.active and run.s.t < 1.0:
        run.advance()
    assert not run.rain.active, "the bed never reached the height"
    assert 0 < run.rain.inserted < 400
    z = run.world.state()["cluster_position"][:, 2] + run.engine.reach
    assert float(np.max(z)) >= h


def test_a_hoppers_default_region_lies_above_its_filled_cone():
    """Container3D.fill_height: the bulk volume depth x floor area fills the truncated cone first
    (pi tan^2 a ((z - z_A)^3 - (z_o - z_A)^3) / 3 from the outlet z_o up to z), then the cylinder;
    without a funnel, floor + depth."""
    from workbench.bed3d import Container3D
    a, R = math.radians(30.0), 0.025
    c = Container3D("cylinder", radius=R, height=0.15, funnel=(a, 0.004, 0.002))
    z_a, z_r = c.funnel_apex, c.funnel_rim
    z_o = z_a + 0.004 / math.tan(a)
    assert z_o == pytest.approx(0.002, abs=1e-15)   # the outlet at its stated height

    def cone_volume(z):   # the truncated cone's volume from the outlet up to z
        return math.pi * math.tan(a) ** 2 * ((z - z_a) ** 3 - (z_o - z_a) ** 3) / 3.0
    z_h = 0.5 * (z_o + z_r)
    assert c.fill_height(cone_volume(z_h) / (math.pi * R * R)) == pytest.approx(z_h, rel=1e-12)
    assert c.fill_height(0.0) == pytest.approx(z_o, rel=1e-12)
    full = cone_volume(z_r) + math.pi * R * R * 0.01
    assert c.fill_height(full / (math.pi * R * R)) == pytest.approx(z_r + 0.01, rel=1e-12)
    assert Container3D("cylinder", radius=R, height=0.15).fill_height(0.02) == 0.02
