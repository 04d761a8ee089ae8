"""The run layer's seams: one frozen record each for a measurement row and the live settings read
back from the engine, the run split into an engine handle, computes, writers and triggers behind
a thin facade, and objects that change one another only through public verbs."""
from __future__ import annotations

import ast
import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from helpers import make_run
from test_guard import resting_tree
from workbench import preset, rundir

ROOT = Path(__file__).parents[1]
ICA = ROOT / "presets" / "tiny_ica.yaml"


def test_the_measurement_row_is_one_frozen_record_whose_fields_are_the_csv_columns(tmp_path):
    """timeseries.csv's columns are the row's fields, in order; a protocol's readings follow them
    where the rows carry them, and a checkpoint's columns give the same row back."""
    from workbench.protocols.compress import PistonReadings
    from workbench.rows import Row
    names = [f.name for f in dataclasses.fields(Row) if f.name != "readings"]
    assert rundir.TIMESERIES_COLUMNS == names
    row = Row(**{k: float(i) for i, k in enumerate(names)} | {"stage": "hold", "steps": 7, "contact_steps": 3})
    with pytest.raises(dataclasses.FrozenInstanceError):
        row.t = 1.0
    piston = PistonReadings(piston_pressure=12.5, piston_position=0.05, piston_velocity=-1e-3, piston_error=0.25,
                            piston_contacts=4)
    held = dataclasses.replace(row, readings=piston)
    assert Row.from_columns(held.columns(), PistonReadings) == held
    assert Row.from_columns(row.columns(), PistonReadings) == row, "no piston columns: no readings"
    rundir.write_timeseries(tmp_path / "a.csv", [held])
    with open(tmp_path / "a.csv") as f:
        (got,) = list(csv.DictReader(f))
    assert list(got) == names + ["piston_pressure", "piston_position"]
    assert got["stage"] == "hold" and got["steps"] == "7" and float(got["wall_s"]) == float(names.index("wall_s"))
    assert float(got["piston_pressure"]) == 12.5


def test_a_measurement_is_a_row_read_off_the_world(ti_cpu):
    """Run.measure's row: the world's kinetic energy and the controls' time step, attributes of a
    frozen record, and the run's time series holds exactly the rows measured."""
    from workbench.rows import Row
    run = make_run(resting_tree())
    run.start()
    run.begin()
    run.advance()
    row = run.measure()
    assert isinstance(row, Row) and run.s.rows[-1] is row
    assert row.kinetic_energy == pytest.approx(sum(run.world.kinetic_energy()), rel=1e-12, abs=1e-300)
    assert row.dt == run.ctl.timestep.dt and row.steps == run.s.steps and row.t == run.s.t
    assert row.void_fraction == 1.0 - row.packing_fraction


def test_the_live_settings_are_one_frozen_record_read_back_from_the_engine(tmp_path, ti_cpu):
    """LiveSession.settings: the world's own dt, gravity and coats through the controls' read-back,
    as a frozen record; live.json holds its fields flat, in order."""
    import json

    from workbench.controls import WorldSettings
    from workbench.live import LiveSession, LiveSettings
    s = LiveSession(ICA, ["checkpoint.enabled=false"], out_dir=tmp_path / "live")
    s.advance()
    got = s.settings()
    assert isinstance(got, LiveSettings) and isinstance(got.world, WorldSettings)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.t = 1.0
    w = s.run.world
    assert got.world.dt == float(w.dt[None]) and got.t == s.run.s.t and got.stage == s.run.protocol.stage
    assert got.world.coat_max == pytest.approx(float(np.max(s.run.protocol.full_coat)), rel=1e-12)
    assert np.hypot(*got.world.gravity) == pytest.approx(np.hypot(*s.preset.gravity), rel=1e-12)
    s.write_live_json(tmp_path / "live.json")
    doc = json.loads((tmp_path / "live.json").read_text())["settings"]
    assert list(doc) == ["t", "steps", "stage"] + [f.name for f in dataclasses.fields(WorldSettings)]
    assert doc["dt"] == got.world.dt


# the run layer's modules: the facade and what it is split into
RUN_LAYER = ("run.py", "engine.py", "computes.py", "writers.py", "triggers.py", "updaters.py", "live.py")
FOREIGN = ("ctl", "world", "protocol", "engine", "rain", "bed", "meter", "writers", "run")


def foreign_writes(root: Path = ROOT) -> list[str]:
    """Every assignment in the run layer to an attribute of an object it holds (`self.ctl.coat = `,
    `run.s.t = `): another object's state, which only that object's verbs may change."""
    found = []
    for name in RUN_LAYER:
        path = root / "workbench" / name
        for node in ast.walk(ast.parse(path.read_text())):
            targets = node.targets if isinstance(node, ast.Assign) else \
                [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else []
            for t in targets:
                for tt in (t.elts if isinstance(t, ast.Tuple) else [t]):
                    if not isinstance(tt, ast.Attribute):
                        continue
                    base = tt.value
                    while isinstance(base, ast.Attribute) and not (
                            isinstance(base.value, ast.Name) and base.value.id in ("self", "cls")):
                        base = base.value
                    held = isinstance(base, ast.Attribute) and base.attr in FOREIGN
                    other = isinstance(base, ast.Name) and base.id in FOREIGN
                    if held or other:
                        found.append(f"{name}:{node.lineno} {ast.unparse(tt)}")
    return found


def test_the_run_layer_changes_other_objects_only_through_their_verbs():
    assert foreign_writes() == []


def test_the_run_is_a_thin_facade_over_its_parts():
    """run.py stays small: the engine handle, the computes, the writers and the triggers are modules
    of their own, and the facade only wires them."""
    text = (ROOT / "workbench" / "run.py").read_text()
    assert len(text.splitlines()) < 400
    from workbench import computes, engine, triggers, writers
    from workbench.run import Run
    assert {"Engine"} <= set(vars(engine)) and {"Periodic", "EveryWall", "OnStageChange"} <= set(vars(triggers))
    assert {"Meter"} <= set(vars(computes)) and {"FrameWriter", "CheckpointWriter", "progress_line", "summary_of"} <= set(vars(writers))
    run_source = ast.parse(text)
    classes = [n.name for n in run_source.body if isinstance(n, ast.ClassDef)]
    assert "Run" in classes
    assert all(hasattr(Run, m) for m in ("start", "begin", "advance", "run", "resume", "measure", "snapshot",
                                         "summary", "finish", "pour", "write_checkpoint", "final_arrays",
                                         "packing", "done", "wall"))


def test_a_picked_grain_is_one_frozen_record_of_its_contacts(tmp_path, ti_cpu):
    """LiveSession.pick: the grain under the point, its partners counted from the engine's contact
    pairs (brute force here), its speed the norm of its velocity."""
    from workbench.live import GrainInfo, LiveSession
    s = LiveSession(ICA, ["checkpoint.enabled=false"], out_dir=tmp_path / "live")
    for _ in range(5):
        s.advance()
    st, topo = s.run.world.state(), s.run.bed.topology
    c = int(np.argmin(st["cluster_position"][:, 1]))          # a grain on the floor
    info = s.pick(*(float(v) for v in st["cluster_position"][c]))
    assert isinstance(info, GrainInfo) and info.grain == c
    with pytest.raises(dataclasses.FrozenInstanceError):
        info.grain = 0
    owner = topo.element_cluster
    partners = set()
    for i, j in s.run.world.contacts():
        a, b = owner[i], (owner[j] if j >= 0 else f"wall {-1 - j}")
        if a == c:
            partners.add(b if isinstance(b, str) else int(b))
        elif j >= 0 and b == c:
            partners.add(int(a))
    assert set(info.touching) == partners and info.contacts == len(partners) > 0
    assert info.speed == pytest.approx(float(np.hypot(*st["cluster_velocity"][c])), rel=1e-12)
