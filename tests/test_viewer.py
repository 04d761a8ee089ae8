"""The interactive viewer: key handling (pure), the display / Vulkan checks that must come
before any window, and a real window under Xvfb driven by xdotool.

Run as a script (``python tests/test_viewer.py view OUT_DIR``) this file opens the viewer on
a fake session; the Xvfb test does that in a subprocess.
"""
from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import taichi as ti

from workbench import render
from workbench.atomic import write_text
from workbench.render import COAT_COLOR, COLOR_MODES, RenderUnavailable, ScenePainter
from workbench.viewer import DisplayUnavailable, ViewerState, run_viewer

TITLE = "workbench viewer test"
ROOT = Path(__file__).parents[1]


class FakeSession:
    """Three disks with coats drifting right by 0.2 mm per advance(); the advance count is
    written to ``out_dir/advances`` after every call, for the test to watch."""

    def __init__(self, out_dir: Path, done: bool = False):
        self.out_dir = Path(out_dir)
        self.done = done
        self.advances = 0

    def advance(self) -> None:
        self.advances += 1
        write_text(self.out_dir / "advances", str(self.advances))
        time.sleep(0.005)

    def snapshot(self):
        from test_render import make_snapshot
        shift = 2e-4 * (self.advances % 100)
        t = np.linspace(0.0, 0.01 * self.advances, self.advances + 1)
        history = {"t": t, "packing_fraction": 0.6 + 0.1 * t, "e_star": np.exp(-t)}
        return make_snapshot([[0.02 + shift, 0.012], [0.05, 0.012], [0.075, 0.03]], [0.01, 0.009, 0.008],
                             coats=0.0015, t=0.01 * self.advances, history=history, phi=0.6, e_star=0.5)


# --- key handling, no window -------------------------------------------------------------------


@pytest.fixture
def state(tmp_path):
    return ViewerState(ScenePainter((640, 360)), tmp_path)


def test_space_pauses_and_n_steps_once_only_while_paused(state, tmp_path):
    session = FakeSession(tmp_path)
    assert state.should_advance(session)
    state.handle("n")
    assert not state.step_once, "n does nothing while running"
    state.handle(" ")
    assert state.paused and not state.should_advance(session)
    state.handle("n")
    assert state.should_advance(session) and not state.should_advance(session), "exactly one chunk"
    state.handle(" ")
    assert not state.paused and state.should_advance(session)


def test_a_done_session_is_not_advanced(state, tmp_path):
    assert not state.should_advance(FakeSession(tmp_path, done=True))


def test_c_toggles_coats_and_m_cycles_every_colour_mode(state):
    state.handle("c")
    assert state.painter.show_coats is False
    state.handle("c")
    assert state.painter.show_coats is True
    seen = []
    for _ in COLOR_MODES:
        state.handle("m")
        seen.append(state.painter.color_mode)
    assert seen == list(COLOR_MODES[1:]) + [COLOR_MODES[0]]


def test_p_requests_a_save_under_the_next_free_name(state, tmp_path):
    (tmp_path / "view_0000.png").write_bytes(b"")
    state.handle("p")
    assert state.save_requested
    assert state.next_save_path() == tmp_path / "view_0001.png"


@pytest.mark.parametrize("key", ["q", "Escape"])
def test_q_and_escape_quit(state, key):
    state.handle(key)
    assert state.quit


# --- checks before any window ------------------------------------------------------------------


def no_window(*args, **kwargs):
    raise AssertionError("no window may be created")


def test_no_display_raises_before_any_window(monkeypatch, tmp_path):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(render.ti.ui, "Window", no_window)
    with pytest.raises(DisplayUnavailable, match="DISPLAY"):
        run_viewer(FakeSession(tmp_path))


def test_no_vulkan_raises_render_unavailable_before_any_window(monkeypatch, tmp_path):
    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(render, "vulkan_available", lambda: False)
    monkeypatch.setattr(render.ti.ui, "Window", no_window)
    with pytest.raises(RenderUnavailable, match="mesa-vulkan-drivers"):
        run_viewer(FakeSession(tmp_path))


# --- a real window under Xvfb ------------------------------------------------------------------

# Under xvfb-run: record the display and its X authority for the test's xdotool, then open the viewer.
LAUNCH = 'printf "%s\\n%s\\n" "$DISPLAY" "$XAUTHORITY" > "$1/display"; exec "$2" "$3" view "$1"'


def wait_for(predicate, timeout: float, what: str):
    """Poll ``predicate`` every 50 ms until it returns a true value; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


def read_int(path: Path) -> int:
    try:
        return int(path.read_text())
    except (FileNotFoundError, ValueError):
        return 0


def coat_pixels(path: Path) -> int:
    """Pixels of the coat colour in the lower 40 % of a saved frame (the grains; no text there)."""
    from PIL import Image
    with Image.open(path) as image:
        pixels = np.asarray(image.convert("RGB")).astype(int)
    pixels = pixels[int(0.6 * pixels.shape[0]):]
    return int(np.all(np.abs(pixels - np.rint(255 * np.array(COAT_COLOR))) <= 3, axis=-1).sum())


def xdotool(env: dict, *args: str) -> str:
    """Run xdotool on the test display; its stdout, or '' when it fails."""
    done = subprocess.run(["xdotool", *args], env=env, capture_output=True, text=True, timeout=5)
    return done.stdout.strip() if done.returncode == 0 else ""


def stop(proc: subprocess.Popen) -> str:
    """End ``proc`` (and the Xvfb it started) if it still runs; return its output."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
    return proc.communicate(timeout=10)[0]


@contextlib.contextmanager
def shown_on_failure(proc: subprocess.Popen):
    """Print the window process's output (ending it and its Xvfb) if the block fails."""
    try:
        yield
    except BaseException:
        print("viewer output:\n" + stop(proc))
        raise


def quit_window(proc: subprocess.Popen, env: dict, timeout: float) -> str:
    """Press q in the window; return the process's output once it has exited."""
    xdotool(env, "key", "q")
    return proc.communicate(timeout=timeout)[0]


def launch_under_xvfb(out_dir: Path, script: str, args: list[str], title: str, timeout: float,
                      attempts: int = 2, cwd: Path | None = None):
    """Start ``sh -c script sh out_dir *args`` under a fresh Xvfb (the script writes $DISPLAY and
    $XAUTHORITY to out_dir/display); return (process, X environment, window id) once a window
    named ``title`` exists, waiting up to ``timeout`` s a launch.

    GLFW occasionally fails to connect to a just-started Xvfb ("cannot initialize GLFW") and the
    interpreter exits; such a launch is retried.
    """
    output = ""
    for _ in range(attempts):
        (out_dir / "display").unlink(missing_ok=True)
        proc = subprocess.Popen(["xvfb-run", "-a", "-s", "-screen 0 1280x800x24", "sh", "-c", script, "sh",
                                 str(out_dir), *args],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                                cwd=cwd)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and proc.poll() is None:
            lines = (out_dir / "display").read_text().split("\n") if (out_dir / "display").is_file() else []
            if len(lines) >= 2 and lines[1]:
                env = {**os.environ, "DISPLAY": lines[0], "XAUTHORITY": lines[1]}
                window = xdotool(env, "search", "--name", title).split("\n")[0]
                if window:
                    return proc, env, window
            time.sleep(0.1)
        output = stop(proc)
    pytest.fail(f"the window {title!r} did not appear in {attempts} launches; last output:\n{output}")


def launch_viewer(out_dir: Path, attempts: int = 2):
    """The viewer script of this file under a fresh Xvfb (launch_under_xvfb)."""
    return launch_under_xvfb(out_dir, LAUNCH, [sys.executable, __file__], TITLE, 15, attempts, cwd=out_dir)


@pytest.mark.render
@pytest.mark.skipif(not (shutil.which("xvfb-run") and shutil.which("xdotool")), reason="needs xvfb-run and xdotool")
@pytest.mark.skipif(not render.vulkan_available(), reason="no Vulkan driver")
def test_viewer_window_pauses_steps_toggles_coats_saves_and_quits(tmp_path):
    proc, env, window = launch_viewer(tmp_path)

    def count() -> int:
        return read_int(tmp_path / "advances")

    with shown_on_failure(proc):
        xdotool(env, "mousemove", "--window", window, "200", "200")
        wait_for(lambda: count() >= 3, 20, "the session to advance")

        xdotool(env, "key", "space")
        time.sleep(0.5)
        paused_at = count()
        time.sleep(0.8)
        assert count() == paused_at, "space must pause: advance() was called while paused"

        xdotool(env, "key", "p")
        wait_for(lambda: (tmp_path / "view_0000.png").is_file(), 5, "view_0000.png")
        xdotool(env, "key", "c")
        xdotool(env, "key", "p")
        wait_for(lambda: (tmp_path / "view_0001.png").is_file(), 5, "view_0001.png")

        xdotool(env, "key", "n")
        wait_for(lambda: count() == paused_at + 1, 5, "one chunk after n")
        time.sleep(0.4)
        assert count() == paused_at + 1, "n must advance exactly one chunk"

        xdotool(env, "key", "space")
        wait_for(lambda: count() > paused_at + 3, 5, "the session to resume")

        output = quit_window(proc, env, 10)
    assert proc.returncode == 0, output
    result = json.loads(output.strip().splitlines()[-1])
    assert [Path(p).name for p in result["saved"]] == ["view_0000.png", "view_0001.png"]
    assert coat_pixels(tmp_path / "view_0000.png") > 200, "coats shown at first"
    assert coat_pixels(tmp_path / "view_0001.png") == 0, "c must hide the coats"
    assert not (tmp_path / "imgui.ini").exists(), "ImGui's layout file must not be left in the working directory"


def main(argv: list[str]) -> None:
    """``view OUT_DIR``: show a FakeSession; print the saved paths and advances as JSON on exit."""
    from conftest import init_taichi
    mode, out_dir = argv
    if mode != "view":
        raise SystemExit(f"usage: {Path(__file__).name} view OUT_DIR")
    init_taichi("f64")
    session = FakeSession(Path(out_dir))
    saved = run_viewer(session, size=(800, 600), title=TITLE)
    print(json.dumps({"saved": [str(p) for p in saved], "advances": session.advances}))


if __name__ == "__main__":
    main(sys.argv[1:])


# --- the live window on a real run ---------------------------------------------------------------

LIVE_LAUNCH = ('printf "%s\\n%s\\n" "$DISPLAY" "$XAUTHORITY" > "$1/display"; cd "$1"; exec "$2" -m workbench view '
               '"$3" --size 1000x650 --set checkpoint.enabled=false --out chosen')


def test_session_keys_queue_live_commands_and_view_keys_move_the_camera(state):
    for key in ("g", "e", "k", "r", "s"):
        state.handle(key)
    assert [c[0] for c in state.commands] == ["gravity_factor", "restitution", "coats", "release", "save"]
    state.painter.bounds = (0.0, 0.0, 1.0, 0.5)
    state.zoom(2.0, about=(0.5, 0.25))
    assert state.painter.bounds == pytest.approx((0.25, 0.125, 0.75, 0.375))
    state.handle(ti.ui.RIGHT)
    assert state.painter.bounds == pytest.approx((0.3, 0.125, 0.8, 0.375)), "arrows pan by a tenth of the view"
    state.handle("i")
    state.handle("i")
    assert state.speed == 4
    state.handle("h")
    assert state.fit_requested


def test_view_without_a_display_exits_2_with_its_message(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, "-m", "workbench", "view", str(ROOT / "presets" / "tiny_ica.yaml")],
                          env=env, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert done.returncode == 2 and "DISPLAY" in done.stderr and "Traceback" not in done.stderr


def test_view_out_that_cannot_be_written_is_named_before_any_window(tmp_path):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, "-m", "workbench", "view", str(ROOT / "presets" / "tiny_ica.yaml"),
                           "--out", str(blocked / "live")], env=env, capture_output=True, text=True, cwd=tmp_path,
                          timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        f"workbench view: --out {blocked / 'live'}: the output directory cannot be written (Not a directory)"]


@pytest.mark.render
@pytest.mark.skipif(not (shutil.which("xvfb-run") and shutil.which("xdotool")), reason="needs xvfb-run and xdotool")
@pytest.mark.skipif(not render.vulkan_available(), reason="no Vulkan driver")
def test_live_window_steers_the_run_and_its_saved_session_replays(tmp_path):
    """workbench view on tiny_ica: keys change the world (read back from the engine's fields in the
    saved live.json), the window draws while paused, and `workbench run session.yaml --no-render`
    reaches the saved state bit for bit."""
    proc, env, window = launch_under_xvfb(tmp_path, LIVE_LAUNCH, [sys.executable, str(ROOT / "presets" / "tiny_ica.yaml")],
                                          "packing workbench", 60)
    with shown_on_failure(proc):
        live = tmp_path / "chosen"                            # --out: saved sessions, frames, movies
        xdotool(env, "mousemove", "--window", window, "300", "300")
        xdotool(env, "key", "space")                          # pause early, in the coated stage
        time.sleep(0.5)
        for key in ("g", "e", "k", "f", "t", "l", "a"):
            xdotool(env, "key", key)
            time.sleep(0.3)
        xdotool(env, "key", "p")                               # the window draws while paused
        wait_for(lambda: (live / "view_0000.png").is_file(), 10, "a frame while paused")
        xdotool(env, "key", "s")                               # saved in the coated stage, paused
        wait_for(lambda: (live / "session_000" / "live.json").is_file(), 20, "the first saved session")
        xdotool(env, "key", "space")
        time.sleep(1.0)
        xdotool(env, "key", "s")                               # and again after running on
        wait_for(lambda: (live / "session_001" / "live.json").is_file(), 20, "the second saved session")
        xdotool(env, "key", "o")                               # record the window for a while
        time.sleep(1.5)
        xdotool(env, "key", "o")
        wait_for(lambda: (live / "record_000.mp4").is_file(), 20, "the recorded movie")
        xdotool(env, "key", "x")                               # export (saves a third session first)
        wait_for(lambda: (live / "session_002" / "state" / "export" / "csv" / "clusters.csv").is_file(), 20,
                 "the exported state")
        output = quit_window(proc, env, 30)
    assert proc.returncode == 0, output
    doc = json.loads((live / "session_000" / "live.json").read_text())
    assert [a["action"] for a in doc["log"]] == ["gravity_factor", "restitution", "coats", "friction", "young",
                                                 "coat_factor", "saa_ramp"], doc["log"]
    g = 9.81
    gravity, restitution, coats, friction, young, coat_factor, ramp = (a["value"] for a in doc["log"])
    assert gravity == pytest.approx(1.25) and restitution == pytest.approx(0.07) and coats is False
    assert friction == pytest.approx(0.6) and young == pytest.approx(6.5e6 / 2) and coat_factor == pytest.approx(3.5)
    assert ramp == pytest.approx(36.0), "the SAA ramp over the preset's protocol.saa.ramp_time"
    settings = doc["settings"]
    from workbench import physics
    assert settings["stage"] == "coated", "paused within the first wall second, long before the release"
    assert np.hypot(*settings["gravity"]) == pytest.approx(1.25 * g, rel=1e-12), "the ramp starts where gravity was"
    assert settings["coat_max"] == 0.0, "coats off (the coat factor waits for them)"
    assert settings["pair_beta"] == pytest.approx(physics.beta_of_restitution(0.07), rel=1e-12)
    assert settings["pair_mu"] == pytest.approx(0.6, rel=1e-12)
    assert settings["pair_y"] == pytest.approx(physics.effective_young(3.25e6, 0.25, 3.25e6, 0.25), rel=1e-12)
    later = json.loads((live / "session_001" / "live.json").read_text())
    assert later["log"] == doc["log"] and later["settings"]["steps"] > settings["steps"]
    frames = sorted((live / "record_000").glob("frame_*.png"))
    assert len(frames) >= 3 and (live / "record_000.mp4").stat().st_size > 1000, "recorded frames and a movie"
    assert (live / "session_002" / "state" / "export" / "vtk" / "packing.vtp").is_file()
    assert not (tmp_path / "outputs").exists(), "nothing written outside --out"
    replay = tmp_path / "replay"
    elsewhere = tmp_path / "elsewhere"                         # the saved preset loads from any directory
    elsewhere.mkdir()
    done = subprocess.run([sys.executable, "-m", "workbench", "run", str(live / "session_001" / "session.yaml"),
                           "--no-render", "--out", str(replay)], capture_output=True, text=True, timeout=300,
                          cwd=elsewhere)
    assert done.returncode == 0, done.stderr
    ours, theirs = np.load(live / "session_001" / "state" / "final.npz"), np.load(replay / "final.npz")
    for key in ("cluster_position", "cluster_velocity", "cluster_angle", "cluster_omega", "element_coat", "t"):
        assert np.array_equal(ours[key], theirs[key]), f"{key}: the replay differs from the live session"


# --- the control panel's rows (no window) ------------------------------------------------------

MIXED = """name: mixed_ica
seed: 3
gravity: 9.81
container: {width: 0.06, height: 0.1}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
grains:
  - {shape: ellipse, count: 24, semi_axes: [0.004, 0.0015], elements: 5, placement: lattice}
  - {shape: disk, count: 24, radius: [0.0015, 0.0025], placement: lattice}
protocol:
  kind: ica
  ica: {coat_factor: 3.0, restitution: 0.02, release: {energy_ratio: 1.0e-3, drift: 5.0e-3, window: 0.05, max_time: 0.6}}
stop: {max_time: 1.2, packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.1}}
measure: {every: 0.01}
"""


def rows_of(session, state=None, rates=(1234.0, 29.6), size=(1600, 900)):
    from workbench.render import FrameInfo
    from workbench.viewer import panel_rows, panel_width_px
    painter = ScenePainter(size, inset=True)
    painter.right_px, painter.inset_clear = panel_width_px(size), True
    state = state or ViewerState(painter, session.out_dir)
    snapshot = session.snapshot()
    h = snapshot.history
    info = FrameInfo(0.0, "colour: cluster", (0.7, 0.8) if len(h["t"]) > 1 else None,
                     (-3.0, -1.0) if len(h["t"]) > 1 else None, (0.0, float(h["t"][-1])) if len(h["t"]) > 1 else None)
    return panel_rows(painter, state, snapshot, info, session, rates)


def labels(rows, kind):
    return [r.label for r in rows if r.kind == kind]


def assert_fits(rows, size=(1600, 900)):
    """Every text row within the panel's width, every slider's label beside its slider, all rows
    within the window's height (ImGui's measured row heights)."""
    from workbench.viewer import CHAR_PX, PAD_PX, panel_chars, panel_height_px, panel_width_px
    chars = panel_chars(size)
    for r in rows:
        if r.kind in ("text", "button", "checkbox"):
            room = chars - {"text": 0, "button": 2, "checkbox": 4}[r.kind]   # a button's frame, a checkbox's box
            assert len(r.label) <= room, f"cut at the right edge: {r.label!r}"
        else:                                # ImGui gives a slider 65 % of the window's width, its label the rest
            assert len(r.label) * CHAR_PX <= 0.35 * panel_width_px(size) - PAD_PX - 4, f"label cut: {r.label!r}"
    assert panel_height_px(rows) <= size[1], "rows pushed off the bottom"


@pytest.fixture
def pour_session(tmp_path, ti_cpu):
    from workbench.live import LiveSession
    return LiveSession(str(ROOT / "presets" / "tiny_disks.yaml"), ["checkpoint.enabled=false"], out_dir=tmp_path / "live")


def test_a_pour_shows_no_release_and_an_saa_ramp_only_off_1_g(pour_session):
    s = pour_session
    s.advance()
    buttons = labels(rows_of(s), "button")
    assert not any("release" in b or "SAA" in b for b in buttons), buttons
    assert not labels(rows_of(s), "checkbox") and "coat factor" not in labels(rows_of(s), "slider"), "no coats in a pour"
    s.act("gravity_factor", 2.0)
    assert "SAA ramp to 1 g (a)" in labels(rows_of(s), "button"), "off 1 g a ramp back has something to do"
    s.act("saa_ramp", 0.5)
    assert "stop the SAA ramp (a)" in labels(rows_of(s), "button")


def test_no_nan_and_one_frame_rate_before_the_first_sample(tmp_path, ti_cpu):
    from workbench.live import LiveSession
    s = LiveSession(str(ROOT / "presets" / "tiny_ica.yaml"), ["checkpoint.enabled=false"], out_dir=tmp_path / "live")
    assert not s.run.protocol.criteria["coated"].samples, "no sample of the release criterion yet"
    text = "\n".join(r.label for r in rows_of(s))
    assert "nan" not in text.lower(), text
    assert "phi range (no sample yet)" in " ".join(text.split()), "the criterion says it has no sample"
    assert text.count("frames/s") == 1 and "29.6 frames/s" in text


def test_the_coats_checkbox_is_the_worlds_and_goes_with_the_release(tmp_path, ti_cpu):
    from workbench.live import LiveSession
    s = LiveSession(str(ROOT / "presets" / "tiny_ica.yaml"), ["checkpoint.enabled=false"], out_dir=tmp_path / "live")
    s.advance()

    def checkbox():
        return [r for r in rows_of(s) if r.kind == "checkbox"]

    assert [(r.label, r.now) for r in checkbox()] == [("coats on (k)", True)]
    checkbox()[0].on(False)                               # unticking it acts through the session
    assert s.log[-1].action == "coats" and s.log[-1].value is False and s.settings().world.coat_max == 0.0
    assert checkbox()[0].now is False
    checkbox()[0].on(True)
    assert s.settings().world.coat_max > 0.0 and checkbox()[0].now is True
    s.act("release")
    rows = rows_of(s)
    assert s.settings().world.coat_max == 0.0 and not checkbox(), "released: no coats to tick"
    assert "coat factor" not in labels(rows, "slider")
    assert not any("release" in b for b in labels(rows, "button")), "the last stage has no release"


def test_the_panel_fits_a_mixed_bed_running_and_packed(tmp_path, ti_cpu):
    from workbench.live import LiveSession
    (tmp_path / "mixed.yaml").write_text(MIXED)
    s = LiveSession(str(tmp_path / "mixed.yaml"), ["checkpoint.enabled=false"], out_dir=tmp_path / "live")
    state = ViewerState(ScenePainter((1600, 900)), tmp_path)
    s.advance()
    c = 3
    s.pick(*(float(v) for v in s.run.world.state()["cluster_position"][c]))
    s.act("gravity_factor", 1.25)
    state.message = "coat_factor 4 refused, nothing changed: contact radius 0.001524 m exceeds the grid's 0.001518 m"
    state.saved.append(tmp_path / "view_0000.png")
    rows = rows_of(s, state)
    assert len(labels(rows, "button")) >= 10 and any("pour another layer of group 1" in b for b in labels(rows, "button"))
    assert any("refused" in t for t in labels(rows, "text")), "the message is shown"
    assert_fits(rows)
    while not s.done:
        s.advance()
    rows = rows_of(s, state)
    assert any(t.startswith("bulk phi") for t in labels(rows, "text")), "the packed bed's structure"
    assert_fits(rows)


def test_the_inset_never_covers_the_container():
    """Live window: the container is fitted below the inset's band or left of its column; no wall
    pixel lies inside the inset's box, for a tall and for a wide container."""
    from test_render import make_snapshot
    from workbench.render import world_to_canvas, canvas_to_pixel
    from workbench.viewer import panel_width_px
    for container in ((0.06, 0.1), (0.3, 0.1), (0.05, 0.12), (0.2, 0.2)):
        painter = ScenePainter((1600, 900), inset=True)
        painter.right_px, painter.inset_clear, painter.hud_px = panel_width_px(painter.size), True, 8
        snap = make_snapshot([[0.01, 0.01]], [0.002], container=container)
        bounds = painter.bounds_for(snap)
        left, top, right, bottom = painter.inset_box_px()
        walls = np.asarray(snap.walls, dtype=np.float64).reshape(-1, 2, 2)
        s = np.linspace(0.0, 1.0, 201)[:, None]
        pts = np.concatenate([w[0] + s * (w[1] - w[0]) for w in walls])
        px = canvas_to_pixel(world_to_canvas(pts, bounds, painter.size), painter.size)
        inside = (px[:, 0] >= left - 2) & (px[:, 0] <= right + 2) & (px[:, 1] >= top - 2) & (px[:, 1] <= bottom + 2)
        assert not inside.any(), f"container {container}: the inset covers a wall"
        assert px[:, 0].max() <= 1600 - painter.right_px and px[:, 1].min() >= 0, "and the panel covers nothing"


def test_centres_copied_on_the_device_are_the_hosts_map(ti_cpu):
    """The live window's centres, copied from the engine's position field by a kernel, are the
    canvas points world_to_canvas gives (to float32), and follow the field without a snapshot."""
    from test_render import make_snapshot
    from workbench.render import world_to_canvas
    rng = np.random.default_rng(5)
    pos = rng.uniform(0.0, 0.05, (500, 2))
    snap = make_snapshot(pos, 0.001)
    painter = ScenePainter((1600, 900))
    bounds = painter.bounds_for(snap)
    host = painter.centres(snap, bounds).to_numpy()
    src = ti.Vector.field(2, ti.f64, shape=500)
    src.from_numpy(pos)
    painter.positions_field = src
    device = painter.centres(snap, bounds).to_numpy()
    exact = world_to_canvas(pos, bounds, painter.size)
    assert np.allclose(device, exact, rtol=0, atol=2e-7) and np.allclose(host, exact, rtol=0, atol=2e-7)
    src.from_numpy(pos + 0.01)
    moved = painter.centres(snap, bounds).to_numpy()
    assert np.allclose(moved, world_to_canvas(pos + 0.01, bounds, painter.size), rtol=0, atol=2e-7)


def test_auto_chunks_hold_the_frame_budget(state):
    """Auto: as many of the session's fixed chunks as the drawing leaves of 1/30 s (at least one);
    i doubles a fixed speed up to 64, then goes back to auto."""
    from workbench.viewer import auto_chunks
    assert auto_chunks(draw_s=0.010, chunk_s=0.002) == 11      # (1/30 - 0.010) / 0.002 = 11.7
    assert auto_chunks(draw_s=0.050, chunk_s=0.020) == 1, "drawing alone over budget: one chunk a frame"
    assert auto_chunks(draw_s=0.001, chunk_s=1e-5) == 64
    state.auto_speed = True
    state.handle("i")
    assert not state.auto_speed and state.speed == 2
    for _ in range(5):
        state.handle("i")
    assert state.speed == 64 and not state.auto_speed
    state.handle("i")
    assert state.auto_speed
