"""Reading a run's final packing, ``final.npz``, with every array checked against its layout
(workbench.finalnpz, the one its writer, workbench.rundir, follows); every exporter reads it
through :func:`load_final`.
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from workbench.errors import WorkbenchError
from workbench.finalnpz import (CONTACT_LAYOUT, FINAL_LAYOUT, GROUP_LAYOUT, INTEGER_KEYS, MASS_MODELS,
                                SHAPE_NAMES, STRING_KEYS, WRITTEN_LAYOUT)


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
    _check_shapes(raw, path)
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


def _check_shapes(raw: dict, path: Path) -> None:
    """Raise ExportError unless there is a grain and every array has its FINAL_LAYOUT shape
    and kind (integers for INTEGER_KEYS, a string for mass_model, numbers otherwise)."""
    dims = (("n", "cluster_position"), ("m", "element_position"), ("k", "walls"), ("c", "contact_pairs"))
    sizes = {dim: np.shape(raw[key])[0] if np.ndim(raw[key]) else -1 for dim, key in dims if key in raw}
    if sizes["n"] < 1:
        raise ExportError(f"{path}: the packing holds no grains (cluster_position is empty)")
    layout_of = {**FINAL_LAYOUT, **{k: v for k, v in (GROUP_LAYOUT | CONTACT_LAYOUT).items() if k in raw}}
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
    """Raise ExportError on unknown shape codes or mass model, or broken cluster ranges.

    Elements must be stored cluster by cluster: cluster c owns the half-open range
    [cluster_start[c], cluster_end[c]) and element_cluster names that cluster.
    """
    codes = set(np.unique(final["cluster_shape"]).tolist())
    if not codes <= set(range(len(SHAPE_NAMES))):
        raise ExportError(f"{path}: cluster_shape codes {sorted(codes)}: allowed are "
                          f"0 ({SHAPE_NAMES[0]}) and 1 ({SHAPE_NAMES[1]})")
    if final["mass_model"] not in MASS_MODELS:
        raise ExportError(f"{path}: mass_model = {final['mass_model']!r}: allowed are "
                          f"{', '.join(MASS_MODELS)}")
    start, end = final["cluster_start"], final["cluster_end"]
    counts = end - start
    owners = np.repeat(np.arange(start.size), np.maximum(counts, 0))
    contiguous = start[0] == 0 and np.all(start[1:] == end[:-1])
    if (np.any(counts < 1) or not contiguous
            or not np.array_equal(owners, final["element_cluster"])):
        raise ExportError(f"{path}: cluster_start/cluster_end/element_cluster disagree: "
                          "each cluster must own a non-empty, contiguous element range")


