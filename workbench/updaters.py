"""The run's updaters beside the protocol: what changes the bed or the world between chunks.

In HOOMD-blue's terms the protocol (workbench.protocols) is the updater that owns the stage
changes; these are the two others: `RainFeed` inserts a rain group's grains at their events
(workbench.insertion), `Schedule` applies preset.schedule's actions when they are due
(workbench.actions). Each acts through the engine's and the protocol's public verbs.
"""
from __future__ import annotations

import math
import sys

import numpy as np

from .bed import Bed
from .errors import PresetError, WorkbenchError
from .insertion import Rain, bed_top
from .triggers import TIME_TOLERANCE


class RainFeed:
    """A rain group's insertion over time (None: the preset has none) and its warnings."""

    def __init__(self):
        self.rain: Rain | None = None
        self.warnings: list[str] = []   # (the summary's warnings)

    def start(self, preset, full: Bed, protocol) -> Bed:
        """The rain schedule for the bed built with every grain; its first event's grains placed at
        t = 0 among the grains placed at the start. Returns the live bed the world is built for."""
        self.rain = Rain(preset, full, protocol.ratio, protocol.bed_depth)
        warning = self.rain.first_event()
        bed = self.rain.live_bed()
        if bed.n_clusters == 0:      # (the first event's warning would say it twice)
            raise PresetError(preset.source, f"{self.rain.key}.region", list(self.rain.region),
                              f"not one grain of the group (bounding diameter {2.0 * self.rain.bound[0]:.4g} m, "
                              "its coat included) fits in the region clear of the walls: enlarge it")
        self._note(warning)
        protocol.fit_coats(bed)
        return bed

    @property
    def next_time(self) -> float:
        """The next insertion event's time, s (inf: none)."""
        return self.rain.next_time if self.rain is not None else math.inf

    @property
    def raining(self) -> bool:
        """Grains still enter (no stage ends on settling, the bed is not packed)."""
        return self.rain is not None and self.rain.active

    def _note(self, msg: str | None) -> None:
        """A rain warning, once, into the summary's warnings and on stderr."""
        if msg is not None:
            self.warnings.append(msg)
            print(f"warning: {msg}", file=sys.stderr, flush=True)

    def due(self, engine, protocol, settled) -> None:
        """Before a chunk: the insertion event due now, its grains written into the world with the
        coats of the stage (Engine.grow); at the insertion's end, settling (`settled`, a
        computes.PackedWatch) is judged afresh."""
        rain = self.rain
        if not (rain.active and engine.t >= rain.next_time - TIME_TOLERANCE):
            return
        world, bed = engine.world, engine.bed
        st = world.state()
        reach = bed.topology.element_radius * (1.0 + rain.coat_ratio)
        tops = st["cluster_position"][:, -1] + engine.reach   # (the up axis: y, 3-D z)
        element_cluster = bed.topology.element_cluster
        walls = engine.standing_walls() if engine.ctl.moving else None   # a piston where it stands now
        placed, msg = rain.event(engine.t, st["element_position"], reach,
                                 lambda: bed_top(world.contacts(), element_cluster, tops), walls)
        self._note(msg)
        if not rain.active:
            settled.restart()   # settling is judged from the end of the insertion on
        if placed:
            full = protocol.full_coat   # the stage's coat fraction, as the grains there have it
            j = int(np.argmax(full))
            scale = float(engine.ctl.coat[j] / full[j]) if full[j] > 0 else 0.0
            engine.grow(rain.live_bed(), lambda radius: scale * protocol.ratio * radius, rain.key)

    def restore(self, engine, state: dict, arrays: dict) -> None:
        """The rain from a checkpoint, the world grown to the grains inserted by then (their state
        follows with the world's)."""
        self.rain.restore(state, {k: arrays.pop(k) for k in ("rain_position", "rain_angle")})
        engine.grow(self.rain.live_bed(), np.zeros_like, self.rain.key)


class Schedule:
    """preset.schedule's actions, applied in order after the chunk they fall due in."""

    def __init__(self, actions: tuple):
        self.actions = actions
        self.next = 0                # the next action to apply

    def limit(self, n: int, t: float, steps: int, dt: float) -> int:
        """The chunk of n steps from (t, steps) cut to end where the next action falls."""
        if self.next >= len(self.actions):
            return n
        a = self.actions[self.next]
        to_action = a.steps - steps if a.steps is not None else math.ceil((a.t - t) / dt - 1e-9)
        return int(min(n, max(1, to_action)))

    def apply_due(self, run) -> None:
        """Apply the actions that are due (workbench.actions) to `run` (workbench.run.Run)."""
        from . import actions
        while self.next < len(self.actions):
            a = self.actions[self.next]
            due = run.s.steps >= a.steps if a.steps is not None else run.s.t >= a.t - TIME_TOLERANCE
            if not due:
                return
            try:
                actions.apply(run, a.action, a.value)
            except ValueError as exc:
                raise WorkbenchError(f"schedule[{self.next}] ({a.action} at t = {a.t} s): {exc}") from None
            self.next += 1

    def resume_at(self, n: int) -> None:
        """The next action to apply is the n-th (a checkpoint's)."""
        self.next = n

    def pours_within(self, n: int) -> bool:
        """The first n actions pour grains."""
        return any(a.action == "pour" for a in self.actions[:n])
