"""Whole pours through `workbench run` on a GPU backend and on the CPU, side by side.

    python bench/gpu_pours.py [--pour 27000:15000 ...] [--shape disk|ellipse]
        [--runs cuda:f64 cuda:f32 cpu:f64] [--threads N] [--repeats 2] [--out FILE]

The benchmark bed of `bench/lammps_compare.py --pour` (glass disks, r uniform in
1.5-2.5 mm, Y = 6.5e6 Pa, e = 0.2, mu = 0.5, Mindlin, 5.5 mm lattice, dt = 0.2 x
the smallest element's Rayleigh time, that radius as the skin), poured from the
lattice for the same steps by every configuration ARCH:PRECISION. Each first
runs once untimed (Taichi compiles and caches the kernels of a new bed), then
`repeats` rounds with the configurations interleaved, so a drift of the machine
falls on all alike. Each try is a whole process, start-up included, as a user
runs it. Prints a Markdown table and writes JSON (default
outputs/gpu_pours.json): median and best wall time, the stepping path, packed
phi, contact-steps and rebuilds of each configuration. No LAMMPS needed: this is
the check bench/gpu_check.sh runs on a machine with an NVIDIA GPU.
"""
import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

from lammps_compare import BENCH_YOUNG, pour_tree, wall_summary, workbench_pour

from workbench.atomic import write_text

REPO = Path(__file__).resolve().parents[1]


def gpu_name() -> str | None:
    """The NVIDIA GPU's name from nvidia-smi, or None where there is none."""
    if shutil.which("nvidia-smi") is None:
        return None
    r = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version", "--format=csv,noheader"],
                       capture_output=True, text=True)
    return (r.stdout.strip() or None) if r.returncode == 0 else None


def parse_pour(text: str) -> tuple[int, int]:
    try:
        elements, steps = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--pour {text!r}: give ELEMENTS:STEPS, e.g. 27000:15000") from None
    return elements, steps


def parse_run(text: str) -> tuple[str, str]:
    arch, _, precision = text.partition(":")
    if arch not in ("cpu", "cuda", "vulkan") or precision not in ("f64", "f32"):
        raise argparse.ArgumentTypeError(f"--runs {text!r}: give ARCH:PRECISION, ARCH one of cpu, cuda, "
                                         f"vulkan and PRECISION f64 or f32 (vulkan: f32 only)")
    return arch, precision


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pour", type=parse_pour, nargs="+", default=[(27000, 15000)], metavar="ELEMENTS:STEPS")
    ap.add_argument("--shape", choices=["disk", "ellipse"], default="disk")
    ap.add_argument("--runs", type=parse_run, nargs="+", default=[("cuda", "f64"), ("cuda", "f32"), ("cpu", "f64")],
                    metavar="ARCH:PRECISION")
    ap.add_argument("--threads", type=int, default=None, help="CPU threads of the cpu runs (default: all)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--work", default=str(REPO / "outputs" / "gpu_pours"))
    ap.add_argument("--out", default=str(REPO / "outputs" / "gpu_pours.json"))
    a = ap.parse_args()
    work = Path(a.work)
    machine = {"gpu": gpu_name(), "cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
               "python": platform.python_version()}
    print(f"machine: {machine}", flush=True)
    results = []
    for elements, steps in a.pour:
        rows = [{"arch": arch, "precision": precision, "tries": [],
                 "bed": pour_tree(elements, steps, BENCH_YOUNG, precision, a.shape)} for arch, precision in a.runs]
        name = f"pour_{a.shape}_{elements}"
        for r in rows:   # the untimed first run: compiles and caches this bed's kernels
            cold = workbench_pour(r["bed"], work / name / f"{r['arch']}_{r['precision']}_warm_up",
                                  a.threads, False, r["arch"])
            r["warm_up_wall_s"] = cold["process_wall_s"]
            print(f"  {name} {r['arch']} {r['precision']}: warm-up {cold['process_wall_s']:.2f} s "
                  f"({cold['stepping']})", flush=True)
        for k in range(a.repeats):
            for r in rows:
                t = workbench_pour(r["bed"], work / name / f"{r['arch']}_{r['precision']}_{k}", a.threads, False, r["arch"])
                r["tries"].append(t)
                print(f"  {name} {r['arch']} {r['precision']} round {k + 1}: {t['process_wall_s']:.2f} s "
                      f"(run {t['run_wall_s']:.2f} s, phi {t['packing_fraction']:.5f})", flush=True)
        for r in rows:
            last = r["tries"][-1]
            r.update(**wall_summary(r["tries"]), stepping=last["stepping"],
                     packing_fraction=last["packing_fraction"], contact_steps=last["contact_steps"],
                     neighbour_rebuilds=last["neighbour_rebuilds"], steps=last["steps"], dt=r["bed"]["timestep"]["dt"])
            del r["bed"]
        results.append({"shape": a.shape, "elements": elements, "steps": steps, "rows": rows})
    write_text(Path(a.out), json.dumps({"machine": machine, "pours": results}, indent=1))
    print(f"\nmachine: {machine['gpu'] or 'no NVIDIA GPU'}; {machine['cpu_count']} CPUs")
    print("| bed | backend | stepping | median wall s | best | phi | contact-steps | rebuilds |")
    print("|---|---|---|---|---|---|---|---|")
    for p in results:
        for r in p["rows"]:
            print(f"| {p['elements']} {p['shape']}s, {p['steps']} steps | {r['arch']} {r['precision']} | {r['stepping']} | "
                  f"{r['median_wall_s']:.2f} | {r['best_wall_s']:.2f} | {r['packing_fraction']:.5f} | "
                  f"{r['contact_steps']} | {r['neighbour_rebuilds']} |")
    print(f"written: {a.out}")


if __name__ == "__main__":
    main()
