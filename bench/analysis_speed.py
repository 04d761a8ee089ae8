"""Time of the packing analysis (workbench.analysis) on a 3000-ellipse bed of 9 elements each.

    .venv/bin/python bench/analysis_speed.py [--run RUN_DIR] [--area-model target|union] [--repeat 3]
                                             [--out bench/results/analysis_speed.json]

Without --run it builds the paper's grains (a = 7.5 mm, b = 2.5 mm, 9 elements,
glass) in the paper's 0.5 m box: 91 rows of 33 ellipses lying flat, each
tilted at random by up to 0.005 rad, pitched 0.1 % closer than touching so that
a grain touches the grains above, below and at either tip (z = 4; 27 000
elements; contacts found from the overlaps: this final.npz holds no contact
list, the slower path). --area-model union gives the grains the union of their
elements as outline (8x the polygon vertices of the target ellipse). Times, best of --repeat after one warm-up:
`packing_from_arrays` (outlines from the arrays), `cheap_scalars` (window,
contacts, the summary.json columns), `analyse` (everything of the issue's items
1-6), and the whole `analyze_run` report (load, analyse, write analysis.json,
profiles.csv and the PNG plots) in a temporary run folder. Wall and CPU seconds.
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

from workbench import analysis, analyze, preset, rundir
from workbench.atomic import write_npz, write_text
from workbench.shapes import make_ellipse

A_SEMI, B_SEMI, ELEMENTS, COUNT = 7.5e-3, 2.5e-3, 9, 3000
WIDTH, HEIGHT = 0.5, 0.6
TREE = {"name": "analysis_speed", "gravity": 9.81,
        "container": {"width": WIDTH, "height": HEIGHT},
        "material": {"density": 2600.0, "young": 6.5e7, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
        "grains": [{"shape": "ellipse", "count": COUNT, "semi_axes": [A_SEMI, B_SEMI], "elements": ELEMENTS}]}


def brick_bed(area_model: str = "target", seed: int = 0) -> dict:
    """final.npz's arrays for COUNT ellipses in rows on the floor of the box, a square lattice of grains."""
    rng = np.random.default_rng(seed)
    shape = make_ellipse(A_SEMI, B_SEMI, ELEMENTS, 2600.0, "spheres", area_model)
    sx, sy = 2 * A_SEMI * 0.999, 2 * B_SEMI * 0.999
    per_row = int(WIDTH // sx)
    k = np.arange(COUNT)
    row, col = k // per_row, k % per_row
    pos = np.stack([0.5 * (WIDTH - per_row * sx) + (col + 0.5) * sx, B_SEMI + row * sy], axis=1)
    ang = rng.uniform(-0.005, 0.005, COUNT)
    off = np.tile(shape.offsets, COUNT)
    ecl = np.repeat(k, ELEMENTS)
    c, s = np.cos(ang[ecl]), np.sin(ang[ecl])
    epos = pos[ecl] + np.stack([c * off, s * off], axis=1)
    start = k * ELEMENTS
    return {"cluster_position": pos, "cluster_angle": ang, "cluster_shape": np.ones(COUNT, dtype=np.int64),
            "cluster_semi_axes": np.tile([A_SEMI, B_SEMI], (COUNT, 1)), "cluster_area": np.full(COUNT, shape.area),
            "cluster_mass": np.full(COUNT, shape.mass), "cluster_start": start, "cluster_end": start + ELEMENTS,
            "element_position": epos, "element_radius": np.tile(shape.radii, COUNT), "element_cluster": ecl,
            "element_offset": np.stack([off, np.zeros_like(off)], axis=1), "element_coat": np.zeros(len(ecl)),
            "walls": np.array([[[0, 0], [0, HEIGHT]], [[WIDTH, 0], [WIDTH, HEIGHT]], [[0, 0], [WIDTH, 0]]], float),
            "container": np.array([WIDTH, HEIGHT]), "t": np.float64(0.0), "density": np.float64(2600.0)}


def best(action, repeat: int) -> dict:
    """Best wall and CPU seconds of `repeat` calls, after one warm-up call."""
    action()
    walls, cpus = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        action()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return {"wall_s": min(walls), "cpu_s": min(cpus), "wall_s_all": walls}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, help="a run folder to analyse instead of the built bed")
    parser.add_argument("--area-model", choices=("target", "union"), default="target")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "analysis_speed.json")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        run_dir.mkdir()
        if args.run is not None:
            arrays, _ = analyze.load_arrays(args.run)
            for name in ("config.resolved.yaml", "timeseries.csv", "summary.json"):
                if (args.run / name).exists():
                    write_text(run_dir / name, (args.run / name).read_text())
            source = str(args.run)
        else:
            arrays = brick_bed(args.area_model)
            rundir.write_config(run_dir / "config.resolved.yaml", preset.from_tree(TREE, "bench/analysis_speed.py"))
            source = "built: rows of the paper's ellipses (bench/analysis_speed.py)"
        write_npz(run_dir / "final.npz", **arrays)
        material, friction, _ = analyze.bed_material(run_dir)
        p = analysis.packing_from_arrays(arrays)
        results = {"bed": source, "grains": p.n_grains, "elements": p.n_elements,
                   "area_model": analysis.area_model_of(p),
                   "contacts_source": "engine" if p.contact_pairs is not None else "geometry",
                   "machine": f"{platform.machine()}, {os.cpu_count()} cores, python {sys.version.split()[0]}",
                   "repeat": args.repeat}
        results["packing_from_arrays"] = best(lambda: analysis.packing_from_arrays(arrays), args.repeat)
        results["cheap_scalars"] = best(lambda: analysis.cheap_scalars(p, friction=friction), args.repeat)
        results["analyse"] = best(lambda: analysis.analyse(p, material, friction=friction), args.repeat)
        results["analyze_run_with_plots"] = best(lambda: analyze.analyze_run(run_dir), args.repeat)
        report = analyze.analyze_run(run_dir)
        results["scalars"] = report["scalars"]
    write_text(args.out, json.dumps(rundir._clean(results), indent=2) + "\n")
    for key in ("packing_from_arrays", "cheap_scalars", "analyse", "analyze_run_with_plots"):
        print(f"{key:>24}: {results[key]['wall_s']:.3f} s wall, {results[key]['cpu_s']:.3f} s CPU (best of {args.repeat})")
    print(f"{p.n_grains} grains, {p.n_elements} elements; written to {args.out}")
    return results


if __name__ == "__main__":
    main()
