"""The ``liggghts`` export of a 3-D packing: the particle templates of its grain shapes for LIGGGHTS.

Each distinct clump shape (equal body-frame offsets and radii) becomes a ``clumpK.multisphere``
file, one sphere ``x y z r`` a line in the grain's body frame (principal axes, mass centre at
the origin, m), read by ``fix particletemplate/multisphere ... spheres file clumpK.multisphere``
with the grain's own mass and principal inertia (``mass``, ``inertia_tensor``, ``use_density``:
LIGGGHTS's Monte Carlo estimate of the overlapping spheres is not used); each distinct sphere a
``fix particletemplate/sphere``. ``in.templates.liggghts`` holds those fixes and a ``fix
particledistribution/discrete`` over them with the bed's mass fractions, to include before a
``fix insert/*`` (LIGGGHTS-PUBLIC 3.8 doc: fix particletemplate/multisphere, fix
particledistribution/discrete; seeds are primes above 10 000).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .final import ExportError, is_3d
from .rigid3d import clump_shapes
from .text import lines, num

FIRST_SEED = 15485863      # a prime; each fix takes the next prime up (LIGGGHTS wants primes > 10 000)
MC_TRIES = 1_000_000       # ntry: LIGGGHTS's Monte Carlo points for the template's extent and volume


def _primes(count: int, start: int = FIRST_SEED) -> list[int]:
    """The first ``count`` primes >= start (trial division)."""
    out, k = [], start
    while len(out) < count:
        if k > 1 and all(k % d for d in range(2, int(k ** 0.5) + 1)):
            out.append(k)
        k += 1
    return out


def files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """``clumpK.multisphere`` for each distinct clump shape K = 1, 2, ... and ``in.templates.liggghts``."""
    if not is_3d(final):
        raise ExportError(f"{run_dir / 'final.npz'}: the liggghts export writes the multisphere templates of a "
                          "3-D packing; this run is 2-D (export it as lammps, vtk or csv)")
    reps, index = clump_shapes(final)
    seeds = _primes(len(reps) + 1)
    mass = np.bincount(index, weights=final["cluster_mass"], minlength=len(reps))
    fraction = mass / mass.sum()
    rho = num(final["density"])
    out, fixes, clumps = [], [], 0
    for k, (c, seed) in enumerate(zip(reps, seeds), start=1):
        a, b = final["cluster_start"][c], final["cluster_end"][c]
        count = int(index.tolist().count(k - 1))
        if b - a == 1:
            fixes.append(f"# template {k}: a sphere, {count} grains of the bed\n"
                         f"fix             tpl{k} all particletemplate/sphere {seed} atom_type 1 density constant "
                         f"{rho} radius constant {num(final['element_radius'][a])}\n")
            continue
        clumps += 1
        name = f"clump{clumps}.multisphere"
        i1, i2, i3 = final["cluster_inertia"][c]
        out.append((name, f"# clump shape {clumps} of the 3-D packing of {run_dir.name}: {b - a} spheres, x y z r "
                          "(m) in the body frame (principal axes, mass centre at the origin)\n"
                    + lines([*final["element_offset"][a:b].T, final["element_radius"][a:b]])))
        fixes.append(f"# template {k}: clump shape {clumps}, {count} grains of the bed; mass {num(final['cluster_mass'][c])} kg,"
                     f" principal moments {num(i1)} {num(i2)} {num(i3)} kg m^2\n"
                     f"fix             tpl{k} all particletemplate/multisphere {seed} atom_type 1 density constant "
                     f"{rho} nspheres {b - a} ntry {MC_TRIES} spheres file {name} scale 1.0 type {clumps} "
                     f"mass {num(final['cluster_mass'][c])} inertia_tensor {num(i1)} 0.0 0.0 {num(i2)} 0.0 "
                     f"{num(i3)} use_density\n")
    names = " ".join(f"tpl{k} {num(f)}" for k, f in enumerate(fraction, start=1))
    script = (f"# LIGGGHTS particle templates of the 3-D packing of {run_dir.name} (packing workbench): "
              f"{len(reps)} distinct grain shapes, SI.\n"
              "# Include after the materials and pair style (atom_style granular) and before fix multisphere "
              "and a fix insert/* taking distributiontemplate pdd.\n"
              + "".join(fixes)
              + "# the bed's mass fraction of each template\n"
              f"fix             pdd all particledistribution/discrete {seeds[-1]} {len(reps)} {names}\n")
    return out + [("in.templates.liggghts", script)]
