"""Placement keys: grain tables from files equal inline grains, and keys a placement ignores are errors."""
from __future__ import annotations

import numpy as np
import pytest

from workbench import preset
from workbench.bed import build_bed
from workbench.errors import PresetError

GRAINS = {"x": [0.01, 0.03, 0.05], "y": [0.01, 0.02, 0.015], "vx": [0.1, 0.0, -0.2], "vy": [0.0, -0.3, 0.0],
          "angle": [0.0, 0.5, 1.0], "omega": [1.0, 0.0, -2.0], "radius": [0.002, 0.0025, 0.003]}


def _tree(group: dict) -> dict:
    return {"container": {"width": 0.06, "height": 0.05}, "grains": [group]}


def _inline() -> dict:
    return {"shape": "disk", "count": 3, "placement": "explicit",
            "positions": [list(p) for p in zip(GRAINS["x"], GRAINS["y"])],
            "velocities": [list(v) for v in zip(GRAINS["vx"], GRAINS["vy"])],
            "angles": GRAINS["angle"], "omegas": GRAINS["omega"], "radii": GRAINS["radius"]}


def _same_bed(a, b) -> None:
    for name in ("position", "angle", "velocity", "omega"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.topology.element_radius, b.topology.element_radius)
    assert np.array_equal(a.topology.cluster_mass, b.topology.cluster_mass)


@pytest.mark.parametrize("fmt", ["csv", "npz"])
def test_a_grain_table_gives_the_inline_bed(tmp_path, fmt):
    path = tmp_path / f"grains.{fmt}"
    if fmt == "csv":
        cols = list(GRAINS)
        rows = zip(*(GRAINS[c] for c in cols))
        path.write_text(",".join(cols) + "\n" + "".join(",".join(repr(v) for v in r) + "\n" for r in rows))
    else:
        np.savez(path, **{k: np.array(v) for k, v in GRAINS.items()})
    table = {"shape": "disk", "count": 3, "placement": "explicit", "table": str(path)}
    _same_bed(build_bed(preset.from_tree(_tree(table))), build_bed(preset.from_tree(_tree(_inline()))))


def test_a_large_table_loads_fast(tmp_path):
    """27 000 grains from an NPZ table: no per-grain YAML (the inline path costs seconds)."""
    import time
    n, side = 27_000, 150
    k = np.arange(n)
    x, y = 0.002 + 0.004 * (k % side), 0.002 + 0.004 * (k // side)
    np.savez(tmp_path / "big.npz", x=x, y=y)
    tree = {"container": {"width": 0.6, "height": 1.0},
            "grains": [{"shape": "disk", "radius": 0.0015, "count": n, "placement": "explicit",
                        "table": str(tmp_path / "big.npz")}]}
    t0 = time.perf_counter()
    bed = build_bed(preset.from_tree(tree))
    assert bed.n_clusters == n and np.array_equal(bed.position[:, 0], x)
    assert time.perf_counter() - t0 < 30.0, "generous: machine-independent sanity bound only"


@pytest.mark.parametrize("change, key, message", [
    ({"count": 4}, "grains[0].count", "holds 3 grains: set count: 3"),
    ({"table": "missing.csv"}, "grains[0].table", "cannot be read"),
    ({"radius": 0.002}, "grains[0].table", "a radius column is for disk groups without radius"),
])
def test_bad_tables_are_named(tmp_path, monkeypatch, change, key, message):
    monkeypatch.chdir(tmp_path)
    np.savez(tmp_path / "g.npz", **{k: np.array(v) for k, v in GRAINS.items()})
    group = {"shape": "disk", "count": 3, "placement": "explicit", "table": "g.npz", **change}
    with pytest.raises(PresetError, match=rf"{key.replace('[', '.').replace(']', '.')}.*{message}"):
        build_bed(preset.from_tree(_tree(group)))


def test_a_table_and_inline_grains_together_are_refused(tmp_path):
    group = {**_inline(), "table": "g.npz"}
    with pytest.raises(PresetError, match="either in grains.0..table or inline"):
        preset.from_tree(_tree(group))


@pytest.mark.parametrize("placement, key, value", [
    ("file", "count", 500), ("file", "shape", "ellipse"), ("file", "radius", 0.002), ("file", "angle", 0.3),
    ("file", "jitter", 0.1), ("file", "spacing", 0.01),
    ("explicit", "angle", 0.5), ("explicit", "spacing", 0.01), ("random", "spacing", 0.01),
])
def test_keys_a_placement_ignores_are_errors(placement, key, value):
    group = {"placement": placement}
    if placement == "file":
        group["from_run"] = "outputs/somewhere"
    else:
        group.update({"shape": "disk", "radius": 0.002, "count": 1})
    if placement == "explicit":
        group["positions"] = [[0.01, 0.01]]
    if key in ("shape", "radius") and placement == "file":
        group.pop("radius", None)
    group[key] = value
    with pytest.raises(PresetError, match=rf"grains.0..{key} = .*ignored under placement: {placement}"):
        preset.from_tree(_tree(group))


def test_random_placement_numbers_grains_in_rows_and_keeps_each_radius_with_its_centre():
    """A random placement's grains are numbered as a lattice's (rows from the bottom, left to
    right), not in the order they were drawn: the engine's threads own contiguous ranges of
    grains. The radii travel with their centres, so the reordered bed still does not overlap."""
    tree = {"container": {"width": 0.1, "height": 0.1}, "seed": 3,
            "grains": [{"shape": "disk", "count": 300, "radius": [0.001, 0.002], "placement": "random"}]}
    bed = build_bed(preset.from_tree(tree))
    x, y = bed.position[:, 0], bed.position[:, 1]
    r = bed.topology.element_radius
    band = np.floor(y / (2 * r.max()))
    assert np.all(np.diff(band) >= 0) and band[0] < band[-1]
    same_row = np.diff(band) == 0
    assert np.all(np.diff(x)[same_row] > 0)
    d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :]) - (r[:, None] + r[None, :])
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 0.0
    radii = np.random.default_rng(3).uniform(0.001, 0.002, 300)   # the group's draws, in drawn order
    assert np.array_equal(np.sort(r), np.sort(radii)) and not np.array_equal(r, radii)


def _one_try_at_a_time(radii, W, H, y_base, rng):
    """Random sequential addition as workbench.bed._random did it before it read the generator
    ahead: one rng.uniform call a coordinate, every placed grain's bounding circle checked."""
    out = np.zeros((len(radii), 2))
    for k, r in enumerate(radii):
        for _ in range(2000):
            x, y = rng.uniform(r, W - r), rng.uniform(y_base + r, H - r)
            if all((x - qx) ** 2 + (y - qy) ** 2 >= (r + radii[j]) ** 2 for j, (qx, qy) in enumerate(out[:k])):
                out[k] = (x, y)
                break
    return out


@pytest.mark.parametrize("block", [7, 1 << 16])
def test_random_placement_reads_ahead_without_changing_the_draws(monkeypatch, block):
    """The read-ahead placement gives the centres, and leaves the generator in the state, of
    one rng.uniform call a coordinate (a brute-force check against every placed grain), also
    when its blocks are short and odd, so that a try's two doubles straddle two blocks."""
    from workbench import bed
    from workbench.bed import _group_shapes, _random
    monkeypatch.setattr(bed, "_READ_AHEAD", block)
    tree = {"container": {"width": 0.08, "height": 0.06}, "seed": 5,
            "grains": [{"shape": "disk", "count": 250, "radius": [0.001, 0.002], "placement": "random"}]}
    p = preset.from_tree(tree)
    shapes = _group_shapes(p.grains[0], p, np.random.default_rng(5))
    radii = np.array([s.bounding_radius for s in shapes])
    ours, theirs = np.random.default_rng(11), np.random.default_rng(11)
    got = _random(p.grains[0], 0, shapes, p, 0.0, ours, 0.0)
    assert np.array_equal(got, _one_try_at_a_time(radii, 0.08, 0.06, 0.0, theirs))
    assert ours.random() == theirs.random()


def _write_csv(path) -> None:
    cols = list(GRAINS)
    rows = zip(*(GRAINS[c] for c in cols))
    path.write_text(",".join(cols) + "\n" + "".join(",".join(repr(v) for v in r) + "\n" for r in rows))


def _preset_beside_its_table(tmp_path):
    """bed/p.yaml naming `table: grains.csv`, the table beside it; the working directory elsewhere."""
    import yaml
    folder = tmp_path / "bed"
    folder.mkdir()
    _write_csv(folder / "grains.csv")
    (folder / "p.yaml").write_text(yaml.safe_dump(_tree({"shape": "disk", "count": 3, "placement": "explicit",
                                                         "table": "grains.csv"})))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    return folder, elsewhere


def test_a_table_is_read_beside_its_preset_from_any_working_directory(tmp_path, monkeypatch):
    folder, elsewhere = _preset_beside_its_table(tmp_path)
    monkeypatch.chdir(elsewhere)
    inline = build_bed(preset.from_tree(_tree(_inline())))
    for path in (folder / "p.yaml", "../bed/p.yaml"):
        p = preset.load(path)
        assert p.grains[0].table == str(folder / "grains.csv")
        _same_bed(build_bed(p), inline)


def test_the_resolved_config_keeps_the_table_reachable(tmp_path, monkeypatch):
    """config.resolved.yaml, re-read from its run directory and another working directory, names
    the same table: the same bed as the preset that wrote it."""
    from workbench import rundir
    folder, elsewhere = _preset_beside_its_table(tmp_path)
    monkeypatch.chdir(folder)
    p = preset.load("p.yaml")
    run_dir = tmp_path / "runs" / "one"
    run_dir.mkdir(parents=True)
    rundir.write_config(run_dir / "config.resolved.yaml", p)
    for cwd in (run_dir, elsewhere):
        monkeypatch.chdir(cwd)
        again = preset.load(run_dir / "config.resolved.yaml")
        assert again.grains[0].table == str(folder / "grains.csv")
        assert rundir.resolved_text(again) == rundir.resolved_text(p)
        _same_bed(build_bed(again), build_bed(p))


def test_a_set_table_is_read_from_the_working_directory(tmp_path, monkeypatch):
    """--set values come from the command line: a relative table there is the working directory's."""
    folder, elsewhere = _preset_beside_its_table(tmp_path)
    _write_csv(elsewhere / "mine.csv")
    monkeypatch.chdir(elsewhere)
    p = preset.load(folder / "p.yaml", ["grains.0.table=mine.csv"])
    assert p.grains[0].table == str(elsewhere / "mine.csv")
    assert build_bed(p).n_clusters == 3


def test_from_run_is_relative_to_its_preset(tmp_path, monkeypatch):
    import yaml
    folder = tmp_path / "presets"
    folder.mkdir()
    (folder / "again.yaml").write_text(yaml.safe_dump(
        {"grains": [{"placement": "file", "from_run": "../runs/first"}, {"placement": "file", "from_run": "/abs/run"}]}))
    monkeypatch.chdir(tmp_path.parent)
    p = preset.load(folder / "again.yaml")
    assert [g.from_run for g in p.grains] == [str(tmp_path / "runs" / "first"), "/abs/run"]


def test_a_saved_live_sessions_continuation_names_the_state_beside_it(tmp_path, monkeypatch, ti_cpu):
    """continue.yaml pours on the saved state/ beside it, whatever the working directory, also for
    a session whose output folder was given relative to the working directory."""
    from pathlib import Path
    from workbench.live import LiveSession
    tiny = Path(__file__).resolve().parents[1] / "presets" / "tiny_disks.yaml"
    monkeypatch.chdir(tmp_path)
    s = LiveSession(str(tiny), ["checkpoint.enabled=false"], out_dir=Path("live"))
    s.advance()
    folder = s.save()
    monkeypatch.chdir(folder)
    cont = preset.load(tmp_path / folder / "continue.yaml")
    assert cont.grains[0].from_run == str(tmp_path / folder / "state")
    bed = build_bed(cont)
    final = np.load(tmp_path / folder / "state" / "final.npz")
    assert np.array_equal(bed.position, final["cluster_position"])


def test_a_missing_table_is_named_where_it_was_looked_for(tmp_path, monkeypatch):
    import yaml
    folder = tmp_path / "bed"
    folder.mkdir()
    path = folder / "p.yaml"
    path.write_text(yaml.safe_dump(_tree({"shape": "disk", "count": 3, "placement": "explicit", "table": "gone.csv"})))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(PresetError) as exc:
        build_bed(preset.load(path))
    assert str(exc.value) == (f"{path}: grains[0].table = '{folder / 'gone.csv'}': cannot be read as a grain table: "
                              "no such file (a relative table path is read beside its preset file)")
