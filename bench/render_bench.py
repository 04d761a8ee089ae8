"""Frames per second of the offscreen renderer at 27 000 elements, 1280 x 720.

A 0.3 m wide open box holds disks of radius 1.5-2.5 mm on a 5 mm square lattice (60 per row),
each with an imaginary coat of 3 % of its radius, coloured by cluster; a 2000-sample history
feeds the inset. Times ``Renderer.image()`` (draw, readback, text) and ``Renderer.save()``
(the same plus PNG encoding and an atomic write), after warm-up frames that compile the kernels.

    .venv/bin/python bench/render_bench.py [--elements 27000] [--frames 30] [--out bench/results/render.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import taichi as ti

from workbench.atomic import write_text
from workbench.movie import frame_path
from workbench.render import Renderer
from workbench.snapshot import Snapshot

WIDTH = 0.3           # box width, m
SPACING = 0.005       # lattice spacing, m
WARMUP = 3            # frames before timing (kernel compilation, first-frame set-up)


def lattice_snapshot(elements: int, seed: int = 0) -> Snapshot:
    """``elements`` coated disks on a square lattice filling a 0.3 m wide box from the floor."""
    rng = np.random.default_rng(seed)
    per_row = int(round(WIDTH / SPACING))
    index = np.arange(elements)
    position = np.stack([(index % per_row + 0.5) * SPACING, (index // per_row + 0.5) * SPACING], axis=1)
    radius = rng.uniform(0.0015, 0.0025, elements)
    height = 1.2 * (elements // per_row + 1) * SPACING
    t = np.linspace(0.0, 10.0, 2000)
    history = {"t": t, "packing_fraction": 0.55 + 0.25 * (1 - np.exp(-t / 3)), "e_star": np.exp(-t)}
    return Snapshot(
        t=10.0, stage="coated", gravity_factor=1.0, element_position=position, element_radius=radius,
        element_coat=0.03 * radius, element_cluster=index, cluster_position=position,
        cluster_angle=np.zeros(elements), cluster_velocity=rng.normal(0.0, 0.05, (elements, 2)),
        cluster_omega=np.zeros(elements), cluster_contacts=rng.integers(0, 6, elements),
        walls=np.array([[[0, 0], [WIDTH, 0]], [[0, 0], [0, height]], [[WIDTH, 0], [WIDTH, height]]], float),
        container=(WIDTH, height), window=(0.1, 0.05, 0.1, 0.1), packing_fraction=0.78, e_star=4.5e-5,
        history=history)


def frames_per_second(action, frames: int) -> float:
    """Calls of ``action(i)`` per second over ``frames`` calls, after WARMUP untimed ones."""
    for i in range(WARMUP):
        action(i)
    start = time.perf_counter()
    for i in range(frames):
        action(i)
    return frames / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--elements", type=int, default=27_000)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--size", type=int, nargs=2, default=(1280, 720), metavar=("W", "H"))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "render.json")
    args = parser.parse_args(argv)

    ti.init(arch=ti.cpu, default_fp=ti.f64, log_level=ti.WARN)
    snapshot = lattice_snapshot(args.elements)
    results = {"elements": args.elements, "size": list(args.size), "frames": args.frames,
               "machine": f"{platform.machine()}, {os.cpu_count()} cores, python {sys.version.split()[0]}"}
    with Renderer(size=tuple(args.size)) as renderer, tempfile.TemporaryDirectory() as folder:
        for mode in ("cluster", "speed"):
            renderer.color_mode = mode
            results[f"image_fps_{mode}"] = frames_per_second(lambda i: renderer.image(snapshot), args.frames)
        renderer.color_mode = "cluster"
        results["save_fps"] = frames_per_second(lambda i: renderer.save(snapshot, frame_path(folder, i)),
                                                args.frames)
    write_text(args.out, json.dumps(results, indent=2) + "\n")
    for key, value in results.items():
        print(f"{key:>20}: {value:.1f}" if isinstance(value, float) else f"{key:>20}: {value}")
    print(f"written to {args.out}")
    return results


if __name__ == "__main__":
    main()
