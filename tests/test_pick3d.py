"""Picking a grain in the 3-D live window: the ray from the orbit camera through the cursor (pure
NumPy, against the camera's own projection), the nearest drawn sphere along it (the cut-away's
hidden side left out), a click told from a drag (no window), the picked grain's contacts and
overlap in a hand-built bed (a periodic seam included), and the projection checked against what
GGUI draws in a real window under Xvfb.

Run as a script (``python tests/test_pick3d.py OUT``) under a display, it draws the spheres of
:func:`marker_snapshot` in a visible live window from the views of :data:`VIEWS` and writes each
frame and its camera to OUT (the Xvfb test's subprocess).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import taichi as ti

sys.path.insert(0, str(Path(__file__).parent))

from workbench.bed3d import box_walls  # noqa: E402
from workbench.render3d import Camera3D, container_from_walls  # noqa: E402
from workbench.viewer3d import (CLICK_PX, Orbit, camera_ray, nearest_hit, orbit_camera, orbit_cut,  # noqa: E402
                                pick_element, window_pixel)

SIZE, PANEL = (1000, 650), 440
BOX = (0.06, 0.06, 0.05)


def container():
    return container_from_walls(box_walls((0.0, 0.0, 0.0), BOX, lid=True))


CAMERAS = {"start": Orbit(), "turned": Orbit(130.0, 55.0), "below": Orbit(250.0, -40.0, zoom=1.7),
           "grazing": Orbit(10.0, 5.0, zoom=0.6), "top": Orbit(top=True), "top zoomed": Orbit(top=True, zoom=2.5)}


def sparse_bed(n: int = 40, seed: int = 3):
    rng = np.random.default_rng(seed)
    return rng.uniform([0.005] * 3, np.array(BOX) - 0.005, (n, 3)), rng.uniform(0.001, 0.003, n)


def entry(origin, direction, centre, radius) -> float:
    """Where the ray enters the sphere (brute force, one sphere), inf if it misses it."""
    oc = origin - centre
    b = oc @ direction
    disc = b * b - (oc @ oc - radius * radius)
    return -b - math.sqrt(disc) if disc >= 0 and -b + math.sqrt(disc) > 0 else math.inf


# --- the ray through a window point (pure) --------------------------------------------------------


@pytest.mark.parametrize("name", CAMERAS)
def test_the_ray_through_a_projected_centre_passes_through_that_centre(name):
    c = container()
    cam = orbit_camera(c, CAMERAS[name], SIZE, PANEL)
    pos, rad = sparse_bed()
    pixels = cam.project(pos, SIZE)
    span = float(np.linalg.norm(cam.eye - cam.target))
    for k, (centre, pixel) in enumerate(zip(pos, pixels)):
        origin, direction = camera_ray(cam, SIZE, pixel)
        assert np.linalg.norm(direction) == pytest.approx(1.0, abs=1e-14)
        off = (centre - origin) - ((centre - origin) @ direction) * direction
        assert np.linalg.norm(off) <= 1e-9 * span, (name, k)
        assert (centre - origin) @ direction > 0, "the centre lies ahead of the ray's origin"
        alone, t = nearest_hit(origin, direction, pos[[k]], rad[[k]])
        assert alone == 0 and t == pytest.approx((centre - origin) @ direction - rad[k], rel=1e-9)
        got, t = nearest_hit(origin, direction, pos, rad)
        brute = [entry(origin, direction, p, r) for p, r in zip(pos, rad)]
        assert got == int(np.argmin(brute)) and t == pytest.approx(min(brute), rel=1e-12)
        assert got == k or brute[got] < brute[k], "another sphere picked only where it is nearer"


@pytest.mark.parametrize("name", CAMERAS)
def test_the_window_point_and_the_cursor_fraction_name_one_pixel(name):
    """The cursor's window fractions (y up, as GGUI reports them) to the image's (column, row):
    the ray through the band's middle passes through the container's centre (the orbit aims there)."""
    c = container()
    cam = orbit_camera(c, CAMERAS[name], SIZE, PANEL)
    middle = (0.5 * (SIZE[0] - PANEL) / SIZE[0], 0.5)
    assert window_pixel(middle, SIZE) == pytest.approx([0.5 * (SIZE[0] - PANEL), 0.5 * SIZE[1]])
    assert window_pixel((0.0, 1.0), SIZE) == pytest.approx([0.0, 0.0]), "the top-left corner"
    origin, direction = camera_ray(cam, SIZE, window_pixel(middle, SIZE))
    rel = c.middle - origin
    assert np.linalg.norm(rel - (rel @ direction) * direction) <= 1e-9 * np.linalg.norm(cam.eye - cam.target)


@pytest.mark.parametrize("name", CAMERAS)
def test_the_front_sphere_hides_the_one_behind_it_and_a_gap_picks_nothing(name):
    c = container()
    cam = orbit_camera(c, CAMERAS[name], SIZE, PANEL)
    front = c.middle.copy()
    origin, direction = camera_ray(cam, SIZE, cam.project(front[None], SIZE)[0])
    behind = front + 0.012 * direction
    for order in ((front, behind), (behind, front)):
        got, _ = nearest_hit(origin, direction, np.array(order), np.array([0.004, 0.004]))
        assert np.array_equal(np.array(order)[got], front), "the nearer one along the ray"
    # two spheres side by side across the view, 1 mm apart: the ray through the middle of the gap
    right = cam.basis()[0]
    pair = np.array([front - 0.0045 * right, front + 0.0045 * right])
    assert nearest_hit(*camera_ray(cam, SIZE, cam.project(front[None], SIZE)[0]), pair, np.full(2, 0.004))[0] == -1
    # ... and 0.1 mm either side of the gap's middle, the one on that side
    for sign, want in ((-1, 0), (1, 1)):
        pixel = cam.project((front + sign * 0.0041 * right)[None], SIZE)[0]
        assert nearest_hit(*camera_ray(cam, SIZE, pixel), pair, np.full(2, 0.004))[0] == want


def test_the_cut_away_hides_the_near_side_from_the_pick_and_the_sphere_behind_is_picked():
    c = container()
    cam = orbit_camera(c, Orbit(40.0, 25.0), SIZE, PANEL)
    point, normal = orbit_cut(c, cam, 0.2)
    hidden = point + 0.008 * normal + np.array([0.0, 0.0, 0.004])       # in front of the plane: not drawn
    pixel = cam.project(hidden[None], SIZE)[0]
    origin, direction = camera_ray(cam, SIZE, pixel)
    drawn = hidden + ((0.02 - (hidden - point) @ normal) / -(direction @ normal)) * direction   # behind it
    assert (drawn - point) @ normal < 0 < (hidden - point) @ normal
    pos, rad = np.array([hidden, drawn, point + [0.0, 0.0, 0.02]]), np.full(3, 0.003)
    assert pick_element(origin, direction, pos, rad) == 0, "without the cut the near sphere"
    assert pick_element(origin, direction, pos, rad, (point, normal)) == 1, "with it, the one behind"
    away = camera_ray(cam, SIZE, pixel + [300.0, 0.0])
    assert pick_element(*away, pos, rad, (point, normal)) is None


# --- a click and a drag (no window) ------------------------------------------------------------


class Painter:
    """The parts of viewer3d.Painter3D that the mouse moves, without a window."""

    def __init__(self):
        self.orbit, self.size, self.right_px = Orbit(), SIZE, PANEL


def test_a_press_and_release_in_place_is_a_click_and_a_press_and_move_orbits():
    from workbench.viewer import ViewerState3D
    state = ViewerState3D(Painter(), Path("."))
    p = state.painter
    at = (0.3, 0.6)
    state.press(ti.ui.LMB, at)
    state.move(at)
    assert state.release(ti.ui.LMB, at) == at and p.orbit == Orbit(), "a click: a pick there, no turn"
    # a jitter within CLICK_PX pixels is still a click, picked where the button went down
    jitter = (at[0] + 0.7 * CLICK_PX / SIZE[0], at[1] - 0.7 * CLICK_PX / SIZE[1])
    state.press(ti.ui.LMB, at)
    state.move(jitter)
    assert state.release(ti.ui.LMB, jitter) == at and p.orbit == Orbit()
    # a drag: past CLICK_PX the view turns by the whole motion from the press, and no pick
    state.press(ti.ui.LMB, at)
    for k in range(1, 6):
        state.move((at[0] + 0.02 * k, at[1]))
    assert state.release(ti.ui.LMB, (at[0] + 0.1, at[1])) is None
    assert p.orbit.azimuth_deg == pytest.approx((Orbit().azimuth_deg - 18.0) % 360.0)
    assert p.orbit.elevation_deg == Orbit().elevation_deg
    # a right press and release in place zooms nothing and picks nothing; a right drag zooms
    state.press(ti.ui.RMB, at)
    assert state.release(ti.ui.RMB, at) is None and p.orbit.zoom == 1.0
    state.press(ti.ui.RMB, at)
    state.move((at[0], at[1] + 0.5))
    state.release(ti.ui.RMB, (at[0], at[1] + 0.5))
    assert p.orbit.zoom == pytest.approx(2.0)
    # a release of the other button leaves the drag going
    state.press(ti.ui.LMB, at)
    assert state.release(ti.ui.RMB, at) is None and state.drag is not None
    assert state.release(ti.ui.LMB, at) == at and state.drag is None


# --- the picked grain in a hand-built bed ----------------------------------------------------------

R, OVERLAP = 0.002, 1.5e-4


def write_preset(path: Path, positions, periodic=()) -> Path:
    import yaml
    tree = {"name": "picked3d", "dimension": 3, "seed": 1, "gravity": 9.81,
            "container": {"shape": "box", "width": 0.02, "depth": 0.02, "height": 0.04, "periodic": list(periodic)},
            "material": {"density": 2600, "young": 6.5e7, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
            "grains": [{"shape": "sphere", "count": len(positions), "radius": R, "placement": "explicit",
                        "positions": [[float(v) for v in p] for p in positions],
                        "velocities": [[0.1, -0.2, 0.3]] + [[0.0, 0.0, 0.0]] * (len(positions) - 1),
                        "omegas": [[1.0, -2.0, 3.0]] + [[0.0, 0.0, 0.0]] * (len(positions) - 1)}],
            "protocol": {"kind": "pour"}, "stop": {"max_time": 0.01, "when_packed": False},
            "checkpoint": {"enabled": False}}
    path.write_text(yaml.safe_dump(tree))
    return path


def test_grain_info_in_3d_counts_a_sphere_and_the_floor_and_the_overlap_in_3d(tmp_path, ti_cpu):
    """Spheres 0 and 1 in the air overlapping by OVERLAP along a slanted line, sphere 2 just above
    the floor: grain 0 touches grain 1 alone, its largest overlap OVERLAP / R (the 3-D distance),
    its velocity and spin the three components set; once sphere 2 has fallen onto the floor it
    touches wall 0 (the floor), which counts as a contact but not as an overlap with a grain."""
    from workbench.live import LiveSession
    a = np.array([0.006, 0.006, 0.01])
    u = np.array([2.0, 1.0, 2.0]) / 3.0
    b = a + (2 * R - OVERLAP) * u
    s = LiveSession(write_preset(tmp_path / "p.yaml", [a, b, [0.016, 0.016, R + 1e-6]]), out_dir=tmp_path / "live")
    info = s.grain_info(0)
    assert info.touching == [1] and info.contacts == 1
    assert info.max_overlap_ratio == pytest.approx(OVERLAP / R, rel=1e-9)
    assert info.velocity == pytest.approx([0.1, -0.2, 0.3], rel=1e-12) and len(info.velocity) == 3
    assert info.speed == pytest.approx(math.sqrt(0.14), rel=1e-12)
    assert info.omega == pytest.approx([1.0, -2.0, 3.0], rel=1e-12) and info.coat == 0.0
    other = s.grain_info(1)
    assert other.touching == [0] and other.max_overlap_ratio == pytest.approx(OVERLAP / R, rel=1e-9)
    assert s.grain_info(2).contacts == 0 and s.grain_info(2).max_overlap_ratio == 0.0
    while s.run.world.state()["element_position"][2, 2] >= R:     # sphere 2 falls its micrometre
        s.advance()
    on_floor = s.grain_info(2)
    assert on_floor.touching == ["wall 0"] and on_floor.contacts == 1 and on_floor.max_overlap_ratio == 0.0
    assert on_floor.velocity[2] == s.run.world.state()["cluster_velocity"][2, 2]


def test_grain_info_counts_the_overlap_across_a_periodic_seam_as_the_engine_does(tmp_path, ti_cpu):
    """Two spheres touching across the periodic x seam (x = 1.5 mm and x = L - 2.35 mm): the engine
    pairs them by the minimum image, and the overlap is the one across the seam."""
    from workbench.live import LiveSession
    z = 0.01
    left = [0.0015, 0.01, z]
    right = [0.02 - (2 * R - OVERLAP - 0.0015), 0.01, z]
    s = LiveSession(write_preset(tmp_path / "p.yaml", [left, right], periodic=["x"]), out_dir=tmp_path / "live")
    info = s.grain_info(0)
    assert info.touching == [1]
    assert info.max_overlap_ratio == pytest.approx(OVERLAP / R, rel=1e-9)


def test_the_same_grain_info_counts_a_2d_overlap_across_the_periodic_seam(tmp_path, ti_cpu):
    """One grain_info for both dimensions: two disks touching across a 2-D periodic x seam overlap
    by OVERLAP there (the minimum image), velocity and spin as in 2-D (two components, a scalar)."""
    import yaml
    from helpers import explicit_tree
    from workbench.live import LiveSession
    width = 0.02
    tree = explicit_tree([[0.0015, 0.02], [width - (2 * R - OVERLAP - 0.0015), 0.02]], [[0.3, 0.4], [0.0, 0.0]],
                         radius=R, width=width, height=0.04, omegas=[2.5, 0.0], protocol={"kind": "pour"},
                         checkpoint={"enabled": False})
    tree["container"]["periodic"] = ["x"]
    (tmp_path / "p.yaml").write_text(yaml.safe_dump(tree))
    info = LiveSession(tmp_path / "p.yaml", out_dir=tmp_path / "live").grain_info(0)
    assert info.touching == [1] and info.max_overlap_ratio == pytest.approx(OVERLAP / R, rel=1e-9)
    assert info.velocity == pytest.approx([0.3, 0.4], rel=1e-12) and info.speed == pytest.approx(0.5, rel=1e-12)
    assert info.omega == pytest.approx(2.5, rel=1e-12) and isinstance(info.omega, float)


def test_a_ray_picks_the_grain_the_window_draws(tmp_path, ti_cpu):
    """LiveSession.pick_ray: the grain whose sphere the ray meets first, none where it meets none;
    the pick is kept for the panel."""
    from workbench.live import LiveSession
    pos = [[0.005, 0.01, 0.01], [0.015, 0.01, 0.01]]
    s = LiveSession(write_preset(tmp_path / "p.yaml", pos), out_dir=tmp_path / "live")
    down = np.array([0.0, 0.0, -1.0])
    info = s.pick_ray(np.array([0.015, 0.0105, 0.03]), down)
    assert info is not None and info.grain == 1 and s.picked == 1
    assert s.pick_ray(np.array([0.01, 0.01, 0.03]), down) is None and s.picked is None
    # along x from the left: grain 0 first; with grain 0 cut away (its side of the plane), grain 1
    along = np.array([1.0, 0.0, 0.0])
    assert s.pick_ray(np.array([-0.01, 0.01, 0.01]), along).grain == 0
    cut = (np.array([0.01, 0.01, 0.01]), np.array([-1.0, 0.0, 0.0]))
    assert s.pick_ray(np.array([-0.01, 0.01, 0.01]), along, cut).grain == 1


# --- the projection against what GGUI draws, in a real window under Xvfb -----------------------------

VIEWS = {"start": Orbit(), "turned": Orbit(150.0, 50.0, zoom=1.3), "top": Orbit(top=True)}


def marker_snapshot():
    """Nine spheres of radius 3 mm, one at each corner of the box BOX (inset by 6 mm) and one at its
    centre, each its own cluster (its own colour), and no walls (no container edges drawn over them)."""
    from workbench.snapshot import Snapshot
    inset = 0.006
    corner = np.array([[(inset, BOX[k] - inset)[j >> k & 1] for k in range(3)] for j in range(8)])
    pos = np.vstack([corner, 0.5 * np.array(BOX)])
    n = len(pos)
    return Snapshot(t=0.0, stage="pour", gravity_factor=1.0, element_position=pos, element_radius=np.full(n, 0.003),
                    element_coat=np.zeros(n), element_cluster=np.arange(n), cluster_position=pos,
                    cluster_angle=np.tile([1.0, 0, 0, 0], (n, 1)), cluster_velocity=np.zeros((n, 3)),
                    cluster_omega=np.zeros((n, 3)), cluster_contacts=np.zeros(n, dtype=int),
                    walls=np.zeros((0, 8)), container=None, window=(0, 0, 0, *BOX),
                    packing_fraction=float("nan"), e_star=float("nan"), history={})


def draw_markers(out: Path) -> None:
    """The script's work: a visible live window (workbench.render.open_window, as workbench view
    opens it) with the panel's band, each view of VIEWS drawn and saved with its camera."""
    from workbench import render
    from workbench.viewer import panel_width_px
    from workbench.viewer3d import Painter3D
    ti.init(arch=ti.cpu, default_fp=ti.f64, log_level=ti.WARN)
    window = render.open_window("pick3d markers", SIZE, show_window=True)
    painter = Painter3D(window, SIZE)
    painter.right_px = panel_width_px(SIZE)
    cameras = {}
    for name, orbit in VIEWS.items():
        painter.orbit = orbit
        for _ in range(3):                   # a few frames, as the loop draws them
            painter.draw_scene(window.get_canvas(), marker_snapshot())
            window.show()
        painter.draw_scene(window.get_canvas(), marker_snapshot())
        with render.quiet_taichi():
            window.save_image(str(out / f"{name}.png"))
        cam = painter.camera()
        cameras[name] = {"eye": cam.eye.tolist(), "target": cam.target.tolist(), "up": cam.up.tolist(),
                         "fov_deg": cam.fov_deg, "orthographic": cam.orthographic, "half_height": cam.half_height,
                         "window": [int(v) for v in window.get_window_shape()]}
        window.show()
    (out / "cameras.json").write_text(json.dumps(cameras))
    render.destroy_window(window)


@pytest.mark.render
@pytest.mark.skipif(not shutil.which("xvfb-run"), reason="needs xvfb-run")
def test_ggui_draws_each_sphere_where_the_pick_casts_its_ray(tmp_path):
    """In a real window under Xvfb: at the pixel each sphere's centre projects to, the frame shows
    that sphere's colour, and a ray cast back from that pixel picks that sphere; 0.8 of a radius
    out from the centre on each side of it too (so that a wrong fov, aspect or band would show)."""
    from test_render3d import classify, read_png
    from workbench import render
    from workbench.render import cluster_colors
    if not render.vulkan_available():
        pytest.skip("no Vulkan driver")
    for attempt in range(2):                 # GLFW now and then fails to reach a just-started Xvfb
        done = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1280x800x24", sys.executable, __file__,
                               str(tmp_path)], capture_output=True, text=True, timeout=240,
                              env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})
        if (tmp_path / "cameras.json").is_file():
            break
    assert (tmp_path / "cameras.json").is_file(), done.stdout + done.stderr
    cameras = json.loads((tmp_path / "cameras.json").read_text())
    snap = marker_snapshot()
    pos, rad = snap.element_position, snap.element_radius
    palette = cluster_colors(np.arange(len(pos)))
    for name, doc in cameras.items():
        assert tuple(doc["window"]) == SIZE, "the window the frame was drawn in"
        cam = Camera3D(np.array(doc["eye"]), np.array(doc["target"]), np.array(doc["up"]), doc["fov_deg"],
                       doc["orthographic"], doc["half_height"])
        image = read_png(tmp_path / f"{name}.png")
        assert image.shape[:2] == (SIZE[1], SIZE[0])
        labels = classify(image, palette)
        right, up, _ = cam.basis()
        seen = 0
        for k, centre in enumerate(pos):
            origin, direction = camera_ray(cam, SIZE, cam.project(centre[None], SIZE)[0])
            if nearest_hit(origin, direction, pos, rad)[0] != k:
                continue                      # hidden behind another sphere from this view
            seen += 1
            for offset in (np.zeros(3), 0.8 * rad[k] * right, -0.8 * rad[k] * right, 0.8 * rad[k] * up,
                           -0.8 * rad[k] * up):
                pixel = cam.project((centre + offset)[None], SIZE)[0]
                col, row = (int(math.floor(v)) for v in pixel)
                want = nearest_hit(*camera_ray(cam, SIZE, pixel), pos, rad)[0]
                assert want >= 0 and labels[row, col] == want, (name, k, offset, image[row, col], palette[want])
        assert seen >= 5, (name, seen)


# --- workbench view on a 3-D preset: a click picks, a drag orbits (a real window under Xvfb) ------------


@pytest.mark.render
@pytest.mark.skipif(not (shutil.which("xvfb-run") and shutil.which("xdotool")), reason="needs xvfb-run and xdotool")
def test_in_the_live_window_a_click_on_a_grain_picks_it_and_a_drag_orbits(tmp_path):
    """workbench view on spheres_pour3d (60 spheres), paused: a click on a pixel showing a sphere
    leaves the scene as it was (no turn) and adds the picked grain's rows to the panel; a drag from
    there turns the scene."""
    from test_render3d import classify, read_png
    from test_viewer import launch_under_xvfb, quit_window, shown_on_failure, wait_for, xdotool
    from test_viewer3d import LIVE_LAUNCH, POUR3D
    from workbench import render
    from workbench.render import cluster_colors
    from workbench.viewer import panel_width_px
    if not render.vulkan_available():
        pytest.skip("no Vulkan driver")
    proc, env, window = launch_under_xvfb(tmp_path, LIVE_LAUNCH, [sys.executable, POUR3D], "packing workbench", 240)
    live = tmp_path / "chosen"
    band_w = 1000 - panel_width_px((1000, 650))

    def shot(k: int) -> np.ndarray:
        xdotool(env, "key", "p")
        wait_for((live / f"view_{k:04d}.png").is_file, 20, f"view_{k:04d}.png")
        time.sleep(0.3)                        # written whole (window.save_image, then the next frame)
        return read_png(live / f"view_{k:04d}.png").astype(int)

    with shown_on_failure(proc):
        xdotool(env, "mousemove", "--window", window, "900", "600")     # over the panel
        time.sleep(2.0)                        # the grains fall a while
        xdotool(env, "key", "space")
        time.sleep(0.5)
        before = shot(0)
        labels = classify(before[:, :band_w].astype(np.uint8), cluster_colors(np.arange(60)))
        rows, cols = np.nonzero(labels >= 0)
        k = int(np.argmin(np.hypot(rows - 325, cols - 0.5 * band_w)))   # the sphere pixel nearest the middle
        xdotool(env, "mousemove", "--window", window, str(cols[k]), str(rows[k]))
        time.sleep(0.3)
        xdotool(env, "click", "1")
        time.sleep(0.5)
        picked = shot(1)
        xdotool(env, "mousedown", "1")
        for dx in range(20, 140, 20):
            xdotool(env, "mousemove", "--window", window, str(cols[k] + dx), str(rows[k]))
            time.sleep(0.1)
        xdotool(env, "mouseup", "1")
        time.sleep(0.5)
        turned = shot(2)
        output = quit_window(proc, env, 30)
    assert proc.returncode == 0, output
    assert np.array_equal(picked[:, :band_w], before[:, :band_w]), "a click does not turn the view"
    assert np.abs(picked[:, band_w:] - before[:, band_w:]).max() > 100, "the panel shows the picked grain"
    assert np.abs(turned[:, :band_w] - before[:, :band_w]).max(axis=-1).mean() > 0.005 * 255, "a drag turns it"


if __name__ == "__main__":
    draw_markers(Path(sys.argv[1]))
