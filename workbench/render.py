"""Headless GGUI rendering of snapshots: walls, grains at their true radii, imaginary coats,
a heads-up line and an inset plot of packing fraction and E* against time.

Layers, in drawing order: background, coats (a ring of thickness d_c in one
translucent-looking colour, behind the grains), grains, walls, measurement-window outline,
inset plot.
GGUI draws the geometry; the text (HUD line and inset labels) is drawn with Pillow onto the
read-back image, because ImGui text is missing on the first frame of a window.

Coordinates: the world is in metres with y up. The canvas is GGUI's: x in [0, 1] across the
width, y in [0, 1] from bottom to top, radii and line widths in fractions of the window
height. Images returned to callers are ordinary top-down uint8 RGB arrays of shape (H, W, 3).

Taichi must have been started by the caller (the CLI or a test); this module never calls
``ti.init``.
"""
from __future__ import annotations

import contextlib
import functools
import io
import math
import os
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import taichi as ti
from PIL import Image, ImageDraw, ImageFont

from workbench.atomic import write_bytes
from workbench.snapshot import Snapshot

COLOR_MODES = ("cluster", "speed", "contacts", "orientation", "stage")

BACKGROUND = (0.07, 0.08, 0.10)              # RGB in [0, 1]
WALL_COLOR = (0.85, 0.86, 0.88)
MEASURE_WINDOW_COLOR = (0.95, 0.75, 0.20)
COAT_TINT = (0.85, 0.88, 0.92)
COAT_ALPHA = 0.40                            # coats look like COAT_TINT at this opacity over the background
COAT_COLOR = tuple(float(b + COAT_ALPHA * (c - b)) for b, c in zip(BACKGROUND, COAT_TINT))
PANEL_COLOR = (0.13, 0.14, 0.17)
PANEL_EDGE_COLOR = (0.45, 0.47, 0.52)
PHI_COLOR = (1.00, 0.62, 0.20)
ESTAR_COLOR = (0.35, 0.80, 1.00)
TEXT_COLOR = (0.92, 0.93, 0.95)
MUTED_TEXT_COLOR = (0.62, 0.64, 0.68)

WALL_WIDTH_PX = 3.0
MEASURE_WINDOW_WIDTH_PX = 1.0
CURVE_WIDTH_PX = 1.5
MIN_COAT_PX = 1.5                            # a thinner coat ring is scaled up ...
TARGET_COAT_PX = 2.0                         # ... so that the thickest ring is about this wide,
MAX_COAT_TO_RADIUS = 0.5                     # ... but no widened coat is thicker than this x its radius
CONTACTS_MAX = 8                             # the "contacts" colour scale saturates here
INSET_SAMPLES = 256                          # points per inset curve (history is decimated to this)
MARGIN_FRACTION = 0.04                       # margin around the container, of its larger side

STAGE_COLORS = {    # one per stage name of the protocols' plans (workbench.protocols.STAGE_NAMES)
    "pour": (0.40, 0.70, 0.95),
    "ramp": (0.95, 0.55, 0.25),
    "hold": (0.65, 0.85, 0.35),
    "coated": (0.75, 0.50, 0.95),
    "shrinking": (0.95, 0.45, 0.65),
    "finishing": (0.95, 0.80, 0.30),
    "released": (0.35, 0.85, 0.75),
}


class RenderUnavailable(Exception):
    """Rendering cannot start on this machine (no Vulkan driver for GGUI)."""


VULKAN_HELP = (
    "GGUI rendering needs a Vulkan driver, and none was found. On a machine without a GPU "
    "install Mesa's software driver (Debian/Ubuntu: apt-get install libvulkan1 "
    "mesa-vulkan-drivers), or run with --no-render to skip rendering (frames, movie)."
)


@functools.lru_cache(maxsize=1)
def vulkan_available() -> bool:
    """True when Taichi was built with Vulkan and a Vulkan driver (e.g. Mesa lavapipe) loads."""
    try:
        from taichi._lib import core
        return bool(core.with_vulkan())
    except Exception:
        return False


def require_vulkan() -> None:
    """Raise :class:`RenderUnavailable` (with how to fix it) unless GGUI can render."""
    if not vulkan_available():
        raise RenderUnavailable(VULKAN_HELP)


def open_window(name: str, size: tuple[int, int], show_window: bool) -> "ti.ui.Window":
    """Create a GGUI window of ``size`` = (W, H) pixels, checking for Vulkan first."""
    require_vulkan()
    try:
        return ti.ui.Window(name, tuple(int(v) for v in size), show_window=show_window, vsync=show_window)
    except RuntimeError as exc:
        raise RenderUnavailable(f"{VULKAN_HELP} ({exc})") from exc


def destroy_window(window) -> None:
    """Destroy a GGUI window without leaving ImGui's ``imgui.ini`` behind.

    Destroying the ImGui context writes its window layout to ``imgui.ini`` in the working
    directory (offscreen windows too); a file that appears only then is removed again, and
    one that was there before is left alone.
    """
    ini = Path.cwd() / "imgui.ini"
    existed = ini.exists()
    window.destroy()
    if not existed:
        ini.unlink(missing_ok=True)


_LOG_LEVELS = ("trace", "debug", "info", "warn", "error", "critical")


@contextlib.contextmanager
def quiet_taichi():
    """Raise Taichi's log level to 'error' inside the block, then restore it.

    Around GGUI calls only: GGUI's own staging kernels, compiled under ``default_fp=f64``,
    warn "Assign may lose precision" for their float literals (harmless, our fields are
    f32), and every readback logs "Dumping image buffer" at 'info'.
    """
    level = next((name for name in _LOG_LEVELS if ti.is_logging_effective(name)), "warn")
    ti.set_logging_level("error")
    try:
        yield
    finally:
        ti.set_logging_level(level)


# --- world <-> canvas mapping (pure NumPy, no Taichi) -------------------------------------------


def _fit(bounds, size) -> tuple[float, float, float]:
    """(scale px/m, x offset px, y offset px) fitting ``bounds`` into ``size``, centred."""
    x0, y0, x1, y1 = (float(v) for v in bounds)
    width_px, height_px = (float(v) for v in size)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"bounds {tuple(bounds)} must satisfy x1 > x0 and y1 > y0")
    if width_px <= 0 or height_px <= 0:
        raise ValueError(f"size {tuple(size)} must be positive")
    scale = min(width_px / (x1 - x0), height_px / (y1 - y0))
    return scale, 0.5 * (width_px - (x1 - x0) * scale), 0.5 * (height_px - (y1 - y0) * scale)


def pixel_scale(bounds, size) -> float:
    """Pixels per metre when the world rectangle ``bounds`` is fitted into ``size`` = (W, H)."""
    return _fit(bounds, size)[0]


def world_to_canvas(points_m, bounds, size) -> np.ndarray:
    """Map world points (..., 2) in metres to GGUI canvas coordinates (..., 2).

    ``bounds`` = (x0, y0, x1, y1) is the world rectangle to show; it is scaled uniformly
    (aspect kept) to fit the window ``size`` = (W, H) pixels and centred in it. Canvas x runs
    over [0, 1] across the width, canvas y over [0, 1] from the bottom up.
    """
    points = np.asarray(points_m, dtype=np.float64)
    scale, off_x, off_y = _fit(bounds, size)
    out = np.empty(points.shape, dtype=np.float64)
    out[..., 0] = (off_x + (points[..., 0] - bounds[0]) * scale) / size[0]
    out[..., 1] = (off_y + (points[..., 1] - bounds[1]) * scale) / size[1]
    return out


def canvas_to_world(points_canvas, bounds, size) -> np.ndarray:
    """The inverse of :func:`world_to_canvas`: canvas coordinates (..., 2) to world points, m."""
    points = np.asarray(points_canvas, dtype=np.float64)
    scale, off_x, off_y = _fit(bounds, size)
    out = np.empty(points.shape, dtype=np.float64)
    out[..., 0] = bounds[0] + (points[..., 0] * size[0] - off_x) / scale
    out[..., 1] = bounds[1] + (points[..., 1] * size[1] - off_y) / scale
    return out


def radius_to_canvas(r_m, bounds, size) -> np.ndarray:
    """Map lengths in metres (radii) to GGUI's unit: fractions of the window height."""
    return np.asarray(r_m, dtype=np.float64) * (pixel_scale(bounds, size) / size[1])


def canvas_to_pixel(points_canvas, size) -> np.ndarray:
    """Map canvas coordinates (..., 2) to (column, row) pixel coordinates of the top-down image."""
    points = np.asarray(points_canvas, dtype=np.float64)
    return np.stack([points[..., 0] * size[0], (1.0 - points[..., 1]) * size[1]], axis=-1)


def view_bounds(container, size, top_px: float = 0.0, margin: float = MARGIN_FRACTION, right_px: float = 0.0):
    """World rectangle (x0, y0, x1, y1), m, of the whole window showing ``container``.

    The container (width, height) in metres plus ``margin`` x its larger side on every side
    is fitted, aspect kept, into the window below a band of ``top_px`` pixels kept free for
    the heads-up text and left of a band of ``right_px`` pixels (the live window's panel),
    and centred there. The rectangle has the window's aspect ratio, so
    :func:`world_to_canvas` maps it onto the window exactly.
    """
    width, height = (float(v) for v in container)
    width_px, height_px = (float(v) for v in size)
    pad = margin * max(width, height)
    scale = min((width_px - right_px) / (width + 2 * pad), (height_px - top_px) / (height + 2 * pad))
    x0 = 0.5 * width - 0.5 * (width_px - right_px) / scale
    y0 = 0.5 * height - 0.5 * (height_px - top_px) / scale
    return (x0, y0, x0 + width_px / scale, y0 + height_px / scale)


# --- colours --------------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _colormap(name: str) -> np.ndarray:
    """A (256, 3) float32 lookup table of the matplotlib colormap ``name``."""
    from matplotlib import colormaps
    return colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3].astype(np.float32)


def _lookup(values01: np.ndarray, name: str) -> np.ndarray:
    """Colours (n, 3) of values in [0, 1] (clipped; nan -> 0) from colormap ``name``."""
    index = np.nan_to_num(np.clip(values01, 0.0, 1.0), nan=0.0) * 255.0
    return _colormap(name)[np.rint(index).astype(np.intp)]


def cluster_colors(cluster_ids) -> np.ndarray:
    """A stable pseudo-random colour (n, 3) float32 for every cluster id.

    The hue steps by the golden ratio from one id to the next (neighbouring ids differ
    clearly); saturation and value vary with an integer hash of the id.
    """
    from matplotlib.colors import hsv_to_rgb
    ids = np.asarray(cluster_ids, dtype=np.uint64)
    hashed = (ids * np.uint64(2654435761)) & np.uint64(0xFFFFFFFF)
    hue = np.mod(ids.astype(np.float64) * 0.6180339887498949, 1.0)
    sat = 0.45 + 0.30 * ((hashed >> np.uint64(8)) & np.uint64(255)).astype(np.float64) / 255.0
    val = 0.78 + 0.20 * ((hashed >> np.uint64(16)) & np.uint64(255)).astype(np.float64) / 255.0
    return hsv_to_rgb(np.stack([hue, sat, val], axis=-1)).astype(np.float32)


def stage_color(stage: str) -> tuple[float, float, float]:
    """The colour of a protocol stage: a fixed one for known names, else a stable hashed one."""
    known = STAGE_COLORS.get(stage.lower())
    if known is not None:
        return known
    from matplotlib import colormaps
    palette = colormaps["tab10"].colors
    return tuple(float(c) for c in palette[zlib.crc32(stage.encode()) % len(palette)])


def _speed_scale(speed: np.ndarray) -> float:
    """Top of the speed colour scale, m/s: the 98th percentile of the finite speeds (so a few
    fast grains do not darken all others), else their maximum, else 1."""
    finite = speed[np.isfinite(speed)]
    for top in (np.percentile(finite, 98) if finite.size else 0.0, finite.max(initial=0.0)):
        if top > 0.0:
            return float(top)
    return 1.0


def element_colors(snapshot: Snapshot, mode: str) -> tuple[np.ndarray, str]:
    """Per-element colours (m, 3) float32 for colour ``mode`` and a legend string for the HUD."""
    cluster = np.asarray(snapshot.element_cluster, dtype=np.intp)
    if mode == "cluster":
        return cluster_colors(cluster), "colour: cluster"
    if mode == "speed":
        speed = np.hypot(*np.asarray(snapshot.cluster_velocity, dtype=np.float64).reshape(-1, 2).T)
        top = _speed_scale(speed)
        return _lookup(speed[cluster] / top, "viridis"), f"colour: |v| 0-{top:.3g} m/s"
    if mode == "contacts":
        contacts = np.asarray(snapshot.cluster_contacts, dtype=np.float64)
        return _lookup(contacts[cluster] / CONTACTS_MAX, "plasma"), f"colour: contacts 0-{CONTACTS_MAX}+"
    if mode == "orientation":   # the major axis modulo 180 deg, on a cyclic map (0 and 180 alike)
        axis = np.mod(np.asarray(snapshot.cluster_angle, dtype=np.float64), math.pi) / math.pi
        return _lookup(axis[cluster], "twilight"), "colour: major axis 0-180 deg"
    if mode == "stage":
        rgb = np.asarray(stage_color(snapshot.stage), dtype=np.float32)
        return np.broadcast_to(rgb, (cluster.shape[0], 3)), f"colour: stage ({snapshot.stage})"
    raise ValueError(f"colour mode {mode!r}: must be one of {', '.join(COLOR_MODES)}")


def coat_scale(coat_m: np.ndarray, radius_m: np.ndarray, px_per_m: float) -> float:
    """Factor by which coat rings are widened so that they can be seen.

    0 when no element has a coat; 1 when the thickest coat already spans MIN_COAT_PX pixels;
    otherwise the integer that makes the thickest ring about TARGET_COAT_PX wide, but never
    so large that a widened coat exceeds MAX_COAT_TO_RADIUS x its element's radius (a ring
    wider than a sub-pixel grain would hide the grains), and at least 1.
    """
    coats = np.asarray(coat_m, dtype=np.float64)
    coated = coats > 0.0
    if not coated.any():
        return 0.0
    thickest_px = float(coats.max()) * px_per_m
    if thickest_px >= MIN_COAT_PX:
        return 1.0
    cap = float(np.min(MAX_COAT_TO_RADIUS * np.asarray(radius_m, dtype=np.float64)[coated] / coats[coated]))
    return float(max(1, min(math.ceil(TARGET_COAT_PX / thickest_px), math.floor(cap))))


# --- the scene --------------------------------------------------------------------------------


@dataclass(frozen=True)
class TextItem:
    """A line of text to draw on the frame: top-left corner (column, row) in pixels."""
    text: str
    xy: tuple[int, int]
    color: tuple[float, float, float]
    size: int
    backing: tuple[float, float, float]      # filled behind the text for legibility


@dataclass(frozen=True)
class FrameInfo:
    """What one :meth:`ScenePainter.draw_scene` call drew, for the text layer."""
    coat_scale: float                         # 0: no coats drawn; 1: true size; >1: widened
    legend: str                               # colour-mode legend
    phi_range: tuple[float, float] | None     # inset y range of phi (None: no curve)
    log_e_range: tuple[float, float] | None   # inset y range of log10 E*
    t_range: tuple[float, float] | None       # inset time range, s


def _fmt(value: float, spec: str) -> str:
    """``value`` formatted with ``spec``, or 'n/a' when it is not a finite number."""
    return format(value, spec) if value is not None and math.isfinite(value) else "n/a"


def _padded_range(values: np.ndarray, min_span: float) -> tuple[float, float]:
    """(lo, hi) of ``values`` widened symmetrically to at least ``min_span``."""
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    return lo, hi


def _history_curve(history: dict, column: str, transform) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, y) of a history column after ``transform``, finite points only; None if < 2 points."""
    if not history or "t" not in history or column not in history:
        return None
    t = np.asarray(history["t"], dtype=np.float64).ravel()
    y = np.asarray(history[column], dtype=np.float64).ravel()
    n = min(t.size, y.size)
    with np.errstate(divide="ignore", invalid="ignore"):
        t, y = t[:n], transform(y[:n])
    keep = np.isfinite(t) & np.isfinite(y)
    if np.count_nonzero(keep) < 2:
        return None
    return t[keep], y[keep]


def _polyline_vertices(x: np.ndarray, y: np.ndarray, samples: int) -> np.ndarray:
    """Vertices (2 (samples - 1), 2) of the polyline through ``samples`` evenly chosen points,
    in segment order (GGUI ``canvas.lines`` without indices)."""
    index = np.rint(np.linspace(0, x.size - 1, samples)).astype(np.intp)
    pts = np.stack([x[index], y[index]], axis=-1)
    return np.repeat(pts, 2, axis=0)[1:-1]


def _rect_outline(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """The 4 edges (8 vertices, segment order) of an axis-aligned rectangle."""
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1).reshape(8, 2)


def _positions_to_canvas(src, dst, sx, ox, sy, oy):
    """dst[i] = the canvas point of the world point src[i] (world_to_canvas's affine map, on the device)."""
    for i in src:
        dst[i] = ti.Vector([ti.cast(src[i][0] * sx + ox, ti.f32), ti.cast(src[i][1] * sy + oy, ti.f32)])


# this module's annotations are strings (from __future__), which Taichi cannot read: given as objects
_positions_to_canvas.__annotations__ = {"src": ti.template(), "dst": ti.template(),
                                        **{k: ti.f32 for k in ("sx", "ox", "sy", "oy")}}   # f32: Vulkan too
_positions_to_canvas = ti.kernel(_positions_to_canvas)


class ScenePainter:
    """Draws a :class:`Snapshot` onto any GGUI canvas (offscreen renderer and viewer alike).

    ``size`` is the window (W, H) in pixels; ``bounds`` the world rectangle (x0, y0, x1, y1)
    in metres, or None to frame the first snapshot's container (kept for later frames, so a
    movie's camera stays put). Taichi fields are allocated on first use and reused; one is
    reallocated only when the count it holds (elements, walls) changes.
    """

    def __init__(self, size=(1280, 720), bounds=None, color_mode="cluster", show_coats=True, inset=True):
        self.size = (int(size[0]), int(size[1]))
        self.bounds = None if bounds is None else tuple(float(v) for v in bounds)
        self.color_mode = color_mode
        self.show_coats = bool(show_coats)
        self.inset = bool(inset)
        self.font_px = max(11, round(self.size[1] * 0.025))
        self.small_font_px = max(10, round(self.font_px * 0.8))
        self.hud_px = 2 * (self.font_px + 6) + 8
        self.right_px = 0                 # a band on the right kept free (the live window's panel), px
        self.inset_clear = False          # fit the container beside or below the inset, never under it
        # the engine's element-position field (the live window's world): the centres are copied
        # from it on the device each frame instead of from the snapshot's arrays through the host
        self.positions_field = None
        self._radius_key: tuple | None = None
        self._fields: dict[str, object] = {}
        self._color_key: tuple | None = None
        self._legend = ""

    # -- options

    @property
    def color_mode(self) -> str:
        return self._color_mode

    @color_mode.setter
    def color_mode(self, mode: str) -> None:
        if mode not in COLOR_MODES:
            raise ValueError(f"colour mode {mode!r}: must be one of {', '.join(COLOR_MODES)}")
        self._color_mode = mode

    def cycle_color_mode(self) -> str:
        """Switch to the next colour mode (cluster -> speed -> contacts -> stage -> ...)."""
        self.color_mode = COLOR_MODES[(COLOR_MODES.index(self.color_mode) + 1) % len(COLOR_MODES)]
        return self.color_mode

    # -- layout

    def bounds_for(self, snapshot: Snapshot):
        """The world rectangle shown: fixed bounds, else the first snapshot's container."""
        if self.bounds is None:
            self.bounds = view_bounds(snapshot.container, self.size, top_px=self.hud_px, right_px=self.right_px)
            if self.inset and self.inset_clear:
                # the container below the inset's band or left of its column, whichever draws it larger
                left, _, _, bottom = self.inset_box_px()
                below = view_bounds(snapshot.container, self.size, top_px=max(self.hud_px, bottom + 8),
                                    right_px=self.right_px)
                beside = view_bounds(snapshot.container, self.size, top_px=self.hud_px,
                                     right_px=self.size[0] - left + 8)
                self.bounds = max((below, beside), key=lambda b: pixel_scale(b, self.size))
        return self.bounds

    def inset_box_px(self) -> tuple[int, int, int, int]:
        """The inset plot's box (left, top, right, bottom) in pixels of the top-down image."""
        width_px, height_px = self.size
        right, top = width_px - 8 - self.right_px, 8
        return right - round(0.30 * width_px), top, right, top + round(0.26 * height_px)

    def _plot_area_px(self) -> tuple[int, int, int, int]:
        """The inset's plotting area (left, top, right, bottom), inside its labels, in pixels."""
        left, top, right, bottom = self.inset_box_px()
        label = self.small_font_px + 8
        return left + 8, top + label, right - 8, bottom - label

    def _px_to_canvas(self, xy_px: np.ndarray) -> np.ndarray:
        """Top-down pixel coordinates (..., 2) to canvas coordinates."""
        xy = np.asarray(xy_px, dtype=np.float64)
        return np.stack([xy[..., 0] / self.size[0], 1.0 - xy[..., 1] / self.size[1]], axis=-1)

    # -- Taichi fields

    def _upload(self, name: str, values: np.ndarray):
        """Copy ``values`` (n,) or (n, d) into the f32 field ``name``, (re)allocated to n rows."""
        values = np.ascontiguousarray(values, dtype=np.float32)
        field = self._fields.get(name)
        if field is None or field.shape[0] != values.shape[0]:
            if values.ndim == 1:
                field = ti.field(ti.f32, shape=values.shape[0])
            else:
                field = ti.Vector.field(values.shape[1], ti.f32, shape=values.shape[0])
            self._fields[name] = field
        field.from_numpy(values)
        return field

    def _lines(self, canvas, name: str, vertices_canvas: np.ndarray, width_px: float, color) -> None:
        """Draw segments (vertex pairs, canvas coordinates) of ``width_px`` pixels."""
        if vertices_canvas.shape[0] >= 2:
            canvas.lines(self._upload(name, vertices_canvas), width=width_px / self.size[1], color=color)

    # -- drawing

    def draw_scene(self, canvas, snapshot: Snapshot) -> FrameInfo:
        """Draw ``snapshot`` onto ``canvas``; return what the text layer needs to label it."""
        bounds = self.bounds_for(snapshot)
        with quiet_taichi():
            canvas.set_background_color(BACKGROUND)
            scale, legend = self._draw_grains(canvas, snapshot, bounds)
            self._draw_walls(canvas, snapshot, bounds)
            self._draw_measure_window(canvas, snapshot, bounds)
            ranges = self._draw_inset(canvas, snapshot) if self.inset else (None, None, None)
        return FrameInfo(scale, legend, *ranges)

    def _draw_measure_window(self, canvas, snapshot: Snapshot, bounds) -> None:
        x0, y0, w, h = (float(v) for v in snapshot.window)
        if w > 0 and h > 0:
            outline = world_to_canvas(_rect_outline(x0, y0, x0 + w, y0 + h), bounds, self.size)
            self._lines(canvas, "measure_window", outline, MEASURE_WINDOW_WIDTH_PX, MEASURE_WINDOW_COLOR)

    def _draw_walls(self, canvas, snapshot: Snapshot, bounds) -> None:
        walls = np.asarray(snapshot.walls, dtype=np.float64).reshape(-1, 2)
        self._lines(canvas, "walls", world_to_canvas(walls, bounds, self.size), WALL_WIDTH_PX, WALL_COLOR)

    def _color_field(self, snapshot: Snapshot):
        """The per-element colour field, recomputed only when the colours can have changed.

        Cluster and stage colours depend only on the cluster ids (resp. the stage), so they
        are uploaded again only when those change; speed and contact colours every frame.
        """
        mode = self.color_mode
        ids = np.ascontiguousarray(snapshot.element_cluster)
        key = {"cluster": (mode, ids.shape, ids.dtype.str, zlib.crc32(ids.data)),
               "stage": (mode, ids.shape, snapshot.stage)}.get(mode)
        if key is None or key != self._color_key or "colors" not in self._fields:
            colors, self._legend = element_colors(snapshot, mode)
            self._upload("colors", colors)
            self._color_key = key
        return self._fields["colors"], self._legend

    def _draw_grains(self, canvas, snapshot: Snapshot, bounds) -> tuple[float, str]:
        """Coats (optional) then grains; returns (coat scale, colour legend)."""
        if snapshot.n_elements == 0:
            return 0.0, element_colors(snapshot, self.color_mode)[1]
        colors, legend = self._color_field(snapshot)
        centres = self.centres(snapshot, bounds)
        radius = np.asarray(snapshot.element_radius, dtype=np.float64)
        scale = (coat_scale(snapshot.element_coat, radius, pixel_scale(bounds, self.size))
                 if self.show_coats else 0.0)
        if scale > 0.0:
            coat = radius + scale * np.asarray(snapshot.element_coat, dtype=np.float64)
            canvas.circles(centres, radius=0.0, color=COAT_COLOR,
                           per_vertex_radius=self._upload("coat_radius", radius_to_canvas(coat, bounds, self.size)))
        key = (tuple(bounds), self.size, radius.shape, zlib.crc32(np.ascontiguousarray(radius).data))
        if key != self._radius_key or "radius" not in self._fields:   # the radii change with the view only
            self._upload("radius", radius_to_canvas(radius, bounds, self.size))
            self._radius_key = key
        canvas.circles(centres, radius=0.0, per_vertex_color=colors, per_vertex_radius=self._fields["radius"])
        return scale, legend

    def centres(self, snapshot: Snapshot, bounds):
        """The f32 field of the element centres in canvas coordinates: from `positions_field` by a
        kernel when it holds the snapshot's elements, else from the snapshot's positions."""
        src, m = self.positions_field, snapshot.n_elements
        if src is None or src.shape[0] != m:
            return self._upload("centres", world_to_canvas(snapshot.element_position, bounds, self.size))
        field = self._fields.get("centres")
        if field is None or field.shape[0] != m:
            field = self._fields["centres"] = ti.Vector.field(2, ti.f32, shape=m)
        scale, off_x, off_y = _fit(bounds, self.size)
        w, h = self.size
        _positions_to_canvas(src, field, scale / w, (off_x - bounds[0] * scale) / w,
                             scale / h, (off_y - bounds[1] * scale) / h)
        return field

    def _draw_inset(self, canvas, snapshot: Snapshot):
        """Panel, frame and the phi and log10 E* curves; returns their (phi, log E*, t) ranges."""
        left, top, right, bottom = self.inset_box_px()
        panel = np.array([[left, top], [right, top], [right, bottom], [left, top], [right, bottom], [left, bottom]])
        canvas.triangles(self._upload("inset_panel", self._px_to_canvas(panel)), color=PANEL_COLOR)
        self._lines(canvas, "inset_edge", self._px_to_canvas(_rect_outline(left, top, right, bottom)),
                    1.0, PANEL_EDGE_COLOR)
        phi = _history_curve(snapshot.history, "packing_fraction", lambda y: y)
        log_e = _history_curve(snapshot.history, "e_star", np.log10)
        curves = [c for c in (phi, log_e) if c is not None]
        if not curves:
            return None, None, None
        t_lo, t_hi = _padded_range(np.concatenate([c[0] for c in curves]), 1e-12)
        phi_range = self._draw_curve(canvas, "inset_phi", phi, (t_lo, t_hi), 0.01, PHI_COLOR)
        log_e_range = self._draw_curve(canvas, "inset_e_star", log_e, (t_lo, t_hi), 0.5, ESTAR_COLOR)
        changes = np.asarray(snapshot.history.get("stage_t", ()), dtype=np.float64)
        changes = changes[(changes > t_lo) & (changes < t_hi)]
        if changes.size:                  # stage changes: vertical marks across the plot area
            pl, pt, pr, pb = self._plot_area_px()
            x_px = pl + (changes - t_lo) / (t_hi - t_lo) * (pr - pl)
            marks = np.stack([np.stack([x_px, np.full_like(x_px, pt)], -1),
                              np.stack([x_px, np.full_like(x_px, pb)], -1)], axis=1).reshape(-1, 2)
            self._lines(canvas, "inset_stages", self._px_to_canvas(marks), 1.0, MUTED_TEXT_COLOR)
        return phi_range, log_e_range, (t_lo, t_hi)

    def _draw_curve(self, canvas, name, curve, t_range, min_span, color):
        """Draw one history curve scaled into the plot area; return its y range (or None)."""
        if curve is None:
            return None
        t, y = curve
        y_lo, y_hi = _padded_range(y, min_span)
        left, top, right, bottom = self._plot_area_px()
        x_px = left + (t - t_range[0]) / (t_range[1] - t_range[0]) * (right - left)
        y_px = bottom - (y - y_lo) / (y_hi - y_lo) * (bottom - top)
        vertices = self._px_to_canvas(_polyline_vertices(x_px, y_px, INSET_SAMPLES))
        self._lines(canvas, name, vertices, CURVE_WIDTH_PX, color)
        return y_lo, y_hi

    # -- text

    def hud_fields(self, snapshot: Snapshot, info: FrameInfo) -> list[list[str]]:
        """The heads-up values in two groups: (time, stage, phi, E*) and (colour legend, coats,
        gravity factor, counts)."""
        phi = snapshot.packing_fraction
        state = [f"t = {_fmt(snapshot.t, '.4f')} s", f"stage: {snapshot.stage}",
                 f"phi = {_fmt(phi, '.4f')} (1-phi = {_fmt(1.0 - phi, '.4f')})",
                 f"E* = {_fmt(snapshot.e_star, '.3e')}"]
        view = [info.legend, f"g x {_fmt(snapshot.gravity_factor, '.3g')}",
                f"{snapshot.n_clusters} grains / {snapshot.n_elements} elements"]
        if info.coat_scale > 1.0:
            view.insert(1, f"coats x{info.coat_scale:.0f} for visibility")
        elif info.coat_scale == 1.0:
            view.insert(1, "coats to scale")
        return [state, view]

    def hud_lines(self, snapshot: Snapshot, info: FrameInfo) -> list[str]:
        """The two heads-up lines drawn at the top of every frame."""
        return ["   ".join(group) for group in self.hud_fields(snapshot, info)]

    def inset_labels(self, info: FrameInfo) -> list[tuple[str, tuple[float, float, float], tuple[int, int]]]:
        """Labels of the inset's curves and time axis: (text, colour, top-left pixel)."""
        left, top, right, bottom = self.inset_box_px()
        top_left, top_mid = (left + 8, top + 3), ((left + right) // 2, top + 3)
        bottom_left = (left + 8, bottom - self.small_font_px - 5)
        if info.t_range is None:
            return [("history: none yet", MUTED_TEXT_COLOR, top_left)]
        labels = [(f"t {info.t_range[0]:.3g}-{info.t_range[1]:.3g} s", MUTED_TEXT_COLOR, bottom_left)]
        if info.phi_range is not None:
            labels.append((f"phi {info.phi_range[0]:.3f}-{info.phi_range[1]:.3f}", PHI_COLOR, top_left))
        if info.log_e_range is not None:
            labels.append((f"log10 E* {info.log_e_range[0]:.1f} to {info.log_e_range[1]:.1f}",
                           ESTAR_COLOR, top_mid))
        return labels

    def text_items(self, snapshot: Snapshot, info: FrameInfo) -> list[TextItem]:
        """Every piece of text of the frame, placed in pixels."""
        step = self.font_px + 6
        items = [TextItem(line, (10, 6 + i * step), TEXT_COLOR, self.font_px, BACKGROUND)
                 for i, line in enumerate(self.hud_lines(snapshot, info))]
        if self.inset:
            items += [TextItem(text, xy, color, self.small_font_px, PANEL_COLOR)
                      for text, color, xy in self.inset_labels(info)]
        return items


@functools.lru_cache(maxsize=None)
def _font(size_px: int):
    """Pillow's built-in FreeType font at ``size_px`` pixels (ASCII glyphs only)."""
    return ImageFont.load_default(size=size_px)


def _rgb8(color) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in color)


def draw_text(image: np.ndarray, items: list[TextItem]) -> np.ndarray:
    """Draw ``items`` with Pillow onto the uint8 (H, W, 3) ``image`` in place; return it.

    Only each item's bounding box is converted to a Pillow image and back, which costs far
    less than converting the whole frame.
    """
    height, width = image.shape[:2]
    for item in items:
        font = _font(item.size)
        x0, y0, x1, y1 = font.getbbox(item.text)
        left, top = max(item.xy[0] + x0 - 3, 0), max(item.xy[1] + y0 - 2, 0)
        right, bottom = min(item.xy[0] + x1 + 3, width), min(item.xy[1] + y1 + 2, height)
        if right <= left or bottom <= top:
            continue
        patch = Image.new("RGB", (right - left, bottom - top), _rgb8(item.backing))
        ImageDraw.Draw(patch).text((item.xy[0] - left, item.xy[1] - top), item.text, font=font,
                                   fill=_rgb8(item.color))
        image[top:bottom, left:right] = np.asarray(patch)
    return image


def png_bytes(image: np.ndarray, compress_level: int = 1) -> bytes:
    """PNG encoding of a uint8 (H, W, 3) image (fast zlib level by default)."""
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format="PNG", compress_level=compress_level)
    return buffer.getvalue()


def readback(window) -> np.ndarray:
    """The window's current frame as a top-down uint8 (H, W, 3) image. Consumes the frame."""
    with quiet_taichi():
        buffer = window.get_image_buffer_as_numpy()      # (W, H, 4) float32 in [0, 1], y up
    scaled = np.multiply(buffer[:, ::-1, :3].transpose(1, 0, 2), np.float32(255.0), order="C")
    scaled += np.float32(0.5)
    return scaled.astype(np.uint8)


class Renderer:
    """Offscreen GGUI renderer of snapshots to images and PNG files.

    Options as :class:`ScenePainter`: ``size`` (W, H) pixels (even sizes need no padding in
    H.264 movies); ``bounds`` (x0, y0, x1, y1) metres or None (frame the first snapshot's
    container); ``color_mode`` one of :data:`COLOR_MODES`; ``show_coats`` draws imaginary
    coats as rings; ``inset`` draws the phi / E* history plot. Raises :class:`RenderUnavailable` when there is no Vulkan driver,
    before touching ``ti.ui``. Taichi must already be initialised.

    Keep one Renderer open at a time: with taichi 1.7.4 on lavapipe, destroying a second
    window after another one has drawn crashes the interpreter.
    """

    def __init__(self, size=(1280, 720), bounds=None, color_mode="cluster", show_coats=True, inset=True):
        self.painter = ScenePainter(size, bounds, color_mode, show_coats, inset)
        self._window = open_window("packing workbench (offscreen)", self.painter.size, show_window=False)

    @property
    def size(self) -> tuple[int, int]:
        return self.painter.size

    @property
    def show_coats(self) -> bool:
        return self.painter.show_coats

    @show_coats.setter
    def show_coats(self, value: bool) -> None:
        self.painter.show_coats = bool(value)

    @property
    def color_mode(self) -> str:
        return self.painter.color_mode

    @color_mode.setter
    def color_mode(self, mode: str) -> None:
        self.painter.color_mode = mode

    def draw(self, snapshot: Snapshot) -> FrameInfo:
        """Draw ``snapshot`` into the offscreen window (geometry only; text comes with image())."""
        return self.painter.draw_scene(self._window.get_canvas(), snapshot)

    def image(self, snapshot: Snapshot) -> np.ndarray:
        """The rendered frame of ``snapshot`` with its text: uint8 (H, W, 3), top row first."""
        info = self.draw(snapshot)
        return draw_text(readback(self._window), self.painter.text_items(snapshot, info))

    def save(self, snapshot: Snapshot, path: str | os.PathLike) -> Path:
        """Render ``snapshot`` and write it as a PNG at ``path`` (atomically); return the path."""
        return write_bytes(path, png_bytes(self.image(snapshot)))

    def close(self) -> None:
        """Destroy the offscreen window; the renderer cannot draw afterwards."""
        if self._window is not None:
            destroy_window(self._window)
            self._window = None

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
