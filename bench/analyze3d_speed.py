"""`workbench analyze` on a 3-D final.npz, timed: a synthetic bed of N grains in a box or a cylinder.

The bed: about N grains, in whole layers, on a cubic lattice (pitch 1.25 d) each moved at random by up to 0.1 d per axis
(no overlaps), spheres of radius 1 mm, or with --clumps a fraction of prolate 5-sphere clumps
(a = 1.6 mm, b = 1 mm, random orientations) among spheres of 1.2 mm on a pitch of 3.3 mm; a floor and four side planes
(--container box) or a vertical cylinder (--container cylinder) holding the lattice. Prints the
analysis table and the timings (load, analysis, write and plot) as JSON.

    .venv/bin/python bench/analyze3d_speed.py --grains 5000 --container box
    .venv/bin/python bench/analyze3d_speed.py --grains 5000 --container cylinder --clumps 0.5 --plots
"""
import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.analyze import analyze_run  # noqa: E402
from workbench.shapes3d import make_prolate, make_sphere  # noqa: E402

RHO = 2500.0


def quat_rotate(q, v):
    w, u = q[:, :1], q[:, 1:]
    return (w * w - np.sum(u * u, 1, keepdims=True)) * v + 2 * np.sum(u * v, 1, keepdims=True) * u \
        + 2 * w * np.cross(u, v)


def write_bed(run: Path, n: int, container: str, clumps: float, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    sphere, prolate = make_sphere(1.2e-3 if clumps > 0 else 1e-3, RHO), make_prolate(1.6e-3, 1e-3, RHO, n_elements=5)
    pitch = 3.3e-3 if clumps > 0 else 2.5e-3
    side = int(math.ceil((n / 1.2) ** (1 / 3)))
    k = np.arange(side)
    sites = (np.stack(np.meshgrid(k, k, np.arange(int(math.ceil(n / side ** 2)) + 1), indexing="ij"), -1)
             .reshape(-1, 3) + 0.5) * pitch
    if container == "cylinder":
        mid = 0.5 * side * pitch
        radius = mid
        sites = sites[np.hypot(sites[:, 0] - mid, sites[:, 1] - mid) < radius - 1.7e-3]
        radius = float(np.max(np.hypot(sites[:, 0] - mid, sites[:, 1] - mid))) + 1.7e-3   # the mantle close round them
        walls = [[1.0, mid, mid, 0.0, 0.0, 0.0, 1.0, radius], [0.0, 0, 0, 0, 0, 0, 1, 0]]
    else:
        width = side * pitch
        walls = [[0.0, 0, 0, 0, 1, 0, 0, 0], [0.0, width, 0, 0, -1, 0, 0, 0], [0.0, 0, 0, 0, 0, 1, 0, 0],
                 [0.0, 0, width, 0, 0, -1, 0, 0], [0.0, 0, 0, 0, 0, 0, 1, 0]]
    layer = np.unique(sites[:, 2])
    per = np.array([np.count_nonzero(sites[:, 2] == z) for z in layer])
    sites = sites[sites[:, 2] <= layer[min(int(np.searchsorted(np.cumsum(per), n)), len(layer) - 1)]]   # whole layers
    centres = sites + rng.uniform(-0.2e-3, 0.2e-3, sites.shape)
    shapes = [prolate if rng.random() < clumps else sphere for _ in range(len(centres))]
    q = rng.normal(size=(len(centres), 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    counts = np.array([s.n_elements for s in shapes])
    end = np.cumsum(counts)
    owner = np.repeat(np.arange(len(shapes)), counts)
    offset = np.concatenate([s.offsets for s in shapes])
    run.mkdir(parents=True, exist_ok=True)
    np.savez(run / "final.npz", cluster_position=centres, cluster_orientation=q,
             cluster_velocity=np.zeros_like(centres), cluster_omega=np.zeros_like(centres),
             cluster_mass=np.array([s.mass for s in shapes]), cluster_inertia=np.array([s.inertia for s in shapes]),
             cluster_start=end - counts, cluster_end=end,
             element_position=centres[owner] + quat_rotate(q[owner], offset),
             element_radius=np.concatenate([s.radii for s in shapes]), element_cluster=owner,
             element_offset=offset, element_coat=np.zeros(int(end[-1])), walls=np.array(walls, float),
             t=np.array(0.0), density=np.array(RHO))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grains", type=int, default=2000)
    ap.add_argument("--container", choices=("box", "cylinder"), default="box")
    ap.add_argument("--clumps", type=float, default=0.0, help="fraction of prolate clumps (0 .. 1)")
    ap.add_argument("--plots", action="store_true")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        write_bed(run, a.grains, a.container, a.clumps)
        t0 = time.perf_counter()
        res = analyze_run(run, plots=a.plots)
        wall = time.perf_counter() - t0
        print(res["table"])
        print(json.dumps({"grains": res["n_grains"], "elements": res["n_elements"], "container": a.container,
                          "clumps": a.clumps, "plots": a.plots, "total_s": round(wall, 3),
                          "timing_s": {k: round(v, 3) for k, v in res["timing_s"].items()}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
