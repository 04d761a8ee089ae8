"""Where a step's time goes in the benchmark pour: ms a step at saved states along it.

Pours the 27 000-disk benchmark bed of bench/lammps_compare.py (dt = 0.2 x the Rayleigh
time, 1.5 mm skin) once, saving the engine's state every --every steps; then, for each
thread count, restores each state and times --steps steps of the default path (repeated
--repeats times from the state, the median counts), and on one thread the pieces on
their own, each a launch: the whole rebuild, the owner-computes force pass, the gather
and the kick-drift.
The table in bench/README.md ("What the engine changed") came from this measurement.

Usage (from the repository root):

    .venv/bin/python bench/step_profile.py [--elements 27000] [--every 5000] [--until 15000]
        [--threads 1 2] [--steps 300] [--out bench/results/step_profile.json]

Each thread count runs in its own process (Taichi's thread count is fixed at ti.init).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from lammps_compare import bed_tree, start_run, step_world  # noqa: E402


def _timed(f, reps: int) -> float:
    """Median wall time of f() over reps calls after one warm-up, ms."""
    import taichi as ti
    f()
    ti.sync()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        f()
        ti.sync()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def save_states(elements: int, every: int, until: int, folder: Path) -> list[Path]:
    """Pour the bed on every thread, saving a checkpoint every `every` steps up to `until`."""
    run = start_run(bed_tree(elements, 6.5e6, "f64", None))
    paths, done = [], 0
    while done < until:
        step_world(run, every)
        done += every
        path = folder / f"state_{done}.npz"
        np.savez(path, **run.world.checkpoint())
        paths.append(path)
    return paths


def profile(elements: int, threads: int, states: list[str], steps: int, repeats: int) -> list[dict]:
    """ms a step of the default path from each state on `threads` threads, and (one thread)
    the pieces."""
    import taichi as ti
    run = start_run(bed_tree(elements, 6.5e6, "f64", threads))
    w = run.world
    rows = []
    for path in states:
        data = dict(np.load(path))
        w.restore(data)

        def chunk():
            w.restore(data)
            ti.sync()
            w.step(steps)
        row = {"state": Path(path).stem, "threads": threads, "contacts": int(len(w.contacts()))}
        row.update(stepping=w.stepping, ms_per_step=_timed(chunk, repeats) / steps,
                   rebuilds_per_step=(w.rebuilds - int(data["world_rebuild_count"])) / steps)
        if threads == 1:
            w.restore(data)
            row["rebuild_ms"] = _timed(w._rebuild, 10)
            row["forces_owner_computes_ms"] = _timed(lambda: w._forces(True), 10)
            row["gather_ms"] = _timed(lambda: w._gather(1), 10)
            row["kick_drift_ms"] = _timed(w._kick_drift, 10)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=27000)
    ap.add_argument("--every", type=int, default=5000, help="steps between saved states")
    ap.add_argument("--until", type=int, default=15000, help="last saved state, steps")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--steps", type=int, default=300, help="timed steps from each state")
    ap.add_argument("--repeats", type=int, default=3, help="timed chunks from each state (median)")
    ap.add_argument("--profile", nargs="+", default=None, help=argparse.SUPPRESS)   # the child process
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "step_profile.json")
    a = ap.parse_args(argv)
    if a.profile is not None:
        profile(a.elements, a.threads[0], a.profile, a.steps, a.repeats)
        return 0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        states = [str(p) for p in save_states(a.elements, a.every, a.until, Path(tmp))]
        for threads in a.threads:
            done = subprocess.run([sys.executable, __file__, "--elements", str(a.elements), "--threads",
                                   str(threads), "--steps", str(a.steps), "--repeats", str(a.repeats),
                                   "--profile", *states], capture_output=True, text=True, check=True)
            rows += [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    for r in rows:
        extra = "".join(f", {k} {r[k]:.3f}" for k in ("rebuild_ms", "forces_owner_computes_ms", "gather_ms",
                                                       "kick_drift_ms") if k in r)
        print(f"{r['state']}, {r['threads']} thread(s) ({r['stepping']}): {r['ms_per_step']:.3f} ms a step, "
              f"{r['rebuilds_per_step']:.3f} rebuilds a step, {r['contacts']} contacts{extra}")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"elements": a.elements, "steps": a.steps, "rows": rows}, indent=2) + "\n")
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
