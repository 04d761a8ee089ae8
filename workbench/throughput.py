"""`workbench bench`: engine throughput in element-steps per second on the reference bed.

The reference bed (issue: the engine): glass (rho = 2600 kg/m^3, nu = 0.25,
e = 0.2, mu = 0.5, Y = 6.5e6 Pa) in a 0.3 m wide open-top box, poured from a
square lattice of 5.5 mm pitch: disks of radius uniform in 1.5-2.5 mm, or
9-element glued ellipses (a = 7.5 mm, b = 2.5 mm) with the same element count.
Timed after a warm-up (JIT) from the same state; prints and writes JSON.
"""
from __future__ import annotations

import itertools
import json
import math

import numpy as np
import os
import platform
import time
from pathlib import Path

from . import atomic, preset


def reference_tree(shape: str, elements: int, precision: str, threads: int | None,
                   width: float = 0.3) -> dict:
    """The reference bed as a preset tree: `elements` elements of disks or 9-element ellipses."""
    if shape == "disk":
        count, pitch = elements, (5.5e-3, 5.5e-3)
        group = {"shape": "disk", "count": count, "radius": [1.5e-3, 2.5e-3]}
    else:
        count, pitch = max(1, elements // 9), (16.5e-3, 5.5e-3)
        group = {"shape": "ellipse", "count": count, "semi_axes": [7.5e-3, 2.5e-3], "elements": 9}
    per_row = int(width // pitch[0])
    height = (math.ceil(count / per_row) + 1) * pitch[1]
    group.update({"placement": "lattice", "spacing": list(pitch)})
    return {"name": f"bench_{shape}", "seed": 1, "precision": precision, "threads": threads,
            "container": {"width": width, "height": height},
            "material": {"density": 2600, "young": 6.5e6, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
            "contact": {"tangential": "mindlin"},
            "grains": [group], "stop": {"max_time": 10.0}, "measure": {"every": 1.0}}


def field_bytes(world) -> int:
    """Bytes held by the world's Taichi fields (elements x components x dtype size)."""
    import taichi as ti
    sizes = {ti.f64: 8, ti.f32: 4, ti.i32: 4, ti.i64: 8}
    total = 0
    for value in vars(world).values():
        if isinstance(value, ti.Field):
            comps = (getattr(value, "n", None) or 1) * (getattr(value, "m", None) or 1)
            total += int(np.prod(value.shape)) * comps * sizes[value.dtype]
    return total


def time_steps(run, steps: int, warmup: int = 50) -> dict:
    """Wall time of `steps` engine steps after `warmup` steps; element-steps per second."""
    import taichi as ti
    world = run.world
    world.step(warmup)
    ti.sync()
    r0 = world.rebuilds
    t0 = time.perf_counter()
    done = 0
    while done < steps:
        n = min(200, steps - done)
        world.step(n)
        done += n
    ti.sync()
    wall = time.perf_counter() - t0
    return {"steps": steps, "wall_s": wall, "element_steps_per_s": world.m * steps / wall,
            "us_per_step": 1e6 * wall / steps, "rebuilds": world.rebuilds - r0,
            "contacts_end": int(len(world.contacts()))}


def run_bench(elements: int, steps: int, out: Path, arch: str = "cpu", precisions=("f64", "f32"),
              shapes=("disk", "ellipse"), threads: int | None = None,
              stepping=("serial", "threads")) -> list[dict]:
    """Time every shape x precision x stepping path (engine.stepping: serial, threads, launches)."""
    from .session import start_taichi
    from .run import Run
    results = []
    for shape, prec, mode in itertools.product(shapes, precisions, stepping if arch == "cpu" else ("launches",)):
        tree = reference_tree(shape, elements, prec, threads)
        tree["engine"] = {"stepping": mode}
        p = preset.from_tree(tree, f"<bench {shape}>")
        start_taichi(arch, prec, threads)
        t0 = time.perf_counter()
        run = Run(p, None, arch=arch)
        run.start()
        setup = time.perf_counter() - t0
        r = time_steps(run, steps)
        r.update({"shape": shape, "precision": prec, "stepping": mode, "arch": arch, "elements": run.world.m,
                  "field_bytes_per_element": field_bytes(run.world) / run.world.m,
                  "clusters": run.world.n, "dt": float(run.world.dt[None]), "setup_s": setup,
                  "threads": threads or os.cpu_count()})
        results.append(r)
        print(f"{shape:>8} {prec} {mode:>8}: {r['element_steps_per_s']:.3e} element-steps/s "
              f"({r['us_per_step']:.0f} us/step, {r['elements']} elements, {r['rebuilds']} rebuilds, "
              f"set-up {setup:.1f} s)", flush=True)
    doc = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}",
           "command": f"workbench bench --elements {elements} --steps {steps}", "results": results}
    atomic.write_text(out, json.dumps(doc, indent=2) + "\n")
    print(f"written {out}")
    return results
