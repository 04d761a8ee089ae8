"""3-D pictures: containers from wall rows and camera framing (pure NumPy), then real offscreen
GGUI frames (marked ``render``; skipped without a Vulkan driver) checked pixel by pixel against
analytic areas and a NumPy ray-cast of the same spheres, and a movie decoded back."""
from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image

from workbench import render3d
from workbench.errors import WorkbenchError
from workbench.render import WALL_COLOR, cluster_colors, vulkan_available
from workbench.render3d import (MARGIN, Camera3D, container_from_walls, element_colours, frame3d, frame_camera,
                                movie3d)

SIZE = (400, 300)
OUTER, INNER = (0.95, 0.40, 0.15), (0.15, 0.45, 0.95)     # shell and interior colours of the lattice bed


def box_walls(lx, ly, lz=None) -> np.ndarray:
    """Wall rows of the box [0, lx] x [0, ly] x [0, lz]: floor and four sides, a lid when lz is given."""
    rows = [[0, 0, 0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 1, 0, 0, 0], [0, lx, 0, 0, -1, 0, 0, 0],
            [0, 0, 0, 0, 0, 1, 0, 0], [0, 0, ly, 0, 0, -1, 0, 0]]
    if lz is not None:
        rows.append([0, 0, 0, lz, 0, 0, -1, 0])
    return np.array(rows, dtype=np.float64)


def lattice(k: int, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres (k^3, 3) of a simple-cubic lattice filling [0, k spacing]^3, and their (i, j, l) indices."""
    index = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    return (index + 0.5) * spacing, index


# --- containers from wall rows -------------------------------------------------------------------


def test_an_open_box_ends_at_the_top_of_its_highest_sphere():
    walls = box_walls(0.2, 0.1)
    pos = np.array([[0.05, 0.05, 0.01], [0.1, 0.05, 0.07]])
    c = container_from_walls(walls, pos, 0.01)
    assert c.kind == "box"
    np.testing.assert_allclose(c.lo, [0, 0, 0])
    np.testing.assert_allclose(c.hi, [0.2, 0.1, 0.08])
    assert c.edges.shape == (12, 2, 3)
    lengths = np.sort(np.linalg.norm(c.edges[:, 1] - c.edges[:, 0], axis=1))
    np.testing.assert_allclose(lengths, [0.08] * 4 + [0.1] * 4 + [0.2] * 4)
    np.testing.assert_allclose(c.centre, [0.1, 0.05, 0.0])


def test_a_lid_closes_the_box_and_an_empty_open_box_is_as_tall_as_it_is_wide():
    np.testing.assert_allclose(container_from_walls(box_walls(0.2, 0.1, 0.3), np.zeros((0, 3)), 0.0).hi,
                               [0.2, 0.1, 0.3])
    np.testing.assert_allclose(container_from_walls(box_walls(0.2, 0.1)).hi, [0.2, 0.1, 0.2])


def test_a_cylinder_frames_its_footprint_and_its_rims_lie_on_the_wall():
    walls = np.array([[1, 0.3, -0.1, 0, 0, 0, 1, 0.05], [0, 0, 0, 0.02, 0, 0, 1, 0]])
    c = container_from_walls(walls, np.array([[0.3, -0.1, 0.1]]), 0.01)
    assert c.kind == "cylinder" and c.radius == 0.05 and c.height == pytest.approx(0.09)
    np.testing.assert_allclose(c.lo, [0.25, -0.15, 0.02])
    np.testing.assert_allclose(c.hi, [0.35, -0.05, 0.11])
    rims = c.edges.reshape(-1, 3)
    np.testing.assert_allclose(np.hypot(rims[:, 0] - 0.3, rims[:, 1] + 0.1), 0.05)
    assert set(np.round(rims[:, 2], 12)) == {0.02, 0.11}
    hull_r = np.hypot(c.hull[:, 0] - 0.3, c.hull[:, 1] + 0.1)
    assert hull_r.min() >= 0.05, "the hull's polygon is circumscribed about the rim"


def test_an_escaped_grain_widens_the_framing_and_its_sphere_joins_the_hull():
    pos = np.array([[0.05, 0.05, 0.02], [0.3, 0.05, 0.02]])         # the second left the box
    c = container_from_walls(box_walls(0.1, 0.1), pos, 0.01)
    np.testing.assert_allclose(c.hi, [0.31, 0.1, 0.03])
    assert np.isclose(c.hull[:, 0].max(), 0.31) and c.hull.shape == (8 + 8, 3), "only the outside sphere's cube"


def test_without_walls_the_spheres_alone_are_framed():
    c = container_from_walls(np.zeros((0, 8)), np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.3]]), 0.01)
    assert c.kind == "open" and c.edges.shape == (0, 2, 3)
    np.testing.assert_allclose(c.lo, [-0.01, -0.01, -0.01])
    np.testing.assert_allclose(c.hi, [0.11, 0.21, 0.31])


@pytest.mark.parametrize("walls, says", [
    (np.zeros((2, 7)), "must be (k, 8)"),
    ([[2, 0, 0, 0, 0, 0, 1, 0]], "kind must be 0 (plane) or 1 (cylinder)"),
    ([[0, 0, 0, 0, 0, 0, 2, 0]], "unit vector"),
    ([[0, 0, 0, 0, 0.6, 0, 0.8, 0]], "along x, y or z"),
    ([[1, 0, 0, 0, 0, 0, 1, 0.1], [1, 0, 0, 0, 0, 0, 1, 0.2]], "one cylinder"),
    ([[1, 0, 0, 0, 0.6, 0, 0.8, 0.1]], "upright cylinders only"),
    ([[1, 0, 0, 0, 0, 0, 1, 0.1], [0, 0, 0, 0, 1, 0, 0, 0]], "normal to its axis"),
    ([[1, 0, 0, 0, 0, 0, 1, 0.0]], "radius must be > 0"),
    ([[0, 0, 0, 1, 0, 0, 1, 0], [0, 0, 0, 0.5, 0, 0, -1, 0]], "no room"),
])
def test_bad_wall_rows_are_one_line_naming_the_row(walls, says):
    with pytest.raises(WorkbenchError) as info:
        container_from_walls(walls)
    message = str(info.value)
    assert says in message and "\n" not in message and "walls" in message, message


# --- cameras (pure) --------------------------------------------------------------------------------


@pytest.mark.parametrize("walls", [box_walls(0.2, 0.1, 0.05), box_walls(0.05, 0.05, 0.3),
                                   np.array([[1, 0, 0, 0, 0, 0, 1, 0.1], [0, 0, 0, 0, 0, 0, 1, 0]])])
@pytest.mark.parametrize("view", ["perspective", "top"])
@pytest.mark.parametrize("size", [(400, 300), (200, 400)])
def test_the_camera_frames_the_hull_exactly_inside_the_margin(walls, view, size):
    c = container_from_walls(walls)
    cam = frame_camera(c, view, size)
    ndc = (cam.project(c.hull, size) - 0.5 * np.array(size)) / (0.5 * np.array(size))
    assert np.abs(ndc).max() == pytest.approx(1.0 - MARGIN, rel=1e-9), "tight in one direction"
    assert cam.to_camera(c.hull)[:, 2].min() > 0, "everything in front of the camera"


def test_the_perspective_camera_looks_down_from_the_front_at_the_set_angles():
    c = container_from_walls(box_walls(0.1, 0.1, 0.1))
    cam = frame_camera(c, "perspective", SIZE)
    back = cam.eye - cam.target
    assert math.degrees(math.asin(back[2] / np.linalg.norm(back))) == pytest.approx(render3d.ELEVATION_DEG)
    assert math.degrees(math.atan2(back[1], back[0])) == pytest.approx(render3d.AZIMUTH_DEG)
    np.testing.assert_allclose(cam.target, [0.05, 0.05, 0.05])


def test_projection_agrees_with_ggui_cameras_own_matrices():
    """Camera3D.project against the view and projection matrices of GGUI's ti.ui.Camera."""
    ti = pytest.importorskip("taichi")
    c = container_from_walls(box_walls(0.3, 0.2, 0.1))
    points = np.random.default_rng(0).uniform(c.lo, c.hi, (50, 3))
    for view in ("perspective", "top"):
        cam = frame_camera(c, view, SIZE)
        gg = ti.ui.Camera()
        gg.position(*cam.eye)
        gg.lookat(*cam.target)
        gg.up(*cam.up)
        gg.fov(cam.fov_deg)
        if cam.orthographic:
            half_w = cam.half_height * SIZE[0] / SIZE[1]
            gg.projection_mode(ti.ui.ProjectionMode.Orthogonal)
            gg.left(-half_w), gg.right(half_w), gg.top(-cam.half_height), gg.bottom(cam.half_height)
        clip = np.c_[points, np.ones(len(points))] @ np.array(gg.get_view_matrix()) \
            @ np.array(gg.get_projection_matrix(SIZE[0] / SIZE[1]))      # row vectors, as GGUI returns them
        ndc = clip[:, :2] / clip[:, 3:]                 # OpenGL's convention: y up, as GGUI draws
        pixels = np.c_[(1 + ndc[:, 0]) * SIZE[0] / 2, (1 - ndc[:, 1]) * SIZE[1] / 2]
        np.testing.assert_allclose(cam.project(points, SIZE), pixels, atol=1e-3)


def test_unknown_view_and_colour_are_one_line_with_the_choices():
    c = container_from_walls(box_walls(0.1, 0.1))
    with pytest.raises(WorkbenchError, match="view 'side': must be one of perspective, top, cutaway"):
        frame_camera(c, "side", SIZE)
    with pytest.raises(WorkbenchError, match="colour 'rainbow': must be one of cluster, height, speed"):
        element_colours("rainbow", np.zeros((1, 3)))


@pytest.mark.parametrize("size", [(0, 100), (100,), "big"])
def test_a_bad_picture_size_is_one_line_before_any_window_opens(size, monkeypatch, tmp_path):
    monkeypatch.setattr(render3d, "open_window", lambda *a, **k: pytest.fail("no window for a bad size"))
    with pytest.raises(WorkbenchError, match=r"^size .*: (must be|width and height must be at least 16)"):
        frame3d(tmp_path / "f.png", [[0, 0, 0]], 0.01, OUTER, box_walls(0.1, 0.1), "top", size)


def test_height_and_speed_colours_follow_the_scale_ends():
    from matplotlib import colormaps
    pos = np.array([[0, 0, 0.0], [0, 0, 0.05], [0, 0, 0.1]])
    colours, legend = element_colours("height", pos, z_range=(0.0, 0.1))
    np.testing.assert_allclose(colours[[0, 2]], np.array(colormaps["plasma"]([0.0, 1.0]))[:, :3], atol=1e-6)
    assert "0-0.1 m" in legend
    velocity = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]])       # |v| = 0 and 5 m/s
    colours, legend = element_colours("speed", pos, element_cluster=[0, 1, 1], cluster_velocity=velocity)
    np.testing.assert_allclose(colours, np.array(colormaps["viridis"]([0.0, 1.0, 1.0]))[:, :3], atol=1e-6)
    assert f"0-{np.percentile([0.0, 5.0], 98):.3g} m/s" in legend, "the 2-D renderer's speed scale"
    np.testing.assert_array_equal(element_colours("cluster", pos, [4, 4, 7])[0], cluster_colors([4, 4, 7]))


# --- a NumPy ray-cast of the same spheres (the oracle of the pictures) ---------------------------


def ray_cast(camera: Camera3D, size, centres, radii, labels) -> np.ndarray:
    """Label (H, W) of the sphere first hit through each pixel's centre, -1 where none is hit."""
    width, height = size
    cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    r, u, f = camera.basis()
    if camera.orthographic:
        per_px = camera.half_height / (0.5 * height)
        origin = camera.eye + ((cols - 0.5 * width) * per_px)[..., None] * r \
            + ((0.5 * height - rows) * per_px)[..., None] * u
        direction = np.broadcast_to(f, origin.shape)
    else:
        focal = 0.5 * height / math.tan(math.radians(0.5 * camera.fov_deg))
        direction = ((cols - 0.5 * width) / focal)[..., None] * r + ((0.5 * height - rows) / focal)[..., None] * u + f
        direction = direction / np.linalg.norm(direction, axis=-1, keepdims=True)
        origin = np.broadcast_to(camera.eye, direction.shape)
    o, d = origin.reshape(-1, 3), direction.reshape(-1, 3)
    best, label = np.full(o.shape[0], np.inf), np.full(o.shape[0], -1)
    for centre, radius, lab in zip(centres, np.broadcast_to(radii, (len(centres),)), labels):
        oc = o - centre
        b = np.einsum("ij,ij->i", oc, d)
        disc = b * b - (np.einsum("ij,ij->i", oc, oc) - radius * radius)
        t = -b - np.sqrt(np.where(disc >= 0, disc, np.inf))
        hit = (disc >= 0) & (t > 0) & (t < best)
        best[hit], label[hit] = t[hit], lab
    return label.reshape(height, width)


def classify(image: np.ndarray, palette) -> np.ndarray:
    """Label (H, W) of the palette colour each pixel is a shade of (lit between the ambient
    level and full light), -1 for none (background, container lines, blended rims)."""
    pixels = image.astype(np.float64) / 255.0
    label = np.full(image.shape[:2], -1)
    for i, colour in enumerate(np.asarray(palette, dtype=np.float64)):
        shade = pixels @ colour / (colour @ colour)
        residual = np.abs(pixels - shade[..., None] * colour).max(axis=-1)
        label[(shade >= 0.8 * render3d.AMBIENT) & (shade <= 1.02) & (residual <= 0.04)] = i
    return label


def test_the_ray_cast_oracle_sees_one_centred_sphere_at_its_silhouette():
    cam = Camera3D(np.array([0.0, 0.0, -1.0]), np.zeros(3), np.array([0.0, 1.0, 0.0]), 40.0)
    label = ray_cast(cam, (201, 201), [np.zeros(3)], 0.1, [0])
    focal = 100.5 / math.tan(math.radians(20.0))
    silhouette = focal * 0.1 / math.sqrt(1.0 - 0.01)                 # tan of the half-angle asin(r / D)
    assert (label == 0).sum() == pytest.approx(math.pi * silhouette ** 2, rel=0.02)


# --- real offscreen frames -----------------------------------------------------------------------

needs_vulkan = pytest.mark.skipif(not vulkan_available(), reason="no Vulkan driver (apt-get install "
                                  "libvulkan1 mesa-vulkan-drivers)")
render = pytest.mark.render


def read_png(path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB"))


@render
@needs_vulkan
def test_top_view_covers_pi_over_8_of_the_box_in_each_checkerboard_colour(ti_cpu, tmp_path):
    """A simple-cubic bed of touching spheres seen from above: each column shows one disc of
    radius a/2 in its a x a cell, so each of two checkerboard colours covers pi/8 of the box."""
    k, a = 4, 0.02
    pos, index = lattice(k, a)
    clusters = (index[:, 0] + index[:, 1]) % 2
    colours, _ = element_colours("cluster", pos, clusters)
    container = container_from_walls(box_walls(k * a, k * a), pos, a / 2)
    image = read_png(frame3d(tmp_path / "top.png", pos, a / 2, colours, container, "top", SIZE))
    cam = frame_camera(container, "top", SIZE)
    (c0, r0), (c1, r1) = cam.project(np.array([[0, k * a, k * a], [k * a, 0, k * a]]), SIZE)
    box = np.s_[int(round(r0)):int(round(r1)), int(round(c0)):int(round(c1))]
    labels = classify(image[box], cluster_colors([0, 1]))
    side_px = c1 - c0
    r_px = 0.5 * a * side_px / (k * a)
    # a disc's area in whole pixels is off by at most about half its rim (pi r_px), and the box's
    # lines (EDGE_WIDTH_PX wide, half over the box) hide a band of the outer cells
    tolerance = math.pi / 8 * (1.0 / r_px) + 2.0 * render3d.EDGE_WIDTH_PX / side_px
    for colour in (0, 1):
        fraction = (labels == colour).mean()
        assert fraction == pytest.approx(math.pi / 8, abs=tolerance), (colour, fraction, tolerance)
    assert (labels == -1).mean() == pytest.approx(1 - math.pi / 4, abs=2 * tolerance)


@render
@needs_vulkan
@pytest.mark.parametrize("view", ["perspective", "top"])
def test_a_sphere_is_drawn_at_its_true_size(ti_cpu, tmp_path, view):
    """One sphere in the middle of a box: its disc has the area of the ray-cast silhouette."""
    centre, radius = np.array([0.05, 0.05, 0.05]), 0.01
    container = container_from_walls(box_walls(0.1, 0.1, 0.1))
    image = read_png(frame3d(tmp_path / "one.png", [centre], [radius], OUTER, container, view, SIZE))
    drawn = (classify(image, [OUTER]) == 0).sum()
    expected = (ray_cast(frame_camera(container, view, SIZE), SIZE, [centre], radius, [0]) == 0).sum()
    r_px = math.sqrt(expected / math.pi)
    assert drawn == pytest.approx(expected, abs=2 * math.pi * r_px), (drawn, expected)


def shell_bed(k: int = 5, a: float = 0.02):
    """A k^3 simple-cubic lattice of spheres of radius 0.75 a, shell OUTER and interior INNER.

    With r > a / sqrt(2) (the covering radius of a square lattice) every point of each face's
    mid-plane lies in a shell sphere, and the interior spheres lie strictly inside the cube of
    those mid-planes: no line of sight from outside reaches an interior sphere before a shell one.
    """
    pos, index = lattice(k, a)
    inner = np.all((index > 0) & (index < k - 1), axis=1)
    return pos, 0.75 * a, inner, container_from_walls(box_walls(k * a, k * a, k * a), pos, 0.75 * a)


@render
@needs_vulkan
def test_cutaway_shows_the_interior_that_the_perspective_view_hides(ti_cpu, tmp_path):
    pos, radius, inner, container = shell_bed()
    colours = np.where(inner[:, None], INNER, OUTER)
    outside = read_png(frame3d(tmp_path / "p.png", pos, radius, colours, container, "perspective", SIZE))
    cut = read_png(frame3d(tmp_path / "c.png", pos, radius, colours, container, "cutaway", SIZE))
    seen_outside, seen_cut = classify(outside, [OUTER, INNER]), classify(cut, [OUTER, INNER])
    assert (seen_outside == 0).sum() > 0.1 * outside.size / 3
    assert (seen_outside == 1).sum() == 0, "the closed shell hides the interior"
    cam = frame_camera(container, "cutaway", SIZE)
    point, normal = render3d.cut_plane(container, cam)
    kept = render3d.behind_cut(pos, point, normal)
    assert 0 < kept.sum() < len(pos)
    oracle = ray_cast(cam, SIZE, pos[kept], radius, inner[kept].astype(int))
    expected = (oracle == 1).sum()
    assert expected > 0.05 * oracle.size
    # sprites are discs of radius f r / D where a true off-axis sphere is a slightly larger
    # ellipse, and rims blend with what lies behind: allow 10 % of the interior's area
    assert (seen_cut == 1).sum() == pytest.approx(expected, rel=0.10), ((seen_cut == 1).sum(), expected)
    agree = ((seen_cut == oracle) | (seen_cut == -1) | (oracle == -1)).mean()
    assert agree > 0.97, "where both see a sphere they see the same colour"


@render
@needs_vulkan
@pytest.mark.parametrize("view", ["perspective", "top", "cutaway"])
@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_the_whole_container_is_inside_the_picture_and_fills_it(ti_cpu, tmp_path, view, shape):
    if shape == "box":
        walls = box_walls(0.2, 0.1)
    else:
        walls = np.array([[1, 0.0, 0.0, 0, 0, 0, 1, 0.05], [0, 0, 0, 0, 0, 0, 1, 0]])
    pos = np.array([[0.02, 0.02, 0.01], [0.0, 0.0, 0.06]]) if shape == "cylinder" else \
        np.array([[0.05, 0.05, 0.01], [0.15, 0.05, 0.08]])
    container = container_from_walls(walls, pos, 0.01)
    image = read_png(frame3d(tmp_path / "f.png", pos, 0.01, OUTER, container, view, SIZE))
    assert image.shape == (SIZE[1], SIZE[0], 3)
    edge = np.all(np.abs(image.astype(int) - np.rint(255 * np.array(WALL_COLOR))) <= 12, axis=-1)
    assert edge.sum() > 100
    assert not (edge[0].any() or edge[-1].any() or edge[:, 0].any() or edge[:, -1].any()), "edges cut off"
    rows, cols = np.nonzero(edge)
    cam = frame_camera(container, view, SIZE)
    drawn = container.edges.reshape(-1, 3)
    expect_cols, expect_rows = cam.project(drawn, SIZE).T
    slack = render3d.EDGE_WIDTH_PX + 1.5
    assert cols.min() == pytest.approx(expect_cols.min(), abs=slack) and \
        cols.max() == pytest.approx(expect_cols.max(), abs=slack)
    assert rows.min() == pytest.approx(expect_rows.min(), abs=slack) and \
        rows.max() == pytest.approx(expect_rows.max(), abs=slack)
    gaps = np.array([cols.min(), SIZE[0] - 1 - cols.max(), rows.min(), SIZE[1] - 1 - rows.max()])
    half = 0.5 * np.array([SIZE[0], SIZE[0], SIZE[1], SIZE[1]])
    assert (gaps / half).min() == pytest.approx(MARGIN, abs=slack / half.min()), "it fills the picture to the margin"


@render
@needs_vulkan
def test_the_png_has_the_size_asked_for(ti_cpu, tmp_path):
    path = frame3d(tmp_path / "odd" / "f.png", [[0.05, 0.05, 0.02]], 0.02, OUTER, box_walls(0.1, 0.1),
                   "perspective", (333, 211))
    with Image.open(path) as image:
        assert image.size == (333, 211) and image.format == "PNG"


@render
@needs_vulkan
def test_movie_follows_a_sphere_across_the_box(ti_cpu, tmp_path):
    import imageio.v3 as iio
    frames = [{"element_position": np.array([[x, 0.05, 0.02]]), "cluster_velocity": np.array([[1.0, 0, 0]])}
              for x in (0.02, 0.05, 0.08)]
    movie = movie3d(frames, tmp_path / "m.mp4", fps=10, element_radius=0.015, walls=box_walls(0.1, 0.1),
                    colour="speed", view="top", size=(160, 120))
    decoded = iio.imread(movie, plugin="FFMPEG")
    assert decoded.shape == (3, 120, 160, 3)
    cam = frame_camera(container_from_walls(box_walls(0.1, 0.1), np.concatenate([f["element_position"]
                                                                                 for f in frames]), 0.015),
                       "top", (160, 120))
    rgb = decoded.astype(int)
    lit = (rgb[..., 0] + rgb[..., 1]) // 2 - rgb[..., 2] > 60      # the sphere: viridis' top, yellow
    for frame, state in zip(lit, frames):
        cols = np.nonzero(frame[60])[0]
        expected = cam.project(state["element_position"], (160, 120))[0, 0]
        assert abs(0.5 * (cols.min() + cols.max()) - expected) <= 3
    assert not list(tmp_path.glob(".m.frames.*")), "the frame folder is removed"
