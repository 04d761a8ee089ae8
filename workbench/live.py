"""A live session: a run the user steers between chunks of steps, and keeps as a preset.

The window (workbench.viewer) draws it and turns keys, buttons and sliders into calls here;
the tests drive it directly. Every action goes through workbench.actions (the protocol and
the controls), is logged with the step count and time it was taken at, and `save()` writes
the starting preset plus that log as its `schedule`: `workbench run session.yaml --no-render`
replays the session headless to the same state, bit for bit on one thread (frames would add
chunk boundaries of their own, hence --no-render).
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from . import actions, atomic, preset, rundir
from .actions import Action
from .controls import WorldSettings
from .run import Run


# a chunk of at most this many element-steps: 27 000 elements step 29 a chunk, ~21 ms on 2 quiet
# cores, less than drawing their 27 000 circles takes with lavapipe (bench/results/live_window_ab.json)
LIVE_CHUNK_ELEMENT_STEPS = 800_000


@dataclass(frozen=True)
class LiveSettings:
    """Where a live session stands and what its world holds (live.json's `settings`, flat)."""
    t: float               # simulated time, s
    steps: int             # steps taken
    stage: str             # the protocol's stage
    world: WorldSettings   # the world's parameters read back from the engine (Controls.read_back)

    def flat(self) -> dict:
        """t, steps, stage, then the world's settings' fields, in order."""
        return {"t": self.t, "steps": self.steps, "stage": self.stage, **dataclasses.asdict(self.world)}


@dataclass(frozen=True)
class GrainInfo:
    """A picked grain as the engine holds it now."""
    grain: int                  # its cluster id
    contacts: int               # the grains and walls it touches
    touching: list              # their ids (walls as "wall k"), sorted as text
    velocity: list[float]       # its centre's velocity (2 or 3 components), m/s
    speed: float                # |velocity|, m/s
    omega: float | list[float]  # its angular velocity, rad/s (3-D: the world-frame vector)
    max_overlap_ratio: float    # its largest overlap with a grain / the smaller radius, 1 (the
                                # distance by the minimum image across a periodic side)
    coat: float                 # its thickest element coat, m


class LiveSession:
    """One preset's run, steered live. `tree` is the preset's raw tree (overrides applied)."""

    def __init__(self, path: str | Path, overrides: list[str] | None = None, arch: str = "cpu",
                 out_dir: Path | None = None):
        self.source = str(path)
        self.tree = preset.apply_overrides(preset.read_tree(path), list(overrides or []), self.source)
        self.preset = preset.from_tree(copy.deepcopy(self.tree), self.source)
        if "chunk_steps" not in (self.tree.get("engine") or {}):
            # a chunk of at most ~LIVE_CHUNK_ELEMENT_STEPS element-steps keeps a large bed's window
            # drawing between chunks; the saved session records it, so the replay chunks alike
            from .bed import build_bed
            m = build_bed(self.preset).n_elements
            chunk = int(min(self.preset.engine.chunk_steps, max(20, LIVE_CHUNK_ELEMENT_STEPS // max(m, 1))))
            self.tree.setdefault("engine", {})
            self.tree["engine"] = {**(self.tree["engine"] or {}), "chunk_steps": chunk}
            self.preset = preset.from_tree(copy.deepcopy(self.tree), self.source)
        if self.preset.schedule:
            raise ValueError(f"{self.source}: a live session starts from a preset without a schedule "
                             "(replay a saved session with workbench run)")
        self.arch = arch
        # absolute: the saved presets name their run folders so that they load from any directory
        self.out_dir = (Path(out_dir) if out_dir is not None else Path("outputs") / self.preset.name / "live").resolve()
        self.cwd = Path.cwd()             # where the preset's own relative paths (from_run, table) start
        self.chunks_per_frame = 1
        self.saves: list[Path] = []
        self._start()

    def _start(self) -> None:
        self.run = Run(self.preset, self.out_dir, arch=self.arch)
        self.run.start()
        self.run.begin()
        self.log: list[Action] = []
        self.picked: int | None = None
        self._structure: dict | None = None

    # ---------------------------------------------------------------- stepping
    @property
    def done(self) -> bool:
        return self.run.done

    def advance(self) -> None:
        """`chunks_per_frame` chunks of steps (the run loop's own, so a replay chunks alike)."""
        for _ in range(self.chunks_per_frame):
            if self.run.done:
                return
            self.run.advance()

    def snapshot(self):
        return self.run.snapshot()

    @property
    def structure(self) -> dict | None:
        """The packed bed's structure once the run is done: workbench.analysis.cheap_scalars, and
        "profile", phi against height over the default window's columns as (y_lo, y_hi, phi) rows, m."""
        if self._structure is None and self.run.done and self.preset.dimension == 3:
            self._structure = _structure_3d(self.run.final_arrays(contacts=True), self.preset)
        if self._structure is None and self.run.done:
            from . import analysis
            packing = self.run.packing(contacts=True)
            win = analysis.default_window(packing, self.preset.measure.margin)
            self._structure = analysis.cheap_scalars(packing, self.preset.measure.margin,
                                                     self.preset.material.friction, window_info=win,
                                                     gravity=self.run.ctl.gravity_factor * self.run.ctl.g0)
            x0, _, w, _ = win["window"]
            surf = analysis.surface_profile(packing)
            hp = analysis.height_profile(packing, (x0, x0 + w), (surf["bottom"], float(np.max(surf["height"]))))
            e = hp["edges_m"]
            self._structure["profile"] = [(float(e[k]), float(e[k + 1]), float(v)) for k, v in enumerate(hp["phi"])]
        return self._structure

    def restart(self) -> None:
        """Back to the preset's t = 0; the log starts afresh."""
        self._start()

    # ---------------------------------------------------------------- actions
    def act(self, name: str, value=None) -> None:
        """Apply an action now and log it (repeats of one action between two chunks keep the last value)."""
        value = actions.check(name, value)
        actions.apply(self.run, name, value)
        entry = Action(t=self.run.s.t, action=name, value=value, steps=self.run.s.steps)
        if (self.log and self.log[-1].steps == entry.steps and self.log[-1].action == name
                and name not in ("release", "pour")):
            self.log[-1] = entry
        else:
            self.log.append(entry)

    def settings(self) -> LiveSettings:
        """What the world holds now, read back from the engine's own fields (not from the panel)."""
        run = self.run
        return LiveSettings(t=run.s.t, steps=run.s.steps, stage=run.protocol.stage, world=run.ctl.read_back())

    def status(self) -> list[str]:
        """The stage and what it waits for: the criteria's current values against their thresholds."""
        run, proto = self.run, self.run.protocol
        st = proto.current
        lines = [f"stage {st.name} ({proto.kind}, {proto.index + 1} of {len(proto.plan)})"]
        ratio = run.s.rows[-1].kinetic_energy / run.e_ref if run.s.rows else math.nan
        end = st.end
        if end.at is not None:
            lines.append(f"ends at t = {end.at:.4g} s ({end.at_key})")
        if end.after is not None:
            lines.append(f"ends {end.after:.4g} s after {proto.entered[-1]:.4g} s ({end.after_key})")
        crit = proto.criteria.get(st.name)
        if crit is not None:
            lines.append(_criterion_line("settled", crit, ratio))
        if end.latest is not None:
            lines.append(f"at the latest t = {end.latest:.4g} s")
        if end.not_before is not None:
            lines.append(f"not before t = {end.not_before:.4g} s ({end.not_before_key})")
        if st.final:
            lines.append(_criterion_line("packed", run.settled.criterion, ratio))
        held = proto.held()
        if held:
            lines.append("overrides: " + ", ".join(f"{k}={_short(v)}" for k, v in held.items()))
        return lines

    # ---------------------------------------------------------------- grains
    def pick(self, x: float, y: float) -> GrainInfo | None:
        """The grain under the world point (x, y), m: its id, contacts, velocity, largest overlap."""
        st = self.run.world.state()
        pos, r = st["element_position"], self.run.bed.topology.element_radius
        d = np.hypot(pos[:, 0] - x, pos[:, 1] - y) - r
        e = int(np.argmin(d))
        if d[e] > r[e]:              # within one element radius of a grain's surface
            self.picked = None
            return None
        c = int(self.run.bed.topology.element_cluster[e])
        self.picked = c
        return self.grain_info(c)

    def pick_ray(self, origin, direction, cut=None) -> GrainInfo | None:
        """3-D: the grain whose sphere the ray from ``origin`` along the unit ``direction`` meets
        first, among the spheres the window draws (with ``cut`` (point, normal), those on or behind
        the cut-away plane; workbench.viewer3d.pick_element); None where it meets none."""
        from .viewer3d import pick_element
        pos = self.run.world.state()["element_position"]
        e = pick_element(origin, direction, pos, self.run.bed.topology.element_radius, cut)
        self.picked = None if e is None else int(self.run.bed.topology.element_cluster[e])
        return None if self.picked is None else self.grain_info(self.picked)

    def grain_info(self, c: int) -> GrainInfo:
        """Grain ``c`` as the engine holds it now (2-D or 3-D): the grains and walls it touches by
        the engine's contact pairs, its largest overlap with a grain (the centres' distance by the
        minimum image across a periodic side, as the engine pairs them), velocity and spin."""
        from .measure3d import minimum_image
        topo, w = self.run.bed.topology, self.run.world
        st = w.state()
        pairs = w.contacts()
        mine = topo.element_cluster[pairs[:, 0]] == c
        partner = np.where(pairs[:, 1] >= 0, topo.element_cluster[np.maximum(pairs[:, 1], 0)], -1)
        mine |= (pairs[:, 1] >= 0) & (partner == c)
        others = set()
        worst = 0.0
        pos, rad, coat = st["element_position"], topo.element_radius, st["element_coat"]
        bed = self.run.bed
        period = getattr(bed, "periods", None) or (bed.period, 0.0)     # 3-D (Lx, Ly, Lz); 2-D the x period
        for (i, j) in pairs[mine]:
            if j < 0:
                others.add(f"wall {-1 - j}")
                continue
            a, b = (i, j) if topo.element_cluster[i] == c else (j, i)
            others.add(int(topo.element_cluster[b]))
            overlap = rad[a] + rad[b] - float(np.linalg.norm(minimum_image(pos[a] - pos[b], period)))
            worst = max(worst, overlap / min(rad[a], rad[b]))
        v, om = np.asarray(st["cluster_velocity"][c]), np.asarray(st["cluster_omega"][c])
        return GrainInfo(grain=c, contacts=len(others), touching=sorted(others, key=str),
                         velocity=[float(x) for x in v], speed=float(np.linalg.norm(v)),
                         omega=float(om) if om.ndim == 0 else [float(x) for x in om], max_overlap_ratio=worst,
                         coat=float(np.max(coat[topo.cluster_start[c]:topo.cluster_end[c]])))

    # ---------------------------------------------------------------- keeping it
    def session_tree(self) -> dict:
        """The starting preset plus the logged actions as its schedule, stopping where the session is."""
        tree = _absolute_paths(copy.deepcopy(self.tree), self.cwd)
        tree["schedule"] = [{"t": a.t, "action": a.action, "value": a.value, "steps": a.steps} for a in self.log]
        tree.setdefault("stop", {})
        tree["stop"] = {**tree["stop"], "max_time": self.run.s.t, "when_packed": False}
        if self.run.s.t <= 0:
            tree["stop"]["max_time"] = self.preset.stop.max_time
        return tree

    def save(self) -> Path:
        """outputs/NAME/live/session_NNN/: session.yaml (replays the session), state/ (the run folder
        of the current state: final.npz, summary.json, timeseries.csv, config.resolved.yaml) and
        continue.yaml (a pour from that state, placement: file); also live.json (the log and the
        world's settings read back). Returns the folder."""
        k = 0
        while (self.out_dir / f"session_{k:03d}").exists():
            k += 1
        folder = self.out_dir / f"session_{k:03d}"
        tree = self.session_tree()
        header = (f"# live session of {self.source}, saved at t = {self.run.s.t:.6g} s ({self.run.s.steps} steps):\n"
                  f"# workbench run {folder / 'session.yaml'} --no-render   replays it to the same state\n")
        atomic.write_text(folder / "session.yaml", header + yaml.safe_dump(tree, sort_keys=False))
        state = folder / "state"
        state.mkdir(parents=True, exist_ok=True)
        run = self.run
        rundir.write_config(state / "config.resolved.yaml", preset.from_tree(copy.deepcopy(tree), str(folder / "session.yaml")))
        rundir.write_final(state / "final.npz", run.final_arrays())
        rundir.write_timeseries(state / "timeseries.csv", run.s.rows)
        rundir.write_summary(state / "summary.json", run.summary())
        cont = _absolute_paths(copy.deepcopy(self.tree), self.cwd)
        cont["name"] = f"{self.preset.name}_continued"
        cont["grains"] = [{"placement": "file", "from_run": str(state), "from_group": k,
                           "shape_model": self.preset.grains[j].shape_model}
                          for k, j in enumerate(self.run.group_source)]
        cont["protocol"] = {"kind": "pour"}
        cont.pop("schedule", None)
        atomic.write_text(folder / "continue.yaml", f"# the state of {folder / 'session.yaml'} poured on\n"
                          + yaml.safe_dump(cont, sort_keys=False))
        self.write_live_json(folder / "live.json")
        self.saves.append(folder)
        return folder

    def write_live_json(self, path: Path) -> None:
        doc = {"log": [dataclasses.asdict(a) for a in self.log], "settings": self.settings().flat()}
        atomic.write_text(path, json.dumps(doc, indent=2, default=_jsonable) + "\n")

    def export(self, formats=("vtk", "csv")) -> list[Path]:
        """Save, then export the saved state in each of `formats` (workbench.exports)."""
        from .exports import export_run
        folder = self.save()
        return [path for fmt in formats for path in export_run(folder / "state", fmt)]


def _structure_3d(final: dict, p) -> dict:
    """A packed 3-D bed's structure as `LiveSession.structure` gives it: workbench.analysis3d.analyse's
    scalars (what `workbench analyze` reports) and "profile", its phi against height over the
    window's footprint as (z_lo, z_hi, phi) rows, m."""
    from . import analysis3d
    result = analysis3d.analyse(final, p.measure.margin, friction=p.material.friction)
    e, phi = result["height_profile"]["edges_m"], result["height_profile"]["phi"]
    return {**result["scalars"], "profile": [(float(e[k]), float(e[k + 1]), float(v)) for k, v in enumerate(phi)]}


def _absolute_paths(tree: dict, cwd: Path) -> dict:
    """The tree with its grains' file paths (from_run, table: relative to the working directory the
    preset was read in) made absolute, so that a saved preset loads from any directory."""
    for g in tree.get("grains") or []:
        for key in ("from_run", "table"):
            if isinstance(g, dict) and isinstance(g.get(key), str):
                g[key] = str((cwd / g[key]).resolve())
    return tree


def _criterion_line(name: str, crit, ratio: float) -> str:
    """The criterion's values against its thresholds; before its first sample, the thresholds alone."""
    phis = [s[2] for s in crit.samples]
    energy = f"E_k/E_ref {ratio:.2e}" if math.isfinite(ratio) else "E_k/E_ref (no sample yet)"
    drift = (f"phi range {max(phis) - min(phis):.1e}" if phis else "phi range (no sample yet)")
    held = (crit.samples[-1][0] - crit.samples[0][0]) if len(crit.samples) > 1 else 0.0
    return (f"{name}: {energy} < {crit.energy_ratio:.0e}, {drift} < {crit.drift:.0e} "
            f"over {held:.3g}/{crit.window:g} s" + (" REACHED" if crit.reached is not None else ""))


def _short(v) -> str:
    return f"ramp to {v.end:g}" if hasattr(v, "end") else (f"{v:.4g}" if isinstance(v, float) else str(v))


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return str(v)
