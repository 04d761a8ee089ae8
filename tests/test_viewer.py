"""The interactive viewer: key handling (pure), the display / Vulkan checks that must come
before any window, and a real window under Xvfb driven by xdotool.

Run as a script (``python tests/test_viewer.py view OUT_DIR``) this file opens the viewer on
a fake session; the Xvfb test does that in a subprocess.
"""
from __future__ import annotations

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

from workbench import render
from workbench.atomic import write_text
from workbench.render import COAT_COLOR, COLOR_MODES, RenderUnavailable, ScenePainter
from workbench.viewer import DisplayUnavailable, ViewerState, run_viewer

TITLE = "workbench viewer test"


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


def launch_viewer(out_dir: Path, attempts: int = 2):
    """Start the viewer script under a fresh Xvfb; return (process, X environment, window id).

    GLFW occasionally fails to connect to a just-started Xvfb ("cannot initialize GLFW") and the
    interpreter exits; such a launch is retried.
    """
    output = ""
    for _ in range(attempts):
        (out_dir / "display").unlink(missing_ok=True)
        proc = subprocess.Popen(["xvfb-run", "-a", "-s", "-screen 0 1280x800x24", "sh", "-c", LAUNCH, "sh",
                                 str(out_dir), sys.executable, __file__],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                                cwd=out_dir)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and proc.poll() is None:
            lines = (out_dir / "display").read_text().split("\n") if (out_dir / "display").is_file() else []
            if len(lines) >= 2 and lines[1]:
                env = {**os.environ, "DISPLAY": lines[0], "XAUTHORITY": lines[1]}
                window = xdotool(env, "search", "--name", TITLE).split("\n")[0]
                if window:
                    return proc, env, window
            time.sleep(0.1)
        output = stop(proc)
    pytest.fail(f"the viewer window did not appear in {attempts} launches; last output:\n{output}")


@pytest.mark.render
@pytest.mark.skipif(not (shutil.which("xvfb-run") and shutil.which("xdotool")), reason="needs xvfb-run and xdotool")
@pytest.mark.skipif(not render.vulkan_available(), reason="no Vulkan driver")
def test_viewer_window_pauses_steps_toggles_coats_saves_and_quits(tmp_path):
    proc, env, window = launch_viewer(tmp_path)

    def count() -> int:
        return read_int(tmp_path / "advances")

    try:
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

        xdotool(env, "key", "q")
        output, _ = proc.communicate(timeout=10)
    except BaseException:
        print("viewer output:\n" + stop(proc))
        raise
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
