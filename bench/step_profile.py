"""Where a step's time goes in the benchmark pour: ms a step at saved states along it.

Pours the 27 000-disk benchmark bed of bench/lammps_compare.py (dt = 0.2 x the Rayleigh
time, 1.5 mm skin) once, saving the engine's state every --every steps; then, for each
thread count, restores each state and times --steps steps of the default path (repeated
--repeats times from the state, the median counts), and on one thread the pieces on
their own, each a launch: the whole rebuild, the owner-computes force pass, the gather
and the kick-drift.
docs/performance.md tabulates its output.

Usage (from the repository root):

    .venv/bin/python bench/step_profile.py [--elements 27000] [--every 5000] [--until 15000]
        [--threads 1 2] [--steps 300] [--out bench/results/step_profile.json]

Each thread count runs in its own process (Taichi's thread count is fixed at ti.init).

With --spins, the threaded runs also count each thread's spins at each barrier site
(fields/threads.py's count_spins; a build of its own, so their step times are not the
plain engine's), printed per step: who waits where.

With --together, also the machine's own ceiling for two threads: one-thread processes
pinned to one CPU each (taskset), timed alone and then two at once, the same states and
steps. Where one process slows when another runs beside it (shared caches, memory
bandwidth, or two virtual CPUs on one physical core), no engine gets 2x from the second
thread: the ceiling is 2 x alone / together.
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


def _timed(f, reps: int, setup=None) -> float:
    """Median wall time of f() over reps calls after one warm-up, ms; setup() (untimed) before
    each call."""
    import taichi as ti
    times = []
    for k in range(reps + 1):
        if setup is not None:
            setup()
        ti.sync()
        t0 = time.perf_counter()
        f()
        ti.sync()
        if k > 0:
            times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def save_states(elements: int, every: int, until: int, folder: Path, shape: str = "disk") -> list[Path]:
    """Pour the bed (disks or 9-element ellipses) on every thread, saving a checkpoint every
    `every` steps up to `until`."""
    run = start_run(bed_tree(elements, 6.5e6, "f64", None, shape=shape))
    paths, done = [], 0
    while done < until:
        step_world(run, every)
        done += every
        path = folder / f"state_{done}.npz"
        np.savez(path, **run.world.checkpoint())
        paths.append(path)
    return paths


def profile(elements: int, threads: int, states: list[str], steps: int, repeats: int,
            spins: bool = False) -> list[dict]:
    """ms a step of the default path from each state on `threads` threads, and (one thread)
    the pieces; `spins`: each thread's spins a step at each barrier site too."""
    from fields.threads import SITES
    run = start_run(bed_tree(elements, 6.5e6, "f64", threads),
                    before=lambda w: setattr(w, "count_spins", spins and w.stepping == "threads"))
    w = run.world
    rows = []
    for path in states:
        data = dict(np.load(path))
        w.restore(data)
        w.barrier_spins.fill(0)

        row = {"state": Path(path).stem, "threads": threads, "contacts": int(len(w.contacts()))}
        row.update(stepping=w.stepping, ms_per_step=_timed(lambda: w.step(steps), repeats,
                                                           setup=lambda: w.restore(data)) / steps,
                   rebuilds_per_step=(w.rebuilds - int(data["world_rebuild_count"])) / steps)
        if w.count_spins:   # the _timed chunks: one warm-up and `repeats` timed
            per_step = w.barrier_spins.to_numpy() / ((repeats + 1) * steps)
            row["spins_per_step"] = {site: [round(float(v)) for v in per_step[:, k]] for k, site in enumerate(SITES)}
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
    ap.add_argument("--spins", action="store_true", help="count the threads' spins at each barrier site")
    ap.add_argument("--together", action="store_true",
                    help="also time one-thread processes pinned to a CPU each, alone and two at once")
    ap.add_argument("--profile", nargs="+", default=None, help=argparse.SUPPRESS)   # the child process
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "step_profile.json")
    a = ap.parse_args(argv)
    if a.profile is not None:
        profile(a.elements, a.threads[0], a.profile, a.steps, a.repeats, a.spins)
        return 0
    rows, pinned = [], []
    with tempfile.TemporaryDirectory() as tmp:
        states = [str(p) for p in save_states(a.elements, a.every, a.until, Path(tmp))]

        def child(threads: int, cpu: int | None = None) -> list[str]:
            cmd = [sys.executable, __file__, "--elements", str(a.elements), "--threads", str(threads),
                   "--steps", str(a.steps), "--repeats", str(a.repeats), *(["--spins"] if a.spins else []),
                   "--profile", *states]
            return (["taskset", "-c", str(cpu)] if cpu is not None else []) + cmd

        def rows_of(out: str, **extra) -> list[dict]:
            return [dict(json.loads(line), **extra) for line in out.splitlines() if line.startswith("{")]

        for threads in a.threads:
            done = subprocess.run(child(threads), capture_output=True, text=True, check=True)
            rows += rows_of(done.stdout)
        if a.together:
            for cpu in (0, 1):   # each CPU alone, then both at once
                done = subprocess.run(child(1, cpu), capture_output=True, text=True, check=True)
                pinned += rows_of(done.stdout, cpu=cpu, together=False)
            procs = [subprocess.Popen(child(1, cpu), stdout=subprocess.PIPE, text=True) for cpu in (0, 1)]
            for cpu, proc in enumerate(procs):
                pinned += rows_of(proc.communicate()[0], cpu=cpu, together=True)
                if proc.returncode != 0:
                    sys.exit(f"step_profile: the pinned child on CPU {cpu} failed")
    for r in rows:
        extra = "".join(f", {k} {r[k]:.3f}" for k in ("rebuild_ms", "forces_owner_computes_ms", "gather_ms",
                                                       "kick_drift_ms") if k in r)
        print(f"{r['state']}, {r['threads']} thread(s) ({r['stepping']}): {r['ms_per_step']:.3f} ms a step, "
              f"{r['rebuilds_per_step']:.3f} rebuilds a step, {r['contacts']} contacts{extra}")
        if "spins_per_step" in r:
            print("    spins a step, per thread: " + "; ".join(f"{site} {' / '.join(map(str, v))}"
                                                           for site, v in r["spins_per_step"].items()))
    ceiling = []
    for state in dict.fromkeys(r["state"] for r in pinned):
        alone = [r["ms_per_step"] for r in pinned if r["state"] == state and not r["together"]]
        both_ = [r["ms_per_step"] for r in pinned if r["state"] == state and r["together"]]
        ceiling.append({"state": state, "alone_ms": alone, "together_ms": both_,
                        "two_thread_ceiling": 2 * float(np.mean(alone)) / float(np.mean(both_))})
        print(f"{state}, one thread pinned: alone {' / '.join(f'{t:.3f}' for t in alone)} ms a step, "
              f"two at once {' / '.join(f'{t:.3f}' for t in both_)} ms: the machine's ceiling for "
              f"two threads {ceiling[-1]['two_thread_ceiling']:.2f}x")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"elements": a.elements, "steps": a.steps, "rows": rows, "pinned": pinned,
                                 "two_thread_ceiling": ceiling}, indent=2) + "\n")
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
