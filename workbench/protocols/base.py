"""What every packing protocol is: a stage plan, and the one executor that drives the world through it.

A protocol (one module each: pour, saa, ica, ica_saa) reads its preset
section into a frozen parameter dataclass, prepares the bed (ICA: the bed
depth and the coats, computed once) and writes its **stage plan**: the
sequence of :class:`Stage` with their material, gravity, coat and time-step
settings and the condition that ends each. :class:`Protocol` executes any
plan through the controls (workbench.controls), and the LAMMPS deck
(workbench.exports.deck) translates the same plan, so the two cannot drift.

Run-loop contract: `start(ctl)` enters the first stage; `update(t, ctl)` is
called before every chunk of steps with the simulated time (ramps, timed
stage ends); `observe(t, energy_ratio, phi, ctl)` after every measurement
(settling criteria). `stage` (the label written to the time series) and
`final` (True once the world holds the real parameters, so the shared packed
criterion applies) say where it is.
"""
from __future__ import annotations

import abc
import copy
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..measure import SteadyCriterion
from ..physics import length
from ..preset import container_3d

# Every stage name a plan may use (the renderer's stage colours are keyed by these).
STAGE_NAMES = ("pour", "ramp", "hold", "coated", "shrinking", "finishing", "released")
DEFAULT_PACKING = 0.82      # packing fraction assumed to estimate a 2-D bed's depth before it is packed
DEFAULT_PACKING_3D = 0.60   # ... a 3-D bed's (random packings of spheres: 0.55-0.64)


@dataclass(frozen=True)
class Ramp:
    """A value from `start` to `end` over the simulated time [since, until] (since = 0 unless
    set), s, then held at `end`.

    Linear (SAA by gravity: k(t) = k0 + (1 - k0) t / T), or uniform in log (SAA by
    stiffness: Y(t) = Y0 (Y / Y0)^(t / T)).
    """
    start: float
    end: float
    until: float
    log: bool = False
    key: str = ""          # the preset keys it comes from
    since: float = 0.0     # the ramp runs over [since, until] (a live ramp starts when asked)

    def at(self, t: float) -> float:
        span = self.until - self.since
        frac = min(1.0, max(0.0, (t - self.since) / span)) if span > 0 else 1.0
        if frac >= 1.0:
            return self.end
        if self.log:
            return self.start * (self.end / self.start) ** frac
        return self.start + (self.end - self.start) * frac

    @property
    def largest(self) -> float:
        return max(self.start, self.end)


def value_at(v: float | Ramp, t: float) -> float:
    """A stage setting at time t: a constant, or a Ramp's value."""
    return v.at(t) if isinstance(v, Ramp) else float(v)


@dataclass(frozen=True)
class Settle:
    """A settling criterion: E_k / E_ref below `energy_ratio` and phi's range below `drift` over `window` s."""
    energy_ratio: float
    drift: float
    window: float
    key: str              # the preset section it comes from (named in the deck and summaries)


@dataclass(frozen=True)
class End:
    """When a stage ends: the first of its conditions to hold (none: it runs to the end of the run).

    at: at this simulated time, s; after: this long after the stage began, s;
    settled: when the criterion holds (checked at measurements); latest: at this
    time at the latest, s; not_before: never before this time, s. Each `*_key`
    names the preset key a value comes from (for messages and the LAMMPS deck).
    """
    at: float | None = None
    after: float | None = None
    settled: Settle | None = None
    latest: float | None = None
    not_before: float | None = None
    at_key: str = ""
    after_key: str = ""
    latest_key: str = ""
    not_before_key: str = ""

    @property
    def never(self) -> bool:
        return self.at is None and self.after is None and self.settled is None and self.latest is None


@dataclass(frozen=True)
class Stage:
    """One stage of a protocol: what the world holds while it lasts and what ends it.

    young: grains' Young's modulus, Pa (or a Ramp); restitution: grain-grain COR
    (walls follow through workbench.laws); gravity: factor of the preset's g (or a
    Ramp); coat: imaginary coat as a fraction of the full coat (the protocol's
    `full_coat`) at the stage's start, shrinking linearly to `coat_end` over
    `end.after` when set; dt_gravity: the gravity factor the time-step rule assumes
    (the stage's largest); v_expected: the impact speed the rule assumes at entry,
    m/s (None: free fall); final: the real parameters (the packed criterion applies);
    friction: the grains' Coulomb mu while it lasts (None: the material's; walls follow
    unless container.material.friction is set, workbench.laws); local_damping: Cundall's
    local non-viscous damping alpha while it lasts (0: off; fields/integrate.py).
    """
    name: str
    young: float | Ramp
    restitution: float
    gravity: float | Ramp = 1.0
    coat: float = 0.0
    coat_end: float | None = None
    end: End = field(default_factory=End)
    dt_gravity: float = 1.0
    v_expected: float | None = None
    final: bool = False
    note: str = ""
    friction: float | None = None
    local_damping: float = 0.0

    def coat_at(self, t_in: float) -> float:
        """The coat fraction t_in s after the stage began."""
        if self.coat_end is None or self.end.after is None:
            return self.coat
        frac = min(1.0, t_in / self.end.after)
        return self.coat + (self.coat_end - self.coat) * frac


@dataclass(frozen=True)
class StageSettings:
    """What the world holds at one instant: the current stage's settings with the user's live
    overrides (Protocol.override) in their place."""
    young: float | Ramp          # grains' Young's modulus, Pa
    restitution: float           # grain-grain COR, 1
    friction: float | None       # grains' Coulomb mu (None: the material's)
    gravity: float | Ramp        # gravity factor, x the preset's g
    coat: float                  # coat fraction of the full coat (Protocol.full_coat), 1
    dt_gravity: float            # the gravity factor the time-step rule assumes, x g


class Protocol(abc.ABC):
    """A packing protocol: parameters, preparation and stage plan; executes its plan.

    Subclasses set `kind` (the preset's protocol.kind), `params_from(preset)` and
    `stages()`; ICA-like ones override `bed_depth`, `coat_ratio`. Everything the
    run needs to know about a protocol is asked of it here: no kind strings outside.
    """

    kind = "?"
    sections: tuple[str, ...] = ()   # the preset sections under `protocol` it reads
    release_stage: str | None = None  # the stage whose end is the protocol's release (summary.json)
    readings_type = None              # the workbench.rows.Readings its rows carry (None: none)

    def __init__(self, preset):
        self.p = preset
        self.params = self.params_from(preset)
        self.g = length(preset.gravity)
        self.dim = preset.dimension
        self.depth = math.nan                  # bed depth D, m (prepare)
        self.ratio = 0.0                        # d_c / r of the full coat (prepare)
        self.full_coat: np.ndarray | None = None
        self.plan: tuple[Stage, ...] = ()
        self.index = 0                          # the current stage
        self.entered: list[float] = []          # the time each stage began, s
        self.criteria: dict[str, SteadyCriterion] = {}
        self._overrides: dict = {}              # the user's live settings (override), this stage only

    # ---------------------------------------------------------- the protocol's own
    @staticmethod
    def params_from(preset):
        """The protocol's frozen parameters from its preset section."""
        return None

    @abc.abstractmethod
    def stages(self) -> tuple[Stage, ...]:
        """The stage plan, in order (each protocol module writes its own)."""

    def bed_depth(self, area: float) -> float:
        """The packed bed's expected depth D from the grains' total area (m^2; 3-D: volume, m^3), m."""
        return area / (self.floor_size() * self.default_packing())

    def floor_size(self) -> float:
        """The container's floor: its width, m (3-D: its area, m^2); a bed of grains of total
        area (volume) A at packing phi stands A / (phi x floor) deep."""
        return self.p.container.width if self.dim == 2 else container_3d(self.p).floor_area()

    def default_packing(self) -> float:
        """The packing fraction assumed for the expected depth (DEFAULT_PACKING, 3-D DEFAULT_PACKING_3D)."""
        return DEFAULT_PACKING if self.dim == 2 else DEFAULT_PACKING_3D

    def coat_ratio(self, depth: float) -> float:
        """d_c / r of the full imaginary coat for a bed of depth `depth` (none)."""
        return 0.0

    def clearance_ratio(self, area: float) -> float:
        """The coat ratio the bed's placement must leave room for (build_bed's clearance)."""
        return self.coat_ratio(self.bed_depth(area))

    # ---------------------------------------------------------- preparation
    def prepare(self, bed) -> None:
        """Bed depth, coats and the stage plan for this bed: computed once, here."""
        self.depth = self.bed_depth(float(np.sum(bed.cluster_measure)))
        self.ratio = self.coat_ratio(self.depth)
        self.fit_coats(bed)
        self.plan = self.stages()
        for st in self.plan:
            if st.name not in STAGE_NAMES:
                raise ValueError(f"stage name {st.name!r} is not one of {STAGE_NAMES}")
            if st.end.settled is not None:
                s = st.end.settled
                self.criteria[st.name] = SteadyCriterion(s.energy_ratio, s.drift, s.window)

    def fit_coats(self, bed) -> None:
        """The full coat of every element of `bed`, d_c = ratio x r: at preparation, and for the
        larger bed of a pour (its coats keep the d_c / r sized for the first bed's depth)."""
        self.full_coat = self.ratio * np.asarray(bed.topology.element_radius, dtype=np.float64)

    @property
    def max_gravity_factor(self) -> float:
        """The largest gravity factor any stage applies (the energy budget's)."""
        return max(v.largest if isinstance(v, Ramp) else float(v) for v in (st.gravity for st in self.plan))

    # ---------------------------------------------------------- where it is
    @property
    def current(self) -> Stage:
        return self.plan[self.index]

    @property
    def stage(self) -> str:
        return self.current.name

    @property
    def final(self) -> bool:
        return self.current.final

    def stage_times(self) -> dict[str, float]:
        """The time each stage entered so far began, s."""
        return {st.name: t for st, t in zip(self.plan, self.entered)}

    @property
    def release_time(self) -> float | None:
        """When the stage named `release_stage` ended (ICA's release), s; None if it has not."""
        names = [st.name for st in self.plan]
        if self.release_stage not in names:
            return None
        i = names.index(self.release_stage)
        return self.entered[i + 1] if i + 1 < len(self.entered) else None

    # ---------------------------------------------------------- execution
    def start(self, ctl) -> None:
        self.index, self.entered = 0, []
        self._enter(0, 0.0, ctl)
        self._advance_timed(0.0, ctl)

    def _enter(self, i: int, t: float, ctl) -> None:
        self.index = i
        self.entered.append(t)
        self._overrides = {}            # a stage change hands the world back to the plan
        self._apply(t, ctl)

    # the settings a user may override live (workbench.actions), each until the stage ends
    OVERRIDES = ("young", "restitution", "friction", "gravity_factor", "coats", "coat_factor")

    def _settings(self, t: float) -> StageSettings:
        """What the world holds at t: the current stage's settings, overridden where the user said."""
        st, o = self.current, self._overrides
        coat = st.coat_at(t - self.entered[-1]) * o.get("coat_factor", 1.0) if o.get("coats", True) else 0.0
        gravity = o.get("gravity_factor", st.gravity)
        return self._in_stage(StageSettings(
            young=o.get("young", st.young), restitution=o.get("restitution", st.restitution),
            friction=o.get("friction", st.friction), gravity=gravity, coat=coat,
            dt_gravity=max(st.dt_gravity, gravity.largest if isinstance(gravity, Ramp) else float(gravity))),
            t - self.entered[-1])

    def _in_stage(self, s: StageSettings, t_in: float) -> StageSettings:
        """The protocol's own settings t_in s into the current stage (none; ICA: stiffen_time's ramp)."""
        return s

    def primed(self, ctl) -> None:
        """The world is primed (its forces at t = 0 known): what the protocol reads of the bed
        before the first step (a servo's first speed). Nothing here."""

    def apply(self, t: float, ctl) -> None:
        """Put the current settings into the world again (a world built anew, after a pour)."""
        self._apply(t, ctl)

    def _apply(self, t: float, ctl) -> None:
        """Put the settings at t into the world through the controls, the time step re-derived."""
        s = self._settings(t)
        ctl.set_material(value_at(s.young, t), s.restitution, s.friction)
        ctl.set_gravity_factor(value_at(s.gravity, t))
        ctl.set_coats(s.coat * self.full_coat)
        ctl.set_local_damping(self.current.local_damping)
        ctl.retime(gravity_factor=s.dt_gravity, v_expected=self.current.v_expected)

    def override(self, name: str, value, t: float, ctl) -> None:
        """Hold `name` (one of OVERRIDES) at `value` until the current stage ends (None: the plan's again).

        A value the world refuses (coats wider than the contact grid holds: ValueError) changes
        nothing: the overrides, the controls and the engine's parameters are put back exactly as
        they were (the controls' checkpoint path), so a refused action leaves no trace to replay."""
        if name not in self.OVERRIDES:
            raise ValueError(f"{name!r} cannot be overridden; allowed: {', '.join(self.OVERRIDES)}")
        kept, controls = dict(self._overrides), copy.deepcopy(ctl.state())
        coat, dt = ctl.coat.copy(), ctl.dt_now()
        if value is None:
            self._overrides.pop(name, None)
        else:
            self._overrides[name] = value
        try:
            self._apply(t, ctl)
        except ValueError:
            self._overrides = kept
            ctl.restore(controls, coat, dt)
            raise

    # ---------------------------------------------------------- what the user holds (live)
    def held(self) -> dict:
        """The user's live settings, name (one of OVERRIDES) -> value, held until the stage ends."""
        return dict(self._overrides)

    @property
    def coats_on(self) -> bool:
        """False while the user holds the coats off (the `coats` action)."""
        return bool(self._overrides.get("coats", True))

    @property
    def ramping(self) -> bool:
        """A live gravity ramp (the `saa_ramp` action) is under way."""
        return isinstance(self._overrides.get("gravity_factor"), Ramp)

    @property
    def coat_factor(self) -> float | None:
        """The coats' d_c / delta_max now, the user's scale included; None: the protocol has none."""
        return None

    def coat_scale(self, factor: float) -> float:
        """The `coat_factor` override that puts the coats at `factor` x delta_max (ValueError: no coats)."""
        raise ValueError(f"the {self.kind} protocol has no coats")

    @property
    def last_stage(self) -> bool:
        """The current stage is the plan's last (nothing to release)."""
        return self.index + 1 >= len(self.plan)

    def release_now(self, t: float, ctl) -> bool:
        """End the current stage now (the user's "release"); False when it is the last."""
        if self.last_stage:
            return False
        self._next(t, ctl)
        self._advance_timed(t, ctl)
        return True

    def _due(self, t: float, settled: bool) -> bool:
        end = self.current.end
        if end.never:
            return False
        if end.not_before is not None and t < end.not_before - 1e-12:
            return False
        t_in = t - self.entered[-1]
        return ((end.at is not None and t >= end.at - 1e-12)
                or (end.after is not None and t_in >= end.after - 1e-12)
                or (end.latest is not None and t >= end.latest - 1e-12)
                or settled)

    def _next(self, t: float, ctl) -> None:
        if self.index + 1 < len(self.plan):
            self._enter(self.index + 1, t, ctl)

    def _advance_timed(self, t: float, ctl) -> None:
        """Enter every stage whose predecessor's timed end has come (a zero-length ramp, say)."""
        while self.index + 1 < len(self.plan) and self.current.end.settled is None and self._due(t, False):
            self._next(t, ctl)

    def update(self, t: float, ctl) -> None:
        """Ramps of the current stage (and of the user's overrides) at t, then any timed stage end."""
        s, st = self._settings(t), self.current
        if isinstance(s.young, Ramp):
            ctl.set_material(s.young.at(t), s.restitution, s.friction)
            ctl.retime(gravity_factor=s.dt_gravity, v_expected=st.v_expected)
        if isinstance(s.gravity, Ramp):
            k = s.gravity.at(t)
            if k != ctl.gravity_factor:
                ctl.set_gravity_factor(k)
        if st.coat_end is not None:
            ctl.set_coats(s.coat * self.full_coat)
        if st.end.settled is None:
            self._advance_timed(t, ctl)
        elif self._due(t, False):      # a settling stage's timed ends (release.time, max_time)
            self._next(t, ctl)
            self._advance_timed(t, ctl)

    def observe(self, t: float, energy_ratio: float, phi: float, ctl) -> None:
        """Feed the current stage's settling criterion; end the stage when it holds."""
        crit = self.criteria.get(self.stage)
        if crit is None:
            return
        settled = crit.feed(t, energy_ratio, phi)
        if self.current.end.at is None and self._due(t, settled):
            self._next(t, ctl)
            self._advance_timed(t, ctl)

    # ---------------------------------------------------------- the protocol's own measurements
    def readings(self, ctl):
        """The protocol's own columns of a measurement row, a workbench.rows.Readings (None: it
        has none; compress: the piston's)."""
        return None

    def holds(self, row) -> bool:
        """The protocol's own part of the packed criterion at a measurement row (none: True;
        compress: the piston's pressure within its tolerance)."""
        return True

    def work_bound(self, bed) -> float:
        """The most work the protocol's own drive (beyond gravity) can do on `bed`, J: none (0);
        compress: the piston's (the run's energy budget, workbench.run)."""
        return 0.0

    def summary(self, row) -> dict:
        """The protocol's own part of summary.json from the last measurement row (a
        workbench.rows.Row; None before the first) (none)."""
        return {}

    # ---------------------------------------------------------- checkpoints
    def state(self) -> dict:
        over = {k: (dataclasses.asdict(v) if isinstance(v, Ramp) else v) for k, v in self._overrides.items()}
        return {"kind": self.kind, "index": self.index, "entered": list(self.entered), "overrides": over,
                "criteria": {k: {"samples": c.samples, "reached": c.reached} for k, c in self.criteria.items()}}

    def restore(self, s: dict) -> None:
        """Continue from `state()`; KeyError when it is not one of this protocol's."""
        if s["kind"] != self.kind:
            raise KeyError("kind")
        self.index, self.entered = int(s["index"]), [float(t) for t in s["entered"]]
        self._overrides = {k: (Ramp(**v) if isinstance(v, dict) else v) for k, v in s["overrides"].items()}
        for k, crit in self.criteria.items():
            crit.samples = [tuple(x) for x in s["criteria"][k]["samples"]]
            crit.reached = s["criteria"][k]["reached"]


def drop_speed(depth: float, coat_ratio: float, g: float) -> float:
    """Speed of the bed's top after free fall through the stacked coat gaps, m/s.

    Removing coats of d_c = coat_ratio x r leaves gaps summing to about
    coat_ratio x D over a bed of depth D.
    """
    return math.sqrt(2.0 * g * max(coat_ratio * depth, 0.0))
