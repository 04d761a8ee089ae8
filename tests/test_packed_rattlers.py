"""stop.packed.rattlers: the packed criterion's energy ratio with or without the rattlers' kinetic energy.

- `include` (the default) is the criterion as it was: two short runs' rows and packed times, digested;
- `exclude`: a grain in flight beside a settling bed keeps `include` from ever calling the bed packed;
  with `exclude` it packs when the same bed with that grain at rest packs, and the energy it left
  out is the flight's 1/2 m v^2;
- the fraction guard: grains in free fall are all rattlers (non-rattler energy 0), never packed;
- the measurement's rattlers are the ones `workbench analyze` finds (workbench.analysis.rattlers with
  gravity's cone) on the same bed;
- what exclude left out (summary.json's packed_rattlers) survives a checkpoint and resume;
- bad values of both keys: one line naming the key.
"""
import hashlib
import math

import numpy as np
import pytest

from helpers import explicit_tree, make_run, run_to_files
from workbench import analysis, cli, preset
from workbench.measure import packed_energy_ratio

# sha256 of the rows (the columns the criterion had: all but wall_s and the later window_source)
# and (time_to_packed_s, steps) of the two runs below, computed with the criterion before
# stop.packed.rattlers existed (_digest)
TINY_DISKS_DIGEST = "48bf7b48b9ce0045ac38bcac05425b6672ed557df3118481da6b07a90e7b70b8"
TINY_ICA_DIGEST = "3f08fe05d2eff5491a1dca20817bd48bccce7d6a4b48bc994d8c09934491ec2f"


def _digest(run) -> str:
    h = hashlib.sha256()
    for row in run.rows:
        h.update(repr([(k, v) for k, v in row.items() if k not in ("wall_s", "window_source")]).encode())
    h.update(repr((run.summary["time_to_packed_s"], run.summary["steps"])).encode())
    return h.hexdigest()


@pytest.mark.slow
def test_include_is_the_criterion_as_it_was_bit_for_bit(tmp_path):
    pour = run_to_files(tmp_path / "pour", "presets/tiny_disks.yaml")      # the default
    assert pour.summary["packed"] and _digest(pour) == TINY_DISKS_DIGEST
    assert "packed_rattlers" not in pour.summary
    ica = run_to_files(tmp_path / "ica", "presets/tiny_ica.yaml", ["stop.packed.rattlers=include"])
    assert ica.summary["packed"] and _digest(ica) == TINY_ICA_DIGEST
    assert "packed_rattlers" not in ica.summary


# ------------------------------------------------------------------ a grain in flight beside a settling bed
# Under gravity the rule holds a grain that rests anywhere (on one contact straight beneath it, or in a
# pocket): a rattler is a grain no load-bearing contact holds, one in flight. A grain bouncing in a cage
# is held at the samples that catch it touching its cage's floor (the glass beds' rattlers are, now and
# then); this test's grain flies without touching anything for the whole run: in a compartment of its own
# beside a bed of disks stacked on the floor (a wall segment between them), thrown straight up.
R = 2.5e-3            # the bed's disks, m
N_ROW = 6             # 6, 5, 6, 5 disks in four hexagonal rows, resting on the floor
GAP = 1e-6            # between neighbours as placed, m
R_FLY = 5e-4          # the grain in flight: 1/125 of a disk's mass, so its weight barely adds to the
V_FLY = 1.5           # unbalanced force (its net force m g is in the mean over the grains); up, m/s:
MAX_TIME = 0.28       # in flight for 2 V_FLY / g = 0.306 s, up to V^2 / 2g = 0.115 m
DENSITY = 2600.0
ENERGY_RATIO = 1e-5
MEASURE_EVERY = 0.005


def _flight_tree(speed: float, rattlers: str | None) -> dict:
    pitch = 2.0 * R + GAP
    bed_width = N_ROW * pitch + GAP
    rows = []
    for j in range(4):
        y = R + GAP + j * math.sqrt(3.0) * (R + GAP)
        k0 = j % 2
        rows += [(GAP + R + (k + 0.5 * k0) * pitch, y) for k in range(N_ROW - k0)]
    width = bed_width + 8.0 * R_FLY
    tree = explicit_tree(rows, radius=R, width=width, height=0.15, walls=("left", "right", "floor"),
                         gravity=(0.0, -9.81), young=6.5e6, density=DENSITY, friction=0.5, restitution=0.2,
                         max_time=MAX_TIME)
    tree["container"]["segments"] = [[bed_width, 0.0, bed_width, 0.15]]
    tree["grains"].append({"shape": "disk", "count": 1, "placement": "explicit", "radius": R_FLY,
                           "positions": [[bed_width + 4.0 * R_FLY, R_FLY]], "velocities": [[0.0, speed]]})
    tree["stop"] = {"max_time": MAX_TIME, "when_packed": False,
                    "packed": {"energy_ratio": ENERGY_RATIO, "drift": 1e-3, "window": 0.05}}
    if rattlers is not None:
        tree["stop"]["packed"]["rattlers"] = rattlers
    top = 4 * math.sqrt(3.0) * (R + GAP) + R
    tree["measure"] = {"every": MEASURE_EVERY, "window": [0.0, 0.0, bed_width, top]}   # the bed's compartment
    tree["timestep"] = {"v_max": 2.0}   # one time step for both throws
    return tree


def _run(tree):
    run = make_run(tree)
    summary = run.run()
    return run, summary


@pytest.mark.slow
def test_a_grain_in_flight_keeps_include_from_packing_and_exclude_packs_when_the_bed_does(ti_cpu):
    at_rest, s_rest = _run(_flight_tree(0.0, None))
    assert s_rest["packed"], "the bed settles, the other grain resting on its compartment's floor"
    t_rest = s_rest["time_to_packed_s"]
    assert t_rest < MAX_TIME - 0.1

    thrown, s_inc = _run(_flight_tree(V_FLY, "include"))
    assert not s_inc["packed"], "the flying grain's energy keeps E_k / E_ref above the threshold"

    _, s_exc = _run(_flight_tree(V_FLY, "exclude"))
    assert s_exc["packed"]
    # the flying grain never touches the bed: the bed's grains move as they do beside the resting grain
    # (to the rounding of their force sums, which the neighbour lists' rebuilds may order otherwise),
    # phi is the bed's compartment's, and the unbalanced force differs by the flying grain's weight,
    # 3e-4 of it: the criterion holds at the same measurement, or within one where a sample sits on
    # the threshold
    assert abs(s_exc["time_to_packed_s"] - t_rest) <= MEASURE_EVERY * (1 + 1e-9)
    left = s_exc["packed_rattlers"]
    assert left["rattlers"] == "exclude" and left["rattler_fraction_limit"] == 0.2
    at = left["at_packed"]
    assert at["t"] == s_exc["time_to_packed_s"] and at["rattlers"] == 1
    assert at["rattler_fraction"] == pytest.approx(1 / 23)
    # what was left out: the flight's 1/2 m (v - g t)^2 (Verlet keeps a free fall's speed exact)
    mass = DENSITY * 4.0 / 3.0 * math.pi * R_FLY ** 3     # mass_model spheres
    assert at["rattler_kinetic_energy"] == pytest.approx(0.5 * mass * (V_FLY - 9.81 * at["t"]) ** 2, rel=1e-6)
    assert at["rattler_kinetic_energy"] > 10 * ENERGY_RATIO * s_exc["reference_energy"]
    assert at["kinetic_energy"] == pytest.approx(at["rattler_kinetic_energy"] + at["non_rattler_kinetic_energy"],
                                                 rel=1e-12)
    assert at["non_rattler_energy_ratio"] < ENERGY_RATIO
    # with the grain at rest, exclude finds no rattler (the resting grain sits on its floor)
    _, s_rest_exc = _run(_flight_tree(0.0, "exclude"))
    assert s_rest_exc["time_to_packed_s"] == t_rest
    assert s_rest_exc["packed_rattlers"]["at_packed"]["rattlers"] == 0


def test_grains_in_free_fall_are_all_rattlers_and_never_packed(ti_cpu):
    # ten disks apart in mid-air: no contact, every grain a rattler, the non-rattlers' energy 0; the window
    # holds them all throughout (phi constant) and the unbalanced force is not asked: only the guard stops it
    positions = [(0.01 + 0.02 * k, 0.9) for k in range(10)]
    tree = explicit_tree(positions, radius=R, width=0.21, height=1.0, walls=("left", "right", "floor"),
                         gravity=(0.0, -9.81), max_time=0.1)
    tree["stop"] = {"max_time": 0.1, "when_packed": False,
                    "packed": {"energy_ratio": 1e-5, "drift": 1e-3, "window": 0.02, "unbalanced": None,
                               "rattlers": "exclude"}}
    tree["measure"] = {"every": 0.005, "window": [0.0, 0.0, 0.21, 1.0]}
    run, s = _run(tree)
    assert not s["packed"]
    last = s["packed_rattlers"]["last"]
    assert last["rattlers"] == 10 and last["rattler_fraction"] == 1.0
    assert last["non_rattler_kinetic_energy"] == 0.0
    # all the energy is left out: the fall's, sum 1/2 m (g t)^2
    mass = DENSITY * 4.0 / 3.0 * math.pi * R ** 3
    t = run.s.rows[-1].t
    assert last["rattler_kinetic_energy"] == pytest.approx(10 * 0.5 * mass * (9.81 * t) ** 2, rel=1e-6)
    assert last["kinetic_energy"] == run.s.rows[-1].kinetic_energy


def test_the_guard_and_the_non_rattler_ratio():
    """packed_energy_ratio: the non-rattlers' E_k over E_ref, or inf where the rattlers are more than the limit."""
    energy = np.array([1.0, 2.0, 4.0, 8.0, 16.0])
    rattler = np.array([False, True, False, False, False])
    assert packed_energy_ratio(energy, rattler, 10.0, 0.2) == pytest.approx((1 + 4 + 8 + 16) / 10.0, rel=1e-15)
    assert packed_energy_ratio(energy, rattler, 10.0, 0.19) == math.inf      # 1 of 5 is more than 0.19
    two = np.array([False, True, True, False, False])
    assert packed_energy_ratio(energy, two, 10.0, 0.4) == pytest.approx(25 / 10.0, rel=1e-15)   # 0.4: not more
    assert packed_energy_ratio(energy, np.ones(5, bool), 10.0, 0.99) == math.inf
    assert packed_energy_ratio(np.zeros(0), np.zeros(0, bool), 10.0, 0.2) == math.inf   # no grain: not packed


def test_the_measurement_finds_the_rattlers_analyze_finds(ti_cpu):
    """The live rule (workbench.computes.Meter.rattlers), mid-pour (some grains landed, some in flight), is
    workbench.analysis's on the same bed's final.npz arrays, gravity's cone included."""
    from workbench.run import Run
    p = preset.load("presets/tiny_disks.yaml", ["stop.packed.rattlers=exclude", "checkpoint.enabled=false",
                                                "stop.max_time=0.1"])
    run = Run(p, None)
    s = run.run()
    mask = run.meter.rattlers()
    packing = analysis.packing_from_arrays(run.final_arrays())
    contacts = analysis.find_contacts(packing)
    net = analysis.contact_network(packing, contacts, [0, 0, 1, 1], p.material.friction,
                                   gravity=run.ctl.gravity_factor * run.ctl.g0)
    assert net["gravity_loaded"] and np.array_equal(mask, net["rattler_mask"])
    weightless = analysis.contact_network(packing, contacts, [0, 0, 1, 1], p.material.friction)["rattler_mask"]
    assert int(weightless.sum()) > int(mask.sum()) > 0, "gravity's cone holds grains the bare count would not"
    last = s["packed_rattlers"]["last"]
    assert last["rattlers"] == int(mask.sum()) and last["rattler_fraction"] > 0.2
    assert last["non_rattler_energy_ratio"] == math.inf        # more rattlers than the guard allows
    assert last["kinetic_energy"] == run.s.rows[-1].kinetic_energy
    assert last["rattler_kinetic_energy"] + last["non_rattler_kinetic_energy"] == \
        pytest.approx(last["kinetic_energy"], rel=1e-12)


@pytest.mark.slow
def test_what_exclude_left_out_survives_a_resume(ti_cpu, tmp_path):
    """A checkpoint taken after the packed row, resumed: the same packed time and packed_rattlers."""
    from workbench.run import Run
    sets = ["stop.packed.rattlers=exclude", "stop.when_packed=false", "stop.max_time=0.45"]
    whole = Run(preset.load("presets/tiny_disks.yaml", sets), tmp_path / "whole").run()
    assert whole["packed"] and whole["time_to_packed_s"] < 0.4
    cut = Run(preset.load("presets/tiny_disks.yaml", sets), tmp_path / "cut")
    cut.start()
    cut.begin()
    while cut.engine.t < 0.4:
        cut.advance()
    cut.write_checkpoint()
    resumed = Run(preset.load("presets/tiny_disks.yaml", sets), tmp_path / "cut").run(resume=True)
    assert resumed["time_to_packed_s"] == whole["time_to_packed_s"]
    assert resumed["packed_rattlers"]["at_packed"] == whole["packed_rattlers"]["at_packed"]
    assert resumed["packed_rattlers"]["last"]["t"] == pytest.approx(whole["packed_rattlers"]["last"]["t"])


BAD = [
    (["stop.packed.rattlers=sometimes"], "stop.packed.rattlers", "include, exclude"),
    (["stop.packed.rattlers=exclude", "stop.packed.rattler_fraction=0"], "stop.packed.rattler_fraction", "(0"),
    (["stop.packed.rattlers=exclude", "stop.packed.rattler_fraction=1"], "stop.packed.rattler_fraction", "(0"),
    (["stop.packed.rattlers=exclude", "stop.packed.rattler_fraction=-0.5"], "stop.packed.rattler_fraction", "(0"),
    (["stop.packed.rattlers=exclude", "stop.packed.rattler_fraction=many"], "stop.packed.rattler_fraction", "(0"),
    (["stop.packed.rattler_fraction=0.3"], "stop.packed.rattler_fraction", "exclude"),
]


@pytest.mark.parametrize("sets,key,allowed", BAD, ids=[" ".join(b[0]) for b in BAD])
def test_bad_values_get_one_line(capsys, sets, key, allowed):
    argv = ["validate", "presets/tiny_disks.yaml"]
    for s in sets:
        argv += ["--set", s]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert key in err and allowed in err, err


def test_the_keys_are_listed(capsys):
    assert cli.main(["validate", "--keys"]) == 0
    out = capsys.readouterr().out
    assert "stop.packed.rattlers = 'include'" in out
    assert "stop.packed.rattler_fraction = 0.2" in out
    assert cli.main(["validate", "presets/tiny_disks.yaml", "--set", "stop.packed.rattlers=exclude",
                     "--set", "stop.packed.rattler_fraction=0.1"]) == 0
