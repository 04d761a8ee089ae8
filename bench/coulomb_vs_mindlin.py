"""Coulomb against Mindlin friction on one preset: wall time to packed, and step convergence.

Each (seed, factor) runs `workbench run PRESET --no-render` once with
contact.tangential=coulomb and once with mindlin, the two taking turns (this VM's
speed drifts from minute to minute), at timestep.factor 1 and each further
--factors value. Printed and written to --out: per run the simulated and wall time
to packed, the step and what set it, the packed phi and coordination z; per seed and
factor Coulomb's wall time over Mindlin's; and per law and seed phi and z at each
factor against factor 1 (PHYSICS.md: converged when phi moves by at most 0.005).

Usage (from the repository root):

    .venv/bin/python bench/coulomb_vs_mindlin.py [PRESET] [--seeds 3 4 5] [--factors 1 0.25]
        [--work /tmp/coulomb_vs_mindlin] [--out bench/results/coulomb_vs_mindlin.json]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LAWS = ("coulomb", "mindlin")


def run_one(preset: str, law: str, seed: int, factor: float, work: Path) -> dict:
    out = work / f"{law}_s{seed}_f{factor:g}"
    cmd = [str(REPO / ".venv/bin/workbench"), "run", preset, "--no-render", "--out", str(out),
           "--set", f"contact.tangential={law}", "--set", f"seed={seed}", "--set", f"timestep.factor={factor}"]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=REPO, stdout=subprocess.DEVNULL)
    process = time.perf_counter() - t0
    s = json.loads((out / "summary.json").read_text())
    ts = s["timestep"]
    return {"law": law, "seed": seed, "factor": factor, "command": " ".join(cmd[1:]),
            "packed": s["packed"], "sim_to_packed_s": s["time_to_packed_s"], "wall_to_packed_s": s["wall_to_packed_s"],
            "process_s": process, "steps": s["steps"], "dt": ts["dt"], "dt_limit": ts["limit"],
            "phi": s["packing_fraction"], "z": s["coordination"], "guarded_contact_steps": s["guarded_contact_steps"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("preset", nargs="?", default="presets/tiny_ica.yaml")
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 4, 5])
    ap.add_argument("--factors", type=float, nargs="+", default=[1.0, 0.25])
    ap.add_argument("--work", type=Path, default=Path("/tmp/coulomb_vs_mindlin"))
    ap.add_argument("--out", type=Path, default=REPO / "bench/results/coulomb_vs_mindlin.json")
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    rows = []
    print(f"{'law':8} {'seed':>4} {'factor':>6} {'packed':>6} {'t_sim s':>8} {'wall s':>7} {'dt s':>10} "
          f"{'limit':>9} {'phi':>7} {'z':>5} {'guarded':>7}")
    for factor in a.factors:
        for seed in a.seeds:
            for law in LAWS:
                r = run_one(a.preset, law, seed, factor, a.work)
                rows.append(r)
                print(f"{law:8} {seed:4d} {factor:6g} {str(r['packed']):>6} {r['sim_to_packed_s']:8.3f} "
                      f"{r['wall_to_packed_s']:7.1f} {r['dt']:10.4g} {r['dt_limit']:>9} {r['phi']:7.4f} "
                      f"{r['z']:5.2f} {r['guarded_contact_steps']:7d}", flush=True)
    get = {(r["law"], r["seed"], r["factor"]): r for r in rows}
    ratios = [{"seed": s, "factor": f,
               "wall_ratio": get["coulomb", s, f]["wall_to_packed_s"] / get["mindlin", s, f]["wall_to_packed_s"]}
              for f in a.factors for s in a.seeds]
    base = a.factors[0]
    shifts = [{"law": law, "seed": s, "factor": f,
               "dphi": get[law, s, f]["phi"] - get[law, s, base]["phi"], "dz": get[law, s, f]["z"] - get[law, s, base]["z"]}
              for law in LAWS for s in a.seeds for f in a.factors[1:]]
    print("\ncoulomb wall / mindlin wall: " + ", ".join(f"seed {r['seed']} x{r['factor']:g}: {r['wall_ratio']:.2f}"
                                                       for r in ratios))
    print(f"phi and z at each factor against x{base:g}: " + ", ".join(
        f"{r['law']} seed {r['seed']} x{r['factor']:g}: dphi {r['dphi']:+.4f} dz {r['dz']:+.2f}" for r in shifts))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"preset": a.preset, "runs": rows, "wall_ratios": ratios, "convergence": shifts},
                                indent=1) + "\n")
    print(f"written: {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
