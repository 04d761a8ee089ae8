"""The ICA's real-stiffness finish with and without Cundall's local damping (protocol.ica.finish).

Runs a preset (default presets/glass_ica.yaml, a smaller bed: --count) by `workbench run`
for each seed and time-step factor, once as it stands and once with
protocol.ica.finish.damping (then_relax: the bed is relaxed undamped to the packed
criterion again), and writes per run: packed, time to packed (simulated and wall),
CPU time, steps, phi, coordination, the grain-grain overlaps of the packed bed
(mean and max of (r_i + r_j - l) / min(r_i, r_j), from final.npz) and the stage times.
The claim it checks: the same packed bed (phi within 0.005, the same overlaps) in less
time, at both step factors.

    .venv/bin/python bench/finish_speed.py --work /tmp/finish_speed --out bench/results/finish_speed.json
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def overlaps(final: Path) -> tuple[float, float]:
    """Mean and max over grain-grain contacts of (r_i + r_j - l) / min(r_i, r_j) in final.npz."""
    with np.load(final) as d:
        pairs, pos, r = d["contact_pairs"], d["element_position"], d["element_radius"]
    pairs = pairs[pairs[:, 1] >= 0]
    i, j = pairs[:, 0], pairs[:, 1]
    ratio = (r[i] + r[j] - np.hypot(*(pos[i] - pos[j]).T)) / np.minimum(r[i], r[j])
    return float(np.mean(ratio)), float(np.max(ratio))


def run_workbench(preset: str, sets: list[str], out: Path) -> tuple[dict, float, float]:
    """`workbench run PRESET --no-render --out OUT --set ...`: its summary.json and the packed bed's
    mean and largest grain-grain overlap per radius (`overlaps`)."""
    cmd = [str(ROOT / ".venv" / "bin" / "workbench"), "run", preset, "--no-render", "--out", str(out)]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return (json.loads((out / "summary.json").read_text()), *overlaps(out / "final.npz"))


def run_one(preset: str, sets: list[str], out: Path) -> dict:
    s, mean_ov, max_ov = run_workbench(preset, sets, out)
    return {"sets": sets, "run_dir": out.name, "packed": s["packed"], "time_to_packed_s": s["time_to_packed_s"],
            "wall_to_packed_s": s["wall_to_packed_s"], "wall_time_s": s["wall_time_s"],
            "cpu_time_s": s["cpu_time_s"], "steps": s["steps"], "phi": s["packing_fraction"],
            "coordination": s["coordination"], "mean_overlap_ratio": mean_ov, "max_overlap_ratio": max_ov,
            "release_time_s": s["release_time_s"], "stage_times_s": s["stage_times_s"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="presets/glass_ica.yaml")
    ap.add_argument("--count", type=int, default=300, help="grains.0.count")
    ap.add_argument("--seeds", type=int, nargs="+", default=[11, 12])
    ap.add_argument("--damping", type=float, default=0.3, help="protocol.ica.finish.damping of the finished runs")
    ap.add_argument("--factors", type=float, nargs="+", default=[1.0, 0.25], help="timestep.factor values")
    ap.add_argument("--work", type=Path, required=True, help="folder for the run folders")
    ap.add_argument("--out", type=Path, default=None, help="JSON results file")
    a = ap.parse_args(argv)
    rows = []
    for factor in a.factors:
        for seed in a.seeds:
            base = [f"grains.0.count={a.count}", f"seed={seed}", f"timestep.factor={factor}"]
            pair = {}
            for label, extra in (("plain", []), ("finish", [f"protocol.ica.finish.damping={a.damping}"])):
                out = a.work / f"f{factor:g}_s{seed}_{label}"
                r = run_one(a.preset, base + extra, out)
                r.update(factor=factor, seed=seed, finish=label)
                pair[label] = r
                rows.append(r)
                print(f"factor {factor:g} seed {seed} {label:>6}: packed={r['packed']} t={r['time_to_packed_s']:.4g} s "
                      f"wall={r['wall_to_packed_s']:.1f} s cpu={r['cpu_time_s']:.1f} s steps={r['steps']} "
                      f"phi={r['phi']:.4f} Z={r['coordination']:.3f} overlap mean={r['mean_overlap_ratio']:.3g} "
                      f"max={r['max_overlap_ratio']:.3g}", flush=True)
            p, f = pair["plain"], pair["finish"]
            print(f"  -> dphi = {f['phi'] - p['phi']:+.4f}, cpu x{f['cpu_time_s'] / p['cpu_time_s']:.2f}, "
                  f"steps x{f['steps'] / p['steps']:.2f}", flush=True)
    if a.out is not None:
        a.out.write_text(json.dumps({"preset": a.preset, "count": a.count, "damping": a.damping,
                                     "command": " ".join(["bench/finish_speed.py"] + (argv or sys.argv[1:])),
                                     "runs": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
