"""Seconds per 3-D frame of the offscreen renderer (workbench.render3d) at 27 000 spheres, 1280 x 720.

The bed is a 30 x 30 x 30 simple-cubic lattice of spheres of radius 1.5-2.5 mm (spacing 5 mm)
in an open box, coloured by height. Times ``Scene3D.draw`` (framing, upload, draw, readback)
per view and ``Scene3D.save`` (the same plus PNG encoding and an atomic write), after warm-up
frames.

    .venv/bin/python bench/render3d_bench.py [--elements 27000] [--frames 10] [--out bench/results/render3d.json]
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
from workbench.render3d import VIEWS, Scene3D, container_from_walls, element_colours

SPACING = 0.005       # lattice spacing, m
WARMUP = 2            # frames before timing


def lattice_bed(elements: int, seed: int = 0):
    """``elements`` spheres on a cubic lattice (side: the cube root, rounded up) and the open box's walls."""
    side = int(np.ceil(round(elements ** (1.0 / 3.0), 9)))
    index = np.arange(elements)
    position = (np.stack([index % side, index // side % side, index // (side * side)], axis=1) + 0.5) * SPACING
    radius = np.random.default_rng(seed).uniform(0.0015, 0.0025, elements)
    width = side * SPACING
    walls = np.array([[0, 0, 0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 1, 0, 0, 0], [0, width, 0, 0, -1, 0, 0, 0],
                      [0, 0, 0, 0, 0, 1, 0, 0], [0, 0, width, 0, 0, -1, 0, 0]], dtype=np.float64)
    return position, radius, walls


def seconds_per_frame(action, frames: int) -> float:
    """Mean seconds of ``action(i)`` over ``frames`` calls, after WARMUP untimed ones."""
    for i in range(WARMUP):
        action(i)
    start = time.perf_counter()
    for i in range(frames):
        action(i)
    return (time.perf_counter() - start) / frames


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--elements", type=int, default=27_000)
    parser.add_argument("--frames", type=int, default=10)
    parser.add_argument("--size", type=int, nargs=2, default=(1280, 720), metavar=("W", "H"))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "render3d.json")
    args = parser.parse_args(argv)

    ti.init(arch=ti.cpu, default_fp=ti.f64, log_level=ti.WARN)
    position, radius, walls = lattice_bed(args.elements)
    outline = container_from_walls(walls, position, radius)
    colours, _ = element_colours("height", position)
    results = {"elements": args.elements, "size": list(args.size), "frames": args.frames,
               "machine": f"{platform.machine()}, {os.cpu_count()} cores, python {sys.version.split()[0]}"}
    with Scene3D(tuple(args.size)) as scene, tempfile.TemporaryDirectory() as folder:
        for view in VIEWS:
            results[f"draw_s_{view}"] = seconds_per_frame(
                lambda i: scene.draw(position, radius, colours, outline, view), args.frames)
        results["save_s_perspective"] = seconds_per_frame(
            lambda i: scene.save(frame_path(folder, i), position, radius, colours, outline), args.frames)
    write_text(args.out, json.dumps(results, indent=2) + "\n")
    for key, value in results.items():
        print(f"{key:>20}: {value:.3f}" if isinstance(value, float) else f"{key:>20}: {value}")
    print(f"written to {args.out}")
    return results


if __name__ == "__main__":
    main()
