"""Step cost on a dense, packed bed: a finished run reloaded (placement: file), on each stepping path.

    .venv/bin/python bench/dense_bed.py RUN_DIR PRESET SHAPE [--steps 2000]

RUN_DIR holds a finished run's final.npz (e.g. outputs/glass/glass_ica),
PRESET the preset it ran (for the material), SHAPE disk or ellipse. Prints
ns per element-step for each of --stepping (default serial threads).
"""
import argparse

from workbench import preset
from workbench.throughput import time_steps
from workbench.session import start_taichi
from workbench.run import Run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("preset")
    ap.add_argument("shape", choices=["disk", "ellipse"])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--stepping", nargs="+", default=["serial", "threads"], choices=["serial", "threads", "launches"])
    a = ap.parse_args()
    for mode in a.stepping:
        tree = preset.read_tree(a.preset)
        tree["grains"] = [{"placement": "file", "from_run": a.run_dir, "shape": a.shape}]
        tree["protocol"] = {"kind": "pour"}
        tree["engine"] = {"stepping": mode}
        start_taichi("cpu", "f64")
        run = Run(preset.from_tree(tree, f"<dense {a.run_dir}>"), None)
        run.start()
        r = time_steps(run, a.steps)
        print(f"{a.run_dir} {mode:>8}: {run.world.m} elements, {1e9 / r['element_steps_per_s']:.1f} ns/element-step, "
              f"{r['contacts_end']} contacts", flush=True)


if __name__ == "__main__":
    main()
