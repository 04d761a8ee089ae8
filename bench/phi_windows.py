"""Packing fraction of finished runs in other windows than the one each run measured in.

    .venv/bin/python bench/phi_windows.py RUN_DIR [RUN_DIR ...] [--clear 0.045]

For each run (its final.npz and config.resolved.yaml), prints phi (exact, and by
the paper's rule) in the run's own window and in the widest window that stays
`--clear` metres from the side walls, the floor and the lowest point of the
free surface (the lowest grain top in the outer tenths of the width is not
used: the pile's edges slope). A 100 mm window holds ~150 of the paper's
ellipses, so its phi scatters from bed to bed; the wide window averages over
the bed.
"""
import argparse
from pathlib import Path

import numpy as np

from workbench import preset
from workbench.bed import build_bed
from workbench.measure import packing_fraction


def wide_window(position: np.ndarray, reach: np.ndarray, width: float, clear: float) -> tuple:
    """[x0, y0, w, h] clear of the side walls, the floor and the bed's free surface, m."""
    top = position[:, 1] + reach
    x = position[:, 0]
    bins = np.linspace(0.1 * width, 0.9 * width, 9)
    surface = min(top[(x >= lo) & (x < hi)].max() for lo, hi in zip(bins[:-1], bins[1:]))
    return (clear, clear, width - 2 * clear, surface - 2 * clear)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--clear", type=float, default=0.045, help="clearance from walls and surface, m")
    a = ap.parse_args()
    for run in a.runs:
        p = preset.load(run / "config.resolved.yaml")
        bed = build_bed(p)
        final = np.load(run / "final.npz")
        pos, ang = final["cluster_position"], final["cluster_angle"]
        own = p.measure.window
        wide = wide_window(pos, bed.cluster_semi_axes[:, 0], bed.container[0], a.clear)
        line = f"{run}:"
        for name, win in (("own", own), ("wide", wide)):
            if win is None:
                continue
            phi, phi_paper = packing_fraction(bed, pos, ang, tuple(win))
            line += f"  {name} {[round(v, 3) for v in win]} phi = {phi:.4f} (paper's rule {phi_paper:.4f})"
        print(line, flush=True)


if __name__ == "__main__":
    main()
