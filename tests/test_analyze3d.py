"""`workbench analyze` on a 3-D run's final.npz (workbench.analysis3d), against lattices and references.

Perfect SC, BCC and FCC lattices of touching spheres fill a box of side planes; the walls sit one
cell and a radius outside a window of whole cells, and the top layer one cell above it, so the
default window's rule (margin (a + r) / d grain sizes) lands on whole cells: there the solid
fraction is the lattice's, pi/6, pi sqrt(3)/8, pi/(3 sqrt 2), the coordination 6, 8, 12, and the
bond order the lattice's Q6 (measure3d.steinhardt's values). A jittered sphere bed is checked
against an independent Monte-Carlo estimate, and its profiles against the window; aligned prolate
clumps read P2 = 1 along x.
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from workbench import analysis3d as A3
from workbench.analyze import analyze_run
from workbench.errors import WorkbenchError
from workbench.shapes3d import make_prolate, make_sphere

RHO = 2500.0
R = 1e-3                                            # sphere radius, m (grain size d = 2 mm)


def plane(p, u) -> list[float]:
    return [0.0, *p, *u, 0.0]


def box_walls(lo, hi) -> list[list[float]]:
    """Four side planes and a floor bounding [lo, hi] (no lid)."""
    return [plane((lo[0], 0, 0), (1, 0, 0)), plane((hi[0], 0, 0), (-1, 0, 0)),
            plane((0, lo[1], 0), (0, 1, 0)), plane((0, hi[1], 0), (0, -1, 0)), plane((0, 0, lo[2]), (0, 0, 1))]


def write_final3d(run: Path, shapes: list, centres, walls, q=None) -> Path:
    """A consistent 3-D final.npz (finalnpz.FINAL3D_LAYOUT) in the folder `run`; orientations q
    (n, 4) (default identity: body axes along the world's)."""
    run.mkdir(parents=True, exist_ok=True)
    centres = np.asarray(centres, float)
    n = len(shapes)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)) if q is None else np.asarray(q, float)
    w, u = q[:, :1], q[:, 1:]
    counts = np.array([s.n_elements for s in shapes])
    end = np.cumsum(counts)
    owner = np.repeat(np.arange(n), counts)
    offset = np.concatenate([s.offsets for s in shapes])
    qo, uo, wo = q[owner], u[owner], w[owner]
    rotated = (wo * wo - np.sum(uo * uo, 1, keepdims=True)) * offset + 2 * np.sum(uo * offset, 1, keepdims=True) * uo \
        + 2 * wo * np.cross(uo, offset)
    assert qo.shape[0] == len(offset)
    np.savez(run / "final.npz", cluster_position=centres, cluster_orientation=q, cluster_velocity=np.zeros((n, 3)),
             cluster_omega=np.zeros((n, 3)), cluster_mass=np.array([s.mass for s in shapes]),
             cluster_inertia=np.array([s.inertia for s in shapes]), cluster_start=end - counts, cluster_end=end,
             element_position=centres[owner] + rotated, element_radius=np.concatenate([s.radii for s in shapes]),
             element_cluster=owner, element_offset=offset, element_coat=np.zeros(int(end[-1])),
             walls=np.array(walls, float), t=np.array(1.0), density=np.array(RHO))
    return run


LATTICES = {   # cell a / r, basis, solid fraction, z, Q6 (measure3d.steinhardt's docstring)
    "sc": (2.0, [(0, 0, 0)], math.pi / 6, 6, 0.3536),
    "bcc": (4 / math.sqrt(3), [(0, 0, 0), (0.5, 0.5, 0.5)], math.pi * math.sqrt(3) / 8, 8, 0.5106),
    "fcc": (2 * math.sqrt(2), [(0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)], math.pi / (3 * math.sqrt(2)),
            12, 0.5745),
}
CELLS = 3                                           # the window: CELLS^3 whole cells from the origin


def lattice_run(tmp_path: Path, name: str) -> tuple[Path, float]:
    """The lattice `name` of touching spheres in its box; returns the run folder and the margin in grain sizes."""
    a = LATTICES[name][0] * R
    reach = a + R                                   # walls this far outside the window; top layer one cell above it
    lo, hi = np.full(3, -reach), np.array([CELLS * a + reach, CELLS * a + reach, CELLS * a + a])
    k = np.arange(-2, CELLS + 3)
    cells = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    sites = np.concatenate([(cells + b) * a for b in LATTICES[name][1]])
    keep = np.all(sites >= lo - 1e-12 * a, axis=1) & np.all(sites[:, :2] <= hi[:2] + 1e-12 * a, axis=1) \
        & (sites[:, 2] <= hi[2] + 1e-12 * a)
    sites = sites[keep]
    run = write_final3d(tmp_path / name, [make_sphere(R, RHO)] * len(sites), sites, box_walls(lo, hi))
    return run, reach / (2 * R)


@pytest.mark.parametrize("name", ["sc", "bcc", "fcc"])
def test_lattice_bulk_fraction_coordination_and_bond_order(tmp_path, name):
    a_over_r, _, phi, z, q6 = LATTICES[name]
    run, margin = lattice_run(tmp_path, name)
    res = analyze_run(run, margin=margin, plots=False, rdf_max=1.5)
    w, s = res["window"], res["scalars"]
    a = a_over_r * R
    assert np.allclose(w["lo_m"], 0.0, atol=1e-15) and np.allclose(w["hi_m"], CELLS * a, rtol=1e-12)
    assert not w["fallback"]
    assert s["phi_bulk"] == pytest.approx(phi, abs=1e-9)
    assert s["coordination"] == z and s["z_mechanical"] == z
    assert s["rattler_fraction"] == 0.0
    assert s["Q6"] == pytest.approx(q6, abs=1e-4)
    assert res["contacts"]["overlaps"]["grain_max_ratio"] == pytest.approx(0.0, abs=1e-9)
    assert s["fabric_anisotropy"] == pytest.approx(0.0, abs=1e-12)       # cubic symmetry: F = I / 3
    assert res["rdf"]["peaks"][0]["r_m"] == pytest.approx(2 * R, rel=1e-12)  # touching neighbours at d
    assert res["orientation"] is None and s["nematic_order"] is None


def jittered_bed(tmp_path: Path) -> tuple[Path, list, np.ndarray]:
    """7 x 7 x 7 spheres of radii 0.85-1 R on a pitch of 2.5 R, each moved by up to 0.24 R per axis:
    gaps of at least 0.02 R, no overlaps."""
    rng = np.random.default_rng(4)
    pitch = 2.5 * R
    k = np.arange(7)
    sites = (np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3) + 0.5) * pitch
    centres = sites + rng.uniform(-0.24 * R, 0.24 * R, sites.shape)
    radii = rng.uniform(0.85 * R, R, len(sites))
    walls = box_walls(np.zeros(3), np.full(3, 7 * pitch))
    return write_final3d(tmp_path / "jitter", [make_sphere(r, RHO) for r in radii], centres, walls), radii, centres


def test_random_bed_against_monte_carlo_and_profiles_integrate_to_the_window(tmp_path):
    run, radii, centres = jittered_bed(tmp_path)
    res = analyze_run(run, plots=False)
    w = res["window"]
    lo, hi = w["lo_m"], w["hi_m"]
    rng = np.random.default_rng(11)
    n = 400_000
    pts = lo + (hi - lo) * rng.random((n, 3))
    inside = np.zeros(n, bool)
    for c, r in zip(centres, radii):
        inside |= np.sum((pts - c) ** 2, axis=1) < r * r
    mc = inside.mean()
    se = math.sqrt(mc * (1 - mc) / n)
    assert abs(w["phi"] - mc) < 4 * se, (w["phi"], mc, se)
    assert w["phi_quadrature_se"] == 0.0           # spheres: exact volumes
    hp = res["height_profile"]
    assert np.count_nonzero(hp["in_window"]) == w["bins"]
    assert np.mean(hp["phi"][hp["in_window"]]) == pytest.approx(w["phi"], rel=1e-12)
    wp = res["wall_profile"]
    far = wp["beyond_margin"]
    assert np.sum(wp["phi"][far] * wp["volume_m3"][far]) / np.sum(wp["volume_m3"][far]) \
        == pytest.approx(w["phi"], rel=1e-12)
    assert np.sum(wp["volume_m3"][far]) == pytest.approx(np.prod(hi - lo), rel=1e-12)
    # the whole shell set tiles the box of side walls over the window's heights
    assert np.sum(wp["volume_m3"]) == pytest.approx((7 * 2.5 * R) ** 2 * (hi[2] - lo[2]), rel=1e-12)
    # no contacts between grains (gaps >= 0.02 R): every grain a rattler, z = 0
    assert res["scalars"]["coordination"] == 0.0 and res["scalars"]["rattler_fraction"] == 1.0
    with open(run / "profiles.csv", newline="") as handle:
        rows = [r for r in csv.DictReader(handle) if r["profile"] == "phi_height"]
    assert [float(r["value"]) for r in rows] == list(hp["phi"])


def test_aligned_prolate_clumps_read_p2_one_along_x(tmp_path):
    a, b = 3e-3, 1e-3
    k = np.arange(4)
    grid = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    centres = (grid + 0.5) * [2.2 * a, 2.4 * b, 2.4 * b]
    span = 4 * np.array([2.2 * a, 2.4 * b, 2.4 * b])
    shape = make_prolate(a, b, RHO, n_elements=5)
    run = write_final3d(tmp_path / "prolate", [shape] * len(centres), centres, box_walls(np.zeros(3), span))
    res = analyze_run(run, margin=0.0, plots=True)
    o = res["orientation"]
    assert o["n"] == len(centres)
    assert o["P2"] == pytest.approx(1.0, abs=1e-12)
    assert abs(abs(o["director"][0]) - 1.0) < 1e-12
    assert o["cos_counts"][0] == len(centres)      # every major axis horizontal: |cos| to z = 0
    # no clump cut by the window (margin 0: the box): phi is the grains' volumes over the box, exactly
    w = res["window"]
    assert w["phi"] == pytest.approx(len(centres) * shape.volume / np.prod(w["hi_m"] - w["lo_m"]), rel=1e-12)
    names = {Path(f).name for f in res["files"]}
    assert {"analysis_orientation.png", "analysis_profiles.png", "analysis_contacts.png"} <= names


def test_missing_key_is_one_line_naming_the_file_and_the_key(tmp_path):
    run, _ = lattice_run(tmp_path, "sc")
    with np.load(run / "final.npz") as f:
        arrays = {k: f[k] for k in f.files if k != "element_coat"}
    np.savez(run / "final.npz", **arrays)
    with pytest.raises(WorkbenchError) as err:
        analyze_run(run, plots=False)
    msg = str(err.value)
    assert "\n" not in msg and str(run / "final.npz") in msg and "element_coat" in msg


def test_steinhardt_cutoff_takes_the_lattice_shells():
    """The bond cutoff (STEINHARDT_CUTOFF d) lies between the shells the lattice Q6 values count and the next."""
    assert 2 / math.sqrt(3) < A3.STEINHARDT_CUTOFF < math.sqrt(2)


def polar_oracle(c, r, rho, n=1_600_000) -> float:
    """The volume of a sphere (centre c, radius r) inside the vertical cylinder of radius rho about the z
    axis, as chords summed in polar coordinates about the sphere's centre: for each direction theta the
    cylinder holds t in [t1, t2], and int 2 sqrt(r^2 - t^2) t dt = 2/3 [(r^2 - t1^2)^1.5 - (r^2 - t2^2)^1.5];
    theta by the midpoint rule."""
    th = (np.arange(n) + 0.5) / n * 2 * np.pi
    b = c[0] * np.cos(th) + c[1] * np.sin(th)
    disc = b * b - (c[0] ** 2 + c[1] ** 2 - rho * rho)
    sq = np.sqrt(np.clip(disc, 0, None))
    t1, t2 = np.clip(-b - sq, 0, r), np.clip(-b + sq, 0, r)
    return float(np.mean(np.where(disc > 0, 2 / 3 * ((r * r - t1 * t1) ** 1.5 - (r * r - t2 * t2) ** 1.5), 0.0))
                 * 2 * np.pi)


def test_sphere_cylinder_volume_against_closed_forms_and_an_independent_quadrature():
    for rho in (0.3, 0.7, 0.99):   # on the axis: the sphere less the napkin ring of half-height sqrt(r^2 - rho^2)
        v = A3.sphere_cylinder_volume([[0, 0, 0]], [1.0], (0, 0), rho, -2, 2)[0]
        assert v == pytest.approx(4 / 3 * math.pi * (1 - (1 - rho * rho) ** 1.5), rel=1e-13)
    for c, rho in (((0.5, 0.2, 0.0), 1.0), ((2.0, 0.3, 0.0), 1.5), ((0.05, 0.0, 0.0), 0.5)):
        v = A3.sphere_cylinder_volume([c], [1.0], (0, 0), rho, -2, 2)[0]
        assert v == pytest.approx(polar_oracle(c, 1.0, rho), abs=1e-10)
    c, rho = (0.5, 0.2, 0.1), 0.9    # slabs add up
    cuts = (-2, -0.3, 0.85, 1.0999999, 2)
    parts = sum(A3.sphere_cylinder_volume([c], [1.0], (0, 0), rho, a, b)[0] for a, b in zip(cuts[:-1], cuts[1:]))
    assert parts == pytest.approx(A3.sphere_cylinder_volume([c], [1.0], (0, 0), rho, -2, 2)[0], rel=1e-13)
    assert A3.sphere_cylinder_volume([(3.0, 0, 0)], [1.0], (0, 0), 2.0, -2, 2)[0] == 0.0


def test_cylinder_lattice_window_is_the_inscribed_square_on_whole_cells(tmp_path):
    """SC spheres (pitch a = d) in a vertical cylinder of radius a + 1.5 sqrt(2) a on a floor: at a margin
    of one grain size the window is the square of 3 x 3 cells inscribed in the circle of radius R - d."""
    a = 2 * R
    radius = a + 1.5 * math.sqrt(2) * a
    k = np.arange(-4, 5)
    sites = np.stack(np.meshgrid(k, k, np.arange(0, 6), indexing="ij"), -1).reshape(-1, 3) * a
    sites = sites[np.hypot(sites[:, 0], sites[:, 1]) < radius + a]     # the lattice cut by the mantle
    walls = [[1.0, 0, 0, 0, 0, 0, 1.0, radius], plane((0, 0, -R), (0, 0, 1))]
    run = write_final3d(tmp_path / "cyl", [make_sphere(R, RHO)] * len(sites), sites, walls)
    res = analyze_run(run, margin=1.0, plots=False, rdf_max=1.0)
    w = res["window"]
    assert np.allclose(w["lo_m"], [-1.5 * a, -1.5 * a, R], rtol=1e-12)
    assert np.allclose(w["hi_m"], [1.5 * a, 1.5 * a, 4 * a + R], rtol=1e-12)
    assert res["scalars"]["phi_bulk"] == pytest.approx(math.pi / 6, abs=1e-9)
    assert res["scalars"]["coordination"] == 6 and res["scalars"]["Q6"] == pytest.approx(0.3536, abs=1e-4)
    wp = res["wall_profile"]
    assert wp["wall"] == "cylinder"
    # the shells tile the cylinder over the window's heights; the solid in them is the spheres' parts there
    assert np.sum(wp["volume_m3"]) == pytest.approx(math.pi * radius ** 2 * (w["hi_m"][2] - w["lo_m"][2]), rel=1e-12)
    solid = np.sum(wp["phi"] * wp["volume_m3"])
    direct = A3.sphere_cylinder_volume(sites, np.full(len(sites), R), (0, 0), radius, w["lo_m"][2], w["hi_m"][2])
    assert solid == pytest.approx(np.sum(direct), rel=1e-12)


def test_clump_cylinder_volumes_within_their_standard_error(tmp_path):
    """A two-sphere clump wholly inside a cylinder counts its volume (within 4 standard errors of the
    lines); clumps beyond it count nothing."""
    from workbench.shapes3d import make_clump
    clump = make_clump([[0, 0, 0], [1.2e-3, 0, 0]], [1e-3, 0.7e-3], RHO)
    run = write_final3d(tmp_path / "c", [clump] * 3, [(0, 0, 5e-3), (0.05, 0, 5e-3), (0.02, 0.02, 5e-3)],
                        box_walls(np.full(3, -0.1), np.full(3, 0.1)))
    from workbench.exports.final import load_final3d
    p = A3.packing_from_final(load_final3d(run / "final.npz"))
    vol, se = A3.clump_cylinder_volumes(p, (0.0, 0.0), [0.01], 0.0, 0.01)
    assert abs(vol[0] - clump.volume) < 4 * se[0] and se[0] < 0.01 * clump.volume
    # about the third clump's centre: a cylinder of (nearly) no radius holds nothing, one of 0.01 m all of it
    vol, se = A3.clump_cylinder_volumes(p, (0.02, 0.02), [1e-12, 0.01], 0.0, 0.01)
    assert vol[0] == 0.0 and abs(vol[1] - clump.volume) < 4 * se[1]


def test_a_loose_sphere_is_a_rattler_and_leaves_its_neighbours_five_contacts(tmp_path):
    """The SC lattice with the sphere nearest the window's middle shrunk to 0.9 r: it touches nothing (a
    rattler); its six neighbours keep five contacts (held). With n grains in the window and k of those
    neighbours among them: z = (6 n - 6 - k) / n, z_m = (6 n - 6 - k) / (n - 1), rattlers 1 / n."""
    run, margin = lattice_run(tmp_path, "sc")
    with np.load(run / "final.npz") as f:
        arrays = {k: f[k] for k in f.files}
    a = 2 * R
    x = arrays["cluster_position"]
    c = int(np.argmin(np.linalg.norm(x - 1.5 * a, axis=1)))
    small = make_sphere(0.9 * R, RHO)
    arrays["element_radius"][c] = 0.9 * R
    arrays["cluster_mass"][c], arrays["cluster_inertia"][c] = small.mass, small.inertia
    np.savez(run / "final.npz", **arrays)
    margin *= 2 * R / np.mean(2 * arrays["element_radius"])     # the same clearance in the smaller mean grain size
    res = analyze_run(run, margin=margin, plots=False, rdf_max=1.5)
    s, w = res["scalars"], res["window"]
    inside = A3.in_box(x, w["lo_m"], w["hi_m"])
    n = int(inside.sum())
    touching = np.isclose(np.linalg.norm(x - x[c], axis=1), a, rtol=1e-9)
    k = int(np.count_nonzero(touching & inside))
    assert inside[c] and np.count_nonzero(touching) == 6 and n == res["contacts"]["n_window"]
    assert s["coordination"] == pytest.approx((6 * n - 6 - k) / n, rel=1e-14)
    assert s["z_mechanical"] == pytest.approx((6 * n - 6 - k) / (n - 1), rel=1e-14)
    assert s["rattler_fraction"] == pytest.approx(1 / n, rel=1e-14)
    lost = (1 - 0.9 ** 3) * 4 / 3 * math.pi * R ** 3      # the shrunk sphere lies wholly in the window
    assert s["phi_bulk"] == pytest.approx(math.pi / 6 - lost / np.prod(w["hi_m"] - w["lo_m"]), abs=1e-9)


def test_a_3d_run_with_only_a_checkpoint_is_one_line_naming_it(tmp_path):
    """A 3-D run's checkpoint is not rebuilt into a final packing (the 2-D bed builder's path): one line."""
    run = tmp_path / "ck"
    run.mkdir()
    preset = Path(__file__).parents[1] / "presets" / "spheres_ica3d.yaml"
    (run / "config.resolved.yaml").write_text(preset.read_text())
    np.savez(run / "checkpoint.npz", world_x=np.zeros((2, 3)), world_q=np.tile([1.0, 0, 0, 0], (2, 1)))
    with pytest.raises(WorkbenchError) as err:
        analyze_run(run, plots=False)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(str(run / "checkpoint.npz")) and "3-D" in msg and "final.npz" in msg


def test_vertical_stacks_have_axial_fabric_and_bond_order_one(tmp_path):
    """Columns of touching spheres, 2.5 r apart sideways: every contact normal and every bond is vertical, so
    the fabric is diag(0, 0, 1) with anisotropy 15/2 (measure3d.fabric_tensor), Q4 = Q6 = 1, and a column's
    inner spheres have z = 2 (all rattlers: fewer than 4 contacts)."""
    k = np.arange(6)
    xy = np.stack(np.meshgrid(k, k, indexing="ij"), -1).reshape(-1, 2) * 2.5 * R + 1.25 * R
    centres = np.array([(x, y, R + 2 * R * j) for x, y in xy for j in range(8)])
    walls = box_walls(np.zeros(3), [15 * R, 15 * R, 1.0])
    run = write_final3d(tmp_path / "stacks", [make_sphere(R, RHO)] * len(centres), centres, walls)
    res = analyze_run(run, margin=1.0, plots=False)
    s, fab = res["scalars"], res["contacts"]["fabric_window"]
    assert np.allclose(fab["tensor"], np.diag([0.0, 0.0, 1.0]), atol=1e-15)
    assert s["fabric_anisotropy"] == pytest.approx(7.5, rel=1e-12)
    assert s["Q4"] == pytest.approx(1.0, rel=1e-12) and s["Q6"] == pytest.approx(1.0, rel=1e-12)
    assert s["coordination"] == 2.0 and s["rattler_fraction"] == 1.0


def test_stored_contacts_without_load_make_a_rattler(tmp_path):
    """The SC lattice with its contacts stored as a run stores them (contact_pairs, contact_force,
    contact_point; found here by brute force) and every contact of the sphere nearest the window's middle
    carrying no force: z counts it touching all six (z = 6), but it is a rattler and z_m drops its contacts,
    z_m = (6 (n - 1) - k) / (n - 1), k of its neighbours in the window's n grains."""
    run, margin = lattice_run(tmp_path, "sc")
    with np.load(run / "final.npz") as f:
        arrays = {k: f[k] for k in f.files}
    x, walls = arrays["element_position"], arrays["walls"]
    i, j = np.triu_indices(len(x), 1)
    d = np.linalg.norm(x[i] - x[j], axis=1)
    touch = d < 2 * R * (1 + 1e-9)
    pairs = [np.stack([i[touch], j[touch]], axis=1)]
    for w, row in enumerate(walls):
        e = np.flatnonzero((x - row[1:4]) @ row[4:7] < R * (1 + 1e-9))
        pairs.append(np.stack([e, np.full(len(e), -1 - w)], axis=1))
    pairs = np.concatenate(pairs)
    wall = pairs[:, 1] < 0
    normal = np.where(wall[:, None], walls[np.where(wall, -1 - pairs[:, 1], 0), 4:7],
                      x[pairs[:, 0]] - x[np.where(wall, 0, pairs[:, 1])])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    a = 2 * R
    c = int(np.argmin(np.linalg.norm(arrays["cluster_position"] - 1.5 * a, axis=1)))
    loose = (pairs[:, 0] == c) | (pairs[:, 1] == c)
    force = np.where(loose[:, None], 0.0, 1e-3 * normal)       # compressive along the normal, on i
    arrays |= {"contact_pairs": pairs, "contact_force": force, "contact_point": x[pairs[:, 0]] - R * normal}
    np.savez(run / "final.npz", **arrays)
    res = analyze_run(run, margin=margin, plots=False, rdf_max=1.5)
    s, w = res["scalars"], res["window"]
    inside = A3.in_box(arrays["cluster_position"], w["lo_m"], w["hi_m"])
    n = int(inside.sum())
    k = int(np.count_nonzero(inside[np.concatenate([pairs[loose & ~wall, 0], pairs[loose & ~wall, 1]])]) - 6)
    assert s["contacts_source"] == "engine" and inside[c]
    assert s["coordination"] == 6.0
    assert s["rattler_fraction"] == pytest.approx(1 / n, rel=1e-14)
    assert s["z_mechanical"] == pytest.approx((6 * (n - 1) - k) / (n - 1), rel=1e-14)
    assert res["contacts"]["load_bearing_contacts"] == len(pairs) - 6


def test_stored_contacts_out_of_range_are_one_line(tmp_path):
    run, _ = lattice_run(tmp_path, "sc")
    with np.load(run / "final.npz") as f:
        arrays = {k: f[k] for k in f.files}
    m = len(arrays["element_position"])
    arrays |= {"contact_pairs": np.array([[0, m]]), "contact_force": np.zeros((1, 3)),
               "contact_point": np.zeros((1, 3))}
    np.savez(run / "final.npz", **arrays)
    with pytest.raises(WorkbenchError) as err:
        analyze_run(run, plots=False)
    msg = str(err.value)
    assert "\n" not in msg and str(run / "final.npz") in msg and f"contact_pairs[0] = [0, {m}]" in msg


def test_rattlers_count_two_contacts_with_friction_four_without(tmp_path):
    """A tetrahedron of touching spheres on the floor: the top one rests on three. With friction three
    load-bearing contacts hold it (fewer than 2 make a rattler, analysis.rattler_threshold); frictionless
    it needs d + 1 = 4, so it rattles and, removed, leaves the three below with three each."""
    from workbench import analysis, analysis3d
    assert analysis.rattler_threshold(0.5, 3) == 2 and analysis.rattler_threshold(0.0, 3) == 4
    assert analysis.rattler_threshold(None, 3) == 2 and analysis.rattler_threshold(0.0) == 3
    s = 2 * R
    base = np.array([[0.0, 0.0], [s, 0.0], [0.5 * s, s * math.sqrt(3) / 2]]) + 3 * R
    centres = np.array([[x, y, R] for x, y in base] + [[*base.mean(axis=0), R + s * math.sqrt(2.0 / 3.0)]])
    walls = box_walls(np.zeros(3), [10 * R, 10 * R, 1.0])
    run = write_final3d(tmp_path / "tetra", [make_sphere(R, RHO)] * 4, centres, walls)
    with np.load(run / "final.npz") as f:
        p = analysis3d.packing_from_final(dict(f))
    c = analysis3d.contacts(p)
    window = {"lo_m": np.zeros(3), "hi_m": np.array([10 * R, 10 * R, 1.0])}
    frictional = analysis3d.contact_network(p, c, window, analysis.rattler_threshold(0.5, 3))
    frictionless = analysis3d.contact_network(p, c, window, analysis.rattler_threshold(0.0, 3))
    assert frictional["rattlers_window"] == 0 and frictional["z_mechanical_window"] == pytest.approx(3.0)
    assert frictionless["rattlers_window"] == 4


def test_the_runs_structure_is_analyses_scalars_without_its_profiles(tmp_path, monkeypatch):
    """summary.json's `structure` of a 3-D run is analyse's scalars, the same numbers, computed
    without the profiles and g(r) that only analyze's files show (on a clump bed the profile
    against the wall distance was most of the run's final step)."""
    from workbench.exports.final import load_final3d
    k = np.arange(3)
    grid = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(3)
    centres = (grid + 0.5) * 7e-3 + rng.uniform(-5e-4, 5e-4, grid.shape)
    shape = make_prolate(3e-3, 1e-3, RHO, n_elements=5)
    run = write_final3d(tmp_path / "prolate", [shape] * len(centres), centres,
                        box_walls(np.zeros(3), np.full(3, 21e-3)))
    final = load_final3d(run / "final.npz")
    full = A3.analyse(final, 0.5, friction=0.5)["scalars"]
    for name in ("wall_profile", "height_profile", "radial_distribution"):
        monkeypatch.setattr(A3, name, lambda *a, name=name, **k: pytest.fail(f"{name} computed for the scalars"))
    assert A3.cheap_scalars(final, 0.5, friction=0.5) == full
    from helpers import run_to_files   # a run's final step reads the scalars alone
    done = run_to_files(tmp_path / "pour", "presets/demo3d.yaml",
                        ["grains.0.count=12", "container.width=0.03", "container.depth=0.03", "stop.max_time=0.01"])
    again = A3.cheap_scalars(load_final3d(tmp_path / "pour" / "final.npz"), friction=0.5)
    assert set(done.summary["structure"]) == set(again)
    assert done.summary["structure"]["window_source"] == again["window_source"]


@pytest.mark.parametrize("lid", [True, False])
def test_the_default_windows_note_names_the_lid_where_the_lid_bounds_it(tmp_path, lid):
    """SC spheres (pitch d) in a box; with a lid on the top layer (a compressed bed) the window's
    top is the lid's margin below it and the note says so; without one, the free surface's."""
    a = 2 * R
    k = np.arange(6)
    sites = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3) * a + R
    walls = box_walls((0, 0, 0), (6 * a, 6 * a, 0))
    if lid:
        walls.append(plane((0, 0, 6 * a), (0, 0, -1)))
    run = write_final3d(tmp_path / "box", [make_sphere(R, RHO)] * len(sites), sites, walls)
    note = analyze_run(run, margin=1.0, plots=False, rdf_max=1.0)["window"]["note"]
    assert ("the lid" in note) == lid and ("free surface" in note) != lid, note


def test_the_free_surface_of_a_periodic_bed_sees_the_grains_across_the_seam(tmp_path):
    """Spheres on a grid of pitch 3 r across (2 r up, 6 layers) in a box periodic in x and y, the
    last of each row centred 0.4 r before the seam: the column at the seam's near side is reached
    only by that sphere's image, one period away. Every column's surface is the top layer's top,
    and the default window under a lid reaches the lid's margin below it (not down to the empty
    column's floor)."""
    n_across, layers = 4, 6
    L = 3 * R * n_across
    x = (np.arange(n_across) * 3 + 2.6) * R            # 2.6 r ... 11.6 r: boxes from 1.6 r to 12.6 r
    z = (np.arange(layers) * 2 + 1) * R
    sites = np.stack(np.meshgrid(x, x, z, indexing="ij"), -1).reshape(-1, 3)
    top = 2 * layers * R
    walls = [plane((0, 0, 0), (0, 0, 1)), plane((0, 0, top), (0, 0, -1))]
    run = write_final3d(tmp_path / "seam", [make_sphere(R, RHO)] * len(sites), sites, walls)
    final = dict(np.load(run / "final.npz"))
    np.savez(run / "final.npz", **final, period=np.array([L, L, 0.0]))
    p = A3.packing_from_final(dict(np.load(run / "final.npz")))
    surface = A3.surface_grid(p, (0.0, L), (0.0, L))["height_m"]
    np.testing.assert_allclose(surface, top, rtol=0, atol=1e-12 * R)
    win = analyze_run(run, margin=1.0, plots=False, rdf_max=1.0)["window"]
    assert win["hi_m"][2] == pytest.approx(top - p.size, rel=1e-12) and "the lid" in win["note"], win
