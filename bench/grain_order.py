"""Grain numbering: ns per element-step with the grains numbered in rows (as a lattice or a
random placement numbers them) against the same bed with its grains shuffled.

The reference disk bed's lattice centres (workbench.throughput.reference_tree, the box
widened as sqrt(N)), given as an explicit placement in lattice order or in a shuffled order
(seed 7), the same jitter; `--steps` steps timed after 50, on every thread, the orders taking
turns. Prints and writes JSON (bench/results/grain_order.json or --out).

    .venv/bin/python bench/grain_order.py [--sizes 27000 270000] [--steps 6000] [--rounds 2]
"""
import argparse
import json
import math
import os
import platform
from pathlib import Path

import numpy as np

from workbench import atomic, preset
from workbench.run import Run
from workbench.session import start_taichi
from workbench.throughput import reference_tree, time_steps


def ordered_tree(n: int, shuffled: bool) -> dict:
    """The reference bed of n disks with its lattice centres given explicitly, shuffled or not."""
    width = 0.3 * math.sqrt(n / 27000)
    tree = reference_tree("disk", n, "f64", None, width=width)
    g = tree["grains"][0]
    sx, sy = g.pop("spacing")
    per_row = int(width // sx)
    k = np.arange(n)
    pos = np.stack([0.5 * (width - per_row * sx) + (k % per_row + 0.5) * sx, (k // per_row + 0.5) * sy], 1)
    if shuffled:
        pos = pos[np.random.default_rng(7).permutation(n)]
    g.update({"placement": "explicit", "positions": pos.tolist(), "jitter": 0.01})
    return tree


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[27000, 270000])
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "grain_order.json"))
    a = ap.parse_args()
    rows = []
    for n in a.sizes:
        for rnd in range(a.rounds):
            for shuffled in (False, True):
                tree = ordered_tree(n, shuffled)
                start_taichi("cpu", "f64")
                run = Run(preset.from_tree(tree, f"<grain order {n}>"), None)
                run.start()
                r = time_steps(run, a.steps)
                r.update({"elements": n, "order": "shuffled" if shuffled else "rows", "round": rnd,
                          "threads": run.world.threads,
                          "ns_per_element_step": 1e9 / r["element_steps_per_s"]})
                rows.append(r)
                print(f"{n:>7} elements, {r['order']:>8}: {r['ns_per_element_step']:.2f} ns/element-step, "
                      f"{r['rebuilds']} rebuilds, {r['contacts_end']} contacts at the end", flush=True)
    doc = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "command": "bench/grain_order.py " +
           " ".join(f"--{k} {' '.join(map(str, v)) if isinstance(v, list) else v}" for k, v in vars(a).items() if k != "out"),
           "results": rows}
    atomic.write_text(a.out, json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
