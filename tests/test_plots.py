"""Plots of time series: both run plots and the comparison figure are written, have the
expected size and really contain the plotted lines; bad values do not break them."""
from __future__ import annotations

import csv

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from workbench.plots import DPI, plot_comparison, plot_run, read_timeseries, stage_changes

COLUMNS = ["t", "stage", "gravity_factor", "dt", "kinetic_energy", "e_star", "packing_fraction",
           "packing_fraction_paper", "coordination", "max_overlap_ratio", "wall_s"]


def write_csv(path, rows: int = 120, release_at: float = 6.0, decay: float = 1.0, zero_energy: bool = False):
    """A synthetic ICA-like time series: 'coated' until ``release_at`` s, then 'released';
    energy decays exponentially (the first row has E_k = 0), phi rises; the first two rows
    have empty packing-fraction cells, as before the first measurement."""
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(COLUMNS)
        for i, t in enumerate(np.linspace(0.0, 10.0, rows)):
            energy = 0.0 if zero_energy or i == 0 else 0.3 * np.exp(-decay * t)
            phi = "" if i < 2 else 0.6 + 0.2 * (1 - np.exp(-decay * t / 2))
            phi_paper = "" if i < 2 else phi + 0.01
            writer.writerow([t, "coated" if t < release_at else "released", 1.0, 1e-6, energy, energy / 0.3,
                             phi, phi_paper, 3.8, 0.002, 0.5 * t])
    return path


def pixels(path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB")).astype(int)


def has_color(image: np.ndarray, color: str, minimum: int = 50) -> bool:
    """Whether ``image`` has at least ``minimum`` pixels of matplotlib colour ``color``."""
    target = np.rint(255 * np.array(to_rgb(color))).astype(int)
    return int(np.all(np.abs(image - target) <= 12, axis=-1).sum()) >= minimum


def test_read_timeseries_parses_numbers_text_and_empty_cells(tmp_path):
    series = read_timeseries(write_csv(tmp_path / "ts.csv", rows=10))
    assert set(COLUMNS) <= set(series)
    assert series["t"].shape == (10,) and series["t"][-1] == pytest.approx(10.0)
    assert np.isnan(series["packing_fraction"][:2]).all() and np.isfinite(series["packing_fraction"][2:]).all()
    assert series["stage"][0] == "coated" and series["stage"][-1] == "released"


def test_stage_changes_are_found_where_the_label_changes():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    stage = np.array(["ramp", "ramp", "hold", "hold", "released"])
    assert stage_changes(t, stage) == [(2.0, "hold"), (4.0, "released")]


def test_plot_run_writes_both_figures_with_their_lines(tmp_path):
    paths = plot_run(write_csv(tmp_path / "ts.csv"), tmp_path / "out")
    assert [p.name for p in paths] == ["packing_fraction.png", "kinetic_energy.png"]
    phi, energy = pixels(paths[0]), pixels(paths[1])
    assert phi.shape == (round(4.8 * DPI), round(8.0 * DPI), 3)
    assert energy.shape == (round(6.0 * DPI), round(8.0 * DPI), 3)
    for image in (phi, energy):
        assert len(np.unique(image.reshape(-1, 3), axis=0)) > 50, "figure looks blank"
    assert has_color(phi, "C0") and has_color(phi, "C3"), "phi and 1 - phi lines missing"
    assert has_color(energy, "C1") and has_color(energy, "C2"), "E_k and E* lines missing"


def test_stage_change_is_marked_by_a_dashed_line(tmp_path):
    with_change = pixels(plot_run(write_csv(tmp_path / "a.csv"), tmp_path / "a")[0])
    without = pixels(plot_run(write_csv(tmp_path / "b.csv", release_at=99.0), tmp_path / "b")[0])
    grey = np.all(np.abs(with_change - 115) <= 10, axis=-1).sum()
    assert grey > np.all(np.abs(without - 115) <= 10, axis=-1).sum() + 50


def test_plots_survive_header_only_and_non_positive_energies(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text(",".join(COLUMNS) + "\n")
    for path in plot_run(empty, tmp_path / "empty") + plot_run(
            write_csv(tmp_path / "zero.csv", zero_energy=True), tmp_path / "zero"):
        assert path.stat().st_size > 1000
    assert not has_color(pixels(tmp_path / "zero" / "kinetic_energy.png"), "C1", minimum=1)


def test_plot_comparison_draws_every_run_in_both_panels(tmp_path):
    run_dir = tmp_path / "run_b"
    run_dir.mkdir()
    write_csv(run_dir / "timeseries.csv", release_at=3.0, decay=2.0)
    runs = [("ICA", write_csv(tmp_path / "a.csv")), ("SAA", run_dir)]
    out = plot_comparison(runs, tmp_path / "compare.png")
    image = pixels(out)
    assert image.shape == (round(4.8 * DPI), round(12.0 * DPI), 3)
    half = image.shape[1] // 2
    for panel in (image[:, :half], image[:, half:]):
        assert has_color(panel, "C0") and has_color(panel, "C1"), "each panel needs a line per run"


def test_plot_comparison_needs_a_run(tmp_path):
    with pytest.raises(ValueError, match="at least one"):
        plot_comparison([], tmp_path / "x.png")
