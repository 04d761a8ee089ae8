"""The run loop: build the bed, let the protocol drive the world, measure, write.

Data moves one way: preset -> bed -> world <- protocol (through Controls);
world -> measurements -> writers and renderers, which only read.
Taichi must already be initialised (by the CLI or a test fixture) with the
preset's precision as the default float type.
"""
from __future__ import annotations

import dataclasses
import json
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fields.world import EngineOptions, NeighbourOverflow, World

from . import atomic, output, physics
from .bed import Bed, auto_window, build_bed
from .errors import SimulationError, WorkbenchError
from .measure import SteadyCriterion, contacts_per_cluster, coordination, packing_fraction, reference_energy
from .preset import Preset
from .protocols import make_protocol
from .snapshot import Snapshot

CHUNK_STEPS = 200   # steps between protocol updates (ramps are applied per chunk)
GUARD_WARN = 1e-3   # warn when the damping guard binds on more than this fraction of a stage's contact-steps
SPRING_NUMBER = 0.5  # dt x sqrt(largest sum k/m of a cluster's contacts) at most this (Verlet: < 2)


class Controls:
    """The protocols' only handle on the world: physical setters that keep dt consistent."""

    def __init__(self, world: World, preset: Preset, bed: Bed, depth: float):
        self.world, self.p, self.bed, self.depth = world, preset, bed, depth
        self.g0 = np.array(preset.gravity, dtype=np.float64)
        self.g = float(np.hypot(*self.g0))
        self.young = preset.material.young
        self.restitution = preset.material.restitution
        self.gravity_factor = 1.0
        self.coat = np.zeros(bed.n_elements)
        self.timestep: dict = {}
        self.v_measured: float | None = None   # timestep.adapt: speed bound from the last measurement, m/s
        self.dt_stable = math.inf        # stability limit measured over the last chunk, s
        self.damping_number = 0.0        # that chunk's largest dt x sum c/m of one cluster
        self._dt_set: float | None = None
        topo = bed.topology
        self.m_point_min = float(np.min(physics.contact_point_mass(
            topo.cluster_mass, topo.cluster_inertia, topo.element_offset, topo.element_cluster)))
        top = bed.position[:, 1] + bed.cluster_semi_axes[:, 0]
        self._fall_height = float(np.max(top)) if len(top) else 0.0
        self._v0 = float(np.max(np.hypot(bed.velocity[:, 0], bed.velocity[:, 1]))) if len(top) else 0.0
        self.warnings: list[str] = []

    def set_material(self, young: float, restitution: float) -> None:
        """Grain Young's modulus (Pa) and restitution; walls follow unless their own are set."""
        m, w, c = self.p.material, self.p.container.material, self.p.contact
        self.young, self.restitution = young, restitution
        beta = physics.contact_beta(restitution, c.clip_tensile)
        self.world.set_pair_params(physics.effective_young(young, m.poisson, young, m.poisson),
                                   physics.effective_shear(young, m.poisson, young, m.poisson),
                                   beta, m.friction)
        wy = w.young if w.young is not None else young
        wn = w.poisson if w.poisson is not None else m.poisson
        we = w.restitution if w.restitution is not None else restitution
        wmu = w.friction if w.friction is not None else m.friction
        for k in range(len(self.bed.walls)):
            self.world.set_wall_params(k, physics.effective_young(young, m.poisson, wy, wn),
                                       physics.effective_shear(young, m.poisson, wy, wn),
                                       physics.contact_beta(we, c.clip_tensile), wmu)

    def set_gravity_factor(self, k: float) -> None:
        self.gravity_factor = k
        self.world.set_gravity(*(k * self.g0))

    def set_coats(self, coat: np.ndarray) -> None:
        self.coat = np.asarray(coat, dtype=np.float64)
        self.world.set_coats(self.coat)

    def retime(self, gravity_factor: float = 1.0, v_expected: float | None = None) -> float:
        """Recompute the rule dt = min(0.2 dt_R, t_c(v_max)/50) for the current Young's modulus (SPEC.md).

        t_c is the elastic Hertz contact of the two lightest contact points of
        the bed (PHYSICS.md: an ellipse's tip weighs about m / 4.5) through the
        smallest contact radii. v_max: timestep.v_max if set, else `v_expected`
        (a protocol's estimate at a stage change), else with timestep.adapt the
        bound set by the last measurement (`adapt`), else free fall from the
        highest grain under gravity_factor x g. The step the world takes is
        the smaller of this and the measured stability limit (`stabilise`).
        """
        ts, m, topo = self.p.timestep, self.p.material, self.bed.topology
        if ts.v_max is not None:
            v_max = ts.v_max
        elif v_expected is not None:
            v_max = v_expected
        elif self.v_measured is not None:
            v_max = self.v_measured
        else:
            v_max = self._v0 + math.sqrt(2.0 * self.g * gravity_factor * max(self._fall_height, 0.0))
        info = physics.stable_time_step(float(np.min(topo.element_radius)), self.m_point_min, m.density,
                                        self.young, m.poisson, v_max, ts.rayleigh_fraction, ts.steps_per_contact,
                                        r_contact=float(np.min(topo.element_radius + self.coat)))
        info["v_max"] = v_max
        info["dt_rule"], info["rule_limit"] = info["dt"], info["limit"]
        self.timestep = info
        return self._apply_dt()

    def stabilise(self, damping_rate: float, spring_rate2: float) -> float:
        """Bring dt within the stability limit measured over the last chunk of steps.

        damping_rate: the largest sum over one cluster's contacts of c/m (1/s:
        normal and tangential dashpots with the contact point's masses, and the
        Coulomb ramp's slope mu F_n / v_reg); spring_rate2: the same of k/m
        (1/s^2). The limit is dt <= timestep.damping_number / damping_rate and
        dt <= 0.5 / sqrt(spring_rate2) (PHYSICS.md "Stability is per body"); it
        falls at once and rises by at most 25 % a chunk.
        """
        limit = math.inf
        if damping_rate > 0.0:
            limit = self.p.timestep.damping_number / damping_rate
        if spring_rate2 > 0.0:
            limit = min(limit, SPRING_NUMBER / math.sqrt(spring_rate2))
        if math.isfinite(self.dt_stable):
            limit = min(limit, 1.25 * self.dt_stable)
        self.dt_stable = limit
        # the chunk's damping number: its largest dt x sum c/m, at the dt it ran with
        self.damping_number = self.timestep.get("dt", math.nan) * damping_rate if self.timestep else math.nan
        return self._apply_dt()

    def _apply_dt(self) -> float:
        """dt = timestep.factor x min(rule, stability limit), or the user's timestep.dt (warned when unsafe)."""
        ts, info = self.p.timestep, self.timestep
        if not info:
            return float("nan")
        safe = min(info["dt_rule"], self.dt_stable)
        info["dt_stability"] = self.dt_stable if math.isfinite(self.dt_stable) else None
        info["limit"] = "stability" if self.dt_stable < info["dt_rule"] else info.get("rule_limit", info["limit"])
        dt = ts.factor * safe
        if ts.dt is not None:
            if ts.dt > safe * (1 + 1e-9):
                why = (f"the measured stability limit {self.dt_stable:.4g} s" if self.dt_stable < info["dt_rule"] else
                       f"0.2 x Rayleigh time {info['rayleigh_time']:.4g} s, contact time "
                       f"{info['contact_time']:.4g} s / 50 at {info['v_max']:.3g} m/s")
                msg = f"timestep.dt = {ts.dt:.4g} s exceeds the safe {safe:.4g} s ({why})"
                if not any(w.startswith(f"timestep.dt = {ts.dt:.4g} s exceeds") for w in self.warnings):
                    self.warnings.append(msg)
                    print(f"warning: {msg}", file=sys.stderr, flush=True)
            dt = ts.dt
        info["dt"] = dt
        if dt != self._dt_set:
            self.world.set_dt(dt)
            self._dt_set = dt
        return dt

    def adapt(self, speed: float, interval: float) -> None:
        """timestep.adapt: dt for 2 x (the measured largest speed + what gravity adds in
        one measurement interval); the Rayleigh limit still caps it (SPEC.md "Time step")."""
        self.v_measured = 2.0 * (speed + self.g * self.gravity_factor * interval)
        self.retime(self.gravity_factor)

    def state(self) -> dict:
        return {"young": self.young, "restitution": self.restitution, "gravity_factor": self.gravity_factor,
                "timestep": self.timestep, "v_measured": self.v_measured,
                "dt_stable": self.dt_stable if math.isfinite(self.dt_stable) else None}

    def restore(self, c: dict, coat: np.ndarray) -> None:
        self.set_material(c["young"], c["restitution"])
        self.set_gravity_factor(c["gravity_factor"])
        self.set_coats(coat)
        self.timestep = c["timestep"]
        self.v_measured = c.get("v_measured")
        self.dt_stable = c["dt_stable"] if c.get("dt_stable") is not None else math.inf
        self._dt_set = self.timestep.get("dt")   # the world's dt comes back with its checkpoint


@dataclass
class RunState:
    """What the loop carries between chunks (and what a checkpoint stores)."""
    t: float = 0.0
    steps: int = 0
    next_measure: float = 0.0
    next_frame: float = 0.0
    frame_index: int = 0
    rows: list = field(default_factory=list)
    ek0: float = float("nan")
    packed_time: float | None = None
    packed_wall: float | None = None
    wall_start: float = 0.0
    wall_offset: float = 0.0   # wall seconds spent before a resume
    contacts_seen: list = field(default_factory=lambda: [0, 0])   # world counters at the last count
    stage_contacts: dict = field(default_factory=dict)   # stage -> [contact-steps, guarded contact-steps]
    guard_warned: list = field(default_factory=list)     # stages already warned about


class Run:
    """One preset's run: world, protocol, measurements and writers in one place."""

    def __init__(self, preset: Preset, out_dir: Path | None = None, renderer=None,
                 progress=None, arch: str = "cpu"):
        self.p = preset
        self.out = Path(out_dir) if out_dir is not None else None
        self.renderer = renderer
        self.progress = progress
        self.arch = arch
        self.protocol = make_protocol(preset)
        g = float(np.hypot(*preset.gravity))
        ica = preset.protocol.ica
        width = preset.container.width

        def depth_of(area: float) -> float:
            return ica.bed_depth if ica.bed_depth is not None else area / (width * ica.expected_packing)

        self.bed = build_bed(preset, lambda area: self.protocol.coat_ratio(g, depth_of(area)))
        self.depth = depth_of(float(np.sum(self.bed.cluster_area)))
        radii = self.bed.topology.element_radius
        coats = self.protocol.coats(radii, g, self.depth)
        self.window = preset.measure.window or auto_window(self.bed, self.depth)
        self.world = World(self.bed.topology, self.bed.walls, self._grid_bounds(coats),
                           self._engine_options(coats))
        self.world.set_state(self.bed.position, self.bed.angle, self.bed.velocity, self.bed.omega)
        self.ctl = Controls(self.world, preset, self.bed, self.depth)
        self.e_ref = reference_energy(self.bed, g) if g > 0 else 1.0
        topo = self.bed.topology   # reach of each cluster: its farthest element surface, m
        self._reach = np.zeros(self.bed.n_clusters)
        np.maximum.at(self._reach, topo.element_cluster,
                      np.hypot(topo.element_offset[:, 0], topo.element_offset[:, 1]) + topo.element_radius)
        k_max = preset.protocol.saa.gravity_factor if preset.protocol.kind in ("saa", "ica+saa") else 1.0
        # all the energy the bed can ever gain: kinetic at t = 0 plus the work gravity can do
        self.e_budget = k_max * gravity_work_bound(self.bed, np.asarray(preset.gravity, dtype=np.float64))
        sp = preset.stop.packed
        self.packed = SteadyCriterion(sp.energy_ratio, sp.drift, sp.window)
        self.s = RunState()
        self._last_write = 0.0
        self._last_progress = 0.0
        self._last_checkpoint = 0.0
        self._stop_signal: int | None = None

    # ----------------------------------------------------------- set-up helpers
    def _engine_options(self, coats: np.ndarray) -> EngineOptions:
        p, r = self.p, self.bed.topology.element_radius
        skin = p.neighbour.skin if p.neighbour.skin is not None else 0.25 * float(np.mean(r))
        multi = bool(np.any(self.bed.cluster_shape == 1))
        slots = p.neighbour.max_per_element or (96 if multi else 32)   # full lists: both directions
        return EngineOptions(precision=p.precision, damping=p.contact.damping,
                             tangential=p.contact.tangential, clip_tensile=p.contact.clip_tensile,
                             max_neighbours=slots, skin=skin, slip_velocity=p.contact.slip_velocity,
                             max_contact_radius=float(np.max(r + coats)),
                             serial_below=self._serial_below(), stepping=self._stepping())

    def _serial_below(self) -> int:
        """engine.serial_below, or its default: on the CPU, beds up to 10 000 elements step on
        one thread (a threaded chunk pays ~1 ms waking the pool's threads: measured slower at
        3000 and 8000 disks on 2 threads, 2.2x faster at 27 000, bench/README.md); GPUs never."""
        if self.arch != "cpu":
            return 0
        if self.p.engine.serial_below is not None:
            return self.p.engine.serial_below
        return 10_000

    def _stepping(self) -> str:
        """engine.stepping, checked against the backend (persistent threads are a CPU path)."""
        mode = self.p.engine.stepping
        if mode == "threads" and self.arch != "cpu":
            raise WorkbenchError(f"engine.stepping = threads: persistent threads run on --arch cpu only, "
                                 f"not {self.arch}; use auto or launches")
        return mode

    def _grid_bounds(self, coats) -> tuple:
        W, H = self.bed.container
        top = max(H, float(np.max(self.bed.position[:, 1] + self.bed.cluster_semi_axes[:, 0])))
        pad = 2.0 * float(np.max(self.bed.topology.element_radius + coats))
        wx = self.bed.walls[..., 0].ravel()
        x_lo = min([0.0, *wx, *(self.bed.position[:, 0] - self.bed.cluster_semi_axes[:, 0])]) - pad
        x_hi = max([W, *wx, *(self.bed.position[:, 0] + self.bed.cluster_semi_axes[:, 0])]) + pad
        return (x_lo, -pad, x_hi, top + pad)

    # ----------------------------------------------------------- measurement
    def measure(self) -> dict:
        st = self.world.state()
        ek_t, ek_r = self.world.kinetic_energy()
        ek = ek_t + ek_r
        if not math.isfinite(ek) or not np.all(np.isfinite(st["cluster_position"])):
            self._blow_up("non-finite state")
        phi, phi_paper = packing_fraction(self.bed, st["cluster_position"], st["cluster_angle"], self.window)
        contacts = self.world.contacts()
        if math.isnan(self.s.ek0):
            self.s.ek0 = ek
        if ek > 2.0 * (self.s.ek0 + self.e_budget) + 1e-300:
            self._blow_up(f"kinetic energy {ek:.3g} J exceeds twice all the bed could gain, "
                          f"{self.s.ek0 + self.e_budget:.3g} J")
        row = {
            "t": self.s.t, "stage": self.protocol.stage, "gravity_factor": self.ctl.gravity_factor,
            "dt": float(self.ctl.timestep.get("dt", float("nan"))),
            "kinetic_energy": ek, "kinetic_energy_trans": ek_t, "kinetic_energy_rot": ek_r,
            "e_star": ek / self.s.ek0 if self.s.ek0 > 0 else float("nan"),
            "packing_fraction": phi, "packing_fraction_paper": phi_paper, "void_fraction": 1.0 - phi,
            "coordination": coordination(contacts, self.bed.topology.element_cluster, self.bed.n_clusters),
            "max_overlap_ratio": self.world.max_overlap_ratio(),
            "restitution": self.ctl.restitution, "young": self.ctl.young,
            "coat_max": float(np.max(self.ctl.coat)) if len(self.ctl.coat) else 0.0,
            "speed_max": self._max_speed(st),
            "dt_rule": float(self.ctl.timestep.get("dt_rule", float("nan"))),
            "dt_stability": self.ctl.dt_stable,
            "damping_number": self.ctl.damping_number,
            "contact_steps": self.world.contact_steps,
            "guarded_fraction": self.guarded_fraction().get(self.protocol.stage, 0.0),
            "steps": self.s.steps, "wall_s": self.wall(),
        }
        self.s.rows.append(row)
        return row

    def _max_speed(self, st: dict) -> float:
        """Largest speed of any element's surface: |v| + |omega| x reach, m/s."""
        v = np.hypot(st["cluster_velocity"][:, 0], st["cluster_velocity"][:, 1])
        return float(np.max(v + np.abs(st["cluster_omega"]) * self._reach)) if len(v) else 0.0

    def _blow_up(self, what: str) -> None:
        ts = self.ctl.timestep
        raise SimulationError(
            f"the simulation became unphysical at t = {self.s.t:.6g} s ({what}). Time step "
            f"{ts.get('dt', float('nan')):.4g} s; safe limits: 0.2 x Rayleigh time "
            f"{0.2 * ts.get('rayleigh_time', float('nan')):.4g} s, contact time / 50 = "
            f"{ts.get('contact_time', float('nan')) / 50:.4g} s at v_max {ts.get('v_max', float('nan')):.3g} m/s. "
            "Lower timestep.dt (or unset it), or raise timestep.steps_per_contact.")

    def wall(self) -> float:
        return self.s.wall_offset + (time.perf_counter() - self.s.wall_start)

    def snapshot(self) -> Snapshot:
        st = self.world.state()
        contacts = self.world.contacts()
        last = self.s.rows[-1] if self.s.rows else {}
        hist = {k: np.array([r[k] for r in self.s.rows]) for k in ("t", "packing_fraction", "e_star")}
        return Snapshot(
            t=self.s.t, stage=self.protocol.stage, gravity_factor=self.ctl.gravity_factor,
            element_position=st["element_position"], element_radius=self.bed.topology.element_radius,
            element_coat=st["element_coat"], element_cluster=self.bed.topology.element_cluster,
            cluster_position=st["cluster_position"], cluster_angle=st["cluster_angle"],
            cluster_velocity=st["cluster_velocity"], cluster_omega=st["cluster_omega"],
            cluster_contacts=contacts_per_cluster(contacts, self.bed.topology.element_cluster, self.bed.n_clusters),
            walls=self.bed.walls, container=self.bed.container, window=tuple(self.window),
            packing_fraction=last.get("packing_fraction", float("nan")),
            e_star=last.get("e_star", float("nan")), history=hist)

    # ----------------------------------------------------------- the loop
    def start(self) -> None:
        self.protocol.start(self.ctl)
        self.s.wall_start = time.perf_counter()
        try:
            self.world.prime()
        except NeighbourOverflow as exc:
            raise WorkbenchError(str(exc)) from None

    def advance(self, max_steps: int = CHUNK_STEPS) -> None:
        """One chunk: steps up to the next event, protocol update at the new t, measure/render if due."""
        p = self.p
        dt = float(self.world.dt[None])
        to_event = min(self.s.next_measure, self.s.next_frame if self.renderer else math.inf) - self.s.t
        n = int(min(max_steps, max(1, math.ceil(to_event / dt - 1e-9))))
        try:
            self.world.step(n)
        except NeighbourOverflow as exc:
            raise WorkbenchError(str(exc)) from None
        self.s.t += n * dt
        self.s.steps += n
        self._count_contacts(self.protocol.stage)
        self.ctl.stabilise(*self.world.stability())
        self.protocol.update(self.s.t, self.ctl)   # ramps and switches for the next chunk, at t
        if self.s.t >= self.s.next_measure - 1e-12:
            self._on_measure()
            self.s.next_measure += p.measure.every
        if self.renderer is not None and self.s.t >= self.s.next_frame - 1e-12:
            self._on_frame()

    def _count_contacts(self, stage: str) -> None:
        """Attribute the contact-steps (and guarded ones) since the last call to `stage`."""
        total, guarded = self.world.contact_steps, self.world.guarded_contact_steps
        seen = self.s.stage_contacts.setdefault(stage, [0, 0])
        prev = self.s.contacts_seen
        seen[0] += total - prev[0]
        seen[1] += guarded - prev[1]
        self.s.contacts_seen = [total, guarded]
        if seen[1] > GUARD_WARN * seen[0] and stage not in self.s.guard_warned and seen[0] > 0:
            self.s.guard_warned.append(stage)
            print(f"warning: stage '{stage}': the last-resort damping guard bound on "
                  f"{seen[1] / seen[0]:.2%} of contact-steps so far (more than {GUARD_WARN:.1%}); the result "
                  "may depend on the time step. Lower timestep.damping_number or set timestep.dt smaller.",
                  file=sys.stderr, flush=True)

    def guarded_fraction(self) -> dict:
        """Per stage: the fraction of contact-steps whose force the last-resort guard changed."""
        return {k: (g / n if n else 0.0) for k, (n, g) in self.s.stage_contacts.items()}

    def _on_measure(self) -> None:
        row = self.measure()
        ratio = row["kinetic_energy"] / self.e_ref
        stage = self.protocol.stage
        self.protocol.observe(self.s.t, ratio, row["packing_fraction"], self.ctl)
        ts = self.p.timestep
        if ts.adapt and ts.dt is None and ts.v_max is None and self.protocol.stage == stage:
            self.ctl.adapt(row["speed_max"], self.p.measure.every)   # a stage change keeps its estimate
        if row["max_overlap_ratio"] > 0.5:
            self._blow_up(f"an overlap of {row['max_overlap_ratio']:.2f} x the radius")
        if self.protocol.final:
            if self.packed.feed(self.s.t, ratio, row["packing_fraction"]) and self.s.packed_time is None:
                self.s.packed_time, self.s.packed_wall = self.s.t, self.wall()
        if self.out is not None and self.wall() - self._last_write > 2.0:
            self._write_partial()
        if self.progress is not None and time.perf_counter() - self._last_progress > 2.0:
            self._last_progress = time.perf_counter()
            self.progress(self._progress_line(row))

    def _on_frame(self) -> None:
        self.renderer.save(self.snapshot(), self.out / "frames" / f"frame_{self.s.frame_index:06d}.png")
        self.s.frame_index += 1
        every = max(self.p.render.every, self.p.stop.max_time / self.p.render.max_frames)
        self.s.next_frame += every

    def _progress_line(self, row: dict) -> str:
        wall = self.wall()
        rate = self.s.steps / wall if wall > 0 else 0.0
        frac = self.s.t / self.p.stop.max_time
        eta = wall * (1 - frac) / frac if frac > 0 else float("nan")
        return (f"[{self.protocol.name} {row['stage']}] t = {self.s.t:.4g}/{self.p.stop.max_time:g} s  "
                f"E* = {row['e_star']:.3g}  phi = {row['packing_fraction']:.4f}  "
                f"{rate:.0f} steps/s  ETA <= {eta:.0f} s")

    @property
    def out_dir(self) -> Path | None:
        return self.out

    def begin(self) -> None:
        """The t = 0 measurement (defines E_k(0)) and the first frame."""
        self._on_measure()
        self.s.next_measure = self.p.measure.every
        if self.renderer is not None:
            self._on_frame()

    @property
    def done(self) -> bool:
        if self.s.packed_time is not None and self.p.stop.when_packed:
            return True
        return self.s.t >= self.p.stop.max_time - 1e-12

    def run(self, resume: bool = False) -> dict:
        """Run to packed or max_time; write every output; return the summary.

        With an output directory: checkpoints every `checkpoint.every` wall
        seconds and at each stage change; SIGINT/SIGTERM write a checkpoint and
        the partial outputs, then raise KeyboardInterrupt.
        """
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            output.write_config(self.out / "config.resolved.yaml", self.p)
        if resume:
            self.resume()
        else:
            self.start()
            self.begin()
        keep = self.out is not None and self.p.checkpoint.enabled
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)} \
            if keep else {}
        try:
            stage = self.protocol.stage
            while not self.done:
                self.advance()
                if keep and (self.protocol.stage != stage or
                             self.wall() - self._last_checkpoint > self.p.checkpoint.every):
                    stage = self.protocol.stage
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

    def _criteria(self) -> dict:
        out = {"packed": self.packed}
        if hasattr(self.protocol, "criterion"):
            out["release"] = self.protocol.criterion
        return out

    def write_checkpoint(self) -> None:
        """State, contact history, protocol stage and clock, time series so far (atomic)."""
        self._last_checkpoint = self.wall()
        meta = {
            "config": output.resolved_text(self.p),
            "run": dataclasses.asdict(self.s) | {"wall_offset": self.wall()},
            "protocol": self.protocol.state(),
            "controls": self.ctl.state(),
            "criteria": {k: {"samples": c.samples, "reached": c.reached} for k, c in self._criteria().items()},
        }
        atomic.write_npz(self.checkpoint_path, meta=np.array(json.dumps(meta)),
                         coat=self.ctl.coat, **self.world.checkpoint())

    def resume(self) -> None:
        """Continue from the run directory's checkpoint (instead of start() and begin())."""
        path = self.checkpoint_path
        try:
            data = dict(np.load(path, allow_pickle=False))
            meta = json.loads(str(data.pop("meta")))
        except FileNotFoundError:
            raise WorkbenchError(f"--resume: no checkpoint at {path}; run without --resume to start afresh") from None
        except (OSError, ValueError, KeyError) as exc:
            raise WorkbenchError(f"--resume: the checkpoint {path} cannot be read ({exc})") from None
        if meta["config"] != output.resolved_text(self.p):
            raise WorkbenchError(f"--resume: {path} was written for another configuration; "
                                 f"compare {self.out / 'config.resolved.yaml'} with the preset and --set values")
        self.ctl.restore(meta["controls"], data.pop("coat"))
        self.protocol.restore(meta["protocol"], self.ctl)
        for k, crit in self._criteria().items():
            crit.samples = [tuple(x) for x in meta["criteria"][k]["samples"]]
            crit.reached = meta["criteria"][k]["reached"]
        try:
            self.world.restore(data)
        except (KeyError, ValueError) as exc:
            raise WorkbenchError(f"--resume: the checkpoint {path} was written by another version of the "
                                 f"engine (it lacks or mis-sizes {exc}); run without --resume to start afresh") from None
        self.s = RunState(**meta["run"])
        self.s.wall_start = time.perf_counter()

    def _on_signal(self, signum, frame) -> None:
        self._stop_signal = signum

    def _write_partial(self) -> None:
        self._last_write = self.wall()
        output.write_timeseries(self.out / "timeseries.csv", self.s.rows)

    def summary(self) -> dict:
        last = self.s.rows[-1] if self.s.rows else {}
        wall = self.wall()
        shapes = [{"group": i, "kind": s.kind, "semi_axes": [s.a, s.b], "elements": s.n_elements,
                   "area_model": s.shape_model, "mass_model": s.mass_model,
                   "union_area_over_target": s.union_area / s.target_area}
                  for i, s in enumerate(self.bed.shapes)]
        return {
            "preset": self.p.name, "preset_file": self.p.source, "protocol": self.p.protocol.kind,
            "n_clusters": self.bed.n_clusters, "n_elements": self.bed.n_elements,
            "steps": self.s.steps, "sim_time_s": self.s.t, "wall_time_s": wall,
            "cpu_time_s": time.process_time(),
            "packed": self.s.packed_time is not None,
            "time_to_packed_s": self.s.packed_time, "wall_to_packed_s": self.s.packed_wall,
            "packing_fraction": last.get("packing_fraction"),
            "packing_fraction_paper": last.get("packing_fraction_paper"),
            "void_fraction": last.get("void_fraction"),
            "fraction_note": "packing_fraction is the solid fraction phi (the paper's 'void fraction' alpha); "
                             "void_fraction is 1 - phi",
            "max_overlap_ratio": last.get("max_overlap_ratio"), "coordination": last.get("coordination"),
            "kinetic_energy": last.get("kinetic_energy"), "e_star": last.get("e_star"),
            "reference_energy": self.e_ref, "window": list(self.window), "bed_depth": self.depth,
            "shapes": shapes, "timestep": self.ctl.timestep, "warnings": self.ctl.warnings,
            "release_time_s": getattr(self.protocol, "release_time", None),
            "element_steps_per_s": self.bed.n_elements * self.s.steps / wall if wall > 0 else None,
            "neighbour_rebuilds": self.world.rebuilds, "precision": self.p.precision, "arch": self.arch,
            "stepping": self.world.stepping, "threads": self.world.threads,
            "thread_aborts": self.world.thread_aborts,
            "contact_steps": self.world.contact_steps,
            "guarded_contact_steps": self.world.guarded_contact_steps,
            "guarded_fraction_by_stage": self.guarded_fraction(),
        }

    def finish(self) -> dict:
        summary = self.summary()
        if self.out is not None:
            output.write_timeseries(self.out / "timeseries.csv", self.s.rows)
            output.write_final(self.out / "final.npz",
                               output.final_arrays(self.bed, self.world.state(), self.s.t, self.p))
            output.write_summary(self.out / "summary.json", summary)
        return summary


def gravity_work_bound(bed: Bed, gravity: np.ndarray) -> float:
    """The most work gravity can do on the bed inside its container, J.

    Each cluster can descend along the gravity vector g at most to the
    container's lowest point in that direction (the wall vertex farthest along
    g): W = sum m |g| max(0, max_q g^.q - g^.x). Tilted gravity included; with no
    walls the fall is unbounded (inf).
    """
    g = float(np.hypot(*gravity))
    if g == 0.0:
        return 0.0
    if len(bed.walls) == 0:
        return math.inf
    down = gravity / g
    lowest = float(np.max(bed.walls.reshape(-1, 2) @ down))
    drop = np.maximum(lowest - bed.position @ down, 0.0)
    return g * float(np.sum(bed.topology.cluster_mass * drop))


def stderr_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
