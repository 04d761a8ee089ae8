"""The live session (workbench.live): every action changes the world as it says, read back from the
engine's own fields, and a saved session replays headless to the same state bit for bit."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from workbench import physics, preset
from workbench.laws import rule_time_step
from workbench.live import LiveSession
from workbench.run import Run

ICA = "presets/tiny_ica.yaml"


@pytest.fixture
def live(tmp_path, ti_cpu):
    s = LiveSession(ICA, ["checkpoint.enabled=false"], out_dir=tmp_path / "live")
    for _ in range(3):
        s.advance()
    return s


def test_material_actions_reach_the_engine(live):
    m = live.preset.material
    live.act("restitution", 0.5)
    live.act("friction", 0.1)
    w = live.settings()
    assert w.world.pair_beta == pytest.approx(physics.beta_of_restitution(0.5), rel=1e-12)
    assert w.world.pair_mu == 0.1 and all(mu == 0.1 for mu in w.world.wall_mu), "walls follow the grains' friction"
    assert all(b == pytest.approx(physics.beta_of_restitution(0.5)) for b in w.world.wall_beta)
    live.act("young", 6.5e5)                                   # softening: dt re-derived for the soft grains
    w = live.settings()
    assert w.world.pair_y == pytest.approx(physics.effective_young(6.5e5, m.poisson, 6.5e5, m.poisson), rel=1e-12)
    ctl = live.run.ctl
    rule = rule_time_step(live.preset.timestep, m, live.run.bed.topology, 6.5e5, ctl.timestep.v_max, ctl.coat)
    assert ctl.timestep.dt_rule == pytest.approx(rule["dt"], rel=1e-12)
    assert w.world.dt == pytest.approx(min(rule["dt"], ctl.dt_stable), rel=1e-12)
    assert w.world.dt > 2.0 * live.run.s.rows[0].dt, "a tenth of Y: a time step about three times longer"


def test_gravity_coat_release_and_ramp_actions(live):
    g = np.hypot(*live.preset.gravity)
    live.act("gravity_factor", 2.0)
    assert np.hypot(*live.settings().world.gravity) == pytest.approx(2.0 * g, rel=1e-12)
    full = live.run.protocol.full_coat
    assert live.settings().world.coat_max == pytest.approx(float(full.max()), rel=1e-12)
    live.act("coat_factor", 1.5)                               # the preset's is 3: half the coat
    assert live.run.world.live(live.run.world.coat) == pytest.approx(0.5 * full, rel=1e-12)
    live.act("coats", False)
    assert live.settings().world.coat_max == 0.0
    live.act("coats", True)
    live.act("saa_ramp", 0.1)                                  # from 2 g to 1 g over 0.1 s
    t0 = live.run.s.t
    while live.run.s.t < t0 + 0.05 - 1e-9:
        live.advance()
    k = np.hypot(*live.settings().world.gravity) / g
    expected = 2.0 - (live.run.s.t - t0) / 0.1
    assert k == pytest.approx(expected, abs=0.02), "the ramp at its midpoint (applied per chunk)"
    assert live.run.protocol.stage == "coated"
    live.act("release")
    w = live.settings()
    assert w.stage == "released" and w.world.coat_max == 0.0
    assert w.world.restitution == live.preset.material.restitution, "the plan's real values, overrides gone"
    assert np.hypot(*w.world.gravity) == pytest.approx(g, rel=1e-12)
    with pytest.raises(ValueError, match="last stage"):
        live.act("release")
    with pytest.raises(ValueError, match=r"restitution must be in \(0.0, 1.0\]"):
        live.act("restitution", 1.5)


def test_a_saved_session_replays_to_the_same_state(live, tmp_path):
    live.act("restitution", 0.4)
    live.act("gravity_factor", 1.5)
    for _ in range(4):
        live.advance()
    live.act("coats", False)
    live.advance()
    live.act("release")
    for _ in range(3):
        live.advance()
    folder = live.save()
    mine = live.run.world.state()
    saved = preset.load(folder / "session.yaml")
    assert [a.action for a in saved.schedule] == ["restitution", "gravity_factor", "coats", "release"]
    replay = Run(saved, tmp_path / "replay")
    summary = replay.run()
    theirs = replay.world.state()
    assert summary["steps"] == live.run.s.steps and summary["sim_time_s"] == live.run.s.t
    for key in ("cluster_position", "cluster_velocity", "cluster_angle", "cluster_omega", "element_coat"):
        assert np.array_equal(mine[key], theirs[key]), f"{key} differs after the replay"
    assert (folder / "state" / "final.npz").is_file() and (folder / "continue.yaml").is_file()
    cont = preset.load(folder / "continue.yaml")
    assert cont.grains[0].placement == "file"


def test_picking_a_grain_reports_its_contacts(live):
    st = live.run.world.state()
    c = 7
    x, y = st["cluster_position"][c]
    info = live.pick(float(x), float(y))
    assert info.grain == c
    assert info.speed == pytest.approx(math.hypot(*st["cluster_velocity"][c]))
    assert live.pick(-1.0, -1.0) is None


def test_status_names_the_stage_and_its_criterion(live):
    lines = live.status()
    assert lines[0].startswith("stage coated") and any("settled: E_k/E_ref" in line for line in lines)


@pytest.mark.parametrize("entry, key, message", [
    ({"t": 0.1, "action": "shake"}, "schedule.0..action", "must be one of gravity_factor"),
    ({"t": 0.1, "action": "restitution", "value": 2.0}, "schedule.0..value", r"restitution must be in \(0.0, 1.0\]"),
    ({"t": 0.1, "action": "coats", "value": 1.0}, "schedule.0..value", "coats takes true or false"),
])
def test_bad_schedule_entries_are_named(entry, key, message):
    tree = preset.read_tree(ICA)
    tree["schedule"] = [entry]
    with pytest.raises(preset.PresetError, match=rf"{key}.*{message}"):
        preset.from_tree(tree, "<test>")


def test_a_hand_written_schedule_acts_at_its_times(tmp_path, ti_cpu):
    """Without step counts, each action comes at the first chunk end at or after its time."""
    tree = preset.read_tree(ICA)
    tree["schedule"] = [{"t": 0.05, "action": "gravity_factor", "value": 2.0},
                        {"t": 0.1, "action": "release"}]
    tree["stop"] = {"max_time": 0.15, "when_packed": False}
    run = Run(preset.from_tree(tree, "<test>"), None)
    summary = run.run()
    rows = run.s.rows
    g = [r.gravity_factor for r in rows]
    t = np.array([r.t for r in rows])
    first = int(np.argmax(t >= 0.05 - 1e-9))      # the chunk ending there: measured, then the action
    assert all(k == 1.0 for k in g[:first + 1])
    assert all(k == 2.0 for k, tt in zip(g[first + 1:], t[first + 1:]) if tt < 0.1 - 1e-9), "gravity x 2 from 0.05 s"
    assert g[first + 1] == 2.0
    assert summary["release_time_s"] == pytest.approx(0.1, abs=float(max(r.dt for r in rows)))
    assert run.protocol.stage == "released" and g[-1] == 1.0, "the release hands gravity back to the plan"


def test_pouring_a_layer_keeps_the_bed_and_replays(live, tmp_path):
    """pour: the bed so far keeps its state exactly, the group's grains are added above it and
    fall; the saved session replays the pour to the same state."""
    before = live.run.world.state()
    n0, top0 = live.run.bed.n_clusters, float(np.max(before["cluster_position"][:, 1]))
    live.act("pour", 0)
    after = live.run.world.state()
    n_group = live.preset.grains[0].count
    assert live.run.bed.n_clusters == n0 + n_group
    for key in ("cluster_position", "cluster_velocity", "cluster_angle", "cluster_omega"):
        assert np.array_equal(after[key][:n0], before[key]), f"{key}: the bed so far is kept exactly"
    assert np.min(after["cluster_position"][n0:, 1]) > top0, "the new layer starts above the bed"
    coat = live.run.world.live(live.run.world.coat)
    assert coat[-1] > 0.0, "new grains get the coated stage's coats"
    for _ in range(5):
        live.advance()
    folder = live.save()
    replay = Run(preset.load(folder / "session.yaml"), tmp_path / "replay")
    replay.run()
    mine, theirs = live.run.world.state(), replay.world.state()
    for key in ("cluster_position", "cluster_velocity"):
        assert np.array_equal(mine[key], theirs[key]), f"{key} differs after replaying the pour"
    with pytest.raises(ValueError, match="groups 0 to 0"):
        live.act("pour", 3)


def test_a_packed_session_reports_its_structure_and_profile(tmp_path, ti_cpu):
    """Once packed: the structure scalars of the engine's contacts, and phi against height whose
    height-weighted mean is the exact packing fraction of the rectangle the bins tile."""
    from workbench.measure import packing_fraction
    s = LiveSession(ICA, ["checkpoint.enabled=false"], out_dir=tmp_path / "live")
    assert s.structure is None, "nothing before the bed is packed"
    while not s.done:
        s.advance()
    st = s.structure
    assert st["contacts_source"] == "engine"
    lo, hi, phi = np.array(st["profile"]).T
    assert np.all(hi > lo) and np.allclose(lo[1:], hi[:-1]), "the bins tile the bed's height"
    from workbench import analysis
    x0, _, w, _ = analysis.default_window(s.run.packing(), s.preset.measure.margin)["window"]
    state = s.run.world.state()
    exact, _ = packing_fraction(s.run.bed, state["cluster_position"], state["cluster_angle"],
                                (x0, lo[0], w, hi[-1] - lo[0]))
    assert float(np.sum(phi * (hi - lo)) / (hi[-1] - lo[0])) == pytest.approx(exact, rel=1e-9)


def test_a_refused_action_changes_nothing_and_the_session_replays_bit_for_bit(live, tmp_path):
    """Raising the coat factor past what the contact grid holds is refused; the refusal leaves the
    protocol's overrides, the controls and the engine's fields exactly as they were, later actions
    apply and are logged, live.json reads the schedule's values and the replay is bit for bit."""
    import json

    def held():
        w = live.run.world
        return (live.run.protocol.held(), live.settings(), live.run.ctl.state(),
                live.run.ctl.coat.copy(), w.live(w.coat), float(w.dt[None]), w.live(w.wall_y))

    def same(a, b):
        for x, y in zip(a, b):
            if isinstance(x, np.ndarray):
                assert np.array_equal(x, y)
            else:
                assert x == y

    before = held()
    with pytest.raises(ValueError, match="coat_factor 4 refused, nothing changed: contact radius .* exceeds the grid"):
        live.act("coat_factor", 4.0)
    same(held(), before)
    assert live.log == []
    live.act("friction", 0.3)
    live.advance()
    live.act("young", 3.25e6)
    before = held()
    with pytest.raises(ValueError, match="exceeds the grid"):
        live.act("coat_factor", 5.0)
    same(held(), before)
    live.act("coat_factor", 2.0)
    for _ in range(2):
        live.advance()
    live.act("restitution", 0.1)
    live.advance()
    folder = live.save()
    doc = json.loads((folder / "live.json").read_text())
    assert [(a["action"], a["value"]) for a in doc["log"]] == [("friction", 0.3), ("young", 3.25e6),
                                                               ("coat_factor", 2.0), ("restitution", 0.1)]
    w, m = doc["settings"], live.preset.material
    assert (w["friction"], w["young"], w["restitution"]) == (0.3, 3.25e6, 0.1)
    assert w["pair_mu"] == 0.3 and w["pair_beta"] == physics.beta_of_restitution(0.1)
    assert w["pair_y"] == physics.effective_young(3.25e6, m.poisson, 3.25e6, m.poisson)
    assert w["coat_max"] == pytest.approx(2.0 / 3.0 * float(live.run.protocol.full_coat.max()), rel=1e-12)
    replay = Run(preset.load(folder / "session.yaml"), tmp_path / "replay")
    replay.run()
    mine, theirs = live.run.world.state(), replay.world.state()
    for key in ("cluster_position", "cluster_velocity", "cluster_angle", "cluster_omega", "element_coat"):
        assert np.array_equal(mine[key], theirs[key]), f"{key} differs after the replay"


def test_a_saved_session_and_its_continuation_load_from_any_working_directory(tmp_path, ti_cpu, monkeypatch):
    """A session started with a relative out folder: session.yaml and continue.yaml name their run
    folders by absolute paths, so both load from another working directory, and the continuation
    starts from the saved state exactly."""
    started, elsewhere = tmp_path / "started", tmp_path / "elsewhere"
    started.mkdir()
    elsewhere.mkdir()
    monkeypatch.chdir(started)
    s = LiveSession(str(Path(__file__).parents[1] / ICA), ["checkpoint.enabled=false"], out_dir=Path("mine"))
    s.advance()
    s.act("friction", 0.2)
    s.advance()
    folder = s.save().resolve()
    monkeypatch.chdir(elsewhere)
    cont = preset.load(folder / "continue.yaml")
    run = Run(cont, None)
    run.start()
    saved = np.load(folder / "state" / "final.npz")
    got = run.world.state()
    for key in ("cluster_position", "cluster_velocity", "cluster_angle", "cluster_omega"):
        assert np.array_equal(got[key], saved[key]), f"{key}: the continuation does not start from the saved state"
    replay = Run(preset.load(folder / "session.yaml"), None)
    replay.run()
    assert np.array_equal(replay.world.state()["cluster_position"], saved["cluster_position"])
