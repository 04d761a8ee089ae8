"""The run's writers: frames, checkpoints, the progress line and the summary.

They only read what the run hands them (workbench.snapshot.Snapshot, workbench.rows.Row, the
run's public parts); when each writes is a trigger's to say (workbench.triggers). The run
directory's file formats are workbench.rundir's.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

from . import atomic
from .bed import size_reports
from .errors import WorkbenchError
from .measure import stress_summary
from .rows import Row


class FrameWriter:
    """frames/frame_NNNNNN.png, one a snapshot, numbered from 0 (`index`: the next frame's)."""

    def __init__(self, renderer, folder: Path):
        self.renderer, self.folder = renderer, folder
        self.index = 0
        self.started = False

    def write(self, snapshot) -> None:
        if not self.started:        # a fresh run's first frame: the folder's older frames go
            self.start(self.index)
        self.renderer.save(snapshot, self.folder / f"frame_{self.index:06d}.png")
        self.index += 1

    def start(self, index: int = 0) -> None:
        """The next frame is number `index`; the folder's frames from there on, another run's or
        the interrupted part of this one's, are removed, so that the movie is this run's alone."""
        self.index, self.started = index, True
        if self.renderer is None or self.folder is None or not self.folder.is_dir():
            return
        from .movie import FRAME_GLOB
        for f in self.folder.glob(FRAME_GLOB):
            if int(f.stem.split("_")[1]) >= index:
                f.unlink()

    def resume_at(self, index: int) -> None:
        """The next frame is number `index` (a checkpoint's)."""
        self.start(index)


def progress_line(row: Row, kind: str, max_time: float, steps: int, wall: float) -> str:
    """The progress line for `row` of a `kind` protocol's run of max_time s, after `steps` steps in `wall` s."""
    rate = steps / wall if wall > 0 else 0.0
    frac = row.t / max_time
    eta = f"ETA <= {max(0.0, wall * (1 - frac) / frac):.0f} s" if frac > 0 else "ETA -"   # the last row lies past max_time
    # E* = E_k / E_k(0) is undefined for a bed that starts at rest: then E_k itself
    energy = (f"E* = {row.e_star:.3g}" if math.isfinite(row.e_star) else
              f"E* = -  E_k = {row.kinetic_energy:.3g} J")
    return (f"[{kind} {row.stage}] t = {row.t:.4g}/{max_time:g} s  "
            f"{energy}  phi = {row.packing_fraction:.4f}  "
            f"{rate:.0f} steps/s  {eta}")


class CheckpointWriter:
    """checkpoint.npz: the run's meta (JSON) and the engine's arrays, written atomically."""

    def __init__(self, path: Path):
        self.path = path

    def write(self, meta: dict, arrays: dict) -> None:
        atomic.write_npz(self.path, meta=np.array(json.dumps(meta)), **arrays)

    def read(self) -> tuple[dict, dict]:
        """(meta, arrays) of the checkpoint; WorkbenchError naming it when there is none or it cannot be read."""
        try:
            data = dict(np.load(self.path, allow_pickle=False))
            meta = json.loads(str(data.pop("meta")))
        except FileNotFoundError:
            raise WorkbenchError(f"--resume: no checkpoint at {self.path}; run without --resume to start "
                                 "afresh") from None
        except (OSError, ValueError, KeyError) as exc:
            raise WorkbenchError(f"--resume: the checkpoint {self.path} cannot be read ({exc})") from None
        return meta, data


def summary_of(run) -> dict:
    """summary.json's document for the run as it stands (workbench.run.Run's public parts)."""
    p, bed, world, ctl, meter = run.p, run.bed, run.world, run.ctl, run.meter
    rows = meter.rows
    last = rows[-1] if rows else None

    def of(name: str):   # the last row's value (None before the first measurement)
        return getattr(last, name) if last is not None else None
    wall = run.wall()
    if bed.dim == 3:
        shapes = [{"group": i, "kind": s.kind, "semi_axes": list(s.axes), "elements": s.n_elements,
                   "volume_model": s.shape_model, "union_volume_over_target": s.union_volume / s.target_volume}
                  for i, s in enumerate(bed.shapes)]
        stress = ({"pressure": last.pressure, "deviator": last.deviator, "units": "Pa",
                   "convention": "tension positive; pressure = -tr / 3; deviator = (sigma_1 - sigma_3) / 2"}
                  if last is not None else None)
    else:
        shapes = [{"group": i, "kind": s.kind, "semi_axes": [s.a, s.b], "elements": s.n_elements,
                   "area_model": s.shape_model, "mass_model": s.mass_model,
                   "union_area_over_target": s.union_area / s.target_area}
                  for i, s in enumerate(bed.shapes)]
        stress = stress_summary(last.columns() if last is not None else {})
    return {
        "preset": p.name, "preset_file": p.source, "protocol": p.protocol.kind,
        "dimension": bed.dim, "n_clusters": bed.n_clusters, "n_elements": bed.n_elements,
        "steps": run.engine.steps, "sim_time_s": run.engine.t, "wall_time_s": wall,
        "cpu_time_s": time.process_time(),
        "packed": run.settled.time is not None,
        "time_to_packed_s": run.settled.time, "wall_to_packed_s": run.settled.wall,
        "packing_fraction": of("packing_fraction"),
        "packing_fraction_paper": of("packing_fraction_paper"),
        "void_fraction": of("void_fraction"),
        "fraction_note": "packing_fraction is the solid fraction phi (the paper's 'void fraction' alpha); "
                         "void_fraction is 1 - phi",
        "max_overlap_ratio": of("max_overlap_ratio"), "coordination": of("coordination"),
        "unbalanced_force": of("unbalanced_force"),
        "stress": stress,
        "kinetic_energy": of("kinetic_energy"), "e_star": of("e_star"),
        "reference_energy": run.e_ref, "window": list(meter.window), "window_source": meter.window_source,
        "bed_depth": meter.depth,
        "shapes": shapes, "size_distributions": size_reports(p, bed),
        "timestep": ctl.timestep.to_dict(), "warnings": ctl.warnings + run.feed.warnings,
        "release_time_s": run.protocol.release_time, "stage_times_s": run.protocol.stage_times(),
        "element_steps_per_s": bed.n_elements * run.engine.steps / wall if wall > 0 else None,
        "neighbour_rebuilds": world.rebuilds, "precision": p.precision, "arch": run.arch,
        "stepping": world.stepping, "threads": world.threads,
        "thread_aborts": world.thread_aborts,
        "contact_steps": world.contact_steps,
        "guarded_contact_steps": world.guarded_contact_steps,
        "guarded_fraction_by_stage": run.guard.fractions(),
        **run.protocol.summary(last),
        "rain": run.rain.report() if run.rain is not None else None,
        **run.settled.summary(),   # stop.packed.rattlers: exclude's energy left out
    }

