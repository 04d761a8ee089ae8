"""The installed `workbench` command end to end, its files, and its errors for bad input."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from helpers import circle_rect_area, read_vtp
from workbench import cli
from workbench.plots import TEXT_COLUMNS

ROOT = Path(__file__).resolve().parents[1]
WORKBENCH = [sys.executable, "-m", "workbench"]


def _run(args, **kw):
    return subprocess.run(WORKBENCH + args, cwd=ROOT, capture_output=True, text=True, timeout=300, **kw)


def test_run_writes_what_the_spec_names(tmp_path):
    out = tmp_path / "run"
    r = _run(["run", "presets/tiny_disks.yaml", "--no-render", "--out", str(out), "--set", "stop.max_time=0.15"])
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for k in ("preset", "protocol", "n_clusters", "n_elements", "steps", "sim_time_s", "wall_time_s", "packed",
              "time_to_packed_s", "wall_to_packed_s", "packing_fraction", "packing_fraction_paper",
              "max_overlap_ratio", "coordination"):
        assert k in s, k
    assert s["n_clusters"] == 60 and s["protocol"] == "pour" and s["sim_time_s"] >= 0.15 - 1e-9
    assert 0.3 < s["packing_fraction"] < 0.95
    with open(out / "timeseries.csv") as f:
        rows = list(csv.DictReader(f))
    for k in ("t", "stage", "gravity_factor", "dt", "kinetic_energy", "e_star", "packing_fraction",
              "packing_fraction_paper", "coordination", "max_overlap_ratio", "wall_s"):
        assert k in rows[0], k
    assert float(rows[0]["t"]) == 0.0 and float(rows[0]["e_star"]) == 1.0
    assert len(rows) == 16, "one row every measure.every = 0.01 s from t = 0 to 0.15 s"
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k not in TEXT_COLUMNS}
    assert np.all(np.abs(col["t"] - 0.01 * np.arange(16)) <= col["dt"] * (1 + 1e-9)), \
        "row k is measured at the first step at or after k x measure.every"
    f = np.load(out / "final.npz")
    n, m = s["n_clusters"], s["n_elements"]
    for k, shape in (("cluster_position", (n, 2)), ("cluster_angle", (n,)), ("cluster_velocity", (n, 2)),
                     ("cluster_omega", (n,)), ("cluster_mass", (n,)), ("cluster_inertia", (n,)),
                     ("element_position", (m, 2)), ("element_radius", (m,)), ("element_cluster", (m,))):
        assert f[k].shape == shape, k
    r_el = f["element_radius"]
    assert np.allclose(f["cluster_mass"], 2600 * 4 / 3 * np.pi * r_el ** 3), "sphere-convention disk mass"

    # E* = E_k(t) / E_k(0) in every row, E_k = translational + rotational; E_k(0) is the lattice's
    # random velocity (components normal, sd 0.01 m/s, no spin): expected 0.01^2 sum m, sd
    # 0.01^2 sqrt(sum m^2) (a sum of m sd^2 chi^2_2 / 2)
    ek = col["kinetic_energy"]
    assert np.allclose(ek, col["kinetic_energy_trans"] + col["kinetic_energy_rot"], rtol=1e-12, atol=0.0)
    assert np.allclose(col["e_star"], ek / ek[0], rtol=1e-12, atol=0.0), "e_star = E_k(t) / E_k(0)"
    assert col["kinetic_energy_rot"][0] == 0.0, "the lattice starts without spin"
    mass = f["cluster_mass"]
    mean, sd = 1e-4 * mass.sum(), 1e-4 * np.sqrt(np.sum(mass ** 2))
    assert abs(ek[0] - mean) < 4.0 * sd, f"E_k(0) = {ek[0]:.4e} J, expected {mean:.4e} +- 4 x {sd:.2e} J (jitter 0.01 m/s)"

    # phi from final.npz in the window of summary.json: the bed has not settled by 0.15 s, so the
    # window is the expected one, the rectangle measure.margin = 2 grain sizes (d = mean 2r) clear
    # of the side walls, the floor and the expected surface D = sum A / (W x 0.82)
    area = np.pi * r_el ** 2
    depth = float(area.sum()) / (0.05 * 0.82)
    assert s["bed_depth"] == pytest.approx(depth, rel=1e-12)
    d = float(np.mean(2.0 * r_el))
    margin = next(m for m in (2.0 * d, d) if 0.05 - 2 * m >= d and depth - 2 * m >= d)
    assert margin == d, "tiny_disks is too shallow for 2 d: half the margin"
    assert s["window_source"] == "expected"
    assert s["window"] == pytest.approx([margin, margin, 0.05 - 2 * margin, depth - 2 * margin], rel=1e-12), \
        f"window {s['window']}"
    x0, y0, w, h = s["window"]
    p = f["element_position"]
    exact = sum(circle_rect_area(px, py, r, x0, y0, x0 + w, y0 + h) for (px, py), r in zip(p, r_el)) / (w * h)
    inside = (p[:, 0] >= x0) & (p[:, 0] < x0 + w) & (p[:, 1] >= y0) & (p[:, 1] < y0 + h)
    paper = float(area[inside].sum()) / (w * h)
    assert s["packing_fraction"] == col["packing_fraction"][-1] and s["packing_fraction_paper"] == col["packing_fraction_paper"][-1]
    assert s["packing_fraction"] == pytest.approx(exact, rel=1e-5), \
        f"phi = {s['packing_fraction']:.6f}, expected the disks' areas clipped to the window: {exact:.6f} +- 1e-5"
    assert s["packing_fraction_paper"] == pytest.approx(paper, rel=1e-12), \
        f"phi (paper's rule) = {s['packing_fraction_paper']:.6f}, expected the disks centred in the window: {paper:.6f}"
    assert s["void_fraction"] == pytest.approx(1.0 - s["packing_fraction"], rel=1e-12)

    # `workbench export RUN --format vtk`, read back by VTK: the run's elements, radii and walls
    assert cli.main(["export", str(out), "--format", "vtk"]) == 0
    vtp = read_vtp(out / "export" / "vtk" / "packing.vtp")
    assert vtp.poly.GetNumberOfPoints() == m and vtp.poly.GetNumberOfVerts() == m
    assert np.array_equal(vtp.points, np.column_stack([p, np.zeros(m)]))
    assert np.array_equal(vtp.point_data["radius"], r_el) and np.array_equal(vtp.point_data["cluster_id"], f["element_cluster"])
    assert vtp.field_data["TIME"].tolist() == [float(f["t"])] and float(f["t"]) == s["sim_time_s"]
    walls = read_vtp(out / "export" / "vtk" / "walls.vtp")
    assert np.array_equal(walls.points[:, :2], f["walls"].reshape(-1, 2)) and walls.poly.GetNumberOfLines() == 3
    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    assert resolved["stop"]["max_time"] == 0.15 and resolved["material"]["restitution"] == 0.2


def test_validate_and_keys():
    assert cli.main(["validate", "presets/demo.yaml"]) == 0
    assert cli.main(["validate", "--keys"]) == 0


BAD = [
    # (description, preset edit as a --set list or a YAML text, key that must be named)
    ("unknown top-level key", ["colour=red"], "colour"),
    ("unknown nested key", ["material.densty=2600"], "material.densty"),
    ("negative density", ["material.density=-1"], "material.density"),
    ("zero Young's modulus", ["material.young=0"], "material.young"),
    ("restitution above 1", ["material.restitution=1.5"], "material.restitution"),
    ("restitution zero", ["material.restitution=0"], "material.restitution"),
    ("negative friction", ["material.friction=-0.1"], "material.friction"),
    ("Poisson's ratio 0.5", ["material.poisson=0.5"], "material.poisson"),
    ("Poisson's ratio -1", ["material.poisson=-1"], "material.poisson"),
    ("text for a number", ["container.width=wide"], "container.width"),
    ("zero container width", ["container.width=0"], "container.width"),
    ("unknown wall", ["container.walls=[left,roof]"], "container.walls"),
    ("unknown shape", ["grains.0.shape=cube"], "grains[0].shape"),
    ("zero count", ["grains.0.count=0"], "grains[0].count"),
    ("fractional count", ["grains.0.count=2.5"], "grains[0].count"),
    ("radius range reversed", ["grains.0.radius=[0.003,0.001]"], "grains[0].radius"),
    ("disk without radius", ["grains.0.radius=null"], "grains[0].radius"),
    ("ellipse with a <= b", ["grains.0.shape=ellipse", "grains.0.radius=null", "grains.0.semi_axes=[0.002,0.003]"],
     "grains[0].semi_axes"),
    ("even element count", ["grains.0.shape=ellipse", "grains.0.radius=null", "grains.0.semi_axes=[0.004,0.002]",
                            "grains.0.elements=4"], "grains[0].elements"),
    ("unknown placement", ["grains.0.placement=heap"], "grains[0].placement"),
    ("explicit without positions", ["grains.0.placement=explicit"], "grains[0].positions"),
    ("too many grains for the box", ["grains.0.count=5000"], "grains[0].count"),
    ("unknown protocol", ["protocol.kind=shake"], "protocol.kind"),
    ("negative coat factor", ["protocol.ica.coat_factor=-3"], "protocol.ica.coat_factor"),
    ("gravity factor below 1", ["protocol.saa.gravity_factor=0.5"], "protocol.saa.gravity_factor"),
    ("stiffness SAA without a start", ["protocol.kind=saa", "protocol.saa.variant=stiffness"], "protocol.saa.young_start"),
    ("shrinking coats after a softened stage", ["protocol.kind=ica", "protocol.ica.young=1e5",
                                                "protocol.ica.removal=shrink"], "protocol.ica.removal"),
    ("window outside the box", ["measure.window=[0.0,0.0,1.0,1.0]"], "measure.window"),
    ("window of 3 numbers", ["measure.window=[0.0,0.0,1.0]"], "measure.window"),
    ("negative max time", ["stop.max_time=-1"], "stop.max_time"),
    ("unknown precision", ["precision=f16"], "precision"),
    ("unknown damping law", ["contact.damping=linear"], "contact.damping"),
    ("clipped contact below its floor", ["contact.clip_tensile=true", "material.restitution=0.1"], "material.restitution"),
    ("non-boolean flag", ["contact.clip_tensile=maybe"], "contact.clip_tensile"),
    ("negative time step", ["timestep.dt=-1e-6"], "timestep.dt"),
    ("render size of text", ["render.size=big"], "render.size"),
    ("unknown export format", ["output.exports=[stl]"], "output.exports"),
    ("--set without =", ["material.density"], "material.density"),
]


@pytest.mark.parametrize("what,sets,key", BAD, ids=[b[0] for b in BAD])
def test_bad_preset_gets_one_clear_error(capsys, what, sets, key):
    argv = ["validate", "presets/tiny_disks.yaml"]
    for s in sets:
        argv += ["--set", s]
    assert cli.main(argv) == 2, what
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert key in err, f"the message must name {key}: {err}"
    assert "presets/tiny_disks.yaml" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("text,needle", [
    ("name: [unclosed", "not valid YAML"),
    ("- just\n- a list\n", "mapping"),
])
def test_unreadable_presets(tmp_path, capsys, text, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert cli.main(["validate", str(path)]) == 2
    assert needle in capsys.readouterr().err


def test_missing_preset_and_unwritable_output(tmp_path):
    r = _run(["run", "presets/no_such.yaml"])
    assert r.returncode == 2 and "no such preset file" in r.stderr and "Traceback" not in r.stderr
    blocker = tmp_path / "file"
    blocker.write_text("")
    r = _run(["run", "presets/tiny_disks.yaml", "--no-render", "--out", str(blocker / "sub")])
    assert r.returncode == 2 and "cannot be written" in r.stderr and "Traceback" not in r.stderr


def test_killed_run_resumes_to_the_same_packing(tmp_path):
    """SIGKILL mid-run, --resume: same phi as an uninterrupted run; no file truncated."""
    sets = ["--set", "checkpoint.every=0.2", "--set", "stop.max_time=0.6", "--set", "stop.when_packed=false"]
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    assert _run(["run", "presets/tiny_disks.yaml", "--no-render", "--out", str(ref)] + sets).returncode == 0
    proc = subprocess.Popen(WORKBENCH + ["run", "presets/tiny_disks.yaml", "--no-render", "--out", str(cut)] + sets,
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not (cut / "checkpoint.npz").exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (cut / "summary.json").exists(), "the run must have been killed before it finished"
    for f in cut.iterdir():      # every file complete: atomic writes
        if f.suffix == ".npz":
            np.load(f)["meta"]
        elif f.suffix == ".csv":
            lines = f.read_text().splitlines()
            assert all(len(l.split(",")) == len(lines[0].split(",")) for l in lines)
    r = _run(["run", "presets/tiny_disks.yaml", "--no-render", "--out", str(cut), "--resume"] + sets)
    assert r.returncode == 0, r.stderr
    a = json.loads((ref / "summary.json").read_text())
    b = json.loads((cut / "summary.json").read_text())
    assert b["sim_time_s"] == pytest.approx(a["sim_time_s"])
    assert abs(a["packing_fraction"] - b["packing_fraction"]) < 1e-3


def test_batch_sweep_table_matches_run_folders(tmp_path):
    out = tmp_path / "batch"
    r = _run(["batch", "presets/tiny_ica.yaml", "--out", str(out), "--sweep", "protocol.ica.coat_factor=1,3",
              "--set", "stop.max_time=0.25", "--set", "protocol.ica.release.time=0.15"])
    assert r.returncode == 0, r.stderr
    with open(out / "batch.csv") as f:
        rows = list(csv.DictReader(f))
    assert [row["protocol.ica.coat_factor"] for row in rows] == ["1", "3"]
    for row in rows:
        s = json.loads((Path(row["run_dir"]) / "summary.json").read_text())
        assert float(row["packing_fraction"]) == s["packing_fraction"]
        assert float(row["sim_time_s"]) == s["sim_time_s"]


def test_unsafe_time_step_is_caught_with_a_diagnosis(capsys, tmp_path):
    code = cli.main(["run", "presets/tiny_disks.yaml", "--no-render", "--out", str(tmp_path / "r"),
                     "--set", "timestep.dt=2e-4", "--set", "stop.max_time=0.5"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "unphysical" in err and "timestep.dt" in err and "Rayleigh" in err
    assert "exceeds the safe" in err, "the unsafe override is warned about"
    assert (tmp_path / "r" / "timeseries.csv").exists(), "the partial time series is kept"


def test_a_finished_run_seeds_a_new_one_exactly(tmp_path, ti_cpu):
    """placement: file reloads a final.npz: the new run starts from exactly that state."""
    from workbench import preset
    from workbench.bed import build_bed
    from workbench.run import Run
    src = tmp_path / "src"
    Run(preset.load("presets/tiny_ica.yaml", ["stop.max_time=0.1"]), src).run()
    tree = preset.read_tree("presets/tiny_ica.yaml")
    tree["grains"] = [{"placement": "file", "from_run": str(src)}]
    tree["protocol"] = {"kind": "pour"}
    bed = build_bed(preset.from_tree(tree, "<reload>"))
    f = np.load(src / "final.npz")
    for ours, theirs in ((bed.position, "cluster_position"), (bed.angle, "cluster_angle"),
                         (bed.velocity, "cluster_velocity"), (bed.omega, "cluster_omega"),
                         (bed.topology.cluster_mass, "cluster_mass"), (bed.topology.element_radius, "element_radius")):
        assert np.array_equal(ours, f[theirs]), theirs
    run = Run(preset.from_tree(tree, "<reload>"), None)
    run.start()
    assert np.array_equal(run.world.state()["element_position"], f["element_position"])
    tree["grains"][0]["from_run"] = str(tmp_path / "nowhere")
    with pytest.raises(Exception, match="from_run"):
        build_bed(preset.from_tree(tree, "<reload>"))


def test_same_preset_and_seed_give_the_same_result(tmp_path, ti_cpu):
    """Small beds step serially: two runs of one preset are bit-identical."""
    from workbench import preset
    from workbench.run import Run
    finals = []
    for k in range(2):
        Run(preset.load("presets/tiny_ica.yaml", ["stop.max_time=0.2"]), tmp_path / str(k)).run()
        finals.append(np.load(tmp_path / str(k) / "final.npz"))
    for key in ("cluster_position", "cluster_angle", "cluster_velocity", "cluster_omega"):
        assert np.array_equal(finals[0][key], finals[1][key]), key


def test_compare_writes_the_figure_6_comparison(tmp_path):
    out = tmp_path / "cmp"
    r = _run(["compare", "presets/tiny_disks.yaml", "presets/tiny_saa.yaml", "--out", str(out), "--no-render",
              "--set", "stop.max_time=0.2"])
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "comparison.json").read_text())
    assert [row["protocol"] for row in doc["runs"]] == ["pour", "saa"]
    for row in doc["runs"]:
        s = json.loads((Path(row["run_dir"]) / "summary.json").read_text())
        assert row["packing_fraction"] == s["packing_fraction"]
    assert (out / "comparison.png").stat().st_size > 10_000
    assert (out / "profiles.png").stat().st_size > 10_000, "the runs' profiles overlaid"
    for row in doc["runs"]:
        assert (Path(row["run_dir"]) / "profiles.csv").exists()
    r2 = _run(["compare", "presets/tiny_disks.yaml", "presets/tiny_saa.yaml", "--out", str(out), "--no-render",
               "--set", "stop.max_time=0.2"])
    assert r2.returncode == 0 and r2.stdout.count("reusing the finished run") == 2


def test_analyze_a_run_and_a_folder_of_runs(tmp_path):
    """workbench analyze: analysis.json, profiles.csv and plots in the run folder; the summary's
    structure scalars are the analysis's own (same final.npz, same window); --all tabulates a
    folder; a folder without a run exits 2 naming it."""
    out = tmp_path / "runs" / "ica"
    r = _run(["run", "presets/tiny_ica.yaml", "--out", str(out), "--no-render"])
    assert r.returncode == 0, r.stderr
    r = _run(["analyze", str(out)])
    assert r.returncode == 0, r.stderr
    assert "phi bulk" in r.stdout and "z_m" in r.stdout
    doc = json.loads((out / "analysis.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    for key in ("phi_bulk", "phi_bulk_se", "nematic_order", "z_mechanical", "rattler_fraction", "fabric_anisotropy"):
        assert summary["structure"][key] == pytest.approx(doc["scalars"][key], rel=1e-12, abs=1e-15), key
    assert summary["structure"]["contacts_source"] == "engine", "final.npz carries the engine's contacts"
    # the packed criterion's window was measured on the bed when it began to settle: the
    # settled bed's own default window, to within a fraction of a grain
    from workbench import analysis
    packing = analysis.packing_from_arrays(dict(np.load(out / "final.npz")))
    assert summary["window_source"] == "measured" and summary["packed"]
    assert np.allclose(summary["window"], doc["window"]["window"], rtol=0, atol=0.25 * analysis.grain_size(packing))
    assert doc["contacts"]["source"] == "engine"
    for name in ("profiles.csv", "analysis_profiles.png", "analysis_contacts.png", "analysis_orientation.png"):
        assert (out / name).stat().st_size > 1000, name
    r = _run(["analyze", str(tmp_path / "runs"), "--all"])
    assert r.returncode == 0 and "ica" in r.stdout and "phi_bulk" in r.stdout, r.stdout + r.stderr
    r = _run(["analyze", str(tmp_path / "nowhere")])
    assert r.returncode == 2 and "nowhere" in r.stderr and "Traceback" not in r.stderr
