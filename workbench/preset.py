"""Presets: YAML parsed once, at the edge, into frozen dataclasses with every value checked.

Every default lives in the dataclass fields below (one place) or, for a
protocol's own section (protocol.saa, protocol.ica), in that protocol's module,
registered through workbench.schema, where the value checks live too; `docs()`
lists them all. Unknown keys and bad values raise :class:`PresetError` naming the file,
the dotted key, the value and what is allowed. After `load()` nothing reads
dicts. `--set key=value` overrides are applied to the raw YAML tree before
validation, so they are checked exactly like the file.
"""
from __future__ import annotations

import dataclasses
import math
import functools
import itertools
import os
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from fields.options import GUARD_DEMAND, SERIAL_BELOW, SKIN_PER_RADIUS, SLOTS_MULTI, SLOTS_SINGLE

from . import schema, yamlfast
from .bed3d import CONTAINERS3D, QUATERNION_TOLERANCE, SHAPES3D, Container3D, check_funnel
from .contact_laws import NORMAL_LAWS, ROLLING_MODELS, check_rolling, normal_law
from .errors import PresetError, WorkbenchError
from .schema import (BadValue, boolean, choice, integer, interval, non_negative, number, numbers, opt, optional,
                     path_opt, positive, section, section_class, size, text, vector)
from .shapes3d import LENGTH_RANGE, RINGS_MAX, read_clump

# libyaml's parser and emitter where PyYAML has them (its wheels do): the same trees and text as
# the pure-Python ones, several times faster on a bed given inline (bench/placement3d.py)
YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
YAML_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)

# --------------------------------------------------------------------- schema
@dataclass(frozen=True)
class Material:
    density: float = opt(2600.0, positive, "grain density, kg/m^3")
    young: float = opt(6.5e10, positive, "Young's modulus Y, Pa")
    poisson: float = opt(0.25, interval(-1.0, 0.5, True, True), "Poisson's ratio nu")
    restitution: float = opt(0.2, interval(0.0, 1.0, True, False), "normal coefficient of restitution e")
    friction: float = opt(0.5, non_negative, "Coulomb friction coefficient mu")
    mass_model: str = opt("spheres", choice("spheres", "lamina"),
                          "spheres: grains are bodies of revolution (m = rho 4/3 pi a b^2); lamina: per thickness")
    thickness: float = opt(1.0, positive, "lamina thickness t, m (mass_model: lamina only)")


@dataclass(frozen=True)
class WallMaterial:
    young: float | None = opt(None, optional(positive), "wall Young's modulus, Pa (default: the grains')")
    poisson: float | None = opt(None, optional(interval(-1.0, 0.5, True, True)), "wall Poisson's ratio")
    restitution: float | None = opt(None, optional(interval(0.0, 1.0, True, False)),
                                    "grain-wall restitution (default: the grains')")
    friction: float | None = opt(None, optional(non_negative), "grain-wall friction (default: the grains')")


@dataclass(frozen=True)
class Container:
    width: float = opt(0.1, positive, "box width, m (the box spans [0, width] x [0, height]; dimension 3: "
                       "[0, width] along x)")
    height: float = opt(0.2, positive, "wall height, m (open top; dimension 3: along z, a box's or a cylinder's)")
    walls: tuple = opt(("left", "right", "floor"), lambda v: tuple(choice("left", "right", "floor", "top")(w) for w in (v if isinstance(v, (list, tuple)) else [v])),
                       "which box walls exist: left, right, floor, top")
    segments: tuple | None = opt(None, optional(lambda v: tuple(vector(4)(s) for s in v)),
                                 "extra wall segments [[x0, y0, x1, y1], ...], m (hoppers, slopes)")
    periodic: tuple = opt((), lambda v: _periodic_axes(v),
                          "periodic axes: [x] (or true) makes the sides periodic with period L = width "
                          "(no left or right wall; grains leaving at x = L come back at x = 0); "
                          "dimension 3, box: [x], [y] or [x, y] (y's period: depth)")
    material: WallMaterial = section(WallMaterial, "wall material (each unset value: the grains')")
    shape: str = opt("box", choice(*CONTAINERS3D), "dimension 3: box (floor [0, width] x [0, depth] at z = 0, "
                     "four side walls) or cylinder (radius about the z axis, floor at z = 0)")
    depth: float | None = opt(None, optional(positive), "dimension 3, box: extent along y, m (unset: width)")
    radius: float | None = opt(None, optional(positive), "dimension 3, cylinder: inner radius, m")
    lid: bool = opt(False, boolean, "dimension 3: a wall closing the top at z = height (false: open top)")
    funnel: dict | None = opt(None, optional(lambda v: _funnel(v)),
                              "dimension 3, cylinder: a hopper, {half_angle: degrees from the axis, in (0, 90); "
                              "outlet: the outlet's radius, m, in (0, radius); height: the outlet's height above "
                              "the floor, m (default 0)}: a cone about the axis from the outlet up to the mantle "
                              "(its rim at height + (radius - outlet) / tan(half_angle)), above the floor, which "
                              "catches what runs out; the lattice tower starts above the rim")


FUNNEL_KEYS = ("half_angle", "outlet", "height")   # container.funnel's keys


def _funnel(v) -> dict:
    """container.funnel: a mapping of FUNNEL_KEYS (half_angle and outlet required, height 0 by default)."""
    if not isinstance(v, dict):
        raise BadValue("must be a mapping {half_angle: degrees, outlet: m, height: m}")
    for k in v:
        if k not in FUNNEL_KEYS:
            raise BadValue("unknown key; allowed here: " + ", ".join(FUNNEL_KEYS), key=k, value=v[k])
    for k in ("half_angle", "outlet"):
        if k not in v:
            raise BadValue(f"container.funnel needs {k} (keys: " + ", ".join(FUNNEL_KEYS) + ")")
    what = {"half_angle": "degrees from the axis, 0 < half_angle < 90", "outlet": "the outlet's radius, m",
            "height": "the outlet's height above the floor, m"}
    out = {}
    for k in FUNNEL_KEYS:
        try:
            out[k] = number(v.get(k, 0.0))
        except BadValue as exc:
            raise BadValue(f"{exc}: {what[k]}", key=k, value=v[k]) from None
    if not 0.0 < out["half_angle"] < 90.0:
        raise BadValue("must be 0 < half_angle < 90 (degrees from the axis)", key="half_angle",
                       value=out["half_angle"])
    if not out["outlet"] > 0.0:
        raise BadValue("must be 0 < outlet < container.radius: the outlet's radius, m", key="outlet",
                       value=out["outlet"])
    if not out["height"] >= 0.0:
        raise BadValue("must be >= 0: the outlet's height above the floor, m", key="height", value=out["height"])
    return out


def _aspect(v):
    """grains[].aspect: a value, [min, max] or mapping, every a/b above 1 (workbench.distributions)."""
    from .distributions import DistributionError, aspect_distribution
    if not isinstance(v, dict):
        v = vector(2)(v) if isinstance(v, (list, tuple)) else number(v)
    try:
        aspect_distribution(v, "")
    except DistributionError as exc:
        raise BadValue(exc.allowed, key=exc.key.lstrip(".") or None, value=exc.value) from None
    return dict(v) if isinstance(v, dict) else v


PERIODIC_AXES = ("x", "y")   # the axes a container may wrap (2-D: x only, y holds the floor; 3-D: z does)


def _periodic_axes(v) -> tuple:
    """container.periodic: true (x), false, or a list of axes from PERIODIC_AXES."""
    if v is True:
        return ("x",)
    if v is False or v is None:
        return ()
    axes = tuple(v) if isinstance(v, (list, tuple)) else (v,)
    for a in axes:
        if a not in PERIODIC_AXES:
            raise BadValue("must be true, false or a list of axes from " + ", ".join(PERIODIC_AXES))
    return tuple(dict.fromkeys(axes))


def check_container(p) -> None:
    """A periodic x has no side walls: container.walls may not name left or right with it. Only x
    wraps in 2-D (y holds the floor and gravity)."""
    if "y" in p.container.periodic:
        raise PresetError(p.source, "container.periodic", list(p.container.periodic),
                          "dimension 2 wraps x only (y holds the floor); [x, y]: dimension 3's box")
    if "x" in p.container.periodic:
        sides = [w for w in p.container.walls if w in ("left", "right")]
        if sides:
            raise PresetError(p.source, "container.walls", list(p.container.walls),
                              f"{' and '.join(sides)}: a periodic x (container.periodic) has no side walls; "
                              "allowed: floor, top")


@dataclass(frozen=True)
class Rolling:
    model: str = opt("off", choice(*ROLLING_MODELS), "rolling resistance: off, or cdt, the constant directional "
                     "torque mu_r R* F_n against the relative rolling of the two bodies (Ai et al., Powder "
                     "Technol. 206 (2011) 269, type A; LIGGGHTS rolling_friction cdt), at pair and wall "
                     "contacts, ramped to 0 below the rolling speed contact.slip_velocity (workbench.contact_laws)")
    friction: float = opt(0.0, non_negative, "cdt: grain-grain rolling resistance coefficient mu_r, 1 "
                          "(a sphere on a plane rolls down slopes steeper than atan(mu_r))")
    wall_friction: float | None = opt(None, optional(non_negative), "cdt: grain-wall mu_r, 1 (unset: friction)")


@dataclass(frozen=True)
class Contact:
    normal: str = opt("hertz", choice(*NORMAL_LAWS), "normal law: hertz (Y* from material.young) or hooke "
                      "(linear spring-dashpot, k_n = contact.stiffness; workbench.contact_laws)")
    stiffness: float | None = opt(None, optional(positive), "hooke: grain-grain normal stiffness k_n, N/m "
                                  "(k_t = k_n 2(1-nu)/(2-nu); walls: x Y*_wall / Y*; stages: x Y / material.young)")
    damping: str = opt("tsuji", choice("tsuji", "kuwabara_kono"), "hertz: normal damping law")
    tangential: str = opt("mindlin", choice("coulomb", "mindlin"),
                          "tangential law (mindlin: history spring, the peers' default; coulomb: the paper's Eq. (5))")
    clip_tensile: bool = opt(False, boolean, "clip F_n at 0 (damping recalibrated so the COR stays e)")
    slip_velocity: float = opt(1e-4, positive, "coulomb: slip speed below which friction ramps to 0, m/s "
                               "(rolling.model cdt: the rolling speed below which its torque ramps to 0)")
    rolling: Rolling = section(Rolling, "rolling resistance (off by default)")


RAIN_UNTIL = ("count", "mass", "height")   # rain.until: what ends the insertion


def _rain_until(v) -> tuple:
    """rain.until: `count` (the group's count), or one of {mass: kg} / {height: m}, as (what, value)."""
    if v == "count" or (isinstance(v, (list, tuple)) and list(v) == ["count", None]):
        return ("count", None)
    if isinstance(v, (list, tuple)) and len(v) == 2 and v[0] in RAIN_UNTIL[1:]:   # (a resolved preset's)
        v = {v[0]: v[1]}
    if isinstance(v, dict) and len(v) == 1:
        (what, value), = v.items()
        if what in RAIN_UNTIL[1:]:
            return (what, positive(value))
    raise BadValue("must be count, {mass: kg} or {height: m} (a positive number)")


def _rain_region(v) -> tuple:
    """rain.region: 4 numbers (dimension 2) or 6 (dimension 3); which, per dimension: _check_rain."""
    if isinstance(v, (list, tuple)) and len(v) == 6:
        return vector(6)(v)
    return vector(4, what="numbers ([x0, x1, y0, y1]; dimension 3: [x0, x1, y0, y1, z0, z1])")(v)


def _rain_velocity(v) -> tuple:
    """rain.velocity: 2 numbers (dimension 2) or 3 (dimension 3); which, per dimension: _check_rain."""
    if isinstance(v, (list, tuple)) and len(v) == 3:
        return vector(3)(v)
    return vector(2, what="numbers ([vx, vy]; dimension 3: [vx, vy, vz])")(v)


@dataclass(frozen=True)
class Rain:
    region: tuple | None = opt(None, optional(_rain_region),
                               "the region grains enter in, [x0, x1, y0, y1], m (dimension 3: [x0, x1, y0, y1, z0, "
                               "z1]) (LIGGGHTS fix insert/rate/region's region, LAMMPS fix pour's block); default: "
                               "the container's width (3-D: its floor's bounding box), a band 4 grain diameters high, "
                               "2 diameters above the expected top of the finished bed")
    rate: float | None = opt(None, optional(positive), "grains inserted per second (LIGGGHTS particlerate); "
                             "exactly one of rate and mass_rate")
    mass_rate: float | None = opt(None, optional(positive), "mass inserted per second, kg/s (LIGGGHTS massrate)")
    velocity: tuple = opt((0.0, 0.0), _rain_velocity, "every inserted grain's initial velocity [vx, vy], m/s "
                          "(dimension 3: [vx, vy, vz]) (LIGGGHTS vel constant, LAMMPS fix pour vel)")
    every: float | None = opt(None, optional(positive),
                              "seconds between insertions, each of the grains due by the next one (LIGGGHTS "
                              "insert_every); default: the time a grain takes to fall through the region, as "
                              "LAMMPS fix pour inserts")
    until: tuple = opt(("count", None), _rain_until,
                       "when insertion stops: count (the group's count), {mass: kg} (the inserted mass reaches "
                       "it) or {height: m} (the top of the grains in contact with the container reaches it)")


GRAINS_MAX = 10_000_000   # grains[].count at most: beyond any bed one machine steps (a typo's count, not a bed)
SHAPES2D = ("disk", "ellipse")   # dimension 2's grain shapes (dimension 3's: workbench.bed3d.SHAPES3D)


def _semi_axes_value(v):
    """grains[].semi_axes: 2 numbers (ellipse, prolate, oblate) or 3 (ellipsoid); which, per shape: _cross_checks."""
    if isinstance(v, (list, tuple)) and len(v) == 3:
        return vector(3)(v)
    return vector(2, what="numbers ([a, b]; an ellipsoid's [a, b, c])")(v)


# an explicit group's rows by dimension: what each row holds (the dimension's check names them)
ROWS = {"positions": ({2: "[x, y]", 3: "[x, y, z]"}, ", m"),
        "velocities": ({2: "[vx, vy]", 3: "[vx, vy, vz]"}, ", m/s"),
        "orientations": ({3: "[w, x, y, z]"}, " (unit quaternions, body -> world)"),
        "omegas": ({3: "[wx, wy, wz]"}, ", rad/s, world frame")}


def _rows(name: str):
    """grains[].<name>: a list of rows of finite numbers, every row as long; which length, the
    dimension's check (_row_widths). The rows' types, lengths and finiteness are read in bulk (set,
    map), not with a check a value: 27 000 inline rows parse as fast as a table file of them."""
    def check(v):
        if not isinstance(v, (list, tuple)) or not v:
            raise BadValue("must be a list of rows of numbers")
        if not set(map(type, v)) <= {list, tuple} or len(set(map(len, v))) != 1 or not v[0]:
            raise BadValue(_row_fault(name, v))
        flat = list(itertools.chain.from_iterable(v))
        types = set(map(type, flat))
        if not types <= {float, int}:   # numbers as text, NumPy scalars: each value's own check
            try:
                flat = [number(x) for x in flat]
            except BadValue:
                raise BadValue(_row_fault(name, v)) from None
            width = len(v[0])
            return tuple(tuple(flat[j:j + width]) for j in range(0, len(flat), width))
        if not all(map(math.isfinite, flat)):
            raise BadValue("every value must be a finite number")
        if int in types:
            return tuple(tuple(map(float, r)) for r in v)
        return tuple(map(tuple, v))
    return check


def _row_fault(name: str, v) -> str:
    """What is wrong with the rows `v` (the bulk check found them wrong): the first bad row."""
    shapes = " or ".join(f"{row} (dimension {d})" for d, row in ROWS[name][0].items())
    for j, r in enumerate(v):
        if not isinstance(r, (list, tuple)) or not r:
            return f"row {j} is not a list of numbers: every row {shapes}"
        for x in r:
            try:
                number(x)
            except BadValue:
                return f"row {j} holds {x!r}: every value must be a finite number"
        if len(r) != len(v[0]):
            return f"row {j} has {len(r)} numbers, row 0 {len(v[0])}: every row the same, {shapes}"
    return f"must be a list of rows {shapes}"


def _numbers_or_rows(name: str):
    """A list of numbers (dimension 2) or of rows (dimension 3; _rows)."""
    rows = _rows(name)

    def check(v):
        if isinstance(v, (list, tuple)) and v and all(isinstance(x, (list, tuple)) for x in v):
            return rows(v)
        return numbers(v)
    return check


@dataclass(frozen=True)
class Grains:
    shape: str = opt("disk", choice(*SHAPES2D, *SHAPES3D), "grain shape: disk, ellipse (dimension 2); sphere, "
                     "prolate, oblate, ellipsoid, clump (dimension 3: workbench.shapes3d)")
    count: int = opt(1, integer(1, GRAINS_MAX), "number of grains in this group")
    radius: tuple | float | dict | None = opt(None, optional(size), "disk radius, m: a value, [min, max] (uniform), "
                                              "or a distribution mapping (workbench.distributions: uniform, normal, "
                                              "lognormal, discrete, sieve; by number or mass)")
    semi_axes: tuple | None = opt(None, optional(_semi_axes_value), "semi-axes, m: ellipse and prolate [a, b], "
                                  "a > b (an ellipse: or size and aspect); oblate [a, c], a > c; ellipsoid "
                                  "[a, b, c], a > b > c")
    size: tuple | float | dict | None = opt(None, optional(size), "ellipse: equivalent-area radius r = sqrt(a b), m "
                                            "(a = r sqrt(aspect), b = r / sqrt(aspect)): a value, [min, max] (uniform) "
                                            "or a distribution mapping as radius's (a sieve's d is 2 r)")
    aspect: tuple | float | dict | None = opt(None, optional(lambda v: _aspect(v)),
                                              "ellipse: aspect ratio a/b > 1: a value, [min, max] (uniform) or a "
                                              "distribution mapping (uniform, normal, lognormal, discrete; by number), "
                                              "drawn independently of size")
    elements: int = opt(9, integer(3, 99), "ellipse: number of circular elements (odd: a host at the centre); "
                        "prolate: spheres on its axis")
    rings: int = opt(3, integer(1, RINGS_MAX), "oblate, ellipsoid: rings K of spheres of the medial placement, "
                     "1 + 2K(K + 1) spheres (workbench.shapes3d.medial_elements)")
    file: str | None = path_opt("clump: a CSV of its spheres, x,y,z,r a line, m, body frame (relative: to the "
                                "preset file; workbench.shapes3d.read_clump)")
    shape_model: str = opt("target", choice("target", "union"),
                           "area, mass and inertia from the target ellipse/spheroid or the union of elements")
    placement: str = opt("lattice", choice("lattice", "random", "explicit", "file", "rain"),
                         "how grains are placed; file: the state of a finished run (from_run); rain: inserted "
                         "over time from a region above the bed (rain)")
    rain: Rain = section(Rain, "placement: rain: where, how fast and until when the group's grains enter")
    from_run: str | None = path_opt("placement: file: a run directory or its final.npz (relative: to the preset file)")
    from_group: int = opt(0, integer(0), "placement: file: which grain group of that run")
    spacing: tuple | None = opt(None, optional(lambda v: vector(2)(v) if isinstance(v, (list, tuple)) else (positive(v), positive(v))),
                                "lattice pitch [sx, sy] or one value, m (default: grain size + 10 %)")
    angle: float | str = opt(0.0, lambda v: v if v == "random" else number(v, "a number (rad) or 'random'"),
                             "lattice/random: orientation, rad, or 'random'")
    jitter: float | None = opt(None, optional(non_negative),
                               "std of the random initial velocity components, m/s (default 0.01; explicit: 0)")
    positions: tuple | None = opt(None, optional(_rows("positions")), "explicit: grain centres [[x, y], ...] "
                                  "(dimension 3: [[x, y, z], ...]), m")
    table: str | None = path_opt("explicit: a CSV (header x,y[,vx,vy,angle,omega,radius]; dimension 3: "
                                 "x,y,z[,vx,vy,vz,qw,qx,qy,qz,omega_x,omega_y,omega_z,radius]) or NPZ file of those "
                                 "columns, SI, one row per grain (relative: to the preset file); "
                                 "instead of positions, velocities, angles (orientations), omegas, radii")
    velocities: tuple | None = opt(None, optional(_rows("velocities")), "explicit: velocities [[vx, vy], ...] "
                                   "(dimension 3: [[vx, vy, vz], ...]), m/s")
    angles: tuple | None = opt(None, optional(numbers), "explicit, dimension 2: angles, rad")
    orientations: tuple | None = opt(None, optional(_rows("orientations")),
                                     "explicit, dimension 3: unit quaternions [[w, x, y, z], ...], body -> world "
                                     f"(|q| within {QUATERNION_TOLERANCE:g} of 1, normalised; unset: uniformly "
                                     "random, seeded)")
    omegas: tuple | None = opt(None, optional(_numbers_or_rows("omegas")),
                               "explicit: angular velocities, rad/s (dimension 3: [[wx, wy, wz], ...], world frame)")
    radii: tuple | None = opt(None, optional(numbers), "explicit disks (dimension 3: spheres): radii, m")


@dataclass(frozen=True)
class Mixing:
    arrangement: str = opt("auto", choice("auto", "mixed", "layers"),
                           "how grain groups share the container: mixed (placed together, in a random order, "
                           "well mixed), layers (each group above the one before); auto: mixed when two or more "
                           "groups are placed random, else layers")
    solid_fraction: float | None = opt(None, optional(interval(0.01, 0.5)),
                                       "mixed random groups: the solid fraction of the region they are drawn in "
                                       "(its height: their area / (width x this)); unset: the whole container")


def _protocol_kind(v):
    return choice(*schema.names("protocol.kind"))(v)


@functools.cache
def protocol_section() -> type:
    """The `protocol` section: its kind and the section each registered protocol owns
    (workbench.protocols registers them; built on first use, once they are)."""
    kinds = schema.names("protocol.kind")
    keys = [("kind", str, opt("pour", _protocol_kind, "packing protocol: " + ", ".join(kinds)))]
    keys += [(s.name, s.cls, section(s.cls, s.doc)) for s in schema.protocol_sections()]
    cls = dataclasses.make_dataclass("ProtocolSection", keys, frozen=True)
    cls.__module__, cls.__doc__ = __name__, "The packing protocol: its kind and the protocols' own sections."
    return cls


def __getattr__(name: str):
    if name == "ProtocolSection":      # the registry's section, for annotations and pickling
        return protocol_section()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


PACKED_RATTLERS = ("include", "exclude")   # stop.packed.rattlers: whose kinetic energy the packed ratio sums


@dataclass(frozen=True)
class Packed:
    energy_ratio: float = opt(1e-5, positive, "E_k / E_ref below this (E_ref = sum m g d, d = equivalent diameter)")
    drift: float = opt(1e-3, positive, "packing-fraction range over the window below this")
    window: float = opt(0.1, positive, "both must hold over this simulated time, s")
    unbalanced: float | None = opt(0.01, optional(positive),
                                   "and the unbalanced force (mean |net force on a grain, its weight included| / "
                                   "mean |contact force|, as Yade's) below this at the window's end; null: not asked")
    window_periods: float | None = opt(None, optional(positive),
                                       "the window in the bed's own elastic time instead: this many of its "
                                       "fundamental vertical periods T = 2 pi sqrt(D (delta_max/r) / (6.5 g)) at "
                                       "material.young (workbench.measure.bed_period); null: `window` seconds")
    rattlers: str = opt("include", choice(*PACKED_RATTLERS),
                        "whose kinetic energy E_k sums: include, every grain's; exclude, the grains that are not "
                        "rattlers at that measurement (the rule of workbench analyze: workbench.analysis.rattlers, "
                        "gravity's cone included; dimension 3: workbench.measure3d.rattlers, no cone), E_ref "
                        "still the whole bed's (summary.json's "
                        "packed_rattlers: the energy left out)")
    rattler_fraction: float = opt(0.2, interval(0.0, 1.0, True, True),
                                  "rattlers: exclude: a measurement whose rattlers are more than this fraction of "
                                  "the grains is not packed (a pour in free fall has every grain a rattler)")


@dataclass(frozen=True)
class Stop:
    max_time: float = opt(5.0, positive, "hard bound on simulated time, s")
    when_packed: bool = opt(True, boolean, "stop as soon as the bed is packed")
    packed: Packed = section(Packed, "the packed criterion, the same for every protocol")


DEFAULT_MARGIN = 2.0   # the default window's clearance, grain sizes (measure.margin, analyze --margin)


def _window_value(v):
    """measure.window: 4 numbers (dimension 2) or 6 (dimension 3); which, per dimension: _cross_checks."""
    if isinstance(v, (list, tuple)) and len(v) == 6:
        return vector(6)(v)
    return vector(4, what="numbers ([x0, y0, width, height]; dimension 3: [x0, y0, z0, width, depth, height])")(v)


@dataclass(frozen=True)
class Measure:
    window: tuple | None = opt(None, optional(_window_value),
                               "[x0, y0, width, height], m (dimension 3: [x0, y0, z0, width, depth, height], a "
                               "box) (unset: the largest rectangle (box) `margin` grain sizes clear of the walls "
                               "and the free surface: expected at first, measured on the bed whenever it starts "
                               "to settle)")
    margin: float = opt(DEFAULT_MARGIN, non_negative, "the default window's clearance from walls and free surface, "
                        "grain sizes (mean largest dimension 2a)")
    every: float = opt(0.01, positive, "measurement interval, s")


VIEWS_3D = ("perspective", "top", "cutaway")   # render.view of a 3-D bed (workbench.render3d draws them)
COLOURS_3D = ("cluster", "height", "speed")      # render.color of a 3-D bed


@dataclass(frozen=True)
class Render:
    enabled: bool = opt(False, boolean, "write frames and a movie (the time-series plots come with every run "
                                        "unless --no-render)")
    every: float = opt(0.05, positive, "frame interval, s of simulated time")
    size: tuple = opt((1280, 720), vector(2, integer(16, 8192), "integers"), "frame size [w, h], px")
    coats: bool = opt(True, boolean, "draw imaginary coats")
    color: str = opt("cluster", choice("cluster", "speed", "contacts", "orientation", "stage", "height"),
                     "colour mode: cluster, speed, contacts (grain contact count), orientation (major axis), stage "
                     "(dimension 3: cluster, speed or height)")
    view: str | None = opt(None, optional(choice(*VIEWS_3D)),
                           "dimension 3: the camera, perspective (a 3/4 view framing the container), top, or "
                           "cutaway (the bed behind the vertical plane through the container's centre); "
                           "unset: perspective")
    max_frames: int = opt(600, integer(1), "frame budget: the interval grows to keep within it")
    fps: int = opt(30, integer(1, 240), "movie frame rate")
    gif: bool = opt(False, boolean, "also write movie.gif")


@dataclass(frozen=True)
class Timestep:
    dt: float | None = opt(None, optional(positive), "fixed time step, s (unset: computed; warned when unsafe)")
    rayleigh_fraction: float = opt(0.2, interval(0.0, 1.0, True, False), "dt <= this x the Rayleigh time")
    steps_per_contact: float = opt(50.0, interval(5.0, 1e6), "dt <= elastic contact time / this")
    v_max: float | None = opt(None, optional(positive), "largest expected impact speed, m/s (unset: free fall)")
    adapt: bool = opt(False, boolean, "recompute dt at every measurement for the largest speed the grains "
                      "can reach before the next: 2 x (measured + g x measure.every), m/s")
    damping_number: float = opt(0.3, interval(0.01, GUARD_DEMAND),
                                "dt <= this / (largest sum over one grain's contacts of c / m of the "
                                "explicit dashpots, normal and Mindlin tangential), measured at the start "
                                f"and every chunk of steps; at most {GUARD_DEMAND}, where the last-resort "
                                "guard acts on the same sum")
    factor: float = opt(1.0, interval(0.0, 1.0, True, False),
                        "multiply the computed dt by this (0.25: the convergence check at a quarter step)")


@dataclass(frozen=True)
class Neighbour:
    skin: float | None = opt(None, optional(positive), f"Verlet skin, m (unset: {SKIN_PER_RADIUS:g} x mean element radius)")
    max_per_element: int | None = opt(None, optional(integer(4, 512)),
                                      "neighbour slots per element, every neighbour counted on both sides "
                                      f"(unset: {SLOTS_MULTI} where a group has several elements, else {SLOTS_SINGLE})")


@dataclass(frozen=True)
class Engine:
    serial_below: int | None = opt(None, optional(integer(0)),
                                   "CPU: beds of at most this many elements step on one thread, a chunk "
                                   f"per launch; larger beds on every thread (unset: {SERIAL_BELOW}); GPUs always "
                                   "parallel. Every path gives the same state bit for bit")
    stepping: str = opt("auto", choice("auto", "serial", "threads", "launches"),
                        "force a stepping path: serial (one thread), threads (CPU, every thread, "
                        "one launch a chunk), launches (the GPU path, a few launches a step); "
                        "auto picks by engine.serial_below and the backend")
    chunk_steps: int = opt(200, integer(1, 100_000),
                           "steps between the protocol's updates (ramps, stage ends, the stability limit of dt "
                           "and live actions are applied per chunk)")


@dataclass(frozen=True)
class Checkpoint:
    every: float = opt(300.0, positive, "wall seconds between checkpoints")
    enabled: bool = opt(True, boolean, "write checkpoints")


def _export_formats(v):
    formats = schema.names("output.exports")      # workbench.exports' FORMATS
    if not isinstance(v, (list, tuple)):
        raise BadValue("must be a list of formats: " + ", ".join(formats))
    return tuple(choice(*formats)(x) for x in v)


@dataclass(frozen=True)
class Output:
    exports: tuple = opt((), _export_formats,
                         "formats written at the end of a run: csv, vtk, lammps, lammps-deck (workbench.exports)")


def _action_name(v):
    return choice(*schema.names("schedule[].action"))(v)      # workbench.actions' NAMES


def _any_value(v):
    if not (v is None or isinstance(v, (bool, int, float))):
        raise BadValue("must be a number, true/false or null (see workbench.actions)")
    return v


@dataclass(frozen=True)
class ScheduledAction:
    t: float = opt(0.0, non_negative, "simulated time of the action, s (applied at the first chunk end at or after it)")
    action: str = opt("release", _action_name,
                      "gravity_factor, restitution, friction, young, coats, coat_factor, release, saa_ramp, "
                      "pour (workbench.actions)")
    value: object = opt(None, _any_value, "the action's value (release: none; saa_ramp: ramp time, s; "
                        "pour: the grain group)")
    steps: int | None = opt(None, optional(integer(0)), "step count at which it was taken (a saved session: "
                            "replays to the same step, bit for bit)")


def _gravity(v) -> tuple:
    """gravity: a magnitude, down (-y; from_tree turns it to -z in dimension 3), or 2 or 3 components."""
    if not isinstance(v, (list, tuple)):
        try:
            return (0.0, -positive(v))
        except BadValue:
            raise BadValue("must be a magnitude > 0, m/s^2 (down), or [gx, gy] (dimension 3: [gx, gy, gz])") from None
    if len(v) == 3:
        return vector(3)(v)
    return vector(2, what="numbers ([gx, gy]; dimension 3: [gx, gy, gz])")(v)


@dataclass(frozen=True)
class Preset:
    name: str = opt("run", text, "run name")
    seed: int = opt(0, integer(0), "random seed (placement, initial velocities)")
    precision: str = opt("f64", choice("f64", "f32"), "float type of the engine")
    threads: int | None = opt(None, optional(integer(1, 1024)), "CPU threads (unset: all)")
    dimension: int = opt(2, choice(2, 3), "2: disks and ellipses in a box, x across, y up; 3: spheres, spheroids, "
                         "ellipsoids and clumps in a box or cylinder, z up (workbench.bed3d)")
    gravity: tuple = opt((0.0, -9.81), lambda v: _gravity(v),
                         "m/s^2: a magnitude (downward: -y, dimension 3: -z) or [gx, gy] (dimension 3: [gx, gy, gz])")
    container: Container = section(Container, "the container: an open-top box (dimension 3: a box or a cylinder)")
    material: Material = section(Material, "grain material")
    contact: Contact = section(Contact, "contact laws")
    grains: tuple = field(default=(), metadata={"list": Grains, "doc": "grain groups"})
    mixing: Mixing = section(Mixing, "how the grain groups share the container")
    protocol: ProtocolSection = section(protocol_section, "packing protocol")
    stop: Stop = section(Stop, "when the run ends")
    measure: Measure = section(Measure, "measurements")
    render: Render = section(Render, "rendering")
    timestep: Timestep = section(Timestep, "time step")
    neighbour: Neighbour = section(Neighbour, "neighbour list")
    engine: Engine = section(Engine, "how the engine steps")
    checkpoint: Checkpoint = section(Checkpoint, "checkpoints")
    output: Output = section(Output, "exports")
    schedule: tuple = field(default=(), metadata={"list": ScheduledAction, "doc": "timed live actions "
                                                  "(a saved live session), in time order"})
    source: str = field(default="<preset>", metadata={"internal": True})


# --------------------------------------------------------------------- loading
def _build(cls, data, key: str, source: str):
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise PresetError(source, key or "(top level)", data, "must be a mapping of keys to values")
    names = {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}
    unknown = sorted(set(data) - set(names))
    if unknown:
        k = unknown[0]
        raise PresetError(source, f"{key}.{k}" if key else str(k), data[k],
                          "unknown key; allowed here: " + ", ".join(names))
    values = {}
    for name, f in names.items():
        dotted = f"{key}.{name}" if key else name
        if name not in data:
            continue
        raw = data[name]
        if "section" in f.metadata:
            values[name] = _build(section_class(f), raw, dotted, source)
        elif "list" in f.metadata:
            if not isinstance(raw, list):      # an empty one is checked where it matters (grains)
                raise PresetError(source, dotted, raw, "must be a list")
            values[name] = tuple(_build(f.metadata["list"], g, f"{dotted}[{i}]", source)
                                 for i, g in enumerate(raw))
        else:
            try:
                values[name] = f.metadata["check"](raw)
            except BadValue as exc:
                if exc.key:
                    raise PresetError(source, f"{dotted}.{exc.key}", exc.value, str(exc)) from None
                raise PresetError(source, dotted, raw, str(exc)) from None
    return cls(**values)


def _coerce_scalar(text_value: str):
    """A --set value: parsed as YAML (numbers, lists, true/false, null), else a string."""
    try:
        return yaml.safe_load(text_value)
    except yaml.YAMLError:
        return text_value


def apply_overrides(tree: dict, overrides: list[str], source: str) -> dict:
    """Apply `dotted.key=value` strings to a raw preset tree (list items as grains.0.count)."""
    for item in overrides or []:
        if "=" not in item:
            raise PresetError(source, item, item, "--set takes KEY=VALUE, e.g. material.restitution=0.3")
        key, value = item.split("=", 1)
        parts = key.strip().split(".")
        node = tree
        for i, part in enumerate(parts[:-1]):
            if isinstance(node, list):
                if not part.isdigit() or int(part) >= len(node):
                    raise PresetError(source, key, value, f"'{part}' must be a group index below {len(node)}")
                node = node[int(part)]
            else:
                node = node.setdefault(part, {})
                if not isinstance(node, (dict, list)):
                    raise PresetError(source, key, value, f"'{'.'.join(parts[:i + 1])}' is not a section")
        last = parts[-1]
        if isinstance(node, list):
            if not last.isdigit() or int(last) >= len(node):
                raise PresetError(source, key, value, f"'{last}' must be a group index below {len(node)}")
            node[int(last)] = _coerce_scalar(value)
        else:
            node[last] = _coerce_scalar(value)
    return tree


def shipped_folder() -> Path:
    """Where the presets that ship with the workbench are: package data of an installed wheel
    (pyproject.toml maps the checkout's presets/ to workbench/presets), else the checkout's presets/."""
    here = Path(__file__).resolve().parent
    inside = here / "presets"
    return inside if inside.is_dir() else here.parent / "presets"


def shipped() -> dict[str, Path]:
    """The shipped presets by name (file name without .yaml)."""
    folder = shipped_folder()
    return {f.stem: f for f in sorted(folder.glob("*.yaml"))} if folder.is_dir() else {}


def locate(path: str | Path) -> Path:
    """The preset file a command names: the path itself where it exists, else, for a bare name
    (`demo` or `demo.yaml`, no folder), the shipped preset of that name. PresetError listing the
    shipped presets for a bare name that is neither."""
    path = Path(path)
    if path.exists() or path.parent != Path("."):
        return path
    name = path.stem if path.suffix in (".yaml", ".yml") else path.name
    found = shipped().get(name)
    if found is None:
        names = ", ".join(shipped()) or "none"
        raise PresetError(str(path), "(file)", str(path),
                          f"no such preset file, nor a shipped preset of that name; shipped presets "
                          f"(in {shipped_folder()}): {names}")
    return found


def _anchor_paths(tree: dict, folder: str) -> None:
    """Anchor the relative file paths of a preset file's grain groups at `folder`, the file's own
    (absolute): `table: grains.csv` becomes folder/grains.csv."""
    keys = [f.name for f in dataclasses.fields(Grains) if f.metadata.get("path")]
    groups = tree.get("grains")
    for g in groups if isinstance(groups, list) else ():
        for k in keys if isinstance(g, dict) else ():
            v = g.get(k)
            if isinstance(v, str) and v and not os.path.isabs(v):
                g[k] = os.path.normpath(os.path.join(folder, v))


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """YAML's diagnosis of a file it cannot parse, on one line: what it found, the construct it
    was in and where that opens, then where it stopped."""
    def at(mark) -> str:
        return f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    problem = " ".join(str(getattr(exc, "problem", None) or "").split())
    context = " ".join(str(getattr(exc, "context", None) or "").split())
    if context:
        problem += f" ({context}{at(getattr(exc, 'context_mark', None))})"
    return f"{problem + ': ' if problem else ''}is not valid YAML{at(getattr(exc, 'problem_mark', None))}"


def read_tree(path: str | Path) -> dict:
    """The raw YAML mapping of a preset file (a path or a shipped preset's name: `locate`), with
    clear errors for unreadable or non-YAML files; its relative file paths (grains[].table,
    grains[].from_run) made absolute against the file's folder."""
    path = locate(path)
    source = str(path)
    try:
        content = path.read_text()
    except FileNotFoundError:
        raise PresetError(source, "(file)", source, "no such preset file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PresetError(source, "(file)", source, f"cannot be read ({exc.__class__.__name__})") from None
    try:        # yaml.load's tree, its long lists of numbers read by splitting (yamlfast)
        tree = yamlfast.load(content, YAML_LOADER)
    except yaml.YAMLError as exc:
        raise PresetError(source, "(file)", source, _yaml_problem(exc)) from None
    if tree is None:
        tree = {}
    if not isinstance(tree, dict):
        raise PresetError(source, "(top level)", tree, "a preset must be a mapping of keys to values")
    _anchor_paths(tree, os.path.abspath(path.parent))
    return tree


def load(path: str | Path, overrides: list[str] | None = None) -> Preset:
    """Read, override, validate: the one way a preset enters the program (`path`: a file, or a
    shipped preset's name)."""
    path = locate(path)
    source = str(path)
    tree = apply_overrides(read_tree(path), overrides or [], source)
    return from_tree(tree, source)


def from_tree(tree: dict, source: str = "<preset>") -> Preset:
    preset = _build(Preset, tree, "", source)
    preset = dataclasses.replace(preset, source=source)
    if preset.dimension == 3 and len(preset.gravity) == 2 and not isinstance(tree.get("gravity"), (list, tuple)):
        preset = dataclasses.replace(preset, gravity=(0.0, 0.0, preset.gravity[1]))   # a magnitude: down is -z
    _cross_checks(preset)
    return preset


def to_tree(obj) -> typing.Any:
    """A preset (or section) back to plain YAML-able data: the resolved configuration."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_tree(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if not f.metadata.get("internal")}
    if isinstance(obj, tuple):
        return [to_tree(x) for x in obj]
    return obj


def docs(cls=Preset, prefix: str = "") -> list[str]:
    """One line per key: dotted name, default and documentation (for `workbench validate --keys`)."""
    lines = []
    for f in dataclasses.fields(cls):
        if f.metadata.get("internal"):
            continue
        name = f"{prefix}{f.name}"
        if "section" in f.metadata:
            lines += docs(section_class(f), name + ".")
        elif "list" in f.metadata:
            lines += docs(f.metadata["list"], name + "[].")
        else:
            lines.append(f"{name} = {f.default!r}: {f.metadata['doc']}")
    return lines


# --------------------------------------------------------------------- cross-field checks
def _cross_checks(p: Preset) -> None:
    if not p.grains:
        raise PresetError(p.source, "grains", None, "at least one grain group is required")
    if p.dimension == 3:
        _checks_3d(p)
    else:
        _checks_2d(p)
    _common_checks(p)


def _checks_2d(p: Preset) -> None:
    s = p.source
    _no_3d_keys(p)
    check_container(p)
    for i, g in enumerate(p.grains):
        k = f"grains[{i}]"
        _row_widths(p, g, k)
        _ignored_keys(p, g, k)
        _check_rain(p, i, g)
        if g.placement == "file":
            if g.from_run is None:
                raise PresetError(s, f"{k}.from_run", None, "placement: file needs from_run: a run directory or final.npz")
            continue
        if g.from_run is not None:
            raise PresetError(s, f"{k}.from_run", g.from_run, "only with placement: file")
        if g.shape == "disk":
            if g.radius is None and g.radii is None and g.table is None:
                raise PresetError(s, f"{k}.radius", None, "a disk group needs radius (a value or [min, max]) or radii")
            if isinstance(g.radius, tuple):
                lo, hi = g.radius
                if not 0 < lo <= hi:
                    raise PresetError(s, f"{k}.radius", list(g.radius), "must be [min, max] with 0 < min <= max")
            if g.semi_axes is not None:
                raise PresetError(s, f"{k}.semi_axes", list(g.semi_axes), "only for shape: ellipse")
            for name in ("size", "aspect"):
                if getattr(g, name) is not None:
                    raise PresetError(s, f"{k}.{name}", _shown(getattr(g, name)),
                                      "only for shape: ellipse (a disk's size is radius)")
            if g.radii is not None:
                if g.placement != "explicit":
                    raise PresetError(s, f"{k}.radii", list(g.radii), "only with placement: explicit")
                if len(g.radii) != g.count or min(g.radii) <= 0:
                    raise PresetError(s, f"{k}.radii", list(g.radii), f"must be {g.count} positive radii (count)")
        else:
            _ellipse_axes(s, g, k)
            if g.elements % 2 == 0:
                raise PresetError(s, f"{k}.elements", g.elements, "must be odd (a host element at the mass centre)")
            if g.radius is not None or g.radii is not None:
                raise PresetError(s, f"{k}.radius", g.radius, "only for shape: disk")
        if g.table is not None:
            if g.placement != "explicit":
                raise PresetError(s, f"{k}.table", g.table, "only with placement: explicit")
            for name in ("positions", "velocities", "angles", "omegas", "radii"):
                if getattr(g, name) is not None:
                    raise PresetError(s, f"{k}.{name}", list(getattr(g, name)),
                                      f"give the grains either in {k}.table or inline, not both")
        elif g.placement == "explicit":
            if g.positions is None:
                raise PresetError(s, f"{k}.positions", None,
                                  "placement: explicit needs positions [[x, y], ...] or a table file")
            for name in ("positions", "velocities", "angles", "omegas"):
                val = getattr(g, name)
                if val is not None and len(val) != g.count:
                    raise PresetError(s, f"{k}.{name}", list(val), f"must have {g.count} entries (count)")
        else:
            for name in ("positions", "velocities", "angles", "omegas", "radii"):
                if getattr(g, name) is not None:
                    raise PresetError(s, f"{k}.{name}", list(getattr(g, name)), "only with placement: explicit")
    if p.measure.window is not None:
        x0, y0, w, h = p.measure.window
        W, H = p.container.width, p.container.height
        if w <= 0 or h <= 0 or x0 < 0 or y0 < 0 or x0 + w > W * (1 + 1e-9) or y0 + h > H * (1 + 1e-9):
            raise PresetError(s, "measure.window", list(p.measure.window),
                              f"must be [x0, y0, width, height] inside the container [0, {W}] x [0, {H}]")


def _common_checks(p: Preset) -> None:
    """The checks every dimension shares: the schedule, the protocol's sections, the contact law."""
    s = p.source
    check_action = schema.value_check("schedule[].action")      # workbench.actions' check
    last = 0.0
    for i, a in enumerate(p.schedule):
        try:
            check_action(a.action, a.value)
        except ValueError as exc:
            raise PresetError(s, f"schedule[{i}].value", a.value, str(exc)) from None
        if a.t < last:
            raise PresetError(s, f"schedule[{i}].t", a.t, f"actions must be in time order (the one before is at {last} s)")
        last = a.t

    def fail(key, value, allowed):
        raise PresetError(s, key, value, allowed)
    for owned in schema.sections_read_by(p.protocol.kind):      # the protocol's own sections' checks
        if owned.check is not None:
            owned.check(p, fail)
    normal_law(p.contact).check(p, fail)
    check_rolling(p.contact.rolling, fail, p.output.exports)
    check_export = schema.value_check("output.exports")      # workbench.exports' check
    for fmt in p.output.exports:
        try:
            check_export(fmt, p.dimension)
        except ValueError as exc:
            fail("output.exports", list(p.output.exports), str(exc))
    _check_packed(p, fail)
    for key, e in (("material.restitution", p.material.restitution),
                   ("container.material.restitution", p.container.material.restitution)):
        check_restitution(p, key, e, fail)


def _check_packed(p: Preset, fail) -> None:
    """stop.packed.rattler_fraction only with rattlers: exclude;
    stop.packed.window_periods: the window is then in bed periods, the seconds' window unset, and the
    bed period needs delta_max / r, one ratio of r (workbench.measure.packed_window)."""
    sp = p.stop.packed
    if sp.rattlers == "include" and sp.rattler_fraction != Packed().rattler_fraction:
        fail("stop.packed.rattler_fraction", sp.rattler_fraction,
             "read only with stop.packed.rattlers: exclude; set that too, or remove this")
    if sp.window_periods is None:
        return
    if sp.window != Packed().window:
        fail("stop.packed.window", sp.window, f"not read when stop.packed.window_periods is set "
             f"({sp.window_periods:g} bed periods); remove one of them")
    if normal_law(p.contact).overlap_per_radius(p.material, 1.0, 1.0, p.material.young) is None:
        fail("stop.packed.window_periods", sp.window_periods,
             f"needs the bed's column overlap delta_max / r, which contact.normal: {p.contact.normal} does not "
             "give as one ratio of r: use contact.normal: hertz, or stop.packed.window in seconds")


def _check_rain(p: Preset, i: int, g: Grains) -> None:
    """placement: rain: one such group, the last; exactly one of rain.rate and rain.mass_rate; the
    region inside the container. Other placements: no rain keys."""
    s, k = p.source, f"grains[{i}]"
    if g.placement != "rain":
        if g.rain != Rain():
            raise PresetError(s, f"{k}.rain", "{...}", f"only with placement: rain (this group is placed {g.placement})")
        return
    if i != len(p.grains) - 1:
        raise PresetError(s, f"{k}.placement", "rain", "a rain group must be the last grain group (one rain group "
                          "a preset; the groups before it are placed at the start)")
    r = g.rain
    if (r.rate is None) == (r.mass_rate is None):
        raise PresetError(s, f"{k}.rain.rate", r.rate, "give exactly one of rain.rate (grains/s) and "
                          "rain.mass_rate (kg/s)")
    if p.dimension == 3:
        _check_rain_3d(p, k, r)
    elif r.region is not None or len(r.velocity) != 2:
        if len(r.velocity) != 2:
            raise PresetError(s, f"{k}.rain.velocity", list(r.velocity), "dimension 2 takes [vx, vy], m/s")
        if len(r.region) != 4:
            raise PresetError(s, f"{k}.rain.region", list(r.region), "dimension 2 takes [x0, x1, y0, y1], m")
        x0, x1, y0, y1 = r.region
        W, H = p.container.width, p.container.height
        if not (0.0 <= x0 < x1 <= W * (1 + 1e-9) and 0.0 <= y0 < y1 <= H * (1 + 1e-9)):
            raise PresetError(s, f"{k}.rain.region", list(r.region),
                              f"must be [x0, x1, y0, y1] with 0 <= x0 < x1 <= {W} and 0 <= y0 < y1 <= {H} "
                              "(inside the container)")
    what, value = r.until
    if what == "height" and value > p.container.height:
        raise PresetError(s, f"{k}.rain.until", {what: value}, f"the height must be within the container "
                          f"(height {p.container.height} m)")


def _check_rain_3d(p: Preset, k: str, r: Rain) -> None:
    """dimension 3's rain: a velocity [vx, vy, vz] (unset: at rest), a region [x0, x1, y0, y1, z0, z1]
    inside the container's bounding box."""
    s = p.source
    if len(r.velocity) != 3 and r.velocity != Rain().velocity:
        raise PresetError(s, f"{k}.rain.velocity", list(r.velocity), "dimension 3 takes [vx, vy, vz], m/s")
    if r.region is None:
        return
    lo, hi = container_3d(p).bounds()
    ok = len(r.region) == 6 and all(
        lo[a] - 1e-9 * (hi[a] - lo[a]) <= r.region[2 * a] < r.region[2 * a + 1] <= hi[a] + 1e-9 * (hi[a] - lo[a])
        for a in range(3))
    if not ok:
        raise PresetError(s, f"{k}.rain.region", list(r.region), "must be [x0, x1, y0, y1, z0, z1], m, with "
                          f"x0 < x1, y0 < y1, z0 < z1 inside the container's bounding box {list(lo)} to {list(hi)}")


def _shown(v):
    return list(v) if isinstance(v, tuple) else v


def _listed(rows) -> list:
    """Rows (tuples) as the lists a preset writes them."""
    return [list(r) if isinstance(r, (tuple, np.ndarray)) else r for r in rows]


def _row_widths(p: Preset, g: Grains, k: str) -> None:
    """A group's inline rows (ROWS) as long as the preset's dimension takes them; 2-D omegas: numbers."""
    d = p.dimension
    for name, (rows, unit) in ROWS.items():
        v = getattr(g, name)
        if v is None or (name == "orientations" and d == 2):   # 2-D orientations: _no_3d_keys
            continue
        flat = not isinstance(v[0], tuple)
        if d not in rows:
            if not flat:
                raise PresetError(p.source, f"{k}.{name}", _listed(v),
                                  f"dimension {d} takes numbers, rad/s (rows {rows[3]}: dimension 3)")
            continue
        if flat:
            raise PresetError(p.source, f"{k}.{name}", list(v), f"dimension {d} takes rows {rows[d]}{unit}")
        if len(v[0]) != rows[d].count(",") + 1:
            raise PresetError(p.source, f"{k}.{name}", _listed(v), f"dimension {d} takes rows {rows[d]}{unit} "
                              f"(these rows have {len(v[0])} numbers)")


def _ellipse_axes(s: str, g: Grains, k: str) -> None:
    """An ellipse group gives semi_axes [a, b], a > b > 0, or size and aspect (each a value,
    [min, max] with 0 < min <= max, or a mapping), not both."""
    drawn = [name for name in ("size", "aspect") if getattr(g, name) is not None]
    if g.semi_axes is not None:
        if drawn:
            raise PresetError(s, f"{k}.{drawn[0]}", _shown(getattr(g, drawn[0])),
                              "give an ellipse group semi_axes [a, b] or size and aspect, not both")
        a, b = g.semi_axes
        if not (a > b > 0):
            raise PresetError(s, f"{k}.semi_axes", list(g.semi_axes), "must be [a, b] with a > b > 0 (a = b: use shape: disk)")
        return
    if not drawn:
        raise PresetError(s, f"{k}.semi_axes", None, "an ellipse group needs semi_axes [a, b], or size and aspect")
    if len(drawn) == 1:
        other = "aspect" if drawn[0] == "size" else "size"
        what = "aspect (a/b > 1)" if other == "aspect" else "size (the equivalent-area radius sqrt(a b), m)"
        raise PresetError(s, f"{k}.{other}", None, f"an ellipse group with {drawn[0]} needs {what} too")
    for name, low in (("size", 0.0), ("aspect", 1.0)):
        v = getattr(g, name)
        if isinstance(v, tuple) and not low < v[0] <= v[1]:
            raise PresetError(s, f"{k}.{name}", list(v), f"must be [min, max] with {low:g} < min <= max")


# keys a placement does not read: setting them would silently do nothing
_UNREAD = {"file": ("count", "shape", "radius", "semi_axes", "size", "aspect", "elements", "angle", "jitter",
                    "spacing"),
           "explicit": ("angle", "spacing"), "random": ("spacing",), "rain": ("spacing", "jitter")}


def _ignored_keys(p: Preset, g: Grains, k: str) -> None:
    """PresetError for a key the group's placement ignores, when it is set away from its default."""
    defaults = Grains()
    for name in _UNREAD.get(g.placement, ()):
        value = getattr(g, name)
        if value != getattr(defaults, name):
            why = {"file": "the grains, their shapes and state come from the run (from_run)",
                   "explicit": "explicit grains take angles (per grain) and their positions",
                   "random": "random placement draws positions, it has no pitch",
                   "rain": "the grains enter at rain.velocity, at positions drawn in rain.region"}[g.placement]
            raise PresetError(p.source, f"{k}.{name}", list(value) if isinstance(value, tuple) else value,
                              f"ignored under placement: {g.placement} ({why}); remove it")


def check_restitution(p: Preset, key: str, e: float | None, fail) -> None:
    """With contact.clip_tensile, a restitution the clipped law can realise (else `fail`)."""
    if e is None or not p.contact.clip_tensile:
        return
    try:
        normal_law(p.contact).beta(e, True)
    except ValueError as exc:
        fail(key, e, str(exc))


# --------------------------------------------------------------------- dimension 3
KINDS_3D = ("pour", "saa", "ica", "ica+saa", "compress")   # the protocols a 3-D bed runs (compress: a box's lid)
_ONLY_3D = "only with dimension: 3"


def _no_3d_keys(p: Preset) -> None:
    """A 2-D preset sets none of the keys only dimension 3 reads."""
    s, c, d = p.source, p.container, Container()
    for name in ("shape", "depth", "radius", "lid", "funnel"):
        if getattr(c, name) != getattr(d, name):
            raise PresetError(s, f"container.{name}", getattr(c, name),
                              f"{_ONLY_3D} (a 2-D container is the box [0, width] x [0, height]; container.walls)")
    if p.render.view is not None:
        raise PresetError(s, "render.view", p.render.view, f"{_ONLY_3D} (a 2-D frame shows the whole box)")
    if p.render.color == "height":
        raise PresetError(s, "render.color", "height", f"{_ONLY_3D}; dimension 2: cluster, speed, contacts, "
                          "orientation, stage")
    if len(p.gravity) != 2:
        raise PresetError(s, "gravity", list(p.gravity), "dimension 2 takes a magnitude or [gx, gy], m/s^2 "
                          "([gx, gy, gz]: only with dimension: 3)")
    if p.measure.window is not None and len(p.measure.window) != 4:
        raise PresetError(s, "measure.window", list(p.measure.window),
                          "dimension 2 takes [x0, y0, width, height], m (6 numbers: only with dimension: 3)")
    for i, g in enumerate(p.grains):
        k = f"grains[{i}]"
        if g.shape not in SHAPES2D:
            raise PresetError(s, f"{k}.shape", g.shape, f"{_ONLY_3D}; dimension 2's shapes: {', '.join(SHAPES2D)}")
        if g.file is not None:
            raise PresetError(s, f"{k}.file", g.file, f"{_ONLY_3D} (shape: clump)")
        if g.rings != Grains().rings:
            raise PresetError(s, f"{k}.rings", g.rings, f"{_ONLY_3D} (shape: oblate or ellipsoid)")
        if g.orientations is not None:
            raise PresetError(s, f"{k}.orientations", _listed(g.orientations),
                              f"{_ONLY_3D} (a 2-D grain's orientation is its angle: angles)")
        if g.semi_axes is not None and len(g.semi_axes) != 2:
            raise PresetError(s, f"{k}.semi_axes", list(g.semi_axes), "an ellipse has [a, b], a > b > 0, m "
                              "(three semi-axes: shape: ellipsoid, dimension: 3)")


# keys dimension 3 does not read, with why (their defaults: the dataclasses'); the lattice tower
# of workbench.bed3d places every 3-D group, at rest, in random orientations
_ONLY_2D_GRAINS = {
    "spacing": "the 3-D lattice's pitch is the grains' bounding diameter and coat, plus 10 %",
    "angle": "3-D grains start in uniformly random orientations (explicit ones: orientations)",
    "size": "an ellipse's size; a 3-D group gives radius (sphere) or semi_axes",
    "aspect": "an ellipse's aspect; a 3-D group gives semi_axes",
    "angles": "a 3-D grain's orientation is a unit quaternion: orientations [[w, x, y, z], ...]"}
PLACEMENTS_3D = ("lattice", "rain", "explicit", "file")
_EXPLICIT_KEYS = ("positions", "velocities", "orientations", "omegas", "radii")   # inline explicit grains
_ONLY_2D_TOP = {
    "container.walls": lambda p: p.container.walls,
    "container.segments": lambda p: p.container.segments,
    "material.mass_model": lambda p: p.material.mass_model,
    "material.thickness": lambda p: p.material.thickness,
    "mixing.solid_fraction": lambda p: p.mixing.solid_fraction}
_WHY_2D_TOP = {
    "container.walls": "a 3-D box has its floor and four sides, a cylinder its mantle and floor "
                       "(container.lid closes the top)",
    "container.segments": "a 3-D container is a box or a cylinder (container.shape)",
    "material.mass_model": "3-D grains are solids (mass = density x volume)",
    "material.thickness": "3-D grains are solids (mass = density x volume)",
    "mixing.solid_fraction": "3-D groups are placed on the lattice tower, not drawn at random"}


def _checks_3d(p: Preset) -> None:
    """dimension: 3: the container (box or cylinder), the grain groups (workbench.bed3d's shapes)
    and no key only dimension 2 reads."""
    s = p.source

    def two_d_only(key, value, why):
        raise PresetError(s, key, _shown(value), f"2-D only (dimension: 2): {why}")
    defaults = Preset()
    for key, get in _ONLY_2D_TOP.items():
        if get(p) != get(defaults):
            two_d_only(key, get(p), _WHY_2D_TOP[key])
    if p.protocol.kind not in KINDS_3D:
        two_d_only("protocol.kind", p.protocol.kind, "dimension 3 runs " + ", ".join(KINDS_3D))
    if p.render.color not in COLOURS_3D:
        two_d_only("render.color", p.render.color, "dimension 3 colours by " + ", ".join(COLOURS_3D))
    if len(p.gravity) != 3:
        raise PresetError(s, "gravity", list(p.gravity), "dimension 3 takes a magnitude (along -z) or "
                          "[gx, gy, gz], m/s^2")
    c, d = p.container, Container()
    if c.periodic and c.shape != "box":
        raise PresetError(s, "container.periodic", list(c.periodic), "only a box has periodic sides "
                          "(a cylinder's mantle is a wall all round); remove it or use shape: box")
    if c.shape == "box":
        if c.radius is not None:
            raise PresetError(s, "container.radius", c.radius, "only for shape: cylinder (a box has width, depth)")
        if c.funnel is not None:
            raise PresetError(s, "container.funnel", c.funnel, "only for shape: cylinder (a hopper is a cylinder "
                              "with a cone down to its outlet)")
    else:
        if c.radius is None:
            raise PresetError(s, "container.radius", None, "a cylinder needs its inner radius, m")
        for name in ("width", "depth"):
            if getattr(c, name) != getattr(d, name):
                raise PresetError(s, f"container.{name}", getattr(c, name),
                                  "only for shape: box (a cylinder has radius and height)")
        if c.funnel is not None:
            check_funnel(container_3d(p), s)
    for i, g in enumerate(p.grains):
        _group_3d(p, i, g)
    if p.measure.window is not None:
        w = p.measure.window
        if len(w) != 6:
            raise PresetError(s, "measure.window", list(w), "dimension 3 takes a box [x0, y0, z0, width, "
                              "depth, height], m")
        lo, hi = container_3d(p).bounds()
        inside = all(w[3 + k] > 0 and w[k] >= lo[k] - 1e-9 * abs(hi[k] - lo[k])
                     and w[k] + w[3 + k] <= hi[k] + 1e-9 * abs(hi[k] - lo[k]) for k in range(3))
        if not inside:
            raise PresetError(s, "measure.window", list(w), "must be [x0, y0, z0, width, depth, height] inside "
                              f"the container's bounding box {list(lo)} to {list(hi)}")


def _placed_3d(p: Preset, i: int, g: Grains) -> None:
    """A 3-D group's placement keys: the 2-D-only ones unset; explicit grains inline (as long as the
    count) or in a table, not both; file: from_run, and none of the keys the run's grains replace."""
    s, k, d = p.source, f"grains[{i}]", Grains()
    for name, why in _ONLY_2D_GRAINS.items():
        if getattr(g, name) != getattr(d, name):
            raise PresetError(s, f"{k}.{name}", _shown(getattr(g, name)), f"2-D only (dimension: 2): {why}")
    if g.placement == "file":
        if g.from_run is None:
            raise PresetError(s, f"{k}.from_run", None, "placement: file needs from_run: a 3-D run directory or "
                              "its final.npz")
        _ignored_keys(p, g, k)
        # shape_model may stay: the run's volumes stand (a live session's continue.yaml names it)
        for name in ("rings", "file"):
            if getattr(g, name) != getattr(d, name):
                raise PresetError(s, f"{k}.{name}", getattr(g, name), "ignored under placement: file (the grains, "
                                  "their shapes and state come from the run (from_run)); remove it")
        _check_rain(p, i, g)
    else:
        for name in ("from_run", "from_group"):
            if getattr(g, name) != getattr(d, name):
                raise PresetError(s, f"{k}.{name}", getattr(g, name), "only with placement: file")
    given = [name for name in _EXPLICIT_KEYS if getattr(g, name) is not None]
    if g.placement != "explicit":
        for name in (["table"] if g.table is not None else []) + given:
            value = getattr(g, name)
            raise PresetError(s, f"{k}.{name}", value if name == "table" else _listed(value),
                              "only with placement: explicit")
        return
    if g.table is not None:
        for name in given:
            raise PresetError(s, f"{k}.{name}", _listed(getattr(g, name)),
                              f"give the grains either in {k}.table or inline, not both")
        return
    if g.positions is None:
        raise PresetError(s, f"{k}.positions", None, "placement: explicit needs positions [[x, y, z], ...] "
                          "or a table file")
    for name in given:
        val = getattr(g, name)
        if name != "radii" and len(val) != g.count:
            raise PresetError(s, f"{k}.{name}", _listed(val), f"must have {g.count} entries (count)")


def container_3d(p: Preset) -> Container3D:
    """The container of a dimension-3 preset: the box [0, width] x [0, depth] x [0, height] or the
    cylinder of `radius` about the z axis, floor at z = 0 (workbench.bed3d.Container3D)."""
    c = p.container
    if c.shape == "box":
        depth = c.depth if c.depth is not None else c.width
        return Container3D("box", lo=(0.0, 0.0, 0.0), hi=(c.width, depth, c.height), lid=c.lid,
                           periodic=tuple(c.periodic))
    funnel = None if c.funnel is None else \
        (math.radians(c.funnel["half_angle"]), c.funnel["outlet"], c.funnel["height"])
    return Container3D("cylinder", radius=c.radius, height=c.height, lid=c.lid, funnel=funnel)


def _group_3d(p: Preset, i: int, g: Grains) -> None:
    s, k, d = p.source, f"grains[{i}]", Grains()
    if g.placement not in PLACEMENTS_3D:
        raise PresetError(s, f"{k}.placement", g.placement, "2-D only (dimension: 2): 3-D groups are placed on "
                          "the lattice tower (workbench.bed3d; lattice), rained in (rain), where given (explicit) "
                          "or as a 3-D run left them (file)")
    _row_widths(p, g, k)
    _placed_3d(p, i, g)
    if g.placement == "file":
        return
    if g.shape in SHAPES2D:
        raise PresetError(s, f"{k}.shape", g.shape, "2-D only (dimension: 2); dimension 3's shapes: "
                          + ", ".join(SHAPES3D) + (" (disk is also the default: a 3-D group names its shape)"
                                                   if g.shape == d.shape else ""))
    _check_rain(p, i, g)
    if g.placement == "rain" and g.jitter is not None:
        raise PresetError(s, f"{k}.jitter", g.jitter, "only for placement: lattice or explicit (a rain group "
                          "enters at rain.velocity)")
    keys = {"sphere": ("radius",), "prolate": ("semi_axes", "elements"), "oblate": ("semi_axes", "rings"),
            "ellipsoid": ("semi_axes", "rings"), "clump": ("file",)}[g.shape]
    for name in ("radius", "semi_axes", "elements", "rings", "file"):
        if name not in keys and getattr(g, name) != getattr(d, name):
            owners = [sh for sh, ks in (("sphere", ("radius",)), ("prolate", ("semi_axes", "elements")),
                                        ("oblate", ("semi_axes", "rings")), ("ellipsoid", ("semi_axes", "rings")),
                                        ("clump", ("file",))) if name in ks]
            raise PresetError(s, f"{k}.{name}", _shown(getattr(g, name)),
                              f"only for shape: {' or '.join(owners)} (this group is shape: {g.shape})")
    if g.radii is not None:
        if g.shape != "sphere":
            raise PresetError(s, f"{k}.radii", list(g.radii),
                              "only for shape: sphere (explicit spheres without radius)")
        if g.radius is not None:
            raise PresetError(s, f"{k}.radii", list(g.radii), "give a sphere group radius or radii, not both")
        if len(g.radii) != g.count or min(g.radii) <= 0:
            raise PresetError(s, f"{k}.radii", list(g.radii), f"must be {g.count} positive radii (count), m")
    if g.shape == "sphere":
        if g.radius is None and g.radii is None and g.table is None:
            raise PresetError(s, f"{k}.radius", None, "a sphere group needs radius: a value, [min, max] or a "
                              "distribution mapping, m (explicit: or radii, or a table's radius column)")
        if isinstance(g.radius, tuple) and not 0 < g.radius[0] <= g.radius[1]:
            raise PresetError(s, f"{k}.radius", list(g.radius), "must be [min, max] with 0 < min <= max")
    elif g.shape == "clump":
        if g.file is None:
            raise PresetError(s, f"{k}.file", None, "a clump group needs file: a CSV of x,y,z,r (m) a sphere")
        try:
            read_clump(g.file)
        except WorkbenchError as exc:
            raise PresetError(s, f"{k}.file", g.file, str(exc)) from None
    else:
        want = {"prolate": ("[a, b]", "a > b > 0"), "oblate": ("[a, c]", "a > c > 0"),
                "ellipsoid": ("[a, b, c]", "a > b > c > 0")}[g.shape]
        v = g.semi_axes
        n = 3 if g.shape == "ellipsoid" else 2
        if v is None or len(v) != n or not all(v[j] > v[j + 1] for j in range(n - 1)) or not v[-1] > 0:
            article = "an" if g.shape[0] in "aeiou" else "a"
            raise PresetError(s, f"{k}.semi_axes", _shown(v), f"{article} {g.shape} group needs semi_axes "
                              f"{want[0]} with {want[1]}, m")
        lo, hi = LENGTH_RANGE
        if not all(lo <= x <= hi for x in v):
            raise PresetError(s, f"{k}.semi_axes", _shown(v), f"each within {lo:g} to {hi:g} m (the grain's "
                              "volume and inertia in floating point)")
