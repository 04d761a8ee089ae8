"""What stop.packed.rattlers: exclude costs a 3-D measurement: the live rattler mask
(workbench.computes.live_rattlers: analysis3d.packing_from_final, analysis3d.contacts and
measure3d.rattlers on the engine's contacts) and the grains' kinetic energies
(workbench.measure.grain_kinetic_energies3d), against the measurement row itself (Meter.measure).

The bed: an FCC lattice of --cells x --cells x --layers cubic cells, 4 spheres a cell (r = 1 mm, each centre moved at random by up to 0.2 % of r, seeded, the lattice
pitch 0.2 % under touching so every neighbour overlaps), periodic along x and y on a floor under
gravity; a few time steps run so the engine holds its contacts and forces. CPU seconds
(time.process_time) of each call, the median of --repeat after one warm-up.

    .venv/bin/python bench/live_rattlers3d.py --cells 15 --layers 30 --out bench/results/live_rattlers3d.json
    (15 x 15 x 30 cells x 4 = 27 000 spheres; a small check: --cells 3 --layers 4)
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

R = 1e-3
OVERLAP = 2e-3     # the pitch this fraction under touching
JITTER = 2e-3      # each centre moved by up to this fraction of r on each axis


def lattice(cells: int, layers: int, seed: int = 1) -> tuple[np.ndarray, float]:
    """FCC centres (4 cells^2 layers), m, and the cubic cell's side a, m (x, y periods cells a)."""
    a = 2.0 * math.sqrt(2.0) * R * (1.0 - OVERLAP)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    ijk = np.stack(np.meshgrid(np.arange(cells), np.arange(cells), np.arange(layers), indexing="ij"), -1).reshape(-1, 3)
    pos = ((ijk[:, None, :] + basis[None, :, :]).reshape(-1, 3) + [0.25, 0.25, 0.0]) * a + [0, 0, R * (1.0 + 2.0 * JITTER)]
    rng = np.random.default_rng(seed)
    return pos + rng.uniform(-JITTER * R, JITTER * R, size=pos.shape), a


def tree(cells: int, layers: int) -> dict:
    pos, a = lattice(cells, layers)
    L = cells * a
    return {"name": "live_rattlers3d", "dimension": 3, "seed": 1, "gravity": 9.81,
            "container": {"shape": "box", "width": L, "depth": L, "height": (layers + 2) * a, "periodic": ["x", "y"]},
            "material": {"density": 2600, "young": 6.5e7, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
            "contact": {"damping": "tsuji", "tangential": "mindlin"},
            "grains": [{"shape": "sphere", "radius": R, "count": len(pos), "placement": "explicit",
                        "positions": pos.tolist()}],
            "protocol": {"kind": "pour"},
            "stop": {"max_time": 1e-6, "when_packed": False, "packed": {"rattlers": "exclude"}},
            "measure": {"every": 2e-7}, "timestep": {"dt": 2e-7}, "checkpoint": {"enabled": False},
            "render": {"enabled": False}}


def cpu_median(fn, repeat: int) -> tuple[float, list[float]]:
    fn()   # warm-up
    times = []
    for _ in range(repeat):
        c = time.process_time()
        fn()
        times.append(time.process_time() - c)
    return statistics.median(times), times


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=15)
    ap.add_argument("--layers", type=int, default=30)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    from workbench import preset
    from workbench.run import Run
    from workbench.session import start_taichi
    start_taichi("cpu", "f64")
    run = Run(preset.from_tree(tree(a.cells, a.layers), "<bench>"), None)
    run.run()
    meter = run.meter
    mask = meter.rattlers()
    pairs = meter.observed[1][0]
    out = {"n_spheres": int(len(mask)), "element_contacts": int(len(pairs)), "rattlers": int(mask.sum()),
           "repeat": a.repeat, "clock": "time.process_time (CPU seconds of this process), median",
           "host": platform.node(), "python": platform.python_version()}
    for name, fn in (("live_rattlers_s", meter.rattlers), ("grain_energies_s", meter.grain_energies),
                     ("measure_row_s", lambda: (meter.measure(), meter.rows.pop()))):
        med, times = cpu_median(fn, a.repeat)
        out[name], out[name + "_all"] = med, times
    out["rattlers_over_row"] = out["live_rattlers_s"] / out["measure_row_s"]
    print(json.dumps(out, indent=1))
    if a.out:
        a.out.write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
