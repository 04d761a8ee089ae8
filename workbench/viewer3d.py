"""The live window's 3-D scene: a bed of spheres drawn as workbench.render3d draws it
(:class:`workbench.render3d.Scene3D` painting into the live window), seen by an orbit camera.

The orbit camera looks at the centre of the container's framing box from azimuth and
elevation angles at a distance that frames the container's bounding sphere whatever the
angles (:func:`orbit_distance`), so orbiting keeps the distance and the whole container in
view; a zoom factor divides that distance. The top view is render3d's orthographic plan view
down -z. The scene is drawn left of the control panel: the camera and its target move right
so that the container's centre sits in the middle of the scene's band (:func:`orbit_camera`).
The cut-away plane is render3d's (vertical, through the centre, facing the camera) moved along
its normal by a fraction of the container's reach that way (:func:`orbit_cut`).

A left click (a press released within :data:`CLICK_PX` of where it went down) picks a grain: the
ray from the camera through the cursor (:func:`camera_ray`, the inverse of the camera's own
projection, Camera3D.project, over the whole window the scene is drawn in) meets the drawn
spheres (the cut-away's hidden side left out, as render3d.Scene3D.paint leaves it out) and the
nearest along it wins (:func:`pick_element`). The scene draws no periodic images, so none is picked.

The keys and the mouse that move this camera are workbench.viewer's (ViewerState3D); the
steps they move it by are here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from workbench.render import FrameInfo
from workbench.render3d import (AZIMUTH_DEG, COLOUR_MODES, ELEVATION_DEG, FOV_DEG, MARGIN, Camera3D,
                                ContainerOutline, Scene3D, behind_cut, cut_plane, element_colours, framed_container,
                                top_camera, top_half_height, view_basis, view_direction)

ORBIT_STEP_DEG = 15.0          # an arrow key turns the azimuth by this ...
TILT_STEP_DEG = 10.0           # ... or the elevation by this
ELEVATION_LIMIT_DEG = 85.0     # the orbit's elevation stays within +- this (the top view looks straight down)
DRAG_AZIMUTH_DEG = 180.0       # a left drag across the whole window's width turns the azimuth by this
DRAG_ELEVATION_DEG = 90.0      # ... across its height, the elevation by this
DRAG_ZOOM = 4.0                # a right drag up the whole window's height zooms in by this factor
ZOOM_STEP = 1.25               # z / w zoom by this
ZOOM_LIMITS = (0.1, 50.0)      # the zoom factor stays within these
CUT_STEP = 0.1                 # Return / BackSpace move the cut plane by this fraction of its reach
CUT_LIMIT = 0.9                # the cut plane stays within this fraction of the reach from the centre
CLICK_PX = 4.0                 # a left press released within this many pixels of where it went down picks



@dataclass(frozen=True)
class Orbit:
    """Where the orbit camera stands: azimuth (about +z from +x) and elevation of the direction
    from the centre to the camera, deg; the zoom factor; the top view instead."""
    azimuth_deg: float = AZIMUTH_DEG % 360.0     # render3d's perspective view, within [0, 360)
    elevation_deg: float = ELEVATION_DEG
    zoom: float = 1.0
    top: bool = False

    def orbited(self, d_azimuth_deg: float, d_elevation_deg: float) -> "Orbit":
        """Turned by the angles: the azimuth wraps to [0, 360), the elevation stays within the limit."""
        el = min(ELEVATION_LIMIT_DEG, max(-ELEVATION_LIMIT_DEG, self.elevation_deg + d_elevation_deg))
        return replace(self, azimuth_deg=(self.azimuth_deg + d_azimuth_deg) % 360.0, elevation_deg=el)

    def zoomed(self, factor: float) -> "Orbit":
        return replace(self, zoom=min(ZOOM_LIMITS[1], max(ZOOM_LIMITS[0], self.zoom * factor)))


def bounding_radius(container: ContainerOutline) -> float:
    """The radius of the sphere about the framing box's centre that holds the container's hull, m."""
    return float(np.max(np.linalg.norm(container.hull - container.middle, axis=1)))


def scene_band(size, panel_px: int) -> tuple[float, float]:
    """(aspect of the scene's band left of the panel, shift k): the camera and its target move
    right by k d at distance d, which puts the centre in the band's middle (k = P t / H, P the
    panel's width, t = tan(fov / 2); render3d.fit_distance)."""
    width, height = (float(v) for v in size)
    return (width - panel_px) / height, panel_px * math.tan(math.radians(0.5 * FOV_DEG)) / height


def orbit_distance(radius: float, aspect: float, shift: float) -> float:
    """The least camera distance d at which a ball of ``radius`` about the target shows whole in
    the scene's band of ``aspect`` less the margin, from any direction.

    A point at offsets (x, y) across the view and depth s beyond the target shows within the band
    when |x + k s| <= c (d + s), c = (1 - MARGIN) t aspect, and |y| <= c_y (d + s), c_y = (1 - MARGIN) t
    (render3d.fit_distance with the shift k). Over the ball |p| <= R the largest of -x - (k + c) s
    is R sqrt(1 + (k + c)^2), of x + (k - c) s is R sqrt(1 + (k - c)^2), so
    d = R max(sqrt(1 + (k + c)^2) / c, sqrt(1 + c_y^2) / c_y) (k >= 0). The ball holds the
    container's hull, whose picture holds the container's and the spheres'.
    """
    t = math.tan(math.radians(0.5 * FOV_DEG))
    c, c_y = (1.0 - MARGIN) * t * aspect, (1.0 - MARGIN) * t
    return radius * max(math.sqrt(1.0 + (shift + c) ** 2) / c, math.sqrt(1.0 + c_y ** 2) / c_y)


def orbit_camera(container: ContainerOutline, orbit: Orbit, size, panel_px: int = 0) -> Camera3D:
    """The camera of ``orbit`` for a window of ``size`` (W, H) with the panel's ``panel_px`` on the
    right: at zoom 1 it frames the container in the band left of the panel from any angle.

    Perspective: from the framing box's centre along render3d.view_direction(azimuth, elevation)
    at :func:`orbit_distance` / zoom, camera and target then moved right by k d (:func:`scene_band`).
    Top: render3d's plan view down -z, half-height render3d.top_half_height for the band / zoom,
    moved right by P h / H so that the centre sits in the band's middle.
    """
    aspect, shift = scene_band(size, panel_px)
    if orbit.top:
        half = top_half_height(container, aspect) / orbit.zoom
        return top_camera(container, half, shift=(panel_px * half / float(size[1]), 0.0))
    back = view_direction(orbit.azimuth_deg, orbit.elevation_deg)
    right, _, _ = view_basis(back)
    distance = orbit_distance(bounding_radius(container), aspect, shift) / orbit.zoom
    target = container.middle + shift * distance * right
    return Camera3D(target + distance * back, target, np.array([0.0, 0.0, 1.0]), FOV_DEG)


def cut_reach(container: ContainerOutline, normal) -> float:
    """How far from the centre the container reaches along the horizontal unit ``normal``, m."""
    if container.kind == "cylinder":
        return float(container.radius)
    extent = container.hi - container.lo
    return 0.5 * float(abs(normal[0]) * extent[0] + abs(normal[1]) * extent[1])


def orbit_cut(container: ContainerOutline, camera: Camera3D, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """(point, normal) of the cut-away plane: render3d.cut_plane moved towards the camera by
    ``offset`` x :func:`cut_reach` (negative: away from it), so that more (less) of the bed shows."""
    point, normal = cut_plane(container, camera)
    return point + offset * cut_reach(container, normal) * normal, normal


def window_pixel(cursor, size) -> np.ndarray:
    """The cursor's window fractions (x right, y up, as GGUI reports them) as the (column, row)
    of the top-down image that Camera3D.project maps points to."""
    return np.array([float(cursor[0]) * float(size[0]), (1.0 - float(cursor[1])) * float(size[1])])


def camera_ray(camera: Camera3D, size, pixel) -> tuple[np.ndarray, np.ndarray]:
    """(origin, unit direction) of the ray that ``camera`` sees at ``pixel`` (column, row) of a
    window of ``size`` (W, H): the points Camera3D.project maps to that pixel.

    With (right, up, forward) the camera's basis and (a, b) = ((col - W/2), (H/2 - row)) / (H/2):
    perspective, from the eye along a t r + b t u + f, t = tan(fov/2); orthographic, from
    eye + h (a r + b u) along f, h the half-height.
    """
    width, height = (float(v) for v in size)
    a, b = (float(pixel[0]) - 0.5 * width) / (0.5 * height), (0.5 * height - float(pixel[1])) / (0.5 * height)
    r, u, f = camera.basis()
    if camera.orthographic:
        return camera.eye + camera.half_height * (a * r + b * u), f
    t = math.tan(math.radians(0.5 * camera.fov_deg))
    direction = a * t * r + b * t * u + f
    return np.asarray(camera.eye, dtype=np.float64).copy(), direction / np.linalg.norm(direction)


def nearest_hit(origin, direction, centres, radii) -> tuple[int, float]:
    """(index, distance) of the sphere that the ray from ``origin`` along the unit ``direction``
    enters first, and where along it, m; (-1, inf) when it meets none ahead.

    The ray meets the sphere |x - c| = r at s = -b -+ sqrt(b^2 - (|o - c|^2 - r^2)), b = (o - c).d;
    a sphere that holds the origin counts from s = 0.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radii, dtype=np.float64), c.shape[:1])
    if not c.shape[0]:
        return -1, math.inf
    oc = np.asarray(origin, dtype=np.float64) - c
    b = oc @ np.asarray(direction, dtype=np.float64)
    disc = b * b - (np.einsum("ij,ij->i", oc, oc) - r * r)
    root = np.sqrt(np.where(disc >= 0.0, disc, 0.0))
    enter = np.maximum(-b - root, 0.0)
    enter = np.where((disc >= 0.0) & (-b + root > 0.0), enter, np.inf)
    k = int(np.argmin(enter))
    return (k, float(enter[k])) if math.isfinite(enter[k]) else (-1, math.inf)


def pick_element(origin, direction, element_position, element_radius, cut=None) -> int | None:
    """The element whose sphere (``element_radius``, as drawn) the ray meets first among those the
    scene draws: with ``cut`` (point, normal), those on or behind the plane (render3d.behind_cut,
    as Scene3D.paint keeps them); None where the ray meets none."""
    pos = np.asarray(element_position, dtype=np.float64).reshape(-1, 3)
    rad = np.broadcast_to(np.asarray(element_radius, dtype=np.float64), pos.shape[:1])
    drawn = np.arange(pos.shape[0]) if cut is None else np.flatnonzero(behind_cut(pos, *cut))
    k, _ = nearest_hit(origin, direction, pos[drawn], rad[drawn])
    return int(drawn[k]) if k >= 0 else None


class Painter3D:
    """The live window's 3-D scene: the snapshot's spheres and container seen by the orbit camera,
    drawn into the window's canvas by render3d's :class:`Scene3D` (the interface the viewer's loop
    and panel use: ``size``, ``right_px``, ``draw_scene``, ``hud_fields``)."""

    def __init__(self, window, size):
        self.scene = Scene3D(size, window=window)
        self.size = tuple(int(v) for v in size)
        self.right_px = 0                       # the panel's band on the right, px
        self.orbit = Orbit()
        self.cut, self.cut_offset = False, 0.0
        self.color_mode = COLOUR_MODES[0]
        self.container: ContainerOutline | None = None
        self.z_range: tuple[float, float] | None = None
        self.drawn = 0                          # spheres drawn in the last frame
        self._framed_for = -1                   # the element count the container was framed with
        self._walls = None                      # the wall rows the container was last drawn from
        self.positions_field = None             # (the 2-D painter's; unused here)
        self.bounds = None

    def resize(self, size) -> None:
        self.size = tuple(int(v) for v in size)

    def fit(self) -> None:
        """Back to the starting angles and zoom, the container framed anew with the spheres as they are."""
        self.orbit, self.container = Orbit(top=self.orbit.top), None

    def cycle_color_mode(self) -> None:
        self.color_mode = COLOUR_MODES[(COLOUR_MODES.index(self.color_mode) + 1) % len(COLOUR_MODES)]

    def move_cut(self, step: float) -> None:
        self.set_cut(self.cut_offset + step)

    def set_cut(self, offset: float) -> None:
        """The cut plane at ``offset`` x its reach towards the camera, within +- CUT_LIMIT."""
        self.cut_offset = min(CUT_LIMIT, max(-CUT_LIMIT, round(float(offset), 6)))

    def toggle_top(self) -> None:
        self.orbit = replace(self.orbit, top=not self.orbit.top)

    def toggle_cut(self) -> None:
        self.cut = not self.cut

    def camera(self) -> Camera3D:
        return orbit_camera(self.container, self.orbit, self.size, self.right_px)

    def cut_now(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The cut-away plane (point, normal) the scene is drawn with, None when there is none."""
        if not self.cut or self.orbit.top or self.container is None:
            return None
        return orbit_cut(self.container, self.camera(), self.cut_offset)

    def ray(self, cursor) -> tuple[np.ndarray, np.ndarray] | None:
        """(origin, direction) of the ray through the cursor (window fractions, y up) seen by the
        camera the scene is drawn with; None before the first frame has framed the container."""
        if self.container is None:
            return None
        return camera_ray(self.camera(), self.size, window_pixel(cursor, self.size))

    def view_name(self) -> str:
        view = "top view" if self.orbit.top else (f"azimuth {self.orbit.azimuth_deg:.0f}, "
                                                  f"elevation {self.orbit.elevation_deg:.0f} deg")
        cut = f", cut {self.cut_offset:+.1f}" if self.cut and not self.orbit.top else ""
        return f"{view}, zoom x{self.orbit.zoom:.2f}{cut}"

    def draw_scene(self, canvas, snapshot) -> FrameInfo:
        """Draw ``snapshot`` (3-D) into the window; the container is framed on the first frame, after
        h and when the bed's element count changes (a restart), and a moving wall (a servo lid) is
        drawn where it stands in that framing (render3d.framed_container)."""
        pos = np.asarray(snapshot.element_position, dtype=np.float64)
        walls = np.asarray(snapshot.walls, dtype=np.float64)
        reframe = self.container is None or self._framed_for != pos.shape[0]
        self.container = framed_container(None if reframe else self.container, walls, self._walls, pos,
                                          snapshot.element_radius)
        if reframe:
            self.z_range = (float(self.container.lo[2]), float(self.container.hi[2]))
            self._framed_for = pos.shape[0]
        self._walls = walls
        colours, legend = element_colours(self.color_mode, pos, snapshot.element_cluster,
                                          snapshot.cluster_velocity, self.z_range)
        self.scene.size = self.size
        self.drawn = self.scene.paint(pos, snapshot.element_radius, colours, self.container, self.camera(),
                                      self.cut_now())
        return FrameInfo(0.0, legend, None, None, None)

    def hud_fields(self, snapshot, info: FrameInfo) -> list[list[str]]:
        """The heads-up values: (time, stage, phi, E*) and (colour legend, gravity factor, counts)."""
        def fmt(v, spec):
            return format(v, spec) if v is not None and math.isfinite(v) else "n/a"
        phi = snapshot.packing_fraction
        return [[f"t = {fmt(snapshot.t, '.4f')} s", f"stage: {snapshot.stage}",
                 f"phi = {fmt(phi, '.4f')} (1-phi = {fmt(1.0 - phi, '.4f')})", f"E* = {fmt(snapshot.e_star, '.3e')}"],
                [info.legend, f"g x {fmt(snapshot.gravity_factor, '.3g')}",
                 f"{snapshot.n_clusters} grains / {snapshot.n_elements} spheres"]]

    def close(self) -> None:
        self.scene.close()
