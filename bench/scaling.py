"""Scaling: time per element-step at 3 000, 27 000 and 270 000 elements (disks and glued ellipses).

The reference bed of `workbench bench` (glass, Y = 6.5e6 Pa, 5.5 mm lattice)
with the box widened as sqrt(N) so the bed keeps its aspect ratio. Prints and
writes JSON (bench/results/scaling.json or --out), with the bytes of Taichi
fields per element.

    .venv/bin/python bench/scaling.py [--steps 1000] [--sizes 3000 27000 270000]
        [--stepping auto|serial|threads|launches]

--stepping sets engine.stepping (default auto: 3000-element beds step on one
thread, larger ones on every thread).
"""
import argparse
import json
import math
import os
import platform
from pathlib import Path

from workbench import atomic, preset
from workbench.throughput import field_bytes, reference_tree, time_steps
from workbench.session import start_taichi
from workbench.run import Run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[3000, 27000, 270000])
    ap.add_argument("--shapes", nargs="+", default=["disk", "ellipse"])
    ap.add_argument("--stepping", default="auto", choices=["auto", "serial", "threads", "launches"],
                    help="engine.stepping of every bed")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "scaling.json"))
    a = ap.parse_args()
    rows = []
    for shape in a.shapes:
        for n in a.sizes:
            width = 0.3 * math.sqrt(n / 27000)
            tree = reference_tree(shape, n, "f64", None, width=width)
            tree["engine"] = {"stepping": a.stepping}
            p = preset.from_tree(tree, f"<scaling {shape} {n}>")
            start_taichi("cpu", "f64")
            run = Run(p, None)
            run.start()
            r = time_steps(run, a.steps)
            r.update({"shape": shape, "elements": run.world.m, "box_width_m": width,
                      "ns_per_element_step": 1e9 / r["element_steps_per_s"],
                      "field_bytes_per_element": field_bytes(run.world) / run.world.m,
                      "stepping": run.world.stepping, "threads": run.world.threads})
            rows.append(r)
            print(f"{shape:>8} {run.world.m:>7} elements: {r['ns_per_element_step']:.1f} ns/element-step, "
                  f"{r['field_bytes_per_element']:.0f} B/element", flush=True)
    for shape in a.shapes:
        per = [r["ns_per_element_step"] for r in rows if r["shape"] == shape]
        print(f"{shape}: max/min time per element-step = {max(per) / min(per):.2f}")
    doc = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "command": "bench/scaling.py " +
           " ".join(f"--{k} {v}" for k, v in vars(a).items() if k != "out"), "results": rows}
    atomic.write_text(a.out, json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
