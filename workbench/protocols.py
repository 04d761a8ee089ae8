"""Packing protocols: each is a small object that changes the world's parameters over time.

Contract (every protocol):
- `start(ctl)`: set the initial parameters through the controls.
- `update(t, ctl)`: called before every chunk of steps with the simulated time;
  applies ramps and stage switches.
- `observe(t, energy_ratio, phi, ctl)`: called after every measurement; may
  end a stage (e.g. the ICA release criterion).
- `stage` (label written to the time series), `gravity_factor`, and
  `final` (True once the world holds the real parameters, so the shared
  packed criterion applies).
Protocols talk to the world only through `Controls` (run.py).

References: ICA, Wang, Huang & Xuan, Powders 2023, 2, 205-215, Secs. 4-5;
SAA by gravity (Huang, 2009, as in the ICA paper) and by stiffness (Pickett
et al., PRL 2000).
"""
from __future__ import annotations

import math

import numpy as np

from . import physics
from .measure import SteadyCriterion
from .preset import Preset


class Pour:
    """Natural accumulation: real gravity and material from the start."""

    name = "pour"

    def __init__(self, preset: Preset):
        self.p = preset
        self.stage = "pour"
        self.gravity_factor = 1.0
        self.final = True

    def coats(self, radii: np.ndarray, g: float, depth: float) -> np.ndarray:
        """Imaginary coat d_c of every element, m (none)."""
        return np.zeros_like(radii)

    def coat_ratio(self, g: float, depth: float) -> float:
        """d_c / r of the coats (none)."""
        return 0.0

    def start(self, ctl) -> None:
        ctl.set_material(self.p.material.young, self.p.material.restitution)
        ctl.set_gravity_factor(1.0)
        ctl.retime()

    def update(self, t: float, ctl) -> None:
        pass

    def observe(self, t: float, energy_ratio: float, phi: float, ctl) -> None:
        pass

    def state(self) -> dict:
        return {"stage": self.stage, "gravity_factor": self.gravity_factor, "final": self.final}

    def restore(self, s: dict, ctl) -> None:
        self.stage, self.gravity_factor, self.final = s["stage"], s["gravity_factor"], s["final"]


class SAA(Pour):
    """Simulated annealing: gravity k0 g -> g (or Y soft -> real) at a uniform rate, then held.

    Gravity variant: k(t) = k0 + (1 - k0) t / T for t < T, then 1 (the paper:
    10 g -> 1 g over 36 s). Stiffness variant: Y(t) = Y0 (Y / Y0)^(t / T),
    uniform in log Y, with the time step recomputed as Y changes.
    """

    name = "saa"

    def __init__(self, preset: Preset):
        super().__init__(preset)
        self.s = preset.protocol.saa
        self.stage = "ramp"
        self.final = False

    def _young(self, t: float) -> float:
        if self.s.variant != "stiffness":
            return self.p.material.young
        y0, y1 = self.s.young_start, self.p.material.young
        frac = min(1.0, t / self.s.ramp_time) if self.s.ramp_time > 0 else 1.0
        return y0 * (y1 / y0) ** frac

    def max_gravity_factor(self) -> float:
        return self.s.gravity_factor if self.s.variant == "gravity" else 1.0

    def start(self, ctl) -> None:
        ctl.set_material(self._young(0.0), self.p.material.restitution)
        self._apply(0.0, ctl)

    def _apply(self, t: float, ctl) -> None:
        T = self.s.ramp_time
        if self.s.variant == "gravity":
            k0 = self.s.gravity_factor
            self.gravity_factor = k0 + (1.0 - k0) * t / T if t < T else 1.0
            ctl.set_gravity_factor(self.gravity_factor)
        else:
            ctl.set_material(self._young(t), self.p.material.restitution)
            ctl.set_gravity_factor(1.0)
        ctl.retime(gravity_factor=self.max_gravity_factor())
        if t >= T:
            self.stage, self.final = "hold", True

    def update(self, t: float, ctl) -> None:
        if not self.final:
            self._apply(t, ctl)


class ICA(Pour):
    """The Imaginary Coating Algorithm: a coated, low-restitution stage, then release.

    Coated stage (ICA paper Sec. 4): contact radius r + d_c per element,
    d_c = coat_factor x delta_max(r) from the corrected Eq. (6)-(7) at the bed
    depth D, for the stage's Young's modulus; restitution lowered (paper: 0.02);
    optionally Y softened (a longer time step). Release, on a set time or when
    E_k/E_ref and the packing fraction's drift settle: real restitution,
    Young's modulus and time step; coats removed at once (paper) or shrunk
    linearly over `shrink_time` (the paper's conclusion). Stages: "coated",
    "shrinking" (shrink only), "released" (final).
    """

    name = "ica"

    def __init__(self, preset: Preset):
        super().__init__(preset)
        self.c = preset.protocol.ica
        self.stage = "coated"
        self.final = False
        self.release_time: float | None = None
        self.full_coat: np.ndarray | None = None
        rel = self.c.release
        self.criterion = SteadyCriterion(rel.energy_ratio, rel.drift, rel.window)

    def stage_young(self) -> float:
        return self.c.young if self.c.young is not None else self.p.material.young

    def coats(self, radii: np.ndarray, g: float, depth: float) -> np.ndarray:
        """d_c per element, sized for the coated stage's Young's modulus (ICA paper Eq. (6)-(7))."""
        self.full_coat = self.coat_ratio(g, depth) * np.asarray(radii, dtype=np.float64)
        return self.full_coat

    def coat_ratio(self, g: float, depth: float) -> float:
        m = self.p.material
        return float(physics.coat_thickness(np.array([1.0]), self.c.coat_factor, m.density, depth, g,
                                            self.stage_young(), m.poisson)[0])

    def start(self, ctl) -> None:
        ctl.set_material(self.stage_young(), self.c.restitution)
        ctl.set_coats(self.full_coat)
        ctl.set_gravity_factor(1.0)
        ctl.retime()

    def _ready(self, t: float) -> bool:
        return True

    def observe(self, t: float, energy_ratio: float, phi: float, ctl) -> None:
        if self.stage != "coated":
            return
        rel = self.c.release
        settled = self.criterion.feed(t, energy_ratio, phi)
        if rel.time is not None:
            due = t >= rel.time
        else:
            due = settled or (rel.max_time is not None and t >= rel.max_time)
        if due and self._ready(t):
            self._release(t, ctl)

    def _release(self, t: float, ctl) -> None:
        """Real restitution, stiffness and time step; coats off or shrinking."""
        self.release_time = t
        ratio = float(np.max(self.full_coat / ctl.bed.topology.element_radius))
        v_drop = max(drop_speed(ctl.depth, ratio, ctl.g), 0.01)
        ctl.set_material(self.p.material.young, self.p.material.restitution)
        if self.c.removal == "instant":
            ctl.set_coats(np.zeros_like(self.full_coat))
            self.stage, self.final = "released", True
        else:
            self.stage = "shrinking"
        ctl.retime(v_expected=v_drop)

    def update(self, t: float, ctl) -> None:
        if self.stage == "shrinking":
            frac = (t - self.release_time) / self.c.shrink_time
            if frac >= 1.0:
                ctl.set_coats(np.zeros_like(self.full_coat))
                self.stage, self.final = "released", True
            else:
                ctl.set_coats(self.full_coat * (1.0 - frac))

    def state(self) -> dict:
        s = super().state()
        s["release_time"] = self.release_time
        return s

    def restore(self, s: dict, ctl) -> None:
        super().restore(s, ctl)
        self.release_time = s["release_time"]


class ICASAA(ICA):
    """ICA and SAA at once (the paper's Sec. 6): coats and the gravity ramp; release waits for 1 g.

    Uses protocol.saa's gravity_factor and ramp_time (the gravity variant).
    """

    name = "ica+saa"

    def start(self, ctl) -> None:
        super().start(ctl)
        k0 = self.p.protocol.saa.gravity_factor
        self.gravity_factor = k0
        ctl.set_gravity_factor(k0)
        ctl.retime(gravity_factor=k0)

    def _ready(self, t: float) -> bool:
        return t >= self.p.protocol.saa.ramp_time

    def update(self, t: float, ctl) -> None:
        T, k0 = self.p.protocol.saa.ramp_time, self.p.protocol.saa.gravity_factor
        k = k0 + (1.0 - k0) * t / T if t < T else 1.0
        if k != self.gravity_factor:
            self.gravity_factor = k
            ctl.set_gravity_factor(k)
        super().update(t, ctl)


PROTOCOLS = {"pour": Pour, "saa": SAA, "ica": ICA, "ica+saa": ICASAA}


def make_protocol(preset: Preset):
    return PROTOCOLS[preset.protocol.kind](preset)


def drop_speed(depth: float, coat_ratio: float, g: float) -> float:
    """Speed of the bed's top after free fall through the stacked coat gaps, m/s.

    Removing coats of d_c = coat_ratio x r leaves gaps summing to about
    coat_ratio x D over a bed of depth D.
    """
    return math.sqrt(2.0 * g * max(coat_ratio * depth, 0.0))
