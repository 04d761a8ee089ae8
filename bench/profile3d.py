"""Where a 3-D run's wall time goes: the run's own parts, then ms a step from saved states.

Part 1, the run: `workbench run`'s loop (workbench.run.Run, no output folder) on a preset, every
part of it timed where it is called: the start (kernels compiled or loaded from the cache, the
first forces), the world's steps, each measurement row (and inside it the state's read-out, the
window's packing fraction, the contact forces' read-out, the Love stress, coordination and
unbalanced force), the time step's stability read-out, the protocol's checks, the settling
window's re-measurement and the final measurement (final arrays, analysis3d.analyse). The world's
engine state is saved at the --states times (s of simulated time) as it passes them.

Part 2, the step: from each saved state, --steps steps of the default stepping path timed
(median of --repeats chunks, each from the state), with its rebuilds a step and contacts; then
the pieces on their own, each a launch (as bench/step_profile.py times the 2-D bed): the whole
rebuild, the owner-computes force pass, the gather and the kick-drift.

    .venv/bin/python bench/profile3d.py presets/spheroids_ica3d.yaml --until 0.6 --states 0.15 0.3 0.5
    .venv/bin/python bench/profile3d.py presets/demo3d.yaml --states 0.1 0.2       # to packed
    .venv/bin/python bench/profile3d.py presets/demo3d.yaml --until 0.02 --states 0.01 --steps 50   # a check

    .venv/bin/python bench/profile3d.py --unions     # the clusters' window quadrature alone (no Taichi)
    .venv/bin/python bench/profile3d.py presets/demo3d.yaml --resume outputs/demo3d   # part 2 only, from a
                                     # run folder's checkpoint.npz (the same --set values as that run's)

With --unions, only the clusters' window quadrature (measure3d.window_solid_fraction_clusters'
clipped unions): 300 randomly oriented 5-sphere chains (spheroid-like radii) across a window, CPU
seconds and the relative standard error of their clipped volume at 16, 8 and 4 lines a radius.

--set KEY=VALUE as `workbench run`'s. Prints a table and writes every figure to --out (JSON),
with the machine's load average beside them (the timings are only comparable at like load).
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from workbench import computes, preset  # noqa: E402
from workbench.run import Run  # noqa: E402
from workbench.session import start_taichi  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from step_profile import _timed  # noqa: E402  (one timer for both profiles)


class Clock:
    """Wall seconds and calls per named part."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def wrap(self, owner, name: str, label: str) -> None:
        """owner.name timed under `label` at every call."""
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds[label] = self.seconds.get(label, 0.0) + time.perf_counter() - t0
                self.calls[label] = self.calls.get(label, 0) + 1

        setattr(owner, name, timed)

    def rows(self) -> list[dict]:
        return [{"part": k, "s": round(v, 4), "calls": self.calls[k]} for k, v in self.seconds.items()]


def run_profile(p, states: list[float]) -> tuple[dict, list[dict], Run]:
    """Run preset `p` to its end (packed, or max_time), every part timed; the world's state at
    each of `states` (s). Returns the run's figures, the saved states and the run."""
    clock = Clock()
    for name in ("packing_fraction", "love_stress", "coordination", "unbalanced_force"):
        clock.wrap(computes, name, f"measure: {name}")
    t0 = time.perf_counter()
    run = Run(p, None, arch="cpu")
    built = time.perf_counter() - t0
    world = run.world
    clock.wrap(world, "observe", "measure: world.observe")
    clock.wrap(world, "contact_forces", "measure: world.contact_forces")
    clock.wrap(run.engine, "step", "world steps")
    clock.wrap(run.engine, "stabilise", "stability read-out")
    clock.wrap(run.protocol, "update", "protocol.update")
    clock.wrap(run.protocol, "observe", "protocol.observe")
    clock.wrap(run.meter, "measure", "measure (the whole row)")
    clock.wrap(run.meter, "measure_window", "settling window re-measured")
    clock.wrap(run, "final_arrays", "final arrays")
    from workbench import analysis3d
    clock.wrap(analysis3d, "analyse", "final: analysis3d.analyse")
    t0 = time.perf_counter()
    run.start()
    started = time.perf_counter() - t0
    saved, pending = [], sorted(states)
    t0 = time.perf_counter()
    run.begin()
    while not run.done:
        run.advance()
        while pending and run.engine.t >= pending[0]:
            saved.append({"t": run.engine.t, "stage": run.protocol.stage, "dt": run.engine.dt,
                          "data": world.checkpoint()})
            pending.pop(0)
    looped = time.perf_counter() - t0
    t0 = time.perf_counter()
    summary = run.finish()
    finished = time.perf_counter() - t0
    rows = run.meter.rows
    figures = {"build_s": built, "start_s": started, "loop_s": looped, "finish_s": finished,
               "t_end": run.engine.t, "steps": run.engine.steps, "rows": len(rows),
               "packed_time": summary.get("time_to_packed_s"), "elements": int(run.bed.topology.n_elements),
               "clusters": int(run.bed.n_clusters), "dt_last": rows[-1].dt, "dt_stability_last": rows[-1].dt_stability,
               "dt_rule_last": rows[-1].dt_rule, "phi": rows[-1].packing_fraction,
               "structure": summary.get("structure", {}), "parts": clock.rows(),
               "stages": [(r.t, r.stage, r.dt, r.dt_rule, r.dt_stability) for r in rows[:: max(1, len(rows) // 12)]]}
    return figures, saved, run


def step_profile(run: Run, saved: list[dict], steps: int, repeats: int) -> list[dict]:
    """ms a step of the default path from each saved state, and the pieces alone (each a launch)."""
    w = run.world
    out = []
    for s in saved:
        data = s["data"]
        w.restore(data)
        row = {"t": round(s["t"], 4), "stage": s["stage"], "dt": s["dt"], "contacts": int(len(w.contacts())),
               "stepping": w.stepping}
        row["ms_per_step"] = _timed(lambda: w.step(steps), repeats, setup=lambda: w.restore(data)) / steps
        row["rebuilds_per_step"] = (w.rebuilds - int(data["world_rebuild_count"])) / steps
        w.restore(data)
        row["rebuild_ms"] = _timed(w._rebuild, repeats)
        row["forces_ms"] = _timed(lambda: w._forces(True), repeats)
        row["gather_ms"] = _timed(lambda: w._gather(1), repeats)
        row["kick_drift_ms"] = _timed(w._kick_drift, repeats)
        row["contacts_per_element"] = row["contacts"] / max(1, run.bed.topology.n_elements)
        out.append(row)
        print(json.dumps(row), flush=True)
    return out


def unions_profile() -> list[dict]:
    """CPU seconds and relative standard error of the clipped unions of 300 five-sphere chains in a
    window, at 16, 8 and 4 lines across the smallest radius (8 draws each)."""
    from workbench import measure3d
    rng = np.random.default_rng(4)
    n, k = 300, 5
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    t = np.linspace(-0.6, 0.6, k)
    centres = (rng.uniform(0.0, 10.0, (n, 3))[:, None, :] + t[None, :, None] * axis[:, None, :]).reshape(-1, 3)
    radii = np.tile(0.5 - 0.3 * np.abs(t), n)
    group = np.repeat(np.arange(n), k)
    lo, hi = np.array([0.7, 0.4, 1.1]), np.array([9.3, 9.6, 8.9])
    rows = []
    for lines in (16, 8, 4):
        t0 = time.process_time()
        total = measure3d._clipped_unions(centres, radii, group, n, lo, hi, lines, measure3d.WINDOW_SHIFTS, 0).sum(1)
        rows.append({"lines_per_radius": lines, "cpu_s": round(time.process_time() - t0, 3),
                     "volume": float(total.mean()),
                     "relative_se": float(total.std(ddof=1) / math.sqrt(len(total)) / total.mean())})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("preset", nargs="?", default=None)
    ap.add_argument("--unions", action="store_true", help="only the clusters' window quadrature at 16, 8, 4 lines")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--until", type=float, default=None, help="stop.max_time, s (unset: the preset's)")
    ap.add_argument("--states", type=float, nargs="*", default=[], help="simulated times to save states at, s")
    ap.add_argument("--steps", type=int, default=300, help="timed steps from each state")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None, help="Taichi's CPU threads (unset: the preset's)")
    ap.add_argument("--resume", type=Path, default=None,
                    help="part 2 only: the step from this run folder's checkpoint.npz (the run's own --set values)")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "profile3d.json")
    a = ap.parse_args(argv)
    if a.unions:
        load = load_average()
        rows = unions_profile()
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.with_name("profile3d_unions.json").write_text(json.dumps({"load": load, "rows": rows}, indent=2) + "\n")
        return 0
    if a.preset is None:
        ap.error("a preset is needed (or --unions)")
    overrides = list(a.overrides) + ([f"stop.max_time={a.until!r}"] if a.until is not None else [])
    p = preset.load(a.preset, overrides)
    if p.dimension != 3:
        sys.exit(f"profile3d: {a.preset} is a {p.dimension}-D preset; this profiles 3-D runs")
    start_taichi("cpu", p.precision, a.threads or p.threads)
    load_before = load_average()
    if a.resume is not None:
        from workbench.writers import CheckpointWriter
        meta, data = CheckpointWriter(a.resume / "checkpoint.npz").read()
        run = Run(p, None, arch="cpu")   # the state only: the folder's configuration is not compared
        run.engine.restore_controls(meta["controls"], data)
        run.protocol.restore(meta["protocol"])
        run.engine.restore_world(data, meta["run"])
        saved = [{"t": run.engine.t, "stage": run.protocol.stage, "dt": run.engine.dt, "data": run.world.checkpoint()}]
        rows = step_profile(run, saved, a.steps, a.repeats)
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps({"preset": a.preset, "resume": str(a.resume), "overrides": overrides,
                                     "load_before": load_before, "load_after": load_average(), "steps": rows},
                                    indent=2, default=float) + "\n")
        return 0
    figures, saved, run = run_profile(p, a.states)
    steps = step_profile(run, saved, a.steps, a.repeats)
    result = {"preset": a.preset, "overrides": overrides, "load_before": load_before, "load_after": load_average(),
              "run": figures, "steps": steps}
    total = figures["build_s"] + figures["start_s"] + figures["loop_s"] + figures["finish_s"]
    print(f"{a.preset}: {figures['clusters']} grains, {figures['elements']} elements; t = {figures['t_end']:.4g} s "
          f"in {figures['steps']} steps ({figures['rows']} rows), packed at {figures['packed_time']}; "
          f"load {load_before} -> {result['load_after']}")
    print(f"  build {figures['build_s']:.2f} s, start {figures['start_s']:.2f} s, loop {figures['loop_s']:.2f} s, "
          f"finish {figures['finish_s']:.2f} s; total {total:.2f} s")
    for r in sorted(figures["parts"], key=lambda r: -r["s"]):
        print(f"  {r['part']:<36} {r['s']:9.3f} s  {r['calls']:7d} calls  {1e3 * r['s'] / r['calls']:9.3f} ms a call")
    if figures["steps"]:
        step_s = next((r["s"] for r in figures["parts"] if r["part"] == "world steps"), math.nan)
        print(f"  world steps: {1e3 * step_s / figures['steps']:.3f} ms a step on average")
    for r in steps:
        print(f"  state t = {r['t']} s ({r['stage']}, dt {r['dt']:.3g} s): {r['ms_per_step']:.3f} ms a step "
              f"({r['stepping']}), {r['rebuilds_per_step']:.3f} rebuilds a step, {r['contacts']} contacts "
              f"({r['contacts_per_element']:.2f} an element); alone: rebuild {r['rebuild_ms']:.3f}, forces "
              f"{r['forces_ms']:.3f}, gather {r['gather_ms']:.3f}, kick-drift {r['kick_drift_ms']:.3f} ms")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(result, indent=2, default=float) + "\n")
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
