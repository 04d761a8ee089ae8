"""Compression to a target pressure by a servo-controlled piston (the top wall of the box).

The jamming literature prepares beds so (O'Hern, Silbert, Liu & Nagel, Phys. Rev. E 68
(2003) 011306: frictionless bidisperse disks, no gravity, compressed to a pressure P;
phi_J ~ 0.84 and z -> 4 as P -> 0 in 2-D). The top wall moves along its inward normal n
at the servo's speed, the other walls stay (fields/walls.py moves it, its contacts see the
relative velocity). The piston's pressure is the normal force the grains exert on it over
its area, P = F . (-n) / (L t): L the container's width (the piston's length across the
bed, a periodic x's period too), t material.thickness (the code's 2-D convention: the
Love-Weber stress, workbench.measure.Stress, in N/m over t is Pa likewise).

The servo (PFC's wall servo, Itasca PFC 2D manual, "servo-control" of a wall; the same
law as Yade's TriaxialStressController with its wallDamping = 1 - alpha): after each
chunk of steps the piston's speed along n is
    v = G (P_target - P),   G = alpha L t / (K T),
capped at |v| <= v_max. K is the sum of the normal stiffnesses dF_n/d delta of the
contacts on the piston (N/m; fields/contacts.py wall_loads), T the longest chunk
(engine.chunk_steps x dt): in one chunk the piston then corrects at most alpha of the
force error through its own contacts, and less through the softer bed behind them, so
the control neither overshoots nor oscillates for alpha < 1 (PFC: alpha = 0.5). No
contact (K = 0): the cap. The cap keeps the compression quasi-static: the inertial
number of the bed strained at v / H, I = (v / H) d sqrt(rho / P_target) (GDR MiDi, Eur.
Phys. J. E 14 (2004) 341: quasi-static below about 1e-3), is held at
protocol.compress.inertial_number, so v_max = I H sqrt(P_target / rho) / d with H the
piston's starting height and d the mean grain size.

One stage ("hold", final): the material's own parameters, gravity x gravity_factor (0:
none, as the jamming literature), the servo on throughout. The run's packed criterion
(stop.packed: energy, drift, unbalanced force) applies with the pressure reached:
|P - P_target| / P_target within protocol.compress.tolerance at the sample that closes
the window. Preset section: protocol.compress (its keys and checks are this module's).
The LAMMPS deck refuses the plan (LAMMPS's fix wall/gran moves a wall on a set
trajectory, not on a servo: workbench/exports/deck.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..rows import Readings, Row
from ..schema import OwnedSection, interval, non_negative, opt, optional, positive
from .base import Protocol, Stage

PISTON_WALL = "top"   # the box wall the servo drives (container.walls)


@dataclass(frozen=True)
class CompressSection:
    """The preset's protocol.compress."""
    pressure: float | None = opt(None, optional(positive), "target normal stress on the piston (the top wall), "
                                 "Pa: its force / (container.width x material.thickness)")
    tolerance: float = opt(0.01, interval(0.0, 1.0, True, True),
                           "packed only while |P - P_target| / P_target is within this")
    gain: float = opt(0.5, interval(0.0, 1.0, True, False),
                      "servo alpha: the fraction of the force error the piston's contacts take up in one chunk "
                      "(PFC: 0.5; below 1)")
    inertial_number: float = opt(1e-3, positive, "the piston's speed cap as the bed's inertial number "
                                 "I = (v / H) d sqrt(rho / P_target) (quasi-static: about 1e-3)")
    gravity_factor: float = opt(0.0, non_negative, "gravity while compressing, x the preset's g "
                                "(0: none, as the jamming literature; the energy yardstick keeps the preset's g)")


@dataclass(frozen=True)
class Piston:
    """The servo piston of a stage: which wall, its target and the servo's constants."""
    wall: int             # the bed's wall segment (index into bed.walls)
    pressure: float       # P_target, Pa
    tolerance: float      # |P - P_target| / P_target allowed when packed, 1
    gain: float           # alpha, 1
    max_speed: float      # v_max, m/s
    length: float         # L: the piston's length across the bed, m
    thickness: float      # t: material.thickness, m
    normal: tuple         # the piston's inward unit normal (into the bed)
    key: str = "protocol.compress"

    def pressure_of(self, load) -> float:
        """P from the wall's load (F_x, F_y, ...: fields/contacts.py wall_loads), Pa."""
        return -(float(load[0]) * self.normal[0] + float(load[1]) * self.normal[1]) / (self.length * self.thickness)

    def speed(self, pressure: float, stiffness: float, chunk_time: float) -> float:
        """The servo's speed along the inward normal, m/s: G (P_target - P), G = alpha L t / (K T), capped."""
        error = self.pressure - pressure
        if stiffness > 0.0 and chunk_time > 0.0:
            v = self.gain * self.length * self.thickness * error / (stiffness * chunk_time)
        else:
            v = math.copysign(math.inf, error) if error != 0.0 else 0.0
        return float(min(self.max_speed, max(-self.max_speed, v)))


@dataclass(frozen=True)
class PistonReadings(Readings):
    """The piston's columns of a measurement row."""
    piston_pressure: float   # P, Pa (Piston.pressure_of)
    piston_position: float   # its height, m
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
        """The piston from the bed: its wall, length and speed cap; then the plan."""
        p, c = self.p, self.params
        wall = list(p.container.walls).index(PISTON_WALL)
        d = float(np.mean(2.0 * bed.cluster_semi_axes[:, 0]))
        height = float(bed.walls[wall, 0, 1])
        v_max = c.inertial_number * height * math.sqrt(c.pressure / p.material.density) / d
        self.piston = Piston(wall, c.pressure, c.tolerance, c.gain, v_max, p.container.width,
                             p.material.thickness, (0.0, -1.0))
        super().prepare(bed)

    def stages(self) -> tuple[Stage, ...]:
        m, c, pc = self.p.material, self.params, self.piston
        return (PistonStage("hold", m.young, m.restitution, gravity=c.gravity_factor,
                            dt_gravity=max(c.gravity_factor, 1e-12), v_expected=pc.max_speed, final=True,
                            note=f"the top wall servo-driven to {pc.pressure:g} Pa (v <= {pc.max_speed:.3g} m/s)",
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
            ctl.set_wall_velocity(pc.wall, (self.velocity * pc.normal[0], self.velocity * pc.normal[1]))

    def update(self, t: float, ctl) -> None:
        """The stage's own updates, then the servo's speed for the next chunk from the load now."""
        super().update(t, ctl)
        pc = self.current.piston
        if pc is None:
            return
        load = ctl.wall_load(pc.wall)
        chunk_time = self.p.engine.chunk_steps * ctl.timestep.dt   # the longest the next chunk runs
        self.velocity = pc.speed(pc.pressure_of(load), float(load[3]), chunk_time)
        ctl.set_wall_velocity(pc.wall, (self.velocity * pc.normal[0], self.velocity * pc.normal[1]))

    def readings(self, ctl) -> PistonReadings | None:
        """The piston's columns of a measurement row (None: the stage has no piston)."""
        pc = self.current.piston
        if pc is None:
            return None
        load = ctl.wall_load(pc.wall)
        seg = ctl.wall_segment(pc.wall)
        pressure = pc.pressure_of(load)
        return PistonReadings(piston_pressure=pressure,
                              piston_position=-float(seg[0, 0] * pc.normal[0] + seg[0, 1] * pc.normal[1]),
                              piston_velocity=self.velocity, piston_error=abs(pressure - pc.pressure) / pc.pressure,
                              piston_contacts=int(load[2]))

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
                           "units": "Pa: the piston's normal force / (container.width x material.thickness); "
                                    "position: its height, m"}}

    def work_bound(self, bed) -> float:
        """The piston's work on the bed, J, at most: its target force over its whole travel, the
        starting height H, P L t H, and the kinetic energy of every grain at twice the cap,
        2 M v_max^2 (the speed a grain leaves a wall at v_max with, elastically)."""
        pc = self.piston
        height = float(bed.walls[pc.wall, 0, 1])
        mass = float(np.sum(bed.topology.cluster_mass))
        return pc.pressure * pc.length * pc.thickness * height + 2.0 * mass * pc.max_speed ** 2

    # ---------------------------------------------------------- checkpoints
    def state(self) -> dict:
        return {**super().state(), "piston_velocity": self.velocity}

    def restore(self, s: dict) -> None:
        super().restore(s)
        self.velocity = float(s["piston_velocity"])
