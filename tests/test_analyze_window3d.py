"""Which window `workbench analyze` measures: the one asked (--window), the run's own
(measure.window, read from the run's config.resolved.yaml), else the default rule, and a
fallback that never takes in space outside the container.

Oracles: the hopper preset's run, whose bed lies in the cone below the rim -- analyze's bulk phi
over the run's window is the run's summary.json packing_fraction (the same box, the same exact
sphere-box volumes on the same final state), and its default window is a box inside the cone
(every corner within the cone's radius at its height) whose phi is the run window's within 0.03;
the largest axis-aligned square box in a truncated cone (the closed form against a brute-force
scan of its foot's height); a sparse layer in a cylinder, whose fallback box is the square
inscribed in the mantle; a hopper with a few grains at its outlet, refused in one line naming
--window; a 2-D run's --window against the direct window_fraction of that rectangle.
"""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from helpers import run_to_files
from test_analysis import _random_ellipses
from test_analyze3d import RHO, R, write_final3d
from workbench import analysis as A
from workbench import analysis3d as A3
from workbench import cli, preset
from workbench.analyze import analyze_run
from workbench.bed3d import CONE_BOX_SIDE, cone_box
from workbench.errors import WorkbenchError
from workbench.shapes3d import make_sphere

HOPPER = Path(__file__).resolve().parents[1] / "presets" / "hopper3d.yaml"


@pytest.fixture(scope="module")
def hopper(tmp_path_factory):
    """The hopper preset's run (400 spheres in the cone) and its summary.json."""
    out = tmp_path_factory.mktemp("hopper") / "run"
    run_to_files(out, HOPPER)
    return out, json.loads((out / "summary.json").read_text())


def cone_row(walls: np.ndarray) -> np.ndarray:
    (row,) = walls[walls[:, 0] == 2]
    return row


def cone_radius(row, z) -> np.ndarray:
    """The cone's radius at height z: (z - z_apex) tan a."""
    return (np.asarray(z) - row[3]) * math.tan(row[8])


def corners(lo, hi) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def test_analyze_measures_the_runs_own_window(hopper):
    run, summary = hopper
    assert summary["window_source"] == "measure.window"
    res = analyze_run(run, plots=False)
    w = res["window"]
    asked = preset.load(HOPPER).measure.window
    assert w["source"] == "run" and "measure.window" in w["why"]
    assert np.allclose(w["lo_m"], asked[:3], rtol=0, atol=1e-15)
    assert np.allclose(w["hi_m"], np.add(asked[:3], asked[3:]), rtol=0, atol=1e-15)
    # the same box, the same exact sphere-box volumes, the same final state: equal to rounding
    assert res["scalars"]["phi_bulk"] == pytest.approx(summary["packing_fraction"], abs=1e-12)
    saved = json.loads((run / "analysis.json").read_text())
    assert saved["window"]["source"] == "run" and saved["scalars"]["window_source"] == "run"
    assert "measure.window" in res["table"]


def test_window_option_overrides_the_runs(hopper, capsys):
    run, _ = hopper
    box = (-0.005, -0.004, 0.015, 0.01, 0.008, 0.009)
    res = analyze_run(run, plots=False, window=box)
    w = res["window"]
    assert w["source"] == "asked" and "--window" in w["why"]
    lo, hi = np.array(box[:3]), np.add(box[:3], box[3:])
    assert np.allclose(w["lo_m"], lo, atol=1e-15) and np.allclose(w["hi_m"], hi, atol=1e-15)
    direct = A3.box_fraction(A3.packing_from_final(dict(np.load(run / "final.npz"))), lo, hi)[0]
    assert res["scalars"]["phi_bulk"] == pytest.approx(direct, abs=1e-12)
    assert cli.main(["analyze", str(run), "--no-plots", "--window", *map(str, box)]) == 0
    assert json.loads((run / "analysis.json").read_text())["window"]["source"] == "asked"
    capsys.readouterr()
    for bad, allowed in ((["0", "0", "0.01", "0.01"], "6 numbers"), (["0", "0", "0.01", "0.01", "0", "0.01"], "> 0")):
        assert cli.main(["analyze", str(run), "--no-plots", "--window", *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--window" in err[0] and allowed in err[0], err


def test_default_window_in_the_cone_lies_inside_it(hopper, tmp_path):
    run, summary = hopper
    old = tmp_path / "old"     # a run folder without its config: no measure.window to read
    old.mkdir()
    shutil.copy(run / "final.npz", old / "final.npz")
    res = analyze_run(old, plots=False)
    w = res["window"]
    assert w["source"] in ("default", "fallback") and "cone" in w["why"]
    row = cone_row(np.load(run / "final.npz")["walls"])
    lo, hi = np.asarray(w["lo_m"]), np.asarray(w["hi_m"])
    c = corners(lo, hi)
    assert np.all(np.hypot(c[:, 0], c[:, 1]) < cone_radius(row, c[:, 2])), "a corner outside the cone"
    d = res["grain_size_m"]
    assert np.all(hi - lo >= d)
    assert hi[2] < res["container"]["funnel_rim"]
    assert abs(w["phi"] - summary["packing_fraction"]) < 0.03, (w["phi"], summary["packing_fraction"])


def test_the_cone_box_is_the_largest_inscribed_square_box():
    """The square box on the axis, its foot at z_b >= z_out + m, its top at z_t, its half-diagonal
    r(z_b) - m / cos a: the closed form's volume against a scan of z_b, and its corners on the cone
    (moved in by the margin) at its foot."""
    a, outlet, z_out, m, z_top = math.radians(30.0), 0.004, 0.002, 0.003, 0.03
    apex = z_out - outlet / math.tan(a)
    row = np.array([2.0, 0, 0, apex, 0, 0, 1.0, outlet, a])
    lo, hi = cone_box(row, m, z_top)
    zb = np.linspace(z_out + m, z_top, 200001)
    half = ((zb - apex) * math.tan(a) - m / math.cos(a)) / math.sqrt(2)
    vol = np.where(half > 0, 4 * half ** 2 * (z_top - zb), 0.0)
    box = np.prod(np.asarray(hi) - lo)
    assert box == pytest.approx(vol.max(), rel=1e-8) and box >= vol.max() * (1 - 1e-12)
    assert hi[2] == z_top and lo[2] >= z_out + m - 1e-15
    assert math.hypot(hi[0], hi[1]) == pytest.approx(cone_radius(row, lo[2]) - m / math.cos(a), rel=1e-12)
    # a foot limited by the outlet: a steep, narrow cone puts the best foot below z_out + m
    lo2, hi2 = cone_box(row, m, z_out + m + 0.001)
    assert lo2[2] == pytest.approx(z_out + m, abs=1e-15)


def test_a_cylinder_fallback_is_the_inscribed_square(tmp_path):
    """A sparse single layer (some columns empty) in a cylinder: no box of a grain size fits, and
    the fallback's footprint is the square inscribed in the mantle, never the grains' bounding square."""
    radius = 10 * R
    ang = np.linspace(0, 2 * math.pi, 24, endpoint=False)
    centres = np.column_stack([(radius - R) * np.cos(ang), (radius - R) * np.sin(ang), np.full(24, R)])
    centres = np.vstack([centres, [[0.0, 0.0, R]]])
    walls = [[1.0, 0, 0, 0, 0, 0, 1.0, radius], [0.0, 0, 0, 0, 0, 0, 1.0, 0.0]]
    run = write_final3d(tmp_path / "cyl", [make_sphere(R, RHO)] * len(centres), centres, walls)
    res = analyze_run(run, plots=False, rdf_max=1.0)
    w = res["window"]
    assert w["source"] == "fallback" and w["fallback"]
    lo, hi = np.asarray(w["lo_m"]), np.asarray(w["hi_m"])
    c = corners(lo, hi)
    assert np.all(np.hypot(c[:, 0], c[:, 1]) <= radius * (1 + 1e-12))
    assert np.allclose(hi[:2], radius / math.sqrt(2), rtol=1e-12) and np.allclose(lo[:2], -radius / math.sqrt(2))


def test_a_hopper_with_no_room_for_a_box_is_refused_naming_window(tmp_path):
    tree = {"name": "h", "dimension": 3, "gravity": 9.81,
            "container": {"shape": "cylinder", "radius": 0.025, "height": 0.1,
                          "funnel": {"half_angle": 30, "outlet": 0.004, "height": 0.002}},
            "grains": [{"shape": "sphere", "count": 4, "radius": 0.0015}], "protocol": {"kind": "pour"}}
    walls = preset.container_3d(preset.from_tree(tree)).walls()
    z = 0.002 + 0.0015
    centres = [[0.0025, 0, z], [-0.0025, 0, z], [0, 0.0025, z], [0, -0.0025, z]]
    run = write_final3d(tmp_path / "hop", [make_sphere(0.0015, RHO)] * 4, centres, walls)
    with pytest.raises(WorkbenchError) as exc:
        analyze_run(run, plots=False)
    msg = str(exc.value)
    assert "\n" not in msg and "--window" in msg and "cone" in msg
    res = analyze_run(run, plots=False, rdf_max=1.0, window=(-0.002, -0.002, 0.002, 0.004, 0.004, 0.003))
    assert res["window"]["source"] == "asked" and res["scalars"]["phi_bulk"] > 0


def test_a_2d_window_option_is_measured_as_asked(tmp_path, capsys):
    run = tmp_path / "run2d"
    run.mkdir()
    arrays = _random_ellipses("target", n=300)
    np.savez(run / "final.npz", **arrays)
    p = A.packing_from_arrays(dict(np.load(run / "final.npz")))
    rect = (0.02, 0.015, 0.05, 0.04)
    res = analyze_run(run, plots=False, window=rect)
    w = res["window"]
    assert w["source"] == "asked" and np.allclose(w["window"], rect)
    assert res["scalars"]["phi_bulk"] == pytest.approx(A.window_fraction(p, rect)["phi"], abs=1e-12)
    assert cli.main(["analyze", str(run), "--no-plots", "--window", "0", "0", "0.01", "0.01", "0", "0.01"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--window" in err[0] and "4 numbers" in err[0]


def test_a_2d_runs_measure_window_is_what_analyze_reads(tmp_path):
    from helpers import explicit_tree
    from workbench import rundir
    run = tmp_path / "run2d"
    run.mkdir()
    np.savez(run / "final.npz", **_random_ellipses("target", n=300))
    rect = [0.03, 0.02, 0.06, 0.05]
    tree = explicit_tree([[0.05, 0.05]], density=2600.0, width=0.25, height=0.2, measure={"window": rect, "every": 0.01})
    rundir.write_config(run / "config.resolved.yaml", preset.from_tree(tree, "<test>"))
    res = analyze_run(run, plots=False)
    p = A.packing_from_arrays(dict(np.load(run / "final.npz")))
    assert res["window"]["source"] == "run" and np.allclose(res["window"]["window"], rect)
    assert res["scalars"]["phi_bulk"] == pytest.approx(A.window_fraction(p, rect)["phi"], abs=1e-12)
    assert res["scalars"]["window_source"] == "run" and "measure.window" in res["table"]
    (run / "config.resolved.yaml").unlink()     # an old folder: the default rule
    res = analyze_run(run, plots=False)
    assert res["window"]["source"] == "default" and res["window"]["window"] == A.default_window(p)["window"]


def test_the_expected_window_of_a_bed_in_the_cone_lies_in_the_cone():
    """Before the bed settles: a bed whose bulk volume (depth x the cylinder's floor) the cone holds
    fills it to z_f, pi tan^2 a / 3 ((z_f - z_apex)^3 - (z_out - z_apex)^3) = depth pi R^2, and the
    window is the cone's box below z_f less the margin (bed3d.cone_box), not a box above the rim."""
    from workbench.bed import groups_3d
    from workbench.bed3d import auto_window3d, build_bed3d
    p = preset.load(HOPPER)
    c = preset.container_3d(p)
    bed = build_bed3d(groups_3d(p), c, 2600.0, seed=3)
    d = float(np.mean(2.0 * bed.cluster_semi_axes[:, 0]))
    row = cone_row(c.walls())
    a, apex, depth = row[8], row[3], 0.008
    h_out = (0.002 - apex)
    z_fill = apex + (h_out ** 3 + 3 * depth * c.radius ** 2 / math.tan(a) ** 2) ** (1 / 3)
    assert z_fill < c.funnel_rim
    x0, y0, z0, wx, wy, wz = auto_window3d(bed, depth, 2.0)
    lo, hi = np.array([x0, y0, z0]), np.array([x0 + wx, y0 + wy, z0 + wz])
    boxes = [cone_box(row, m * d, z_fill - m * d, c.radius - m * d) for m in (2.0, 1.0)]   # margin, half
    want = next(b for b in boxes if b is not None and np.all(b[1] - b[0] >= CONE_BOX_SIDE * d))
    assert np.allclose(lo, want[0], rtol=0, atol=1e-12) and np.allclose(hi, want[1], rtol=0, atol=1e-12)
    cn = corners(lo, hi)
    assert np.all(np.hypot(cn[:, 0], cn[:, 1]) < cone_radius(row, cn[:, 2]))
