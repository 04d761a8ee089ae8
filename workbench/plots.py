"""Plots of a run's time series (packing fraction, kinetic energy), of several runs side by
side in the style of the paper's Figure 6, and of the grain groups' realised size and shape
distributions against the asked ones.

Figures are built with matplotlib's object-oriented API on the Agg canvas (no pyplot, no
global figure state, no display needed) and written atomically as PNG.
"""
from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FormatStrFormatter

from workbench.atomic import write_bytes
from workbench.distributions import cdf_curves

TEXT_COLUMNS = ("stage", "window_source")
DPI = 120
WINDOW_MARK_COLOR = "C2"   # the vertical line where the measurement window changes


def read_timeseries(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Columns of a time-series CSV: text columns as str arrays, the rest as float arrays.

    Empty or unparsable numeric cells become nan; a file with only a header gives empty arrays.
    """
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        rows = list(reader)
        names = reader.fieldnames or []
    columns = {}
    for name in names:
        cells = [row.get(name) or "" for row in rows]
        columns[name] = np.array(cells, dtype=str) if name in TEXT_COLUMNS else np.array(
            [_number(cell) for cell in cells], dtype=np.float64)
    return columns


def _number(cell: str) -> float:
    try:
        return float(cell)
    except ValueError:
        return math.nan


def _column(series: dict[str, np.ndarray], name: str) -> np.ndarray:
    """A float column, all nan when the CSV lacks it."""
    t = series.get("t", np.empty(0))
    return series.get(name, np.full(t.shape, np.nan))


def stage_changes(t: np.ndarray, stage: np.ndarray) -> list[tuple[float, str]]:
    """(time, new stage) wherever the stage label differs from the previous row's."""
    return [(float(t[i]), str(stage[i])) for i in range(1, min(t.size, stage.size))
            if stage[i] != stage[i - 1] and math.isfinite(t[i])]


def _mark_stages(ax, series: dict[str, np.ndarray]) -> None:
    """Dashed vertical lines at stage changes, each labelled with the stage that begins."""
    t, stage = series.get("t", np.empty(0)), series.get("stage", np.empty(0, dtype=str))
    if stage.size and t.size and math.isfinite(t[0]):
        ax.text(t[0], 0.98, f" {stage[0]}", transform=ax.get_xaxis_transform(), va="top", ha="left",
                fontsize=8, color="0.35")
    for when, name in stage_changes(t, stage):
        ax.axvline(when, color="0.45", linestyle="--", linewidth=0.9)
        ax.text(when, 0.98, f" {name}", transform=ax.get_xaxis_transform(), rotation=90, va="top",
                ha="left", fontsize=8, color="0.35")


def window_changes(t: np.ndarray, source: np.ndarray) -> list[tuple[float, str]]:
    """(time, new source) wherever the window phi is measured in changes (timeseries.csv's
    window_source: "expected" until the bed settles, then "measured"); none for a file without it."""
    return stage_changes(t, source)


def _mark_window(ax, series: dict[str, np.ndarray]) -> None:
    """A dotted vertical line where the measurement window changes, labelled "window measured"
    (or the new source): a step of phi there is the window's, not the bed's."""
    t, source = series.get("t", np.empty(0)), series.get("window_source", np.empty(0, dtype=str))
    for when, name in window_changes(t, source):
        ax.axvline(when, color=WINDOW_MARK_COLOR, linestyle=":", linewidth=1.2)
        ax.text(when, 0.02, f" window {name}", transform=ax.get_xaxis_transform(), rotation=90, va="bottom",
                ha="left", fontsize=8, color=WINDOW_MARK_COLOR)


def _time_axis(ax, *times: np.ndarray) -> None:
    """Label the x axis as time and span it over the finite times of every series given."""
    finite = np.concatenate([t[np.isfinite(t)] for t in times]) if times else np.empty(0)
    if finite.size and finite.max() > finite.min():
        ax.set_xlim(finite.min(), finite.max())
    ax.set_xlabel("simulated time t (s)")


def _grid(ax) -> None:
    ax.grid(True, which="major", alpha=0.3)
    ax.grid(True, which="minor", alpha=0.08)


def _no_data(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} to plot", transform=ax.transAxes, ha="center", va="center", color="0.4")


def _plot_lines(ax, t: np.ndarray, y: np.ndarray, **style) -> bool:
    """Plot the finite points of y(t); False (and nothing drawn) when there are none."""
    keep = np.isfinite(t) & np.isfinite(y)
    if not keep.any():
        return False
    ax.plot(t[keep], y[keep], **style)
    return True


def _plot_log(ax, t: np.ndarray, y: np.ndarray, **style) -> bool:
    """Plot the finite, positive points of y(t) on a log y axis; False when there are none."""
    with np.errstate(invalid="ignore"):
        positive = np.where(y > 0, y, np.nan)
    drawn = _plot_lines(ax, t, positive, **style)
    if drawn:
        ax.set_yscale("log")
    return drawn


def _figure(rows: int, cols: int, size: tuple[float, float]):
    figure = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(figure)
    return figure, figure.subplots(rows, cols, squeeze=False)


def _save(figure: Figure, path: Path) -> Path:
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=DPI)
    return write_bytes(path, buffer.getvalue())


def _packing_figure(series: dict[str, np.ndarray]) -> Figure:
    figure, axes = _figure(1, 1, (8.0, 4.8))
    ax = axes[0, 0]
    t = _column(series, "t")
    phi, phi_paper = _column(series, "packing_fraction"), _column(series, "packing_fraction_paper")
    drawn = [
        _plot_lines(ax, t, phi, color="C0", label="φ exact (areas clipped to the window)"),
        _plot_lines(ax, t, phi_paper, color="C0", linestyle=":", label="φ paper (whole grains, centre in window)"),
        _plot_lines(ax, t, 1.0 - phi, color="C3", label="1 − φ exact (void fraction)"),
        _plot_lines(ax, t, 1.0 - phi_paper, color="C3", linestyle=":", label="1 − φ paper"),
    ]
    if any(drawn):
        ax.legend(loc="center right", fontsize=8)
    else:
        _no_data(ax, "packing fraction")
    _mark_stages(ax, series)
    _mark_window(ax, series)
    _time_axis(ax, t)
    ax.set_ylabel("area fraction of the window (1)")
    ax.set_title("Packing fraction φ (solid fraction; the paper calls it the \"void fraction\")", fontsize=10)
    _grid(ax)
    return figure


def _energy_figure(series: dict[str, np.ndarray]) -> Figure:
    figure, axes = _figure(2, 1, (8.0, 6.0))
    top, bottom = axes[0, 0], axes[1, 0]
    t = _column(series, "t")
    if not _plot_log(top, t, _column(series, "kinetic_energy"), color="C1", label="E_k"):
        _no_data(top, "positive kinetic energy")
    if not _plot_log(bottom, t, _column(series, "e_star"), color="C2", label="E*"):
        _no_data(bottom, "positive E*")
    top.set_ylabel("kinetic energy E_k (J)")
    top.set_title("Kinetic energy (translational + rotational)", fontsize=10)
    bottom.set_ylabel("E* = E_k(t) / E_k(0) (1)")
    for ax in (top, bottom):
        _mark_stages(ax, series)
        _time_axis(ax, t)
        _grid(ax)
    return figure


def plot_run(timeseries_csv: str | os.PathLike, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``packing_fraction.png`` and ``kinetic_energy.png`` for one run into ``out_dir``.

    The CSV has a header row with at least ``t``, ``stage``, ``kinetic_energy``, ``e_star``,
    ``packing_fraction`` and ``packing_fraction_paper``; missing columns, empty cells, nan and
    non-positive energies (on log axes) are left out of the plots rather than failing.
    Returns the two paths.
    """
    series = read_timeseries(timeseries_csv)
    out_dir = Path(out_dir)
    return [_save(_packing_figure(series), out_dir / "packing_fraction.png"),
            _save(_energy_figure(series), out_dir / "kinetic_energy.png")]


def _timeseries_path(path: str | os.PathLike) -> Path:
    """A time-series CSV, or the ``timeseries.csv`` in a run directory."""
    path = Path(path)
    return path / "timeseries.csv" if path.is_dir() else path


def plot_comparison(runs: list[tuple[str, Path]], out_path: str | os.PathLike) -> Path:
    """Compare runs in one figure like the paper's Figure 6 and write it to ``out_path``.

    ``runs`` are (label, path) pairs; a path is a time-series CSV or a run directory holding
    ``timeseries.csv``. Panel (a): exact packing fraction against time; panel (b): kinetic
    energy (log axis) against time, one line per run. Returns ``out_path``.
    """
    if not runs:
        raise ValueError("plot_comparison needs at least one (label, path) run")
    figure, axes = _figure(1, 2, (12.0, 4.8))
    phi_ax, energy_ax = axes[0, 0], axes[0, 1]
    phi_drawn = energy_drawn = False
    times = []
    for index, (label, path) in enumerate(runs):
        series = read_timeseries(_timeseries_path(path))
        t, style = _column(series, "t"), {"color": f"C{index % 10}", "label": label}
        times.append(t)
        phi_drawn |= _plot_lines(phi_ax, t, _column(series, "packing_fraction"), **style)
        energy_drawn |= _plot_log(energy_ax, t, _column(series, "kinetic_energy"), **style)
    for ax, drawn, what in ((phi_ax, phi_drawn, "packing fraction"), (energy_ax, energy_drawn, "positive energy")):
        if drawn:
            ax.legend(fontsize=8)
        else:
            _no_data(ax, what)
        _time_axis(ax, *times)
        _grid(ax)
    phi_ax.set_ylabel("packing fraction φ (1)")
    phi_ax.set_title("(a) Packing fraction φ (the paper's \"void fraction\")", fontsize=10)
    energy_ax.set_ylabel("kinetic energy E_k (J)")
    energy_ax.set_title("(b) Kinetic energy", fontsize=10)
    return _save(figure, Path(out_path))


def read_profiles(path: str | os.PathLike) -> dict[str, dict[str, np.ndarray]]:
    """profiles.csv (workbench.analyze) as {profile: {"x": bin centres, "value": values}}."""
    out: dict[str, dict[str, list]] = {}
    with open(path, newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            d = out.setdefault(row["profile"], {"x": [], "value": []})
            d["x"].append(float(row["x"]))
            d["value"].append(float(row["value"]) if row["value"] not in ("", "nan") else math.nan)
    return {k: {kk: np.asarray(vv) for kk, vv in v.items()} for k, v in out.items()}


def plot_profile_comparison(runs: list[tuple[str, Path]], out_path: str | os.PathLike) -> Path:
    """The runs' packing-fraction profiles in one figure: (a) against height, (b) against the
    distance from the left wall; `runs` are (label, run directory holding profiles.csv)."""
    if not runs:
        raise ValueError("plot_profile_comparison needs at least one (label, run directory)")
    figure, axes = _figure(1, 2, (12.0, 4.8))
    ax, bx = axes[0, 0], axes[0, 1]
    for index, (label, path) in enumerate(runs):
        prof = read_profiles(Path(path) / "profiles.csv")
        style = {"color": f"C{index % 10}", "label": label}
        if "phi_height" in prof:
            ax.plot(prof["phi_height"]["value"], prof["phi_height"]["x"], marker=".", **style)
        if "phi_wall_left" in prof:
            bx.plot(1e3 * prof["phi_wall_left"]["x"], prof["phi_wall_left"]["value"], **style)
    ax.set_xlabel("packing fraction φ (1)")
    ax.set_ylabel("height y (m)")
    ax.set_title("(a) φ against height (default-window columns)", fontsize=10)
    bx.set_xlabel("distance from the left wall (mm)")
    bx.set_ylabel("packing fraction φ (1)")
    bx.set_title("(b) wall effect", fontsize=10)
    for a in (ax, bx):
        a.legend(fontsize=8)
        _grid(a)
    return _save(figure, Path(out_path))


def plot_target(runs: list[dict], steps: list[dict], key: str, target: float, tol: float,
                found: float | None, out_path: str | os.PathLike, title: str = "") -> Path:
    """`workbench target`'s search: each run's phi against the key's value (dots), each value's mean
    over its seeds in the order tried (numbered), the target phi and its band target +- tol, and
    the value found (None: not hit). `runs`: dicts with value and phi; `steps`: value, phi."""
    figure, axes = _figure(1, 1, (7.5, 4.8))
    ax = axes[0, 0]
    ax.axhspan(target - tol, target + tol, color="C2", alpha=0.18, label=f"target ± tol ({tol:g})")
    ax.axhline(target, color="C2", lw=1.2, label=f"target φ = {target:g}")
    ax.plot([r["value"] for r in runs], [r["phi"] for r in runs], "o", color="0.55", ms=4, label="one run (seed)")
    order = sorted(steps, key=lambda st: st["value"])
    ax.plot([st["value"] for st in order], [st["phi"] for st in order], "-", color="C0", lw=1, alpha=0.6)
    se = [st.get("phi_se") or 0.0 for st in steps]
    ax.errorbar([st["value"] for st in steps], [st["phi"] for st in steps], yerr=se if any(se) else None,
                fmt="s", color="C0", ms=6, capsize=3,
                label="mean over seeds" + (" ± standard error" if any(se) else ""))
    for i, st in enumerate(steps, start=1):
        ax.annotate(str(i), (st["value"], st["phi"]), textcoords="offset points", xytext=(5, 5), fontsize=8,
                    color="C0")
    if found is not None:
        ax.axvline(found, color="C3", ls="--", lw=1.2, label=f"found {key} = {found:g}")
    ax.set_xlabel(f"{key} (preset value)")
    ax.set_ylabel("bulk packing fraction φ (1)")
    ax.set_title(title or f"φ against {key} (numbers: the order tried)", fontsize=10)
    ax.legend(fontsize=8)
    _grid(ax)
    return _save(figure, Path(out_path))


# ------------------------------------------------------------------ size and shape distributions
_QUANTITY_AXES = {"radius": ("radius r (mm)", 1e3), "size": ("equivalent-area radius r = √(ab) (mm)", 1e3),
                  "aspect": ("aspect ratio a/b (1)", 1.0)}
_SIEVE_AXES = {"radius": ("sieve size d = 2r (mm)", 2e3), "size": ("sieve size d = 2√(ab) (mm)", 2e3)}


def size_distribution_panels(samples: list[dict]) -> list[dict]:
    """One panel per grain group and quantity a group asked a distribution for (samples:
    workbench.distributions.group_samples): its `cdf_curves`, with group, quantity, the x axis'
    label and the factor its values are drawn at (x_scale: radii in mm; a sieve curve's as diameters
    in mm, on a log axis, as a gradation is drawn)."""
    panels = []
    for i, group in enumerate(samples):
        for quantity, (values, mass, dist) in group.items():
            label, scale = (_SIEVE_AXES if dist.kind == "sieve" else _QUANTITY_AXES)[quantity]
            panels.append({"group": i, "quantity": quantity, "x_label": label, "x_scale": scale,
                           "kind": dist.kind, "log_x": dist.kind == "sieve",
                           **cdf_curves(values, dist, mass if dist.dim > 0 else None)})
    return panels


def size_distribution_figure(panels: list[dict]) -> Figure:
    """Each panel's asked CDF (line) against the realised one (steps), the largest gap between them
    (the Kolmogorov-Smirnov D) marked where it is and printed with the bound n stratified draws keep."""
    cols = min(len(panels), 3)
    rows = -(-len(panels) // cols)
    figure, axes = _figure(rows, cols, (5.2 * cols, 4.2 * rows))
    for k in range(rows * cols):
        ax = axes[k // cols, k % cols]
        if k >= len(panels):
            ax.set_axis_off()
            continue
        c = panels[k]
        sc = c["x_scale"]
        ax.plot(c["asked_x"] * sc, c["asked_cdf"], color="C0", linewidth=1.6, label=f"asked ({c['kind']})")
        ax.plot(c["realised_x"] * sc, c["realised_cdf"], color="C3", linewidth=1.0, drawstyle="steps-post",
                label=f"realised ({c['count']} grains)")
        at = c["gap_at"] * sc
        ax.axvline(at, color="0.45", linestyle=":", linewidth=1.0, label=f"largest gap, at {at:.4g}")
        bound = f"\nbound {c['gap_bound']:.4f} ({c['bound_of']})"
        ax.text(0.97, 0.05, f"KS D = {c['gap']:.4f}{bound}", transform=ax.transAxes, ha="right", va="bottom",
                fontsize=9, bbox={"facecolor": "white", "edgecolor": "0.7", "alpha": 0.9})
        if c["log_x"]:
            ax.set_xscale("log")
            for axis_ticks in (ax.xaxis.set_major_formatter, ax.xaxis.set_minor_formatter):
                axis_ticks(FormatStrFormatter("%g"))
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel(c["x_label"])
        ax.set_ylabel(f"fraction {'of the mass' if c['by'] == 'mass' else 'of grains'} ≤ x (1)")
        ax.set_title(f"group {c['group']} {c['quantity']}: CDF by {c['by']}", fontsize=10)
        ax.legend(fontsize=8, loc="upper left")
        _grid(ax)
    return figure


def plot_size_distributions(samples: list[dict], out_path: str | os.PathLike) -> Path | None:
    """size_distribution_figure of `samples` (workbench.distributions.group_samples) written to
    `out_path`; None (nothing written) where no group asked for a distribution."""
    panels = size_distribution_panels(samples)
    return _save(size_distribution_figure(panels), Path(out_path)) if panels else None


# ------------------------------------------------------------------ a 3-D packing's analysis (workbench.analysis3d)
def bin_centres(edges) -> np.ndarray:
    """The centres of the bins between consecutive `edges`."""
    e = np.asarray(edges, dtype=float)
    return 0.5 * (e[:-1] + e[1:])


def plot_analysis3d(result: dict, out_dir: str | os.PathLike) -> list[Path]:
    """analysis_profiles.png (solid fraction against height and against the distance to the side wall),
    analysis_contacts.png (coordination and bond-order distributions), and where they apply
    analysis_orientation.png (|cos| of the major axes to the vertical) and analysis_rdf.png; returns the paths."""
    out_dir = Path(out_dir)
    paths = [_save(_profiles3d_figure(result), out_dir / "analysis_profiles.png"),
             _save(_contacts3d_figure(result), out_dir / "analysis_contacts.png")]
    if result["orientation"]:
        paths.append(_save(_orientation3d_figure(result), out_dir / "analysis_orientation.png"))
    if result["rdf"]:
        paths.append(_save(rdf_figure(result, ", 3-D shells"), out_dir / "analysis_rdf.png"))
    return paths


def _profiles3d_figure(result: dict) -> Figure:
    figure, axes = _figure(1, 2, (11.0, 4.8))
    ax, bx = axes[0, 0], axes[0, 1]
    hp, w, d = result["height_profile"], result["window"], result["grain_size_m"]
    ax.step(np.repeat(hp["phi"], 2), np.repeat(hp["edges_m"], 2)[1:-1], color="C0", label="φ in slabs")
    ax.axhspan(w["lo_m"][2], w["hi_m"][2], color="C2", alpha=0.12, label=f"window ({w.get('source', 'default')})")
    se = "" if w["phi_se"] is None else f" ± {w['phi_se']:.4f}"
    ax.axvline(w["phi"], color="C2", linestyle="--", linewidth=1, label=f"bulk φ = {w['phi']:.4f}{se}")
    ax.set_xlabel("solid fraction φ (1)")
    ax.set_ylabel("height z (m)")
    ax.set_title("(a) solid fraction against height (window footprint)", fontsize=10)
    ax.legend(fontsize=8)
    _grid(ax)
    wp = result["wall_profile"]
    if wp:
        bx.step(np.repeat(np.asarray(wp["distance_edges_m"]) / d, 2)[1:-1], np.repeat(wp["phi"], 2), color="C0",
                label="φ in shells")
        bx.axvline(w["margin_m"] / d, color="C2", linestyle=":", linewidth=1, label="window margin")
        bx.axhline(w["phi"], color="C2", linestyle="--", linewidth=1, label="bulk φ")
        bx.legend(fontsize=8)
    else:
        _no_data(bx, "box of side planes")
    bx.set_xlabel(f"distance to {wp.get('distance_to', 'the nearest side wall') if wp else 'the nearest side wall'}"
                  " s / d (1)")
    bx.set_ylabel("solid fraction φ (1)")
    bx.set_title("(b) solid fraction against the distance to the wall (window heights)", fontsize=10)
    _grid(bx)
    return figure


def _contacts3d_figure(result: dict) -> Figure:
    figure, axes = _figure(1, 2, (11.0, 4.6))
    ax, bx = axes[0, 0], axes[0, 1]
    c, s = result["contacts"], result["scalars"]
    dist = np.asarray(c["coordination_distribution_window"], dtype=float)
    if dist.size:
        ax.bar(np.arange(dist.size), dist, color="C0", width=0.8)
    else:
        _no_data(ax, "grains in the window")
    ax.set_xlabel("grain-grain contacts z (1)")
    ax.set_ylabel("fraction of the window's grains (1)")
    ax.set_title(f"(a) coordination: z = {s['coordination']:.3f}, z without rattlers = {s['z_mechanical']:.3f}",
                 fontsize=10)
    _grid(ax)
    bo = result["bond_order"]
    x = bin_centres(bo["q_edges"])
    for name, colour in (("q6", "C1"), ("qbar6", "C0")):
        bx.step(x, bo[f"{name}_counts"], where="mid", color=colour, label=f"{name}, mean {bo[name + '_mean']:.3f}")
    bx.set_xlim(0.0, 1.0)
    bx.set_xlabel("local bond order (1)")
    bx.set_ylabel("grains (1)")
    bx.set_title(f"(b) Steinhardt bond order: Q4 = {bo['Q4']:.4f}, Q6 = {bo['Q6']:.4f}", fontsize=10)
    bx.legend(fontsize=8)
    _grid(bx)
    return figure


def _orientation3d_figure(result: dict) -> Figure:
    figure, axes = _figure(1, 1, (7.0, 4.6))
    ax = axes[0, 0]
    o = result["orientation"]
    e = np.asarray(o["cos_edges"], dtype=float)
    ax.bar(bin_centres(e), o["cos_density"], width=np.diff(e) * 0.9, color="C0", label="grains' major axes")
    ax.axhline(1.0, color="0.4", linestyle="--", linewidth=1, label="isotropic axes")
    ax.set_xlabel("|cos| of the major axis to the vertical (1)")
    ax.set_ylabel("probability density (1)")
    ax.set_title(f"Orientation of {o['n']} grains: P2 = {o['P2']:.3f}, director ("
                 + ", ".join(f"{v:.2f}" for v in o["director"]) + ")", fontsize=10)
    ax.legend(fontsize=8)
    _grid(ax)
    return figure


def rdf_figure(result: dict, shells: str = "") -> Figure:
    """g(r) of an analysis result (2-D or 3-D: `shells` names the 3-D case in the title), with its peaks."""
    figure, axes = _figure(1, 1, (8.0, 4.8))
    ax = axes[0, 0]
    r, d = result["rdf"], result["grain_size_m"]
    ax.plot(bin_centres(r["edges_m"]) / d, r["g"], color="C0", label=f"g(r), bins {r['bin_m'] / d:.3g} d")
    for k, pk in enumerate(r["peaks"][:5]):
        ax.axvline(pk["r_m"] / d, color="C3", linestyle=":", linewidth=1,
                   label="peaks (mean pair distance in each)" if k == 0 else None)
    ax.axhline(1.0, color="0.5", linewidth=0.8)
    ax.legend(fontsize=8)
    ax.set_xlabel("r / grain size d (1)")
    ax.set_ylabel("g(r) (1)")
    ax.set_title(f"Radial distribution of grain centres{shells} ({r['n_reference']} reference grains)", fontsize=10)
    _grid(ax)
    return figure
