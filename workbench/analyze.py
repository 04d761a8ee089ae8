"""`workbench analyze RUN_DIR`: the analysis of a run folder (workbench.analysis), written into it.

For a finished run (its final.npz) or, failing that, its checkpoint.npz:
- analysis.json: everything `analysis.analyse` measures, with units in the key names
  (per-contact arrays left out), the area model, what was left out and why, and timings;
- profiles.csv: every profile in one long table, columns
  profile, x, x_lo, x_hi, x_unit, value, value_unit, count; the profiles are
  phi_height (phi against height, window x-range), phi_wall_left / phi_wall_right
  (phi against distance from the wall), S_height (nematic order against height),
  orientation_histogram (grains per angle bin), coordination_bed / coordination_window
  (fraction of grains with z contacts), contact_normal_angles (density of the window's contact
  normals' angles), force_distribution (P(f/<f>)),
  overlap_measured / overlap_expected / overlap_max / overlap_curve / overlap_curve_paper
  (delta/r against depth below the free surface), rdf (g(r) against r, count: the
  reference pairs in the bin);
- size_distributions in analysis.json and analysis_sizes.png, where a grain group asked for a
  size or aspect distribution: the realised values against the asked CDF, the largest gap
  (Kolmogorov-Smirnov D) and the bound n stratified draws keep (workbench.distributions);
- analysis_*.png: labelled plots of the same (unless plots are off: `--no-plots`; the
  plots take most of a run's analysis time);
and returns the result with a short text table. The window read: the one asked (`--window`), else
the run's own measure.window (its config.resolved.yaml), else the default rule (its fallback inside
the container); analysis.json's window says which (source: asked, run, default, fallback) and why.
A 3-D run's final.npz (finalnpz.FINAL3D_LAYOUT,
read by exports.final.load_packing) is analysed by workbench.analysis3d into the same files:
its profiles phi_height, phi_wall (distance to the nearest side plane, a cylinder's mantle or, in a
hopper, the nearer of its cone and mantle; count: the quadrature's points), coordination_window,
cos_vertical_density (|cos| of the major axes to z), q6_histogram, qbar6_histogram and rdf; its
plots by plots.plot_analysis3d. `analyze_all` does it for every run folder under a compare or
batch folder; a run whose file cannot be read is one line (naming the file and what is wrong)
and the others are analysed all the same.
"""
from __future__ import annotations

import csv
import io
import json
import math
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np

from . import analysis as A
from . import analysis3d as A3
from . import atomic, distributions, finalnpz, preset, rundir
from .errors import WorkbenchError
from .exports.final import is_3d, load_packing
from .plots import (_figure, _grid, _no_data, _save, bin_centres, plot_analysis3d, plot_size_distributions,
                    rdf_figure)

FILES = ("analysis.json", "profiles.csv")


# ------------------------------------------------------------------ loading
def load_arrays(run_dir: str | Path) -> tuple[dict, str]:
    """The packing's arrays of a run folder, and which file they came from.

    final.npz when the run finished; else checkpoint.npz, rebuilt into final.npz's
    arrays with the run's preset (config.resolved.yaml). WorkbenchError (one line,
    naming the path) when neither is there or readable.
    """
    run_dir = Path(run_dir)
    final = run_dir / "final.npz"
    if final.exists():
        return read_npz(final, "a run's final.npz"), "final.npz"
    if (run_dir / "checkpoint.npz").exists():
        return _checkpoint_arrays(run_dir), "checkpoint.npz"
    raise WorkbenchError(f"{final}: no such file (the folder holds no finished run, nor a checkpoint.npz)")


def read_npz(path: Path, what: str, keys: tuple | None = None) -> dict:
    """Every array of an .npz file (or those named in `keys`), read in full; WorkbenchError, one line
    naming the file and what is wrong, for an empty, cut-short or corrupt file (a bad zip, a failed
    CRC-32, a damaged array header) or a missing key."""
    try:
        if path.stat().st_size == 0:
            raise WorkbenchError(f"{path}: cannot be read as {what}: the file is empty (0 bytes)")
        with np.load(path, allow_pickle=False) as f:
            missing = [k for k in (keys or ()) if k not in f.files]
            if missing:
                raise WorkbenchError(f"{path}: cannot be read as {what}: it lacks {', '.join(missing)}")
            return {k: f[k] for k in (keys or f.files)}
    except WorkbenchError:
        raise
    except EOFError:
        raise WorkbenchError(f"{path}: cannot be read as {what}: the file ends early (cut short)") from None
    except zipfile.BadZipFile as exc:
        why = "an array's CRC-32 check failed (the file is corrupt)" if "CRC" in str(exc) \
            else "it is not a complete zip archive (cut short or not an .npz)"
        raise WorkbenchError(f"{path}: cannot be read as {what}: {why} ({exc})") from None
    except NotImplementedError as exc:       # zipfile: a compression method it does not know (a damaged directory)
        raise WorkbenchError(f"{path}: cannot be read as {what}: its zip directory is damaged ({exc})") from None
    except (OSError, ValueError, RuntimeError, zlib.error, KeyError) as exc:
        raise WorkbenchError(f"{path}: cannot be read as {what} ({exc.__class__.__name__}: {exc})") from None


def _checkpoint_arrays(run_dir: Path) -> dict:
    """final.npz's arrays from a checkpoint: the state it holds on the bed its preset builds."""
    from .bed import build_bed, element_positions   # starts nothing, but imports the engine (Taichi): checkpoints only

    path = run_dir / "checkpoint.npz"
    p = _preset(run_dir)
    if p is None:
        raise WorkbenchError(f"{path}: a checkpoint needs its run's config.resolved.yaml beside it")
    if p.dimension == 3:
        raise WorkbenchError(f"{path}: a 3-D run is analysed from its final.npz, written when the run finishes "
                             "(its checkpoint is not rebuilt into one)")
    data = read_npz(path, "a checkpoint", ("world_x", "world_theta", "world_v", "world_omega", "coat", "meta"))
    try:
        meta = json.loads(str(data.pop("meta")))
        float(meta["run"]["t"])
    except (ValueError, KeyError, TypeError) as exc:
        raise WorkbenchError(f"{path}: cannot be read as a checkpoint: its meta record is damaged "
                             f"({exc.__class__.__name__}: {exc})") from None
    bed = build_bed(p)
    if meta.get("rain"):   # a rain run's: the grains inserted by then (workbench.insertion)
        from .insertion import live_part
        bed = live_part(bed, min(len(data["world_x"]), bed.n_clusters), data["world_x"], data["world_theta"])
    if len(data["world_x"]) != bed.n_clusters or len(data["coat"]) != bed.n_elements:
        raise WorkbenchError(f"{path}: its state does not fit the bed of {run_dir / 'config.resolved.yaml'}")
    x, th = data["world_x"].astype(np.float64), data["world_theta"].astype(np.float64)
    state = {"cluster_position": x, "cluster_angle": th, "cluster_velocity": data["world_v"].astype(np.float64),
             "cluster_omega": data["world_omega"].astype(np.float64),
             "element_position": element_positions(bed.topology, x, th),
             "element_coat": data["coat"].astype(np.float64)}
    arrays = rundir.final_arrays(bed, state, float(meta["run"]["t"]), p)
    arrays["_controls"] = meta.get("controls", {})
    return arrays


def _preset(run_dir: Path):
    cfg = run_dir / "config.resolved.yaml"
    return preset.load(cfg) if cfg.exists() else None


def _last_row(run_dir: Path) -> dict:
    """The last row of timeseries.csv (young, gravity_factor at the end), {} when there is none."""
    path = run_dir / "timeseries.csv"
    if not path.exists():
        return {}
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return rows[-1] if rows else {}


def size_samples(run_dir: str | Path, arrays: dict) -> list[dict] | None:
    """workbench.distributions.group_samples of the packing's grains against what its preset
    (config.resolved.yaml) asked; None without a config or a group layout that fits it."""
    p = _preset(Path(run_dir))
    (group_key,) = finalnpz.GROUP_LAYOUT
    group = arrays.get(group_key)
    if p is None or group is None or (len(group) and int(np.max(group)) >= len(p.grains)):
        return None
    return distributions.group_samples(p.grains, p.material.mass_model, np.asarray(group),
                                       np.asarray(arrays["cluster_semi_axes"], dtype=np.float64),
                                       np.asarray(arrays["cluster_mass"], dtype=np.float64)
                                       if "cluster_mass" in arrays else None)


def bed_material(run_dir: str | Path, arrays: dict | None = None) -> tuple[A.BedMaterial | None, float | None, str]:
    """(material, friction, where from) of a run folder, from its config.resolved.yaml (workbench.preset).

    Young's modulus and the gravity factor are the ones the run ended with (the last
    row of timeseries.csv, or a checkpoint's controls): a protocol that softens Y
    or exaggerates g must be measured against what it used. None without a config.
    """
    run_dir = Path(run_dir)
    p = _preset(run_dir)
    if p is None:
        return None, None, "no config.resolved.yaml: material unknown"
    m, w = p.material, p.container.material
    controls = (arrays or {}).get("_controls") or {}
    last = _last_row(run_dir)
    young, factor, src = m.young, 1.0, "config.resolved.yaml"
    for source, row in (("checkpoint controls", controls), ("timeseries.csv (last row)", last)):
        try:
            young, factor = float(row["young"]), float(row["gravity_factor"])
            src = f"config.resolved.yaml; Y and gravity factor from {source}"
            break
        except (KeyError, TypeError, ValueError):
            continue
    g0 = np.asarray(p.gravity, dtype=np.float64).reshape(2)
    size = float(np.hypot(*g0))
    direction = tuple(float(v) for v in g0 / size) if size > 0 else (0.0, -1.0)
    wall_young = w.young if w.young is not None else young
    wall_poisson = w.poisson if w.poisson is not None else m.poisson
    return A.BedMaterial(young, m.poisson, m.density, size * factor, wall_young, wall_poisson, direction), m.friction, src


# ------------------------------------------------------------------ the report
def analyze_run(run_dir: str | Path, margin: float = A.DEFAULT_MARGIN, bin_size: float | None = None,
                plots: bool = True, rdf_bin: float | None = None, rdf_max: float | None = None,
                window: tuple | None = None) -> dict:
    """Analyse one run folder; write analysis.json, profiles.csv and (unless `plots` is off) the plots into it.

    margin: default-window margin in grain sizes; bin_size: height bins, m
    (default one grain size); rdf_bin, rdf_max: g(r)'s bin width and range in
    grain sizes (default A.RDF_BIN, A.RDF_MAX); window: the window to measure,
    (x0, y0, w, h) in 2-D, (x0, y0, z0, w, d, h) in 3-D, m (`--window`); unset,
    the run's own measure.window (`run_window`), else the default rule. Returns the
    analysis (analysis.json's content) with "table" (a short text table) and "files"
    (the paths written); its window's "source" and "why" say which window and why.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise WorkbenchError(f"{run_dir}: no such run folder")
    _check_options(margin, bin_size, rdf_bin, rdf_max)
    t0 = time.perf_counter()
    arrays, source = load_arrays(run_dir)
    asked = _window_choice(run_dir, window, 3 if is_3d(arrays) else 2)
    if is_3d(arrays):
        return _analyze_run3d(run_dir, source, arrays, margin, bin_size, plots, rdf_bin, rdf_max, t0, asked)
    material, friction, material_source = bed_material(run_dir, arrays)
    t1 = time.perf_counter()
    try:
        packing = A.packing_from_arrays(arrays)
        d = A.grain_size(packing)
        result = A.analyse(packing, material, margin=margin, bin_size=bin_size, friction=friction,
                           rdf_bin=None if rdf_bin is None else rdf_bin * d,
                           rdf_max=None if rdf_max is None else rdf_max * d,
                           window=None if asked is None else A.given_window(packing, *asked, margin, bin_size))
    except ValueError as exc:
        raise WorkbenchError(f"{run_dir / source}: {exc}") from None
    t2 = time.perf_counter()
    w = result["window"]
    w.setdefault("source", "fallback" if w["fallback"] else "default")
    w.setdefault("why", w["note"])
    result["scalars"]["window_source"] = w["source"]
    result = {"run_dir": str(run_dir), "source": source, "t_s": float(arrays.get("t", math.nan)),
              "material_source": material_source} | result
    samples = size_samples(run_dir, arrays)
    result["size_distributions"] = distributions.group_reports(samples) if samples else None
    csv_text = profiles_csv(result)
    files = [atomic.write_text(run_dir / "profiles.csv", csv_text)]
    if plots:
        files += plot_analysis(result, run_dir)
        sizes = plot_size_distributions(samples or [], run_dir / "analysis_sizes.png")
        files += [sizes] if sizes is not None else []
    t3 = time.perf_counter()
    result["timing_s"] = {"load": t1 - t0, "analysis": t2 - t1, "write_and_plot": t3 - t2}
    result["files"] = [str(f) for f in [run_dir / "analysis.json", *files]]
    rundir.write_summary(run_dir / "analysis.json", _jsonable(result))
    table = format_table(result)
    return result | {"table": table}


def _analyze_run3d(run_dir: Path, source: str, arrays: dict, margin, bin_size, plots, rdf_bin, rdf_max,
                   t0, asked: tuple | None = None) -> dict:
    """`analyze_run` of a 3-D run's final.npz (workbench.analysis3d): analysis.json, profiles.csv, plots."""
    path = run_dir / source
    final = load_packing(path)     # FINAL3D_LAYOUT, checked
    t1 = time.perf_counter()
    try:
        final |= A3.optional_arrays(arrays, final)   # the run's RUN3D and CONTACT3D arrays, checked
        packing = A3.packing_from_final(final)
        d = packing.size
        p = _preset(run_dir)   # the run's friction (the rattlers' threshold), where its config is there
        win = None if asked is None else A3.given_window(packing, asked[0], asked[1], asked[2], margin, bin_size)
        result = A3.analyse(packing, margin=margin, bin_size=bin_size,
                            rdf_bin=None if rdf_bin is None else rdf_bin * d,
                            rdf_max=None if rdf_max is None else rdf_max * d,
                            friction=p.material.friction if p is not None else None, window=win)
    except ValueError as exc:
        raise WorkbenchError(f"{path}: {exc}") from None
    t2 = time.perf_counter()
    result = {"run_dir": str(run_dir), "source": source, "t_s": float(final["t"])} | result
    rows = [row for profile in A3.profiles(result) for row in _rows(*profile)]
    files = [atomic.write_text(run_dir / "profiles.csv", _csv_text(rows))]
    if plots:
        files += plot_analysis3d(result, run_dir)
    t3 = time.perf_counter()
    result["timing_s"] = {"load": t1 - t0, "analysis": t2 - t1, "write_and_plot": t3 - t2}
    result["files"] = [str(f) for f in [run_dir / "analysis.json", *files]]
    rundir.write_summary(run_dir / "analysis.json", _jsonable(result))
    return result | {"table": A3.format_table(result)}


WINDOW_KEYS = {2: "x0 y0 w h", 3: "x0 y0 z0 w d h"}   # --window's numbers, m, by dimension


def run_window(run_dir: Path) -> tuple | None:
    """The run's own measurement window, the measure.window its preset set (config.resolved.yaml,
    which every run folder keeps), or None: none set, or no config (then the default rule)."""
    p = _preset(run_dir)
    return None if p is None or p.measure.window is None else tuple(float(v) for v in p.measure.window)


def _window_choice(run_dir: Path, window, dim: int) -> tuple | None:
    """(box, source, why) of the window to measure -- `window` asked (--window), else the run's
    (`run_window`) -- or None for the default rule; WorkbenchError naming --window for a box that
    is not `dim`'s numbers with positive sizes."""
    if window is not None:
        box = tuple(float(v) for v in window)
        n = 2 * dim
        if len(box) != n:
            raise WorkbenchError(f"--window {' '.join(f'{v:g}' for v in box)}: a {dim}-D run takes {n} numbers, "
                                 f"{WINDOW_KEYS[dim]} (m)")
        if not (all(math.isfinite(v) for v in box) and all(v > 0 for v in box[dim:])):
            raise WorkbenchError(f"--window {' '.join(f'{v:g}' for v in box)}: {WINDOW_KEYS[dim]} (m) must be "
                                 f"finite, the sizes {WINDOW_KEYS[dim].split(maxsplit=dim)[-1]} > 0")
        return box, "asked", "the window asked (--window)"
    box = run_window(run_dir)
    if box is not None and len(box) == 2 * dim:
        return box, "run", A.RUN_WINDOW_WHY
    return None


def _check_options(margin, bin_size, rdf_bin, rdf_max) -> None:
    """WorkbenchError naming the option, its value and what is allowed."""
    if not (math.isfinite(margin) and margin >= 0):
        raise WorkbenchError(f"--margin {margin:g}: must be a number of grain sizes >= 0")
    if bin_size is not None and not (math.isfinite(bin_size) and bin_size > 0):
        raise WorkbenchError(f"--bin-size {bin_size:g}: must be a positive length in m")
    for flag, v in (("--rdf-bin", rdf_bin), ("--rdf-max", rdf_max)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise WorkbenchError(f"{flag} {v:g}: must be a positive number of grain sizes")
    b = A.RDF_BIN if rdf_bin is None else rdf_bin
    m = A.RDF_MAX if rdf_max is None else rdf_max
    if not b < m:
        raise WorkbenchError(f"--rdf-bin {b:g} with --rdf-max {m:g}: the bin must be narrower than the range")


def analyze_all(folder: str | Path, **kw) -> dict:
    """`analyze_run` on every folder under `folder` (itself included) holding a final.npz or a checkpoint.npz.

    A run that cannot be analysed (an unreadable or inconsistent file) does not stop the
    others: its one-line message (naming the file) goes into "failed". Returns {"runs":
    [each result], "failed": [messages], "table": one table of the scalars, a row per run
    analysed}.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise WorkbenchError(f"{folder}: no such folder")
    _check_options(kw.get("margin", A.DEFAULT_MARGIN), kw.get("bin_size"), kw.get("rdf_bin"), kw.get("rdf_max"))
    found = sorted({f.parent for name in ("final.npz", "checkpoint.npz") for f in folder.rglob(name)})
    if not found:
        raise WorkbenchError(f"{folder}: no run folder (one holding final.npz or checkpoint.npz) under it")
    runs, dirs, failed = [], [], []
    for d in found:
        try:
            runs.append(analyze_run(d, **kw))
            dirs.append(d)
        except WorkbenchError as exc:
            failed.append(str(exc))
    head = f"{'run':<40} {'phi_bulk':>16} {'S':>6} {'z':>5} {'z_m':>5} {'ratt':>5} {'aniso':>12}"
    lines = [head]
    for d, r in zip(dirs, runs):
        s = r["scalars"]
        name = str(d.relative_to(folder)) if d != folder else "."
        lines.append(f"{name[-40:]:<40} {_pm(s['phi_bulk'], s['phi_bulk_se']):>16} {_f(s['nematic_order'], 3):>6} "
                     f"{_f(s['coordination'], 2):>5} {_f(s['z_mechanical'], 2):>5} "
                     f"{_f(s['rattler_fraction'], 2):>5} {_pm(s['fabric_anisotropy'], s['fabric_anisotropy_se'], 3):>12}")
    return {"runs": runs, "failed": failed, "table": "\n".join(lines)}


def _f(v, digits: int) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def _pm(v, se, digits: int = 4) -> str:
    return f"{_f(v, digits)} +- {_f(se, digits)}" if se is not None else _f(v, digits)


def format_table(result: dict) -> str:
    """A short text table of one analysis."""
    s, w = result["scalars"], result["window"]
    x0, y0, ww, hh = w["window"]
    c = result["contacts"]
    lines = [f"{result['run_dir']} ({result['source']}, {result['n_grains']} grains, areas: {result['area_model']})",
             f"  window     [{x0:.4g}, {y0:.4g}, {ww:.4g}, {hh:.4g}] m, "
             + (f"{w['source']}: {w['why']}" if w.get("source") in ("asked", "run")
                else f"{w['margin_grains']:g} grain sizes clear" + (" (fallback)" if w["fallback"] else "")),
             f"  phi bulk   {_pm(s['phi_bulk'], s['phi_bulk_se'])} over {s['phi_bulk_bins']} height bins"
             + (f"; the outlines' union {_f(w['phi_union'], 4)}" if w.get("phi_union") is not None
                and w["phi_union"] != s["phi_bulk"] else ""),
             f"  S          {_f(s['nematic_order'], 3)} (director {_f(s['nematic_director_deg'], 1)} deg)",
             f"  z          {_f(s['coordination'], 3)}  z_m {_f(s['z_mechanical'], 3)} (window); "
             f"2 N_c / N {_f(c['z_maxwell_bed'], 3)} (bed's non-rattlers, wall contacts counted)",
             f"  rattlers   {_f(s['rattler_fraction'], 3)} of the window, {_f(c['rattler_fraction_bed'], 3)} of the bed "
             f"(< {c['rattler_contacts']} load-bearing contacts"
             + ("; gravity counts as one where they bear the weight)" if c["gravity_loaded"] else "; no gravity)"),
             f"  fabric     anisotropy {_pm(s['fabric_anisotropy'], s['fabric_anisotropy_se'], 3)} "
             f"(standard error over the window's grains; {c['fabric_window']['n']} {c['source']} contact ends"
             + ("" if c["forces_available"] else ", no forces stored")
             + f", isotropic normals would read {_f(c['fabric_window']['isotropic_expectation'], 3)})"]
    for i, group in enumerate(result.get("size_distributions") or []):
        for q, r in (group or {}).items():
            bound = "" if r["gap_bound"] is None else f" (bound {r['gap_bound']:.4f})"
            lines.append(f"  {'group ' + str(i) + ' ' + q:<10} {r['asked']['distribution']} by {r['asked'].get('by', 'number')}: "
                         f"mean {r['mean']:.4g} (asked {r['asked_mean']:.4g}), CDF gap D {r['cdf_gap_number']:.4f}"
                         f"{bound} by number" + ("" if r["cdf_gap_mass"] is None else f", {r['cdf_gap_mass']:.4f} by mass"))
    o = result.get("overlaps")
    if o:
        lines.append(f"  overlaps   measured / Eq. (6)-(7) expected {_f(o['overall_measured_over_expected'], 3)}, "
                     f"largest delta/r {_f(o['max_overlap_ratio'], 4)} (Y = {o['young_Pa']:.3g} Pa)")
    rdf = result.get("rdf")
    if rdf:
        d = result["grain_size_m"]
        peaks = rdf["peaks"]
        if peaks:
            lines.append(f"  g(r)       first peak {peaks[0]['g']:.2f} at r = {peaks[0]['r_m'] / d:.3f} d "
                         f"({peaks[0]['neighbours']:.2f} neighbours); peaks at "
                         + ", ".join(f"{pk['r_m'] / d:.3f}" for pk in peaks[:5]) + " d "
                         f"(mean pair distance in each; bins {rdf['bin_m'] / d:.3g} d)")
        else:
            lines.append(f"  g(r)       no peak 3 standard errors above 1 up to {rdf['r_max_m'] / d:.3g} d")
    return "\n".join(lines)


def _jsonable(v):
    """Arrays to lists (analysis.json), per-contact and per-grain arrays left out."""
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items() if k not in ("per_contact", "rattler_mask")}
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


# ------------------------------------------------------------------ profiles.csv
PROFILE_COLUMNS = ("profile", "x", "x_lo", "x_hi", "x_unit", "value", "value_unit", "count")


def _rows(name, edges, values, x_unit, value_unit, counts=None):
    edges, values = np.asarray(edges, dtype=float), np.asarray(values, dtype=float)
    for k, v in enumerate(values):
        yield {"profile": name, "x": 0.5 * (edges[k] + edges[k + 1]), "x_lo": edges[k], "x_hi": edges[k + 1],
               "x_unit": x_unit, "value": v, "value_unit": value_unit,
               "count": "" if counts is None else int(counts[k])}


def profiles_csv(result: dict) -> str:
    """Every profile of an analysis as one long CSV table (columns PROFILE_COLUMNS)."""
    rows = []
    hp = result["height_profile"]
    rows += _rows("phi_height", hp["edges_m"], hp["phi"], "m (height)", "1 (packing fraction)")
    for side, wp in result["wall_profiles"].items():
        rows += _rows(f"phi_wall_{side}", wp["distance_edges_m"], wp["phi"], "m (distance from the wall)",
                      "1 (packing fraction)")
    o = result["orientation"]
    if o:
        rows += _rows("S_height", o["S_height_edges_m"], o["S_height"], "m (height)", "1 (nematic order S)",
                      o["S_height_counts"])
        rows += _rows("orientation_histogram", o["histogram_edges_deg"], o["histogram_counts"],
                      "deg (major axis from +x)", "grains", o["histogram_counts"])
    c = result["contacts"]
    for where in ("bed", "window"):
        dist = np.asarray(c[f"coordination_distribution_{where}"])
        rows += _rows(f"coordination_{where}", np.arange(len(dist) + 1) - 0.5, dist, "contacts (z)",
                      "1 (fraction of grains)")
    fab = c["fabric_window"]
    rows += _rows("contact_normal_angles", fab["angle_edges_deg"], fab["angle_density"], "deg (normal from +x)",
                  "1/rad (probability density)")
    fd = c.get("force_distribution")
    if fd:
        rows += _rows("force_distribution", fd["edges"], fd["density"], "1 (f / <f>)", "1 (probability density)")
    ov = result.get("overlaps")
    if ov:
        for key, name in (("measured_mean", "overlap_measured"), ("expected_mean", "overlap_expected"),
                          ("measured_max", "overlap_max"), ("curve", "overlap_curve"),
                          ("curve_paper", "overlap_curve_paper")):
            rows += _rows(name, ov["depth_edges_m"], ov[key], "m (depth below the free surface)",
                          "1 (delta / r)", ov["count"])
    if result.get("rdf"):
        rows += _rows("rdf", result["rdf"]["edges_m"], result["rdf"]["g"], "m (r)", "1 (g(r))",
                      result["rdf"]["counts"])
    return _csv_text(rows)


def _csv_text(rows) -> str:
    """Rows of PROFILE_COLUMNS as CSV text (floats by repr: read back bit for bit)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=PROFILE_COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v) for k, v in r.items()})
    return buf.getvalue()


# ------------------------------------------------------------------ plots


def plot_analysis(result: dict, out_dir: str | Path) -> list[Path]:
    """analysis_profiles.png, analysis_contacts.png, and where they apply analysis_orientation.png,
    analysis_overlaps.png, analysis_rdf.png; returns the paths."""
    out_dir = Path(out_dir)
    paths = [_save(_profiles_figure(result), out_dir / "analysis_profiles.png"),
             _save(_contacts_figure(result), out_dir / "analysis_contacts.png")]
    if result["orientation"]:
        paths.append(_save(_orientation_figure(result), out_dir / "analysis_orientation.png"))
    if result.get("overlaps"):
        paths.append(_save(_overlap_figure(result), out_dir / "analysis_overlaps.png"))
    if result.get("rdf"):
        paths.append(_save(rdf_figure(result), out_dir / "analysis_rdf.png"))
    return paths


def _profiles_figure(result: dict):
    figure, axes = _figure(1, 2, (11.0, 4.8))
    ax, bx = axes[0, 0], axes[0, 1]
    hp, w = result["height_profile"], result["window"]
    ax.step(np.repeat(hp["phi"], 2), np.repeat(hp["edges_m"], 2)[1:-1], color="C0", label="φ in height bins")
    x0, y0, ww, hh = w["window"]
    ax.axhspan(y0, y0 + hh, color="C2", alpha=0.12, label=f"window ({w.get('source', 'default')})")
    ax.axvline(w["phi"], color="C2", linestyle="--", linewidth=1,
               label=f"bulk φ = {_pm(w['phi'], w['phi_se'])}")
    ax.set_xlabel("packing fraction φ (1)")
    ax.set_ylabel("height y (m)")
    ax.set_title(f"(a) φ against height, x in [{x0:.3g}, {x0 + ww:.3g}] m", fontsize=10)
    ax.legend(fontsize=8)
    _grid(ax)
    drawn = False
    for k, (side, wp) in enumerate(result["wall_profiles"].items()):
        bx.plot(bin_centres(wp["distance_edges_m"]) / result["grain_size_m"], wp["phi"], color=f"C{k}",
                label=f"{side} wall (x = {wp['x_m']:.3g} m)")
        drawn = True
    if drawn:
        bx.axhline(w["phi"], color="C2", linestyle="--", linewidth=1, label="bulk φ")
        bx.legend(fontsize=8)
    else:
        _no_data(bx, "side walls")
    bx.set_xlabel("distance from the wall / grain size d (1)")
    bx.set_ylabel("packing fraction φ (1)")
    bx.set_title(f"(b) wall effect, y in [{y0:.3g}, {y0 + hh:.3g}] m, d = {result['grain_size_m'] * 1e3:.3g} mm",
                 fontsize=10)
    _grid(bx)
    return figure


def _orientation_figure(result: dict):
    figure, axes = _figure(1, 2, (11.0, 4.8))
    ax, bx = axes[0, 0], axes[0, 1]
    o = result["orientation"]
    e = np.asarray(o["histogram_edges_deg"])
    ax.bar(bin_centres(e), o["histogram_counts"], width=np.diff(e), color="C0", edgecolor="white")
    ax.set_xlabel("major-axis angle from +x (deg)")
    ax.set_ylabel("grains (count)")
    ax.set_title(f"(a) orientations: S = {o['S_bed']:.3f}, director {o['director_bed_deg']:.1f} deg (bed)",
                 fontsize=10)
    _grid(ax)
    s = np.asarray(o["S_height"], dtype=float)
    keep = np.isfinite(s)
    bx.plot(s[keep], bin_centres(o["S_height_edges_m"])[keep], marker="o", color="C1")
    bx.set_xlim(0.0, 1.0)
    bx.set_xlabel("nematic order S = |<exp(2iθ)>| (1)")
    bx.set_ylabel("height y (m)")
    bx.set_title("(b) S against height (grains in the window's x-range)", fontsize=10)
    _grid(bx)
    return figure


def _contacts_figure(result: dict):
    figure, axes = _figure(1, 3, (15.0, 4.6))
    ax, bx, cx = axes[0, 0], axes[0, 1], axes[0, 2]
    c = result["contacts"]
    for k, where in enumerate(("bed", "window")):
        dist = np.asarray(c[f"coordination_distribution_{where}"])
        ax.bar(np.arange(len(dist)) + (k - 0.5) * 0.4, dist, width=0.4, color=f"C{k}", label=where)
    ax.legend(fontsize=8)
    ax.set_xlabel("grain contacts z (walls excluded)")
    ax.set_ylabel("fraction of grains (1)")
    ax.set_title(f"(a) coordination: z = {_f(c['coordination_window'], 2)}, "
                 f"z_m = {_f(c['z_mechanical_window'], 2)}, rattlers {_f(c['rattler_fraction_window'], 3)} (window)",
                 fontsize=10)
    _grid(ax)
    fd = c.get("force_distribution")
    if fd and fd["n"]:
        e = np.asarray(fd["edges"])
        bx.bar(bin_centres(e), fd["density"], width=np.diff(e), color="C3", edgecolor="white")
        bx.set_yscale("log")
    else:
        _no_data(bx, "load-bearing contacts in the window" if fd else "contact forces (not stored in final.npz)")
    bx.set_xlabel("normal force f / <f> (local mean by height) (1)")
    bx.set_ylabel("probability density P(f/<f>) (1)")
    bx.set_title("(b) normal force distribution (window)", fontsize=10)
    _grid(bx)
    fab = c["fabric_window"]
    if fab["n"]:
        e = np.asarray(fab["angle_edges_deg"])
        cx.bar(bin_centres(e), fab["angle_density"], width=np.diff(e), color="C4", alpha=0.35, edgecolor="white",
               label=f"contact normals ({fab['n']})")
        theta = np.linspace(0.0, math.pi, 181)
        a = fab["anisotropy"]
        order2, order4 = A.normal_density(fab, theta), A.normal_density(fab, theta, order=4)
        cx.plot(np.degrees(theta), order2, color="C4",
                label=f"series to cos 2θ (fabric): a = {_pm(a, fab['anisotropy_se'], 3).replace('+-', '±')}, "
                      f"θ_f = {fab['direction_deg']:.0f}°"
                      + (", < 0 as a > 1" if a > 1.0 else ""))
        cx.plot(np.degrees(theta), order4, color="C4", linestyle="--",
                label=f"to cos 4θ: a₄ = {_pm(fab['a4'], fab['a4_se'], 3).replace('+-', '±')}, "
                      f"θ₄ = {fab['direction4_deg']:.0f}°")
        cx.axhline(0.0, color="0.5", linewidth=0.8)
        top = max(np.max(fab["angle_density"]), order2.max(), order4.max())
        cx.set_ylim(top=1.4 * top)   # room for the legend above the curves
        cx.legend(fontsize=7, loc="upper left")
    else:
        _no_data(cx, "contacts in the window")
    cx.set_xlabel("contact normal angle θ (deg)")
    cx.set_ylabel("normal density E(θ) (1/rad)")
    cx.set_title("(c) fabric of contact normals (window)", fontsize=10)
    _grid(cx)
    return figure


def _overlap_figure(result: dict):
    figure, axes = _figure(1, 1, (8.0, 5.4))
    ax = axes[0, 0]
    o = result["overlaps"]
    D = bin_centres(o["depth_edges_m"])
    for key, style in (("measured_mean", dict(color="C0", marker="o", linestyle="", label="measured, mean per bin")),
                       ("measured_max", dict(color="C0", marker=".", linestyle="", alpha=0.4, label="measured, largest")),
                       ("expected_mean", dict(color="C1", marker="x", linestyle="",
                                              label="Eq. (6)-(7), each contact's load (mass above)")),
                       ("curve", dict(color="C1", label=f"Eq. (6)-(7), bed column C = {o['column_C']:.3f}")),
                       ("curve_paper", dict(color="0.4", linestyle="--", label="Eq. (6)-(7), 1-D column C = 2/3"))):
        y = np.asarray(o[key], dtype=float)
        keep = np.isfinite(y) & (y > 0) & (D > 0)
        if keep.any():
            ax.plot(D[keep], y[keep], **style)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("depth below the free surface D (m)")
    ax.set_ylabel("overlap δ / r (1)")
    ax.set_title(f"Overlaps against depth (ICA paper Fig. 4 on this bed): Y = {o['young_Pa']:.3g} Pa, "
                 f"ρ = {o['density_kg_m3']:g} kg/m³, g = {o['g_m_s2']:.3g} m/s²", fontsize=9)
    ax.legend(fontsize=8)
    _grid(ax)
    return figure
