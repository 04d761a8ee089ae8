"""The live window: a session drawn with the offscreen renderer's code
(:class:`workbench.render.ScenePainter`) left of an ImGui control panel.

Run controls (pause, one chunk, speed in chunks per frame, fixed or adapted so that stepping and
drawing hold FRAME_BUDGET_S a frame, restart), live physics through
workbench.live / workbench.actions (gravity, restitution, friction, Young's modulus with the
time step re-derived, ICA coats and coat factor, release now, an SAA ramp from the current
gravity), the stage and what it waits for, picking a grain (left click), the camera (z and w
zoom, arrows or a right-button drag pan, h fits), saving the session as a preset, recording
frames and a movie, exporting. Keys: KEY_HELP. Taichi 1.7's GGUI reports no mouse wheel and
no digit or punctuation keys, so zoom and speed are on letters and panel controls.

A 3-D bed (a snapshot with (m, 3) positions) is drawn by workbench.viewer3d's Painter3D (the
spheres as workbench.render3d draws them, seen by its orbit camera) with the same loop, panel
and session keys; its camera's keys and drags are ViewerState3D's (KEY_HELP_3D): arrows or a
left drag orbit, a left click (no drag) picks the grain under the cursor (the nearest drawn
sphere along the camera's ray, workbench.viewer3d.pick_element), z / w or a right drag up / down
zoom, h refits, Tab the top view, c the cut-away, Return / BackSpace move the cut plane away
from / towards the camera, m the colour.
"""
from __future__ import annotations

import math
import os
import textwrap
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import taichi as ti

from workbench.render import (ESTAR_COLOR, MEASURE_WINDOW_COLOR, MUTED_TEXT_COLOR, PHI_COLOR, ScenePainter,
                              canvas_to_world, destroy_window, open_window, quiet_taichi, require_vulkan)
from workbench.snapshot import Snapshot
from workbench.viewer3d import (CLICK_PX, CUT_LIMIT, CUT_STEP, DRAG_AZIMUTH_DEG, DRAG_ELEVATION_DEG, DRAG_ZOOM,
                                ORBIT_STEP_DEG, TILT_STEP_DEG, Painter3D)
from workbench.viewer3d import ZOOM_STEP as ORBIT_ZOOM_STEP

PANEL_WIDTH_PX = 440                       # the panel's band on the right (the scene is drawn left of it) ...
PANEL_MAX_FRACTION = 0.45                  # ... at most this fraction of a narrow window's width
# ImGui's default font and style, measured on screenshots: 7 px a character, text rows 17 px,
# buttons, sliders and checkboxes 23 px, the title bar 19 px, 8 px padding round the window
CHAR_PX, TEXT_ROW_PX, WIDGET_ROW_PX, TITLE_PX, PAD_PX = 7, 17, 23, 19, 8
KEY_HELP = ("keys: space pause/resume, n one chunk, i chunks per frame x2 (past 64: auto), u restart, g b gravity, "
            "e d restitution, f v friction, y t Young x2 /2, k coats, l j coat factor, r release, "
            "a SAA ramp on/off, s save, x export, o record, c coats drawn, m colour, p frame, "
            "z w zoom, arrows or right drag pan, h fit, left click pick a grain, q quit")
KEY_HELP_3D = ("keys: space pause/resume, n one chunk, i chunks per frame x2 (past 64: auto), u restart, g b gravity, "
               "e d restitution, f v friction, y t Young x2 /2, k coats, l j coat factor, r release, "
               "a SAA ramp on/off, s save, x export, o record, p frame, m colour, arrows or left drag orbit, "
               "left click pick a grain, z w or right drag zoom, h fit, Tab top view, c cut-away, "
               "Return BackSpace move the cut, q quit")
FRAME_BUDGET_S = 1 / 30                    # auto chunks per frame: stepping and drawing within this
RATE_WINDOW_S = 1.0                        # the rates shown are over this last stretch of wall time
MESSAGE_ROWS = 2                           # the last message, wrapped to at most this many rows
PROFILE_ROWS = 8                           # rows of the packed bed's phi(y) profile shown in the panel
ZOOM_STEP = 1.25                           # '=' / '-' zoom by this
PAN_STEP = 0.1                             # arrow keys pan by this fraction of the view
GRAVITY_STEP, YOUNG_STEP = 1.25, 2.0       # g/b, y/t multiply or divide by these
RESTITUTION_STEP, FRICTION_STEP, COAT_STEP = 0.05, 0.1, 0.5


class DisplayUnavailable(Exception):
    """There is no display to open a window on (no DISPLAY or WAYLAND_DISPLAY)."""


class SessionLike(typing.Protocol):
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
        self.auto_speed = False             # chunks per frame adapted to the frame budget (the loop)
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
            if self.speed >= 64 and not self.auto_speed:      # 1, 2, 4, ... 64, then auto
                self.auto_speed, self.speed = True, 1
            else:
                self.auto_speed, self.speed = False, min(64, 2 * self.speed)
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

    def should_advance(self, session: SessionLike) -> bool:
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


@dataclass
class Drag3D:
    """A mouse button held over the 3-D scene: which, where it went down and where the cursor was
    last (window fractions, y up), and whether it has left CLICK_PX of where it went down (a drag)."""
    button: object
    start: tuple
    last: tuple
    moved: bool = False


class ViewerState3D(ViewerState):
    """The viewer's key-driven state for a 3-D bed: the orbit camera's keys and drags move the
    painter's camera (workbench.viewer3d.Painter3D); the session keys are the 2-D viewer's.

    The mouse (:meth:`press`, :meth:`move`, :meth:`release`): a button moved past CLICK_PX from
    where it went down drags (left: orbit, right: zoom) by the whole motion from there; a left
    press released before that is a click, which picks where it went down.
    """

    drag: Drag3D | None = None

    def press(self, button, cursor) -> None:
        """A mouse button went down over the scene at ``cursor`` (window fractions, y up)."""
        self.drag = Drag3D(button, tuple(cursor), tuple(cursor))

    def move(self, cursor) -> None:
        """The cursor is at ``cursor``: a held button past CLICK_PX orbits (left) or zooms (right)."""
        d = self.drag
        if d is None:
            return
        if not d.moved:
            w, h = self.painter.size
            if math.hypot((cursor[0] - d.start[0]) * w, (cursor[1] - d.start[1]) * h) <= CLICK_PX:
                return
            d.moved = True
        dx, dy = cursor[0] - d.last[0], cursor[1] - d.last[1]
        if dx or dy:
            if d.button == ti.ui.LMB:
                self.drag_orbit(dx, dy)
            else:
                self.drag_zoom(dy)
        d.last = tuple(cursor)

    def release(self, button, cursor):
        """``button`` went up at ``cursor``: the window point to pick at (where the left button
        went down) for a click, else None."""
        d = self.drag
        if d is None or button != d.button:
            return None
        self.move(cursor)
        self.drag = None
        return d.start if button == ti.ui.LMB and not d.moved else None

    def handle(self, key: str) -> None:
        p = self.painter
        if key in (ti.ui.LEFT, ti.ui.RIGHT):
            p.orbit = p.orbit.orbited(ORBIT_STEP_DEG if key == ti.ui.RIGHT else -ORBIT_STEP_DEG, 0.0)
        elif key in (ti.ui.UP, ti.ui.DOWN):
            p.orbit = p.orbit.orbited(0.0, TILT_STEP_DEG if key == ti.ui.UP else -TILT_STEP_DEG)
        elif key in ("z", "w"):
            p.orbit = p.orbit.zoomed(ORBIT_ZOOM_STEP if key == "z" else 1.0 / ORBIT_ZOOM_STEP)
        elif key == "h":
            p.fit()
        elif key == ti.ui.TAB:
            p.toggle_top()
        elif key == "c":
            p.toggle_cut()
        elif key in (ti.ui.RETURN, ti.ui.BACKSPACE):      # Return: away from the camera (a deeper cut)
            p.move_cut(-CUT_STEP if key == ti.ui.RETURN else CUT_STEP)
        else:
            super().handle(key)

    def drag_orbit(self, dx: float, dy: float) -> None:
        """A left drag by (dx, dy) window fractions (y up): the scene turns with the cursor."""
        self.painter.orbit = self.painter.orbit.orbited(-DRAG_AZIMUTH_DEG * dx, -DRAG_ELEVATION_DEG * dy)

    def drag_zoom(self, dy: float) -> None:
        """A right drag by dy window fractions (y up): up zooms in."""
        self.painter.orbit = self.painter.orbit.zoomed(DRAG_ZOOM ** dy)


def camera_rows(painter: Painter3D, chars: int) -> list["Row"]:
    """The 3-D panel's camera rows: where it looks from, the top view, the cut-away and its plane,
    the colour."""
    rows = [Row("text", line) for line in wrap(f"camera: {painter.view_name()}", chars)]
    rows += [Row("button", "top view (Tab): " + ("on" if painter.orbit.top else "off"), on=painter.toggle_top),
             Row("button", "cut-away (c): " + ("on" if painter.cut else "off"), on=painter.toggle_cut)]
    if painter.cut and not painter.orbit.top:
        rows.append(Row("slider", "cut plane", now=painter.cut_offset, lo=-CUT_LIMIT, hi=CUT_LIMIT,
                        on=painter.set_cut))
    rows.append(Row("button", f"colour (m): {painter.color_mode}", on=painter.cycle_color_mode))
    return rows


def auto_chunks(draw_s: float, chunk_s: float, budget_s: float = FRAME_BUDGET_S) -> int:
    """Chunks a frame that keep stepping plus drawing within the frame budget: as many chunks
    of `chunk_s` as the time the drawing (`draw_s`) leaves, at least 1, at most 64. The chunks
    themselves are the session's fixed ones, so a replay steps alike whatever was drawn."""
    if not chunk_s > 0:
        return 1
    return int(max(1, min(64, (budget_s - draw_s) // chunk_s)))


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
        return max(COAT_STEP, session.run.protocol.coat_factor + factor)
    if name == "coats":
        return not session.run.protocol.coats_on
    if name == "saa_ramp":   # on: from the current gravity to 1 g over the preset's ramp time; off: stop
        return 0.0 if session.run.protocol.ramping else max(session.preset.protocol.saa.ramp_time, 0.1)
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


@dataclass
class Row:
    """One row of the control panel: text, or a widget that calls `on` when the user uses it
    (a button: on(); a slider or checkbox: on(the new value))."""
    kind: str                                # text, button, slider, slider_int, checkbox
    label: str
    color: tuple | None = None               # text: RGB in [0, 1] (None: ImGui's own)
    now: object = None                       # a slider's or checkbox's current value
    lo: float = 0.0
    hi: float = 1.0
    on: Callable | None = None


def panel_width_px(size) -> int:
    """The panel's width in pixels for a window of `size` (W, H)."""
    return int(min(PANEL_WIDTH_PX, PANEL_MAX_FRACTION * size[0]))


def panel_chars(size) -> int:
    """The characters a panel row holds without being cut at its right edge."""
    return (panel_width_px(size) - 2 * PAD_PX) // CHAR_PX


def panel_height_px(rows: list[Row]) -> int:
    """The height the rows take in the panel, title bar and padding included, px."""
    return TITLE_PX + 2 * PAD_PX + sum(TEXT_ROW_PX if r.kind == "text" else WIDGET_ROW_PX for r in rows)


def wrap(text: str, chars: int) -> list[str]:
    """`text` broken into rows of at most `chars` characters (at spaces where it can)."""
    return textwrap.wrap(text, chars, subsequent_indent="  ", break_on_hyphens=False) or [""]


def pack(fields: list[str], chars: int, sep: str = ",  ") -> list[str]:
    """Fields joined by `sep` into as few rows of at most `chars` characters as fit whole fields."""
    rows: list[str] = []
    for f in fields:
        if rows and len(rows[-1]) + len(sep) + len(f) <= chars:
            rows[-1] += sep + f
        else:
            rows.extend(wrap(f, chars))
    return rows


def rate_line(session, state: ViewerState, rates) -> str:
    """The one line of rates: steps and frames per second (over the last second), chunks a frame."""
    p = getattr(session, "preset", None)
    chunk = f" x {p.engine.chunk_steps} steps" if p is not None else " chunks"
    mode = "done" if session.done else ("paused" if state.paused else "running")
    speed = f"{state.speed}{chunk}" + (" (auto)" if state.auto_speed else "")
    return f"{mode}: {rates[0]:.0f} steps/s, {rates[1]:.1f} frames/s, {speed} a frame"


def legend_rows(info, snapshot: Snapshot, chars: int) -> list[Row]:
    """What the inset's curves and the amber outline are, in their own colours."""
    rows = []
    if info.t_range is None:
        rows.append(Row("text", "inset (top right): no history yet", MUTED_TEXT_COLOR))
    else:
        rows.append(Row("text", f"inset (top right) against t {info.t_range[0]:.3g}-{info.t_range[1]:.3g} s:",
                        MUTED_TEXT_COLOR))
        if info.phi_range is not None:
            rows.append(Row("text", f"  orange: phi, {info.phi_range[0]:.3f} to {info.phi_range[1]:.3f}", PHI_COLOR))
        if info.log_e_range is not None:
            rows.append(Row("text", f"  blue: log10 E*, {info.log_e_range[0]:.1f} to {info.log_e_range[1]:.1f}",
                            ESTAR_COLOR))
        if np.size(snapshot.history.get("stage_t", ())):
            rows.append(Row("text", "  grey verticals: stage changes", MUTED_TEXT_COLOR))
    if snapshot.window[2] > 0 and snapshot.window[3] > 0:
        rows += [Row("text", line, MEASURE_WINDOW_COLOR)
                 for line in wrap("amber outline: the measurement window (phi and E* are measured there)", chars)]
    return rows


def panel_rows(painter: ScenePainter, state: ViewerState, snapshot: Snapshot, info, session, rates) -> list[Row]:
    """The control panel, top to bottom: what the run is at, the run controls, the live actions
    (a live session), the legend, the view controls, the last message and the keys."""
    chars = panel_chars(painter.size)
    text = [Row("text", line) for line in pack([f for group in painter.hud_fields(snapshot, info) for f in group],
                                                chars)]
    rows = text + [Row("text", line) for line in wrap(rate_line(session, state, rates), chars)]

    def toggle_pause():
        state.paused = not state.paused

    def step_once():
        state.step_once = state.paused

    def set_speed(v):
        state.speed, state.auto_speed = max(1, min(64, int(v))), False

    def auto():
        state.auto_speed = not state.auto_speed

    rows += [Row("button", "pause / play (space)", on=toggle_pause), Row("button", "one chunk (n)", on=step_once),
             Row("slider_int", "chunks/frame (i)", now=state.speed, lo=1, hi=64, on=set_speed),
             Row("button", f"auto chunks per frame, a frame in 1/{1 / FRAME_BUDGET_S:.0f} s: "
                 + ("on" if state.auto_speed else "off"), on=auto)]
    if hasattr(session, "act"):
        rows += live_rows(session, state, chars)
    three_d = isinstance(painter, Painter3D)
    rows += camera_rows(painter, chars) if three_d else legend_rows(info, snapshot, chars)

    def fit():
        state.fit_requested = True

    def record():
        state.recording = not state.recording

    rows += [Row("button", "fit view (h)", on=fit),
             Row("button", "record (o): " + ("on" if state.recording else "off"), on=record)]
    if state.saved:
        rows.append(Row("text", f"frame {state.saved[-1].name}"[:chars]))
    if state.message:
        rows += [Row("text", line) for line in wrap(state.message, chars)[-MESSAGE_ROWS:]]
    rows += [Row("text", line, MUTED_TEXT_COLOR) for line in wrap(KEY_HELP_3D if three_d else KEY_HELP, chars)]
    return rows


def _coated_stage(proto) -> bool:
    """Whether the protocol's current stage has imaginary coats to switch or scale."""
    st = proto.current
    return proto.ratio > 0 and (st.coat > 0 or (st.coat_end or 0) > 0)


def live_rows(session, state: ViewerState, chars: int) -> list[Row]:
    """The live actions' rows (each goes through session.act), the picked grain and, once packed,
    the bed's structure. Only what can act now is shown: the release while a later stage
    exists, the coats while the stage has them, the SAA ramp while gravity is off 1 g or ramping."""
    ctl, proto = session.run.ctl, session.run.protocol
    rows = [Row("text", line) for status in session.status() for line in wrap(status, chars)]

    def act(name, to_value=lambda v: v):
        def on(v=None):
            try:
                session.act(name, to_value(v))
            except ValueError as exc:
                state.message = str(exc)
        return on

    def queue(key):
        return lambda: state.commands.append(ViewerState.SESSION_KEYS[key])

    if not session.done:
        for name, label, now, lo, hi, to_value in (
                ("gravity_factor", "gravity x g", ctl.gravity_factor, 0.1, 20.0, float),
                ("restitution", "restitution", ctl.restitution, 0.01, 1.0, float),
                ("friction", "friction", ctl.friction, 0.0, 1.5, float),
                ("young", "log10 Young, Pa", math.log10(ctl.young), 4.0, 11.0, lambda v: 10.0 ** v)):
            rows.append(Row("slider", label, now=now, lo=lo, hi=hi, on=act(name, to_value)))
        if _coated_stage(proto):
            rows.append(Row("slider", "coat factor", now=proto.coat_factor,
                            lo=0.5, hi=6.0, on=act("coat_factor")))
            rows.append(Row("checkbox", "coats on (k)", now=proto.coats_on,
                            on=act("coats", bool)))
        for k, g in enumerate(session.preset.grains):
            if g.placement in ("lattice", "random") and session.run.rain is None:   # Run.pour's groups
                rows.append(Row("button", f"pour another layer of group {k} ({g.shape}s)",
                                on=lambda k=k: state.commands.append(("pour", k))))
        if not proto.last_stage:
            rows.append(Row("button", f"release now: end stage {proto.stage} (r)", on=queue("r")))
        ramping = proto.ramping
        if ramping or ctl.gravity_factor != 1.0:
            rows.append(Row("button", "stop the SAA ramp (a)" if ramping else "SAA ramp to 1 g (a)", on=queue("a")))
    rows += [Row("button", "save session (s)", on=queue("s")), Row("button", "export vtk + csv (x)", on=queue("x")),
             Row("button", "restart (u)", on=queue("u"))]
    if session.picked is not None:
        info = session.grain_info(session.picked)
        rows += [Row("text", line) for line in pack(
            [f"grain {info.grain}: {info.contacts} contacts", f"|v| {info.speed:.3g} m/s",
             f"largest overlap {info.max_overlap_ratio:.3g} r", f"coat {info.coat:.3g} m"], chars)]
    if session.done and session.structure is not None:
        st = session.structure
        se = f" +- {st['phi_bulk_se']:.4f}" if st["phi_bulk_se"] is not None else ""   # None: one 3-D slab
        fields = [f"bulk phi {st['phi_bulk']:.4f}{se}", f"z_m {st['z_mechanical']:.2f}"]
        if st["nematic_order"] is not None:
            fields += [f"S {st['nematic_order']:.3f}", f"fabric anisotropy {st['fabric_anisotropy']:.3f}"]
        rows += [Row("text", line) for line in pack(fields, chars)]
        profile = st["profile"][::-1]
        rows.append(Row("text", f"phi against height, top {min(len(profile), PROFILE_ROWS)} of {len(profile)} bins:"))
        bar = max(1, chars - 32)
        for lo, hi, phi in profile[:PROFILE_ROWS]:
            rows.append(Row("text", f"  {1e3 * lo:7.1f}-{1e3 * hi:7.1f} mm  {phi:.3f}  "
                                    + "#" * int(round(bar * min(max(phi, 0.0), 1.0)))))
    return rows


def _panel(window, painter: ScenePainter, rows: list[Row]) -> None:
    """Draw the panel's rows in its own band on the right and act on the widgets used."""
    width_px, _ = painter.size
    band = panel_width_px(painter.size)
    with window.get_gui().sub_window("packing workbench", 1.0 - band / width_px, 0.0, band / width_px, 1.0) as gui:
        for row in rows:
            if row.kind == "text":
                gui.text(row.label, color=row.color)
            elif row.kind == "button":
                if gui.button(row.label):
                    row.on()
            elif row.kind == "slider":
                # ImGui holds float32: an untouched slider returns `now` rounded to float32, which
                # must not count as a change (it would override the plan every frame)
                shown = float(np.float32(row.now))
                got = float(np.float32(gui.slider_float(row.label, shown, row.lo, row.hi)))
                if got != shown:
                    row.on(got)
            elif row.kind == "slider_int":
                got = gui.slider_int(row.label, int(row.now), int(row.lo), int(row.hi))
                if got != row.now:
                    row.on(got)
            elif row.kind == "checkbox":
                got = bool(gui.checkbox(row.label, bool(row.now)))
                if got != row.now:
                    row.on(got)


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


def _events_2d(window, painter: ScenePainter, state: ViewerState, session, drag):
    """The 2-D scene's mouse and keys: a left click picks a grain, a right drag pans, z / w zoom
    about the cursor, h fits; other keys go to ``state``. Returns the drag's anchor (None: none)."""
    for event in window.get_events(ti.ui.PRESS):
        if event.key == ti.ui.LMB and hasattr(session, "pick") and painter.bounds is not None:
            cx, _ = window.get_cursor_pos()
            if cx * painter.size[0] < painter.size[0] - painter.right_px:
                x, y = _cursor_world(window, painter)
                got = session.pick(x, y)
                state.message = (f"picked grain {got.grain}" if got is not None else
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
        over_scene = 0.0 <= cx * painter.size[0] < painter.size[0] - painter.right_px
        state.zoom(state.zoom_request, _cursor_world(window, painter) if over_scene else None)
        state.zoom_request = None
    return drag


def _events_3d(window, painter, state: ViewerState3D, session) -> None:
    """The 3-D scene's mouse and keys (workbench.viewer3d): a left click over the scene picks a
    grain (the nearest drawn sphere along the camera's ray through the cursor), a left drag orbits,
    a right drag zooms (ViewerState3D's press, move, release); keys go to ``state``."""
    cursor = tuple(float(v) for v in window.get_cursor_pos())     # window fractions, y up
    over_scene = 0.0 <= cursor[0] * painter.size[0] < painter.size[0] - painter.right_px
    for event in window.get_events(ti.ui.PRESS):
        if event.key in (ti.ui.LMB, ti.ui.RMB):
            if over_scene:
                state.press(event.key, cursor)
        else:
            state.handle(event.key)
    for event in window.get_events(ti.ui.RELEASE):
        click = state.release(event.key, cursor)
        if click is not None and hasattr(session, "pick_ray"):
            ray = painter.ray(click)
            if ray is not None:
                got = session.pick_ray(*ray, painter.cut_now())
                state.message = f"picked grain {got.grain}" if got is not None else "no grain under the cursor"
    state.move(cursor)
    if state.fit_requested:
        painter.fit()
        state.fit_requested = False


def _stop_recording(state: ViewerState, frames: Path | None) -> None:
    if frames is not None and any(frames.glob("frame_*.png")):
        from workbench.movie import write_movie
        state.message = f"recorded {write_movie(frames, frames.parent / (frames.name + '.mp4'), fps=30)}"


def run_viewer(session: SessionLike, size=(1280, 720), title: str = "packing workbench") -> list[Path]:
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
    three_d = session.snapshot().dimension == 3
    if three_d:                             # the orbit camera's scene (workbench.viewer3d)
        window = open_window(title, tuple(int(v) for v in size), show_window=True)
        painter = Painter3D(window, size)
        painter.right_px = panel_width_px(painter.size)
        state: ViewerState = ViewerState3D(painter, session.out_dir)
    else:
        painter = ScenePainter(size, inset=True)
        painter.right_px, painter.inset_clear = panel_width_px(painter.size), True
        painter.hud_px = PAD_PX            # the heads-up values are the panel's first rows here
        state = ViewerState(painter, session.out_dir)
        window = open_window(title, painter.size, show_window=True)
    frames_dir: Path | None = None
    frame_index = 0
    drag = None
    last, steps_then, frames_then, frames, rates = time.perf_counter(), _steps(session), 0, 0, (0.0, 0.0)
    started, steps_start = last, steps_then
    chunk_s = draw_s = 0.0                  # smoothed wall time of a chunk and of a frame's drawing, s
    state.auto_speed = hasattr(session, "chunks_per_frame")   # a live session: hold the frame budget
    painter.positions_field = None
    try:
        while window.running and not state.quit:
            shape = tuple(int(v) for v in window.get_window_shape())
            if three_d:
                if shape != painter.size and min(shape) > 0:
                    painter.resize(shape)
                    painter.right_px = panel_width_px(shape)
                _events_3d(window, painter, state, session)
            else:
                if shape != painter.size and min(shape) > 0:      # resized: keep the aspect, refit
                    painter.size, painter.bounds = shape, None
                    painter.right_px = panel_width_px(shape)
                drag = _events_2d(window, painter, state, session, drag)
            frame_start = time.perf_counter()
            stepped = 0.0
            if state.should_advance(session):
                if hasattr(session, "chunks_per_frame"):
                    session.chunks_per_frame = state.speed
                steps_before = _steps(session)
                session.advance()
                stepped = time.perf_counter() - frame_start
                if _steps(session) > steps_before:          # the time a chunk takes, smoothed
                    chunk_s = 0.7 * chunk_s + 0.3 * stepped / state.speed if chunk_s else stepped / state.speed
            while state.commands and hasattr(session, "act"):
                run_command(session, state, *state.commands.pop(0))
            state.commands.clear()
            world = getattr(getattr(session, "run", None), "world", None)
            painter.positions_field = getattr(world, "pos", None)    # new after a pour or restart
            snapshot = session.snapshot()
            info = painter.draw_scene(window.get_canvas(), snapshot)
            now = time.perf_counter()
            if now - last > RATE_WINDOW_S:  # the one steps/s and frames/s shown, over the last second
                steps_now = _steps(session)
                rates = ((steps_now - steps_then) / (now - last), (frames - frames_then) / (now - last))
                last, steps_then, frames_then = now, steps_now, frames
            _panel(window, painter, panel_rows(painter, state, snapshot, info, session, rates))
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
            drawn = time.perf_counter() - frame_start - stepped    # everything of the frame but stepping
            draw_s = 0.7 * draw_s + 0.3 * drawn if draw_s else drawn
            if state.auto_speed and chunk_s:
                state.speed = auto_chunks(draw_s, chunk_s)
    finally:
        if frames_dir is not None:
            _stop_recording(state, frames_dir)
        destroy_window(window)
        wall = time.perf_counter() - started
        _write_rates(state.out_dir / "viewer_rates.json", {
            "frames": frames, "wall_s": wall, "frames_per_s": frames / wall if wall > 0 else None,
            "steps": _steps(session) - steps_start, "steps_per_s": (_steps(session) - steps_start) / wall if wall > 0 else None,
            "last_second": {"steps_per_s": rates[0], "frames_per_s": rates[1]},
            "chunks_per_frame": state.speed, "auto_chunks": state.auto_speed,
            "chunk_s": chunk_s, "draw_s": draw_s,
            "size": list(painter.size), "dimension": 3 if three_d else 2,
            "elements": getattr(getattr(session, "run", None), "bed", None) and session.run.bed.n_elements})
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
