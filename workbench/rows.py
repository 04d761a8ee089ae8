"""The measurement row: what one measurement of a run reads off the world, one frozen record.

The run's measurement compute (workbench.computes) writes one :class:`Row` a measurement;
the packed criterion, the progress line, the summary, the live status and the writers read
its attributes. timeseries.csv's columns are its fields, in order (workbench.rundir writes
`Row.columns()`); a protocol's own readings (the compress protocol's piston) ride along as a
frozen record of their own, :class:`Readings`, flattened after them.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class Readings:
    """A protocol's own columns of a row (a subclass per protocol that has any: its fields are the
    columns, workbench.protocols.compress.PistonReadings)."""


@dataclass(frozen=True)
class Row:
    """One measurement of the run, SI units (timeseries.csv's row)."""
    t: float                       # simulated time, s
    stage: str                     # the protocol's stage label when measured
    gravity_factor: float          # gravity / the preset's g, 1
    dt: float                      # the time step the world takes, s
    kinetic_energy: float          # E_k = translational + rotational, J
    kinetic_energy_trans: float    # J
    kinetic_energy_rot: float      # J
    e_star: float                  # E_k / E_k(0), 1 (nan for a bed that starts at rest)
    packing_fraction: float        # solid fraction phi in the window, exact clipped areas, 1
    packing_fraction_paper: float  # phi counting the grains whose centres lie in the window, 1
    void_fraction: float           # 1 - phi
    coordination: float            # mean contacts per grain, 1
    max_overlap_ratio: float       # largest element overlap / the smaller radius, 1
    unbalanced_force: float        # mean |net force| / mean |contact force|, 1 (workbench.measure)
    pressure: float                # Love-Weber stress in the window: -tr / 2, N/m
    deviator: float                # its deviator, N/m
    stress_xx: float               # N/m, tension positive
    stress_yy: float               # N/m
    stress_xy: float               # N/m
    speed_max: float               # largest surface speed |v| + |omega| x reach, m/s
    restitution: float             # grain-grain COR the world holds, 1
    young: float                   # grains' Young's modulus the world holds, Pa
    coat_max: float                # thickest imaginary coat, m
    dt_rule: float                 # the time-step rule's dt, s
    dt_stability: float            # the measured stability limit, s (inf: not measured yet)
    damping_number: float          # the last chunk's largest dt x sum c/m of one cluster, 1
    contact_steps: int             # contact-steps the world has taken so far
    guarded_fraction: float        # of this stage's contact-steps, those the damping guard changed, 1
    steps: int                     # steps taken so far
    wall_s: float                  # wall-clock seconds so far, s
    window_source: str = "expected"    # the window phi was measured in: "expected" (the expected bed's,
    #   until it settles), "measured" (measured on the settled bed: from the row where the meter
    #   switched) or "measure.window" (the preset's); the last column, older files' keep their places
    readings: Readings | None = None   # the protocol's own (None: it has none)

    def columns(self) -> dict:
        """The row as timeseries.csv's columns, name -> value: the fields in order, then the
        protocol's readings' fields."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "readings"}
        if self.readings is not None:
            out.update(dataclasses.asdict(self.readings))
        return out

    @classmethod
    def from_columns(cls, columns: dict, readings: type[Readings] | None = None) -> Row:
        """The row `columns()` wrote (a checkpoint's), its readings as `readings` where it has
        their columns; KeyError naming a missing column (one with a default, added after older
        checkpoints were written, takes its default)."""
        own = {f.name: columns[f.name] for f in dataclasses.fields(cls)
               if f.name != "readings" and (f.name in columns or f.default is dataclasses.MISSING)}
        held = None
        if readings is not None:
            names = [f.name for f in dataclasses.fields(readings)]
            if all(n in columns for n in names):
                held = readings(**{n: columns[n] for n in names})
        return cls(**own, readings=held)


COLUMNS = [f.name for f in dataclasses.fields(Row) if f.name != "readings"]
