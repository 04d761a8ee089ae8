"""Insertion over time ("raining"): a grain group enters from a region above the bed at a number or
mass rate with an initial velocity, until a count, a mass or a bed height is reached.

The protocol side of LIGGGHTS `fix insert/rate/region` (a rate, an `insert_every` period, a
region, a constant velocity; Kloss et al., Prog. Comput. Fluid Dyn. 12 (2012) 140) and LAMMPS
`fix pour` (which inserts when the last grains have fallen through the region). Insertion
event k happens at t_k = k x rain.every and brings the grains due by the next event: with a
number rate, ceil(rate t_{k+1}) grains in all; with a mass rate, the fewest whose mass reaches
mass_rate t_{k+1}. Each new grain goes at a random position in the region where its bounding
circle (coated: the protocol's full coat ratio) overlaps neither a grain already there nor one
of its batch (a cell grid on the host); where the region is full, the rest wait for the next
event. Shapes come from the group's size distribution, drawn with the bed (workbench.bed); the
positions and angles from a generator of their own seeded by preset.seed, whose state a
checkpoint carries, so a resumed run inserts the grains an uninterrupted one does.

The bed the run measures, renders and writes is the live part (`live_bed`): the grains placed
at the start and those inserted so far, in that order; the engine (fields/insert.py) holds the
same. Dimension-free where the preset is: vectors and regions are lists, positions (n, dim).
In 3-D (dimension: 3, workbench.bed3d) the region is a slab [x0, x1, y0, y1, z0, z1] under the
container's top, gravity along -z; each grain's bounding sphere keeps clear of the elements there
(a 3-D cell grid, images across periodic x and y) and of the walls (bed3d.wall_distance), and its
orientation is a uniformly random quaternion (Shoemake, bed3d.random_quaternions) from the rain's
generator.

Where walls move (a compress run's servo piston: the 2-D top wall, the 3-D lid) the grains keep
clear of the walls where they stand at the event (Engine.standing_walls), and the region stops at
the ceiling over it as it stands (`Rain.ceiling`): each grain's bounding circle or sphere lies
below the piston, never on its far side, outside the container. Where no room is left below it,
the grains wait as for a full region, and one warning names the piston and its height. Walls that
stand still are taken as built: such a run places the grains it placed before.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from fields.options import Topology

from . import bed3d
from .bed import Bed, element_positions
from .errors import PresetError
from .preset import Preset

RAIN_STREAM = 0x7261696E   # the rain generator's stream beside preset.seed (np.random.SeedSequence entropy)
PLACE_TRIES = 200          # random positions tried for one grain before the region counts as full
REGION_BAND = 4.0          # the default region's height, largest grain diameters
REGION_GAP = 2.0           # ... its gap above the expected top of the finished bed, diameters


def rain_group(p: Preset) -> int | None:
    """The index of the preset's rain group (the last group, preset._check_rain), or None."""
    return len(p.grains) - 1 if p.grains and p.grains[-1].placement == "rain" else None


def live_part(bed: Bed, n: int, position: np.ndarray, angle: np.ndarray) -> Bed:
    """The bed of its first n clusters, with their initial poses `position`, `angle` ((n, dim), (n,);
    3-D: the orientations (n, 4)): the topology cut at the n-th cluster's last element, every
    per-cluster array at n."""
    t = bed.topology
    m = int(t.cluster_end[n - 1]) if n else 0
    topo = Topology(cluster_start=t.cluster_start[:n], cluster_end=t.cluster_end[:n],
                    cluster_mass=t.cluster_mass[:n], cluster_inertia=t.cluster_inertia[:n],
                    element_cluster=t.element_cluster[:m], element_offset=t.element_offset[:m],
                    element_radius=t.element_radius[:m])
    per_cluster = {f.name: getattr(bed, f.name)[:n] for f in dataclasses.fields(bed)
                   if f.name not in _NOT_PER_CLUSTER and isinstance(getattr(bed, f.name), np.ndarray)}
    per_cluster.update({"topology": topo, "position": np.asarray(position, dtype=np.float64),
                        "orientation" if bed.dim == 3 else "angle": np.asarray(angle, dtype=np.float64)})
    return dataclasses.replace(bed, **per_cluster)


_NOT_PER_CLUSTER = ("topology", "walls", "outlines", "shapes", "container", "periodic")   # Bed's other fields


def bed_top(contacts: np.ndarray, element_cluster: np.ndarray, tops: np.ndarray) -> float:
    """The top of the bed, m: the highest grain top (`tops`, per cluster) of the grains joined to the
    container through touching contacts (`contacts` as World.contacts(): element pairs (i, j),
    walls as (i, -1 - w)); 0 where none touches a wall. Falling grains, in contact with nothing
    that rests, do not count. Connected components by label propagation with pointer jumping."""
    n = len(tops)
    if n == 0 or len(contacts) == 0:
        return 0.0
    a = element_cluster[contacts[:, 0]]
    grain = contacts[:, 1] >= 0
    b = element_cluster[np.where(grain, contacts[:, 1], contacts[:, 0])]
    grounded = np.zeros(n, dtype=bool)
    grounded[a[~grain]] = True
    a, b = a[grain], b[grain]
    label = np.arange(n)
    while True:
        low = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, low)
        np.minimum.at(new, b, low)
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    roots = np.unique(label[grounded])
    on_bed = np.isin(label, roots)
    return float(np.max(tops[on_bed])) if np.any(on_bed) else 0.0


class Rain:
    """The rain group's schedule and placement; the run asks it what is due before each chunk."""

    def __init__(self, p: Preset, full: Bed, coat_ratio: float, bed_depth):
        """`full`: the bed with every grain (the rain group's last, unplaced: build_bed);
        coat_ratio: the protocol's full d_c / r (the placement keeps coated grains apart);
        bed_depth: area (m^2) -> the packed bed's expected depth, m (the protocol's)."""
        self.p, self.full = p, full
        self.group = rain_group(p)
        g = p.grains[self.group]
        self.g, self.r = g, g.rain
        self.key = f"grains[{self.group}].rain"
        self.first = int(np.sum(full.cluster_group != self.group))   # clusters placed at the start
        topo = full.topology
        self.mass = topo.cluster_mass[self.first:]
        self.cum_mass = np.cumsum(self.mass)
        sizes = topo.cluster_end - topo.cluster_start
        self.sizes = sizes[self.first:]
        self.coat_ratio = float(coat_ratio)
        # each pool grain's bounding radius, its coats included (an element's coat is ratio x its radius)
        el_max = np.zeros(len(sizes))
        np.maximum.at(el_max, topo.element_cluster, topo.element_radius)
        reach = np.zeros(len(sizes))
        self.dim = full.dim
        offset = topo.element_offset
        along = np.hypot(offset[:, 0], offset[:, 1]) if self.dim == 2 else np.linalg.norm(offset, axis=1)
        np.maximum.at(reach, topo.element_cluster, along + topo.element_radius)
        self.bound = (reach + self.coat_ratio * el_max)[self.first:]
        what, value = self.r.until
        if what == "mass":
            if self.cum_mass[-1] < value * (1 - 1e-12):
                raise PresetError(p.source, f"{self.key}.until", {what: value},
                                  f"the group's {g.count} grains weigh {self.cum_mass[-1]:.4g} kg: raise "
                                  f"grains[{self.group}].count")
            self.total = int(np.searchsorted(self.cum_mass, value * (1 - 1e-12), side="left")) + 1
        else:
            self.total = g.count
        self.region = self._region(bed_depth)
        self.every = self.r.every if self.r.every is not None else self._fall_time()
        self.rng = np.random.default_rng([p.seed, RAIN_STREAM])
        self.position = np.full((g.count, self.dim), np.nan)   # each pool grain's position at insertion, m
        # ... angle, rad (3-D: orientation, a unit quaternion (w, x, y, z))
        self.angle = np.zeros(g.count) if self.dim == 2 else np.full((g.count, 4), np.nan)
        self.inserted = 0          # pool grains in the world
        self.events = 0            # insertion events done
        self.finished_at: float | None = None   # when insertion ended, s
        self.full_warned = False   # the region-full warning given
        self.piston_warned = False   # the warning that a ceiling come down (a piston) cuts the region given

    # ------------------------------------------------------------------ set-up
    def _region(self, bed_depth) -> tuple[float, float, float, float]:
        """rain.region, or the default: the container's width, REGION_BAND diameters high,
        REGION_GAP diameters above the finished bed's expected top (until height: the height)."""
        if self.r.region is not None:
            return tuple(self.r.region)
        if self.dim == 3:
            return self._region_3d(bed_depth)
        W, H = self.p.container.width, self.p.container.height
        d = 2.0 * float(np.max(self.bound))
        what, value = self.r.until
        if what == "height":
            top = value
        else:
            area = float(np.sum(self.full.cluster_area[:self.first])) + \
                float(np.sum(self.full.cluster_area[self.first:self.first + self.total]))
            top = bed_depth(area)
        y0 = top + REGION_GAP * d
        y1 = y0 + REGION_BAND * d
        if y1 > H:
            raise PresetError(self.p.source, f"{self.key}.region", None,
                              f"the default region [0, {W}, {y0:.4g}, {y1:.4g}] (above the bed's expected top "
                              f"{top:.4g} m) needs container.height >= {y1:.4g} m: raise it or give the region")
        return (0.0, W, y0, y1)

    def _region_3d(self, bed_depth) -> tuple:
        """The default 3-D region: the container's floor's bounding box (the side walls' margin is
        _place_3d's), REGION_BAND diameters high, REGION_GAP diameters above the finished bed's
        expected top over the floor (until height: the height)."""
        c = self.full.container
        (x0, y0, _), (x1, y1, _) = c.bounds()
        d = 2.0 * float(np.max(self.bound))
        what, value = self.r.until
        if what == "height":
            top = value
        else:
            measure = self.full.cluster_measure
            top = c.fill_height(bed_depth(float(np.sum(measure[:self.first])) +
                                           float(np.sum(measure[self.first:self.first + self.total]))))
        z0 = top + REGION_GAP * d
        z1 = z0 + REGION_BAND * d
        if z1 > c.top:
            raise PresetError(self.p.source, f"{self.key}.region", None,
                              f"the default region [{x0}, {x1}, {y0}, {y1}, {z0:.4g}, {z1:.4g}] (above the bed's "
                              f"expected top {top:.4g} m) needs container.height >= {z1:.4g} m: raise it or give "
                              "the region")
        return (x0, x1, y0, y1, z0, z1)

    def _fall_time(self) -> float:
        """The time a grain takes to fall through the region at the asked velocity under the
        preset's gravity (LAMMPS fix pour's insertion period), s."""
        h = self.region[-1] - self.region[-2]   # (the up axis: y, 3-D z)
        g = float(np.linalg.norm(self.p.gravity))
        gy = -float(self.p.gravity[-1]) if g > 0 else 0.0
        u = -float(self.full.velocity[self.first, -1])   # downward speed, m/s (rain.velocity's, as the bed has it)
        if gy > 0:
            return (-u + math.sqrt(u * u + 2.0 * gy * h)) / gy
        if u > 0:
            return h / u
        raise PresetError(self.p.source, f"{self.key}.every", None,
                          "without downward gravity or a downward rain.velocity the grains do not leave the "
                          "region: set rain.every")

    # ------------------------------------------------------------------ where it stands
    @property
    def active(self) -> bool:
        """Grains are still to enter: the packed criterion and settling stage ends wait."""
        return self.finished_at is None

    @property
    def next_time(self) -> float:
        """When the next insertion event is due, s (inf once insertion has ended)."""
        return self.events * self.every if self.active else math.inf

    @property
    def pool_elements_left(self) -> int:
        """Elements of the grains still to enter (the engine's room for them)."""
        return int(np.sum(self.sizes[self.inserted:self.total]))

    def max_contact_radius(self) -> float:
        """The largest element radius + full coat of the pool, m (the engine's grid serves it)."""
        r = self.full.topology.element_radius[int(self.full.topology.cluster_start[self.first]):]
        return float(np.max(r)) * (1.0 + self.coat_ratio) if len(r) else 0.0

    def target(self, k: int) -> int:
        """Pool grains in the world after event k: those due by t_{k+1} (capped at the total)."""
        t = (k + 1) * self.every
        if self.r.rate is not None:
            due = math.ceil(self.r.rate * t * (1 - 1e-12))
        else:
            due = int(np.searchsorted(self.cum_mass, self.r.mass_rate * t * (1 - 1e-12), side="left")) + 1
        return min(self.total, due)

    def live_bed(self) -> Bed:
        """The bed of the grains placed at the start and those inserted so far."""
        n = self.first + self.inserted
        pos = np.concatenate([self.full.position[:self.first], self.position[:self.inserted]])
        ang = np.concatenate([self.full.orientation[:self.first], self.angle[:self.inserted]])
        return live_part(self.full, n, pos, ang)

    # ------------------------------------------------------------------ an event
    def first_event(self) -> str | None:
        """Event 0, at t = 0: its grains placed among those placed at the start (their elements at
        the start's poses). Returns a warning or None."""
        start = self.live_bed()
        pos = element_positions(start.topology, start.position, start.angle) if self.dim == 2 else \
            start.element_positions()
        return self.event(0.0, pos, start.topology.element_radius * (1.0 + self.coat_ratio))[1]

    def event(self, t: float, element_pos: np.ndarray, element_reach: np.ndarray, bed_top_now=None,
              walls=None) -> tuple[int, str | None]:
        """Insertion event `events` (due at t): the grains due placed at random in the region clear
        of the elements at `element_pos` (contact radii `element_reach`, m), of each other and of the
        walls where they stand (`walls`, the bed's form: Engine.standing_walls; None: as built), the
        region cut off at the ceiling over it (`ceiling`: a piston come down; no room left under it,
        the grains wait and one warning names it). bed_top_now: a
        callable giving the bed's top, m (until height: checked first). Returns (grains placed, a
        warning or None); the placed grains are the pool's next ones (self.position/angle), the
        caller writes them into the world."""
        warning = None
        what, value = self.r.until
        if what == "height" and bed_top_now is not None and self.inserted > 0 and bed_top_now() >= value:
            self.finished_at = t
            return 0, None
        want = self.target(self.events) - self.inserted
        self.events += 1
        walls = self.full.walls if walls is None else np.asarray(walls, dtype=np.float64)
        cut = self.ceiling(walls)
        clipped = cut is not None and cut[0] < self.region[-1]   # the region's part below the ceiling
        region = (*self.region[:-1], cut[0]) if clipped else self.region
        placed = self._place(want, element_pos, element_reach, region, walls) if want > 0 else 0
        if placed < want and clipped and not self.piston_warned:
            self.piston_warned = True
            height, name = cut
            at = f"the {name} (at {'yz'[self.dim - 2]} = {height:.4g} m now)"
            room = region[-1] - region[-2] >= 2.0 * float(self.bound[self.inserted])
            warning = (f"{self.key}: " + (f"the part of the region {list(self.region)} below {at} held only "
                                          f"{placed} of the {want} grains due at t = {t:.4g} s; the rest wait"
                                          if room else
                                          f"the region {list(self.region)} lies above {at}: none of the {want} "
                                          f"grains due at t = {t:.4g} s fits below it; they wait") +
                       f" for the next insertions (raise rain.rate or enlarge rain.region so that the grains are "
                       f"in before the {name} comes down)")
        elif placed < want and not clipped and not self.full_warned:
            self.full_warned = True
            warning = (f"{self.key}: the region {list(self.region)} held only {placed} of the {want} grains due at "
                       f"t = {t:.4g} s; the rest wait for the next insertions (lower rain.rate or enlarge rain.region)")
        if self.inserted >= self.total:
            self.finished_at = t
            if what == "height":
                warning = (f"{self.key}: all {self.total} grains of grains[{self.group}].count entered before the "
                           f"bed reached {value} m; raise the count")
        return placed, warning

    def ceiling(self, walls: np.ndarray) -> tuple[float, str] | None:
        """The lowest wall over the region where it stands (`walls`, the bed's form; those built
        over it: 3-D, the planes facing down, the lid; 2-D, the horizontal segments at or above the
        region's top, the top wall), as (its height, m; its name), or None where none is."""
        built = self.full.walls
        if len(built) == 0:
            return None
        if self.dim == 3:
            over = (built[:, 0] == bed3d.PLANE) & (built[:, 6] <= -1.0 + 1e-12)
            return (float(np.min(walls[over, 3])), "lid") if np.any(over) else None
        over = (built[:, 0, 1] == built[:, 1, 1]) & \
            (built[:, 0, 1] >= self.region[3] - 1e-9 * self.p.container.height)   # (_check_rain's tolerance)
        return (float(np.min(walls[over, :, 1])), "top wall") if np.any(over) else None

    def _place(self, want: int, element_pos: np.ndarray, element_reach: np.ndarray, region: tuple,
               walls: np.ndarray) -> int:
        """Up to `want` of the pool's next grains at random non-overlapping positions in `region`
        (the rain's, cut at a ceiling), clear of `walls`; returns how many."""
        if self.dim == 3:
            return self._place_3d(want, element_pos, element_reach, region, walls)
        x0, x1, y0, y1 = region
        W = self.p.container.width
        periodic = "x" in self.p.container.periodic
        wrap = periodic and x1 - x0 >= W * (1 - 1e-12)   # the region spans the period: no side margin in x
        radii = self.bound[self.inserted:self.inserted + want]
        cell = 2.0 * max(float(np.max(radii)), float(np.max(element_reach)) if len(element_reach) else 0.0)
        grid: dict = {}
        def add(x, y, r):
            grid.setdefault((int(math.floor(x / cell)), int(math.floor(y / cell))), []).append((x, y, r))
        near = (element_pos[:, 1] > y0 - cell) & (element_pos[:, 1] < y1 + cell) if len(element_pos) else []
        for (x, y), r in zip(element_pos[near], element_reach[near]):
            add(float(x), float(y), float(r))
        placed = 0
        for k in range(want):
            R = float(radii[k])
            lo_x, hi_x = (x0, x1) if wrap else (x0 + R, x1 - R)
            lo_y, hi_y = y0 + R, y1 - R
            if hi_x < lo_x or hi_y < lo_y:
                break
            angle = self.rng.uniform(0.0, 2 * math.pi) if self.g.angle == "random" else float(self.g.angle)
            for _ in range(PLACE_TRIES):
                x, y = self.rng.uniform(lo_x, hi_x), self.rng.uniform(lo_y, hi_y)
                if wrap:
                    x = x % W
                if self._clear(grid, cell, x, y, R, W if periodic else 0.0) and _clear_of_walls(walls, x, y, R):
                    break
            else:
                break   # the region is full: the rest wait
            add(x, y, R)
            i = self.inserted
            self.position[i] = (x, y)
            self.angle[i] = angle
            self.inserted += 1
            placed += 1
        return placed

    @staticmethod
    def _clear(grid: dict, cell: float, x: float, y: float, R: float, period: float) -> bool:
        for xi in ((x, x - period, x + period) if period else (x,)):
            cx, cy = int(math.floor(xi / cell)), int(math.floor(y / cell))
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for (qx, qy, qr) in grid.get((cx + dx, cy + dy), ()):
                        if (xi - qx) ** 2 + (y - qy) ** 2 < (R + qr) ** 2:
                            return False
        return True

    def _place_3d(self, want: int, element_pos: np.ndarray, element_reach: np.ndarray, region: tuple,
                  walls: np.ndarray) -> int:
        """_place in 3-D: each grain's orientation, then up to PLACE_TRIES positions in the region
        (inside it by the grain's bounding radius, along a periodic axis the region spans: the whole
        period) until its bounding sphere clears every element near the region (their images across
        periodic x and y included) and every wall."""
        c = self.full.container
        lo, hi = c.bounds()
        per = c.periods
        wrap = [per[a] > 0 and region[2 * a + 1] - region[2 * a] >= per[a] * (1 - 1e-12) for a in range(3)]
        radii = self.bound[self.inserted:self.inserted + want]
        cell = 2.0 * max(float(np.max(radii)), float(np.max(element_reach)) if len(element_reach) else 0.0)
        grid: dict = {}
        def add(x, r):
            grid.setdefault(tuple(int(math.floor(v / cell)) for v in x), []).append((x, r))
        z0, z1 = region[4], region[5]
        near = (element_pos[:, 2] > z0 - cell) & (element_pos[:, 2] < z1 + cell) if len(element_pos) else []
        for x, r in zip(element_pos[near], element_reach[near]):
            add(np.asarray(x, dtype=np.float64), float(r))
        shifts = [np.array([i * per[0], j * per[1], 0.0]) for i in ((-1, 0, 1) if per[0] else (0,))
                  for j in ((-1, 0, 1) if per[1] else (0,))]
        placed = 0
        for k in range(want):
            R = float(radii[k])
            box = [(region[2 * a], region[2 * a + 1]) if wrap[a] else (region[2 * a] + R, region[2 * a + 1] - R)
                   for a in range(3)]
            if any(b < a for a, b in box):
                break
            q = bed3d.random_quaternions(1, self.rng)[0]
            for _ in range(PLACE_TRIES):
                x = np.array([self.rng.uniform(a, b) for a, b in box])
                for a in range(2):
                    if wrap[a]:
                        x[a] = lo[a] + (x[a] - lo[a]) % per[a]
                if _clear_3d(grid, cell, x, R, shifts) and \
                        (len(walls) == 0 or bool(np.all(bed3d.wall_distance(walls, x) >= R))):
                    break
            else:
                break   # the region is full: the rest wait
            add(x, R)
            i = self.inserted
            self.position[i] = x
            self.angle[i] = q
            self.inserted += 1
            placed += 1
        return placed

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> dict:
        """What a checkpoint carries (JSON), with `arrays()`."""
        return {"inserted": self.inserted, "events": self.events, "finished_at": self.finished_at,
                "full_warned": self.full_warned, "piston_warned": self.piston_warned,
                "rng": self.rng.bit_generator.state}

    def arrays(self) -> dict:
        return {"rain_position": self.position[:self.inserted].copy(), "rain_angle": self.angle[:self.inserted].copy()}

    def restore(self, state: dict, arrays: dict) -> None:
        self.inserted, self.events = int(state["inserted"]), int(state["events"])
        self.finished_at, self.full_warned = state["finished_at"], bool(state["full_warned"])
        self.piston_warned = bool(state.get("piston_warned", False))
        self.rng.bit_generator.state = state["rng"]
        self.position[:self.inserted] = arrays["rain_position"]
        self.angle[:self.inserted] = arrays["rain_angle"]

    def report(self) -> dict:
        """summary.json's `rain`: what entered, when it ended, the schedule it followed."""
        return {"group": self.group, "inserted": self.inserted, "total": self.total,
                "mass_kg": float(self.cum_mass[self.inserted - 1]) if self.inserted else 0.0,
                "finished_at_s": self.finished_at, "events": self.events, "every_s": self.every,
                "region": list(self.region), "until": list(self.r.until)}


def _clear_3d(grid: dict, cell: float, x: np.ndarray, R: float, shifts) -> bool:
    """The sphere (x, R) meets none of the spheres in `grid` (cells of side `cell`, keyed by their
    integer corner), nor their images at x + each of `shifts` (the periodic images, m)."""
    for s in shifts:
        xi = x + s
        cx, cy, cz = (int(math.floor(v / cell)) for v in xi)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    for (qx, qr) in grid.get((cx + dx, cy + dy, cz + dz), ()):
                        if float(np.sum((xi - qx) ** 2)) < (R + qr) ** 2:
                            return False
    return True


def _clear_of_walls(walls: np.ndarray, x: float, y: float, R: float) -> bool:
    """The circle (x, y, R) meets no wall segment ((k, 2, 2), m)."""
    if len(walls) == 0:
        return True
    p0, p1 = walls[:, 0, :], walls[:, 1, :]
    seg = p1 - p0
    rel = np.array([x, y]) - p0
    s = np.clip(np.einsum("ij,ij->i", rel, seg) / np.einsum("ij,ij->i", seg, seg), 0.0, 1.0)
    d = rel - s[:, None] * seg
    return bool(np.all(np.einsum("ij,ij->i", d, d) >= R * R))
