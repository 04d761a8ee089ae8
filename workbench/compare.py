"""`workbench compare` (several protocols on the same bed) and `workbench batch` (sweeps).

Both run presets one after another in this process, one run folder each, and
reuse a finished run whose resolved configuration is unchanged.
"""
from __future__ import annotations

import csv
import io
import itertools
import json
from pathlib import Path

from . import atomic, preset
from .rundir import config_matches
from .errors import PresetError, SimulationError


BED_KEYS = ("seed", "dimension", "gravity", "container", "material", "contact", "grains", "mixing")


def bed_differences(first, other) -> list[str]:
    """The preset sections, in BED_KEYS' order, in which `other`'s bed differs from `first`'s:
    empty when the two run their protocols on the same bed."""
    return [k for k in BED_KEYS if getattr(first, k) != getattr(other, k)]


def run_line(s: dict, point: str = "") -> str:
    """One compared or swept run as the terminal shows it: `s` a summary.json or comparison row,
    `point` the sweep point's overrides."""
    name = s.get("preset", "?") + (f" ({s['protocol']})" if s.get("protocol") else "") + (f" {point}" if point else "")
    if s.get("error"):
        return f"{name}: failed: {s['error']}"
    if s.get("packed"):
        line = f"{name}: packed at t = {s['time_to_packed_s']:.4g} s, wall {s['wall_to_packed_s']:.1f} s"
    else:
        line = f"{name}: not packed by t = {s['sim_time_s']:.4g} s, wall {s['wall_time_s']:.1f} s"
    line += f", phi = {s['packing_fraction']:.4f}"
    if s.get("wall_ratio_to_first") is not None:
        line += f", wall to packed {s['wall_ratio_to_first']:.2f} x the first run's"
    return line


def _finished(run_dir: Path, p) -> dict | None:
    """The summary of a finished run with the same resolved preset, else None."""
    cfg, summ = run_dir / "config.resolved.yaml", run_dir / "summary.json"
    if not (cfg.exists() and summ.exists()) or not config_matches(cfg, p):
        return None
    return json.loads(summ.read_text())


def _run_or_reuse(p, run_dir: Path, arch: str, render: bool, reuse: bool) -> dict:
    from .session import run_one
    if reuse:
        done = _finished(run_dir, p)
        if done is not None:
            print(f"{p.name}: reusing the finished run in {run_dir}")
            return done
    return run_one(p, run_dir, arch, render=render)


def compare(paths: list[str], out: Path, arch: str, overrides: list[str], render: bool = False,
            reuse: bool = True) -> dict:
    """Run each preset, then write comparison.json and a Figure-6-style comparison.png."""
    presets = [preset.load(path, overrides) for path in paths]
    names = [p.name for p in presets]
    if len(set(names)) != len(names):
        raise PresetError(paths[0], "name", names, "presets compared must have different names")
    differs = [bed_differences(presets[0], p) for p in presets]
    for p, keys in zip(presets, differs):
        if keys:
            print(f"{p.name}: not the same bed as {names[0]}'s (it differs in {', '.join(keys)}); "
                  f"compared as given")
    runs = []
    for p in presets:
        s = _run_or_reuse(p, out / p.name, arch, render, reuse)
        runs.append((p, s))
    base = runs[0][1]
    rows = []
    for p, s in runs:
        ratio = None
        if s.get("wall_to_packed_s") and base.get("wall_to_packed_s"):
            ratio = s["wall_to_packed_s"] / base["wall_to_packed_s"]
        rows.append({k: s.get(k) for k in (
            "preset", "protocol", "packed", "time_to_packed_s", "wall_to_packed_s", "sim_time_s",
            "wall_time_s", "packing_fraction", "packing_fraction_paper", "max_overlap_ratio", "coordination")}
            | {"wall_ratio_to_first": ratio, "bed_differs_from_first": bed_differences(presets[0], p),
               "run_dir": str(out / p.name)})
    result = {"first": names[0], "runs": rows}
    atomic.write_text(out / "comparison.json", json.dumps(result, indent=2) + "\n")
    from .analyze import analyze_run
    from .plots import plot_comparison, plot_profile_comparison
    labels = [(f"{p.name} ({p.protocol.kind})", out / p.name) for p, _ in runs]
    plot_comparison(labels, out / "comparison.png")
    for _, run_dir in labels:
        analyze_run(run_dir, plots=False)        # profiles.csv of this very run (under 2 s a bed)
    plot_profile_comparison(labels, out / "profiles.png")
    for r in rows:
        print(run_line(r))
    print(f"written in {out}: comparison.json, comparison.png, profiles.png")
    return result


def _sweep_grid(sweeps: list[str], source: str) -> list[list[str]]:
    """`key=v1,v2` strings to the list of override lists of their cartesian product."""
    axes = []
    for s in sweeps:
        if "=" not in s:
            raise PresetError(source, s, s, "--sweep takes KEY=V1,V2,..., e.g. protocol.ica.coat_factor=1,2,3")
        key, values = s.split("=", 1)
        vals = [v for v in values.split(",") if v != ""]
        if not vals:
            raise PresetError(source, key, values, "--sweep needs at least one value")
        axes.append([f"{key}={v}" for v in vals])
    return [list(combo) for combo in itertools.product(*axes)] if axes else [[]]


STRUCTURE_COLUMNS = ["phi_bulk", "phi_bulk_se", "nematic_order", "z_mechanical", "rattler_fraction",
                     "fabric_anisotropy"]   # summary.json's "structure" (workbench.analysis.cheap_scalars)
BATCH_COLUMNS = ["preset", "sweep", "packed", "time_to_packed_s", "wall_to_packed_s", "sim_time_s",
                 "wall_time_s", "packing_fraction", "packing_fraction_paper", "max_overlap_ratio",
                 *STRUCTURE_COLUMNS, "run_dir", "error"]


def batch(paths: list[str], out: Path, arch: str, overrides: list[str], sweeps: list[str]) -> list[dict]:
    """Every preset at every sweep point, unsupervised; batch.csv has one row per run."""
    grid = _sweep_grid(sweeps, paths[0] if paths else "--sweep")
    points = [(path, combo) for path in paths for combo in grid]
    presets = [(preset.load(path, overrides + combo), combo) for path, combo in points]  # validate all first
    rows = []
    for p, combo in presets:
        tag = "__".join(c.replace("/", "_") for c in combo) or "base"
        run_dir = out / f"{p.name}__{tag}"
        try:
            s = _run_or_reuse(p, run_dir, arch, render=False, reuse=True)
        except SimulationError as exc:      # one bad grid point must not stop the sweep
            s = {"preset": p.name, "packed": False, "error": str(exc)}
        print(run_line(s, " ".join(combo)))
        row = {k: s.get(k) for k in BATCH_COLUMNS if k in s}
        row.update({k: s["structure"].get(k) for k in STRUCTURE_COLUMNS if k in s.get("structure", {})})
        row.update({"sweep": " ".join(combo), "run_dir": str(run_dir)})
        for c in combo:
            k, v = c.split("=", 1)
            row[k] = v
        rows.append(row)
        _write_batch(out / "batch.csv", rows)
    print(f"batch.csv: {len(rows)} run{'' if len(rows) == 1 else 's'} in {out / 'batch.csv'}")
    return rows


def _write_batch(path: Path, rows: list[dict]) -> None:
    keys = BATCH_COLUMNS + sorted({k for r in rows for k in r} - set(BATCH_COLUMNS))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    atomic.write_text(path, buf.getvalue())
