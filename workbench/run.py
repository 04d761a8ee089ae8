"""The run loop: build the bed, let the protocol drive the world, measure, write.

Data moves one way: preset -> bed -> engine (world + controls) <- protocol (its stage plan,
through workbench.controls); engine -> computes (workbench.computes) -> writers
(workbench.writers) and renderers, which only read. HOOMD-blue's split: the engine handle
(workbench.engine), the protocol as the updater that owns the stage changes beside the rain and
the schedule (workbench.updaters), the computes, the writers, and the triggers that say when
each acts (workbench.triggers). `Run` is the facade that wires them, one chunk of steps at a time.
Taichi must already be initialised (by the CLI or a test fixture) with the preset's precision
as the default float type.
"""
from __future__ import annotations

import dataclasses
import math
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import rundir
from .bed import build_bed
from .bed3d import UNPHYSICAL_OVERLAP
from .computes import GuardTally, Meter, PackedWatch
from .engine import Engine
from .errors import WorkbenchError
from .insertion import rain_group
from .measure import contacts_per_cluster
from .preset import Preset
from .protocols import make_protocol
from .rows import Row
from .snapshot import Snapshot
from .triggers import EveryWall, OnStageChange, Periodic
from .updaters import RainFeed, Schedule
from .writers import CheckpointWriter, FrameWriter, progress_line, summary_of

WRITE_EVERY = 2.0   # wall seconds between the partial time series' writes, and between progress lines


@dataclass(frozen=True)
class RunState:
    """Where the run stands (Run.s): its clock, the time series so far, and when it packed."""
    t: float                      # simulated time, s
    steps: int                    # steps taken
    rows: list[Row]               # the measurements so far
    packed_time: float | None     # when stop.packed was first reached, s (None: not yet)
    packed_wall: float | None     # ... in wall-clock seconds


class Run:
    """One preset's run: the engine, the protocol, the computes and the writers, wired by triggers."""

    def __init__(self, preset: Preset, out_dir: Path | None = None, renderer=None,
                 progress=None, arch: str = "cpu"):
        self.p = preset
        self.out = Path(out_dir) if out_dir is not None else None
        self.renderer, self.progress, self.arch = renderer, progress, arch
        self.protocol = make_protocol(preset)
        bed = build_bed(preset, self.protocol.clearance_ratio)
        self.protocol.prepare(bed)          # bed depth, coats and the stage plan, once
        self.group_source = list(range(len(preset.grains)))   # bed group -> preset group (pours add)
        self.feed = RainFeed()              # a rain group's insertion schedule (workbench.insertion)
        if rain_group(preset) is not None:
            bed = self.feed.start(preset, bed, self.protocol)
        self.engine = Engine(preset, self.protocol, bed, arch, rain=self.feed.rain)
        self.guard = GuardTally(self.engine)
        self.meter = Meter(preset, self.engine, self.protocol, self.guard, self.wall)
        self.meter.use_bed(bed, self._grain_areas())
        self.settled = PackedWatch.of(preset, self.meter.depth)
        self.schedule = Schedule(preset.schedule)
        self.wall_start, self.wall_offset = 0.0, 0.0   # wall seconds: the start's clock, those before a resume
        self.measuring = Periodic(preset.measure.every)
        self.framing = Periodic(max(preset.render.every, preset.stop.max_time / preset.render.max_frames))
        self.frames = FrameWriter(renderer, self.out / "frames" if self.out is not None else None)
        self.progress_due = EveryWall(WRITE_EVERY, time.perf_counter)
        self.partial_due = EveryWall(WRITE_EVERY, self.wall)
        self.checkpoint_due = EveryWall(preset.checkpoint.every, self.wall)
        self._stop_signal: int | None = None

    # ----------------------------------------------------------- the parts, read
    world = property(lambda self: self.engine.world, doc="the engine's world (fields.world.World)")
    bed = property(lambda self: self.engine.bed, doc="the live bed the world holds")
    ctl = property(lambda self: self.engine.ctl, doc="the controls: the protocol's handle on the world")
    rain = property(lambda self: self.feed.rain, doc="the rain group's insertion (None: none)")
    rain_warnings = property(lambda self: self.feed.warnings, doc="the rain's warnings (the summary's)")
    e_ref = property(lambda self: self.engine.e_ref, doc="the reference energy E_ref, J")
    window = property(lambda self: self.meter.window, doc="the measurement window (x0, y0, w, h), m")

    @property
    def s(self) -> RunState:
        return RunState(t=self.engine.t, steps=self.engine.steps, rows=self.meter.rows,
                        packed_time=self.settled.time, packed_wall=self.settled.wall)

    def _grain_areas(self):
        """The grains' areas, m^2 (3-D: volumes, m^3): the finished bed's with rain (its depth is the
        expected one)."""
        return self.rain.full.cluster_measure if self.rain is not None else self.bed.cluster_measure

    def wall(self) -> float:
        return self.wall_offset + (time.perf_counter() - self.wall_start)

    # ----------------------------------------------------------- live actions
    def pour(self, group: int) -> None:
        """Pour another layer of the preset's grain group `group` from above the bed (a live action).

        The bed so far keeps its state exactly (it is rebuilt as `placement: file` groups); the new
        grains go on the group's own lattice or random placement above it; the engine is built
        anew for the larger bed (contact history restarts; the protocol's settings are applied
        again; ICA coats keep their d_c / r, sized for the first bed's depth). ValueError when
        the group cannot be poured or does not fit.
        """
        from .errors import PresetError
        from .preset import Grains
        if not (isinstance(group, int) and 0 <= group < len(self.p.grains)):
            raise ValueError(f"pour: group {group!r}: the preset has groups 0 to {len(self.p.grains) - 1}")
        src = self.p.grains[group]
        if self.rain is not None:
            raise ValueError("pour: a preset with a rain group inserts its grains over time; it does not pour")
        if src.placement not in ("lattice", "random"):
            raise ValueError(f"pour: group {group} is placed '{src.placement}'; only lattice and random groups pour")
        live = "<the bed so far>"
        kept = tuple(Grains(placement="file", from_run=live, from_group=k, shape_model=self.p.grains[j].shape_model)
                     for k, j in enumerate(self.group_source))
        try:
            bed = build_bed(dataclasses.replace(self.p, grains=kept + (src,)), lambda area: self.protocol.ratio,
                            finals={live: self.final_arrays(contacts=False)})
        except PresetError as exc:
            raise ValueError(f"pour: group {group} does not fit above the bed ({exc.allowed})") from None
        self.group_source.append(group)
        self.protocol.fit_coats(bed)
        self.engine.rebuild(bed)
        self.meter.use_bed(bed, self._grain_areas())
        self.protocol.apply(self.engine.t, self.ctl)
        self.engine.prime()
        self.guard.restart()
        self.settled.restart()

    # ----------------------------------------------------------- measurement
    def measure(self) -> Row:
        return self.meter.measure()

    def _on_measure(self) -> None:
        row = self.measure()
        ratio = row.kinetic_energy / self.e_ref
        stage, final = self.protocol.stage, self.protocol.final   # what the row was measured in
        raining = self.feed.raining   # grains still enter: no stage ends on settling, the bed is not packed
        self.protocol.observe(row.t, math.inf if raining else ratio, row.packing_fraction, self.ctl)
        final = final and not raining
        ts = self.p.timestep
        if ts.adapt and ts.dt is None and ts.v_max is None and self.protocol.stage == stage:
            self.ctl.adapt(row.speed_max, self.p.measure.every)   # a stage change keeps its estimate
        if row.max_overlap_ratio > UNPHYSICAL_OVERLAP:
            self.meter.unphysical(f"an overlap of {row.max_overlap_ratio:.2f} x the radius")
        held = self.protocol.holds(row)   # the protocol's own condition (a piston at its pressure)
        if final:   # the packed criterion's ratio: without the rattlers' energy where stop.packed.rattlers says
            ratio = self.settled.energy_ratio(self.meter, ratio, self.e_ref)
        if final and self.p.measure.window is None and not self.settled.settling \
                and ratio < self.p.stop.packed.energy_ratio and held:   # settling begins: the window from
            row = self.meter.measure_window(self.final_arrays(contacts=False))   # the bed, held while it settles
        if final:   # a row measured before a release (coats still on) does not count as packed
            self.settled.feed(row, ratio, held, self.wall())
        if self.out is not None and self.partial_due.due():
            self._write_partial()
        if self.progress is not None and self.progress_due.due():
            self.progress_due.fired()
            self.progress(self.progress_line(row))

    def progress_line(self, row: Row) -> str:
        return progress_line(row, self.protocol.kind, self.p.stop.max_time, self.engine.steps, self.wall())

    def packing(self, contacts: bool = False):
        """The bed as it stands, as workbench.analysis sees a finished one (with the engine's contact forces)."""
        from . import analysis
        return analysis.packing_from_arrays(self.final_arrays(contacts))

    def final_arrays(self, contacts: bool = True) -> dict:
        """final.npz's arrays of the bed as it stands (with the contacts and their forces; its walls
        where they stand, a servo piston's included)."""
        bed = dataclasses.replace(self.bed, walls=self.engine.standing_walls()) if self.ctl.moving else self.bed
        return rundir.final_arrays(bed, self.world.state(), self.engine.t, self.p,
                                   self.world.contact_forces() if contacts else None)

    def snapshot(self) -> Snapshot:
        st = self.world.state()
        rows, topo = self.meter.rows, self.bed.topology
        last = rows[-1] if rows else None
        hist = {k: np.array([getattr(r, k) for r in rows]) for k in ("t", "packing_fraction", "e_star")}
        hist["stage_t"] = np.array(self.protocol.entered[1:])     # when each later stage began, s
        return Snapshot(
            t=self.engine.t, stage=self.protocol.stage, gravity_factor=self.ctl.gravity_factor,
            element_position=st["element_position"], element_radius=topo.element_radius,
            element_coat=st["element_coat"], element_cluster=topo.element_cluster,
            cluster_position=st["cluster_position"], cluster_angle=st[self.world.orientation_key],
            cluster_velocity=st["cluster_velocity"], cluster_omega=st["cluster_omega"],
            cluster_contacts=contacts_per_cluster(self.world.contacts(), topo.element_cluster, self.bed.n_clusters),
            walls=self.engine.standing_walls() if self.ctl.moving else self.bed.walls,
            container=self.bed.container, window=tuple(self.window),
            packing_fraction=last.packing_fraction if last is not None else float("nan"),
            e_star=last.e_star if last is not None else float("nan"), history=hist)

    # ----------------------------------------------------------- the loop
    def start(self) -> None:
        """The protocol's first settings, the world primed (forces at t = 0) and the first chunk's
        dt brought within the stability limit of the bed as it starts (a bed at rest in contact,
        `placement: file`, demands it from its first step)."""
        self.protocol.start(self.ctl)
        self.wall_start = time.perf_counter()
        self.engine.prime()
        self.protocol.primed(self.ctl)

    def begin(self) -> None:
        """The t = 0 measurement (defines E_k(0)) and the first frame."""
        self._on_measure()
        self.measuring.fired()
        if self.renderer is not None:
            self._on_frame()
        self.schedule.apply_due(self)

    def _rain_due(self) -> None:
        self.feed.due(self.engine, self.protocol, self.settled)

    def advance(self) -> None:
        """One chunk (at most engine.chunk_steps steps, to the next event): protocol update at the
        new t, measure/render if due, then the scheduled actions that are due."""
        eng = self.engine
        if self.rain is not None:
            self._rain_due()
        dt = eng.dt
        to_event = min(self.measuring.next, self.framing.next if self.renderer else math.inf,
                       self.feed.next_time) - eng.t
        n = int(min(self.p.engine.chunk_steps, max(1, math.ceil(to_event / dt - 1e-9))))
        eng.step(self.schedule.limit(n, eng.t, eng.steps, dt))   # a scheduled action ends the chunk it falls in
        stage = self.protocol.stage
        self.guard.count(stage)
        eng.stabilise()
        self.protocol.update(eng.t, self.ctl)   # ramps and switches for the next chunk, at t
        if self.protocol.stage != stage:
            self.guard.end_stage(stage)
        if self.measuring.due(eng.t):
            self._on_measure()
            self.measuring.fired()
        if self.renderer is not None and self.framing.due(eng.t):
            self._on_frame()
        self.schedule.apply_due(self)

    def _on_frame(self) -> None:
        self.frames.write(self.snapshot())
        self.framing.fired()

    @property
    def done(self) -> bool:
        if self.settled.time is not None and self.p.stop.when_packed:
            return True
        return self.engine.t >= self.p.stop.max_time - 1e-12

    def run(self, resume: bool = False) -> dict:
        """Run to packed or max_time; write every output; return the summary.

        With an output directory: checkpoints every `checkpoint.every` wall
        seconds and at each stage change; SIGINT/SIGTERM write a checkpoint and
        the partial outputs, then raise KeyboardInterrupt.
        """
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
        if resume:
            self.resume()      # its checks first: a refused resume leaves the run folder as it was
        if self.out is not None:
            rundir.write_config(self.out / "config.resolved.yaml", self.p)
        if not resume:
            self.start()
            self.begin()
        keep = self.out is not None and self.p.checkpoint.enabled
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)} \
            if keep else {}
        try:
            stage_change = OnStageChange(self.protocol)
            while not self.done:
                self.advance()
                if keep and (stage_change.due() or self.checkpoint_due.due()):
                    stage_change.fired()
                    self.write_checkpoint()
                if self._stop_signal is not None:
                    self.write_checkpoint()
                    self._write_partial()
                    raise KeyboardInterrupt(f"signal {self._stop_signal}")
        except BaseException:
            if self.out is not None:
                self._write_partial()   # the time series so far; the last good checkpoint stays
            raise
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return self.finish()

    # ----------------------------------------------------------- checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.out / "checkpoint.npz"

    def _clock_state(self) -> dict:
        """The checkpoint's `run`: the clock, the triggers, the computes' series and tallies."""
        return {**self.engine.clock(), "next_measure": self.measuring.next, "next_frame": self.framing.next,
                "frame_index": self.frames.index, **self.meter.state(),
                "packed_time": self.settled.time, "packed_wall": self.settled.wall,
                "wall_start": self.wall_start, "wall_offset": self.wall(), **self.guard.state(),
                "next_action": self.schedule.next}

    def write_checkpoint(self) -> None:
        """State, contact history, protocol stage and clock, time series so far (atomic)."""
        self.checkpoint_due.fired()
        meta = {
            "config": rundir.resolved_text(self.p),
            "run": self._clock_state(),
            "protocol": self.protocol.state(),
            "controls": self.ctl.state(),
            "packed": self.settled.state(),
            "window": {"window": list(self.window), "source": self.meter.window_source},
            "rain": self.rain.state() if self.rain is not None else None,
        }
        CheckpointWriter(self.checkpoint_path).write(
            meta, {**self.engine.arrays(), **(self.rain.arrays() if self.rain is not None else {})})

    def resume(self) -> None:
        """Continue from the run directory's checkpoint (instead of start() and begin())."""
        path = self.checkpoint_path
        meta, data = CheckpointWriter(path).read()
        if self.schedule.pours_within(meta["run"]["next_action"]):
            raise WorkbenchError(f"--resume: {path} was taken after the schedule poured grains; such a run "
                                 "resumes only from its start (run without --resume)")
        if meta["config"] != rundir.resolved_text(self.p):
            raise WorkbenchError(f"--resume: {path} was written for another configuration; "
                                 f"compare {self.out / 'config.resolved.yaml'} with the preset and --set values")
        r = meta["run"]
        try:
            if self.rain is not None:   # the world grown to the grains inserted by then (their state follows)
                self.feed.restore(self.engine, meta["rain"], data)
            self.engine.restore_controls(meta["controls"], data)
            self.protocol.restore(meta["protocol"])
            self.settled.restore(meta["packed"], r)
            self.meter.restore(r, meta["window"])
            self.guard.restore(r)
            self.schedule.resume_at(r["next_action"])
            self.measuring.resume_at(r["next_measure"])
            self.framing.resume_at(r["next_frame"])
            self.frames.resume_at(r["frame_index"])
        except KeyError as exc:
            raise WorkbenchError(f"--resume: the checkpoint {path} was written by another version of the "
                                 f"workbench (it lacks {exc}); run without --resume to start afresh") from None
        try:
            self.engine.restore_world(data, r)
        except (KeyError, ValueError) as exc:
            raise WorkbenchError(f"--resume: the checkpoint {path} was written by another version of the "
                                 f"engine (it lacks or mis-sizes {exc}); run without --resume to start afresh") from None
        self.wall_offset, self.wall_start = r["wall_offset"], time.perf_counter()

    def _on_signal(self, signum, frame) -> None:
        self._stop_signal = signum

    def _write_partial(self) -> None:
        self.partial_due.fired()
        rundir.write_timeseries(self.out / "timeseries.csv", self.meter.rows)

    # ----------------------------------------------------------- the end
    def summary(self) -> dict:
        return summary_of(self)

    def finish(self) -> dict:
        """The summary (with the bed's structure, workbench.analysis.cheap_scalars) and, with an
        output directory, the time series, final.npz and summary.json."""
        from . import analysis
        self.guard.end_stage(self.protocol.stage)
        summary = self.summary()
        arrays = self.final_arrays()
        if self.bed.dim == 3:
            from . import analysis3d
            try:   # the window analyze reads: the run's measure.window, else the default rule
                summary["structure"] = analysis3d.cheap_scalars(arrays, self.p.measure.margin,
                                                                friction=self.p.material.friction,
                                                                window=self.p.measure.window)
            except analysis3d.NoWindow as exc:
                summary["structure"] = {"note": f"not measured: {exc}"}
        else:
            packing = analysis.packing_from_arrays(arrays)
            given = None if self.p.measure.window is None else analysis.given_window(   # the window analyze reads
                packing, self.p.measure.window, "run", analysis.RUN_WINDOW_WHY, self.p.measure.margin)
            summary["structure"] = analysis.cheap_scalars(packing, self.p.measure.margin, self.p.material.friction,
                                                          given, gravity=self.ctl.gravity_factor * self.ctl.g0)
        if self.out is not None:
            rundir.write_timeseries(self.out / "timeseries.csv", self.meter.rows)
            rundir.write_final(self.out / "final.npz", arrays)
            rundir.write_summary(self.out / "summary.json", summary)
        return summary


def stderr_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
