"""How fast a 3-D preset's bed steps: its first stage on the engine directly, and the wall time its run would take.

The bed is the preset's own (workbench.bed.build_bed: the lattice tower, the ICA
coats); the first stage's settings: for the protocols reading protocol.ica the
coated stage (protocol.ica.young and restitution, coats of d_c = ratio x r), for
protocol.saa's gravity variant the first gravity factor, else the material's.
The step: timestep.rayleigh_fraction x the Rayleigh time of the smallest element
at that Young's modulus, within the engine's damping (0.3) and spring (0.5)
stability numbers, as workbench.controls sets it. It steps `--steps` steps from
the tower and reports the seconds a step, ns an element-step, and the wall time
stop.max_time of simulated time would take at that rate (an upper bound where
the run ends sooner, when packed).

    .venv/bin/python bench/preset3d_rate.py spheroids_ica3d --steps 4000
    .venv/bin/python bench/preset3d_rate.py spheres_pour3d --steps 4000 --set grains.0.count=500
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
from workbench import physics, preset, schema  # noqa: E402
from workbench.bed import build_bed, coat_ratio_3d  # noqa: E402
from workbench.contact_laws import normal_law  # noqa: E402


def first_stage(p) -> dict:
    """Young's modulus, restitution, gravity factor and coat ratio of the preset's first stage."""
    m = p.material
    reads = {s.cls for s in schema.sections_read_by(p.protocol.kind)}
    young, e, k, coated = m.young, m.restitution, 1.0, False
    if type(p.protocol.ica) in reads:
        c = p.protocol.ica
        young, e, coated = (c.young if c.young is not None else m.young), c.restitution, True
    if type(p.protocol.saa) in reads and p.protocol.saa.variant == "gravity":
        k = p.protocol.saa.gravity_factor
    return {"young": young, "restitution": e, "gravity_factor": k, "coated": coated}


def rate(p, steps: int, threads: int, chunk: int) -> dict:
    import taichi as ti
    ti.init(arch=ti.cpu, default_fp=ti.f64 if p.precision == "f64" else ti.f32, cpu_max_num_threads=threads,
            log_level=ti.WARN)
    from fields.world import World
    bed = build_bed(p)
    st = first_stage(p)
    topo, m = bed.topology, p.material
    r = topo.element_radius
    ratio = coat_ratio_3d(p, float(bed.cluster_volume.sum())) if st["coated"] else 0.0
    coats = ratio * r
    multi = bool(np.any(topo.cluster_end - topo.cluster_start > 1))
    opts = EngineOptions(precision=p.precision, normal=normal_law(p.contact).kernel, damping=p.contact.damping,
                         tangential=p.contact.tangential, clip_tensile=p.contact.clip_tensile,
                         max_neighbours=p.neighbour.max_per_element or (96 if multi else 32),
                         skin=p.neighbour.skin or default_skin(r), slip_velocity=p.contact.slip_velocity,
                         max_contact_radius=float(np.max(r + coats)), serial_below=1000, stepping="auto", room=0)
    w = World(topo, bed.walls, bed.grid_bounds(2.0 * float(np.max(r + coats))), opts)
    w.set_state(bed.position, bed.orientation, bed.velocity, bed.omega)
    if ratio > 0:
        w.set_coats(coats)
    y_eff = physics.effective_young(st["young"], m.poisson, st["young"], m.poisson)
    g_eff = physics.effective_shear(st["young"], m.poisson, st["young"], m.poisson)
    beta = physics.contact_beta(st["restitution"], p.contact.clip_tensile)
    w.set_pair_params(y_eff, g_eff, beta, m.friction)
    for k in range(len(bed.walls)):
        w.set_wall_params(k, y_eff, g_eff, beta, m.friction)
    w.set_gravity(*(st["gravity_factor"] * np.asarray(p.gravity)))
    rule = p.timestep.rayleigh_fraction * physics.rayleigh_time(float(np.min(r)), m.density, st["young"],
                                                                 m.poisson)
    t0 = time.perf_counter()
    w.prime()
    t_prime = time.perf_counter() - t0
    t0, done, t, limit = time.perf_counter(), 0, 0.0, math.inf
    while done < steps:
        damp, spring = w.stability()
        bound = min(p.timestep.damping_number / damp if damp > 0 else math.inf,
                    0.5 / math.sqrt(spring) if spring > 0 else math.inf)
        limit = min(bound, 1.25 * limit)
        dt = p.timestep.factor * min(rule, limit)
        w.set_dt(dt)
        n = min(chunk, steps - done)
        w.step(n)
        done, t = done + n, t + n * dt
    wall = time.perf_counter() - t0
    per_step = wall / steps
    return {"preset": p.name, "grains": bed.n_clusters, "elements": bed.n_elements, "threads": threads,
            "coat_ratio": ratio, "dt_rule": rule, "dt_last": dt, "steps": steps, "simulated_s": t,
            "prime_s": t_prime, "wall_s": wall, "s_per_step": per_step,
            "ns_per_element_step": 1e9 * per_step / bed.n_elements,
            "wall_for_max_time_s": per_step * p.stop.max_time / dt, "max_overlap_ratio": w.max_overlap_ratio()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("preset", help="a 3-D preset file or a shipped preset's name")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a preset key")
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--chunk", type=int, default=200, help="steps between time-step updates")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", default=None, help="append the row to this JSON file")
    args = ap.parse_args()
    p = preset.load(args.preset, args.set)
    if p.dimension != 3:
        sys.exit(f"preset3d_rate: {args.preset}: dimension = {p.dimension}: this bench times 3-D presets")
    row = rate(p, args.steps, args.threads, args.chunk)
    print(json.dumps(row), flush=True)
    if args.out:
        out = Path(args.out)
        rows = json.loads(out.read_text()) if out.exists() else []
        out.write_text(json.dumps(rows + [row], indent=1) + "\n")


if __name__ == "__main__":
    main()
