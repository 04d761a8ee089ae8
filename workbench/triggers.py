"""Triggers: when each of the run's computes, writers and updaters acts (HOOMD-blue's triggers).

`Periodic` fires on simulated time, every `every` s from `next`; `EveryWall` on wall-clock
seconds since it last fired; `OnStageChange` when the protocol's stage differs from the one it
last fired at. Each is asked `due(...)` and told `fired()`; none acts itself.
"""
from __future__ import annotations

TIME_TOLERANCE = 1e-12   # s: a time within this of an event's counts as reaching it


class Periodic:
    """Due at simulated times next, next + every, next + 2 every, ... (a measurement, a frame)."""

    def __init__(self, every: float, next_time: float = 0.0):
        self.every = every
        self.next = next_time

    def due(self, t: float) -> bool:
        return t >= self.next - TIME_TOLERANCE

    def fired(self) -> None:
        self.next += self.every

    def resume_at(self, next_time: float) -> None:
        """Due next at `next_time`, s (a checkpoint's)."""
        self.next = next_time


class EveryWall:
    """Due when more than `seconds` have passed on `clock` (a callable, s) since it last fired."""

    def __init__(self, seconds: float, clock):
        self.seconds, self.clock = seconds, clock
        self.last = 0.0

    def due(self) -> bool:
        return self.clock() - self.last > self.seconds

    def fired(self) -> None:
        self.last = self.clock()


class OnStageChange:
    """Due when the protocol's stage is not the one it last fired at (or was made at)."""

    def __init__(self, protocol):
        self.protocol = protocol
        self.seen = protocol.stage

    def due(self) -> bool:
        return self.protocol.stage != self.seen

    def fired(self) -> None:
        self.seen = self.protocol.stage
