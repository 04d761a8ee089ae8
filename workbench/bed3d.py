"""From 3-D grain groups to a bed: shapes, a lattice tower in a box or cylinder, topology, walls (NumPy).

The 3-D counterpart of `workbench.bed`: grains are rigid clusters of spheres
(`workbench.shapes3d`), placed without overlap on a square lattice stacked layer
on layer from the container's floor (the 2-D lattice's rows taken to 3-D: a
pitch of the group's largest bounding diameter, its coat clearance and a gap of
LATTICE_GAP of it), each group above the one before. Every grain gets a
uniformly random orientation (`random_quaternions`) and random velocities of
its group's `jitter` (normal components; a tower of grains at rest would fall
into straight columns). All draws come from one generator seeded by the bed's
seed, in a fixed order (sizes group by group, then the orientations, then the
velocities), so a seed gives the same bed.

Engine interface (fields/options.py Topology, the 3-D World state):
element_offset (m, 3) body-frame (principal-frame) offsets, cluster_inertia
(n, 3) principal moments; orientation (n, 4) unit quaternions (w, x, y, z),
body -> world, v_world = q v_body q* (fields/rotation3d.py). Walls are rows
[kind, px, py, pz, ux, uy, uz, radius]: kind 0 a plane through p with unit
normal u into the bed, kind 1 the inside of a cylinder of `radius` about the
axis through p along u; with a funnel the rows take a ninth column, kind 2 the
inside of a cone with its apex at p opening along u, cut at the outlet of
`radius`, the ninth its half angle (rad; 0 for the other kinds). Gravity is along -z.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fields.options import Topology

from .distributions import DistributionError, size_distribution
from .errors import PresetError
from .physics import rotation_matrices
from .shapes3d import GrainShape3D, make_clump, make_ellipsoid, make_sphere, read_clump

SHAPES3D = ("sphere", "prolate", "oblate", "ellipsoid", "clump")   # Bed3D.cluster_shape indexes this
CONTAINERS3D = ("box", "cylinder")
PERIODIC_AXES3D = ("x", "y")  # the axes a box may wrap (z holds the floor and gravity)
PLANE, CYLINDER, CONE = 0, 1, 2   # a wall row's kind (fields/walls.py WALL_KINDS_3D)
WALL_COLUMNS = 8             # [kind, px, py, pz, ux, uy, uz, radius]
CONE_COLUMNS = 9             # ... and a cone's half angle, rad (the rows of a container with a funnel)
LATTICE_GAP = 0.1            # the lattice's gap between neighbours' bounding spheres, x their pitch
                             # (workbench.bed's lattice rows: 0.1 of the extent)
SIZE_MASS_EXPONENT = 3       # a sphere's mass goes as r^3 (by-mass size distributions)
CELLS_MAX = 1e8              # a container's bounding box at most this many cubes of the largest grain's
                             # diameter: the lattice's layers and the engine's neighbour grid hold about one
                             # entry a cube (a box given in mm, 1000 times too long, asks for 10^9 times as many)


# ------------------------------------------------------------------ input
@dataclass(frozen=True)
class Container3D:
    """A box [lo, hi] (open top unless lid) or a cylinder of `radius` about the z axis through
    (0, 0), its floor at z = 0 and `height` tall (a lid closes it at z = height)."""
    kind: str = "box"                  # "box" or "cylinder"
    lo: tuple = (0.0, 0.0, 0.0)        # box: lower corner, m
    hi: tuple | None = None            # box: upper corner, m (hi z: the tower's ceiling)
    radius: float | None = None        # cylinder: inner radius, m
    height: float | None = None        # cylinder: height above its floor, m
    lid: bool = False                  # a plane closing the top
    periodic: tuple = ()               # box: the axes that wrap, from PERIODIC_AXES3D (no side walls
                                       # there; a grain leaving at hi comes back at lo)
    funnel: tuple | None = None        # cylinder: (half angle from the axis, rad; outlet radius, m;
                                       # the outlet's height above the floor, m): a cone down to the outlet

    @property
    def funnel_apex(self) -> float:
        """z of the funnel's apex, m: the outlet's height less outlet / tan(half angle)."""
        a, outlet, h = self.funnel
        return float(h - outlet / math.tan(a))

    @property
    def funnel_rim(self) -> float:
        """z where the funnel meets the cylinder's mantle, m: the outlet's height plus
        (radius - outlet) / tan(half angle)."""
        a, outlet, h = self.funnel
        return float(h + (self.radius - outlet) / math.tan(a))

    @property
    def tower_base(self) -> float:
        """z the lattice tower stands on, m: the floor, or the funnel's rim (the tower above the cone)."""
        return self.funnel_rim if self.funnel is not None else self.floor

    @property
    def floor(self) -> float:
        """z of the floor, m."""
        return float(self.lo[2]) if self.kind == "box" else 0.0

    @property
    def top(self) -> float:
        """z of the top (the lid, or where the tower must end), m."""
        return float(self.hi[2]) if self.kind == "box" else float(self.height)

    def walls(self) -> np.ndarray:
        """The wall rows (k, 8): box, floor then x-, x+, y-, y+ sides (then the lid); cylinder, the
        mantle then the floor (then the lid); with a funnel (k, 9), the cone last."""
        if self.kind == "box":
            return box_walls(self.lo, self.hi, self.lid, self.periodic)
        rows = cylinder_walls(self.radius, self.height, self.lid)
        if self.funnel is None:
            return rows
        a, outlet, _ = self.funnel
        cone = [CONE, 0.0, 0.0, self.funnel_apex, 0.0, 0.0, 1.0, float(outlet), float(a)]
        return np.vstack([np.column_stack([rows, np.zeros(len(rows))]), cone])

    @property
    def periods(self) -> tuple[float, float, float]:
        """(Lx, Ly, Lz), m: a periodic axis's extent, 0 along a walled one (z holds the floor)."""
        if self.kind != "box":
            return (0.0, 0.0, 0.0)
        return tuple(float(self.hi[k] - self.lo[k]) if a in self.periodic else 0.0
                     for k, a in enumerate("xyz"))

    def bounds(self) -> tuple[tuple, tuple]:
        """The container's bounding box (lo, hi), m: a box's corners; a cylinder's [-radius, radius]^2
        x [0, height]."""
        if self.kind == "box":
            return tuple(float(v) for v in self.lo), tuple(float(v) for v in self.hi)
        r = float(self.radius)
        return (-r, -r, 0.0), (r, r, float(self.height))

    def floor_area(self) -> float:
        """The floor's area, m^2: a packed bed of solid volume V at solid fraction phi stands
        V / (phi x floor_area) deep (the ICA's D, without wall friction)."""
        if self.kind == "box":
            return float((self.hi[0] - self.lo[0]) * (self.hi[1] - self.lo[1]))
        return math.pi * self.radius ** 2

    def fill_height(self, depth: float) -> float:
        """The top of a bed `depth` deep over the floor (its bulk volume V = depth x floor_area), m:
        floor + depth; a hopper fills its cone first, the truncated cone from the outlet z_o up to
        z holding pi tan^2(a) ((z - z_A)^3 - (z_o - z_A)^3) / 3 (z_A the apex), then the cylinder
        above the rim z_R (the bulk below the outlet, between it and the floor, is not counted)."""
        if self.funnel is None:
            return self.floor + depth
        a, outlet, _ = self.funnel
        t = math.tan(a)
        z_a, z_r = self.funnel_apex, self.funnel_rim
        bulk = depth * self.floor_area()
        below = (outlet / t) ** 3   # (z_o - z_A)^3
        cone = math.pi * t * t * ((z_r - z_a) ** 3 - below) / 3.0
        if bulk <= cone:
            return z_a + (below + 3.0 * bulk / (math.pi * t * t)) ** (1.0 / 3.0)
        return z_r + (bulk - cone) / self.floor_area()

    def volume(self) -> float:
        """The container's inner volume up to its top, m^3."""
        return self.floor_area() * (self.top - self.floor)


@dataclass(frozen=True)
class Grains3D:
    """One grain group: `count` grains of one shape kind."""
    count: int
    shape: str = "sphere"              # one of SHAPES3D
    radius: object = None              # sphere: a value, [min, max] or a distribution mapping
                                       # (workbench.distributions; by mass as r^3), m
    semi_axes: tuple | None = None     # prolate (a, b), a > b; oblate (a, c), a > c; ellipsoid (a, b, c), m
    elements: int = 9                  # prolate: spheres on the axis (shapes3d.make_prolate)
    rings: int = 3                     # oblate, ellipsoid: rings of the medial placement
    clump: str | None = None           # clump: a CSV of x,y,z,r (shapes3d.read_clump)
    shape_model: str = "target"        # spheroids, ellipsoids: "target" or "union" mass properties
    jitter: float = 0.0                # std of each initial velocity component, m/s (a lattice tower
                                       # of grains at rest falls into straight columns)
    rain: tuple | None = None          # placement rain: every grain's velocity at insertion (vx, vy, vz),
                                       # m/s; off the tower, its positions NaN and its orientations
                                       # drawn as it enters (workbench.insertion); None: on the tower
    placement: str = "lattice"         # lattice (the tower, or rain with `rain`), explicit or file
    positions: np.ndarray | None = None     # explicit: (count, 3) centres, m
    orientations: np.ndarray | None = None  # explicit: (count, 4) quaternions (w, x, y, z), body -> world
                                            # (normalised; None: random_quaternions, after the tower's)
    velocities: np.ndarray | None = None    # explicit: (count, 3) m/s (None: at rest), jitter added
    omegas: np.ndarray | None = None        # explicit: (count, 3) world frame, rad/s (None: 0)
    radii: np.ndarray | None = None         # explicit spheres: (count,) radii, m (None: from radius)
    table: str | None = None           # explicit: the table file the rows came from (errors name it)
    state: dict | None = None          # file: the group's grains as a 3-D run left them (file_state)


# ------------------------------------------------------------------ output
@dataclass(frozen=True)
class Bed3D:
    topology: Topology             # element_offset (m, 3), cluster_inertia (n, 3)
    position: np.ndarray           # (n, 3) initial mass centres, m
    orientation: np.ndarray        # (n, 4) unit quaternions (w, x, y, z), body -> world
    velocity: np.ndarray           # (n, 3) m/s
    omega: np.ndarray              # (n, 3) rad/s, world frame
    cluster_group: np.ndarray      # (n,) grain group index
    cluster_shape: np.ndarray      # (n,) index into SHAPES3D
    cluster_semi_axes: np.ndarray  # (n, 3) (a, b, c), m (spheres: r, r, r; clumps: of the equivalent ellipsoid)
    cluster_volume: np.ndarray     # (n,) the volume the solid fraction counts (GrainShape3D.volume), m^3
    cluster_union_volume: np.ndarray   # (n,) the volume of each grain's union of spheres, m^3
    walls: np.ndarray              # (k, 8) wall rows
    container: Container3D
    shapes: list                   # per group: a representative GrainShape3D

    dim = 3

    @property
    def periodic(self) -> tuple:
        """The axes that wrap (Container3D.periodic; the run layer reads Bed.periodic)."""
        return tuple(self.container.periodic)

    @property
    def cluster_measure(self) -> np.ndarray:
        """Each grain's size as the solid fraction counts it: its volume, m^3 (2-D: area)."""
        return self.cluster_volume

    @property
    def period(self) -> float:
        """The x period, m, or 0 (the run layer reads Bed.period; `periods` has every axis's)."""
        return self.container.periods[0]

    @property
    def periods(self) -> tuple[float, float, float]:
        """(Lx, Ly, Lz), m, 0 along a walled axis (Container3D.periods): the engine's periods and
        the measurement's images."""
        return self.container.periods

    @property
    def n_clusters(self) -> int:
        return self.topology.n_clusters

    @property
    def n_elements(self) -> int:
        return self.topology.n_elements

    def equivalent_diameter(self) -> np.ndarray:
        """(6 V / pi)^(1/3) per cluster, the diameter of the sphere of its volume, m."""
        return np.cbrt(6.0 * self.cluster_volume / math.pi)

    def grid_bounds(self, pad: float) -> tuple:
        """The neighbour grid's extent (x0, y0, z0, x1, y1, z1), m: the container's bounding box (the
        lattice tower stands inside it), `pad` beyond on every side; along a periodic axis exactly
        the period (the grid's cells tile it, fields/grid.py)."""
        lo, hi = self.container.bounds()
        per = self.periods
        lo = [lo[k] - (0.0 if per[k] else pad) for k in range(3)]
        hi = [hi[k] + (0.0 if per[k] else pad) for k in range(3)]
        return (*lo, *hi)

    def element_positions(self) -> np.ndarray:
        """(m, 3) each element's centre, m: its cluster's centre plus its offset turned to the world."""
        t = self.topology
        return element_positions(t, self.position, self.orientation)

    def solid_fraction_inputs(self) -> dict:
        """The arguments workbench.measure3d's window solid fractions take besides the window:
        centres, radii (the elements'), and for `window_solid_fraction_clusters` cluster,
        union_volume and volume (each grain's). A bed of spheres alone (one element a grain)
        is exact with `window_solid_fraction(centres, radii, lo, hi)`."""
        return {"centres": self.element_positions(), "radii": self.topology.element_radius.copy(),
                "cluster": self.topology.element_cluster.copy(),
                "union_volume": self.cluster_union_volume.copy(), "volume": self.cluster_volume.copy()}


# ------------------------------------------------------------------ rotations
def random_quaternions(n: int, rng: np.random.Generator) -> np.ndarray:
    """n unit quaternions (w, x, y, z) uniform on SO(3) (the Haar measure), from three uniforms each.

    Shoemake, "Uniform random rotations", Graphics Gems III (1992) 124-132: with u1, u2, u3
    uniform on [0, 1), q = (sqrt(1 - u1) sin 2 pi u2, sqrt(1 - u1) cos 2 pi u2, sqrt(u1) sin 2 pi u3,
    sqrt(u1) cos 2 pi u3) is uniform on the unit 3-sphere, so the rotation it gives is uniform.
    """
    u = rng.random((n, 3))
    a, b = np.sqrt(1.0 - u[:, 0]), np.sqrt(u[:, 0])
    t2, t3 = 2.0 * math.pi * u[:, 1], 2.0 * math.pi * u[:, 2]
    return np.stack([a * np.sin(t2), a * np.cos(t2), b * np.sin(t3), b * np.cos(t3)], axis=1)


def element_positions(topology: Topology, position: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """(m, 3) element centres, m: x_cluster + R(q) offset for every element."""
    owner = topology.element_cluster
    rot = rotation_matrices(orientation)[owner]
    return np.asarray(position, dtype=np.float64)[owner] + np.einsum("mij,mj->mi", rot, topology.element_offset)


# ------------------------------------------------------------------ walls
def box_walls(lo, hi, lid: bool = False, periodic=()) -> np.ndarray:
    """The planes of the box [lo, hi] (m), normals inward: floor, x-, x+, y-, y+ (and the lid);
    no sides along the `periodic` axes."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c = 0.5 * (lo + hi)
    faces = [((c[0], c[1], lo[2]), (0, 0, 1))]
    if "x" not in periodic:
        faces += [((lo[0], c[1], c[2]), (1, 0, 0)), ((hi[0], c[1], c[2]), (-1, 0, 0))]
    if "y" not in periodic:
        faces += [((c[0], lo[1], c[2]), (0, 1, 0)), ((c[0], hi[1], c[2]), (0, -1, 0))]
    if lid:
        faces.append(((c[0], c[1], hi[2]), (0, 0, -1)))
    return np.array([[PLANE, *p, *u, 0.0] for p, u in faces], dtype=np.float64)


def cylinder_walls(radius: float, height: float, lid: bool = False) -> np.ndarray:
    """The cylinder of `radius` about the z axis through (0, 0) and its floor at z = 0 (and a lid at
    z = height), m."""
    rows = [[CYLINDER, 0, 0, 0, 0, 0, 1, radius], [PLANE, 0, 0, 0, 0, 0, 1, 0]]
    if lid:
        rows.append([PLANE, 0, 0, height, 0, 0, -1, 0])
    return np.array(rows, dtype=np.float64)


def wall_distance(walls: np.ndarray, points) -> np.ndarray:
    """(m, k) the distance of each point inside the container from each wall's surface, m
    (negative: beyond it): a plane, (x - p) . u; a cylinder, radius - |(x - p) - ((x - p) . u) u|;
    a cone, the distance to its truncated surface (fields/walls.py cone_vector: the foot on the
    point's own generator at slant max(z cos a + rho sin a, outlet / sin a)), negative outside
    the cone (rho > z tan a)."""
    x = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    walls = np.asarray(walls, dtype=np.float64)
    walls = walls.reshape(-1, walls.shape[-1] if walls.size else WALL_COLUMNS)
    d = x[:, None, :] - walls[None, :, 1:4]
    u = walls[None, :, 4:7]
    along = np.einsum("mkj,mkj->mk", d, u)
    radial = np.linalg.norm(d - along[..., None] * u, axis=2)
    out = np.where(walls[None, :, 0] == CYLINDER, walls[None, :, 7] - radial, along)
    for k in np.flatnonzero(walls[:, 0] == CONE):
        out[:, k] = cone_geometry(x, walls[k])[0]
    return out


def cone_geometry(points, row) -> tuple[np.ndarray, np.ndarray]:
    """The distance (m, negative outside the cone: rho > z tan a) of points (m, 3) from a cone row's
    truncated surface and the unit normals from the surface towards the bed's side. The foot lies
    on the point's own generator at the slant s = max(z cos a + rho sin a, outlet / sin a), z
    along the axis from the apex, rho off it (fields/walls.py cone_vector, the engine's)."""
    x = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    apex, u, outlet, a = np.asarray(row[1:4]), np.asarray(row[4:7]), float(row[7]), float(row[8])
    rel = x - apex
    along = rel @ u
    radial = rel - along[:, None] * u
    rho = np.linalg.norm(radial, axis=1)
    e = np.where(rho[:, None] > 0, radial / np.where(rho > 0, rho, 1.0)[:, None], _normal_to(u))
    s = np.maximum(along * math.cos(a) + rho * math.sin(a), outlet / math.sin(a))
    d = rel - s[:, None] * (math.cos(a) * u + math.sin(a) * e)
    gap = np.linalg.norm(d, axis=1)
    sign = np.where(rho <= along * math.tan(a), 1.0, -1.0)
    inward = math.sin(a) * u - math.cos(a) * e               # the surface's normal into the cone
    normal = np.where(gap[:, None] > 0, sign[:, None] * d / np.where(gap > 0, gap, 1.0)[:, None], inward)
    return sign * gap, normal


def _normal_to(u) -> np.ndarray:
    """A unit vector normal to the unit vector u."""
    t = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    return t / np.linalg.norm(t)


# ------------------------------------------------------------------ building
def build_bed3d(groups, container: Container3D, density: float, seed: int = 0, coat_ratio: float = 0.0,
                source: str = "<bed3d>", arrangement: str = "layers") -> Bed3D:
    """Shapes, positions, orientations, topology and walls of the 3-D bed, its groups in their order.

    groups: Grains3D each; density: the grains' material, kg/m^3; coat_ratio: d_c / r of the
    protocol's coats, so the lattice keeps coated grains apart too (a coat is at most d_c / r
    times the grain's largest element radius), or a callable taking the grains' total volume
    (m^3, GrainShape3D.volume, once their sizes are drawn) and returning it (the ICA's ratio
    depends on the bed's depth). arrangement: "layers", each lattice group's tower above the one
    before, or "mixed", every lattice grain on one tower (the pitch of the largest grain) at sites
    in a random order (a permutation drawn after the sizes). A `file` group (a run's state,
    exactly) raises the tower's base to its top; an `explicit` group's grains stand where given
    (checked: `check_explicit`), in random orientations drawn after the tower's where none are
    given. Bad input: PresetError naming `source` and the key.
    """
    _check_container(container, source)
    if not (isinstance(density, (int, float)) and density > 0 and math.isfinite(density)):
        raise PresetError(source, "material.density", density, "must be a positive density, kg/m^3")
    groups = tuple(groups)
    if not groups:
        raise PresetError(source, "grains", [], "must list at least one grain group")
    rng = np.random.default_rng(seed)
    group_shapes = [file_shapes(g.state) if g.placement == "file" else _group_shapes(g, i, density, rng, source)
                    for i, g in enumerate(groups)]
    _check_scale(container, max(max(s.bounding_radius for s in shapes) for shapes in group_shapes), source)
    if callable(coat_ratio):
        coat_ratio = coat_ratio(float(sum(s.volume for shapes in group_shapes for s in shapes)))
    if not (coat_ratio >= 0 and math.isfinite(coat_ratio)):
        raise PresetError(source, "coat_ratio", coat_ratio, "must be a non-negative d_c / r")
    if arrangement not in ("layers", "mixed"):
        raise PresetError(source, "mixing.arrangement", arrangement, "must be layers or mixed")
    # a rain group (the last, workbench.preset) stays off the tower: it enters over time
    towered = [k for k, g in enumerate(groups) if g.rain is None and g.placement == "lattice"]
    pos: dict = {}
    z_base = container.tower_base
    for i, g in enumerate(groups):
        shapes = group_shapes[i]
        if g.placement == "file":
            pos[i] = g.state["position"]
            z_base = max(z_base, float(np.max(pos[i][:, 2] + [s.bounding_radius for s in shapes])))
        elif g.placement == "explicit":
            pos[i] = np.asarray(g.positions, dtype=np.float64).reshape(-1, 3)
        elif i in towered and arrangement == "layers":
            clearance = 2.0 * coat_ratio * max(float(np.max(s.radii)) for s in shapes)
            pos[i] = _tower(i, shapes, container, z_base, clearance, source)
            z_base = float(np.max(pos[i][:, 2] + [s.bounding_radius for s in shapes]))
        elif i in towered and i == towered[0]:   # mixed: every lattice grain at once, where the first comes
            every = [s for k in towered for s in group_shapes[k]]
            clearance = 2.0 * coat_ratio * max(float(np.max(s.radii)) for s in every)
            sites = _tower(0, every, container, z_base, clearance, source)[rng.permutation(len(every))]
            for k, part in zip(towered, np.split(sites, np.cumsum([len(group_shapes[k]) for k in towered])[:-1])):
                pos[k] = part
    sizes = [len(group_shapes[k]) for k in towered]
    q = dict(zip(towered, np.split(random_quaternions(sum(sizes), rng), np.cumsum(sizes)[:-1])))
    # each lattice group's velocity jitter, drawn after the orientations (no draw for a group without)
    vel = {k: rng.normal(0.0, groups[k].jitter, (len(group_shapes[k]), 3)) if groups[k].jitter > 0
           else np.zeros((len(group_shapes[k]), 3)) for k in towered}
    om: dict = {}
    for i, g in enumerate(groups):
        m = len(group_shapes[i])
        if g.placement == "file":
            f = g.state
            q[i], vel[i], om[i] = f["orientation"], f["velocity"], f["omega"]
        elif g.placement == "explicit":   # after the tower's draws: a lattice bed's draws stay as they were
            q[i] = (explicit_quaternions(g, i, source) if g.orientations is not None
                    else random_quaternions(m, rng))
            v = np.zeros((m, 3)) if g.velocities is None else np.asarray(g.velocities, dtype=np.float64)
            vel[i] = v + rng.normal(0.0, g.jitter, (m, 3)) if g.jitter > 0 else v
            om[i] = np.zeros((m, 3)) if g.omegas is None else np.asarray(g.omegas, dtype=np.float64)
        elif g.rain is not None:
            pos[i], q[i] = np.full((m, 3), np.nan), np.full((m, 4), np.nan)
            vel[i] = np.tile(np.asarray(g.rain, dtype=np.float64), (m, 1))
        om.setdefault(i, np.zeros((m, 3)))
    shapes_all = [s for shapes in group_shapes for s in shapes]
    n = len(shapes_all)
    counts = np.array([s.n_elements for s in shapes_all])
    end = np.cumsum(counts)
    topo = Topology(
        cluster_start=end - counts, cluster_end=end,
        cluster_mass=np.array([s.mass for s in shapes_all]),
        cluster_inertia=np.array([s.inertia for s in shapes_all]),
        element_cluster=np.repeat(np.arange(n), counts),
        element_offset=np.concatenate([s.offsets for s in shapes_all]),
        element_radius=np.concatenate([s.radii for s in shapes_all]))
    order = range(len(groups))
    bed = Bed3D(
        topology=topo, position=np.concatenate([pos[i] for i in order]),
        orientation=np.concatenate([q[i] for i in order]),
        velocity=np.concatenate([vel[i] for i in order]), omega=np.concatenate([om[i] for i in order]),
        cluster_group=np.concatenate([np.full(len(group_shapes[i]), i) for i in order]),
        cluster_shape=np.array([SHAPES3D.index(s.kind) for s in shapes_all]),
        cluster_semi_axes=np.array([s.axes for s in shapes_all], dtype=np.float64),
        cluster_volume=np.array([s.volume for s in shapes_all]),
        cluster_union_volume=np.array([s.union_volume for s in shapes_all]),
        walls=container.walls(), container=container, shapes=[shapes[0] for shapes in group_shapes])
    if any(g.placement == "explicit" for g in groups):
        check_explicit(bed, groups, source)
    return bed


def _check_container(c: Container3D, source: str) -> None:
    if c.kind not in CONTAINERS3D:
        raise PresetError(source, "container.kind", c.kind, f"must be one of {', '.join(CONTAINERS3D)}")
    bad = [a for a in c.periodic if a not in PERIODIC_AXES3D]
    if bad or (c.periodic and c.kind != "box"):
        raise PresetError(source, "container.periodic", list(c.periodic),
                          f"a box may wrap {' and '.join(PERIODIC_AXES3D)} (z holds the floor)" if bad else
                          "only a box has periodic sides (a cylinder's mantle is a wall all round)")
    if c.funnel is not None and c.kind != "cylinder":
        raise PresetError(source, "container.funnel", c.funnel, "only a cylinder has a funnel (shape: cylinder)")
    if c.kind == "box":
        ok = (c.hi is not None and len(c.lo) == 3 and len(c.hi) == 3
              and all(math.isfinite(a) and math.isfinite(b) and b > a for a, b in zip(c.lo, c.hi)))
        if not ok:
            raise PresetError(source, "container.hi", None if c.hi is None else list(c.hi),
                              f"a box needs hi = [x, y, z] above lo = {list(c.lo)} on every axis, m")
        if any(c.lo[PERIODIC_AXES3D.index(a)] != 0.0 for a in c.periodic):
            raise PresetError(source, "container.lo", list(c.lo), "a periodic axis spans [0, L): lo must be 0 "
                              "along " + " and ".join(c.periodic))
        return
    for key, v in (("radius", c.radius), ("height", c.height)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
            raise PresetError(source, f"container.{key}", v, "a cylinder needs a positive radius and height, m")
    if c.funnel is not None:
        check_funnel(c, source)


def _check_scale(c: Container3D, bounding_radius: float, source: str) -> None:
    """PresetError naming the container's longest length (in grain diameters) unless its bounding
    box holds at most CELLS_MAX cubes of the largest grain's bounding diameter."""
    d = 2.0 * bounding_radius
    lo, hi = c.bounds()
    spans = [max(1.0, (hi[k] - lo[k]) / d) for k in range(3)]
    if math.prod(spans) <= CELLS_MAX:
        return
    if c.kind == "box":
        k = int(np.argmax(spans))
        key, value = f"container.{('width', 'depth', 'height')[k]}", hi[k] - lo[k]
    else:
        key, value = ("container.radius", c.radius) if spans[0] >= spans[2] else ("container.height", c.height)
    raise PresetError(source, key, value, f"the container spans {spans[0]:.3g} x {spans[1]:.3g} x {spans[2]:.3g} "
                      f"diameters of its largest grain ({d:.4g} m): at most {CELLS_MAX:.0e} of them in all "
                      "(are the lengths in m?)")


def check_funnel(c: Container3D, source: str) -> None:
    """A funnel: 0 < half angle < pi/2, 0 < outlet < radius, 0 <= outlet height, rim below the top."""
    a, outlet, h = c.funnel
    if not 0.0 < a < 0.5 * math.pi:
        raise PresetError(source, "container.funnel.half_angle", math.degrees(a),
                          "must be 0 < half_angle < 90 (degrees from the axis)")
    if not 0.0 < outlet < c.radius:
        raise PresetError(source, "container.funnel.outlet", outlet,
                          f"must be 0 < outlet < container.radius ({c.radius} m): the outlet's radius, m")
    if not 0.0 <= h or not c.funnel_rim < c.height:
        raise PresetError(source, "container.funnel.height", h,
                          f"the outlet's height above the floor, m: >= 0, with the cone's rim (z = "
                          f"{c.funnel_rim:.4g} m) below container.height ({c.height} m)")


def _group_shapes(g: Grains3D, i: int, density: float, rng, source: str) -> list[GrainShape3D]:
    """Each grain's shape: spheres' radii drawn from their distribution (or one size); one shape
    for a spheroid, ellipsoid or clump group."""
    key = f"grains[{i}]"
    if isinstance(g.count, bool) or not isinstance(g.count, (int, np.integer)) or g.count < 1:
        raise PresetError(source, f"{key}.count", g.count, "must be a whole number of grains >= 1")
    if g.shape not in SHAPES3D:
        raise PresetError(source, f"{key}.shape", g.shape, f"must be one of {', '.join(SHAPES3D)}")
    if g.shape == "sphere" and g.radii is not None:   # explicit spheres' own radii (checked by the preset)
        return _spheres(np.asarray(g.radii, dtype=np.float64), density)
    if g.shape == "sphere":
        try:
            if g.radius is None:
                raise DistributionError(f"{key}.radius", None, "a sphere group needs a radius: a value, "
                                        "[min, max] or a distribution mapping, m")
            if not isinstance(g.radius, (dict, list, tuple)) and not (
                    isinstance(g.radius, (int, float)) and not isinstance(g.radius, bool)
                    and g.radius > 0 and math.isfinite(g.radius)):
                raise DistributionError(f"{key}.radius", g.radius, "must be a positive radius, m, [min, max] "
                                        "or a distribution mapping")
            if isinstance(g.radius, (list, tuple)) and not (
                    len(g.radius) == 2 and all(isinstance(v, (int, float)) and v > 0 for v in g.radius)
                    and g.radius[1] >= g.radius[0]):
                raise DistributionError(f"{key}.radius", list(g.radius), "[min, max] needs 0 < min <= max, m")
            dist = size_distribution(g.radius, f"{key}.radius", SIZE_MASS_EXPONENT)
        except DistributionError as exc:
            raise PresetError(source, exc.key, exc.value, exc.allowed) from None
        radii = dist.draw(g.count, rng) if dist is not None else np.full(g.count, float(g.radius))
        return _spheres(radii, density)
    if g.shape_model not in ("target", "union"):
        raise PresetError(source, f"{key}.shape_model", g.shape_model, "must be target or union")
    if g.shape == "clump":
        if g.clump is None:
            raise PresetError(source, f"{key}.clump", None, "a clump group needs a CSV of x,y,z,r (m) a sphere")
        centres, radii = read_clump(Path(g.clump))
        return [make_clump(centres, radii, density)] * g.count
    semi = _semi_axes(g, key, source)
    kw = {"n_elements": g.elements} if g.shape == "prolate" else {"rings": g.rings}
    for name, v in kw.items():
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (2 if name == "n_elements" else 1):
            raise PresetError(source, f"{key}.{'elements' if name == 'n_elements' else 'rings'}", v,
                              "must be a whole number >= 2 (spheres on the axis)" if name == "n_elements"
                              else "must be a whole number >= 1 (rings of spheres)")
    return [make_ellipsoid(*semi, density, shape_model=g.shape_model, **kw)] * g.count


def _spheres(radii: np.ndarray, density: float) -> list[GrainShape3D]:
    """make_sphere for each radius, one GrainShape3D per distinct radius shared by its grains (a
    group of one size: one shape, not 27 000 alike)."""
    made: dict = {}
    out = []
    for r in np.asarray(radii, dtype=np.float64).tolist():
        s = made.get(r)
        if s is None:
            s = made[r] = make_sphere(r, density)
        out.append(s)
    return out


def _semi_axes(g: Grains3D, key: str, source: str) -> tuple[float, float, float]:
    """(a, b, c) of a prolate (a, b), oblate (a, c) or ellipsoid (a, b, c) group, checked."""
    want = {"prolate": ("(a, b), a > b", 2), "oblate": ("(a, c), a > c", 2),
            "ellipsoid": ("(a, b, c), a > b > c", 3)}[g.shape]
    v = g.semi_axes
    ok = (isinstance(v, (list, tuple)) and len(v) == want[1]
          and all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 and math.isfinite(x) for x in v)
          and all(v[k] > v[k + 1] for k in range(len(v) - 1)))
    if not ok:
        raise PresetError(source, f"{key}.semi_axes", None if v is None else list(v),
                          f"a {g.shape} group needs semi-axes {want[0]} > 0, m")
    a, s = float(v[0]), float(v[1])
    if g.shape == "prolate":
        return a, s, s
    if g.shape == "oblate":
        return a, a, s
    return a, s, float(v[2])


def _tower(i: int, shapes, container: Container3D, z_base: float, clearance: float, source: str) -> np.ndarray:
    """Lattice sites (count, 3) for the group: layers of one square lattice of pitch s = (1 +
    LATTICE_GAP) (2 R + clearance), R the largest bounding radius, each site at least s / 2 from
    every side wall, layer k at z_base + (k + 1/2) s; layer by layer, row by row."""
    n = len(shapes)
    s = (1.0 + LATTICE_GAP) * (2.0 * max(sh.bounding_radius for sh in shapes) + clearance)
    xy = _layer_sites(container, s)
    key = f"grains[{i}]"
    if len(xy) == 0:      # named by the preset's key: the radius, or the box's narrower side
        side = int(np.argmin(np.subtract(container.hi, container.lo)[:2])) if container.kind == "box" else 0
        what = ("container.radius", container.radius) if container.kind == "cylinder" else \
            (f"container.{('width', 'depth')[side]}", float(container.hi[side] - container.lo[side]))
        raise PresetError(source, what[0], what[1], f"must hold at least one grain of pitch {s:.4g} m "
                          f"(grains[{i}]: bounding diameter and gaps)")
    layers = -(-n // len(xy))
    top = z_base + layers * s
    if top > container.top * (1 + 1e-9) + 1e-15:
        fit = len(xy) * int(max(0.0, container.top - z_base) // s)
        raise PresetError(source, f"{key}.count", n,
                          f"only {fit} fit on the lattice tower in the container (top at z = {container.top} m, "
                          f"{len(xy)} a layer at pitch {s:.4g} m): make the container taller or lower the count")
    k = np.arange(n)
    site, layer = k % len(xy), k // len(xy)
    return np.column_stack([xy[site], z_base + (layer + 0.5) * s])


def _layer_sites(container: Container3D, s: float) -> np.ndarray:
    """(k, 2) the lattice's sites in one layer, row by row (y, then x), each s / 2 or more from the sides.
    Along a periodic axis the sites tile the period evenly, at a pitch L / floor(L / s) >= s (the
    pitch across the seam the same)."""
    if container.kind == "box":
        lo, hi = np.asarray(container.lo, dtype=np.float64), np.asarray(container.hi, dtype=np.float64)
        rows = []
        for k, axis in enumerate("xy"):
            extent = hi[k] - lo[k]
            count = int(extent // s)
            if axis in container.periodic and count:
                rows.append(lo[k] + (np.arange(count) + 0.5) * (extent / count))
            else:
                rows.append(lo[k] + 0.5 * (extent - count * s) + (np.arange(count) + 0.5) * s)
        gx, gy = np.meshgrid(*rows)
        return np.column_stack([gx.reshape(-1), gy.reshape(-1)])
    best = np.zeros((0, 2))
    reach = container.radius - 0.5 * s
    m = int(container.radius // s) + 1
    # the square lattice a half pitch off the axis in x, y or both, the fullest; never one with a
    # site on the axis, where a sphere has no radial direction to the cylinder's mantle (the
    # engine's wall contact, fields/grid.py _segment_vector, is degenerate there)
    for sx, sy in ((0.5, 0.5), (0.5, 0.0), (0.0, 0.5)):
        gx, gy = np.meshgrid((np.arange(-m, m + 1) + sx) * s, (np.arange(-m, m + 1) + sy) * s)
        xy = np.column_stack([gx.reshape(-1), gy.reshape(-1)])
        xy = xy[np.hypot(xy[:, 0], xy[:, 1]) <= reach * (1 + 1e-12)]
        if len(xy) > len(best):
            best = xy
    return best


# ------------------------------------------------------------------ explicit and file grains
QUATERNION_TOLERANCE = 1e-5   # an explicit orientation's | |q| - 1 | at most this (a dump's rounding), then normalised
UNPHYSICAL_OVERLAP = 0.5      # the largest overlap / the smaller element radius a bed may have: beyond it a
                              # run stops as unphysical (workbench.run, 2-D and 3-D), an explicit 3-D bed is refused
PLACE_TOLERANCE = 1e-12       # m: how far beyond a wall an explicit grain may reach (2-D too: workbench.bed._explicit)


def explicit_quaternions(g: Grains3D, i: int, source: str) -> np.ndarray:
    """An explicit group's orientations (count, 4), each normalised; PresetError for a row whose
    |q| is off 1 by more than QUATERNION_TOLERANCE."""
    q = np.asarray(g.orientations, dtype=np.float64).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_TOLERANCE)
    if len(bad):
        k = int(bad[0])
        why = (f"must be a unit quaternion [w, x, y, z] (|q| = 1 within {QUATERNION_TOLERANCE:g}; this one's "
               f"|q| = {norm[k]:.6g})")
        _explicit_fault(g, i, k, q[k], why, source, "orientations")
    off = norm != 1.0
    q[off] /= norm[off, None]
    return q


def _explicit_fault(g: Grains3D, i: int, k: int, row, why: str, source: str, name: str = "positions"):
    """PresetError for row k of an explicit group: grains[i].<name>[k] = row, or its table and row."""
    if g.table is not None:
        raise PresetError(source, f"grains[{i}].table", g.table, f"row {k} {[float(v) for v in row]}: {why}")
    raise PresetError(source, f"grains[{i}].{name}[{k}]", [float(v) for v in row], why)


def _grain_name(groups, i: int, k: int) -> str:
    g = groups[i]
    if g.placement in ("file", "lattice"):
        return f"grains[{i}] ({'from_run' if g.placement == 'file' else 'the lattice'}) grain {k}"
    return f"grains[{i}].table row {k}" if g.table is not None else f"grains[{i}].positions[{k}]"


def wall_names(container: Container3D) -> list[str]:
    """What each of the container's wall rows (Container3D.walls) is, as an error names it."""
    if container.kind == "box":
        lo, hi = container.lo, container.hi
        names = [f"floor (z = {lo[2]:g} m)"]
        for k, axis in enumerate("xy"):
            if axis not in container.periodic:
                names += [f"{axis}- side ({axis} = {lo[k]:g} m)", f"{axis}+ side ({axis} = {hi[k]:g} m)"]
    else:
        names = [f"mantle (radius {container.radius:g} m)", "floor (z = 0 m)"]
    if container.lid:
        names.append(f"lid (z = {container.top:g} m)")
    if container.funnel is not None:
        names.append("funnel (the cone down to the outlet)")
    return names


def check_explicit(bed: Bed3D, groups, source: str) -> None:
    """The explicit groups' grains: centres within a periodic axis's period, every element inside the
    container (Container3D.walls by wall_distance, below its top) within PLACE_TOLERANCE, none across
    a funnel's cone (inside it or below it, the engine's wall meets an element from either side:
    fields/walls.py cone_vector), and no overlap beyond UNPHYSICAL_OVERLAP x the smaller radius with
    another explicit, file or lattice grain. PresetError naming the grain (its row) and the wall or the other
    grain."""
    c = bed.container

    def placed(kind):
        return np.isin(bed.cluster_group, [k for k, g in enumerate(groups) if g.placement == kind])
    explicit = placed("explicit")
    group_start = {int(gr): int(np.argmax(bed.cluster_group == gr)) for gr in np.unique(bed.cluster_group)}

    def fault(cluster: int, why: str):
        gr = int(bed.cluster_group[cluster])
        k = cluster - group_start[gr]
        _explicit_fault(groups[gr], gr, k, bed.position[cluster], why, source)
    for a, axis in enumerate("xy"):
        if axis in c.periodic:
            x, lo, hi = bed.position[:, a], c.lo[a], c.hi[a]
            out = np.flatnonzero(explicit & ~((x >= lo) & (x < hi)))
            if len(out):
                fault(int(out[0]), f"a periodic axis needs {lo:g} <= {axis} < {hi:g} (its period)")
    t = bed.topology
    el = explicit[t.element_cluster]
    centres = bed.element_positions()
    radii = t.element_radius
    gap = wall_distance(bed.walls, centres[el])
    cone = bed.walls[:, 0] == CONE      # a funnel's sheet has the bed on both sides: inside it, and
    gap[:, cone] = np.abs(gap[:, cone])  # below it what ran out through the outlet
    reach = radii[el, None] - gap        # beyond each wall, m
    reach = np.column_stack([reach, centres[el, 2] + radii[el] - c.top])
    worst = reach.max(axis=1)
    out = np.flatnonzero(worst > PLACE_TOLERANCE)
    if len(out):
        e = int(out[0])
        wall = int(np.argmax(reach[e]))
        names = wall_names(c) + [f"top (z = {c.top:g} m)"]
        fault(int(t.element_cluster[np.flatnonzero(el)[e]]), "the grain must lie inside the container: it "
              f"reaches {reach[e, wall]:.4g} m beyond the {names[wall]}")
    given = explicit | placed("file") | placed("lattice")
    sel = np.flatnonzero(given[t.element_cluster])
    i, j, d = close_pairs(centres[sel], 2.0 * float(radii[sel].max()), bed.periods)
    i, j = sel[i], sel[j]
    ci, cj = t.element_cluster[i], t.element_cluster[j]
    ratio = (radii[i] + radii[j] - d) / np.minimum(radii[i], radii[j])
    bad = (ci != cj) & (explicit[ci] | explicit[cj]) & (ratio > UNPHYSICAL_OVERLAP + 1e-12)
    if np.any(bad):
        a, b = np.minimum(ci, cj)[bad], np.maximum(ci, cj)[bad]
        first = np.lexsort((a, b))[0]
        one, other = (int(b[first]), int(a[first])) if explicit[b[first]] else (int(a[first]), int(b[first]))
        gr = int(bed.cluster_group[other])
        fault(one, f"overlaps {_grain_name(groups, gr, other - group_start[gr])} by {ratio[bad][first]:.3g} x the "
              f"smaller radius: explicit grains may overlap by at most {UNPHYSICAL_OVERLAP:g} x it (beyond, the run "
              "stops as unphysical)")


_HALF_CELLS = [(dx, dy, dz) for dz in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
               if (dz, dy, dx) > (0, 0, 0)]   # 13 neighbour cells, each pair of cells once


def close_pairs(points, reach: float, periods=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pair (i, j), i < j, of points (m, 3) closer than `reach` (m), with their distance, the
    nearest image along a periodic axis (periods: (Lx, Ly, Lz), 0 where walled; a periodic axis
    spans [0, L)). Cells of side `reach` in NumPy, a cell against itself and 13 of its neighbours:
    no loop over the points (27 000 spheres in a fraction of a second)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    owner = np.arange(len(p))
    if len(p) < 2 or not reach > 0:
        return owner[:0], owner[:0], np.zeros(0)
    for a, L in enumerate(periods):
        if L > 0:   # wrapped into the period, with images of the points within reach of either end
            p = p.copy()
            p[:, a] = np.mod(p[:, a], L)
            low, high = np.flatnonzero(p[:, a] < reach), np.flatnonzero(p[:, a] >= L - reach)
            shifted = [p[low] + np.eye(3)[a] * L, p[high] - np.eye(3)[a] * L]
            p, owner = np.vstack([p, *shifted]), np.concatenate([owner, owner[low], owner[high]])
    cell = np.floor((p - p.min(axis=0)) / reach).astype(np.int64) + 1
    dims = cell.max(axis=0) + 2
    key = cell[:, 0] + dims[0] * (cell[:, 1] + dims[1] * cell[:, 2])
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    everyone = np.arange(len(p))
    ii, jj = [], []
    for dx, dy, dz in [(0, 0, 0), *_HALF_CELLS]:
        target = key + dx + dims[0] * (dy + dims[1] * dz)
        lo = np.searchsorted(sorted_key, target, "left")
        count = np.searchsorted(sorted_key, target, "right") - lo
        u = np.repeat(everyone, count)
        v = order[np.repeat(lo, count) + np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)]
        keep = u < v if (dx, dy, dz) == (0, 0, 0) else np.ones(len(u), dtype=bool)
        ii.append(u[keep]), jj.append(v[keep])
    u, v = np.concatenate(ii), np.concatenate(jj)
    d = np.linalg.norm(p[u] - p[v], axis=1)
    a, b = owner[u], owner[v]
    near = (d < reach) & (a != b)
    a, b, d = np.minimum(a, b)[near], np.maximum(a, b)[near], d[near]
    order = np.lexsort((d, b, a))           # each pair once, at its nearest image
    a, b, d = a[order], b[order], d[order]
    first = np.ones(len(a), dtype=bool)
    first[1:] = (a[1:] != a[:-1]) | (b[1:] != b[:-1])
    return a[first], b[first], d[first]


def file_shapes(state: dict) -> list[GrainShape3D]:
    """A `file` group's grains as a 3-D run's final.npz holds them (`state`, workbench.bed's reading
    of it): each grain's elements (body-frame offsets, radii), mass, principal moments, volumes and
    semi-axes exactly, one GrainShape3D a grain (frame: the body's own)."""
    out = []
    ends = np.cumsum(state["elements"])
    for k, kind in enumerate(state["shape"].tolist()):
        lo, hi = int(ends[k] - state["elements"][k]), int(ends[k])
        axes = tuple(float(v) for v in state["semi_axes"][k])
        volume, union = float(state["volume"][k]), float(state["union_volume"][k])
        name = SHAPES3D[int(kind)]
        target = union if name == "clump" else 4.0 / 3.0 * math.pi * axes[0] * axes[1] * axes[2]
        model = "union" if name == "clump" or (volume == union and name != "sphere") else "target"
        out.append(GrainShape3D(name, axes, state["offsets"][lo:hi], state["radii"][lo:hi], volume,
                                float(state["mass"][k]), state["inertia"][k], target, union, 0.0, model,
                                np.eye(3), np.zeros(3)))
    return out


# ------------------------------------------------------------------ the measurement box
CONE_BOX_SIDE = 2.0       # a hopper's window in its cone: at least this many grain sizes each way (on the
                          # hopper preset's bed, margin 2 d leaves a box 1.9 x 1.9 x 1.2 d reading phi 0.446, 1 d
                          # one 3.5 x 3.5 x 2.2 d reading 0.582, its measure.window box 0.585)


def auto_window3d(bed: Bed3D, depth: float, margin: float) -> tuple[float, float, float, float, float, float]:
    """The measurement box before the bed has settled, [x0, y0, z0, width, depth, height], m: the
    largest axis-aligned box `margin` grain sizes clear of the side walls, the floor and the
    expected free surface of a bed `depth` deep (workbench.bed.auto_window's rule in 3-D).

    d, the grain size, is the mean of the grains' largest dimension 2a. In a cylinder of radius R
    the box's cross-section is the square inscribed in the circle of radius R - m. A bed too small
    for a box of at least d on every side at that margin gets half the margin, then the whole
    expected bed: the container's bounding box inside the walls up to min(depth, top). A hopper's
    box stands on the funnel's rim (Container3D.tower_base), as analysis3d's window does; a hopper
    whose cone holds the bed's bulk volume (depth x floor area) lies in the cone: its box is the
    largest in the cone below that fill, `margin` clear of the cone and the fill (`_cone_window`).
    """
    c = bed.container
    d = float(np.mean(2.0 * bed.cluster_semi_axes[:, 0]))
    if c.funnel is not None:
        box = _cone_window(c, depth, margin * d, d)
        if box is not None:
            return box
    z0 = c.tower_base   # a hopper's packed region: the cylinder part, above the funnel's rim
    top = min(z0 + depth, c.top)
    mx, my = ("x" not in c.periodic, "y" not in c.periodic)   # a periodic axis: the whole period, no wall
    for m in (margin * d, 0.5 * margin * d):
        if c.kind == "box":
            x0, y0 = c.lo[0] + mx * m, c.lo[1] + my * m
            wx, wy = c.hi[0] - c.lo[0] - 2.0 * mx * m, c.hi[1] - c.lo[1] - 2.0 * my * m
        else:
            h = (c.radius - m) / math.sqrt(2.0)
            x0 = y0 = -h
            wx = wy = 2.0 * h
        wz = top - z0 - 2.0 * m
        if min(wx, wy, wz) >= d:
            return (float(x0), float(y0), float(z0 + m), float(wx), float(wy), float(wz))
    if c.kind == "box":
        return (float(c.lo[0]), float(c.lo[1]), float(z0), float(c.hi[0] - c.lo[0]), float(c.hi[1] - c.lo[1]),
                float(top - z0))
    h = c.radius / math.sqrt(2.0)
    return (-h, -h, float(z0), 2.0 * h, 2.0 * h, float(top - z0))


def _cone_window(c: Container3D, depth: float, margin: float, d: float) -> tuple | None:
    """auto_window3d's box for a hopper's bed in its cone: the cone, between the outlet (z_o) and
    the rim (z_r), holds the bed up to z_f (Container3D.fill_height); the box: `cone_box` below z_f
    less `margin` (m), then half of it, at least CONE_BOX_SIDE grain sizes (d, m) each way; None
    when the cone does not hold the bed or no such box fits."""
    row = c.walls()[-1]
    z_f = c.fill_height(depth)
    if not z_f < c.funnel_rim:
        return None
    for m in (margin, 0.5 * margin):
        box = cone_box(row, m, z_f - m, c.radius - m)
        if box is not None and np.all(box[1] - box[0] >= CONE_BOX_SIDE * d):
            lo, hi = box
            return (*(float(v) for v in lo), *(float(v) for v in hi - lo))
    return None


def cone_box(row, margin: float, z_top: float, radius_cap: float | None = None) -> tuple | None:
    """The largest axis-aligned box on a vertical cone's axis `margin` (m) clear of its wall, its foot
    at least `margin` above the outlet and its top at `z_top` (m): (lo, hi), or None without volume.

    The cone (row: kind 2, apex, axis +z, outlet radius, half angle a; finalnpz.WALL3D_COLUMNS) widens
    upwards, so a square box of half-width h fits from its foot z_b up when h sqrt(2) <= u(z_b), u(z) =
    (z - z_apex) tan a - margin / cos a (the wall `margin` away along its normal), capped by
    `radius_cap` (a cylinder above the rim: R - margin). Its volume 2 u(z_b)^2 (z_top - z_b) is
    largest at z_top - z_b = u(z_top) / (3 tan a) (d/dz_b = 0), where u(z_b) = 2 u(z_top) / 3,
    clipped to [z_out + margin, where u reaches the cap].
    """
    apex, a, outlet = float(row[3]), float(row[8]), float(row[7])
    t = math.tan(a)
    z_out = apex + outlet / t

    def u(z):
        v = (z - apex) * t - margin / math.cos(a)
        return v if radius_cap is None else min(v, radius_cap)
    z_b = z_top - u(z_top) / (3.0 * t)
    if radius_cap is not None:
        z_b = min(z_b, apex + (radius_cap + margin / math.cos(a)) / t)
    z_b = max(z_b, z_out + margin)
    half = u(z_b) / math.sqrt(2.0)
    if not (half > 0 and z_top > z_b):
        return None
    cx, cy = float(row[1]), float(row[2])
    return np.array([cx - half, cy - half, z_b]), np.array([cx + half, cy + half, float(z_top)])
