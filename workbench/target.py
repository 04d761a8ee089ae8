"""`workbench target PRESET --phi X`: the value of one preset key that packs the bed to an asked phi.

phi is the bulk solid fraction a run reports (summary.json's packing_fraction: the
measurement window's, the phi `workbench run` prints). A whole run gives one phi per
value of the key; the search treats that as a function of the value, usually
monotone (phi falls as friction rises: frictionless grains slide into the densest
arrangement, rough ones lock into looser ones):

1. Bracket: phi at the ends of the key's range (the value's mean over `seeds` runs,
   seeds seed, seed + 1, ...). They are the phi the bed can reach with that key; a
   target further than `tol` outside them is refused, naming the range.
2. Inside the bracket, regula falsi with the Illinois modification (Dowell & Jarratt,
   BIT 11 (1971) 168): the secant through the bracket's ends, the retained end's
   residual halved when the same end is kept twice, so the bracket shrinks on both
   sides (superlinear on smooth functions). A secant point within 5 % of the bracket's
   width from an end is replaced by the midpoint (bisection).
3. Stop at the first value whose mean phi is within `tol` of the target; or, not hit,
   after `max_runs` values or when the bracket is narrower than the values are
   written (the key's range / 10^4): phi then jumps across the bracket by more
   than 2 tol (the scatter of one seed; average more seeds).

Every run goes through `workbench batch`'s machinery (workbench.compare: one run folder
each, a finished run with the same resolved preset reused). Written into the output
folder: runs/ (the run folders), runs.csv (value, seed, phi, packed, wall time, one row
a run), target.json (the search: range, steps, result), target.png (phi against the
value, the target and its band) and, when hit, target.yaml (the found preset, resolved:
`workbench run` reproduces its phi; with one seed, exactly).
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from . import atomic, preset
from .errors import PresetError, SimulationError, WorkbenchError

# The documented keys and the ranges searched by default (--range overrides; any other numeric key
# needs --range). Friction 0 to 1 covers glass (0.1-0.5) to rough sand; coat_factor from a tenth of
# the paper's 3 to twice it; the coated stage's restitution from the paper's 0.02 to a bouncy 0.9.
KEY_RANGES: dict[str, tuple[float, float]] = {
    "protocol.ica.friction": (0.0, 1.0),
    "material.friction": (0.0, 1.0),
    "protocol.ica.coat_factor": (0.3, 6.0),
    "protocol.ica.restitution": (0.02, 0.9),
    "material.restitution": (0.05, 0.9),
}
# keys that are no physical parameter of a run (or set how it is computed, not what it packs)
NOT_SEARCHED = ("seed", "name", "precision", "threads")
SECANT_MARGIN = 0.05     # a secant point this close to an end (fraction of the bracket) is bisected instead
VALUE_DIGITS = 4         # values are rounded to the key's range / 10^VALUE_DIGITS
RUN_COLUMNS = ["value", "seed", "phi", "packed", "wall_time_s", "sim_time_s", "time_to_packed_s", "run_dir"]


COATED_FRICTION = "protocol.ica.friction"


def default_key(kind: str) -> str:
    """The key searched when none is given: the coated stage's friction where the protocol reads
    protocol.ica (ica, ica+saa), else the grains' friction."""
    from .protocols import REGISTRY
    return COATED_FRICTION if COATED_FRICTION.split(".")[1] in REGISTRY[kind].sections else "material.friction"


# --------------------------------------------------------------------- the search, on any function
class OutOfReach(WorkbenchError):
    """The target phi lies outside the phi at the range's ends (`reach`: (phi at lo, phi at hi))."""

    def __init__(self, message: str, reach: tuple[float, float]):
        super().__init__(message)
        self.reach = reach


@dataclass
class Search:
    """What a search did: every value evaluated in order (`steps`: value, phi, how it was chosen)."""
    target: float
    tol: float
    lo: float
    hi: float
    steps: list = field(default_factory=list)      # dicts: value, phi, how (end, secant, bisection)
    hit: bool = False
    value: float | None = None                     # the value found (hit), else the closest tried
    phi: float | None = None
    stopped: str = ""                              # why it ended

    @property
    def reach(self) -> tuple[float, float]:
        """phi at the range's ends (lo, hi)."""
        return self.steps[0]["phi"], self.steps[1]["phi"]


def _rounder(lo: float, hi: float) -> Callable[[float], float]:
    digits = VALUE_DIGITS - math.floor(math.log10(hi - lo))
    return lambda x: float(f"{round(x, digits):.12g}")


def search(phi_of: Callable[[float], float], lo: float, hi: float, target: float, tol: float,
           max_runs: int = 12, describe: Callable[[tuple[float, float]], str] | None = None) -> Search:
    """The value in [lo, hi] whose phi_of(value) is within tol of target (the module's steps 1-3).

    phi_of is called once per value (a whole run, or its mean over seeds), at most max_runs
    times (>= 2: the ends). OutOfReach when target lies further than tol outside [phi(lo),
    phi(hi)]; its message is describe(reach) when given."""
    if not lo < hi:
        raise ValueError(f"the range must have lo < hi, not [{lo}, {hi}]")
    s = Search(target, tol, lo, hi)
    snap = _rounder(lo, hi)

    def evaluate(x: float, how: str) -> float:
        y = float(phi_of(x))
        s.steps.append({"value": x, "phi": y, "how": how})
        if math.isfinite(y) and (s.phi is None or abs(y - target) < abs(s.phi - target)):
            s.value, s.phi = x, y
        return y

    y_lo, y_hi = evaluate(lo, "end"), evaluate(hi, "end")
    low, high = min(y_lo, y_hi), max(y_lo, y_hi)
    if not (low - tol <= target <= high + tol):
        text = describe((y_lo, y_hi)) if describe else (
            f"target phi {target:g} is outside the reachable {low:.4f} to {high:.4f}")
        raise OutOfReach(text, (y_lo, y_hi))
    if abs(s.phi - target) <= tol:
        s.hit, s.stopped = True, "an end of the range is within tol"
        return s
    # target strictly between the ends: the residuals have opposite signs. (a, fa), (b, fb): the
    # bracket's ends and their residuals as the secant weighs them (Illinois halves them); ya, yb: phi
    a, fa, ya, b, fb, yb = lo, y_lo - target, y_lo, hi, y_hi - target, y_hi
    kept = 0          # which end the last step kept: -1 a, +1 b
    while len(s.steps) < max_runs:
        width = abs(b - a)
        x = b - fb * (b - a) / (fb - fa)
        how = "secant"
        if not (min(a, b) + SECANT_MARGIN * width <= x <= max(a, b) - SECANT_MARGIN * width):
            x, how = 0.5 * (a + b), "bisection"
        x = snap(x)
        if x in (a, b):
            s.stopped = (f"the bracket [{min(a, b):g}, {max(a, b):g}] is as narrow as the values are written "
                         f"and phi jumps across it, {ya:.4f} to {yb:.4f}: average more seeds (--seeds)")
            return s
        y = evaluate(x, how)
        fx = y - target
        if abs(fx) <= tol:
            s.hit, s.stopped = True, f"within tol after {len(s.steps)} values"
            return s
        if (fx > 0) == (fb > 0):      # x replaces b; a kept
            b, fb, yb = x, fx, y
            if kept == -1:
                fa *= 0.5
            kept = -1
        else:                          # x replaces a; b kept
            a, fa, ya = x, fx, y
            if kept == 1:
                fb *= 0.5
            kept = 1
    s.stopped = f"not within tol after {max_runs} values (--max-runs)"
    return s


# --------------------------------------------------------------------- the search over whole runs
class TargetMissed(WorkbenchError):
    """The search ended without a value within tol (its outputs are written)."""


def _lookup(p, key: str, source: str):
    """The value of dotted `key` in a loaded preset (grain groups by index: grains.0.count);
    PresetError naming the keys allowed where it is not one."""
    node, done = p, []
    for part in key.split("."):
        if isinstance(node, tuple) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif dataclasses.is_dataclass(node) and part in {f.name for f in dataclasses.fields(node)}:
            node = getattr(node, part)
        else:
            here = ".".join(done) or "(top level)"
            allowed = (f"a group index below {len(node)}" if isinstance(node, tuple) else
                       ", ".join(f.name for f in dataclasses.fields(node) if not f.metadata.get("internal"))
                       if dataclasses.is_dataclass(node) else "nothing: it is a value")
            raise PresetError(source, key, key, f"--key: no such preset key; under {here}: {allowed}")
        done.append(part)
    return node


def _check_key(base, key: str) -> None:
    """PresetError unless `key` is a key of the preset that its protocol reads (not a seed or name)."""
    source = base.source
    if key.split(".")[0] in NOT_SEARCHED:
        raise PresetError(source, key, key, f"--key must be a physical parameter, not {', '.join(NOT_SEARCHED)}; "
                          f"documented: {', '.join(KEY_RANGES)}")
    parts = key.split(".")
    if parts[0] == "protocol" and len(parts) > 2:
        from .protocols import REGISTRY
        sections = REGISTRY[base.protocol.kind].sections
        if parts[1] not in sections:
            raise PresetError(source, key, key, f"protocol.kind '{base.protocol.kind}' does not read protocol."
                              f"{parts[1]} (it reads: {', '.join(sections) or 'no protocol section'}); "
                              f"use --key {default_key(base.protocol.kind)}")
    _lookup(base, key, source)


def _check_ends(path: str, base, key: str, lo: float, hi: float, overrides: list[str]) -> None:
    """PresetError unless both ends of the range are values `key` takes (checked like --set) and numbers."""
    for end in (lo, hi):
        v = _lookup(preset.load(path, overrides + [f"{key}={end!r}"]), key, base.source)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise PresetError(base.source, key, v, "--key must name a numeric preset key")


def _slug(key: str, value: float, seed: int) -> str:
    return f"{key.replace('/', '_')}={value:g}__seed{seed}"


def _write_runs(out: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RUN_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()} for r in rows)
    atomic.write_text(out / "runs.csv", buf.getvalue())


def target(path: str, phi: float, out: Path | None, arch: str = "cpu", overrides: list[str] | None = None,
           key: str | None = None, tol: float = 0.005, seeds: int = 1, value_range: tuple[float, float] | None = None,
           max_runs: int = 12, echo: Callable[[str], None] = print) -> dict:
    """Search `key` of preset `path` for the bulk phi `phi` within `tol` (the module's steps), write
    the outputs into `out` (None: outputs/target/NAME) and return target.json's content.

    OutOfReach (exit 2) for a target the range's ends do not bracket; TargetMissed when the
    search ends without a hit; SimulationError naming the value and seed of a run that blew up."""
    from .compare import _run_or_reuse
    from .session import check_writable
    overrides = list(overrides or [])
    base = preset.load(path, overrides)
    src = base.source
    if not (0.0 < phi < 1.0):
        raise WorkbenchError(f"--phi {phi:g}: a solid fraction, in (0, 1)")
    if not (0.0 < tol < 0.5):
        raise WorkbenchError(f"--tol {tol:g}: must be in (0, 0.5); default 0.005")
    if seeds < 1:
        raise WorkbenchError(f"--seeds {seeds}: must be an integer >= 1")
    if max_runs < 3:
        raise WorkbenchError(f"--max-runs {max_runs}: must be an integer >= 3 (two ends and a step)")
    key = key or default_key(base.protocol.kind)
    _check_key(base, key)
    if value_range is None:
        if key not in KEY_RANGES:
            raise WorkbenchError(f"--key {key}: give its range, --range LO,HI (documented keys with a default "
                                 f"range: {', '.join(KEY_RANGES)})")
        value_range = KEY_RANGES[key]
    lo, hi = (float(v) for v in value_range)
    if not lo < hi:
        raise WorkbenchError(f"--range {lo:g},{hi:g}: must be LO,HI with LO < HI")
    _check_ends(path, base, key, lo, hi, overrides)
    out = Path(out) if out is not None else Path("outputs") / "target" / base.name
    check_writable(out)
    seed_list = [base.seed + k for k in range(seeds)]
    rows: list[dict] = []
    means: dict[float, dict] = {}

    def phi_of(value: float) -> float:
        phis = []
        for s in seed_list:
            p = preset.load(path, overrides + [f"{key}={value!r}", f"seed={s}"])
            run_dir = out / "runs" / _slug(key, value, s)
            try:
                summ = _run_or_reuse(p, run_dir, arch, render=False, reuse=True)
            except SimulationError as exc:
                raise SimulationError(f"{key} = {value:g}, seed {s} ({run_dir}): {exc}") from None
            y = summ.get("packing_fraction")
            if y is None or not math.isfinite(y):
                raise WorkbenchError(f"{run_dir}: the run measured no packing fraction")
            rows.append({"value": value, "seed": s, "phi": float(y), "packed": bool(summ.get("packed")),
                         "wall_time_s": summ.get("wall_time_s"), "sim_time_s": summ.get("sim_time_s"),
                         "time_to_packed_s": summ.get("time_to_packed_s"), "run_dir": str(run_dir)})
            phis.append(float(y))
            _write_runs(out, rows)
            echo(f"target run {len(rows)}: {key} = {value:g}, seed {s}: phi = {y:.4f} "
                 f"({'packed' if summ.get('packed') else 'NOT packed'} at t = {summ.get('sim_time_s', 0.0):.3g} s), "
                 f"wall {summ.get('wall_time_s', 0.0):.1f} s")
        mean = sum(phis) / len(phis)
        se = (math.sqrt(sum((y - mean) ** 2 for y in phis) / (len(phis) - 1) / len(phis))
              if len(phis) > 1 else None)
        means[value] = {"value": value, "phi": mean, "phi_se": se, "seeds": len(phis)}
        if len(phis) > 1:
            echo(f"target: {key} = {value:g}: mean phi = {mean:.4f} +- {se:.4f} (standard error, {len(phis)} seeds)")
        return mean

    def describe(reach: tuple[float, float]) -> str:
        (y_lo, y_hi), (low, high) = reach, sorted(reach)
        return (f"target phi {phi:g} is outside what {base.name} reaches with {key} in [{lo:g}, {hi:g}]: "
                f"phi {y_lo:.4f} at {lo:g} to {y_hi:.4f} at {hi:g} (with --tol {tol:g}: ask {low - tol:.4f} "
                f"to {high + tol:.4f}), or widen --range")

    result: dict = {"preset": base.name, "preset_file": src, "key": key, "target": phi, "tol": tol,
                    "range": [lo, hi], "seeds": seed_list, "method": "bracket, then regula falsi (Illinois) "
                    "with bisection where the secant falls within 5 % of an end"}
    s: Search | None = None
    try:
        s = search(phi_of, lo, hi, phi, tol, max_runs=max_runs, describe=describe)
    except OutOfReach as exc:
        result.update(reach={"lo": exc.reach[0], "hi": exc.reach[1]}, hit=False, stopped=str(exc))
        raise
    finally:
        steps = [means[st["value"]] | {"how": st["how"]} for st in s.steps] if s is not None else \
            [v | {"how": "end"} for v in means.values()]
        result["steps"] = steps
        if s is not None:
            result.update(reach={"lo": s.reach[0], "hi": s.reach[1]}, hit=s.hit, stopped=s.stopped,
                          value=s.value, phi=s.phi)
        result["runs"] = len(rows)
        result["warnings"] = _warnings(steps, rows, tol, s.value if s is not None and s.hit else None)
        atomic.write_text(out / "target.json", json.dumps(result, indent=2) + "\n")
        _write_runs(out, rows)
        if rows:
            from .plots import plot_target
            plot_target(rows, steps, key, phi, tol, result.get("value") if result.get("hit") else None,
                        out / "target.png", title=f"{base.name}: phi against {key}")
    for w in result["warnings"]:
        echo(f"warning: {w}")
    if not s.hit:
        raise TargetMissed(f"no value of {key} in [{lo:g}, {hi:g}] packs {base.name} to phi {phi:g} +- {tol:g}: "
                           f"{s.stopped}; closest: {key} = {s.value:g} gives phi {s.phi:.4f} "
                           f"(runs in {out / 'runs.csv'})")
    found = preset.load(path, overrides + [f"{key}={s.value!r}"])
    from .rundir import resolved_text
    own = next(r["phi"] for r in rows if r["value"] == s.value and r["seed"] == found.seed)
    seeds_text = (f"the mean of seeds {', '.join(map(str, seed_list))}; this preset's seed {found.seed}: "
                  f"phi = {own:.4f}" if seeds > 1 else f"seed {found.seed}")
    header = (f"# found by workbench target: {key} = {s.value:g} packs {base.name} to phi = {s.phi:.4f} "
              f"(asked {phi:g} +- {tol:g}; {seeds_text}).\n# Run it: workbench run {out / 'target.yaml'} "
              f"--no-render\n")
    atomic.write_text(out / "target.yaml", header + resolved_text(found))
    echo(f"target: {key} = {s.value:g} gives phi = {s.phi:.4f} (asked {phi:g} +- {tol:g}; reachable "
         f"{s.reach[0]:.4f} at {lo:g} to {s.reach[1]:.4f} at {hi:g}) after {len(rows)} runs; "
         f"preset {out / 'target.yaml'}, table {out / 'runs.csv'}, plot {out / 'target.png'}")
    return result


def _warnings(steps: list[dict], rows: list[dict], tol: float, found: float | None) -> list[str]:
    """What may make the result luck: seeds scattering by more than tol / 2 (standard error) at
    some value; runs at the value found that did not pack within stop.max_time."""
    out = []
    worst = max((st for st in steps if st.get("phi_se") is not None), key=lambda st: st["phi_se"], default=None)
    if worst is not None and worst["phi_se"] > 0.5 * tol:
        out.append(f"phi's standard error over {worst['seeds']} seeds at {worst['value']:g} is "
                   f"{worst['phi_se']:.4f}, more than tol / 2 = {0.5 * tol:.4f}: raise --seeds")
    loose = [r["seed"] for r in rows if found is not None and r["value"] == found and not r["packed"]]
    if loose:
        out.append(f"at the value found, {found:g}, seed {', '.join(map(str, loose))} did not pack within "
                   "stop.max_time: its phi is that of a bed still settling (raise stop.max_time)")
    return out
