"""The fabric's uncertainty and the window's contacts (workbench.analysis.fabric_tensor,
contact_network), the overlaps only under gravity, and `analyze --no-plots`.

- a hexagonal lattice is isotropic: its window's fabric (the window's grains' contacts)
  reads a = 0 to rounding, whatever rows the window's edges cut;
- the standard error of a (delta method over grains) is the spread of a between independent
  samples (normals drawn from a known density), and a sample of isotropic normals reads
  about sqrt(pi / N), the expectation of |a| for N independent normals;
- a bed without gravity at the end has no overlap-against-depth line (Eq. (7) is the
  weight above); `--no-plots` writes analysis.json and profiles.csv and no PNG.
"""
import json
import math

import numpy as np
import pytest

from helpers import explicit_tree
from test_analysis import disk_arrays, hex_lattice
from workbench import analysis as A
from workbench import preset, rundir
from workbench.cli import main


def draw_normals(rng, n, a2, t2):
    """n unit normals from E(theta) = (1 + a2 cos 2(theta - t2)) / pi over [0, pi), by rejection."""
    out = np.zeros(0)
    while len(out) < n:
        th = rng.uniform(0.0, math.pi, 4 * n)
        keep = rng.uniform(0.0, 1.0 + a2, th.size) < 1.0 + a2 * np.cos(2 * (th - t2))
        out = np.concatenate([out, th[keep]])
    th = out[:n]
    return np.stack([np.cos(th), np.sin(th)], axis=1)


@pytest.mark.parametrize("n", [13, 20])
def test_a_hexagonal_lattice_window_fabric_is_isotropic(n):
    p, _ = hex_lattice(n)
    c = A.find_contacts(p)
    win = A.default_window(p)
    net = A.contact_network(p, c, win["window"], friction=0.0)
    fab = net["fabric_window"]
    assert fab["n"] > 100
    assert fab["anisotropy"] < 1e-9, \
        f"{n} x {n} hexagonal lattice, window {win['window']}: a = {fab['anisotropy']:.3g}, expected 0"
    assert fab["anisotropy"] <= fab["anisotropy_se"] + 1e-12, "a within its standard error of 0"
    assert net["fabric_bed"]["anisotropy"] < 0.05


def test_standard_error_is_the_spread_between_samples():
    """N = 1500 normals from a density with a = 0.6: the standard error of one sample is the standard
    deviation of a over 300 independent samples (+- 20 %: the spread is itself an estimate)."""
    rng = np.random.default_rng(7)
    n, a2, t2 = 1500, 0.6, math.radians(35.0)
    spread = np.std([A.fabric_tensor(draw_normals(rng, n, a2, t2))["anisotropy"] for _ in range(300)],
                    ddof=1)
    assert spread == pytest.approx(math.sqrt(2.0 / n) * math.sqrt(1 - 0.5 * a2 ** 2), rel=0.15), \
        "the sampling spread of a itself (delta method: sqrt(2 / N) sqrt(1 - a^2 / 2))"
    for k in range(3):
        fab = A.fabric_tensor(draw_normals(rng, n, a2, t2))
        assert fab["anisotropy_se"] == pytest.approx(spread, rel=0.2), \
            f"sample {k}: se {fab['anisotropy_se']:.4f}, spread between samples {spread:.4f}"
        assert abs(fab["anisotropy"] - a2) < 4 * spread


def test_isotropic_normals_read_the_finite_sample_expectation():
    rng = np.random.default_rng(9)
    n = 800
    a = [A.fabric_tensor(draw_normals(rng, n, 0.0, 0.0)) for _ in range(200)]
    mean = float(np.mean([f["anisotropy"] for f in a]))
    assert a[0]["isotropic_expectation"] == pytest.approx(math.sqrt(math.pi / n), rel=1e-12)
    assert mean == pytest.approx(math.sqrt(math.pi / n), rel=0.08), \
        f"mean a of {n} isotropic normals {mean:.4f}, expected sqrt(pi / N) = {math.sqrt(math.pi / n):.4f}"


def _lattice_run(tmp_path, gravity):
    run = tmp_path / "run"
    run.mkdir()
    p, _ = hex_lattice(14)
    rundir.write_final(run / "final.npz", disk_arrays(p.position, walls=np.asarray(p.walls)))
    tree = explicit_tree([[0.01, 0.01]], friction=0.0, gravity=gravity)
    rundir.write_config(run / "config.resolved.yaml", preset.from_tree(tree, "<test>"))
    return run


def test_no_overlap_line_without_gravity_and_no_plots(tmp_path, capsys):
    run = _lattice_run(tmp_path, (0.0, 0.0))
    assert main(["analyze", str(run)]) == 0
    out = capsys.readouterr().out
    doc = json.loads((run / "analysis.json").read_text())
    assert doc["overlaps"] is None and any("no gravity" in n for n in doc["notes"]), doc["notes"]
    assert not (run / "analysis_overlaps.png").exists() and (run / "analysis_contacts.png").exists()
    assert "overlaps" not in out
    assert "+-" in out.split("fabric")[1].splitlines()[0], "the fabric line gives a's standard error"
    for png in run.glob("analysis_*.png"):
        png.unlink()
    assert main(["analyze", str(run), "--no-plots"]) == 0
    capsys.readouterr()
    doc = json.loads((run / "analysis.json").read_text())
    assert list(run.glob("*.png")) == [], "--no-plots: no PNG"
    assert sorted(f.rsplit("/", 1)[-1] for f in doc["files"]) == ["analysis.json", "profiles.csv"]


def test_gravity_loaded_bed_keeps_its_overlap_line(tmp_path, capsys):
    run = _lattice_run(tmp_path, (0.0, -9.81))
    assert main(["analyze", str(run), "--no-plots"]) == 0
    doc = json.loads((run / "analysis.json").read_text())
    assert doc["overlaps"] is not None and doc["overlaps"]["g_m_s2"] == pytest.approx(9.81)
