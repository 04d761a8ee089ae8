"""The controls: the protocols' only handle on the world, physical setters that keep dt consistent.

Below the protocols (workbench.protocols) and above the engine (fields.world):
a protocol says "Young's modulus Y, restitution e, gravity k g, these coats";
the controls turn that into the engine's parameters through the one law model
(workbench.laws) and keep the time step within the rule and the measured
stability limit.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass

import numpy as np

from fields.world import World

from .bed import Bed
from .laws import contact_laws, free_fall_speed, rule_time_step
from .physics import length
from .preset import Preset

SPRING_NUMBER = 0.5  # dt x sqrt(largest sum k/m of a cluster's contacts) at most this (Verlet: < 2)


@dataclass(frozen=True)
class TimeStep:
    """The time step the world runs with and what bounds it: summary.json's `timestep`, these names.

    The rule's result (workbench.laws.rule_time_step: SPEC.md "Time step") at the
    stage's Young's modulus and v_max, and the step taken within it and the
    measured stability limit (Controls.stabilise)."""
    dt: float                   # the step the world takes, s
    rayleigh_time: float        # Rayleigh time of the smallest element, s
    contact_time: float         # elastic contact time of the lightest contact points at v_max, s
    limit: str                  # what bounds dt: rayleigh, contact or stability
    v_max: float                # the impact speed the rule assumed, m/s
    dt_rule: float              # the rule's dt, s
    rule_limit: str             # what bounds the rule's dt: rayleigh or contact
    dt_stability: float | None  # the measured stability limit, s (None: not measured yet)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class WorldSettings:
    """What the world holds now, read back from the engine's own parameters (Controls.read_back),
    and the physical values the controls set them from."""
    gravity: list[float]        # the gravity vector the world applies, m/s^2
    gravity_factor: float       # its magnitude / the preset's g, 1
    pair_y: float               # grain-grain effective Young's modulus, Pa
    pair_g: float               # grain-grain effective shear modulus, Pa
    pair_beta: float            # grain-grain damping ratio beta(e), 1
    pair_mu: float              # grain-grain Coulomb mu, 1
    wall_beta: list[float]      # each wall's damping ratio, 1
    wall_mu: list[float]        # each wall's Coulomb mu, 1
    coat_max: float             # thickest coat the world holds, m
    dt: float                   # the step the world takes, s
    young: float                # grains' Young's modulus the controls set, Pa
    restitution: float          # grain-grain COR the controls set, 1
    friction: float             # grains' Coulomb mu the controls set, 1


class Controls:
    """The protocols' only handle on the world: physical setters that keep dt consistent."""

    def __init__(self, world: World, preset: Preset, bed: Bed):
        self.world, self.p, self.bed = world, preset, bed
        self.g0 = np.array(preset.gravity, dtype=np.float64)
        self.g = length(self.g0)
        self.young = preset.material.young
        self.restitution = preset.material.restitution
        self.friction = preset.material.friction
        self.gravity_factor = 1.0
        self.local_damping = 0.0          # Cundall's local damping alpha the world holds, 1
        self.coat = np.zeros(bed.n_elements)
        self.moving: list[int] = []       # the wall segments allowed to move (move_walls)
        self.timestep: TimeStep | None = None   # set by the first retime
        self.v_measured: float | None = None   # timestep.adapt: speed bound from the last measurement, m/s
        self.dt_stable = math.inf        # stability limit measured over the last chunk, s
        self.damping_number = 0.0        # that chunk's largest dt x sum c/m of one cluster
        self._dt_set: float | None = None   # the dt last handed to the world
        self.laws = contact_laws(preset.material, preset.container.material, preset.contact,
                                 self.young, self.restitution)
        self.warnings: list[str] = []

    def set_material(self, young: float, restitution: float, friction: float | None = None) -> None:
        """Grain Young's modulus (Pa), restitution and friction (None: the preset's); walls follow
        unless their own are set (workbench.laws)."""
        self.young, self.restitution = young, restitution
        material = self.p.material if friction is None else dataclasses.replace(self.p.material, friction=friction)
        self.friction = material.friction
        self.laws = contact_laws(material, self.p.container.material, self.p.contact, young, restitution)
        pair, wall = self.laws.pair, self.laws.wall
        self.world.set_pair_params(*pair.engine)
        for k in range(len(self.bed.walls)):
            self.world.set_wall_params(k, *wall.engine)
        self.world.set_rolling(pair.rolling, [wall.rolling] * len(self.bed.walls))

    def set_gravity_factor(self, k: float) -> None:
        self.gravity_factor = k
        self.world.set_gravity(*(k * self.g0))

    def set_local_damping(self, alpha: float) -> None:
        """Cundall's local non-viscous damping alpha (0: off); the time step does not depend on it
        (it only ever lowers a body's acceleration)."""
        self.local_damping = float(alpha)
        self.world.set_local_damping(self.local_damping)

    def set_coats(self, coat: np.ndarray) -> None:
        self.coat = np.asarray(coat, dtype=np.float64)
        self.world.set_coats(self.coat)

    # the walls that move (a servo piston, workbench.protocols.compress)
    def move_walls(self, walls) -> None:
        """Let the wall segments `walls` (indices into the bed's walls) move: before the world's
        first step (fields/walls.py compiles the moving-wall code in then)."""
        self.moving = sorted({int(w) for w in walls} | set(self.moving))
        self.world.allow_moving_walls(self.moving)

    def set_wall_velocity(self, w: int, velocity) -> None:
        """Wall segment w's translation velocity (vx, vy), m/s, from the next step on."""
        self.world.set_wall_velocity(w, velocity)

    def wall_load(self, w: int) -> np.ndarray:
        """What the grains exert on wall segment w: (F_x, F_y, touching contacts, their normal
        stiffness sum, N/m), the force in N as the engine's (fields/contacts.py wall_loads)."""
        return self.world.wall_loads()[w]

    def wall_segment(self, w: int) -> np.ndarray:
        """Wall segment w where it stands now, (2, 2), m."""
        return self.world.wall_segments()[w]

    def retime(self, gravity_factor: float = 1.0, v_expected: float | None = None) -> float:
        """Recompute the rule dt = min(timestep.rayleigh_fraction x dt_R, t_c(v_max) /
        timestep.steps_per_contact) (defaults 0.2 and 50) for the current Young's modulus (SPEC.md).

        t_c is the elastic Hertz contact of the two lightest contact points of
        the bed (PHYSICS.md: an ellipse's tip weighs about m / 4.5) through the
        smallest contact radii. v_max: timestep.v_max if set, else `v_expected`
        (a protocol's estimate at a stage change), else with timestep.adapt the
        bound set by the last measurement (`adapt`), else free fall from the
        highest grain under gravity_factor x g. The step the world takes is
        the smaller of this and the measured stability limit (`stabilise`).
        """
        ts = self.p.timestep
        if ts.v_max is not None:
            v_max = ts.v_max
        elif v_expected is not None:
            v_max = v_expected
        elif self.v_measured is not None:
            v_max = self.v_measured
        else:
            v_max = free_fall_speed(self.bed, self.g, gravity_factor)
        rule = rule_time_step(ts, self.p.material, self.bed.topology, self.young, v_max, self.coat, self.laws)
        self.timestep = TimeStep(dt=rule["dt"], rayleigh_time=rule["rayleigh_time"], contact_time=rule["contact_time"],
                                 limit=rule["limit"], v_max=rule["v_max"], dt_rule=rule["dt"],
                                 rule_limit=rule["limit"], dt_stability=None)
        return self._apply_dt()

    def stabilise(self, damping_rate: float, spring_rate2: float, primed: bool = False) -> float:
        """Bring dt within the stability limit measured over the last chunk of steps.

        damping_rate: the largest sum over one cluster's contacts of c/m (1/s:
        the explicit dashpots, normal and Mindlin tangential, with the contact
        point's masses; the Coulomb ramp is implicit, fields/laws.py);
        spring_rate2: the same of k/m (1/s^2). The limit is dt <= timestep.damping_number / damping_rate and
        dt <= 0.5 / sqrt(spring_rate2) (PHYSICS.md "Stability is per body"); it
        falls at once and rises by at most 25 % a chunk. `primed`: the demands
        are the priming's, of the bed as it starts (World.prime), so the first
        chunk runs within the limit; the damping number is then the one that
        chunk will run at.
        """
        limit = math.inf
        if damping_rate > 0.0:
            limit = self.p.timestep.damping_number / damping_rate
        if spring_rate2 > 0.0:
            limit = min(limit, SPRING_NUMBER / math.sqrt(spring_rate2))
        if math.isfinite(self.dt_stable):
            limit = min(limit, 1.25 * self.dt_stable)
        self.dt_stable = limit
        # the chunk's damping number: its largest dt x sum c/m, at the dt it ran (or, primed, will run) with
        ran_with = self.timestep.dt if self.timestep is not None else math.nan
        dt = self._apply_dt()
        self.damping_number = (dt if primed else ran_with) * damping_rate
        return dt

    def _apply_dt(self) -> float:
        """dt = timestep.factor x min(rule, stability limit), or the user's timestep.dt (warned when unsafe)."""
        ts, info = self.p.timestep, self.timestep
        if info is None:
            return float("nan")
        safe = min(info.dt_rule, self.dt_stable)
        dt = ts.factor * safe
        if ts.dt is not None:
            if ts.dt > safe * (1 + 1e-9):
                why = (f"the measured stability limit {self.dt_stable:.4g} s" if self.dt_stable < info.dt_rule else
                       f"{ts.rayleigh_fraction:g} x Rayleigh time {info.rayleigh_time:.4g} s, contact time "
                       f"{info.contact_time:.4g} s / {ts.steps_per_contact:g} at {info.v_max:.3g} m/s")
                msg = f"timestep.dt = {ts.dt:.4g} s exceeds the safe {safe:.4g} s ({why})"
                if not any(w.startswith(f"timestep.dt = {ts.dt:.4g} s exceeds") for w in self.warnings):
                    self.warnings.append(msg)
                    print(f"warning: {msg}", file=sys.stderr, flush=True)
            dt = ts.dt
        self.timestep = dataclasses.replace(
            info, dt=dt, limit="stability" if self.dt_stable < info.dt_rule else info.rule_limit,
            dt_stability=self.dt_stable if math.isfinite(self.dt_stable) else None)
        if dt != self._dt_set:
            self.world.set_dt(dt)
            self._dt_set = dt
        return dt

    def warn(self, msg: str) -> None:
        """A warning for the summary's `warnings`, and on stderr."""
        self.warnings.append(msg)
        print(f"warning: {msg}", file=sys.stderr, flush=True)

    def adapt(self, speed: float, interval: float) -> None:
        """timestep.adapt: dt for 2 x (the measured largest speed + what gravity adds in
        one measurement interval); the Rayleigh limit still caps it (SPEC.md "Time step")."""
        self.v_measured = 2.0 * (speed + self.g * self.gravity_factor * interval)
        self.retime(self.gravity_factor)

    def state(self) -> dict:
        return {"young": self.young, "restitution": self.restitution, "friction": self.friction,
                "gravity_factor": self.gravity_factor, "local_damping": self.local_damping,
                "timestep": self.timestep.to_dict() if self.timestep is not None else None,
                "v_measured": self.v_measured,
                "dt_stable": self.dt_stable if math.isfinite(self.dt_stable) else None,
                "walls": {"moving": self.moving, **self.world.wall_motion()} if self.moving else None}

    def restore(self, c: dict, coat: np.ndarray, dt: float | None = None) -> None:
        """Continue from `state()` and the coats `coat`, m; `dt`: the step the world took then, s,
        handed to it again (None: the world's checkpoint brings its own)."""
        self.set_material(c["young"], c["restitution"], c["friction"])
        self.set_gravity_factor(c["gravity_factor"])
        self.set_local_damping(c.get("local_damping", 0.0))
        self.set_coats(coat)
        if c.get("walls"):   # the moving walls where they stood (the world's checkpoint has fixed ones only)
            self.move_walls(c["walls"]["moving"])
            self.world.set_wall_motion(c["walls"])
        self.timestep = TimeStep(**c["timestep"]) if c["timestep"] else None
        self.v_measured = c.get("v_measured")
        self.dt_stable = c["dt_stable"] if c.get("dt_stable") is not None else math.inf
        self._dt_set = self.timestep.dt if self.timestep is not None else None   # the world's dt comes with its checkpoint
        if dt is not None:
            self.world.set_dt(dt)
            self._dt_set = dt

    def read_back(self) -> WorldSettings:
        """What the world holds now, read from the engine's own fields (not from the controls' values)."""
        w = self.world
        g = np.asarray(w.gravity.to_numpy(), dtype=float)
        coat = w.live(w.coat)
        return WorldSettings(gravity=g.tolist(), gravity_factor=length(g) / self.g if self.g else 0.0,
                             pair_y=float(w.pair_y[None]), pair_g=float(w.pair_g[None]),
                             pair_beta=float(w.pair_beta[None]), pair_mu=float(w.pair_mu[None]),
                             wall_beta=w.live(w.wall_beta).tolist(), wall_mu=w.live(w.wall_mu).tolist(),
                             coat_max=float(coat.max()) if coat.size else 0.0, dt=float(w.dt[None]),
                             young=self.young, restitution=self.restitution, friction=self.friction)

    def dt_now(self) -> float:
        """The step the world takes now, s (its own field: a checkpoint's or the controls' last)."""
        return float(self.world.dt[None])

    def grow(self, bed: Bed, coat: np.ndarray) -> None:
        """The bed the world was extended to (grains inserted past its live counts, fields/insert.py)
        and the new elements' coats, m, appended to the coats the world holds."""
        self.bed = bed
        self.coat = np.concatenate([self.coat, np.asarray(coat, dtype=np.float64)])

    def use_world(self, world: World, bed: Bed) -> None:
        """Drive `world`, built anew for `bed` (a pour's larger bed): the settings are the protocol's
        to apply again (Protocol.apply), the time step is handed to the new world with them."""
        self.world, self.bed, self._dt_set = world, bed, None
        if self.moving:   # the new world's walls stand as the bed's (a pour rebuilds them)
            self.world.allow_moving_walls(self.moving)
