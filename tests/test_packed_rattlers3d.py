"""stop.packed.rattlers: exclude in dimension 3: the packed criterion's energy ratio without the rattlers'
kinetic energy, the rattlers by the 3-D analysis' rule (workbench.analysis3d: measure3d.rattlers on the
load-bearing contacts, fewer than analysis.rattler_threshold(friction, 3); no gravity cone).

- the measurement's rattlers are the ones `workbench analyze` finds on the same final.npz: a periodic
  sphere pour (load-bearing contacts across the periodic images) and a box of glued-sphere clumps,
  each mid-pour (some grains landed, some in flight);
- a sphere in flight beside a settling bed keeps `include` from ever calling the bed packed; with
  `exclude` it packs when the same bed with that sphere at rest packs, and the energy it left out is
  the flight's 1/2 m v^2;
- the fraction guard: spheres in free fall are all rattlers (non-rattler energy 0), never packed.
"""
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from workbench import analyze, cli, preset
from workbench.run import Run
from workbench.shapes3d import write_clump

ROOT = Path(__file__).resolve().parents[1]
DENSITY = 2600.0


def _finished(tree: dict, out: Path) -> Run:
    p = preset.from_tree(tree, "<test>")
    run = Run(p, out)
    run.run()
    return run


def _analyze_mask(run: Run, out: Path) -> np.ndarray:
    """The rattlers `workbench analyze` reports on the run folder's final.npz."""
    return np.asarray(analyze.analyze_run(out, plots=False)["contacts"]["rattler_mask"], dtype=bool)


def _quiet(tree: dict, max_time: float) -> dict:
    tree["stop"] = {"max_time": max_time, "when_packed": False,
                    "packed": {"energy_ratio": 1e-5, "drift": 1e-3, "window": 0.05, "rattlers": "exclude"}}
    tree["checkpoint"] = {"enabled": False}
    tree["render"] = {"enabled": False}
    return tree


def _check_same_as_analyze(run: Run, out: Path) -> np.ndarray:
    mask = run.meter.rattlers()
    final = np.load(out / "final.npz")
    assert float(final["t"]) == run.s.rows[-1].t, "final.npz is the last measurement's bed"
    assert np.array_equal(mask, _analyze_mask(run, out))
    assert 0 < int(mask.sum()) < len(mask), "mid-pour: some grains held, some in flight"
    return mask


def test_the_measurement_finds_the_rattlers_analyze_finds_periodic_spheres(ti_cpu, tmp_path):
    """Mid-pour in a box periodic along x and y: the live mask is analyze's, and some load-bearing
    contacts join grains across a periodic boundary (their normals taken by the minimum image)."""
    tree = yaml.safe_load((ROOT / "presets/periodic_spheres3d.yaml").read_text())
    tree["grains"][0]["count"] = 120
    run = _finished(_quiet(tree, 0.2), tmp_path / "run")
    mask = _check_same_as_analyze(run, tmp_path / "run")
    final = np.load(tmp_path / "run" / "final.npz")
    pairs = final["contact_pairs"]
    gg = pairs[:, 1] >= 0
    x = final["element_position"]
    d = np.abs(x[pairs[gg, 0]] - x[pairs[gg, 1]])[:, :2]
    assert np.any(d > 0.5 * np.asarray(final["period"])[:2]), "a contact across a periodic boundary"
    assert np.count_nonzero(~mask) >= 4


def test_the_measurement_finds_the_rattlers_analyze_finds_clumps(ti_cpu, tmp_path):
    """Glued-sphere clumps (tetrahedra of four spheres) poured into a box, mid-pour: each grain pair's
    contact the sum of its element contacts, the live mask analyze's."""
    clump = tmp_path / "tetra.csv"
    write_clump(clump, 1.2e-3 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]),
                np.array([1.5e-3, 1.4e-3, 1.3e-3, 1.2e-3]))
    tree = {"name": "clumps", "dimension": 3, "seed": 3, "gravity": 9.81,
            "container": {"shape": "box", "width": 0.025, "depth": 0.025, "height": 0.2},
            "material": {"density": DENSITY, "young": 6.5e7, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
            "contact": {"damping": "tsuji", "tangential": "mindlin"},
            "grains": [{"shape": "clump", "count": 60, "file": str(clump)}],
            "protocol": {"kind": "pour"}, "measure": {"every": 0.005}, "timestep": {"adapt": True}}
    run = _finished(_quiet(tree, 0.1), tmp_path / "run")
    mask = _check_same_as_analyze(run, tmp_path / "run")
    # the grains' energies (spinning clumps: the body-frame spin against the principal moments) sum to
    # the measurement's E_k, and exclude split it there: the rattlers' and the rest's
    energy = run.meter.grain_energies()
    row = run.s.rows[-1]
    assert row.kinetic_energy_rot > 1e-3 * row.kinetic_energy
    assert float(np.sum(energy)) == pytest.approx(row.kinetic_energy, rel=1e-9)
    last = run.settled.left_out
    assert last["rattlers"] == int(mask.sum())
    assert last["rattler_kinetic_energy"] == pytest.approx(float(np.sum(energy[mask])), rel=1e-12)
    assert run.settled.rule.startswith("workbench.measure3d.rattlers")


# ------------------------------------------------------------------ a sphere in flight beside a settling bed
# The bed: spheres stacked as the 2-D test's disks (rows of 6, 5, 6, 5 in the x-z plane, each row in the
# hollows of the one below, the box's x walls GAP beyond the rows of 6), their centres on the plane
# y = R + GAP: every force among them and the walls lies in that plane, so the stack stays in it. There
# are no inner walls in 3-D: a small sphere on the floor beside the stack (further along y), thrown
# straight up, touches nothing for the whole run. Resting, it is held by its one floor contact only: a
# rattler of the 3-D rule (no gravity cone), its kinetic energy nil; thrown, a rattler too, its energy
# all the flight's.
R = 2.5e-3
N_ROW = 6
GAP = 1e-6
R_FLY = 5e-4          # 1/125 of a bed sphere's mass: its weight barely moves the mean unbalanced force
V_FLY = 1.5           # up, m/s: in flight for 2 V_FLY / g = 0.306 s, up to V^2 / 2g = 0.115 m
MAX_TIME = 0.28
ENERGY_RATIO = 1e-5
MEASURE_EVERY = 0.005
ROWS = 4


def _flight_tree(speed: float, rattlers: str | None) -> dict:
    pitch = 2.0 * R + GAP
    width = N_ROW * pitch + GAP
    depth = 2.0 * R + 8.0 * R_FLY
    pos = []
    for j in range(ROWS):
        z = R + GAP + j * math.sqrt(3.0) * (R + GAP)
        k0 = j % 2
        pos += [[GAP + R + (k + 0.5 * k0) * pitch, R + GAP, z] for k in range(N_ROW - k0)]
    top = (ROWS - 1) * math.sqrt(3.0) * (R + GAP) + 2.0 * R + GAP
    tree = {"name": "flight", "dimension": 3, "seed": 1, "gravity": 9.81,
            "container": {"shape": "box", "width": width, "depth": depth, "height": 0.15},
            "material": {"density": DENSITY, "young": 6.5e6, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
            "contact": {"damping": "tsuji", "tangential": "mindlin"},
            "grains": [{"shape": "sphere", "radius": R, "count": len(pos), "placement": "explicit", "positions": pos},
                       {"shape": "sphere", "radius": R_FLY, "count": 1, "placement": "explicit",
                        "positions": [[0.5 * width, depth - 2.0 * R_FLY, R_FLY]], "velocities": [[0.0, 0.0, speed]]}],
            "protocol": {"kind": "pour"},
            "stop": {"max_time": MAX_TIME, "when_packed": False,
                     "packed": {"energy_ratio": ENERGY_RATIO, "drift": 1e-3, "window": 0.05}},
            "measure": {"every": MEASURE_EVERY, "window": [0.0, 0.0, 0.0, width, 2.0 * R + GAP, top]},
            "timestep": {"v_max": 2.0}}   # one time step for both throws
    if rattlers is not None:
        tree["stop"]["packed"]["rattlers"] = rattlers
    return tree


def _run(tree):
    run = Run(preset.from_tree(tree, "<test>"), None)
    return run, run.run()


@pytest.mark.slow
def test_a_sphere_in_flight_keeps_include_from_packing_and_exclude_packs_when_the_bed_does(ti_cpu):
    n = N_ROW * ROWS - ROWS // 2 + 1
    _, s_rest = _run(_flight_tree(0.0, None))
    assert s_rest["packed"], "the pyramid settles, the small sphere resting on the floor beside it"
    t_rest = s_rest["time_to_packed_s"]
    assert t_rest < MAX_TIME - 0.1

    _, s_inc = _run(_flight_tree(V_FLY, "include"))
    assert not s_inc["packed"], "the flying sphere's energy keeps E_k / E_ref above the threshold"

    _, s_exc = _run(_flight_tree(V_FLY, "exclude"))
    assert s_exc["packed"]
    # the flying sphere never touches the bed: the bed's spheres move as they do beside the resting one
    # (to the rounding of their force sums, which the neighbour lists' rebuilds may order otherwise); phi
    # is the bed's window's, and the mean unbalanced force differs by the flying sphere's (one of 23 grains,
    # 1/125 of a bed sphere's weight): the criterion holds at the same measurement, or within one where a
    # sample sits on a threshold
    assert abs(s_exc["time_to_packed_s"] - t_rest) <= MEASURE_EVERY * (1 + 1e-9)
    left = s_exc["packed_rattlers"]
    assert left["rattlers"] == "exclude" and left["rule"].startswith("workbench.measure3d.rattlers")
    at = left["at_packed"]
    assert at["t"] == s_exc["time_to_packed_s"] and at["rattlers"] == 1
    assert at["rattler_fraction"] == pytest.approx(1 / n)
    # what was left out: the flight's 1/2 m (v - g t)^2 (velocity Verlet keeps a free fall's speed exact)
    mass = DENSITY * 4.0 / 3.0 * math.pi * R_FLY ** 3
    assert at["rattler_kinetic_energy"] == pytest.approx(0.5 * mass * (V_FLY - 9.81 * at["t"]) ** 2, rel=1e-6)
    assert at["rattler_kinetic_energy"] > 10 * ENERGY_RATIO * s_exc["reference_energy"]
    assert at["kinetic_energy"] == pytest.approx(at["rattler_kinetic_energy"] + at["non_rattler_kinetic_energy"],
                                                 rel=1e-12)
    assert at["non_rattler_energy_ratio"] < ENERGY_RATIO
    # with the sphere at rest, exclude finds that one rattler (its single floor contact), the bed none
    _, s_rest_exc = _run(_flight_tree(0.0, "exclude"))
    assert abs(s_rest_exc["time_to_packed_s"] - t_rest) <= MEASURE_EVERY * (1 + 1e-9)
    assert s_rest_exc["time_to_packed_s"] == s_exc["time_to_packed_s"]
    assert s_rest_exc["packed_rattlers"]["at_packed"]["rattlers"] == 1


def test_spheres_in_free_fall_are_all_rattlers_and_never_packed(ti_cpu):
    """Eight spheres apart in mid-air: no contact, every grain a rattler, the non-rattlers' energy 0; the
    window holds them all throughout and the unbalanced force is not asked: only the guard stops it."""
    r = 2.5e-3
    pos = [[0.01 + 0.02 * (k % 4), 0.02 + 0.04 * (k // 4), 0.9] for k in range(8)]
    tree = {"name": "fall", "dimension": 3, "seed": 1, "gravity": 9.81,
            "container": {"shape": "box", "width": 0.08, "depth": 0.08, "height": 1.0},
            "material": {"density": DENSITY, "young": 6.5e6, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
            "grains": [{"shape": "sphere", "radius": r, "count": 8, "placement": "explicit", "positions": pos}],
            "protocol": {"kind": "pour"},
            "stop": {"max_time": 0.1, "when_packed": False,
                     "packed": {"energy_ratio": 1e-5, "drift": 1e-3, "window": 0.02, "unbalanced": None,
                                "rattlers": "exclude"}},
            "measure": {"every": 0.005, "window": [0.0, 0.0, 0.0, 0.08, 0.08, 1.0]}}
    run, s = _run(tree)
    assert not s["packed"]
    last = s["packed_rattlers"]["last"]
    assert last["rattlers"] == 8 and last["rattler_fraction"] == 1.0
    assert last["non_rattler_kinetic_energy"] == 0.0 and last["non_rattler_energy_ratio"] == math.inf
    mass = DENSITY * 4.0 / 3.0 * math.pi * r ** 3
    t = run.s.rows[-1].t
    assert last["rattler_kinetic_energy"] == pytest.approx(8 * 0.5 * mass * (9.81 * t) ** 2, rel=1e-6)
    assert last["kinetic_energy"] == run.s.rows[-1].kinetic_energy


def test_exclude_validates_in_three_dimensions(capsys):
    assert cli.main(["validate", "presets/spheres_pour3d.yaml", "--set", "stop.packed.rattlers=exclude",
                     "--set", "stop.packed.rattler_fraction=0.1"]) == 0
    assert "Traceback" not in capsys.readouterr().err
