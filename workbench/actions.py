"""Live actions: what a user may do to a running packing, the one vocabulary of the live window
and of a preset's `schedule` (so that a saved session replays headless to the same state).

Every action goes through the protocol (its `override` / `release_now`, workbench.protocols)
and the controls (workbench.controls), the same path the stage plan uses: there is no second
way into the world. An override holds until the protocol's stage ends; then the plan takes
over again.

    gravity_factor  k        gravity k x g (a number > 0)
    restitution     e        grain-grain (and wall, unless its own) COR, in (0, 1]
    friction        mu       Coulomb friction coefficient, >= 0
    young           Y        grains' Young's modulus, Pa (> 0): softening; dt re-derived
    coats           on       ICA coats on (true) or off (false)
    coat_factor     c        coats of c x delta_max (the preset's coat_factor scaled), > 0
    release         -        end the current stage now (ICA: release the coats)
    saa_ramp        T        gravity from its current factor to 1 g at a uniform rate over
                             T s (0 or null: stop the ramp where it is)
    pour            i        another layer of the preset's grain group i, from above the bed
"""
from __future__ import annotations

from dataclasses import dataclass

from . import schema
from .protocols import Ramp


@dataclass(frozen=True)
class Action:
    """One timed action: applied after the chunk of steps that ends at `steps` (or, without
    steps, at the first chunk end at or after `t`)."""
    t: float                 # simulated time, s
    action: str
    value: object = None
    steps: int | None = None


def _number(name, check):
    """A preset value check (workbench.schema's) as an action's: ValueError naming the action."""
    def checked(v):
        try:
            return check(v)
        except schema.BadValue as exc:
            raise ValueError(f"{name} {exc}") from None
    return checked


def _boolean(v):
    if not isinstance(v, bool):
        raise ValueError("coats takes true or false")
    return v


def _nothing(v):
    if v not in (None, True):
        raise ValueError("release takes no value")
    return None


def _ramp_time(v):
    if v is None:
        return 0.0
    return _number("saa_ramp", schema.non_negative)(v)


def _group(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or v != int(v) or v < 0:
        raise ValueError("pour takes a grain group index (0, 1, ...)")
    return int(v)


# action -> value check (the check raises ValueError saying what is allowed)
CHECKS = {
    "gravity_factor": _number("gravity_factor", schema.interval(0.0, 1000.0, lo_open=True)),
    "restitution": _number("restitution", schema.interval(0.0, 1.0, lo_open=True)),
    "friction": _number("friction", schema.non_negative),
    "young": _number("young", schema.positive),
    "coats": _boolean,
    "coat_factor": _number("coat_factor", schema.positive),
    "release": _nothing,
    "saa_ramp": _ramp_time,
    "pour": _group,
}
NAMES = tuple(CHECKS)


def check(name: str, value):
    """The action's value, checked; ValueError naming the action and what it takes."""
    if name not in CHECKS:
        raise ValueError(f"unknown action {name!r}; allowed: {', '.join(NAMES)}")
    return CHECKS[name](value)


schema.register_names("schedule[].action", NAMES, check)      # a preset's schedule names these


def apply(run, name: str, value) -> None:
    """Apply action `name` with `value` to the run's world now (at run.s.t), through its protocol."""
    value = check(name, value)
    proto, ctl, t = run.protocol, run.ctl, run.s.t
    if name == "pour":
        run.pour(value)
    elif name == "release":
        if not proto.release_now(t, ctl):
            raise ValueError(f"release: the protocol is in its last stage ({proto.stage})")
    elif name == "saa_ramp":
        k = ctl.gravity_factor
        ramp = Ramp(k, 1.0, t + value, since=t, key="saa_ramp") if value > 0 else k
        _override(proto, "gravity_factor", ramp, t, ctl, name, value)
    elif name == "coat_factor":
        if proto.ratio <= 0.0:
            raise ValueError(f"coat_factor: the {proto.kind} protocol has no coats")
        _override(proto, "coat_factor", proto.coat_scale(value), t, ctl, name, value)
    else:
        _override(proto, name, value, t, ctl, name, value)


def _override(proto, key: str, held, t: float, ctl, action: str, value) -> None:
    """The protocol's override of `key` with `held`; a refusal (the protocol rolls it back, so
    nothing changed) names the action and the value asked."""
    try:
        proto.override(key, held, t, ctl)
    except ValueError as exc:
        shown = f"{value:.4g}" if isinstance(value, float) else str(value).lower()
        raise ValueError(f"{action} {shown} refused, nothing changed: {exc}") from None
