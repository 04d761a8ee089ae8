"""Writers for a run directory. They only read what they are given; every file is written atomically."""
from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

from . import atomic, finalnpz
from .rows import COLUMNS, Row
from .preset import YAML_DUMPER, Preset, to_tree

if TYPE_CHECKING:   # annotations only: the bed imports the engine (Taichi); the writers need neither
    from .bed import Bed

TIMESERIES_COLUMNS = COLUMNS   # a measurement row's fields, in order (workbench.rows.Row); the last,
#   window_source, names the window each row's phi was measured in (it changes where the meter switches)
PROTOCOL_COLUMNS = ["piston_pressure", "piston_position"]   # after those where the rows carry them (compress)


def write_timeseries(path: Path, rows: list[Row]) -> None:
    """timeseries.csv: one row per measurement, header first (columns TIMESERIES_COLUMNS, then the
    PROTOCOL_COLUMNS the rows' readings carry)."""
    buf = io.StringIO()
    rows = [r.columns() for r in rows]
    columns = TIMESERIES_COLUMNS + [k for k in PROTOCOL_COLUMNS if rows and k in rows[0]]
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    atomic.write_text(path, buf.getvalue())


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.floating, np.integer)):
        return _clean(v.item())
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def write_summary(path: Path, summary: dict) -> None:
    atomic.write_text(path, json.dumps(_clean(summary), indent=2) + "\n")


def resolved_text(preset: Preset) -> str:
    """The preset after defaults and overrides, as YAML (loadable as a preset)."""
    return yaml.dump(to_tree(preset), Dumper=YAML_DUMPER, sort_keys=False)


def write_config(path: Path, preset: Preset) -> None:
    """config.resolved.yaml: the resolved preset, with a one-line header naming its source."""
    header = f"# resolved from {preset.source}: every default filled in, every override applied\n"
    atomic.write_text(path, header + resolved_text(preset))


def config_matches(path: Path, preset: Preset) -> bool:
    """Whether the config.resolved.yaml at `path` (write_config's) holds exactly `preset`, resolved."""
    text = path.read_text()
    return (text.split("\n", 1)[1] if text.startswith("#") else text) == resolved_text(preset)


def final_arrays(bed: Bed, state: dict, t: float, preset: Preset, contacts: tuple | None = None) -> dict:
    """Everything needed to reload the packing, export or analyse it (final.npz's arrays).

    The keys and their order are workbench.finalnpz's layout (WRITTEN_LAYOUT with contacts).
    contacts: (pairs, forces, points) of World.contact_forces(), stored as contact_pairs,
    contact_force and contact_point (finalnpz.CONTACT_LAYOUT).
    """
    if bed.dim == 3:
        return _final_arrays_3d(bed, state, t, preset, contacts)
    topo = bed.topology
    ang = state["cluster_angle"]
    e_cl = topo.element_cluster
    rel = state["element_position"] - state["cluster_position"][e_cl]
    om = state["cluster_omega"][e_cl]
    element_velocity = state["cluster_velocity"][e_cl] + om[:, None] * np.stack([-rel[:, 1], rel[:, 0]], axis=1)
    values = {
        "cluster_position": state["cluster_position"], "cluster_angle": ang,
        "cluster_velocity": state["cluster_velocity"], "cluster_omega": state["cluster_omega"],
        "cluster_mass": topo.cluster_mass, "cluster_inertia": topo.cluster_inertia,
        "cluster_shape": bed.cluster_shape, "cluster_semi_axes": bed.cluster_semi_axes,
        "cluster_area": bed.cluster_area, "cluster_group": bed.cluster_group,
        "cluster_start": topo.cluster_start, "cluster_end": topo.cluster_end,
        "element_position": state["element_position"], "element_radius": topo.element_radius,
        "element_cluster": e_cl, "element_offset": topo.element_offset,
        "element_coat": state["element_coat"], "element_velocity": element_velocity,
        "container": np.array(bed.container, dtype=np.float64), "walls": bed.walls,
        "period": np.float64(bed.period), "t": np.float64(t), "density": np.float64(preset.material.density),
        "mass_model": np.array(preset.material.mass_model), "thickness": np.float64(preset.material.thickness),
    }
    return _in_layout(values, finalnpz.FINAL_LAYOUT | finalnpz.GROUP_LAYOUT | finalnpz.PERIOD_LAYOUT,
                      finalnpz.CONTACT_LAYOUT, contacts)


def _final_arrays_3d(bed, state: dict, t: float, preset: Preset, contacts: tuple | None) -> dict:
    """A 3-D bed's final.npz arrays (finalnpz.WRITTEN3D_LAYOUT; without contacts, FINAL3D_LAYOUT and
    RUN3D_LAYOUT)."""
    topo = bed.topology
    values = {
        "cluster_position": state["cluster_position"], "cluster_orientation": state["cluster_orientation"],
        "cluster_velocity": state["cluster_velocity"], "cluster_omega": state["cluster_omega"],
        "cluster_mass": topo.cluster_mass, "cluster_inertia": topo.cluster_inertia,
        "cluster_start": topo.cluster_start, "cluster_end": topo.cluster_end,
        "element_position": state["element_position"], "element_radius": topo.element_radius,
        "element_cluster": topo.element_cluster, "element_offset": topo.element_offset,
        "element_coat": state["element_coat"], "walls": bed.walls,
        "t": np.float64(t), "density": np.float64(preset.material.density),
        "cluster_shape": bed.cluster_shape, "cluster_semi_axes": bed.cluster_semi_axes,
        "cluster_volume": bed.cluster_volume, "cluster_union_volume": bed.cluster_union_volume,
        "cluster_group": bed.cluster_group, "period": np.asarray(bed.periods, dtype=np.float64),
    }
    return _in_layout(values, finalnpz.FINAL3D_LAYOUT | finalnpz.RUN3D_LAYOUT, finalnpz.CONTACT3D_LAYOUT, contacts)


def _in_layout(values: dict, layout: dict, contact_layout: dict, contacts: tuple | None) -> dict:
    """`values` in the order of `layout`, followed by the contacts (pairs, forces, points) in
    `contact_layout`'s keys, shapes and kinds where they are given."""
    if contacts is not None:
        layout = layout | contact_layout
        for key, value in zip(contact_layout, contacts):
            dtype = np.int64 if key in finalnpz.INTEGER_KEYS else np.float64
            values[key] = np.asarray(value, dtype=dtype).reshape(-1, *contact_layout[key][1:])
    return {key: values[key] for key in layout}


def write_final(path: Path, arrays: dict) -> None:
    atomic.write_npz(path, **arrays)
