"""The ``lammps`` export of a 3-D packing: ``packing.data``, ``packing.rigid`` and ``in.packing.lammps``.

The 2-D export's conventions (workbench.exports.lammps, where the LAMMPS 29 Sep 2021 facts
relied on are stated) in 3-D: one atom per element (atom_style sphere: id type diameter
density x y z), molecule ID = grain + 1 in a ``fix property/atom mol`` section, each grain
of several elements (a clump) one body of ``fix rigid/small molecule`` with its own mass,
centre, world-frame inertia tensor R diag(I1, I2, I3) R^T, velocity and angular momentum
(``packing.rigid``), and the run's contact laws (workbench.laws via lammps_laws). Gravity is
along -z. Along a periodic axis each grain comes out whole: its atoms about its centre (past the
box's side where it crosses the seam; read_data maps them in and keeps the periods in their image
flags) and its body's centre in the box with the image flags that take it back to the grain's.
The walls (wall rows: planes, cylinders) become fix wall/gran: an axis-aligned
plane ``xplane``/``yplane``/``zplane``, a cylinder about the z axis ``zcylinder``, and any other
plane or axis-aligned cylinder ``fix wall/gran/region`` on a ``region plane`` or ``region
cylinder`` (LAMMPS's zcylinder is centred on x = y = 0); a cylinder about a tilted axis is only
noted in the script. A hopper's cone (kind 2, about an axis along +-x, y or z) is ``fix
wall/gran/region`` on a ``region cone`` from its outlet to the top of the box (its end faces
open, so only the mantle is a wall; LAMMPS skips the grains outside the region, those run out
below the outlet); a cone about a tilted axis is only noted.
"""
from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .lammps import (TYPE_RIGID, TYPE_SINGLE, comm_line, gravity_magnitude, motion_section, pair_section,
                     rigid_infile, rigid_mask, run_laws, run_section, settings_section, sphere_atoms)
from .rigid3d import AXIS_TOLERANCE, angular_momentum, centre_images, element_velocity, periods, tensor_components, \
    wall_bounds, whole_elements, world_inertia
from .text import lines, num


def lammps_box3d(final: dict) -> np.ndarray:
    """(3, 2) box bounds, m: the container the wall rows bound (rigid3d.wall_bounds) and every
    element, widened by the largest element radius r_max on every side; a periodic axis (final's
    period) spans its period [0, L] exactly (read_data maps the elements beyond it back in)."""
    pos, r = final["element_position"], final["element_radius"]
    margin = float(r.max())
    walls = wall_bounds(final["walls"])
    lo = np.fmin(walls[:, 0], (pos - r[:, None]).min(axis=0)) - margin
    hi = np.fmax(walls[:, 1], (pos + r[:, None]).max(axis=0)) + margin
    period = periods(final)
    lo, hi = np.where(period > 0, 0.0, lo), np.where(period > 0, period, hi)
    return np.column_stack([lo, hi])


def boundary_line3d(final: dict) -> str:
    """The boundary command: p along a periodic axis, else f; z fixed below and shrink-wrapped above."""
    x, y = ("p" if L > 0 else "f" for L in periods(final)[:2])
    what = "x, y periodic where the box wraps (container.periodic); open top" if "p" in (x, y) else \
        "open top: the upper z bound follows the grains"
    return f"boundary        {x} {y} fm          # {what}\n"


def _periodic_axes(final: dict) -> str:
    """The periodic axes' names ("x", "x and y"), or "" where every side is walled."""
    return " and ".join(a for a, L in zip("xyz", periods(final)) if L > 0)


def _data_file(final: dict, run_dir: Path) -> str:
    """packing.data: one atom per element, atom_style sphere plus a Molecules section. Along a periodic
    axis a grain's elements are written in one piece about its centre (rigid3d.whole_elements), past
    the box's side where it crosses the seam: LAMMPS builds a rigid body from its atoms' unwrapped
    coordinates (x + image L), and read_data maps an atom beyond a periodic side into the box and
    counts the periods in its image flag (LAMMPS 29 Sep 2021: read_data), so each body is whole."""
    m, n = final["element_radius"].size, final["cluster_mass"].size
    owner = final["element_cluster"]
    coat = float(final["element_coat"].max())
    ids = np.arange(1, m + 1)
    periodic = _periodic_axes(final)
    return (f"LAMMPS data file: 3-D packing of {run_dir.name}, t = {num(final['t'])} s, {n} grains, "
            f"{m} elements (packing workbench)\n"
            "# SI units, 3-D.  Read it as in.packing.lammps does:\n"
            "#   atom_style sphere / atom_modify map array / fix mol all property/atom mol ghost yes\n"
            "#   read_data packing.data fix mol NULL Molecules\n"
            "# One atom per element; diameter = 2 x the element's real radius"
            + (f" (imaginary coats, up to {num(coat)} m, left out)" if coat > 0 else "") + ".\n"
            f"# Type {TYPE_SINGLE}: one-element grains (spheres), free spheres.\n"
            f"# Type {TYPE_RIGID}: elements of multi-element grains (clumps), one rigid body per molecule "
            "(packing.rigid).\n"
            "# Molecule ID = grain index + 1.  Density column: m_grain / sum(4/3 pi r_i^3) over the grain's "
            "elements,\n#   so a grain's atoms sum to its mass (material density "
            f"{num(final['density'])} kg/m^3).\n"
            "# Velocities: each element's, as a point of its rigid grain; angular velocity its grain's "
            "(world frame).\n"
            + (f"# Periodic along {periodic}: each grain's elements in one piece about its centre, "
               "past the box's side where it crosses the seam;\n#   read_data maps them into the box and keeps "
               "the periods in their image flags.\n" if periodic else "")
            + sphere_atoms(final, lammps_box3d(final), whole_elements(final), element_velocity(final),
                           final["cluster_omega"][owner])
            + "\nMolecules\n\n" + lines([ids, owner + 1]))


def rigid_file3d(final: dict, run_dir: Path) -> str:
    """packing.rigid: the fix rigid/small ``infile`` of every clump: its mass, mass centre (in the box,
    with the image flags that take it to the grain's centre, the frame of its atoms' unwrapped
    coordinates in packing.data: rigid3d.centre_images), inertia tensor in the world frame, velocity
    and angular momentum I_world omega."""
    rigid = rigid_mask(final)
    centre, image = centre_images(final)
    periodic = _periodic_axes(final)
    return rigid_infile(
        f"the 3-D packing of {run_dir.name}",
        "# The inertia tensor is R diag(I1, I2, I3) R^T: the grain's principal moments turned by its "
        "orientation.\n"
        + (f"# Periodic along {periodic}: xcm ycm zcm in the box; xcm + ixcm L (and so on) is the grain's "
           "centre, about which packing.data holds its elements.\n" if periodic else ""),
        final, rigid, centre[rigid], tensor_components(world_inertia(final)[rigid]),
        final["cluster_velocity"][rigid], angular_momentum(final)[rigid], image[rigid])


def system_section3d(final: dict) -> str:
    """Reading packing.data: 3-D, SI, spheres with molecule IDs; x and y fixed (periodic where the box
    wraps), z shrink-wrapped above (the open top follows the grains). Where there are clumps the ghost
    cutoff covers a whole one (twice its bounding radius plus the neighbour skin, the smallest element
    radius)."""
    rigid = rigid_mask(final)
    reach = None
    if np.any(rigid):
        owner = final["element_cluster"]
        extent = np.linalg.norm(final["element_offset"], axis=1) + final["element_radius"]
        reach = 2.0 * float(np.max(extent[rigid[owner]])) + float(final["element_radius"].min())
    return ("units           si\n"
            "dimension       3\n"
            "atom_style      sphere\n"
            "atom_modify     map array       # fix rigid/small needs an atom map\n"
            + boundary_line3d(final)
            + comm_line(reach)
            + "fix             mol all property/atom mol ghost yes\n"
            "read_data       packing.data fix mol NULL Molecules\n")


def wall_fixes(walls: np.ndarray, args: str, box: np.ndarray | None = None) -> str:
    """One fix wall/gran per wall row (``args``: the wall law's, LammpsLaw.args), or a comment for a
    cylinder or cone whose axis is not along x, y or z (no LAMMPS wall takes it). A cone needs the
    box ((3, 2) bounds, m, lammps_box3d): its region runs from the outlet to the box's far side."""
    text = ""
    for i, row in enumerate(walls):
        kind, px, py, pz, ux, uy, uz, radius = row[:8]
        if kind == 2:
            text += _cone_fix(i, row, args, box)
            continue
        p, u = np.array([px, py, pz]), np.array([ux, uy, uz])
        axis = int(np.argmax(np.abs(u)))
        aligned = abs(abs(u[axis]) - 1.0) <= AXIS_TOLERANCE
        name, fix = f"wall_{i}", f"fix             wall_{i} all wall/gran"
        if kind == 0 and aligned:
            bound = [num(p[axis]), "NULL"] if u[axis] > 0 else ["NULL", num(p[axis])]
            text += f"{fix} granular {args} {'xyz'[axis]}plane {' '.join(bound)}\n"
        elif kind == 0:
            text += (f"region          {name} plane {' '.join(num(v) for v in (*p, *u))} side in\n"
                     f"{fix}/region granular {args} region {name}\n")
        elif aligned and axis == 2 and px == 0.0 and py == 0.0:
            text += f"{fix} granular {args} zcylinder {num(radius)}\n"
        elif aligned:
            centre = [num(v) for j, v in enumerate(p) if j != axis]
            text += (f"region          {name} cylinder {'xyz'[axis]} {' '.join(centre)} {num(radius)} "
                     "INF INF side in\n"
                     f"{fix}/region granular {args} region {name}\n")
        else:
            text += f"# walls[{i}]: a cylinder about a tilted axis, not represented\n"
    return text


def _cone_fix(i: int, row, args: str, box) -> str:
    """fix wall/gran/region on ``region cone dim c1 c2 radlo radhi lo hi`` (LAMMPS 29 Sep 2021),
    the cone row's mantle from its outlet (radius radlo) to the box's far side along its axis,
    where its radius is radhi = (distance from the apex) tan(half angle); ``open 1 open 2``
    leaves the end faces out."""
    apex, u, outlet, half = np.asarray(row[1:4]), np.asarray(row[4:7]), float(row[7]), float(row[8])
    axis = int(np.argmax(np.abs(u)))
    if abs(abs(u[axis]) - 1.0) > AXIS_TOLERANCE or box is None:
        return f"# walls[{i}]: a cone about a tilted axis, not represented\n"
    sign, tan = float(np.sign(u[axis])), math.tan(half)
    near = apex[axis] + sign * outlet / tan                            # the outlet's plane
    far = float(box[axis, 1] if sign > 0 else box[axis, 0])
    rad_far = abs(far - apex[axis]) * tan
    (lo, r_lo), (hi, r_hi) = sorted([(near, outlet), (far, rad_far)])
    centre = [num(v) for j, v in enumerate(apex) if j != axis]
    name = f"wall_{i}"
    return (f"region          {name} cone {'xyz'[axis]} {' '.join(centre)} {num(r_lo)} {num(r_hi)} {num(lo)} "
            f"{num(hi)} side in open 1 open 2   # a hopper's funnel: apex {num(apex[axis])}, half angle "
            f"{num(math.degrees(half))} deg\n"
            f"fix             {name} all wall/gran/region granular {args} region {name}\n")


def _input(final: dict, run_dir: Path) -> str:
    """in.packing.lammps: reads the packing and runs it on (``-var nsteps N``, default 1000)."""
    pos, r = final["element_position"], final["element_radius"]
    floor = float(np.fmin(wall_bounds(final["walls"])[2, 0], np.min(pos[:, 2] - r)))
    # the laws' and the dt rule's inertia per grain: the mean principal moment (a sphere's exactly)
    topo = SimpleNamespace(cluster_mass=final["cluster_mass"], cluster_inertia=final["cluster_inertia"].mean(axis=1),
                           element_radius=r, element_offset=final["element_offset"],
                           element_cluster=final["element_cluster"])
    law = run_laws(run_dir, topo, float(np.max(pos[:, 2] + r)) - floor,
                   float(np.max(np.linalg.norm(element_velocity(final), axis=1))))
    p = law.preset
    tangential, clip = p.contact.tangential, p.contact.clip_tensile
    return "\n".join([settings_section(final, run_dir, p, law.source, law.pair, law.dt, law.v_max),
                      system_section3d(final), pair_section(final, law.pair, tangential, clip)
                      + wall_fixes(final["walls"], law.wall.args(tangential, clip), lammps_box3d(final)),
                      motion_section(final, _gravity3d(p)), run_section(final)])


def _gravity3d(p) -> tuple[float, float, float]:
    """The preset's gravity as a 3-vector, m/s^2: a 3-D preset's [gx, gy, gz]; the placeholders'
    magnitude along -z."""
    if len(p.gravity) == 3:
        return tuple(float(v) for v in p.gravity)
    return (0.0, 0.0, -gravity_magnitude(p))


def files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """packing.data, packing.rigid (only when some grain has several elements), in.packing.lammps."""
    out = [("packing.data", _data_file(final, run_dir))]
    if np.any(rigid_mask(final)):
        out.append(("packing.rigid", rigid_file3d(final, run_dir)))
    out.append(("in.packing.lammps", _input(final, run_dir)))
    return out
