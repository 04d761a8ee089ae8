"""Rendering: the world-to-canvas mapping (pure), real offscreen GGUI frames checked pixel by
pixel (marked ``render``; skipped without a Vulkan driver), and movies decoded back."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from workbench import render
from workbench.movie import frame_path, write_gif, write_movie
from workbench.render import (BACKGROUND, COAT_COLOR, ESTAR_COLOR, PHI_COLOR, RenderUnavailable, Renderer,
                              canvas_to_pixel, cluster_colors, coat_scale, radius_to_canvas, stage_color,
                              view_bounds, vulkan_available, world_to_canvas)
from workbench.snapshot import Snapshot

BOX = (0.1, 0.1)                    # container used by the render tests, m
SIZE = (320, 240)                   # small frames keep the render tests fast
BOUNDS = (0.0, 0.0, 0.1, 0.1)       # the container exactly: 2400 px/m, x offset 40 px


def make_snapshot(positions, radii, coats=0.0, clusters=None, container=BOX, t=0.0, stage="pour",
                  history=None, phi=float("nan"), e_star=float("nan")) -> Snapshot:
    """A Snapshot of disks (or glued clusters when ``clusters`` repeats ids) in an open box.

    ``positions`` (m, 2) and ``radii``, ``coats`` (scalars or (m,)) in metres; velocities and
    contacts are zero; the measurement window is the box's middle half near the floor.
    """
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    m = positions.shape[0]
    clusters = np.arange(m) if clusters is None else np.asarray(clusters, dtype=np.int64)
    n = int(clusters.max()) + 1 if m else 0
    width, height = container
    return Snapshot(
        t=t, stage=stage, gravity_factor=1.0, element_position=positions,
        element_radius=np.broadcast_to(np.asarray(radii, dtype=np.float64), (m,)).copy(),
        element_coat=np.broadcast_to(np.asarray(coats, dtype=np.float64), (m,)).copy(),
        element_cluster=clusters,
        cluster_position=np.array([positions[clusters == c].mean(axis=0) for c in range(n)]).reshape(n, 2),
        cluster_angle=np.zeros(n), cluster_velocity=np.zeros((n, 2)), cluster_omega=np.zeros(n),
        cluster_contacts=np.zeros(n, dtype=np.int64),
        walls=np.array([[[0, 0], [width, 0]], [[0, 0], [0, height]], [[width, 0], [width, height]]], float),
        container=container, window=(0.25 * width, 0.05 * height, 0.5 * width, 0.2 * height),
        packing_fraction=phi, e_star=e_star, history=history or {})


def rgb8(color) -> np.ndarray:
    return np.rint(255 * np.asarray(color, dtype=np.float64)).astype(int)


def pixel_at(image: np.ndarray, point_m, bounds=BOUNDS, size=SIZE) -> np.ndarray:
    """The RGB pixel of ``image`` under the world point ``point_m`` (m)."""
    col, row = canvas_to_pixel(world_to_canvas(np.asarray(point_m, float), bounds, size), size)
    return image[int(row), int(col)].astype(int)


def around(image: np.ndarray, point_m, half_m: float, bounds=BOUNDS, size=SIZE) -> np.ndarray:
    """The square of ``image`` within ``half_m`` metres of the world point ``point_m``."""
    (c0, r1), (c1, r0) = canvas_to_pixel(world_to_canvas(
        np.asarray(point_m, float) + np.array([[-half_m, -half_m], [half_m, half_m]]), bounds, size), size)
    return image[max(int(r0), 0): int(r1) + 1, max(int(c0), 0): int(c1) + 1]


def count_color(image: np.ndarray, color, tol: int = 3) -> int:
    """How many pixels of ``image`` are within ``tol`` of ``color`` in every channel."""
    return int(np.all(np.abs(image.astype(int) - rgb8(color)) <= tol, axis=-1).sum())


# --- pure mapping ---------------------------------------------------------------------------


def test_world_to_canvas_maps_corners_and_centre_of_a_matching_box():
    bounds, size = (-1.0, 2.0, 3.0, 4.0), (400, 200)           # 4 m x 2 m into 400 x 200 px
    corners = world_to_canvas([[-1, 2], [3, 2], [3, 4], [-1, 4], [1, 3]], bounds, size)
    np.testing.assert_allclose(corners, [[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], atol=1e-12)


def test_world_to_canvas_keeps_aspect_and_centres_a_square_in_a_wide_window():
    bounds, size = (0.0, 0.0, 1.0, 1.0), (200, 100)            # 100 px/m, 50 px free each side
    out = world_to_canvas([[0, 0], [1, 1], [0.5, 0.5]], bounds, size)
    np.testing.assert_allclose(out, [[0.25, 0.0], [0.75, 1.0], [0.5, 0.5]], atol=1e-12)
    px = out * np.array(size)
    assert px[1, 0] - px[0, 0] == pytest.approx(px[1, 1] - px[0, 1]), "1 m must span as many px in x as in y"


def test_world_to_canvas_centres_a_wide_box_vertically_in_a_tall_window():
    out = world_to_canvas([[0, 0], [4, 1]], (0.0, 0.0, 4.0, 1.0), (100, 200))   # 25 px/m
    np.testing.assert_allclose(out, [[0.0, 0.4375], [1.0, 0.5625]], atol=1e-12)


def test_radius_is_a_fraction_of_the_window_height():
    np.testing.assert_allclose(radius_to_canvas([0.1, 0.25], (0.0, 0.0, 1.0, 1.0), (200, 100)), [0.1, 0.25])
    assert render.pixel_scale((0.0, 0.0, 1.0, 1.0), (200, 100)) == pytest.approx(100.0)


def test_canvas_to_pixel_flips_y_to_top_down_rows():
    np.testing.assert_allclose(canvas_to_pixel([[0, 0], [1, 1], [0.25, 0.75]], (200, 100)),
                               [[0, 100], [200, 0], [50, 25]])


@pytest.mark.parametrize("bounds", [(0, 0, 0, 1), (0, 1, 1, 0.5)])
def test_degenerate_bounds_are_rejected(bounds):
    with pytest.raises(ValueError, match="bounds"):
        world_to_canvas([[0, 0]], bounds, (100, 100))


@pytest.mark.parametrize("container", [(0.3, 1.2), (2.0, 0.2)])
def test_view_bounds_frame_the_container_below_the_hud_band(container):
    size, top_px = (1280, 720), 52
    bounds = view_bounds(container, size, top_px=top_px)
    assert (bounds[2] - bounds[0]) / (bounds[3] - bounds[1]) == pytest.approx(size[0] / size[1])
    corners = world_to_canvas([[0, 0], container], bounds, size)
    assert np.all((corners > 0) & (corners < 1)), corners
    assert corners[1, 1] <= 1 - top_px / size[1], "container top must stay below the HUD band"
    assert corners.mean(axis=0)[0] == pytest.approx(0.5), "container centred horizontally"


def test_coat_scale_widens_only_sub_pixel_coats():
    px_per_m, radius = 1000.0, np.full(2, 0.01)
    assert coat_scale(np.zeros(2), radius, px_per_m) == 0.0
    assert coat_scale(np.array([0.0, 0.002]), radius, px_per_m) == 1.0           # 2 px: to scale
    scale = coat_scale(np.array([1e-5, 3e-5]), radius, px_per_m)                 # 0.03 px
    assert scale == int(scale) and scale >= 2
    assert 3e-5 * px_per_m * scale >= render.MIN_COAT_PX


def test_widened_coats_stay_thinner_than_their_grains():
    radius, coat = np.array([1e-4, 1e-3]), np.array([1e-5, 1e-5])                 # grains 0.1 and 1 px
    scale = coat_scale(coat, radius, 1000.0)
    assert scale == 5, "capped at 0.5 x the smallest coated radius over its coat"
    assert np.all(scale * coat <= render.MAX_COAT_TO_RADIUS * radius)


def test_cluster_colours_are_stable_and_differ_between_neighbours():
    a, b = cluster_colors(np.arange(50)), cluster_colors(np.arange(50))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (50, 3) and a.min() >= 0 and a.max() <= 1
    assert np.min(np.abs(np.diff(a, axis=0)).sum(axis=1)) > 0.1, "consecutive clusters must look different"
    assert min(np.abs(a - COAT_COLOR).sum(axis=1)) > 0.2, "no grain may look like a coat"


def test_orientation_colours_follow_the_major_axis_modulo_180_degrees():
    import dataclasses
    from workbench.render import element_colors
    snap = make_snapshot([[0.01, 0.01], [0.03, 0.01], [0.05, 0.01], [0.07, 0.01]], 0.004)
    snap = dataclasses.replace(snap, cluster_angle=np.array([0.0, np.pi, np.pi / 2, -np.pi / 2]))
    colors, legend = element_colors(snap, "orientation")
    assert "major axis" in legend
    assert np.abs(colors[0] - colors[1]).max() < 0.02, "an axis at 0 and at 180 deg is the same axis"
    assert np.abs(colors[2] - colors[3]).max() < 0.02, "90 and -90 deg likewise"
    assert np.abs(colors[0] - colors[2]).sum() > 0.3, "perpendicular axes look different"


def test_unknown_colour_mode_is_rejected_with_the_choices():
    with pytest.raises(ValueError, match="cluster, speed, contacts, orientation, stage"):
        render.ScenePainter(SIZE, color_mode="rainbow")


def test_renderer_without_vulkan_raises_before_touching_ti_ui(monkeypatch):
    def no_window(*args, **kwargs):
        raise AssertionError("ti.ui.Window must not be reached without Vulkan")

    monkeypatch.setattr(render, "vulkan_available", lambda: False)
    monkeypatch.setattr(render.ti.ui, "Window", no_window)
    with pytest.raises(RenderUnavailable) as info:
        Renderer(SIZE)
    assert "apt-get install libvulkan1 mesa-vulkan-drivers" in str(info.value)
    assert "--no-render" in str(info.value)


# --- real offscreen frames --------------------------------------------------------------------

needs_vulkan = pytest.mark.skipif(not vulkan_available(), reason="no Vulkan driver (apt-get install "
                                  "libvulkan1 mesa-vulkan-drivers)")


@pytest.fixture
def renderer(ti_cpu):
    """A factory of offscreen renderers (small, framing BOX exactly by default), closed after
    the test. One at a time: GGUI crashes destroying a second window that has drawn."""
    made = []

    def make(**options):
        options.setdefault("bounds", BOUNDS)
        options.setdefault("size", SIZE)
        made.append(Renderer(**options))
        return made[-1]

    yield make
    assert len(made) <= 1, "open one Renderer per test"
    for r in made:
        r.close()


@pytest.mark.render
@needs_vulkan
def test_a_grain_is_drawn_in_its_colour_at_its_true_radius(renderer):
    centre, radius = (0.03, 0.04), 0.01                        # 24 px radius
    image = renderer(color_mode="stage", inset=False).image(make_snapshot([centre], radius, stage="hold"))
    assert image.shape == (SIZE[1], SIZE[0], 3) and image.dtype == np.uint8
    grain = rgb8(stage_color("hold"))
    for dx in (0.0, 0.8 * radius, -0.8 * radius):
        assert np.abs(pixel_at(image, (centre[0] + dx, centre[1])) - grain).max() <= 2
    assert np.abs(pixel_at(image, (centre[0], centre[1] + 0.8 * radius)) - grain).max() <= 2
    for far in ((centre[0] + 1.2 * radius, centre[1]), (0.08, 0.08)):
        assert np.abs(pixel_at(image, far) - rgb8(BACKGROUND)).max() <= 2, far


@pytest.mark.render
@needs_vulkan
def test_cluster_colour_mode_uses_the_clusters_colour(renderer):
    snapshot = make_snapshot([[0.03, 0.05], [0.07, 0.05]], 0.008, clusters=[0, 1])
    image = renderer(inset=False).image(snapshot)
    expected = rgb8(cluster_colors(np.array([0, 1])))
    assert np.abs(pixel_at(image, (0.03, 0.05)) - expected[0]).max() <= 2
    assert np.abs(pixel_at(image, (0.07, 0.05)) - expected[1]).max() <= 2


@pytest.mark.render
@needs_vulkan
def test_coat_ring_shows_only_with_show_coats(renderer):
    centre, radius, coat = (0.05, 0.05), 0.008, 0.003           # ring 7.2 px wide
    snapshot = make_snapshot([centre], radius, coats=coat)
    ring_point = (centre[0] + radius + 0.5 * coat, centre[1])
    r = renderer(inset=False, show_coats=True)
    with_coats = r.image(snapshot)
    r.show_coats = False
    without = r.image(snapshot)
    assert np.abs(pixel_at(with_coats, ring_point) - rgb8(COAT_COLOR)).max() <= 2
    assert np.abs(pixel_at(without, ring_point) - rgb8(BACKGROUND)).max() <= 2
    assert count_color(around(with_coats, centre, 2 * radius), COAT_COLOR) > 200
    assert count_color(around(without, centre, 2 * radius), COAT_COLOR) == 0


@pytest.mark.render
@needs_vulkan
def test_sub_pixel_coats_are_widened_and_labelled(renderer):
    r = renderer(inset=False)
    snapshot = make_snapshot([[0.05, 0.05]], 0.008, coats=1e-5)   # 0.024 px: invisible to scale
    info = r.draw(snapshot)
    assert info.coat_scale >= 2
    assert f"coats x{info.coat_scale:.0f} for visibility" in r.painter.hud_lines(snapshot, info)[1]
    assert count_color(around(r.image(snapshot), (0.05, 0.05), 0.012), COAT_COLOR) > 50


@pytest.mark.render
@needs_vulkan
def test_hud_text_is_drawn_and_follows_the_snapshot(renderer):
    r = renderer(inset=False)
    band = np.s_[: r.painter.hud_px, : SIZE[0] // 2]
    first = r.image(make_snapshot([[0.05, 0.05]], 0.005, t=1.0, phi=0.61, e_star=1e-3))[band]
    later = r.image(make_snapshot([[0.05, 0.05]], 0.005, t=2.5, phi=0.83, e_star=1e-6))[band]
    assert count_color(first, BACKGROUND, tol=10) < first.shape[0] * first.shape[1] - 100, "no text pixels"
    assert np.any(first != later), "the HUD must change with t, phi and E*"


@pytest.mark.render
@needs_vulkan
def test_inset_plots_history_curves(renderer):
    t = np.linspace(0.0, 4.0, 100)
    history = {"t": t, "packing_fraction": 0.6 + 0.05 * t, "e_star": np.exp(-3 * t)}
    r = renderer(size=(640, 360), bounds=None)
    left, top, right, bottom = r.painter.inset_box_px()
    with_history = r.image(make_snapshot([[0.05, 0.01]], 0.005, history=history))[top:bottom, left:right]
    empty = r.image(make_snapshot([[0.05, 0.01]], 0.005))[top:bottom, left:right]
    assert count_color(with_history, PHI_COLOR, tol=8) > 100
    assert count_color(with_history, ESTAR_COLOR, tol=8) > 100
    assert count_color(empty, PHI_COLOR, tol=8) == 0


@pytest.mark.render
@needs_vulkan
def test_inset_tolerates_missing_and_invalid_history(renderer):
    r = renderer(size=(640, 360), bounds=None)
    history = {"t": np.array([0.0, 1.0, 2.0]), "packing_fraction": np.full(3, np.nan),
               "e_star": np.array([0.0, -1.0, np.nan])}
    info = r.draw(make_snapshot([[0.05, 0.01]], 0.005, history=history))
    assert info.phi_range is None and info.log_e_range is None and info.t_range is None


@pytest.mark.render
@needs_vulkan
def test_repeated_frames_are_identical_and_save_writes_the_same_png(renderer, tmp_path):
    r = renderer()
    snapshot = make_snapshot([[0.02, 0.02], [0.06, 0.03]], [0.006, 0.004], coats=0.001, t=0.5)
    first, second = r.image(snapshot), r.image(snapshot)
    np.testing.assert_array_equal(first, second)
    path = r.save(snapshot, tmp_path / "frames" / "frame_000000.png")
    np.testing.assert_array_equal(np.asarray(Image.open(path).convert("RGB")), first)


@pytest.mark.render
@needs_vulkan
def test_close_leaves_no_imgui_ini_behind(ti_cpu, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = Renderer(SIZE, bounds=BOUNDS)
    r.image(make_snapshot([[0.05, 0.05]], 0.005))
    r.close()
    assert not (tmp_path / "imgui.ini").exists()


@pytest.mark.render
@needs_vulkan
def test_element_count_may_change_between_frames(renderer):
    r = renderer(inset=False, color_mode="stage")
    r.image(make_snapshot([[0.03, 0.05]], 0.005, stage="hold"))
    image = r.image(make_snapshot([[0.03, 0.05], [0.07, 0.05]], 0.005, stage="hold"))
    assert np.abs(pixel_at(image, (0.07, 0.05)) - rgb8(stage_color("hold"))).max() <= 2


# --- movies -------------------------------------------------------------------------------------


def write_frames(folder, count: int, width: int, height: int) -> None:
    """``count`` frames with a white bar moving right by 8 px per frame."""
    for i in range(count):
        frame = np.zeros((height, width, 3), np.uint8)
        frame[:, 8 * i: 8 * i + 8] = 255
        Image.fromarray(frame).save(frame_path(folder, i))


def test_movie_decodes_with_every_frame_at_the_right_size(tmp_path):
    import imageio.v3 as iio
    write_frames(tmp_path, 9, 96, 64)
    movie = write_movie(tmp_path, tmp_path / "movie.mp4", fps=30)
    frames = iio.imread(movie, plugin="FFMPEG")
    assert frames.shape == (9, 64, 96, 3)
    bar = frames[:, 32, :, :].mean(axis=-1).argmax(axis=1)
    np.testing.assert_array_less(np.abs(bar - (8 * np.arange(9) + 3.5)), 6)
    assert iio.immeta(movie, plugin="FFMPEG")["codec"] == "h264"
    assert not list(tmp_path.glob(".*partial*")), "no temporary file left behind"


def test_movie_pads_odd_frame_sizes_to_even(tmp_path):
    import imageio.v3 as iio
    write_frames(tmp_path, 3, 81, 45)
    assert iio.imread(write_movie(tmp_path, tmp_path / "m.mp4"), plugin="FFMPEG").shape == (3, 46, 82, 3)


def test_movie_of_an_empty_folder_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="no frames"):
        write_movie(tmp_path, tmp_path / "m.mp4")


def test_gif_is_downscaled_and_keeps_every_frame(tmp_path):
    write_frames(tmp_path, 5, 96, 64)
    with Image.open(write_gif(tmp_path, tmp_path / "m.gif", scale=0.5)) as gif:
        assert gif.size == (48, 32) and gif.n_frames == 5
