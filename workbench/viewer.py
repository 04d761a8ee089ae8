"""The live window: a session drawn with the offscreen renderer's code
(:class:`workbench.render.ScenePainter`) left of an ImGui control panel.

Run controls (pause, one chunk, speed in chunks per frame, restart), live physics through
workbench.live / workbench.actions (gravity, restitution, friction, Young's modulus with the
time step re-derived, ICA coats and coat factor, release now, an SAA ramp from the current
gravity), the stage and what it waits for, picking a grain (left click), the camera (z and w
zoom, arrows or a right-button drag pan, h fits), saving the session as a preset, recording
frames and a movie, exporting. Keys: KEY_HELP. Taichi 1.7's GGUI reports no mouse wheel and
no digit or punctuation keys, so zoom and speed are on letters and panel controls.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Protocol

import numpy as np
import taichi as ti

from workbench.protocols import Ramp
from workbench.render import (ScenePainter, canvas_to_world, destroy_window, open_window, quiet_taichi,
                              require_vulkan)
from workbench.snapshot import Snapshot

PANEL_WIDTH_PX = 360                       # the panel's band on the right (the scene is drawn left of it)
KEY_HELP = ("keys: space pause/resume, n step, i speed x2, u restart",
            "g b gravity, e d restitution, f v friction,", "y t Young x2 /2, k coats, l j coat factor,",
            "r release, a SAA ramp on/off, s save, x export,", "o record, c coats drawn, m colour, p frame,",
            "z w zoom, arrows or right drag pan, h fit,", "left click pick a grain, q quit")
PROFILE_ROWS = 12                          # rows of the packed bed's phi(y) profile shown in the panel
ZOOM_STEP = 1.25                           # '=' / '-' zoom by this
PAN_STEP = 0.1                             # arrow keys pan by this fraction of the view
GRAVITY_STEP, YOUNG_STEP = 1.25, 2.0       # g/b, y/t multiply or divide by these
RESTITUTION_STEP, FRICTION_STEP, COAT_STEP = 0.05, 0.1, 0.5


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
    """Key-driven state of the viewer (pure Python, no window).

    View keys change the drawing; session keys queue `commands` ((name, value) pairs) that the
    window loop hands to a live session (workbench.live.LiveSession) after the frame's chunk.
    """

    SESSION_KEYS = {"g": ("gravity_factor", GRAVITY_STEP), "b": ("gravity_factor", 1 / GRAVITY_STEP),
                    "e": ("restitution", RESTITUTION_STEP), "d": ("restitution", -RESTITUTION_STEP),
                    "f": ("friction", FRICTION_STEP), "v": ("friction", -FRICTION_STEP),
                    "y": ("young", YOUNG_STEP), "t": ("young", 1 / YOUNG_STEP),
                    "l": ("coat_factor", COAT_STEP), "j": ("coat_factor", -COAT_STEP),
                    "k": ("coats", None), "r": ("release", None), "a": ("saa_ramp", None),
                    "s": ("save", None), "x": ("export", None), "u": ("restart", None)}

    def __init__(self, painter: ScenePainter, out_dir: Path):
        self.painter = painter
        self.out_dir = Path(out_dir)
        self.paused = False
        self.quit = False
        self.step_once = False
        self.save_requested = False
        self.saved: list[Path] = []
        self.commands: list[tuple[str, object]] = []
        self.speed = 1                      # chunks per drawn frame
        self.recording = False
        self.fit_requested = False
        self.zoom_request: float | None = None
        self.message = ""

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
        elif key == "i":                    # GGUI reports letters, arrows and a few others only
            self.speed = 1 if self.speed >= 64 else 2 * self.speed
        elif key == "o":
            self.recording = not self.recording
        elif key in ("z", "w"):
            self.zoom_request = ZOOM_STEP if key == "z" else 1 / ZOOM_STEP   # about the cursor (the loop)
        elif key == "h":
            self.fit_requested = True
        elif key in (ti.ui.LEFT, ti.ui.RIGHT, ti.ui.UP, ti.ui.DOWN):
            dx = {ti.ui.LEFT: -1, ti.ui.RIGHT: 1}.get(key, 0)
            dy = {ti.ui.DOWN: -1, ti.ui.UP: 1}.get(key, 0)
            self.pan_fraction(dx * PAN_STEP, dy * PAN_STEP)
        elif key in self.SESSION_KEYS:
            self.commands.append(self.SESSION_KEYS[key])

    def zoom(self, factor: float, about=None) -> None:
        """Zoom the view by `factor` about the world point `about` (default the view's centre)."""
        b = self.painter.bounds
        if b is None:
            return
        x0, y0, x1, y1 = b
        cx, cy = about if about is not None else (0.5 * (x0 + x1), 0.5 * (y0 + y1))
        self.painter.bounds = (cx + (x0 - cx) / factor, cy + (y0 - cy) / factor,
                               cx + (x1 - cx) / factor, cy + (y1 - cy) / factor)

    def pan_fraction(self, fx: float, fy: float) -> None:
        b = self.painter.bounds
        if b is not None:
            self.pan((b[2] - b[0]) * fx, (b[3] - b[1]) * fy)

    def pan(self, dx: float, dy: float) -> None:
        """Move the view by (dx, dy) metres."""
        b = self.painter.bounds
        if b is not None:
            self.painter.bounds = (b[0] + dx, b[1] + dy, b[2] + dx, b[3] + dy)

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


def command_value(session, name: str, factor):
    """The value a session key asks for, from the session's current settings."""
    ctl = session.run.ctl
    if name == "gravity_factor":
        return ctl.gravity_factor * factor
    if name == "restitution":
        return min(1.0, max(0.01, round(ctl.restitution + factor, 4)))
    if name == "friction":
        return max(0.0, round(ctl.friction + factor, 4))
    if name == "young":
        return ctl.young * factor
    if name == "coat_factor":
        proto = session.run.protocol
        now = proto.params.coat_factor * proto.overrides.get("coat_factor", 1.0)
        return max(COAT_STEP, now + factor)
    if name == "coats":
        return not session.run.protocol.overrides.get("coats", True)
    if name == "saa_ramp":   # on: from the current gravity to 1 g over the preset's ramp time; off: stop
        running = isinstance(session.run.protocol.overrides.get("gravity_factor"), Ramp)
        return 0.0 if running else max(session.preset.protocol.saa.ramp_time, 0.1)
    return None


def run_command(session, state: ViewerState, name: str, factor) -> None:
    """One queued command: a live action (workbench.actions) or save / export / restart."""
    try:
        if name == "save":
            state.message = f"saved {session.save()}"
        elif name == "export":
            paths = session.export(("vtk", "csv"))
            state.message = f"exported {len(paths)} files under {session.saves[-1]}"
        elif name == "restart":
            session.restart()
            state.message = "restarted from the preset"
        elif name == "pour":
            session.act("pour", factor)          # the group index rides where a key's factor does
            state.message = f"poured group {factor}: {session.run.bed.n_clusters} grains"
        else:
            value = command_value(session, name, factor)
            session.act(name, value)
            state.message = f"{name} = {value}" if value is not None else name
    except ValueError as exc:
        state.message = str(exc)


def _panel(window, painter: ScenePainter, state: ViewerState, snapshot: Snapshot, info, session, rates) -> None:
    """The control panel, in its own band on the right: run state, live values, controls, keys."""
    width_px, height_px = painter.size
    x = 1.0 - PANEL_WIDTH_PX / width_px
    live = hasattr(session, "act")
    with window.get_gui().sub_window("packing workbench", x, 0.0, PANEL_WIDTH_PX / width_px, 1.0) as gui:
        for line in (field for group in painter.hud_fields(snapshot, info) for field in group):
            gui.text(line)
        done = session.done
        gui.text(("done" if done else ("paused" if state.paused else "running"))
                 + f"   {rates[0]:.0f} steps/s   {rates[1]:.1f} frames/s   x{state.speed} chunks/frame")
        if gui.button("pause / play (space)"):
            state.paused = not state.paused
        if gui.button("one chunk (n)"):
            state.step_once = state.paused
        if live:
            _live_controls(gui, session, state)
        state.speed = max(1, min(64, gui.slider_int("chunks per frame (i)", state.speed, 1, 64)))
        for label, factor in (("zoom in (z)", ZOOM_STEP), ("zoom out (w)", 1 / ZOOM_STEP)):
            if gui.button(label):
                state.zoom(factor)
        if gui.button("fit view (h)"):
            state.fit_requested = True
        if gui.button("record (o): " + ("on" if state.recording else "off")):
            state.recording = not state.recording
        if state.saved:
            gui.text(f"frame {state.saved[-1].name}")
        if state.message:
            gui.text(state.message[-60:])
        for text in KEY_HELP:
            gui.text(text)


def _slider(gui, label: str, now: float, lo: float, hi: float) -> float | None:
    """An ImGui float slider showing `now`; the value the user moved it to, else None.

    ImGui holds float32: a slider the user did not touch returns `now` rounded to float32,
    which must not count as a change (it would override the plan every frame)."""
    shown = float(np.float32(now))
    got = float(np.float32(gui.slider_float(label, shown, lo, hi)))
    return got if got != shown else None


def _live_controls(gui, session, state: ViewerState) -> None:
    """Sliders and buttons of the live actions (each goes through session.act)."""
    ctl, proto = session.run.ctl, session.run.protocol
    for line in session.status():
        gui.text(line[:64])
    changes = []
    for name, label, now, lo, hi, to_value in (
            ("gravity_factor", "gravity x g", ctl.gravity_factor, 0.1, 20.0, float),
            ("restitution", "restitution", ctl.restitution, 0.01, 1.0, float),
            ("friction", "friction", ctl.friction, 0.0, 1.5, float),
            ("young", "log10 Young (Pa)", math.log10(ctl.young), 4.0, 11.0, lambda v: 10.0 ** v)):
        moved = _slider(gui, label, now, lo, hi)
        if moved is not None:
            changes.append((name, to_value(moved)))
    if proto.ratio > 0:
        moved = _slider(gui, "coat factor", proto.params.coat_factor * proto.overrides.get("coat_factor", 1.0),
                        0.5, 6.0)
        if moved is not None:
            changes.append(("coat_factor", moved))
        coats = proto.overrides.get("coats", True)
        if gui.checkbox("coats on (k)", coats) != coats:
            changes.append(("coats", not coats))
    for name, value in changes:
        try:
            session.act(name, value)
        except ValueError as exc:
            state.message = str(exc)
    for k, g in enumerate(session.preset.grains):
        if g.placement in ("lattice", "random") and gui.button(f"pour another layer of group {k} ({g.shape}s)"):
            state.commands.append(("pour", k))
    for label, key in (("release now (r)", "r"), ("SAA ramp on/off (a)", "a"), ("save session (s)", "s"),
                       ("export vtk + csv (x)", "x"), ("restart (u)", "u")):
        if gui.button(label):
            state.commands.append(ViewerState.SESSION_KEYS[key])
    if session.picked is not None:
        info = session.grain_info(session.picked)
        gui.text(f"grain {info['grain']}: {info['contacts']} contacts, |v| {info['speed']:.3g} m/s")
        gui.text(f"  largest overlap {info['max_overlap_ratio']:.3g} r, coat {info['coat']:.3g} m")
    if session.done and session.structure is not None:
        s = session.structure
        gui.text(f"bulk phi {s['phi_bulk']:.4f} +- {s['phi_bulk_se']:.4f}, z_m {s['z_mechanical']:.2f}")
        if s["nematic_order"] is not None:
            gui.text(f"S {s['nematic_order']:.3f}, fabric anisotropy {s['fabric_anisotropy']:.3f}")
        gui.text("phi against height (top first):")
        for lo, hi, phi in s["profile"][::-1][:PROFILE_ROWS]:
            gui.text(f"  {1e3 * lo:7.1f}-{1e3 * hi:7.1f} mm  {phi:.3f}  " + "#" * int(round(20 * min(phi, 1.0))))


def _save_frame(window, state: ViewerState) -> None:
    """Write the frame being drawn (scene and panel) to the next ``view_NNNN.png``."""
    path = state.next_save_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    with quiet_taichi():
        window.save_image(str(path))
    state.saved.append(path)
    state.save_requested = False


def _cursor_world(window, painter: ScenePainter):
    """The cursor's position in world coordinates, m."""
    x, y = canvas_to_world(np.array(window.get_cursor_pos(), dtype=np.float64), painter.bounds, painter.size)
    return float(x), float(y)


def _stop_recording(state: ViewerState, frames: Path | None) -> None:
    if frames is not None and any(frames.glob("frame_*.png")):
        from workbench.movie import write_movie
        state.message = f"recorded {write_movie(frames, frames.parent / (frames.name + '.mp4'), fps=30)}"


def run_viewer(session: Session, size=(1280, 720), title: str = "packing workbench") -> list[Path]:
    """Show ``session`` live in a window until q / Escape or the window is closed.

    Each frame advances the session by `speed` chunks (``session.advance()``) unless paused or
    ``session.done``, applies the queued live commands (a live session only), then draws
    ``session.snapshot()`` left of the control panel. Raises :class:`DisplayUnavailable`
    without a display and :class:`workbench.render.RenderUnavailable` without Vulkan, both
    before any window exists. Returns the paths of the frames saved with p.
    """
    import time
    require_display()
    require_vulkan()
    painter = ScenePainter(size, inset=True)
    painter.right_px = PANEL_WIDTH_PX
    state = ViewerState(painter, session.out_dir)
    window = open_window(title, painter.size, show_window=True)
    frames_dir: Path | None = None
    frame_index = 0
    drag = None
    last, steps_then, frames_then, frames, rates = time.perf_counter(), _steps(session), 0, 0, (0.0, 0.0)
    started, steps_start = last, steps_then
    try:
        while window.running and not state.quit:
            shape = tuple(int(v) for v in window.get_window_shape())
            if shape != painter.size and min(shape) > 0:      # resized: keep the aspect, refit
                painter.size, painter.bounds = shape, None
            for event in window.get_events(ti.ui.PRESS):
                if event.key == ti.ui.LMB and hasattr(session, "pick") and painter.bounds is not None:
                    cx, _ = window.get_cursor_pos()
                    if cx * painter.size[0] < painter.size[0] - PANEL_WIDTH_PX:
                        x, y = _cursor_world(window, painter)
                        got = session.pick(x, y)
                        state.message = (f"picked grain {got['grain']}" if got else
                                         f"no grain at ({x:.4g}, {y:.4g}) m")
                elif event.key == ti.ui.RMB and painter.bounds is not None:
                    drag = _cursor_world(window, painter)
                else:
                    state.handle(event.key)
            for event in window.get_events(ti.ui.RELEASE):
                if event.key == ti.ui.RMB:
                    drag = None
            if drag is not None and painter.bounds is not None:     # drag with the right button: pan
                x, y = _cursor_world(window, painter)
                state.pan(drag[0] - x, drag[1] - y)
            if state.fit_requested:
                painter.bounds, state.fit_requested = None, False
            if state.zoom_request is not None and painter.bounds is not None:
                cx, _ = window.get_cursor_pos()
                over_scene = 0.0 <= cx * painter.size[0] < painter.size[0] - PANEL_WIDTH_PX
                state.zoom(state.zoom_request, _cursor_world(window, painter) if over_scene else None)
                state.zoom_request = None
            if state.should_advance(session):
                if hasattr(session, "chunks_per_frame"):
                    session.chunks_per_frame = state.speed
                session.advance()
            while state.commands and hasattr(session, "act"):
                run_command(session, state, *state.commands.pop(0))
            state.commands.clear()
            snapshot = session.snapshot()
            info = painter.draw_scene(window.get_canvas(), snapshot)
            now = time.perf_counter()
            if now - last > 0.5:            # steps/s and frames/s over the last half second
                steps_now = _steps(session)
                rates = ((steps_now - steps_then) / (now - last), (frames - frames_then) / (now - last))
                last, steps_then, frames_then = now, steps_now, frames
            _panel(window, painter, state, snapshot, info, session, rates)
            if state.save_requested:
                _save_frame(window, state)
            if state.recording:
                if frames_dir is None:
                    k = 0
                    while (state.out_dir / f"record_{k:03d}").exists():
                        k += 1
                    frames_dir, frame_index = state.out_dir / f"record_{k:03d}", 0
                    frames_dir.mkdir(parents=True, exist_ok=True)
                with quiet_taichi():
                    window.save_image(str(frames_dir / f"frame_{frame_index:06d}.png"))
                frame_index += 1
            elif frames_dir is not None:
                _stop_recording(state, frames_dir)
                frames_dir = None
            window.show()
            frames += 1
    finally:
        if frames_dir is not None:
            _stop_recording(state, frames_dir)
        destroy_window(window)
        wall = time.perf_counter() - started
        _write_rates(state.out_dir / "viewer_rates.json", {
            "frames": frames, "wall_s": wall, "frames_per_s": frames / wall if wall > 0 else None,
            "steps": _steps(session) - steps_start, "steps_per_s": (_steps(session) - steps_start) / wall if wall > 0 else None,
            "last_half_second": {"steps_per_s": rates[0], "frames_per_s": rates[1]},
            "size": list(painter.size), "elements": getattr(getattr(session, "run", None), "bed", None) and
            session.run.bed.n_elements})
    return state.saved


def _write_rates(path: Path, doc: dict) -> None:
    """viewer_rates.json: frames and steps per second over the window's life (for bench/live_window.py)."""
    import json
    from workbench.atomic import write_text
    try:
        write_text(path, json.dumps(doc, indent=2) + "\n")
    except OSError:
        pass


def _steps(session) -> int:
    run = getattr(session, "run", None)
    return run.s.steps if run is not None else 0
