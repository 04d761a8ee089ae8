"""The example pictures of a 3-D bed: a perspective view coloured by grain and a cut-away
coloured by height, written as docs/images/bed3d_perspective.png and bed3d_cutaway.png.

The bed is a run's packed bed (`--final RUN/final.npz`, a 3-D run's), or else
workbench.bed3d's lattice tower of 500 spheres (radius 1.5-2.5 mm), 100 prolate spheroids
(semi-axes 3.5 x 1.5 mm, 5 spheres) and 64 oblate spheroids (3 x 1.2 mm) in an open 60 x 60 mm
box (or a cylinder of radius 32 mm), as a run starts it (seed 0), each grain at a random
orientation. The README's pictures: `sh docs/images.sh`.

    .venv/bin/python bench/render3d_examples.py [--final RUN/final.npz] [--out docs/images] [--size 640 480]
                                                [--container box|cylinder]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import taichi as ti

from workbench.atomic import write_bytes
from workbench.bed3d import Container3D, Grains3D, build_bed3d
from workbench.render import png_bytes
from workbench.render3d import Scene3D, container_from_walls, element_colours

DENSITY = 2600.0             # kg/m^3
PNG_COMPRESSION = 9          # the docs' copies: smallest files


def example_bed(container: str):
    """The example bed (workbench.bed3d.Bed3D) in a box or a cylinder."""
    groups = [Grains3D(500, "sphere", radius=[1.5e-3, 2.5e-3]),
              Grains3D(100, "prolate", semi_axes=(3.5e-3, 1.5e-3), elements=5),
              Grains3D(64, "oblate", semi_axes=(3.0e-3, 1.2e-3), rings=2)]
    shape = Container3D("box", lo=(0.0, 0.0, 0.0), hi=(0.06, 0.06, 0.2)) if container == "box" else \
        Container3D("cylinder", radius=0.032, height=0.2)
    return build_bed3d(groups, shape, DENSITY, seed=0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images"), help="folder of the PNGs")
    parser.add_argument("--size", type=int, nargs=2, default=(640, 480), metavar=("W", "H"), help="pixels")
    parser.add_argument("--container", choices=("box", "cylinder"), default="box")
    parser.add_argument("--final", type=Path, help="a 3-D run's final.npz: draw its packed bed")
    args = parser.parse_args(argv)
    ti.init(arch=ti.cpu, log_level=ti.WARN)
    if args.final is not None:
        with np.load(args.final) as f:
            position, radius = f["element_position"], f["element_radius"]
            walls, owner = f["walls"], f["element_cluster"]
    else:
        bed = example_bed(args.container)
        position, radius = bed.element_positions(), bed.topology.element_radius
        walls, owner = bed.walls, bed.topology.element_cluster
    outline = container_from_walls(walls, position, radius)
    by_grain, _ = element_colours("cluster", position, owner)
    z_range = (outline.lo[2], outline.hi[2]) if args.final is None else \
        (float(position[:, 2].min()), float(position[:, 2].max()))   # (a packed bed: its own height)
    by_height, _ = element_colours("height", position, z_range=z_range)
    with Scene3D(tuple(args.size)) as scene:
        for view, colours in (("perspective", by_grain), ("cutaway", by_height)):
            image = scene.draw(position, radius, colours, outline, view)
            path = write_bytes(args.out / f"bed3d_{view}.png", png_bytes(image, PNG_COMPRESSION))
            print(f"{path}: {path.stat().st_size / 1024:.0f} kB, {int(owner.max()) + 1} grains, {len(radius)} spheres")
    return 0


if __name__ == "__main__":
    sys.exit(main())
