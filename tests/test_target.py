"""`workbench target`: the search for the parameter value that packs a bed to an asked phi,
and the coated-stage friction of ICA (protocol.ica.friction) it varies by default."""
import math
from pathlib import Path

import pytest

from workbench import preset
from workbench.errors import PresetError
from workbench.run import Run
from workbench.target import OutOfReach, search


# ------------------------------------------------------------------ ICA's coated-stage friction
def _ica(friction=None, material_friction=0.5):
    sets = [f"material.friction={material_friction}"]
    if friction is not None:
        sets.append(f"protocol.ica.friction={friction}")
    return preset.load("tiny_ica", sets)


def test_ica_friction_key_defaults_to_the_materials():
    assert _ica().protocol.ica.friction is None
    assert _ica(0.1).protocol.ica.friction == pytest.approx(0.1)


@pytest.mark.slow
def test_coated_stage_uses_its_friction_and_release_restores_the_materials(ti_cpu):
    """The engine's grain-grain and grain-wall mu read back in each stage: the coated
    stage's protocol.ica.friction, the material's from the release on."""
    run = Run(_ica(0.1, 0.5), None)
    run.start()
    run.begin()
    w = run.world
    seen = {}
    while not run.done and run.protocol.stage == "coated":
        seen["coated"] = (float(w.pair_mu[None]), float(w.wall_mu[0]), run.ctl.friction)
        run.advance()
    assert run.protocol.stage == "released"
    seen["released"] = (float(w.pair_mu[None]), float(w.wall_mu[0]), run.ctl.friction)
    assert seen["coated"] == pytest.approx((0.1, 0.1, 0.1))
    assert seen["released"] == pytest.approx((0.5, 0.5, 0.5))


@pytest.mark.slow
def test_unset_coated_friction_is_the_materials_in_every_stage(ti_cpu):
    run = Run(_ica(None, 0.3), None)
    run.start()
    assert float(run.world.pair_mu[None]) == pytest.approx(0.3)


def test_ica_friction_must_be_non_negative():
    with pytest.raises(PresetError, match=r"protocol\.ica\.friction = -0\.2: must be a number >= 0"):
        _ica(-0.2)


# ------------------------------------------------------------------ the search, on synthetic phi(value)
class Counted:
    """phi(value) with every call counted (a whole run each, in the real search)."""

    def __init__(self, fn):
        self.fn, self.calls = fn, []

    def __call__(self, x):
        self.calls.append(x)
        return self.fn(x)


def _once_each(s, f):
    """Each value evaluated once, and the search's steps are exactly the calls made."""
    assert [st["value"] for st in s.steps] == f.calls
    assert len(set(f.calls)) == len(f.calls)


def test_linear_phi_is_hit_by_the_first_secant():
    """phi = 0.85 - 0.08 mu: the secant through the ends is the exact root, mu = 0.625."""
    f = Counted(lambda mu: 0.85 - 0.08 * mu)
    s = search(f, 0.0, 1.0, 0.80, 0.005)
    assert s.hit and f.calls == [0.0, 1.0, 0.625] and s.steps[2]["how"] == "secant"
    assert s.value == 0.625 and s.phi == pytest.approx(0.80, abs=1e-12)
    assert s.reach == pytest.approx((0.85, 0.77))
    _once_each(s, f)


def test_saturating_phi_needs_few_runs_with_illinois():
    """phi = 0.77 + 0.08 exp(-5 mu) (steep at low friction, flat above): the plain regula falsi
    keeps the flat end and crawls (counted below); the Illinois step halves the kept end's
    residual and hits within tol in a handful of values, at the analytic root's neighbourhood."""
    phi = lambda mu: 0.77 + 0.08 * math.exp(-5.0 * mu)
    target, tol = 0.80, 0.001
    root = -math.log((target - 0.77) / 0.08) / 5.0           # 0.19617
    f = Counted(phi)
    s = search(f, 0.0, 1.0, target, tol)
    assert s.hit and abs(s.phi - target) <= tol
    assert abs(s.value - root) <= tol / (0.4 * math.exp(-5.0 * root)) + 1e-4   # |dphi/dmu| at the root
    assert len(f.calls) <= 7
    _once_each(s, f)
    # the unmodified regula falsi on the same function, for the count it saves
    a, fa, b, fb, n = 0.0, phi(0.0) - target, 1.0, phi(1.0) - target, 2
    while True:
        x = b - fb * (b - a) / (fb - fa)
        fx, n = phi(x) - target, n + 1
        if abs(fx) <= tol:
            break
        a, fa, b, fb = (a, fa, x, fx) if (fx > 0) == (fb > 0) else (x, fx, b, fb)
    assert n > len(f.calls)


def test_rising_phi_is_searched_as_well():
    """phi may rise with the key (a thicker coat): phi = 0.70 + 0.03 c^0.5 on [0.3, 6]."""
    f = Counted(lambda c: 0.70 + 0.03 * c ** 0.5)
    s = search(f, 0.3, 6.0, 0.75, 0.002)
    assert s.hit and abs(s.phi - 0.75) <= 0.002 and len(f.calls) <= 6
    assert s.reach[0] < 0.75 < s.reach[1]
    _once_each(s, f)


def test_target_outside_the_ends_is_refused_after_the_two_ends():
    f = Counted(lambda mu: 0.85 - 0.08 * mu)
    for target in (0.90, 0.70):
        f.calls.clear()
        with pytest.raises(OutOfReach, match=r"outside the reachable 0\.7700 to 0\.8500") as exc:
            search(f, 0.0, 1.0, target, 0.005)
        assert f.calls == [0.0, 1.0] and exc.value.reach == pytest.approx((0.85, 0.77))


def test_target_within_tol_of_an_end_is_that_end():
    f = Counted(lambda mu: 0.85 - 0.08 * mu)
    s = search(f, 0.0, 1.0, 0.853, 0.005)
    assert s.hit and s.value == 0.0 and f.calls == [0.0, 1.0]


def test_a_jump_across_the_target_ends_with_a_narrow_bracket_not_a_hit():
    """phi jumping from 0.82 to 0.78 at mu = 0.3137 (a bed's rearrangement): no value is within
    tol; the search narrows the bracket onto the jump, then stops, saying so."""
    jump = 0.3137
    f = Counted(lambda mu: 0.82 if mu < jump else 0.78)
    s = search(f, 0.0, 1.0, 0.80, 0.005, max_runs=60)
    assert not s.hit and "as narrow as the values are written" in s.stopped and "--seeds" in s.stopped
    below = max(x for x in f.calls if x < jump)
    above = min(x for x in f.calls if x >= jump)
    assert above - below <= 2e-4 and len(f.calls) <= 20
    _once_each(s, f)
    f.calls.clear()
    s = search(f, 0.0, 1.0, 0.80, 0.005, max_runs=5)
    assert not s.hit and len(f.calls) == 5 and "--max-runs" in s.stopped


# ------------------------------------------------------------------ whole runs: workbench target
@pytest.fixture(scope="module")
def disks_target(tmp_path_factory):
    """`workbench target tiny_disks --phi 0.80` (material.friction in [0, 1]): its exit code, folder,
    target.json and runs.csv as it left them (later tests search again in the folder, reusing its runs)."""
    import json
    from workbench import cli
    out = tmp_path_factory.mktemp("target") / "disks"
    code = cli.main(["target", "presets/tiny_disks.yaml", "--phi", "0.80", "--out", str(out)])
    return code, out, json.loads((out / "target.json").read_text()), _runs(out)


def _runs(out):
    import csv
    with open(out / "runs.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_target_inside_the_range_is_hit_within_tol_in_few_runs(disks_target):
    import json
    code, out, res, rows = disks_target
    assert code == 0
    assert res["hit"] and abs(res["phi"] - 0.80) <= 0.005
    assert len(rows) == res["runs"] <= 6                  # two ends and at most four steps
    lo, hi = res["reach"]["lo"], res["reach"]["hi"]
    assert min(lo, hi) <= 0.80 <= max(lo, hi)             # the reported range brackets the target
    # the table is the runs: the range's ends are the runs at friction 0 and 1, each row its summary.json
    by_value = {float(r["value"]): float(r["phi"]) for r in rows}
    assert by_value[0.0] == lo and by_value[1.0] == hi and by_value[res["value"]] == res["phi"]
    for r in rows:
        summ = json.loads((Path(r["run_dir"]) / "summary.json").read_text())
        assert float(r["phi"]) == summ["packing_fraction"] and (r["packed"] == "True") == summ["packed"]
        assert preset.load(Path(r["run_dir"]) / "config.resolved.yaml").material.friction == float(r["value"])
    # the search only ever stepped inside the bracket it held
    assert all(0.0 < float(r["value"]) < 1.0 for r in rows[2:])


@pytest.mark.slow
def test_found_preset_reproduces_its_phi_exactly(disks_target, tmp_path):
    import json
    from workbench import cli
    code, out, res, _ = disks_target
    found = preset.load(out / "target.yaml")
    assert found.material.friction == res["value"] and found.seed == 1
    assert cli.main(["run", str(out / "target.yaml"), "--no-render", "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert again["packing_fraction"] == res["phi"]        # the same seed: the same bed, bit for bit


@pytest.mark.slow
def test_target_outside_the_range_is_refused_with_the_range(disks_target, capsys):
    """A phi above the frictionless bed's is refused (exit 2) in one line naming the phi at both
    ends of the range (the finished ends are reused: no new runs)."""
    from workbench import cli
    _, out, _, rows = disks_target
    before = len(rows)
    capsys.readouterr()
    assert cli.main(["target", "presets/tiny_disks.yaml", "--phi", "0.95", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    ends = {float(r["value"]): float(r["phi"]) for r in _runs(out)}
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "target phi 0.95 is outside" in err and "material.friction in [0, 1]" in err and "--range" in err
    assert f"{ends[0.0]:.4f} at 0" in err and f"{ends[1.0]:.4f} at 1" in err
    assert len(_runs(out)) == 2 and before >= 2           # only the two ends, reused


@pytest.mark.parametrize("args, needle", [
    (["--phi", "1.5"], "--phi 1.5: a solid fraction, in (0, 1)"),
    (["--phi", "0.8", "--key", "protocol.ica.friction"],
     "protocol.kind 'pour' does not read protocol.ica"),
    (["--phi", "0.8", "--key", "material.frction"],
     "material.frction = 'material.frction': --key: no such preset key; under material: density, young"),
    (["--phi", "0.8", "--key", "material.density"], "--key material.density: give its range, --range LO,HI"),
    (["--phi", "0.8", "--key", "material.friction", "--range=-1,1"], "material.friction = -1.0: must be a number >= 0"),
    (["--phi", "0.8", "--key", "seed", "--range", "1,3"], "--key must be a physical parameter"),
    (["--phi", "0.8", "--seeds", "0"], "--seeds 0: must be an integer >= 1"),
])
def test_bad_target_input_is_one_line_before_any_run(tmp_path, capsys, args, needle):
    from workbench import cli
    assert cli.main(["target", "presets/tiny_disks.yaml", *args, "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "t" / "runs").exists()


def test_default_key_is_the_coated_friction_where_the_protocol_coats():
    from workbench.target import default_key
    assert default_key("ica") == default_key("ica+saa") == "protocol.ica.friction"
    assert default_key("pour") == default_key("saa") == "material.friction"


def test_lammps_deck_gives_the_coated_stage_its_friction(tmp_path):
    """The LAMMPS deck translates the same stage plan: pair and wall mu 0.1 while coated, the
    material's 0.3 from the release on."""
    import re
    from workbench import rundir
    from workbench.exports import export_run
    tree = {"name": "deck_mu", "seed": 1, "gravity": 9.81, "container": {"width": 0.06, "height": 0.1},
            "material": {"density": 2600.0, "young": 6.5e6, "poisson": 0.25, "restitution": 0.2, "friction": 0.3},
            "contact": {"tangential": "mindlin"},
            "grains": [{"shape": "disk", "count": 40, "radius": [0.0015, 0.0025], "placement": "lattice"}],
            "protocol": {"kind": "ica", "ica": {"friction": 0.1, "release": {"time": 0.2}}},
            "stop": {"max_time": 0.4, "when_packed": False}, "checkpoint": {"enabled": False}}
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    rundir.write_config(run_dir / "config.resolved.yaml", preset.from_tree(tree, "<test>"))
    export_run(run_dir, "lammps-deck")
    deck = next(run_dir.rglob("in.deck.lammps")).read_text()
    stages = re.split(r"^# ---- stage \d+: ", deck, flags=re.M)[1:]
    assert [s.split(":", 1)[0] for s in stages] == ["coated", "released"]
    for text, mu in zip(stages, (0.1, 0.3)):
        pair = re.search(r"^pair_coeff\s+\* \* .* tangential mindlin \S+ \S+ (\S+)", text, re.M)
        assert pair and float(pair.group(1)) == mu, text[:600]
        walls = re.findall(r"^fix\s+\S+ all wall/gran .* tangential mindlin \S+ \S+ (\S+)", text, re.M)
        assert walls and all(float(w) == mu for w in walls), text[:900]


@pytest.mark.slow
def test_a_search_that_misses_exits_1_with_the_closest_value_and_its_outputs(disks_target, capsys):
    """--max-runs 3 and a band of 1e-5: the ends and the first secant step (all reused), no hit;
    exit 1, one line naming the closest value, runs.csv and target.json written, no target.yaml."""
    import json
    from workbench import cli
    import shutil
    _, done, _, _ = disks_target
    out = done.parent / "miss"
    shutil.copytree(done / "runs", out / "runs")          # finished runs are reused wherever they lie
    capsys.readouterr()
    code = cli.main(["target", "presets/tiny_disks.yaml", "--phi", "0.80", "--tol", "1e-5", "--max-runs", "3",
                     "--out", str(out)])
    captured = capsys.readouterr()
    err = captured.err.strip()
    res = json.loads((out / "target.json").read_text())
    assert code == 1 and len(err.splitlines()) == 1 and "--max-runs" in err, err
    assert captured.out.count("reusing the finished run") == 3
    assert not res["hit"] and res["runs"] == 3 and not (out / "target.yaml").exists()
    closest = min(res["steps"], key=lambda st: abs(st["phi"] - 0.80))
    assert res["value"] == closest["value"] and f"{res['value']:g} gives phi {closest['phi']:.4f}" in err
