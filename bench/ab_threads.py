"""Two builds of the engine side by side in one process: ms a step from saved states.

This VM's speed drifts by up to 2x within minutes, so engine variants timed in processes
run one after the other tell little. Here two worlds of the same 27 000-disk benchmark bed
(bench/lammps_compare.py) differ only in build switches (the threads' in fields/threads.py:
`split_barrier`, `count_spins`, `lag_thread`; the lists' in fields/grid.py:
`in_place_lists`, on every path, so also with --threads 1, the serial step), and take turns
on each saved state, `--steps` steps a turn, `--rounds` turns each (the first untimed); the
medians and their ratio are printed and written to --out.

Usage (from the repository root):

    .venv/bin/python bench/ab_threads.py --b split_barrier=0 [--a ...] [--elements 27000] [--threads 2]
        [--shape disk] [--every 5000] [--until 15000] [--steps 300] [--rounds 8]
        [--out bench/results/ab_threads.json]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from lammps_compare import bed_tree, start_run  # noqa: E402
from step_profile import save_states  # noqa: E402

SWITCHES = {"split_barrier": lambda v: bool(int(v)), "count_spins": lambda v: bool(int(v)),
            "lag_thread": int, "in_place_lists": lambda v: bool(int(v)), "list_slack": int}
THREADS_ONLY = ("split_barrier", "count_spins", "lag_thread")   # the rest apply to every path


def _switches(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = SWITCHES[key](value)
        except (KeyError, ValueError):
            sys.exit(f"ab_threads: '{item}': expected NAME=INTEGER with NAME one of {', '.join(SWITCHES)} "
                     "(split_barrier, count_spins and in_place_lists: 0 or 1; lag_thread: a thread, -1 "
                     "for none; list_slack: spare slots an element)")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--a", nargs="*", default=[], help="build A's switches, NAME=VALUE (default: as committed)")
    ap.add_argument("--b", nargs="*", default=[], help="build B's switches, NAME=VALUE")
    ap.add_argument("--elements", type=int, default=27000)
    ap.add_argument("--shape", choices=["disk", "ellipse"], default="disk",
                    help="the bed's grains: disks or 9-element ellipses (--elements counts elements)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--every", type=int, default=5000, help="steps between saved states")
    ap.add_argument("--until", type=int, default=15000, help="last saved state, steps")
    ap.add_argument("--steps", type=int, default=300, help="steps a turn")
    ap.add_argument("--rounds", type=int, default=8, help="turns of each build a state (the first untimed)")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "ab_threads.json")
    a = ap.parse_args(argv)
    builds = {"A": _switches(a.a), "B": _switches(a.b)}
    import taichi as ti
    from workbench import preset
    from workbench.run import Run
    with tempfile.TemporaryDirectory() as tmp:
        states = save_states(a.elements, a.every, a.until, Path(tmp), a.shape)
        tree = bed_tree(a.elements, 6.5e6, "f64", a.threads, shape=a.shape)
        def switch(name: str):
            """Set build `name`'s switches on its world before its start compiles the kernels."""
            def before(w) -> None:
                if w.stepping != "threads" and any(key in THREADS_ONLY for key in builds[name]):
                    sys.exit(f"ab_threads: build {name} steps by {w.stepping}, not threads (threads = {a.threads})")
                for key, value in builds[name].items():
                    setattr(w, key, value)
            return before

        worlds = {"A": start_run(tree, before=switch("A")).world}   # (starts Taichi; B's world shares it)
        second = Run(preset.from_tree(tree, "<ab_threads B>"), None, arch="cpu")
        switch("B")(second.world)
        second.start()
        worlds["B"] = second.world
        for w in worlds.values():
            w.pin_workers()
        rows = []
        for path in states:
            data = dict(np.load(path))
            times = {"A": [], "B": []}
            built = {"A": 0, "B": 0}                                      # rebuilds in the turns,
            relaid0 = {name: w.relayouts for name, w in worlds.items()}   # and re-layouts among them
            for k in range(a.rounds):
                for name, w in worlds.items():
                    w.restore(data)
                    r0 = w.rebuilds
                    ti.sync()
                    t0 = time.perf_counter()
                    w.step(a.steps)
                    ti.sync()
                    if k > 0:
                        times[name].append(1e3 * (time.perf_counter() - t0) / a.steps)
                    built[name] += w.rebuilds - r0
            med = {name: float(np.median(t)) for name, t in times.items()}
            relaid = {name: [w.relayouts - relaid0[name], built[name]] for name, w in worlds.items()}
            rows.append({"state": path.stem, "ms_per_step": times, "median_ms": med, "b_over_a": med["B"] / med["A"],
                         "relayouts_of_rebuilds": relaid})
            print(f"{path.stem}: A {med['A']:.3f} ms a step, B {med['B']:.3f} (B / A {med['B'] / med['A']:.3f}; "
                  f"A {' '.join(f'{t:.2f}' for t in times['A'])}; B {' '.join(f'{t:.2f}' for t in times['B'])}; "
                  f"re-layouts of rebuilds A {relaid['A'][0]}/{relaid['A'][1]}, B {relaid['B'][0]}/{relaid['B'][1]})",
                  flush=True)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"elements": a.elements, "shape": a.shape, "threads": a.threads, "steps": a.steps, "builds": builds,
                                 "rows": rows}, indent=2) + "\n")
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
