"""Exports of a finished run for the tools people already use: one module per format, one registry.

FORMATS is the one list of format names (the CLI's choices, the preset's
`output.exports` check and the docs all read it). Each writer is a function
`files(final, run_dir) -> [(name, text), ...]` that only formats what it is
given; `export_run` reads the run and writes the files atomically into their
own folder (``RUN/export/FORMAT`` by default). A 3-D run's final packing
(finalnpz.FINAL3D_LAYOUT) goes to the format's 3-D writer (_WRITERS_3D) under
the same name. All quantities are SI (m, s, kg, rad). Exporters only read the
run; they never change it.
"""
from __future__ import annotations

from importlib import import_module
from pathlib import Path

from workbench import schema
from workbench.atomic import write_text

from .final import ExportError, is_3d, load_final, load_final3d, load_packing

# name -> (module of its writer, what it writes)
FORMATS: dict[str, str] = {
    "lammps": "packing.data, packing.rigid and in.packing.lammps, to run the packing on in LAMMPS",
    "vtk": "VTK XML PolyData for ParaView: packing.vtp, clusters.vtp, walls.vtp",
    "csv": "clusters.csv and elements.csv (SI, exact round-trip floats)",
    "lammps-deck": "in.deck.lammps (+ deck.data, deck.rigid): the run's whole protocol for LAMMPS, "
                   "from its initial bed",
    "liggghts": "3-D runs: in.templates.liggghts and clumpK.multisphere, the grain shapes as LIGGGHTS "
                "particle templates",
}
_WRITERS = {"csv": "csvfiles", "vtk": "vtkxml", "lammps": "lammps", "lammps-deck": "deck", "liggghts": "liggghts"}
_WRITERS_3D = {"csv": "csv3d", "vtk": "vtk3d", "lammps": "lammps3d", "liggghts": "liggghts"}
NEEDS_FINAL = {"csv": True, "vtk": True, "lammps": True, "lammps-deck": False,   # the deck needs only the preset
               "liggghts": True}
DIMENSIONS = {"lammps": (2, 3), "vtk": (2, 3), "csv": (2, 3), "lammps-deck": (2,), "liggghts": (3,)}   # runs exported


def check_dimension(fmt: str, dimension: int) -> None:
    """ValueError unless format `fmt` exports a run of `dimension` (a preset's output.exports)."""
    if dimension not in DIMENSIONS[fmt]:
        takes = [name for name, dims in DIMENSIONS.items() if dimension in dims]
        raise ValueError(f"{fmt} exports dimension {' and '.join(map(str, DIMENSIONS[fmt]))} runs only; "
                         f"dimension {dimension}: {', '.join(takes)}")


schema.register_names("output.exports", FORMATS, check_dimension)      # a preset's output.exports names these


def export_run(run_dir: str | Path, fmt: str, out_dir: str | Path | None = None) -> list[Path]:
    """Export the run in ``run_dir`` as ``fmt`` (one of FORMATS); the written paths.

    Files go to ``out_dir`` (default ``run_dir/export/fmt``), created if needed, each
    written atomically; a 3-D packing by the format's 3-D writer. Raises ExportError for an
    unknown format, a missing,
    unreadable or malformed ``final.npz`` (for the formats of the final packing) or
    ``config.resolved.yaml`` (lammps, lammps-deck).
    """
    run_dir = Path(run_dir)
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}: allowed are {', '.join(FORMATS)}")
    out = Path(out_dir) if out_dir is not None else run_dir / "export" / fmt
    final = load_packing(run_dir / "final.npz") if NEEDS_FINAL[fmt] else None
    module = _WRITERS[fmt]
    if final is not None and is_3d(final):     # every format of the final packing has a 3-D writer
        module = _WRITERS_3D[fmt]
    writer = import_module(f".{module}", __name__).files
    return [write_text(out / name, text) for name, text in writer(final, run_dir)]


__all__ = ["FORMATS", "ExportError", "export_run", "load_final", "load_final3d", "load_packing"]
