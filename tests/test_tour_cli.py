"""What a stranger meets on the README's tour: the command line's answers to bad input (one line
naming the flag, file or key, the value and what is allowed; exit 2; no traceback) and the
lines that `compare` and `batch` print."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

from workbench import cli, compare
from workbench.exports import FORMATS

ROOT = Path(__file__).resolve().parents[1]
WORKBENCH = [sys.executable, "-m", "workbench"]


def _run(args, **kw):
    return subprocess.run(WORKBENCH + args, cwd=ROOT, capture_output=True, text=True, timeout=300, **kw)


def _one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


def test_movie_of_a_folder_without_frames_is_one_line(tmp_path):
    r = _run(["movie", str(tmp_path)])
    line = _one_line(r.stderr)
    assert r.returncode == 2
    assert line.startswith("workbench movie: ") and str(tmp_path / "frames") in line and "frame_000000.png" in line
    assert "render.enabled" in line, "it says how a run gets frames"


def test_movie_of_frames_of_two_sizes_names_the_odd_frame(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    Image.fromarray(np.zeros((40, 60, 3), np.uint8)).save(frames / "frame_000000.png")
    Image.fromarray(np.zeros((30, 60, 3), np.uint8)).save(frames / "frame_000001.png")
    r = _run(["movie", str(tmp_path)])
    line = _one_line(r.stderr)
    assert r.returncode == 2 and "frame_000001.png" in line and "60x30" in line and "60x40" in line
    assert not (tmp_path / "movie.mp4").exists()


def test_a_bad_choice_or_a_missing_argument_is_one_line(capsys):
    for argv, needles in ((["export", "outputs/nowhere", "--format", "nosuch"], ["--format", "'nosuch'", *FORMATS]),
                          (["run"], ["preset"]),
                          (["analyze", "--margin", "wide", "x"], ["--margin", "'wide'"])):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code
        line = _one_line(capsys.readouterr().err)
        assert code == 2, argv
        assert line.startswith(f"workbench {argv[0]}: "), line
        for needle in needles:
            assert needle in line, (needle, line)
        assert f"workbench {argv[0]} --help" in line, "it points at the command's flags"


def test_a_yaml_syntax_error_says_what_is_wrong_and_where(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("name: bad\ngrains:\n  - shape: disk\n    count: [1, 2\n")
    assert cli.main(["run", str(path)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(path) in line
    assert "expected ',' or ']'" in line, "YAML's own diagnosis (libyaml's words or PyYAML's)"
    assert "flow sequence at line 4, column 12" in line, "where the unclosed list opens"
    assert line.endswith("is not valid YAML at line 5, column 1"), line
    path.write_text("name: bad\n\tseed: 1\n")
    assert cli.main(["validate", str(path)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "tab" in line or "'\\t'" in line, line
    assert line.endswith("is not valid YAML at line 2, column 1"), line


def test_every_preset_argument_says_a_shipped_name_works_too():
    parser = cli.build_parser()
    subs = next(a for a in parser._actions if a.dest == "command").choices
    for name in ("run", "compare", "batch", "target", "view", "validate"):
        helps = [a.help for a in subs[name]._actions if a.dest in ("preset", "presets")]
        assert helps and "shipped preset" in helps[0], (name, helps)


def test_the_line_of_a_compared_or_swept_run():
    packed = {"preset": "tiny_ica", "protocol": "ica", "packed": True, "time_to_packed_s": 0.6100030615569517,
              "wall_to_packed_s": 2.40221840099548, "sim_time_s": 0.6100030615569517,
              "wall_time_s": 2.402321554996888, "packing_fraction": 0.801910720138425,
              "wall_ratio_to_first": 0.5600518414319885}
    assert compare.run_line(packed) == ("tiny_ica (ica): packed at t = 0.61 s, wall 2.4 s, phi = 0.8019, "
                                        "wall to packed 0.56 x the first run's")
    loose = dict(packed, packed=False, time_to_packed_s=None, wall_to_packed_s=None, wall_ratio_to_first=None,
                 sim_time_s=0.2000011, wall_time_s=1.3454)
    assert compare.run_line(loose, "protocol.ica.coat_factor=3") == (
        "tiny_ica (ica) protocol.ica.coat_factor=3: not packed by t = 0.2 s, wall 1.3 s, phi = 0.8019")
    failed = {"preset": "tiny_ica", "packed": False, "error": "unphysical"}
    assert compare.run_line(failed, "seed=2") == "tiny_ica seed=2: failed: unphysical"


def test_batch_and_compare_print_each_run_and_where_the_table_went(tmp_path):
    out = tmp_path / "sweep"
    r = _run(["batch", "presets/tiny_disks.yaml", "--out", str(out), "--sweep", "material.restitution=0.2,0.5",
              "--set", "stop.max_time=0.05"])
    assert r.returncode == 0, r.stderr
    rows = [json.loads((out / f"tiny_disks__material.restitution={e}" / "summary.json").read_text())
            for e in ("0.2", "0.5")]
    lines = [l for l in r.stdout.strip().splitlines() if not l.startswith("[Taichi]")]
    assert lines[:2] == [compare.run_line(s, f"material.restitution={e}") for s, e in zip(rows, ("0.2", "0.5"))]
    assert lines[2] == f"batch.csv: 2 runs in {out / 'batch.csv'}"
    out = tmp_path / "cmp"
    r = _run(["compare", "presets/tiny_disks.yaml", "presets/tiny_saa.yaml", "--out", str(out), "--no-render",
              "--set", "stop.max_time=0.05"])
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "comparison.json").read_text())
    lines = [l for l in r.stdout.strip().splitlines() if not l.startswith("[Taichi]")]
    assert lines[-3:-1] == [compare.run_line(row) for row in doc["runs"]]
    assert lines[-1] == f"written in {out}: comparison.json, comparison.png, profiles.png"


def test_the_progress_line_never_counts_down_past_zero():
    """A row is measured at the first step at or after its time, so the last one lies a step past
    max_time: its ETA is 0 s, not "-0 s". Mid-run the ETA is the wall time per simulated second times
    the simulated time left."""
    from types import SimpleNamespace
    from workbench.writers import progress_line
    row = SimpleNamespace(t=0.12000012103930623, stage="pour", e_star=1.69e3, kinetic_energy=1.0,
                          packing_fraction=0.51272)
    assert progress_line(row, "pour", 0.12, 51705, 192.1).endswith("269 steps/s  ETA <= 0 s")
    row.t = 0.25
    assert progress_line(row, "pour", 1.0, 1000, 10.0).endswith("100 steps/s  ETA <= 30 s")


def test_plots_follow_no_render_and_the_key_says_what_it_writes(tmp_path):
    """render.enabled adds frames and a movie; the time-series plots come with every run unless
    --no-render, whatever render.enabled says (workbench.session.run_one): the key's line in
    `validate --keys` must say so."""
    from workbench import preset
    sets = ["--set", "stop.max_time=0.03"]
    plain, bare = tmp_path / "plain", tmp_path / "bare"
    assert _run(["run", "presets/tiny_disks.yaml", "--out", str(plain)] + sets).returncode == 0
    assert _run(["run", "presets/tiny_disks.yaml", "--no-render", "--out", str(bare)] + sets).returncode == 0
    assert (plain / "packing_fraction.png").is_file() and not (plain / "frames").exists()
    assert not (bare / "packing_fraction.png").exists()
    line = next(l for l in preset.docs() if l.startswith("render.enabled = "))
    assert "frames and a movie" in line and "--no-render" in line, line


def test_compare_says_when_the_beds_are_not_the_same():
    """`compare` is meant for protocols on the same bed; where the presets' beds differ (grains,
    container, material, contact law, seed, mixing, dimension) it names what differs."""
    from workbench import preset
    ica, saa = preset.load("presets/tiny_ica.yaml"), preset.load("presets/tiny_saa.yaml")
    assert compare.bed_differences(ica, saa) == ["seed", "container", "grains"]
    twin = preset.load("presets/tiny_ica.yaml", ["name=tiny_ica_saa", "protocol.kind=saa"])
    assert compare.bed_differences(ica, twin) == []
    other = preset.load("presets/tiny_ica.yaml", ["name=b", "material.friction=0.3", "seed=4",
                                                  "contact.tangential=coulomb"])
    assert compare.bed_differences(ica, other) == ["seed", "material", "contact"]


class _FakeRenderer:
    """Writes a frame file as the renderer would: a PNG of the given name."""

    def save(self, snapshot, path):
        Image.fromarray(np.full((8, 8, 3), snapshot, np.uint8)).save(path)


def test_a_fresh_run_starts_its_frames_afresh_and_a_resumed_one_after_its_checkpoint(tmp_path):
    from workbench.movie import frame_files
    from workbench.writers import FrameWriter
    folder = tmp_path / "frames"
    folder.mkdir()
    old = FrameWriter(_FakeRenderer(), folder)
    for k in range(5):
        old.write(k)
    fresh = FrameWriter(_FakeRenderer(), folder)
    fresh.start()
    fresh.write(7)
    assert [f.name for f in frame_files(folder)] == ["frame_000000.png"], "no frame of the run before"
    for k in range(3):
        fresh.write(8 + k)
    resumed = FrameWriter(_FakeRenderer(), folder)
    resumed.resume_at(2)        # the checkpoint was taken after frame 1: frames 2 and 3 are redrawn
    assert [f.name for f in frame_files(folder)] == ["frame_000000.png", "frame_000001.png"]
    assert np.asarray(Image.open(folder / "frame_000001.png"))[0, 0, 0] == 8
    FrameWriter(None, None).start()       # no renderer, no folder: nothing to do


def test_a_rerun_into_a_run_folder_makes_its_movie_of_its_own_frames(tmp_path):
    import imageio.v3 as iio
    out = tmp_path / "run"
    sets = ["--set", "render.enabled=true", "--set", "render.every=0.02", "--set", "render.size=[160,96]"]
    assert _run(["run", "presets/tiny_disks.yaml", "--out", str(out), "--set", "stop.max_time=0.1"] + sets).returncode == 0
    assert len(list((out / "frames").glob("frame_*.png"))) == 6
    assert _run(["run", "presets/tiny_disks.yaml", "--out", str(out), "--set", "stop.max_time=0.04"] + sets).returncode == 0
    assert len(list((out / "frames").glob("frame_*.png"))) == 3, "frames at t = 0, 0.02, 0.04"
    assert iio.imread(out / "movie.mp4", plugin="FFMPEG").shape[0] == 3
