"""A hopper: container.funnel on a 3-D cylinder, end to end.

The funnel is the engine's cone wall (kind 2, fields/walls.py): its axis the cylinder's (+z),
its outlet of radius r_o at height h above the floor, its half angle a from the axis, so the
apex lies at z = h - r_o / tan a and the cone meets the cylinder's mantle (radius R) at the rim,
z = h + (R - r_o) / tan a. Oracles: that geometry, exactly; a poured bed whose every grain lies
inside the cylinder and inside the cone (a sphere of radius r touching the cone's inside from
within has its centre r / cos a inside the cone's radius at its height); a frame whose pixels
show the outlet and rim circles the cone adds; the exports' rows read back, and the real lmp
reading the LAMMPS deck with the cone as a region; one line for a bad funnel key.
"""
from __future__ import annotations

import math
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from helpers import read_vtp, run_to_files
from workbench import preset
from workbench.bed import groups_3d
from workbench.bed3d import build_bed3d, wall_distance
from workbench.errors import PresetError
from workbench.exports import export_run, load_final3d

R, H, ALPHA_DEG, OUTLET, OUTLET_Z = 0.012, 0.1, 30.0, 0.0015, 0.01
ALPHA = math.radians(ALPHA_DEG)
Z_APEX = OUTLET_Z - OUTLET / math.tan(ALPHA)
Z_RIM = OUTLET_Z + (R - OUTLET) / math.tan(ALPHA)
LMP = shutil.which("lmp")


def tree(**funnel) -> dict:
    f = {"half_angle": ALPHA_DEG, "outlet": OUTLET, "height": OUTLET_Z, **funnel}
    return {
        "name": "hopper_test", "dimension": 3, "seed": 3, "gravity": 9.81,
        "container": {"shape": "cylinder", "radius": R, "height": H, "funnel": f},
        "material": {"density": 2600, "young": 6.5e6, "poisson": 0.25, "restitution": 0.3, "friction": 0.3},
        "contact": {"damping": "tsuji", "tangential": "mindlin"},
        "grains": [{"shape": "sphere", "count": 40, "radius": [0.0018, 0.0022]}],
        "protocol": {"kind": "pour"},
        "stop": {"max_time": 1.2, "packed": {"energy_ratio": 1.0e-4, "drift": 3.0e-3, "window": 0.05}},
        "measure": {"every": 0.01},
    }


def test_the_funnel_key_builds_the_cone_row_and_the_tower_above_it():
    p = preset.from_tree(tree())
    c = preset.container_3d(p)
    walls = c.walls()
    assert walls.shape[1] == 9
    cone = walls[walls[:, 0] == 2]
    assert len(cone) == 1
    kind, ax, ay, az, ux, uy, uz, outlet, half = cone[0]
    assert (ax, ay, ux, uy, uz) == (0.0, 0.0, 0.0, 0.0, 1.0)
    assert az == pytest.approx(Z_APEX, abs=1e-15) and outlet == OUTLET and half == pytest.approx(ALPHA, abs=1e-15)
    # the cone's radius (z - z_apex) tan a: the outlet's at its height, the cylinder's at the rim
    assert (OUTLET_Z - az) * math.tan(half) == pytest.approx(OUTLET, rel=1e-12)
    assert (c.funnel_rim - az) * math.tan(half) == pytest.approx(R, rel=1e-12)
    assert c.funnel_rim == pytest.approx(Z_RIM, rel=1e-12)
    others = walls[walls[:, 0] != 2]
    assert others.tolist() == [[1, 0, 0, 0, 0, 0, 1, R, 0], [0, 0, 0, 0, 0, 0, 1, 0, 0]]
    bed = build_bed3d(groups_3d(p), c, 2600.0, seed=3)
    lowest = np.min(bed.position[:, 2] - [s.bounding_radius for s in _shapes(bed)])
    assert lowest >= Z_RIM
    assert np.all(np.hypot(bed.position[:, 0], bed.position[:, 1]) + 0.0022 <= R)
    # the signed distance to the cone: (r_cone(z) - rho) cos a inside, for a point above the outlet
    pts = np.array([[0.003, 0.0, 0.02], [0.0, -0.001, 0.012]])
    d = wall_distance(walls, pts)[:, 2]
    expect = [((z - Z_APEX) * math.tan(ALPHA) - math.hypot(x, y)) * math.cos(ALPHA) for x, y, z in pts]
    assert d == pytest.approx(expect, rel=1e-12)


def _shapes(bed):
    by_group = {g: s for g, s in enumerate(bed.shapes)}
    return [by_group[g] for g in bed.cluster_group]


@pytest.mark.parametrize("funnel, key, words", [
    ({"half_angle": 0.0}, "container.funnel.half_angle", "0 < half_angle < 90"),
    ({"half_angle": 95.0}, "container.funnel.half_angle", "0 < half_angle < 90"),
    ({"outlet": 0.0}, "container.funnel.outlet", "0 < outlet < container.radius"),
    ({"outlet": 0.02}, "container.funnel.outlet", "0 < outlet < container.radius"),
    ({"height": 0.095}, "container.funnel.height", "below container.height"),
    ({"spout": 1}, "container.funnel", "half_angle, outlet, height"),
])
def test_a_bad_funnel_key_gives_one_line(funnel, key, words):
    with pytest.raises(PresetError) as exc:
        preset.from_tree(tree(**funnel))
    text = str(exc.value)
    assert "\n" not in text and key in text and words in text, text


def test_a_box_with_a_funnel_is_refused_in_one_line():
    t = tree()
    t["container"] = {"shape": "box", "width": 0.03, "height": 0.1, "funnel": t["container"]["funnel"]}
    with pytest.raises(PresetError) as exc:
        preset.from_tree(t)
    text = str(exc.value)
    assert "\n" not in text and "container.funnel" in text and "cylinder" in text, text


@pytest.fixture(scope="module")
def poured(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hopper3d")
    return tmp / "out", run_to_files(tmp / "out", tree())


def test_the_poured_bed_sits_inside_the_cylinder_and_the_cone(poured):
    out, files = poured
    f = files.final
    walls = np.asarray(f["walls"])
    assert walls.shape == (3, 9) and walls[2, 0] == 2 and walls[2, 3] == pytest.approx(Z_APEX)
    pos, r = np.asarray(f["element_position"]), np.asarray(f["element_radius"])
    rho, z = np.hypot(pos[:, 0], pos[:, 1]), pos[:, 2]
    slack = 0.05 * r                                       # the Hertz overlaps of a settled bed
    assert np.all(rho + r <= R + slack)
    assert np.all(z > OUTLET_Z)                            # an outlet narrower than a grain holds them all
    assert np.all(rho + r / math.cos(ALPHA) <= (z - Z_APEX) * math.tan(ALPHA) + slack / math.cos(ALPHA))
    assert np.min(z) < Z_RIM                               # the bed fills the cone, not only the cylinder


def test_the_exports_carry_the_cone(poured, tmp_path):
    out, _ = poured
    final = load_final3d(out / "final.npz")
    assert final["walls"].shape == (3, 9)
    vtk = {p.name: p for p in export_run(out, "vtk", tmp_path / "vtk")}
    w = read_vtp(vtk["walls.vtp"])
    assert np.asarray(w.field_data["WALLS"]).reshape(-1, 9)[2] == pytest.approx(final["walls"][2])
    assert w.point_data["kind"].tolist() == [1, 0, 2]
    assert w.point_data["half_angle"][2] == pytest.approx(ALPHA)
    assert w.points[2] == pytest.approx([0.0, 0.0, Z_APEX])
    deck = {p.name: p for p in export_run(out, "lammps", tmp_path / "lammps")}
    text = deck["in.packing.lammps"].read_text()
    line = next(x for x in text.splitlines() if " cone z " in x)
    words = line.split()
    i = words.index("cone")
    radlo, radhi, lo, hi = (float(v) for v in words[i + 4:i + 8])
    assert (lo, radlo) == pytest.approx((OUTLET_Z, OUTLET))
    assert radhi == pytest.approx((hi - Z_APEX) * math.tan(ALPHA))
    assert hi >= np.max(final["element_position"][:, 2] + final["element_radius"])
    assert "wall/gran/region" in text and "open 1" in text and "open 2" in text
    if LMP is None:
        pytest.skip("LAMMPS (lmp) is not on PATH")
    run = subprocess.run([LMP, "-in", "in.packing.lammps", "-var", "nsteps", "0", "-log", "none"],
                         cwd=tmp_path / "lammps", capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert "ERROR" not in run.stdout


def test_the_liggghts_templates_do_not_depend_on_the_walls(poured, tmp_path):
    """The liggghts export writes particle templates only (no walls): one sphere template per size."""
    out, _ = poured
    text = {p.name: p for p in export_run(out, "liggghts", tmp_path / "lg")}["in.templates.liggghts"].read_text()
    assert "particletemplate/sphere" in text and "wall" not in text


def test_the_analysis_reads_the_cone_rows(poured):
    """analysis3d: the packed region's floor is the funnel's rim (the cylinder part above the cone),
    and the geometry's wall contacts with the cone are the engine's (final.npz's contact_pairs)."""
    out, files = poured
    from workbench.analysis3d import container, element_contacts, packing_from_final
    final = load_final3d(out / "final.npz")
    p = packing_from_final(final)
    c = container(p)
    assert c["funnel_rim"] == pytest.approx(Z_RIM, rel=1e-12) and c["floor"] == pytest.approx(Z_RIM, rel=1e-12)
    engine = {int(i) for i, j in np.asarray(files.final["contact_pairs"]) if j == -3}
    geometry = {int(i) for i, j in element_contacts(p, gap=0.0) if j == -3}
    assert engine and geometry == engine


@pytest.mark.render
def test_a_frame_shows_the_cone(poured, tmp_path):
    from workbench.render import WALL_COLOR, vulkan_available
    from workbench.render3d import container_from_walls, frame3d, frame_camera
    if not vulkan_available():
        pytest.skip("no Vulkan driver")
    import taichi as ti
    from conftest import init_taichi
    init_taichi()
    out, files = poured
    f = files.final
    walls = np.asarray(f["walls"])
    pos, r = np.asarray(f["element_position"]), np.asarray(f["element_radius"])
    size = (480, 360)
    wall_rgb = np.array([round(255 * c) for c in WALL_COLOR[:3]])

    def walled(image, pixels):
        hit = []
        for c, rr in pixels:
            box = image[int(rr) - 2:int(rr) + 3, int(c) - 2:int(c) + 3].reshape(-1, 3).astype(int)
            hit.append(bool(np.any(np.all(np.abs(box - wall_rgb) <= 12, axis=1))))
        return np.array(hit)

    results = {}
    for name, rows in (("cone", walls), ("plain", walls[:2, :8])):
        container = container_from_walls(rows, pos, r)
        frame3d(tmp_path / f"{name}.png", pos, r, (0.2, 0.5, 0.9), container, "perspective", size)
        cam = frame_camera(container, "perspective", size)
        with Image.open(tmp_path / f"{name}.png") as im:
            results[name] = (np.asarray(im.convert("RGB")), cam)
    image, cam = results["cone"]
    # the outlet's circle and the rim's circle, on their side towards the camera
    towards = cam.eye[:2] / np.linalg.norm(cam.eye[:2])
    phis = math.atan2(towards[1], towards[0]) + np.linspace(-0.6, 0.6, 7)
    circle = lambda rad, z: np.column_stack([rad * np.cos(phis), rad * np.sin(phis), np.full_like(phis, z)])
    rim = np.array(cam.project(circle(R, Z_RIM), size))
    assert walled(image, rim).mean() >= 0.8
    plain, _ = results["plain"]
    assert walled(plain, rim).mean() <= 0.3
    shutil.copy(tmp_path / "cone.png", out.parent / "hopper_frame.png")


def test_the_shipped_hopper_is_the_geometry_its_header_states():
    """presets/hopper3d.yaml: the rim at z = 0.002 + (0.025 - 0.004) / tan 30 deg = 38.4 mm, 400
    spheres on the tower above it, inside the mantle."""
    p = preset.load("hopper3d")
    c = preset.container_3d(p)
    assert c.funnel_rim == pytest.approx(0.002 + 0.021 / math.tan(math.radians(30.0)), rel=1e-12)
    assert round(c.funnel_rim * 1e3, 1) == 38.4
    bed = build_bed3d(groups_3d(p), c, p.material.density, seed=p.seed)
    assert len(bed.position) == 400
    assert np.min(bed.position[:, 2]) - 0.002 >= c.funnel_rim
    assert np.all(np.hypot(bed.position[:, 0], bed.position[:, 1]) + 0.002 <= 0.025)


def test_the_cut_away_section_of_the_funnel_is_its_two_generators():
    """The vertical cut plane through the axis meets the cone in two generators: the section's
    segments beyond the rectangle run from (+-outlet, z_outlet) to (+-R, z_rim) on straight lines."""
    from workbench.render3d import container_from_walls, section_outline
    walls = preset.container_3d(preset.from_tree(tree())).walls()
    c = container_from_walls(walls, np.array([[0.0, 0.001, 0.05]]), 0.002)
    seg = section_outline(c, np.array([0.0, 0.0, 0.05]), np.array([0.0, -1.0, 0.0]))
    cone = seg[4:].reshape(-1, 3)
    x, z = cone[:, 0], cone[:, 2]
    assert np.all(np.abs(cone[:, 1]) < 1e-15)
    assert np.abs(x) == pytest.approx((z - Z_APEX) * math.tan(ALPHA), abs=1e-12)
    assert z.min() == pytest.approx(OUTLET_Z) and z.max() == pytest.approx(Z_RIM)
    assert sorted({round(v, 9) for v in x[z == z.min()]}) == [-OUTLET, OUTLET]


def test_the_measurement_box_of_a_hopper_stands_on_the_rim():
    """Before the bed settles, the window is the box `margin` grain sizes clear of the mantle, of
    the funnel's rim (the cylinder part, as analysis3d's floor) and of the expected surface."""
    from workbench.bed3d import auto_window3d
    p = preset.from_tree(tree())
    bed = build_bed3d(groups_3d(p), preset.container_3d(p), 2600.0, seed=3)
    d = float(np.mean(2.0 * bed.cluster_semi_axes[:, 0]))
    x0, y0, z0, wx, wy, wz = auto_window3d(bed, 0.04, 0.5)
    m = 0.5 * d
    assert z0 == pytest.approx(Z_RIM + m, rel=1e-12) and wz == pytest.approx(0.04 - 2 * m, rel=1e-12)
    assert wx == pytest.approx(2 * (R - m) / math.sqrt(2.0), rel=1e-12) and x0 == pytest.approx(-wx / 2)
