"""Rolling resistance in a 3-D pour: the packed solid fraction, coordination and step cost against mu_r.

Runs the shipped presets/spheres_pour3d.yaml (or --preset) through `workbench run`, once per
rolling resistance coefficient (contact.rolling: {model: cdt, friction: mu_r}; 0: off), and
prints one row each: mu_r, packed or not, the solid fraction phi, the mean coordination, steps,
the wall time and the wall time per step (the couple's cost against mu_r = 0, the same bed).
Rolling resistance lowers phi and z of a frictional bed (looser, more arched packings; e.g.
Zhou, Wright, Yang, Xu & Yu, Physica A 269 (1999) 536, for the angle of repose).

    .venv/bin/python bench/rolling_pour3d.py                          # 3000 spheres: mu_r 0, 0.05, 0.1, 0.2
    .venv/bin/python bench/rolling_pour3d.py --grains 100 --width 0.03 --max-time 0.3 --mu-r 0 0.2

Writes each run to OUT/mu_r_<value> (default outputs/rolling_pour3d) and the table to OUT/rolling.json.
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_one(args, mu_r: float, out: Path) -> dict:
    sets = []
    if args.grains is not None:
        sets.append(f"grains.0.count={args.grains}")
    if args.width is not None:
        sets += [f"container.width={args.width}", f"container.depth={args.width}"]
    if args.max_time is not None:
        sets.append(f"stop.max_time={args.max_time}")
    if mu_r > 0.0:
        sets += ["contact.rolling.model=cdt", f"contact.rolling.friction={mu_r}"]
    cmd = [str(ROOT / ".venv" / "bin" / "workbench"), "run", args.preset, "--out", str(out), "--no-render"]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    summary = json.loads((out / "summary.json").read_text())
    return {"mu_r": mu_r, "packed": summary["packed"], "phi": summary["packing_fraction"],
            "coordination": summary["coordination"], "steps": summary["steps"],
            "wall_s": summary["wall_time_s"], "wall_us_per_step": 1e6 * summary["wall_time_s"] / summary["steps"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="presets/spheres_pour3d.yaml")
    ap.add_argument("--mu-r", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2])
    ap.add_argument("--grains", type=int, default=None, help="grains.0.count (default: the preset's)")
    ap.add_argument("--width", type=float, default=None, help="container width and depth, m (default: the preset's)")
    ap.add_argument("--max-time", type=float, default=None, help="stop.max_time, s (default: the preset's)")
    ap.add_argument("--out", default="outputs/rolling_pour3d")
    args = ap.parse_args()
    out = ROOT / args.out
    rows = []
    print(f"{'mu_r':>6} {'packed':>6} {'phi':>7} {'z':>5} {'steps':>8} {'wall s':>8} {'us/step':>8}")
    for mu_r in args.mu_r:
        row = run_one(args, mu_r, out / f"mu_r_{mu_r:g}")
        rows.append(row)
        print(f"{mu_r:6.3g} {str(row['packed']):>6} {row['phi']:7.4f} {row['coordination']:5.2f} {row['steps']:8d} "
              f"{row['wall_s']:8.1f} {row['wall_us_per_step']:8.1f}", flush=True)
    (out / "rolling.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
