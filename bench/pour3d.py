"""A 3-D pour on the engine directly: spheres (or spheroids) from a lattice tower into a box, to rest.

Checks the 3-D engine on a dense bed against published random packings and
against its own numerics (the same pour at the default step and a quarter of
it), and times it. The bed: workbench.bed3d; the window solid fraction, exact
(measure3d.window_solid_fraction, spheres) or by the clipped unions (clusters);
coordination without rattlers (measure3d.coordination, d + 1 = 4 contacts).

    .venv/bin/python bench/pour3d.py --grains 2000 --friction 0.0 --dt-factor 1 0.25
    .venv/bin/python bench/pour3d.py --grains 2000 --friction 0.5

Published: frictionless spheres poured under gravity settle to random close
packing, phi ~ 0.64 with z = 6 (isostatic; Silbert, Ertas, Grest, Halsey & Levine,
Phys. Rev. E 65, 031304 (2002): 0.637-0.640 for mu = 0); frictional ones to
phi ~ 0.59-0.60 at mu = 0.5 (ibid., z_m ~ 4.5-5).
"""
import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fields.options import EngineOptions, default_skin  # noqa: E402
from workbench import measure3d, physics  # noqa: E402
from workbench.bed3d import LATTICE_GAP, Container3D, Grains3D, build_bed3d  # noqa: E402

DENSITY, YOUNG, POISSON, RESTITUTION = 2600.0, 6.5e6, 0.25, 0.2


def pour(grains: int, friction: float, dt_factor: float, seed: int, shape: str, max_time: float,
         threads: int) -> dict:
    import taichi as ti
    ti.init(arch=ti.cpu, default_fp=ti.f64, cpu_max_num_threads=threads, log_level=ti.WARN)
    from fields.world import World
    r = 2.0e-3
    width = 2 * r * 1.1 * math.ceil(grains ** (1.0 / 3.0))   # a tower about as many layers as grains across
    box = Container3D(kind="box", lo=(0.0, 0.0, 0.0), hi=(width, width, 10.0))
    group = (Grains3D(count=grains, shape="sphere", radius=r) if shape == "sphere" else
             Grains3D(count=grains, shape="prolate", semi_axes=(2 * r, r), elements=5))
    bed = build_bed3d([group], box, DENSITY, seed=seed)
    topo = bed.topology
    top = float(bed.position[:, 2].max()) + 4 * r
    opts = EngineOptions(precision="f64", normal="hertz", damping="tsuji", tangential="mindlin" if friction else
                         "coulomb", clip_tensile=False, max_neighbours=32 if shape == "sphere" else 96,
                         skin=default_skin(topo.element_radius), slip_velocity=1e-3, max_contact_radius=0.0,
                         serial_below=1000, stepping="auto", room=0)
    w = World(topo, bed.walls, (0.0, 0.0, 0.0, width, width, top), opts)
    # the lattice's columns jittered sideways within its gaps (a perfect tower of frictionless
    # spheres falls into straight columns), and random speeds of 0.1 m/s
    rng = np.random.default_rng(seed + 1000)
    gap = LATTICE_GAP * 2.0 * max(s.bounding_radius for s in bed.shapes)
    position = bed.position + np.concatenate([rng.uniform(-0.4 * gap, 0.4 * gap, (bed.n_clusters, 2)),
                                              np.zeros((bed.n_clusters, 1))], axis=1)
    w.set_state(position, bed.orientation, rng.normal(0.0, 0.1, (bed.n_clusters, 3)), bed.omega)
    y_eff = physics.effective_young(YOUNG, POISSON, YOUNG, POISSON)
    g_eff = physics.effective_shear(YOUNG, POISSON, YOUNG, POISSON)
    beta = physics.contact_beta(RESTITUTION, False)
    w.set_pair_params(y_eff, g_eff, beta, friction)
    for k in range(len(bed.walls)):
        w.set_wall_params(k, y_eff, g_eff, beta, friction)
    w.set_gravity(0.0, 0.0, -9.81)
    r_min = float(np.min(topo.element_radius))
    # the run layer's step rule (workbench.controls: 0.2 dt_R, within the stability limits of
    # the last chunk, damping number 0.3, spring number 0.5, rising by 25 % a chunk at most)
    rule = 0.2 * physics.rayleigh_time(r_min, DENSITY, YOUNG, POISSON)
    dt = rule
    w.prime()
    t0 = time.perf_counter()
    t, chunk, e_peak, limit = 0.0, 500, 0.0, math.inf
    while t < max_time:
        damp, spring = w.stability()
        bound = min(0.3 / damp if damp > 0 else math.inf, 0.5 / math.sqrt(spring) if spring > 0 else math.inf)
        limit = min(bound, 1.25 * limit)
        dt = dt_factor * min(rule, limit)
        w.set_dt(dt)
        w.step(chunk)
        t += chunk * dt
        e = sum(w.kinetic_energy())
        e_peak = max(e_peak, e)
        if t > 0.2 and e < 1e-7 * e_peak:
            break
    wall = time.perf_counter() - t0
    st = w.observe()
    centres, radii = st["element_position"], topo.element_radius
    z_top = float(np.max(centres[:, 2]))
    margin = 4 * r
    lo, hi = np.array([margin, margin, margin]), np.array([width - margin, width - margin, z_top - 2 * margin])
    if shape == "sphere":
        phi = measure3d.window_solid_fraction(centres, radii, lo, hi)
        pairs = measure3d.grain_contacts(centres, radii)
    else:
        phi = measure3d.window_solid_fraction_clusters(centres, radii, topo.element_cluster, lo, hi,
                                                       bed.cluster_union_volume, bed.cluster_volume)
        pairs = measure3d.grain_contacts(centres, radii, topo.element_cluster)
    inside = np.all((st["cluster_position"] > lo) & (st["cluster_position"] < hi), axis=1)
    coord = measure3d.coordination(bed.n_clusters, pairs)
    return {"grains": grains, "shape": shape, "friction": friction, "dt_factor": dt_factor, "dt": dt,
            "seed": seed, "t": t, "steps": w.steps_done, "wall_s": wall, "phi_window": phi,
            "window": [lo.tolist(), hi.tolist()], "grains_in_window": int(np.count_nonzero(inside)),
            "z": coord["z"], "z_mechanical": coord["z_mechanical"], "rattler_fraction": coord["rattler_fraction"],
            "max_overlap_ratio": st["max_overlap_ratio"], "kinetic_energy": sum(w.kinetic_energy()),
            "guarded_contact_steps": w.guarded_contact_steps, "contact_steps": w.contact_steps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=2000)
    ap.add_argument("--friction", type=float, default=0.0)
    ap.add_argument("--shape", choices=("sphere", "prolate"), default="sphere")
    ap.add_argument("--dt-factor", type=float, nargs="+", default=[1.0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-time", type=float, default=2.0, help="simulated seconds at most")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "bench/results/pour3d.json"))
    args = ap.parse_args()
    rows = []
    for f in args.dt_factor:
        row = pour(args.grains, args.friction, f, args.seed, args.shape, args.max_time, args.threads)
        print(json.dumps(row), flush=True)
        rows.append(row)
    out = Path(args.out)
    old = json.loads(out.read_text()) if out.exists() else []
    key = lambda r: (r["grains"], r["shape"], r["friction"], r["dt_factor"], r["seed"])  # noqa: E731
    merged = {key(r): r for r in old}
    merged.update({key(r): r for r in rows})
    out.write_text(json.dumps(sorted(merged.values(), key=key), indent=1) + "\n")


if __name__ == "__main__":
    main()
