"""timeseries.csv says in which window each row's phi was measured (`window_source`), and
packing_fraction.png marks where that window changes: the expected window until the bed settles,
then the one measured on it (the meter's switch, workbench.computes.Meter.measure_window), so a
step of phi there reads as the window's, not the bed's."""
from __future__ import annotations

import csv

import numpy as np
from matplotlib.lines import Line2D

from tests.helpers import run_to_files
from workbench import plots, rundir
from workbench.rows import Row


def _switch_row(rows) -> int:
    sources = [r["window_source"] for r in rows]
    changes = [k for k in range(1, len(sources)) if sources[k] != sources[k - 1]]
    assert len(changes) == 1, sources
    return changes[0]


def test_column_switches_where_the_meter_measures_the_window_and_the_plot_marks_it(tmp_path):
    run = run_to_files(tmp_path / "ica", "presets/tiny_ica.yaml")
    rows = run.rows
    assert "window_source" in rows[0]
    k = _switch_row(rows)
    assert rows[k - 1]["window_source"] == "expected" and rows[k]["window_source"] == "measured"
    assert all(r["window_source"] == "measured" for r in rows[k:])
    assert run.summary["window_source"] == "measured"
    # the meter switches when settling begins: the first row of the last stage whose kinetic energy
    # is below stop.packed.energy_ratio x E_ref (the rattler-free ratio is not asked by this preset)
    assert run.config["stop"]["packed"].get("rattlers", "include") == "include"
    e_ref, limit = run.summary["reference_energy"], run.config["stop"]["packed"]["energy_ratio"]
    last = rows[-1]["stage"]
    quiet = [i for i, r in enumerate(rows) if r["stage"] == last and r["kinetic_energy"] / e_ref < limit]
    assert quiet[0] == k
    # from there on phi is the measured window's: the last row's is the summary's
    assert rows[-1]["packing_fraction"] == run.summary["packing_fraction"]

    series = plots.read_timeseries(run.out / "timeseries.csv")
    assert plots.window_changes(series["t"], series["window_source"]) == [(rows[k]["t"], "measured")]
    figure = plots._packing_figure(series)
    ax = figure.axes[0]
    marks = [t for t in ax.texts if t.get_text().strip() == "window measured"]
    assert len(marks) == 1 and marks[0].get_position()[0] == rows[k]["t"]
    verticals = [ln for ln in ax.get_lines() if isinstance(ln, Line2D) and len(ln.get_xdata()) == 2
                 and ln.get_xdata()[0] == ln.get_xdata()[1] == rows[k]["t"]]
    assert len(verticals) == 1 and verticals[0].get_color() == plots.WINDOW_MARK_COLOR
    paths = plots.plot_run(run.out / "timeseries.csv", tmp_path / "png")
    assert paths[0].stat().st_size > 1000


def test_older_files_without_the_column_still_read(tmp_path):
    """A time series written before the column (no window_source) plots without a window mark,
    and a checkpoint's rows without it restore, as the measured rows they were."""
    names = [c for c in rundir.TIMESERIES_COLUMNS if c != "window_source"]
    path = tmp_path / "old.csv"
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=names)
        w.writeheader()
        for i in range(5):
            w.writerow({c: (["coated", "coated", "released", "released", "released"][i] if c == "stage" else
                            repr(0.01 * i)) for c in names})
    series = plots.read_timeseries(path)
    figure = plots._packing_figure(series)
    assert not [t for t in figure.axes[0].texts if "window" in t.get_text()]
    assert [t.get_text().strip() for t in figure.axes[0].texts] == ["coated", "released"]
    old = {c: 0.0 for c in names}
    old["stage"] = "released"
    row = Row.from_columns(old)
    assert row.window_source == Row.__dataclass_fields__["window_source"].default
    assert rundir.TIMESERIES_COLUMNS.index("window_source") == len(names), "appended after the older columns"


def test_window_changes_are_found_where_the_source_changes():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    assert plots.window_changes(t, np.array(["expected", "expected", "measured", "measured"])) == [(0.2, "measured")]
    assert plots.window_changes(t, np.array(["measure.window"] * 4)) == []
