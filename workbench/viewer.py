"""Interactive GGUI window that runs a session live and shows it with the offscreen renderer's
drawing code (:class:`workbench.render.ScenePainter`), plus an ImGui panel of live values.

Keys: space pause / resume, n one chunk while paused, c coats on / off, m next colour mode,
p save the frame to ``out_dir/view_NNNN.png``, q or Escape quit.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol

import taichi as ti

from workbench.render import ScenePainter, destroy_window, open_window, quiet_taichi, require_vulkan
from workbench.snapshot import Snapshot

PANEL_WIDTH_PX = 340                       # ImGui panel width (its font is ~7 px per character)
KEY_HELP = ("keys: space pause/resume, n step,", "c coats, m colour, p save, q quit")


class DisplayUnavailable(Exception):
    """There is no display to open a window on (no DISPLAY or WAYLAND_DISPLAY)."""


class Session(Protocol):
    """What the viewer drives: a run that advances in chunks and can be looked at."""
    done: bool
    out_dir: Path

    def snapshot(self) -> Snapshot: ...

    def advance(self) -> None: ...


def require_display() -> None:
    """Raise :class:`DisplayUnavailable` unless a display is set.

    GLFW terminates the interpreter when it finds no display, so this must run before any
    visible window is created.
    """
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise DisplayUnavailable(
            "the viewer needs a display and neither DISPLAY nor WAYLAND_DISPLAY is set; run it on a "
            "desktop, over ssh -X, or under a virtual display (xvfb-run -a workbench view PRESET), or use "
            "'workbench run' for headless frames and a movie")


class ViewerState:
    """Key-driven state of the viewer (pure Python, no window)."""

    def __init__(self, painter: ScenePainter, out_dir: Path):
        self.painter = painter
        self.out_dir = Path(out_dir)
        self.paused = False
        self.quit = False
        self.step_once = False
        self.save_requested = False
        self.saved: list[Path] = []

    def handle(self, key: str) -> None:
        """Apply one key press."""
        if key == ti.ui.SPACE:
            self.paused = not self.paused
        elif key == "n":
            self.step_once = self.paused
        elif key == "c":
            self.painter.show_coats = not self.painter.show_coats
        elif key == "m":
            self.painter.cycle_color_mode()
        elif key == "p":
            self.save_requested = True
        elif key in ("q", ti.ui.ESCAPE):
            self.quit = True

    def should_advance(self, session: Session) -> bool:
        """Whether to advance the session this frame (consumes a pending single step)."""
        advance = not session.done and (not self.paused or self.step_once)
        self.step_once = False
        return advance

    def next_save_path(self) -> Path:
        """``out_dir/view_NNNN.png`` with the first number not yet used."""
        index = len(self.saved)
        while (self.out_dir / f"view_{index:04d}.png").exists():
            index += 1
        return self.out_dir / f"view_{index:04d}.png"


def _panel(window, painter: ScenePainter, state: ViewerState, snapshot: Snapshot, info, done: bool) -> None:
    """The ImGui panel (movable): live values, inset labels, run state and the keys."""
    lines = [field for group in painter.hud_fields(snapshot, info) for field in group]
    lines += [text for text, _, _ in painter.inset_labels(info)]
    lines.append("done" if done else ("paused" if state.paused else "running"))
    if state.saved:
        lines.append(f"saved {state.saved[-1].name}")
    lines += KEY_HELP
    width_px, height_px = painter.size
    width, height = min(0.5, PANEL_WIDTH_PX / width_px), min(0.95, (30 + 17 * len(lines)) / height_px)
    with window.get_gui().sub_window("run", 0.01, 0.01, width, height) as gui:
        for line in lines:
            gui.text(line)


def _save_frame(window, state: ViewerState) -> None:
    """Write the frame being drawn (scene and panel) to the next ``view_NNNN.png``."""
    path = state.next_save_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    with quiet_taichi():
        window.save_image(str(path))
    state.saved.append(path)
    state.save_requested = False


def run_viewer(session: Session, size=(1280, 720), title: str = "packing workbench") -> list[Path]:
    """Show ``session`` live in a window until q / Escape or the window is closed.

    Each frame advances the session by one chunk (``session.advance()``) unless paused or
    ``session.done``, then draws ``session.snapshot()``. Raises :class:`DisplayUnavailable`
    without a display and :class:`workbench.render.RenderUnavailable` without Vulkan, both
    before any window exists. Returns the paths of the frames saved with p.
    """
    require_display()
    require_vulkan()
    painter = ScenePainter(size, inset=True)
    state = ViewerState(painter, session.out_dir)
    window = open_window(title, painter.size, show_window=True)
    try:
        while window.running and not state.quit:
            for event in window.get_events(ti.ui.PRESS):
                state.handle(event.key)
            if state.should_advance(session):
                session.advance()
            snapshot = session.snapshot()
            info = painter.draw_scene(window.get_canvas(), snapshot)
            _panel(window, painter, state, snapshot, info, session.done)
            if state.save_requested:
                _save_frame(window, state)
            window.show()
    finally:
        destroy_window(window)
    return state.saved
