"""Reading a run's final packing, ``final.npz``, with every array checked against its layout
(workbench.finalnpz, the one its writer, workbench.rundir, follows); every exporter reads it
through :func:`load_final` (2-D), :func:`load_final3d` (3-D) or :func:`load_packing` (either).
"""
from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np

from workbench.errors import WorkbenchError
from workbench.finalnpz import (CONTACT_LAYOUT, FINAL3D_LAYOUT, FINAL_LAYOUT, GROUP_LAYOUT, INTEGER_KEYS,
                                MASS_MODELS, SHAPE_NAMES, STRING_KEYS, WALL3D_COLUMNS, WALL3D_KINDS,
                                WRITTEN_LAYOUT)

UNIT_TOLERANCE = 1e-9     # |1 - |q||, |1 - |u||: a 3-D orientation or wall direction must be a unit vector


class ExportError(WorkbenchError, ValueError):
    """Bad export input: unknown format, or a missing, unreadable or malformed run file.

    A WorkbenchError, so the CLI prints its one-line message and exits 2 without a traceback.
    """



def load_final(path: str | Path) -> dict:
    """Read and check a run's ``final.npz``.

    Returns a dict with every key of finalnpz.FINAL_LAYOUT (and of GROUP_LAYOUT and
    CONTACT_LAYOUT when the run wrote them), in the layout's order: NumPy arrays (SI units; the
    integer keys as int64) and, for the 0-d entries, Python scalars (``t``,
    ``density``, ``thickness`` as float, ``mass_model`` as str).  Raises
    :class:`ExportError` naming the file when it is missing or unreadable, lacks a
    key, or its arrays disagree in shape, shape codes, mass model or cluster ranges.
    """
    path = Path(path)
    raw = _read_npz(path)
    missing = [key for key in FINAL_LAYOUT if key not in raw]
    if missing:
        raise ExportError(f"{path}: missing arrays {', '.join(missing)}")
    contacts = [key for key in CONTACT_LAYOUT if key in raw]
    if contacts and len(contacts) != len(CONTACT_LAYOUT):
        raise ExportError(f"{path}: has {', '.join(contacts)} but not all of {', '.join(CONTACT_LAYOUT)}")
    _check_shapes(raw, path, FINAL_LAYOUT, GROUP_LAYOUT | CONTACT_LAYOUT)
    final = {key: raw[key] for key in WRITTEN_LAYOUT if key in raw}
    for key in INTEGER_KEYS:
        if key in final:
            final[key] = final[key].astype(np.int64)
    for key in ("t", "density", "thickness"):
        final[key] = float(final[key])
    final["mass_model"] = str(final["mass_model"])
    _check_contents(final, path)
    return final


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of the .npz archive at ``path``; ExportError when it is missing or not one."""
    if not path.is_file():
        raise ExportError(f"{path}: no such file: export needs the run's final packing "
                          "(final.npz, written at the end of a run)")
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("a single array, not an .npz archive")
        with data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ExportError(f"{path}: cannot read the run's final packing "
                          f"(a NumPy .npz archive is required): {exc}") from None


def load_final3d(path: str | Path) -> dict:
    """Read and check a 3-D run's ``final.npz`` (finalnpz.FINAL3D_LAYOUT).

    Returns every key of the layout, in its order: NumPy arrays (SI; the integer keys as
    int64), ``t`` and ``density`` as float.  Raises :class:`ExportError` naming the file
    and the first offending grain or wall as load_final does, and where an orientation
    is not a unit quaternion, a wall kind is not one of WALL3D_KINDS' codes, a wall's
    direction is not a unit vector, a cylinder's radius is not positive, or a cone (kind 2, rows of
    9 columns: finalnpz.WALL3D_COLUMNS) has a half angle outside (0, pi/2) or a negative outlet.
    """
    path = Path(path)
    return _checked3d(_read_npz(path), path)


def load_packing(path: str | Path) -> dict:
    """A run's ``final.npz`` in either dimension: load_final3d's dict where the file holds
    cluster_orientation (a 3-D run's), else load_final's."""
    path = Path(path)
    raw = _read_npz(path)
    return _checked3d(raw, path) if is_3d(raw) else load_final(path)


def is_3d(final) -> bool:
    """Whether a final packing (a loaded dict or a raw archive's arrays) is a 3-D run's."""
    return "cluster_orientation" in final


def _checked3d(raw: dict, path: Path) -> dict:
    """The 3-D layout's arrays of ``raw``, checked (load_final3d)."""
    missing = [key for key in FINAL3D_LAYOUT if key not in raw]
    if missing:
        raise ExportError(f"{path}: missing arrays {', '.join(missing)} (a 3-D final packing)")
    columns = np.shape(raw["walls"])[1] if np.ndim(raw["walls"]) == 2 else None
    layout = {**FINAL3D_LAYOUT, "walls": ("k", columns if columns in WALL3D_COLUMNS else WALL3D_COLUMNS[0])}
    _check_shapes(raw, path, layout, {})
    final = {key: raw[key] for key in FINAL3D_LAYOUT}
    for key in INTEGER_KEYS:
        if key in final:
            final[key] = final[key].astype(np.int64)
    for key in ("t", "density"):
        final[key] = float(final[key])
    if "period" in raw:   # a periodic box's (Lx, Ly, Lz), 0 along a walled axis (finalnpz.RUN3D_LAYOUT)
        period = np.asarray(raw["period"], dtype=np.float64)
        if period.shape != (3,) or not np.all(np.isfinite(period) & (period >= 0.0)):
            raise ExportError(f"{path}: period = {period.tolist()}: a 3-D packing's periods are 3 lengths "
                              "(Lx, Ly, Lz) >= 0, m (0: a walled axis)")
        final["period"] = period
    _check_ranges(final, path)
    norm = np.linalg.norm(final["cluster_orientation"], axis=1)
    bad = np.flatnonzero(~(np.abs(norm - 1.0) <= UNIT_TOLERANCE))
    if bad.size:
        raise ExportError(f"{path}: cluster_orientation[{bad[0]}] has norm {norm[bad[0]]:.12g}: an orientation "
                          f"is a unit quaternion (w, x, y, z), |q| = 1 within {UNIT_TOLERANCE:g}")
    walls = final["walls"]
    for i, (kind, *_, ux, uy, uz, radius) in enumerate(walls[:, :8].tolist()):
        if kind not in range(len(WALL3D_KINDS)) or (kind == 2 and walls.shape[1] != WALL3D_COLUMNS[1]):
            raise ExportError(f"{path}: walls[{i}] kind = {kind!r}: allowed are "
                              + ", ".join(f"{code} ({name})" for code, name in enumerate(WALL3D_KINDS)))
        if not abs(math.hypot(ux, uy, uz) - 1.0) <= UNIT_TOLERANCE:
            raise ExportError(f"{path}: walls[{i}] direction ({ux!r}, {uy!r}, {uz!r}) is not a unit vector")
        if kind == 1 and not radius > 0.0:
            raise ExportError(f"{path}: walls[{i}] is a cylinder of radius {radius!r}: it must be > 0")
        if kind == 2 and not (0.0 < walls[i, 8] < 0.5 * math.pi and radius >= 0.0):
            raise ExportError(f"{path}: walls[{i}] is a cone of half angle {walls[i, 8]!r} rad and outlet radius "
                              f"{radius!r} m: allowed 0 < half angle < pi/2, outlet >= 0")
    return final


def _check_shapes(raw: dict, path: Path, layout: dict, optional: dict) -> None:
    """Raise ExportError unless there is a grain and every array has its ``layout`` shape (and the
    arrays of ``optional`` present theirs) and kind (integers for INTEGER_KEYS, a string for
    mass_model, numbers otherwise)."""
    dims = (("n", "cluster_position"), ("m", "element_position"), ("k", "walls"), ("c", "contact_pairs"))
    sizes = {dim: np.shape(raw[key])[0] if np.ndim(raw[key]) else -1 for dim, key in dims if key in raw}
    if sizes["n"] < 1:
        raise ExportError(f"{path}: the packing holds no grains (cluster_position is empty)")
    layout_of = {**layout, **{k: v for k, v in optional.items() if k in raw}}
    for key, layout in layout_of.items():
        expected = tuple(sizes.get(dim, dim) for dim in layout)
        if raw[key].shape != expected:
            raise ExportError(f"{path}: {key} has shape {raw[key].shape}, expected {expected}")
        kind = (np.integer if key in INTEGER_KEYS else np.str_ if key in STRING_KEYS
                else np.number)
        if not np.issubdtype(raw[key].dtype, kind):
            raise ExportError(f"{path}: {key} has dtype {raw[key].dtype}, expected "
                              f"{kind.__name__}")


def _check_contents(final: dict, path: Path) -> None:
    """Raise ExportError on unknown shape codes or mass model, or broken cluster ranges."""
    codes = set(np.unique(final["cluster_shape"]).tolist())
    if not codes <= set(range(len(SHAPE_NAMES))):
        raise ExportError(f"{path}: cluster_shape codes {sorted(codes)}: allowed are "
                          f"0 ({SHAPE_NAMES[0]}) and 1 ({SHAPE_NAMES[1]})")
    if final["mass_model"] not in MASS_MODELS:
        raise ExportError(f"{path}: mass_model = {final['mass_model']!r}: allowed are "
                          f"{', '.join(MASS_MODELS)}")
    _check_ranges(final, path)


def _check_ranges(final: dict, path: Path) -> None:
    """Raise ExportError unless elements are stored cluster by cluster: cluster c owns the
    half-open range [cluster_start[c], cluster_end[c]) and element_cluster names that cluster."""
    start, end = final["cluster_start"], final["cluster_end"]
    counts = end - start
    owners = np.repeat(np.arange(start.size), np.maximum(counts, 0))
    contiguous = start[0] == 0 and np.all(start[1:] == end[:-1])
    if (np.any(counts < 1) or not contiguous
            or not np.array_equal(owners, final["element_cluster"])):
        raise ExportError(f"{path}: cluster_start/cluster_end/element_cluster disagree: "
                          "each cluster must own a non-empty, contiguous element range")


