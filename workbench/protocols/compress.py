"""Compression to a target pressure by a servo-controlled piston: the box's top wall (2-D) or
its lid (3-D).

The jamming literature prepares beds so (O'Hern, Silbert, Liu & Nagel, Phys. Rev. E 68
(2003) 011306: frictionless bidisperse disks and spheres, no gravity, compressed to a
pressure P; phi_J ~ 0.84 and z -> 4 as P -> 0 in 2-D, phi_J ~ 0.64 and z -> 6 in 3-D). The
piston moves along its inward normal n at the servo's speed, the other walls stay
(fields/walls.py moves it, its contacts see the relative velocity). The piston's pressure
is the normal force the grains exert on it over its area, P = F . (-n) / A:
- 2-D, the top wall: A = L t, L the container's width (the piston's length across the bed,
  a periodic x's period too), t material.thickness (the code's 2-D convention: the
  Love-Weber stress, workbench.measure.Stress, in N/m over t is Pa likewise);
- 3-D, container.lid (the plane z = height, normal -z): A = W D, the box's width and depth
  (a periodic x or y: its period, the same lengths). The preset must set container.lid:
  true itself (as 2-D names top in container.walls: the lid is the piston, not a wall
  added behind the user's back), and the container must be a box (the piston drives a
  box's lid only; a cylinder is refused in one line).
`Piston.extent` holds those two lengths, A their product.

The servo (PFC's wall servo, Itasca PFC 2D manual, "servo-control" of a wall; the same
law as Yade's TriaxialStressController with its wallDamping = 1 - alpha): after each
chunk of steps the piston's speed along n is
    v = G (P_target - P),   G = alpha A / (K tau),
capped at |v| <= v_max. K is the sum of the normal stiffnesses dF_n/d delta of the
contacts on the piston (N/m; fields/contacts.py wall_loads); tau the servo's response
time, SERVO_STEPS steps of the time-step rule's dt (workbench.laws.rule_time_step:
min(0.2 t_Rayleigh, t_c / 50), so tau = min(40 t_Rayleigh, 4 t_c), a few contact
durations: physical, whatever timestep.factor or the stability limit make the step), or
the chunk T = engine.chunk_steps x dt where a chunk is longer. In tau the piston corrects
at most alpha of the force error through its own contacts, and less through the softer bed
behind them; it is updated every chunk T <= tau by T / tau of that, so the control neither
overshoots nor oscillates for alpha < 1 (PFC: alpha = 0.5). PFC and Yade correct alpha
per step, so their piston's pace in simulated time follows dt (a quarter of the step
compresses the bed four times faster); here a smaller step resolves the same compression.
No contact (K = 0): the cap. The cap keeps the compression quasi-static: the inertial
number of the bed strained at v / H, I = (v / H) d sqrt(rho / P_target) (GDR MiDi, Eur.
Phys. J. E 14 (2004) 341: quasi-static below about 1e-3), is held at
protocol.compress.inertial_number, so v_max = I H sqrt(P_target / rho) / d with H the
piston's height now (set with the servo's speed after each chunk) and d the mean grain
size (twice the major semi-axis): the piston slows as it closes on the bed, and meets it
at the asked I. The stage's time step is ruled for the cap at the starting height, the
largest (Piston.max_speed).

One stage ("hold", final): the material's own parameters, gravity x gravity_factor (0:
none, as the jamming literature), the servo on throughout. The run's packed criterion
(stop.packed: energy, drift, unbalanced force) applies with the pressure reached:
|P - P_target| / P_target within protocol.compress.tolerance at the sample that closes
the window. Preset section: protocol.compress (its keys and checks are this module's).
The run's final.npz and frames carry the piston where it stands (workbench.run; the 3-D
renderer draws the box up to the lid's row, so at its final height). The LAMMPS deck
refuses the plan (LAMMPS's fix wall/gran moves a wall on a set trajectory, not on a servo:
workbench/exports/deck.py; a 3-D run's deck is refused for its dimension first).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..rows import Readings, Row
from ..schema import OwnedSection, interval, non_negative, opt, optional, positive
from .base import Protocol, Stage

SERVO_STEPS = 200     # the servo's response time in steps of the rule's dt (the default chunk)
PISTON_WALL = "top"   # the 2-D box wall the servo drives (container.walls); 3-D: container.lid
LID_NORMAL = (0.0, 0.0, -1.0)   # a 3-D lid's inward normal (workbench.bed3d.box_walls)


@dataclass(frozen=True)
class CompressSection:
    """The preset's protocol.compress."""
    pressure: float | None = opt(None, optional(positive), "target normal stress on the piston (the top wall; "
                                 "dimension 3: the box's lid, container.lid: true), Pa: its force / "
                                 "(container.width x material.thickness; dimension 3: width x depth)")
    tolerance: float = opt(0.01, interval(0.0, 1.0, True, True),
                           "packed only while |P - P_target| / P_target is within this")
    gain: float = opt(0.5, interval(0.0, 1.0, True, False),
                      "servo alpha: the fraction of the force error the piston's contacts take up in the servo's "
                      f"response time, {SERVO_STEPS} steps of the time-step rule's dt (PFC: 0.5, per step; below 1)")
    inertial_number: float = opt(1e-3, positive, "the piston's speed cap as the bed's inertial number "
                                 "I = (v / H) d sqrt(rho / P_target), H the piston's height now (quasi-static: about 1e-3)")
    gravity_factor: float = opt(0.0, non_negative, "gravity while compressing, x the preset's g "
                                "(0: none, as the jamming literature; the energy yardstick keeps the preset's g)")


def along(vector, normal) -> float:
    """vector . normal, summed component by component from 0 (the 2-D servo's own order)."""
    out = 0.0
    for k in range(len(normal)):
        out += float(vector[k]) * normal[k]
    return out


def wall_height(bed, wall: int, normal) -> float:
    """The height of the bed's wall `wall` (its inward unit `normal`) as built, m: -p . n, p its
    point (2-D: its segment's start; 3-D: its row's p)."""
    point = bed.walls[wall, 1:4] if bed.dim == 3 else bed.walls[wall, 0]
    return -along(point, normal)


@dataclass(frozen=True)
class Piston:
    """The servo piston of a stage: which wall, its target and the servo's constants."""
    wall: int             # the bed's wall segment (index into bed.walls)
    pressure: float       # P_target, Pa
    tolerance: float      # |P - P_target| / P_target allowed when packed, 1
    gain: float           # alpha, 1
    max_speed: float      # v_max at the starting height, m/s: the largest the cap allows
    rate: float           # v_max / H: I sqrt(P_target / rho) / d, 1/s
    extent: tuple         # the piston's two lengths, m: 2-D (L, t): the width and material.thickness;
                          # 3-D (W, D): the lid's sides (its area A, their product)
    normal: tuple         # the piston's inward unit normal (into the bed), dim components
    key: str = "protocol.compress"

    @property
    def dim(self) -> int:
        return len(self.normal)

    @property
    def area(self) -> float:
        """A, m^2: the product of the extent's lengths."""
        return self.extent[0] * self.extent[1]

    def scaled(self, value: float) -> float:
        """value x A, multiplied length by length (the order the 2-D servo always took)."""
        for e in self.extent:
            value *= e
        return value

    def along(self, vector) -> float:
        """The vector's component along the inward normal (vector . n)."""
        return along(vector, self.normal)

    def pressure_of(self, load) -> float:
        """P from the wall's load (F, contacts, stiffness: fields/contacts.py wall_loads), Pa."""
        return -self.along(load) / self.area

    def contacts_of(self, load) -> int:
        """The grain contacts on the piston, from its load."""
        return int(load[self.dim])

    def stiffness_of(self, load) -> float:
        """K, the sum of their normal stiffnesses, N/m, from its load."""
        return float(load[self.dim + 1])

    def velocity(self, speed: float) -> tuple:
        """The wall's velocity for `speed` along the inward normal, m/s."""
        return tuple(speed * n for n in self.normal)

    def speed(self, pressure: float, stiffness: float, response_time: float, height: float) -> float:
        """The servo's speed along the inward normal, m/s: G (P_target - P), G = alpha A / (K tau),
        tau = `response_time` (s), capped at the inertial number's speed for the piston's height
        now, `height` (m)."""
        error = self.pressure - pressure
        if stiffness > 0.0 and response_time > 0.0:
            v = self.scaled(self.gain) * error / (stiffness * response_time)
        else:
            v = math.copysign(math.inf, error) if error != 0.0 else 0.0
        cap = min(self.max_speed, self.rate * max(height, 0.0))
        return float(min(cap, max(-cap, v)))

    def height(self, segment) -> float:
        """The piston's height, m, from where its wall stands now (World.wall_segments' row)."""
        return -self.along(segment[0])


@dataclass(frozen=True)
class PistonReadings(Readings):
    """The piston's columns of a measurement row."""
    piston_pressure: float   # P, Pa (Piston.pressure_of)
    piston_position: float   # its height (-p . n, p a point of it), m
    piston_velocity: float   # its speed into the bed, m/s
    piston_error: float      # |P - P_target| / P_target, 1
    piston_contacts: int     # the grain contacts on it


@dataclass(frozen=True)
class PistonStage(Stage):
    """A stage with a servo piston (None: none)."""
    piston: Piston | None = None


def check(preset, fail) -> None:
    """Cross-field checks of protocol.compress; `fail(key, value, allowed)` raises the preset error."""
    c = preset.protocol.compress
    if c.pressure is None:
        fail("protocol.compress.pressure", None, "the compress protocol needs a target pressure, Pa (> 0)")
    if preset.dimension == 3:
        if preset.container.shape != "box":
            fail("container.shape", preset.container.shape,
                 "the compress protocol drives a box's lid as its piston (dimension 3): shape: box")
        if not preset.container.lid:
            fail("container.lid", preset.container.lid,
                 "the compress protocol drives the box's lid as its piston (dimension 3): set lid: true")
        return
    if PISTON_WALL not in preset.container.walls:
        fail("container.walls", list(preset.container.walls),
             f"the compress protocol drives the {PISTON_WALL} wall as its piston: include {PISTON_WALL}")
    if preset.container.segments:
        fail("container.segments", [list(s) for s in preset.container.segments],
             "the compress protocol compresses the box (left, right, floor, top); extra segments would "
             "stand in the piston's way: leave them out")


SECTION = OwnedSection("compress", CompressSection, "pressure-controlled compression (kind compress)", check)


class Compress(Protocol):
    """One stage: the servo piston compresses the bed to protocol.compress.pressure and holds it."""

    kind = "compress"
    sections = ("compress",)   # the preset sections under protocol it reads
    readings_type = PistonReadings

    def __init__(self, preset):
        super().__init__(preset)
        self.piston: Piston | None = None
        self.velocity = 0.0     # the piston's speed along its inward normal now, m/s

    @staticmethod
    def params_from(preset) -> CompressSection:
        return preset.protocol.compress

    def prepare(self, bed) -> None:
        """The piston from the bed: its wall, extent and speed cap; then the plan."""
        p, c = self.p, self.params
        if bed.dim == 3:
            lid = [k for k, row in enumerate(bed.walls) if tuple(row[4:7]) == LID_NORMAL]
            wall, normal = lid[-1], LID_NORMAL
            lo, hi = bed.container.lo, bed.container.hi
            extent = (float(hi[0] - lo[0]), float(hi[1] - lo[1]))
        else:
            wall, normal = list(p.container.walls).index(PISTON_WALL), (0.0, -1.0)
            extent = (p.container.width, p.material.thickness)
        d = float(np.mean(2.0 * bed.cluster_semi_axes[:, 0]))
        height = wall_height(bed, wall, normal)
        rate = c.inertial_number * math.sqrt(c.pressure / p.material.density) / d
        self.piston = Piston(wall, c.pressure, c.tolerance, c.gain, rate * height, rate, extent, normal)
        super().prepare(bed)

    def stages(self) -> tuple[Stage, ...]:
        m, c, pc = self.p.material, self.params, self.piston
        return (PistonStage("hold", m.young, m.restitution, gravity=c.gravity_factor,
                            dt_gravity=max(c.gravity_factor, 1e-12), v_expected=pc.max_speed, final=True,
                            note=f"the {'lid' if pc.dim == 3 else 'top wall'} servo-driven to {pc.pressure:g} Pa "
                                 f"(v <= {pc.max_speed:.3g} m/s)",
                            piston=pc),)

    # ---------------------------------------------------------- the servo
    def start(self, ctl) -> None:
        """The plan's first settings, and the piston allowed to move (before the world's first step)."""
        super().start(ctl)
        self._drive(ctl)

    def apply(self, t: float, ctl) -> None:
        """The settings put into a world built anew (a pour), the piston with them."""
        super().apply(t, ctl)
        self._drive(ctl)

    def _drive(self, ctl) -> None:
        pc = self.current.piston
        if pc is not None:
            ctl.move_walls([pc.wall])
            ctl.set_wall_velocity(pc.wall, pc.velocity(self.velocity))

    def primed(self, ctl) -> None:
        """The servo's first speed, from the bed at t = 0 (a piston clear of the grains sets off at
        its cap from the first step, whatever the step)."""
        self._servo(ctl)

    def update(self, t: float, ctl) -> None:
        """The stage's own updates, then the servo's speed for the next chunk from the load now."""
        super().update(t, ctl)
        self._servo(ctl)

    def _servo(self, ctl) -> None:
        pc = self.current.piston
        if pc is None:
            return
        load = ctl.wall_load(pc.wall)
        ts = ctl.timestep
        chunk_time = self.p.engine.chunk_steps * ts.dt   # the longest the next chunk runs
        response_time = max(SERVO_STEPS * ts.dt_rule, chunk_time)
        self.velocity = pc.speed(pc.pressure_of(load), pc.stiffness_of(load), response_time,
                                 pc.height(ctl.wall_segment(pc.wall)))
        ctl.set_wall_velocity(pc.wall, pc.velocity(self.velocity))

    def readings(self, ctl) -> PistonReadings | None:
        """The piston's columns of a measurement row (None: the stage has no piston)."""
        pc = self.current.piston
        if pc is None:
            return None
        load = ctl.wall_load(pc.wall)
        seg = ctl.wall_segment(pc.wall)
        pressure = pc.pressure_of(load)
        return PistonReadings(piston_pressure=pressure, piston_position=pc.height(seg),
                              piston_velocity=self.velocity, piston_error=abs(pressure - pc.pressure) / pc.pressure,
                              piston_contacts=pc.contacts_of(load))

    def holds(self, row: Row) -> bool:
        pc = self.current.piston
        return pc is None or (row.readings is not None and row.readings.piston_error <= pc.tolerance)

    def summary(self, row: Row | None) -> dict:
        pc = self.piston
        got = row.readings if row is not None else None
        pressure, error, position = ((got.piston_pressure, got.piston_error, got.piston_position)
                                     if got is not None else (None, None, None))
        return {"piston": {"pressure_target": pc.pressure, "pressure": pressure,
                           "error": error, "tolerance": pc.tolerance,
                           "position": position, "max_speed": pc.max_speed,
                           "units": "Pa: the piston's normal force / " + (
                               "(container.width x depth), the lid's area" if pc.dim == 3 else
                               "(container.width x material.thickness)") + "; position: its height, m"}}

    def work_bound(self, bed) -> float:
        """The piston's work on the bed, J, at most: its target force over its whole travel, the
        starting height H, P A H, and the kinetic energy of every grain at twice the cap,
        2 M v_max^2 (the speed a grain leaves a wall at v_max with, elastically)."""
        pc = self.piston
        mass = float(np.sum(bed.topology.cluster_mass))
        return pc.scaled(pc.pressure) * wall_height(bed, pc.wall, pc.normal) + 2.0 * mass * pc.max_speed ** 2

    # ---------------------------------------------------------- checkpoints
    def state(self) -> dict:
        return {**super().state(), "piston_velocity": self.velocity}

    def restore(self, s: dict) -> None:
        super().restore(s)
        self.velocity = float(s["piston_velocity"])
