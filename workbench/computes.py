"""The run's computes: what is measured off the world, and what is judged from the measurements.

In HOOMD-blue's terms these are the computes the writers and the protocol read: `Meter` takes a
measurement row (workbench.rows.Row) off the engine and holds the time series and the
measurement window; `GuardTally` attributes the damping guard's contact-steps to the stages and
warns where it binds; `PackedWatch` holds stop.packed's criterion and when it was reached. They
read the engine (workbench.engine) and the protocol; nothing here changes the physics.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .bed import Bed, auto_window
from .errors import SimulationError
from .measure import (SteadyCriterion, bed_outlines, coordination, grain_kinetic_energies,
                      grain_kinetic_energies3d, love_stress,
                      packed_energy_ratio, packed_window, packing_fraction, unbalanced_force)
from .rows import Row

GUARD_WARN = 1e-3   # warn when the damping guard binds on more than this fraction of a stage's contact-steps,
GUARD_WARN_SAMPLE = 10_000   # as soon as the stage has this many contact-steps, else at the stage's end (the
                             # first impacts' few hundred contact-steps say little of a stage's fraction)


def live_rattlers(bed: Bed, state: dict, walls: np.ndarray, contacts: tuple, friction: float,
                  gravity) -> np.ndarray:
    """The rattlers of a bed as it stands (bool (n,)): what `workbench analyze` calls a rattler on the
    same bed's final.npz, by the rule of the bed's dimension (`_rattlers_2d`, `_rattlers_3d`).
    `state`: World.state(); `walls` the walls where they stand; `contacts` (pairs, forces, points) of
    World.contact_forces(); `friction` the grains'; `gravity` the vector acting now, m/s^2 (2-D only)."""
    if bed.dim == 3:
        return _rattlers_3d(bed, state, walls, contacts, friction)
    return _rattlers_2d(bed, state, walls, contacts, friction, gravity)


def _rattlers_2d(bed: Bed, state: dict, walls: np.ndarray, contacts: tuple, friction: float,
                 gravity) -> np.ndarray:
    """`workbench.analysis`'s rule, on the bed's load-bearing grain contacts (analysis.find_contacts,
    Contacts.load_bearing), fewer than analysis.rattler_threshold(friction) of them, gravity's cone
    counting as a constraint (analysis.rattlers)."""
    from . import analysis   # imported when first asked (as the run's structure: Run.finish)
    topo = bed.topology
    pairs, forces, points = contacts
    packing = analysis.Packing(
        position=state["cluster_position"], angle=state["cluster_angle"], shape=bed.cluster_shape,
        semi_axes=bed.cluster_semi_axes, area=bed.cluster_area, mass=topo.cluster_mass,
        start=topo.cluster_start, end=topo.cluster_end, element_position=state["element_position"],
        element_radius=topo.element_radius, element_coat=state["element_coat"],
        element_cluster=np.asarray(topo.element_cluster, dtype=np.int64), element_offset=topo.element_offset,
        walls=np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2), container=tuple(bed.container),
        outlines=bed_outlines(bed), area_model=[], contact_pairs=np.asarray(pairs, dtype=np.int64).reshape(-1, 2),
        contact_force=forces, contact_point=points, period=float(bed.period))
    c = analysis.find_contacts(packing)
    lb = c.load_bearing
    return analysis.rattlers(packing.n_grains, c.grain_pairs[lb], analysis.rattler_threshold(friction),
                             c.grain_normal[lb], analysis.gravity_up(gravity))


def _rattlers_3d(bed: Bed, state: dict, walls: np.ndarray, contacts: tuple, friction: float) -> np.ndarray:
    """`workbench.analysis3d`'s rule (contact_network's): measure3d.rattlers on the load-bearing grain
    contacts of analysis3d.contacts (the engine's pairs and forces, each grain pair once, its normal across
    the periodic images as the analysis takes them), fewer than analysis.rattler_threshold(friction, 3) of
    them; no gravity cone in 3-D. The packing is final.npz's arrays of the bed now (rundir's 3-D layout)."""
    from . import analysis3d   # imported when first asked (as the run's structure: Run.finish)
    from .analysis import rattler_threshold
    from .measure3d import rattlers
    topo = bed.topology
    pairs, forces, points = contacts
    final = {"cluster_position": state["cluster_position"], "element_position": state["element_position"],
             "element_radius": topo.element_radius, "element_cluster": topo.element_cluster,
             "cluster_start": topo.cluster_start, "cluster_end": topo.cluster_end,
             "element_offset": topo.element_offset, "element_coat": state["element_coat"],
             "cluster_mass": topo.cluster_mass, "cluster_volume": bed.cluster_volume,
             "cluster_union_volume": bed.cluster_union_volume, "density": 1.0,   # read only without volumes
             "walls": np.asarray(walls, dtype=np.float64), "period": np.asarray(bed.periods, dtype=np.float64),
             "contact_pairs": np.asarray(pairs, dtype=np.int64).reshape(-1, 2),
             "contact_force": np.asarray(forces, dtype=np.float64).reshape(-1, 3),
             "contact_point": np.asarray(points, dtype=np.float64).reshape(-1, 3)}
    packing = analysis3d.packing_from_final(final)
    c = analysis3d.contacts(packing)
    return rattlers(packing.n_grains, c["grain_pairs"][c["load_bearing"]], rattler_threshold(friction, 3))


class GuardTally:
    """The contact-steps (and those whose force the last-resort damping guard changed) per stage."""

    def __init__(self, engine):
        self.engine = engine
        self.seen = [0, 0]                       # the world's counters at the last count
        self.by_stage: dict[str, list[int]] = {}   # stage -> [contact-steps, guarded contact-steps]
        self.warned: list[str] = []              # stages already warned about

    def count(self, stage: str) -> None:
        """Attribute the contact-steps (and guarded ones) since the last call to `stage`."""
        world = self.engine.world
        total, guarded = world.contact_steps, world.guarded_contact_steps
        seen = self.by_stage.setdefault(stage, [0, 0])
        prev = self.seen
        seen[0] += total - prev[0]
        seen[1] += guarded - prev[1]
        self.seen = [total, guarded]
        if seen[0] >= GUARD_WARN_SAMPLE:
            self._warn(stage, "so far")

    def end_stage(self, stage: str) -> None:
        """At a stage's end: its guarded fraction warned about if it is too high, whatever its sample."""
        self._warn(stage, "in the stage")

    def restart(self) -> None:
        """The world's counters start from zero again (a world built anew, after a pour)."""
        self.seen = [0, 0]

    def _warn(self, stage: str, when: str) -> None:
        """One warning a stage, where the guard bound on more than GUARD_WARN of its contact-steps."""
        n, g = self.by_stage.get(stage, [0, 0])
        if n > 0 and g > GUARD_WARN * n and stage not in self.warned:
            self.warned.append(stage)
            self.engine.ctl.warn(
                f"stage '{stage}': the last-resort damping guard bound on {g / n:.2%} of {n} contact-steps "
                f"{when} (more than {GUARD_WARN:.1%}); the result may depend on the time step. Lower "
                "timestep.damping_number or set timestep.dt smaller.")

    def fractions(self) -> dict:
        """Per stage: the fraction of contact-steps whose force the last-resort guard changed."""
        return {k: (g / n if n else 0.0) for k, (n, g) in self.by_stage.items()}

    def state(self) -> dict:
        return {"contacts_seen": self.seen, "stage_contacts": self.by_stage, "guard_warned": self.warned}

    def restore(self, s: dict) -> None:
        self.seen, self.by_stage, self.warned = s["contacts_seen"], s["stage_contacts"], s["guard_warned"]


class PackedWatch:
    """stop.packed's criterion over the final stages' rows, and when (simulated and wall-clock
    seconds) it was first reached. With stop.packed.rattlers: exclude the criterion's energy ratio
    sums the grains that are not rattlers at each measurement (`energy_ratio`), and what it left
    out is kept for the summary (`summary`)."""

    RULES = {2: "workbench.analysis.rattlers on the load-bearing contacts, gravity's cone included",
             3: "workbench.measure3d.rattlers on the load-bearing contacts (workbench.analysis3d's rule)"}

    def __init__(self, packed, window: float | None = None, dim: int = 2):
        """`window`: the criterion's window, s (workbench.measure.packed_window; None: packed.window);
        `dim`: the bed's dimension (the rattler rule summary.json names)."""
        self.criterion = SteadyCriterion(packed.energy_ratio, packed.drift,
                                         packed.window if window is None else window, packed.unbalanced)
        self.rattlers, self.rattler_fraction = packed.rattlers, packed.rattler_fraction
        self.rule = self.RULES[dim]
        self.time: float | None = None
        self.wall: float | None = None
        self.left_out: dict | None = None     # exclude: the last final row's rattlers and their energy
        self.left_at_packed: dict | None = None   # ... at the row that packed

    def energy_ratio(self, meter: "Meter", ratio: float, e_ref: float) -> float:
        """The packed criterion's E_k / E_ref of the meter's last row, whose whole bed's is `ratio`:
        that one (include), or the non-rattlers' (exclude; workbench.measure.packed_energy_ratio, inf
        where the rattlers are more than stop.packed.rattler_fraction of the grains)."""
        if self.rattlers == "include":
            return ratio
        rattler, energy = meter.rattlers(), meter.grain_energies()
        left = float(np.sum(energy[rattler]))
        packed_ratio = packed_energy_ratio(energy, rattler, e_ref, self.rattler_fraction)
        row = meter.rows[-1]
        self.left_out = {"t": row.t, "rattlers": int(np.count_nonzero(rattler)),
                         "rattler_fraction": float(np.mean(rattler)) if len(rattler) else math.nan,
                         "kinetic_energy": row.kinetic_energy, "rattler_kinetic_energy": left,
                         "non_rattler_kinetic_energy": float(np.sum(energy[~rattler])),
                         "non_rattler_energy_ratio": packed_ratio}
        return packed_ratio

    def feed(self, row: Row, ratio: float, held: bool, wall: float) -> None:
        """One final row, E_k / E_ref = `ratio` (`energy_ratio`); `held`: the protocol's own condition
        (Protocol.holds)."""
        if self.criterion.feed(row.t, ratio, row.packing_fraction, row.unbalanced_force, held) and self.time is None:
            self.time, self.wall = row.t, wall
            self.left_at_packed = self.left_out

    def summary(self) -> dict:
        """summary.json's `packed_rattlers` (exclude only; include adds nothing): the rule, the guard and
        the rattlers left out of the energy ratio at the packed row and at the last final row (their
        count and fraction of the grains, their kinetic energy, J, the rest's, and the ratio judged)."""
        if self.rattlers == "include":
            return {}
        return {"packed_rattlers": {
            "rattlers": self.rattlers, "rattler_fraction_limit": self.rattler_fraction,
            "rule": self.rule,
            "at_packed": self.left_at_packed, "last": self.left_out}}

    @classmethod
    def of(cls, preset, depth: float) -> "PackedWatch":
        """stop.packed's criterion for a bed of expected depth `depth`, m (its window in seconds, or in
        bed periods: workbench.measure.packed_window)."""
        return cls(preset.stop.packed, packed_window(preset, depth), preset.dimension)

    @property
    def settling(self) -> bool:
        """The criterion holds samples (the bed has begun to settle)."""
        return bool(self.criterion.samples)

    def restart(self) -> None:
        """Settling is judged afresh from the next row on (the end of an insertion, a pour)."""
        self.criterion.samples.clear()

    def state(self) -> dict:
        return {"samples": self.criterion.samples, "reached": self.criterion.reached,
                "left_out": self.left_out, "left_at_packed": self.left_at_packed}

    def restore(self, s: dict, times: dict) -> None:
        self.criterion.samples = [tuple(x) for x in s["samples"]]
        self.criterion.reached = s["reached"]
        self.time, self.wall = times["packed_time"], times["packed_wall"]
        self.left_out, self.left_at_packed = s.get("left_out"), s.get("left_at_packed")


class Meter:
    """Measurement rows off the engine (Run.measure) and the window they are measured in."""

    def __init__(self, preset, engine, protocol, guard: GuardTally, wall):
        self.p, self.engine, self.protocol, self.guard, self.wall = preset, engine, protocol, guard, wall
        self.rows: list[Row] = []
        self.ek0 = float("nan")     # E_k(0), J
        self.depth = math.nan       # the bed's expected depth, m
        self.window: tuple = ()
        self.window_source = ""
        self.observed: tuple = ()   # the last row's (state, contacts (pairs, forces, points)), as read

    def use_bed(self, bed: Bed, area: np.ndarray) -> None:
        """The expected depth of the bed of grain areas `area` (m^2) and the window before it has
        settled: measure.window, else workbench.bed.auto_window."""
        self.depth = self.protocol.bed_depth(float(np.sum(area)))
        self.window = self.p.measure.window or auto_window(bed, self.depth, self.p.measure.margin)
        self.window_source = "measure.window" if self.p.measure.window else "expected"   # then "measured"

    def measure(self) -> Row:
        """One row of the world now, appended to the time series; SimulationError when the state is
        non-finite or holds more energy than the bed could ever gain."""
        eng, ctl = self.engine, self.engine.ctl
        bed, world = eng.bed, eng.world
        st = world.observe()
        ek_t, ek_r = st["kinetic_energy_trans"], st["kinetic_energy_rot"]
        ek = ek_t + ek_r
        if not math.isfinite(ek) or not np.all(np.isfinite(st["cluster_position"])):
            self.unphysical("non-finite state")
        phi, phi_paper = packing_fraction(bed, st["cluster_position"], st[world.orientation_key], self.window)
        contacts, forces, points = world.contact_forces()
        self.observed = (st, (contacts, forces, points))
        stress = love_stress(contacts, forces, points, bed.topology.element_cluster, st["cluster_position"],
                             self.window, bed.period)
        if math.isnan(self.ek0):
            self.ek0 = ek
        if ek > 2.0 * (self.ek0 + eng.e_budget) + 1e-300:
            self.unphysical(f"kinetic energy {ek:.3g} J exceeds twice all the bed could gain, "
                            f"{self.ek0 + eng.e_budget:.3g} J")
        row = Row(
            t=eng.t, stage=self.protocol.stage, gravity_factor=ctl.gravity_factor,
            dt=ctl.timestep.dt,
            kinetic_energy=ek, kinetic_energy_trans=ek_t, kinetic_energy_rot=ek_r,
            e_star=ek / self.ek0 if self.ek0 > 0 else float("nan"),
            packing_fraction=phi, packing_fraction_paper=phi_paper, void_fraction=1.0 - phi,
            coordination=coordination(contacts, bed.topology.element_cluster, bed.n_clusters),
            max_overlap_ratio=st["max_overlap_ratio"],
            unbalanced_force=unbalanced_force(contacts, forces, bed.topology.element_cluster,
                                              bed.topology.cluster_mass, ctl.gravity_factor * ctl.g0),
            pressure=stress.pressure, deviator=stress.deviator,
            stress_xx=stress.xx, stress_yy=stress.yy, stress_xy=stress.xy,
            restitution=ctl.restitution, young=ctl.young,
            coat_max=float(np.max(ctl.coat)) if len(ctl.coat) else 0.0,
            speed_max=eng.max_speed(st),
            dt_rule=ctl.timestep.dt_rule,
            dt_stability=ctl.dt_stable,
            damping_number=ctl.damping_number,
            contact_steps=world.contact_steps,
            guarded_fraction=self.guard.fractions().get(self.protocol.stage, 0.0),
            steps=eng.steps, wall_s=self.wall(), window_source=self.window_source,
            readings=self.protocol.readings(ctl))   # the protocol's own (compress: the piston's)
        self.rows.append(row)
        return row

    def grain_energies(self) -> np.ndarray:
        """Each grain's kinetic energy at the last row, J (workbench.measure.grain_kinetic_energies)."""
        st, topo = self.observed[0], self.engine.bed.topology
        if self.engine.bed.dim == 3:   # (workbench.measure.grain_kinetic_energies3d)
            return grain_kinetic_energies3d(topo.cluster_mass, topo.cluster_inertia, st["cluster_velocity"],
                                            st["cluster_omega"], st["cluster_orientation"])
        return grain_kinetic_energies(topo.cluster_mass, topo.cluster_inertia, st["cluster_velocity"],
                                      st["cluster_omega"])

    def rattlers(self) -> np.ndarray:
        """The rattlers at the last row (bool (n,), `live_rattlers`: the rule of
        `workbench analyze`, with the gravity acting then and the walls where they stood)."""
        eng = self.engine
        st, contacts = self.observed
        walls = eng.standing_walls() if eng.ctl.moving else eng.bed.walls
        return live_rattlers(eng.bed, st, walls, contacts, self.p.material.friction,
                             eng.ctl.gravity_factor * eng.ctl.g0)

    def measure_window(self, arrays: dict) -> Row:
        """Re-measure the default window on the bed of final.npz's `arrays` (walls and its measured
        free surface, workbench.analysis.default_window) and the last row's packing fractions in
        it; the last row is replaced by the one measured so."""
        if self.engine.bed.dim == 3:
            from . import analysis3d
            try:
                win = analysis3d.default_window(analysis3d.packing_from_final(arrays), self.p.measure.margin)
            except analysis3d.NoWindow:   # no box fits the bed in its hopper's cone: the expected window stays
                return self.rows[-1]
            lo, hi = (np.asarray(win[k], dtype=np.float64) for k in ("lo_m", "hi_m"))
            self.window, orientation = (*lo.tolist(), *(hi - lo).tolist()), arrays["cluster_orientation"]
        else:
            from . import analysis
            win = analysis.default_window(analysis.packing_from_arrays(arrays), self.p.measure.margin)
            self.window, orientation = tuple(win["window"]), arrays["cluster_angle"]
        self.window_source = "measured"
        phi, phi_paper = packing_fraction(self.engine.bed, arrays["cluster_position"], orientation, self.window)
        row = dataclasses.replace(self.rows[-1], packing_fraction=phi, packing_fraction_paper=phi_paper,
                                  void_fraction=1.0 - phi, window_source=self.window_source)
        self.rows[-1] = row
        return row

    def unphysical(self, what: str) -> None:
        """SimulationError: the state became unphysical (`what`), with the time step and its limits."""
        ts, rule = self.engine.ctl.timestep, self.p.timestep
        raise SimulationError(
            f"the simulation became unphysical at t = {self.engine.t:.6g} s ({what}). Time step "
            f"{ts.dt:.4g} s; safe limits: {rule.rayleigh_fraction:g} x Rayleigh time "
            f"{rule.rayleigh_fraction * ts.rayleigh_time:.4g} s, contact time / "
            f"{rule.steps_per_contact:g} = {ts.contact_time / rule.steps_per_contact:.4g} s at v_max "
            f"{ts.v_max:.3g} m/s. Lower timestep.dt (or unset it), or raise timestep.steps_per_contact.")

    def state(self) -> dict:
        return {"rows": [r.columns() for r in self.rows], "ek0": self.ek0}

    def restore(self, s: dict, window: dict) -> None:
        """Rows, E_k(0) and the window from a checkpoint (KeyError naming what it lacks)."""
        self.rows = [Row.from_columns(r, self.protocol.readings_type) for r in s["rows"]]
        self.ek0 = s["ek0"]
        self.window, self.window_source = tuple(window["window"]), window["source"]
