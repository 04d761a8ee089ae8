"""Raining under a moving piston (placement: rain with protocol.kind: compress; workbench/insertion.py):
every grain enters inside the container as it stands at its insertion, its bounding sphere (2-D:
disk) below the piston where the servo has brought it (the 3-D lid, the 2-D top wall), and clear of
every wall there (brute force against the walls' positions at each insertion time); where the part of
the region below the piston holds no room, the grains wait and one warning line names the piston and
its height; a run whose walls stand still inserts the same grains, bit for bit, as before the
region learnt to stop at a piston (digests of the final positions)."""
import hashlib
import math

import numpy as np
import pytest

from tests.helpers import make_run
from workbench.bed3d import wall_distance
from workbench.run import Run

RHO, Y, NU = 2600.0, 1.0e7, 0.25


def compress3d_rain_tree(region=None, rate=1.0e9, every=1.0, max_time=1.5):
    """80 bidisperse spheres raining at rest (no gravity while compressing) into a 10 x 10 mm periodic
    box 40 mm tall whose lid is the servo piston at P = 100 Pa."""
    rain = {"rate": rate, "every": every, "velocity": [0.0, 0.0, 0.0]}
    if region is not None:
        rain["region"] = region
    return {"name": "rain-lid", "dimension": 3, "seed": 2, "gravity": 9.81,
            "container": {"shape": "box", "width": 0.01, "depth": 0.01, "height": 0.04, "lid": True,
                          "periodic": ["x", "y"]},
            "material": {"density": RHO, "young": Y, "poisson": NU, "restitution": 0.2, "friction": 0.0},
            "contact": {"tangential": "coulomb"},
            "grains": [{"shape": "sphere", "count": 80, "placement": "rain",
                        "radius": {"distribution": "discrete", "sizes": [1.0e-3, 1.4e-3], "fractions": [0.5, 0.5]},
                        "rain": rain}],
            "protocol": {"kind": "compress", "compress": {"pressure": 100.0, "inertial_number": 0.05}},
            "stop": {"max_time": max_time, "when_packed": True,
                     "packed": {"energy_ratio": 1e-9, "drift": 1e-3, "window": 0.02}},
            "measure": {"every": 0.002}}


def compress2d_rain_tree(region=None, rate=1.0e9, every=0.2, max_time=1.0, walls=("floor", "top")):
    """60 bidisperse disks raining at rest into a 30 mm wide box (periodic x without side walls) 64 mm
    tall whose top wall is the servo piston at P = 20 Pa."""
    r1, r2, width, height = 0.0015, 0.0021, 0.03, 0.064
    rain = {"rate": rate, "every": every, "velocity": [0.0, 0.0]}
    if region is not None:
        rain["region"] = region
    container = {"width": width, "height": height, "walls": list(walls)}
    if "left" not in walls:
        container["periodic"] = ["x"]
    return {"name": "rain-top", "seed": 1, "gravity": 9.81, "container": container,
            "material": {"density": RHO, "young": 6.5e6, "poisson": NU, "restitution": 0.2, "friction": 0.0},
            "grains": [{"shape": "disk", "count": 60, "placement": "rain",
                        "radius": {"distribution": "discrete", "sizes": [r1, r2], "fractions": [0.5, 0.5]},
                        "rain": rain}],
            "protocol": {"kind": "compress", "compress": {"pressure": 20.0, "inertial_number": 0.05}},
            "stop": {"max_time": max_time, "when_packed": True,
                     "packed": {"energy_ratio": 1e-7, "drift": 1e-3, "window": 0.05}},
            "measure": {"every": 0.01}}


def _watch(monkeypatch):
    """Each insertion event after t = 0 as (t, the walls as they stood then (the bed's form), the new
    grains' positions and bounding radii), recorded around the run's rain step, before the chunk's
    steps."""
    events = []
    due = Run._rain_due

    def checked(self):
        n0, k0 = self.rain.inserted, self.rain.events
        walls = self.engine.standing_walls().copy()
        due(self)
        n1 = self.rain.inserted
        if self.rain.events > k0:
            events.append((self.s.t, walls, self.rain.position[n0:n1].copy(), self.rain.bound[n0:n1].copy()))
    monkeypatch.setattr(Run, "_rain_due", checked)
    return events


def _warned_height(warning, axis):
    """The piston's height a warning gives, m ("... (at z = 0.005404 m now) ...")."""
    return float(warning.split(f"(at {axis} = ")[1].split(" m now)")[0])


def _run(tree, monkeypatch):
    run = make_run(tree)
    events = _watch(monkeypatch)
    run.start()
    run.begin()
    start = run.rain.inserted
    while not run.done:
        run.advance()
    return run, start, events


def _segment_distance(walls, x):
    """Brute force: the distance of the point x (2,) from each wall segment (k, 2, 2), m."""
    p0, p1 = walls[:, 0], walls[:, 1]
    seg = p1 - p0
    s = np.clip(np.einsum("ij,ij->i", x - p0, seg) / np.einsum("ij,ij->i", seg, seg), 0.0, 1.0)
    return np.hypot(*(x - p0 - s[:, None] * seg).T)


def _piston_warnings(run, name):
    return [w for w in run.rain_warnings if f"the {name} (at " in w]


# ------------------------------------------------------------------ 3-D: the lid
@pytest.mark.parametrize("tall", [False, True])
def test_3d_rain_enters_below_the_lid_where_it_stands(ti_cpu, monkeypatch, tall):
    """The default region (above the bed's expected top) lies above the lid once it has come down:
    the grains due at t = 1 s wait, one line names the lid and its height. A region the container's
    full height: the grains due while the lid comes down enter below it."""
    tree = compress3d_rain_tree(region=[0.0, 0.01, 0.0, 0.01, 0.0, 0.04], rate=100.0, every=0.1, max_time=0.8) \
        if tall else compress3d_rain_tree(max_time=2.1)
    run, start, events = _run(tree, monkeypatch)
    lid = run.protocol.piston.wall
    z1 = run.rain.region[5]
    clipped = 0
    for t, walls, pos, bound in events:
        h = float(walls[lid, 3])
        assert np.all(pos[:, 2] + bound <= h * (1 + 1e-12)), \
            f"t = {t:.4g} s: a grain's top at {np.max(pos[:, 2] + bound):.5g} m, the lid at {h:.5g} m"
        gaps = np.min(wall_distance(walls, pos), axis=1) - bound   # clear of every wall as it stood
        assert np.all(gaps >= -1e-15), (t, gaps)
        clipped += h < z1
    piston = _piston_warnings(run, "lid")
    assert len(piston) <= 1
    if tall:
        assert clipped >= 2 and run.rain.inserted > start   # grains entered under the lid come down
    else:   # events at t = 1 s and 2 s, the lid below the region: the grains wait, one line says why
        assert run.rain.inserted == start < run.rain.total and len(events) == 2
        assert all(len(pos) == 0 for _, _, pos, _ in events)
        h = float(events[0][1][lid, 3])
        assert h < run.rain.region[4]
        assert len(piston) == 1 and "lies above the lid" in piston[0], run.rain_warnings
        assert _warned_height(piston[0], "z") == float(f"{h:.4g}")


# ------------------------------------------------------------------ 2-D: the top wall
@pytest.mark.parametrize("walls", [("floor", "top"), ("left", "right", "floor", "top")])
def test_2d_rain_enters_below_the_top_wall_where_it_stands(ti_cpu, monkeypatch, walls):
    """A region the container's full height, grains due every 0.2 s while the top wall comes down: each
    disk enters below the wall where it stands, clear of every wall; with the default region (above
    the bed's expected top) the later grains wait once the wall is below it, one line naming it."""
    H = 0.064
    tall = compress2d_rain_tree(region=[0.0, 0.03, 0.0, H], rate=40.0, every=0.2, walls=walls)
    run, start, events = _run(tall, monkeypatch)
    top = run.protocol.piston.wall
    y1, clipped = run.rain.region[3], 0
    for t, segs, pos, bound in events:
        h = float(segs[top, 0, 1])
        assert np.all(pos[:, 1] + bound <= h * (1 + 1e-12)), \
            f"t = {t:.4g} s: a disk's top at {np.max(pos[:, 1] + bound):.5g} m, the top wall at {h:.5g} m"
        for x, r in zip(pos, bound):
            assert np.min(_segment_distance(segs, x)) >= r * (1 - 1e-12)
        clipped += h < y1
    assert clipped >= 2 and run.rain.inserted > start
    run, start, events = _run(compress2d_rain_tree(every=1.0, max_time=2.1, walls=walls), monkeypatch)
    piston = _piston_warnings(run, "top wall")
    assert run.rain.inserted == start < run.rain.total and len(events) == 2
    assert all(len(pos) == 0 for _, _, pos, _ in events)
    h = float(events[0][1][top, 0, 1])
    assert h < run.rain.region[2]
    assert len(piston) == 1 and "lies above the top wall" in piston[0], run.rain_warnings
    assert _warned_height(piston[0], "y") == float(f"{h:.4g}")


# ------------------------------------------------------------------ walls that stand still: the same bits
def _still_tree2d():
    """Disks raining into a 4 cm box closed by a fixed top wall (the pour protocol)."""
    return {"name": "rain", "seed": 3, "gravity": 9.81,
            "container": {"width": 0.04, "height": 0.08, "walls": ["left", "right", "floor", "top"]},
            "material": {"young": 1e7, "friction": 0.3},
            "grains": [{"shape": "disk", "count": 30, "radius": [1.0e-3, 1.5e-3], "placement": "rain",
                        "rain": {"rate": 1000.0, "every": 0.01, "velocity": [0.0, -0.2]}}],
            "engine": {"stepping": "serial"},
            "stop": {"max_time": 0.04, "when_packed": False}, "measure": {"every": 0.01}}


def _still_tree3d():
    """Spheres raining into a 3 cm box closed by a fixed lid (the pour protocol)."""
    return {"name": "rain3d", "dimension": 3, "seed": 3, "gravity": 9.81,
            "container": {"shape": "box", "width": 0.03, "depth": 0.03, "height": 0.08, "lid": True},
            "material": {"young": 1e7, "friction": 0.3},
            "grains": [{"shape": "sphere", "count": 24, "radius": [1.5e-3, 2.0e-3], "placement": "rain",
                        "rain": {"rate": 400.0, "every": 0.02, "velocity": [0.0, 0.0, -0.2]}}],
            "protocol": {"kind": "pour"}, "engine": {"stepping": "serial"},
            "stop": {"max_time": 0.07, "when_packed": False}, "measure": {"every": 0.01}}


# sha256 of the final cluster positions (float64 bytes), first 16 hex digits, as the rain placed them
# before it took the walls where they stand
STILL_DIGESTS = {"2d": "7a4fcc27b2e9b61f", "3d": "df49b4d43cd60d26"}


@pytest.mark.parametrize("dim", ["2d", "3d"])
def test_rain_between_walls_that_stand_still_places_the_same_bits(ti_cpu, dim):
    run = make_run(_still_tree2d() if dim == "2d" else _still_tree3d())
    run.start()
    run.begin()
    while not run.done:
        run.advance()
    assert run.rain.inserted == run.rain.total and run.rain.events == 3 and not run.rain_warnings
    pos = np.ascontiguousarray(run.world.state()["cluster_position"], dtype=np.float64)
    assert hashlib.sha256(pos.tobytes()).hexdigest()[:16] == STILL_DIGESTS[dim]
