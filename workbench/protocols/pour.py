"""Natural accumulation: the real gravity and material from the start, one stage."""
from __future__ import annotations

from .base import Protocol, Stage


class Pour(Protocol):
    """Grains fall under g with their real Young's modulus and restitution until packed."""

    kind = "pour"
    sections = ()   # the preset sections under protocol it reads

    def stages(self) -> tuple[Stage, ...]:
        m = self.p.material
        return (Stage("pour", m.young, m.restitution, final=True, note="real parameters throughout"),)
