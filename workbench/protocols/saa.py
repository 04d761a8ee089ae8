"""Simulated annealing (the ICA paper's comparison): gravity k0 g -> g, or Y soft -> real, then held.

Gravity variant (Huang, 2009, as in the ICA paper Sec. 5): k(t) = k0 + (1 - k0) t / T
for t < T, then 1 (the paper: 10 g -> 1 g over 36 s). Stiffness variant (Pickett
et al., PRL 2000): Y(t) = Y0 (Y / Y0)^(t / T), uniform in log Y, the time step
re-derived as Y changes. Preset section: protocol.saa (its keys and checks are this module's).
"""
from __future__ import annotations

from dataclasses import dataclass

from ..schema import OwnedSection, choice, interval, non_negative, opt, optional, positive
from .base import End, Protocol, Ramp, Stage


@dataclass(frozen=True)
class SAASection:
    """The preset's protocol.saa."""
    variant: str = opt("gravity", choice("gravity", "stiffness"),
                       "gravity: g x k0 -> 1 (Huang); stiffness: Y soft -> real (Pickett et al.)")
    gravity_factor: float = opt(10.0, interval(1.0, 1000.0), "k0: initial gravity factor (paper: 10)")
    ramp_time: float = opt(36.0, non_negative, "duration of the uniform ramp to the real value, s (paper: 36)")
    young_start: float | None = opt(None, optional(positive), "stiffness variant: initial Young's modulus, Pa")


@dataclass(frozen=True)
class SAAParams:
    variant: str            # gravity or stiffness
    gravity_factor: float   # k0, 1
    ramp_time: float        # T, s
    young_start: float | None   # Y0 (stiffness variant), Pa

    @classmethod
    def from_preset(cls, preset) -> "SAAParams":
        s = preset.protocol.saa
        return cls(s.variant, s.gravity_factor, s.ramp_time, s.young_start)

    def gravity(self) -> float | Ramp:
        """The gravity factor over the run: the ramp k0 -> 1 (gravity variant), else 1."""
        if self.variant != "gravity":
            return 1.0
        return Ramp(self.gravity_factor, 1.0, self.ramp_time, key="protocol.saa.gravity_factor, ramp_time")

    @property
    def largest_gravity(self) -> float:
        return self.gravity_factor if self.variant == "gravity" else 1.0


def check(preset, fail) -> None:
    """Cross-field checks of protocol.saa; `fail(key, value, allowed)` raises the preset error."""
    s = preset.protocol.saa
    if s.variant == "stiffness" and s.young_start is None:
        fail("protocol.saa.young_start", None, "the stiffness variant needs a starting Young's modulus")


SECTION = OwnedSection("saa", SAASection, "simulated annealing parameters (kinds saa, ica+saa)", check)


class SAA(Protocol):
    """The ramp stage, then the hold stage at the real values (final)."""

    kind = "saa"
    sections = ("saa",)   # the preset sections under protocol it reads

    @staticmethod
    def params_from(preset) -> SAAParams:
        return SAAParams.from_preset(preset)

    def stages(self) -> tuple[Stage, ...]:
        m, s = self.p.material, self.params
        k_max = s.largest_gravity      # the time step assumes the ramp's largest gravity throughout
        if s.variant == "gravity":
            young, note = m.young, f"gravity {s.gravity_factor:g} g -> 1 g over {s.ramp_time:g} s"
        else:
            young = Ramp(s.young_start, m.young, s.ramp_time, log=True, key="protocol.saa.variant = 'stiffness'")
            note = f"Young's modulus {s.young_start:g} -> {m.young:g} Pa over {s.ramp_time:g} s"
        return (Stage("ramp", young, m.restitution, gravity=s.gravity(), dt_gravity=k_max,
                      end=End(at=s.ramp_time, at_key="protocol.saa.ramp_time"), note=note),
                Stage("hold", m.young, m.restitution, dt_gravity=k_max, final=True,
                      note="real gravity and material, held"))
