"""What stop.packed.rattlers: exclude saves on the real-glass ICA and pour: the same bed with the
packed criterion's energy ratio over every grain (`include`) and over the non-rattlers (`exclude`).

For each protocol (presets/glass_ica.yaml, presets/glass_pour.yaml; --count grains in a box
--width wide) and each mode, one `workbench run`; per run: steps and simulated seconds to packed,
phi, z and z_m (summary.json's structure), the grain-grain overlaps of the packed bed (mean and
max of (r_i + r_j - l) / min(r_i, r_j), final.npz: bench/finish_speed.overlaps), the rattler
fraction, and for `exclude` the energy left out at the packed row (summary.json's packed_rattlers).
--cost N also times the live rattler rule (workbench.computes.live_rattlers' find_contacts and
analysis.rattlers, with and without gravity's cone) on a synthetic N-disk hexagonal bed, per row.

    .venv/bin/python bench/packed_rattlers.py --work /tmp/packed_rattlers --out bench/results/packed_rattlers.json
    .venv/bin/python bench/packed_rattlers.py --count 300 --width 0.05 --cost 27000 --out ...
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from finish_speed import run_workbench  # noqa: E402  (one home for a run and its overlaps)

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

PRESETS = {"ica": "presets/glass_ica.yaml", "pour": "presets/glass_pour.yaml"}


def run_one(preset: str, sets: list[str], out: Path) -> dict:
    s, mean_ov, max_ov = run_workbench(preset, sets, out)
    st = s["structure"]
    rows = (out / "timeseries.csv").read_text().splitlines()
    return {"sets": sets, "packed": s["packed"], "time_to_packed_s": s["time_to_packed_s"], "steps": s["steps"],
            "rows": len(rows) - 1, "phi": s["packing_fraction"], "phi_bulk": st["phi_bulk"],
            "z": st["coordination"], "z_mechanical": st["z_mechanical"], "rattler_fraction": st["rattler_fraction"],
            "mean_overlap_ratio": mean_ov, "max_overlap_ratio": max_ov, "release_time_s": s["release_time_s"],
            "packed_rattlers": s.get("packed_rattlers")}


def hex_bed(n: int, seed: int = 1):
    """A hexagonal bed of about n disks (r = 1 mm, jittered), its geometric contacts with random
    normal forces (15 % of them none): a Packing with engine-like contact arrays."""
    from workbench import analysis
    rng = np.random.default_rng(seed)
    r = 1e-3
    nx = int(round(np.sqrt(n * 0.866)))
    ny = -(-n // nx)
    pos = np.array([[(2 * i + (j % 2) + 1) * r, (1 + j * np.sqrt(3)) * r] for j in range(ny) for i in range(nx)])[:n]
    pos += rng.normal(scale=2e-5, size=pos.shape)
    w, h = (2 * nx + 2) * r, 2 * ny * r
    arrays = dict(cluster_position=pos, cluster_angle=np.zeros(n), cluster_shape=np.zeros(n, np.int64),
                  cluster_semi_axes=np.full((n, 2), r), cluster_area=np.full(n, np.pi * r * r),
                  cluster_mass=np.full(n, 1e-5), cluster_start=np.arange(n), cluster_end=np.arange(n) + 1,
                  element_position=pos, element_radius=np.full(n, r * 1.0001), element_cluster=np.arange(n),
                  element_offset=np.zeros((n, 2)), container=np.array([w, h]),
                  walls=np.array([[[0, 0], [w, 0]], [[0, 0], [0, h]], [[w, 0], [w, h]]], float))
    p = analysis.packing_from_arrays(arrays)
    pairs = analysis.element_contacts(p)
    c = analysis.find_contacts(p)
    force = c.element_normal * (rng.uniform(0, 1, len(pairs)) * (rng.random(len(pairs)) > 0.15))[:, None]
    arrays.update(contact_pairs=pairs, contact_force=force, contact_point=c.element_point)
    return analysis.packing_from_arrays(arrays)


def rule_cost(n: int, repeats: int = 5) -> dict:
    """Median seconds per row of the live rule's parts on an n-disk bed (hex_bed)."""
    from workbench import analysis
    p = hex_bed(n)
    up = analysis.gravity_up([0.0, -9.81])
    times = {"find_contacts": [], "rattlers_gravity": [], "rattlers_count_only": []}
    for _ in range(repeats):
        t0 = time.perf_counter()
        c = analysis.find_contacts(p)
        lb = c.load_bearing
        t1 = time.perf_counter()
        with_g = analysis.rattlers(p.n_grains, c.grain_pairs[lb], 2, c.grain_normal[lb], up)
        t2 = time.perf_counter()
        bare = analysis.rattlers(p.n_grains, c.grain_pairs[lb], 2)
        t3 = time.perf_counter()
        for k, v in zip(times, (t1 - t0, t2 - t1, t3 - t2)):
            times[k].append(v)
    return {"grains": n, "grain_contacts": int(len(c.grain_pairs)), "rattlers_gravity": int(with_g.sum()),
            "rattlers_count_only": int(bare.sum()), **{f"{k}_s": float(np.median(v)) for k, v in times.items()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=300)
    ap.add_argument("--width", type=float, default=0.05)
    ap.add_argument("--protocols", nargs="+", default=list(PRESETS), choices=list(PRESETS))
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cost", type=int, default=0, help="also time the live rule on this many disks")
    ap.add_argument("--work", type=Path, default=Path("/tmp/packed_rattlers"))
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    base = [f"grains.0.count={a.count}", f"container.width={a.width}", f"threads={a.threads}",
            "checkpoint.enabled=false"]
    result = {"count": a.count, "width": a.width, "runs": {}}
    for proto in a.protocols:
        for mode in ("include", "exclude"):
            name = f"{proto}_{mode}"
            result["runs"][name] = run_one(PRESETS[proto], base + [f"stop.packed.rattlers={mode}"], a.work / name)
            print(name, json.dumps({k: v for k, v in result["runs"][name].items() if k != "packed_rattlers"}),
                  flush=True)
    if a.cost:
        result["rule_cost"] = rule_cost(a.cost)
        print("rule_cost", json.dumps(result["rule_cost"]))
    if a.out is not None:
        a.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
