"""The packing analysis (workbench.analysis, workbench.analyze) against oracles.

- lattices of touching disks: square phi = pi/4, z = 4, g(r) peaks at d, sqrt2 d, 2d;
  hexagonal phi = pi/(2 sqrt3), z = 6, peaks at d, sqrt3 d, 2d, isotropic fabric;
  a rectangular lattice (chains touching one way) has the largest fabric anisotropy, 2;
- orientation: aligned ellipses S = 1 and the director their angle; uniformly random
  angles S within 3/sqrt(N) of 0 (exceeded with probability exp(-9));
- a frictionless column settled by the engine: every contact's overlap is the Hertz
  inversion of the weight above it (the corrected ICA paper Eq. (6)-(7)), and the
  analysis' load model (mass above, C = 2/3 for the square stack) says so;
- the wall profile of a layer of disks against a wall is the disk's strip area in closed form;
- rattlers of a constructed bed, iteratively, by contact count and by load (zero force);
- the height profile integrates back to the window's phi, and the outlines rebuilt from
  final.npz give the run's own packing fraction (target and union areas);
- the default window keeps its margin from walls and surface and falls back on tiny beds;
- grain contacts sum their element pairs' forces; constant forces give P(f/<f>) = delta(1);
- analyze_run writes analysis.json, profiles.csv and plots that agree with each other.
"""
import csv
import json
import math

import numpy as np
import pytest

from helpers import explicit_tree, make_run
from workbench import analysis as A
from workbench import analyze, physics, preset, rundir, shapes
from workbench.errors import WorkbenchError
from workbench.measure import areas_in_rectangles, packing_fraction

EPS = 1e-6           # lattice pitch (1 - EPS) d: neighbours overlap by EPS d, so they touch
R = 1.0e-3           # disk radius, m
D = 2 * R
RHO = 2600.0


def disk_arrays(pos, r=R, walls=(), density=RHO, **extra) -> dict:
    """final.npz's arrays for disks of radius r at pos (n, 2) (sphere-convention masses)."""
    pos = np.asarray(pos, dtype=np.float64)
    n = len(pos)
    r = np.broadcast_to(np.asarray(r, dtype=np.float64), (n,)).copy()
    k = np.arange(n)
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2)
    extent = np.concatenate([pos.reshape(-1), walls.reshape(-1)])
    return {"cluster_position": pos, "cluster_angle": np.zeros(n), "cluster_shape": np.zeros(n, dtype=int),
            "cluster_semi_axes": np.stack([r, r], axis=1), "cluster_area": math.pi * r * r,
            "cluster_mass": density * 4.0 / 3.0 * math.pi * r ** 3, "cluster_start": k, "cluster_end": k + 1,
            "element_position": pos.copy(), "element_radius": r, "element_cluster": k,
            "element_offset": np.zeros((n, 2)), "element_coat": np.zeros(n), "walls": walls,
            "container": np.array([extent.max(), extent.max()]), **extra}


def ellipse_arrays(pos, angles, a=6e-3, b=2e-3, elements=5, model="target") -> dict:
    """final.npz's arrays for glued-particle ellipses (shapes.make_ellipse) at pos, angles."""
    s = shapes.make_ellipse(a, b, elements, RHO, "spheres", model)
    pos, angles = np.asarray(pos, dtype=float), np.asarray(angles, dtype=float)
    n = len(pos)
    ecl = np.repeat(np.arange(n), elements)
    off = np.tile(s.offsets, n)
    c, si = np.cos(angles[ecl]), np.sin(angles[ecl])
    return {"cluster_position": pos, "cluster_angle": angles, "cluster_shape": np.ones(n, dtype=int),
            "cluster_semi_axes": np.tile([a, b], (n, 1)), "cluster_area": np.full(n, s.area),
            "cluster_mass": np.full(n, s.mass), "cluster_start": np.arange(n) * elements,
            "cluster_end": np.arange(n) * elements + elements,
            "element_position": pos[ecl] + np.stack([c * off, si * off], axis=1),
            "element_radius": np.tile(s.radii, n), "element_cluster": ecl,
            "element_offset": np.stack([off, np.zeros_like(off)], axis=1), "element_coat": np.zeros(n * elements),
            "walls": np.zeros((0, 2, 2))}


def box(x0, x1, y0, height):
    """Left, right and floor walls around [x0, x1] above y0."""
    return [[[x0, y0], [x0, y0 + height]], [[x1, y0], [x1, y0 + height]], [[x0, y0], [x1, y0]]]


def square_lattice(n=16, pitch=D * (1 - EPS)):
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    pos = np.stack([R + i.ravel() * pitch, R + j.ravel() * pitch], axis=1)
    top = float(pos[:, 1].max()) + R
    return A.packing_from_arrays(disk_arrays(pos, walls=box(0.0, float(pos[:, 0].max()) + R, 0.0, 2 * top))), n


def hex_lattice(n=20, pitch=D * (1 - EPS)):
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x = R + (i + 0.5 * (j % 2)) * pitch
    y = R + j * pitch * math.sqrt(3) / 2
    pos = np.stack([x.ravel(), y.ravel()], axis=1)
    top = float(pos[:, 1].max()) + R
    return A.packing_from_arrays(disk_arrays(pos, walls=box(0.0, float(pos[:, 0].max()) + R, 0.0, 2 * top))), n


def interior(p, depth=1.5 * D):
    """Grains at least `depth` inside the lattice's bounding box (all their neighbours present)."""
    x, y = p.position[:, 0], p.position[:, 1]
    return (x > x.min() + depth) & (x < x.max() - depth) & (y > y.min() + depth) & (y < y.max() - depth)


def grain_degrees(p, contacts):
    gp = contacts.grain_pairs[contacts.grain_pairs[:, 1] >= 0]
    return np.bincount(gp[:, 0], minlength=p.n_grains) + np.bincount(gp[:, 1], minlength=p.n_grains)


def peak_radii(rdf, d):
    """r / d of the local maxima of g(r) (bins with g above both neighbours and above 0.5)."""
    e, g = np.asarray(rdf["edges_m"]), np.asarray(rdf["g"])
    mid = 0.5 * (e[:-1] + e[1:]) / d
    pad = np.concatenate([[0.0], g, [0.0]])
    return mid[(g > pad[:-2]) & (g >= pad[2:]) & (g > 0.5)]


# ------------------------------------------------------------------ lattices
def test_square_lattice_phi_coordination_rdf():
    p, n = square_lattice()
    win = A.default_window(p)
    assert not win["fallback"]
    assert win["phi"] == pytest.approx(math.pi / 4, abs=2e-5), \
        f"square lattice of touching disks: phi = {win['phi']:.6f}, expected pi/4 = {math.pi / 4:.6f}"
    assert win["phi_se"] < 1e-5, f"every height bin holds one row: phi_se = {win['phi_se']:.3g}, expected ~0"
    c = A.find_contacts(p)
    assert c.source == "geometry" and not c.forces
    z = grain_degrees(p, c)
    inner = interior(p)
    assert inner.sum() > 50 and np.all(z[inner] == 4), \
        f"every interior grain of a square lattice touches 4: got {sorted(set(z[inner].tolist()))}"
    rdf = A.radial_distribution(p, A.analysis_region(p))
    peaks = peak_radii(rdf, D)
    assert len(peaks) >= 3 and np.allclose(peaks[:3], [1.0, math.sqrt(2), 2.0], atol=A.RDF_BIN), \
        f"g(r) peaks of a square lattice at r/d = {peaks[:3]}, expected 1, sqrt2, 2 (+- one bin)"
    e, g = np.asarray(rdf["edges_m"]), np.asarray(rdf["g"])
    first = (e[:-1] < 1.1 * D) & (e[1:] > 0.9 * D)
    shell = math.pi * (e[1:] ** 2 - e[:-1] ** 2)
    assert rdf["number_density_m2"] * np.sum((g * shell)[first]) == pytest.approx(4.0, rel=1e-12), \
        "the first shell of g(r) must hold the 4 nearest neighbours"
    lattice = np.array([1.0, math.sqrt(2), 2.0, math.sqrt(5), math.sqrt(8), 3.0]) * D
    mid = 0.5 * (e[:-1] + e[1:])
    off_lattice = np.min(np.abs(mid[:, None] - lattice[None]), axis=1) > 1.5 * (e[1] - e[0])
    assert np.all(g[off_lattice] == 0.0), "a perfect lattice has no pairs between its shells"


def test_hexagonal_lattice_phi_coordination_rdf_isotropic_fabric():
    p, n = hex_lattice()
    pitch = D * (1 - EPS)
    # whole unit cells (d x sqrt3 d, two disks each) from a disk centre: phi = pi / (2 sqrt 3) exactly
    x0, y0 = float(p.position[0, 0]) + 3 * pitch, float(p.position[0, 1]) + 2 * pitch * math.sqrt(3) / 2
    cells = (x0, y0, 10 * pitch, 5 * pitch * math.sqrt(3))
    wf = A.window_fraction(p, cells, bin_size=pitch * math.sqrt(3))
    hexa = math.pi / (2 * math.sqrt(3))
    assert wf["phi"] == pytest.approx(hexa, abs=2e-5), f"hexagonal lattice: phi = {wf['phi']:.6f}, expected {hexa:.6f}"
    assert A.default_window(p)["phi"] == pytest.approx(hexa, abs=5e-3)
    c = A.find_contacts(p)
    z = grain_degrees(p, c)
    inner = interior(p)
    assert inner.sum() > 100 and np.all(z[inner] == 6), \
        f"every interior grain of a hexagonal lattice touches 6: got {sorted(set(z[inner].tolist()))}"
    peaks = peak_radii(A.radial_distribution(p, A.analysis_region(p)), D)
    assert len(peaks) >= 3 and np.allclose(peaks[:3], [1.0, math.sqrt(3), 2.0], atol=A.RDF_BIN), \
        f"g(r) peaks of a hexagonal lattice at r/d = {peaks[:3]}, expected 1, sqrt3, 2"
    # each interior grain's six contacts: three directions 60 degrees apart, so F = I/2 exactly
    gp = c.grain_pairs
    gg = gp[:, 1] >= 0
    normals = np.concatenate([c.grain_normal[gg & inner[gp[:, 0]]], c.grain_normal[gg & inner[np.maximum(gp[:, 1], 0)]]])
    fab = A.fabric_tensor(normals)
    assert fab["n"] == 6 * inner.sum()
    assert fab["anisotropy"] < 1e-9 and np.allclose(fab["tensor"], 0.5 * np.eye(2), atol=1e-9), \
        f"hexagonal fabric must be isotropic: F = {fab['tensor']}, anisotropy {fab['anisotropy']:.3g}"


def test_rectangular_lattice_fabric_is_anisotropic():
    """Disks touching along x only (vertical pitch 1.3 d): all normals horizontal, a = 2, direction 0."""
    i, j = np.meshgrid(np.arange(12), np.arange(12), indexing="ij")
    pos = np.stack([R + i.ravel() * D * (1 - EPS), R + j.ravel() * 1.3 * D], axis=1)
    p = A.packing_from_arrays(disk_arrays(pos))
    c = A.find_contacts(p)
    fab = A.fabric_tensor(c.grain_normal)
    assert fab["n"] == 11 * 12
    assert fab["anisotropy"] == pytest.approx(2.0, abs=1e-9) and fab["direction_deg"] == pytest.approx(0.0, abs=1e-6), \
        f"chains along x: anisotropy {fab['anisotropy']}, direction {fab['direction_deg']} deg, expected 2 and 0"
    # the rotated lattice: the fabric turns with it
    th = math.radians(30.0)
    rot = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    fab30 = A.fabric_tensor(A.find_contacts(A.packing_from_arrays(disk_arrays(pos @ rot.T))).grain_normal)
    assert fab30["anisotropy"] == pytest.approx(2.0, abs=1e-9) and fab30["direction_deg"] == pytest.approx(30.0, abs=1e-6)
    assert fab30["a4"] == pytest.approx(2.0, abs=1e-9) and fab30["direction4_deg"] == pytest.approx(30.0, abs=1e-6)


def test_fabric_fourier_terms_of_a_known_density():
    """Normals drawn from E(theta) = (1 + a2 cos 2(theta - t2) + a4 cos 4(theta - t4)) / pi over
    [0, pi), by rejection: fabric_tensor recovers a2 (= 2 (lambda_1 - lambda_2)), t2, a4 and t4
    within the sampling error (sd about sqrt(2 / N) = 0.002 each), and normal_density is that
    density (its integral is 1). With a2 = 1.3 the order-2 curve alone is negative where the
    density is not: the reason for the cos 4 theta term."""
    a2, t2, a4, t4 = 1.3, math.radians(80.0), 0.45, math.radians(-10.0)
    def e(th):
        return (1.0 + a2 * np.cos(2 * (th - t2)) + a4 * np.cos(4 * (th - t4))) / math.pi
    th_grid = np.linspace(0.0, math.pi, 3601)
    assert e(th_grid).min() > 0.0, "the test density must be a density"
    rng = np.random.default_rng(5)
    th = rng.uniform(0.0, math.pi, 2_000_000)
    keep = rng.uniform(0.0, e(th_grid).max(), th.size) < e(th)
    th = th[keep][:500_000]
    sign = np.where(rng.uniform(size=th.size) < 0.5, -1.0, 1.0)   # n and -n are one normal
    fab = A.fabric_tensor(sign[:, None] * np.stack([np.cos(th), np.sin(th)], axis=1))
    assert fab["n"] == 500_000
    assert fab["anisotropy"] == pytest.approx(a2, abs=0.01) and fab["direction_deg"] == pytest.approx(80.0, abs=0.5)
    assert fab["a4"] == pytest.approx(a4, abs=0.01) and fab["direction4_deg"] == pytest.approx(-10.0, abs=1.0)
    fit4 = A.normal_density(fab, th_grid, order=4)
    assert np.trapezoid(fit4, th_grid) == pytest.approx(1.0, abs=1e-9)
    assert np.max(np.abs(fit4 - e(th_grid))) < 0.02, "the order-4 series is the density"
    assert A.normal_density(fab, th_grid).min() < -0.05, "the order-2 curve of a = 1.3 dips below zero"


# ------------------------------------------------------------------ orientation
def test_aligned_ellipses_have_S_one():
    i, j = np.meshgrid(np.arange(10), np.arange(10), indexing="ij")
    pos = np.stack([0.02 + i.ravel() * 0.015, 0.01 + j.ravel() * 0.01], axis=1)
    for angle in (0.3, -1.2):
        p = A.packing_from_arrays(ellipse_arrays(pos, np.full(len(pos), angle)))
        s, director = A.nematic_order(p.angle)
        assert s == pytest.approx(1.0, abs=1e-12), f"aligned ellipses: S = {s}, expected 1"
        assert director == pytest.approx((angle + 0.5 * math.pi) % math.pi - 0.5 * math.pi, abs=1e-12)
        o = A.orientation(p, (0.0, 0.0, 0.2, 0.2))
        assert o["S_bed"] == pytest.approx(1.0, abs=1e-12) and o["histogram_counts"].sum() == 100
        assert np.count_nonzero(o["histogram_counts"]) == 1
        assert np.allclose(o["S_height"][o["S_height_counts"] > 0], 1.0, atol=1e-12)


def test_random_orientations_have_S_near_zero():
    rng = np.random.default_rng(11)
    n = 2000
    s, _ = A.nematic_order(rng.uniform(0.0, 2 * math.pi, n))
    assert s < 3.0 / math.sqrt(n), f"uniform angles: S = {s:.4f}, expected below 3/sqrt(N) = {3 / math.sqrt(n):.4f}"
    # head-tail symmetry: turning any ellipse by pi changes nothing
    th = rng.uniform(0.0, 0.2, n)
    assert A.nematic_order(th + math.pi * rng.integers(0, 2, n))[0] == pytest.approx(A.nematic_order(th)[0], abs=1e-12)


# ------------------------------------------------------------------ overlaps against depth: a settled column
COL_R, COL_RHO, COL_Y, COL_NU, COL_G = 2.0e-3, 2500.0, 2.0e7, 0.3, 9.81
COLS, LAYERS = 6, 10


@pytest.mark.slow
def test_settled_frictionless_columns_reproduce_eq_6_7(ti_cpu):
    """6 side-by-side frictionless columns of 10 disks (not touching sideways) settled on the floor
    by the engine: contact k from the top carries k m g, so its overlap is Hertz inverted,
    delta = (3 k m g / (4 Y* sqrt(r/2)))^(2/3), the corrected Eq. (6) with Eq. (7)'s C = 2/3
    (the square stack's phi = pi/4); the floor contact carries 10 m g with R* = r."""
    r, gap = COL_R, 1e-6
    pitch = 2 * r * (1 + gap)
    pos = [[r * (1 + gap) + c * pitch, r + k * (2 * r + 1e-6)] for c in range(COLS) for k in range(LAYERS)]
    tree = explicit_tree(pos, radius=r, young=COL_Y, restitution=0.2, density=COL_RHO, poisson=COL_NU,
                         friction=0.0, gravity=(0.0, -COL_G), walls=["left", "right", "floor"],
                         width=COLS * pitch + r * gap, height=0.1)
    run = make_run(tree)
    run.start()
    w, dt = run.world, run.ctl.timestep.dt
    m = COL_RHO * 4.0 / 3.0 * math.pi * r ** 3
    e_ref = COLS * LAYERS * m * COL_G * r
    for _ in range(50):                      # at rest to E_k < 1e-12 m g r: overlaps then within 1e-5 of static
        w.step(int(round(0.01 / dt)))
        if sum(w.kinetic_energy()) < 1e-12 * e_ref:
            break
    assert sum(w.kinetic_energy()) < 1e-12 * e_ref, "the columns did not come to rest"
    arrays = rundir.final_arrays(run.bed, w.state(), 0.0, run.p)
    p = A.packing_from_arrays(arrays)
    contacts = A.find_contacts(p)
    engine = {tuple(int(v) for v in row) for row in w.contacts()}
    assert {tuple(int(v) for v in row) for row in contacts.element_pairs} == engine, \
        "the contacts found from the overlaps must be the engine's"
    win = A.default_window(p)
    mat = A.BedMaterial(COL_Y, COL_NU, COL_RHO, COL_G, COL_Y, COL_NU)
    res = A.overlap_profile(p, contacts, mat, win["window"])
    assert res["column_C"] == pytest.approx(2.0 / 3.0, rel=2e-3), \
        f"the square stack's column load: C = {res['column_C']:.5f}, expected Eq. (7)'s 2/3"
    y_eff = physics.effective_young(COL_Y, COL_NU, COL_Y, COL_NU)
    pc = res["per_contact"]
    pairs = contacts.element_pairs
    y = p.element_position[:, 1]
    for n_contact, (i, j) in enumerate(pairs):
        if j < 0:        # the floor: R* = r, the whole column above
            ref = physics.hertz_static_overlap(LAYERS * m * COL_G, r, y_eff)
        else:
            above = int(np.sum((np.abs(p.element_position[:, 0] - p.element_position[i, 0]) < 1e-9)
                               & (y > max(y[i], y[j]) - 1e-9)))
            ref = physics.hertz_static_overlap(above * m * COL_G, 0.5 * r, y_eff)
            depth = pc["depth_m"][n_contact]
            curve = physics.column_overlap(r, COL_RHO, depth, COL_G, COL_Y, COL_NU)
            assert curve == pytest.approx(ref, rel=3e-3), \
                (f"Eq. (6)-(7) at the contact's depth {depth:.5f} m below the measured surface: {curve:.5e} m, "
                 f"the weight above ({above} m g) gives {ref:.5e} m (+- 0.3 %)")
        assert pc["overlap_m"][n_contact] == pytest.approx(ref, rel=1e-3), \
            f"contact {(int(i), int(j))}: overlap {pc['overlap_m'][n_contact]:.5e} m, Hertz under the weight above {ref:.5e} m"
        assert pc["expected_m"][n_contact] == pytest.approx(ref, rel=1e-3), \
            f"contact {(int(i), int(j))}: the analysis' expected {pc['expected_m'][n_contact]:.5e} m, exact {ref:.5e} m"
    ok = res["count"] > 0
    assert np.allclose(res["measured_over_expected"][ok], 1.0, atol=1e-3), \
        f"binned measured / expected overlaps: {res['measured_over_expected'][ok]}, expected 1 +- 0.1 %"


# ------------------------------------------------------------------ wall profile
def strip_area(r, a, b):
    """Area of a disk of radius r centred at 0 between x = a and x = b, m^2 (closed form)."""
    def prim(u):
        u = min(max(u, -r), r)
        return u * math.sqrt(r * r - u * u) + r * r * math.asin(u / r)
    return prim(b) - prim(a)


def test_wall_profile_of_a_known_layer():
    """A layer of disks stacked against each side wall (centres r from it, pitch 2r): phi against
    the distance from either wall is the disk's strip area over the strip, then nothing beyond 2r."""
    layers = 10
    width = 20 * R
    pos = [[R, R + 2 * R * k] for k in range(layers)] + [[width - R, R + 2 * R * k] for k in range(layers)]
    p = A.packing_from_arrays(disk_arrays(pos, walls=box(0.0, width, 0.0, 2 * R * layers)))
    prof = A.wall_profiles(p, (0.0, 2 * R * layers), bin_size=D / 8)
    left = prof["left"]
    e = left["distance_edges_m"]
    expected = np.array([strip_area(R, a - R, b - R) / (2 * R * (b - a)) for a, b in zip(e[:-1], e[1:])])
    assert len(e) - 1 == 40, "reach: half the 20 r wide box in bins of d/8"
    assert np.allclose(left["phi"], expected, atol=2e-4), \
        f"wall layer profile {np.round(left['phi'][:18], 4)}, expected {np.round(expected[:18], 4)}"
    assert np.all(left["phi"][e[:-1] >= 2.25 * R - 1e-12] == 0.0), "nothing beyond the layer (past one bin)"
    right = prof["right"]
    assert np.array_equal(right["distance_edges_m"], e) and right["x_m"] == width
    assert np.allclose(right["phi"], expected, atol=2e-4), \
        f"right wall layer profile {np.round(right['phi'][:18], 4)}, expected {np.round(expected[:18], 4)}"


# ------------------------------------------------------------------ rattlers
def test_rattlers_of_a_constructed_bed():
    """A row of 5 disks on the floor; S on disks 0-1 (2 contacts); C1 on disk 2 with C2 on C1;
    R2 on disk 4 alone; R1 touching nothing. Frictional (2 contacts hold a grain): R1, R2, C2
    and then C1 (once C2 is gone) are rattlers; frictionless (3 needed): everything falls."""
    s = 2 * R * (1 - EPS)
    base = [[R + k * s, R * (1 - EPS)] for k in range(5)]
    S = [R + 0.5 * s, base[0][1] + s * math.sqrt(3) / 2]
    C1 = [base[2][0], base[2][1] + s]
    C2 = [base[2][0], base[2][1] + 2 * s]
    R2 = [base[4][0], base[4][1] + s]
    R1 = [15 * R, 20 * R]
    pos = base + [S, C1, C2, R2, R1]
    arrays = disk_arrays(pos, walls=[[[-5 * R, 0.0], [20 * R, 0.0]]])
    p = A.packing_from_arrays(arrays)
    c = A.find_contacts(p)
    assert len(c.grain_pairs) == 4 + 2 + 2 + 1 + 5, f"contacts: {c.grain_pairs.tolist()}"
    win = (-5 * R, 0.0, 30 * R, 30 * R)
    expected = np.zeros(10, dtype=bool)
    expected[[6, 7, 8, 9]] = True
    got = A.rattlers(p.n_grains, c.grain_pairs[c.load_bearing], A.rattler_threshold(0.5))
    assert np.array_equal(got, expected), f"frictional rattlers {np.nonzero(got)[0]}, expected [6 7 8 9]"
    net = A.contact_network(p, c, win, friction=0.5)
    assert net["rattler_contacts"] == 2 and net["rattlers_bed"] == 4
    assert net["z_mechanical_bed"] == pytest.approx(12.0 / 6.0), \
        "non-rattlers: 5 base + S, 6 grain contacts among them: z_m = 2"
    assert net["coordination_bed"] == pytest.approx(2 * 9 / 10)
    frictionless = A.contact_network(p, c, win, friction=0.0)
    assert frictionless["rattler_contacts"] == 3 and frictionless["rattlers_bed"] == 10
    # with forces: S's contact with disk 1 carries nothing, so S is held by one contact only
    pairs = c.element_pairs
    force = 1e-3 * c.element_normal
    s_on_1 = (pairs[:, 0] == 1) & (pairs[:, 1] == 5)
    force[s_on_1] = 0.0
    pf = A.packing_from_arrays(arrays | {"contact_pairs": pairs, "contact_force": force})
    cf = A.find_contacts(pf)
    assert cf.source == "engine" and cf.forces and int((~cf.load_bearing).sum()) == 1
    got = A.rattlers(pf.n_grains, cf.grain_pairs[cf.load_bearing], 2)
    assert np.array_equal(np.nonzero(got)[0], [5, 6, 7, 8, 9]), f"with S unloaded: {np.nonzero(got)[0]}"


# ------------------------------------------------------------------ profiles and window
def _random_ellipses(model, n=400, seed=5):
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(20), np.arange(n // 20), indexing="ij")
    pos = np.stack([0.008 + i.ravel() * 0.012, 0.004 + j.ravel() * 0.006], axis=1) + rng.uniform(-2e-3, 2e-3, (n, 2))
    pos[:, 0] = np.clip(pos[:, 0], 0.0061, 0.25 - 0.0061)
    pos[:, 1] = np.maximum(pos[:, 1], 0.0061)
    arrays = ellipse_arrays(pos, rng.uniform(0, math.pi, n), model=model)
    arrays["walls"] = np.array(box(0.0, 0.25, 0.0, 0.2), dtype=float)
    return arrays


@pytest.mark.parametrize("model", ["target", "union"])
def test_height_profile_integrates_back_to_the_window_phi(model):
    p = A.packing_from_arrays(_random_ellipses(model))
    assert A.area_model_of(p) == model
    win = A.default_window(p)
    x0, y0, w, h = win["window"]
    whole = float(areas_in_rectangles(p.outlines, p.position, p.angle, [[x0, y0, x0 + w, y0 + h]])[0]) / (w * h)
    for bin_size in (None, 0.0037, 0.011):
        hp = A.height_profile(p, (x0, x0 + w), (y0, y0 + h), bin_size)
        integral = float(np.sum(hp["phi"] * np.diff(hp["edges_m"]))) / h
        assert integral == pytest.approx(whole, abs=1e-12), \
            f"bins {bin_size}: integral of the height profile {integral:.12f}, window phi {whole:.12f}"
    assert win["phi"] == pytest.approx(whole, abs=1e-12)
    assert 0.3 < whole < 1.5


@pytest.mark.parametrize("model", ["target", "union"])
def test_outlines_from_final_npz_give_the_runs_phi(model):
    """Outlines rebuilt from final.npz alone: phi equals measure.packing_fraction on the preset's bed."""
    from workbench.bed import build_bed
    rng = np.random.default_rng(2)
    pos = [[0.01 + 0.014 * (k % 6), 0.004 + 0.007 * (k // 6)] for k in range(30)]
    tree = explicit_tree(pos, shape="ellipse", semi_axes=[0.006, 0.002], elements=5,
                         angles=list(rng.uniform(-0.3, 0.3, 30)), walls=["left", "right", "floor"],
                         width=0.1, height=0.1)
    tree["grains"][0]["shape_model"] = model
    pre = preset.from_tree(tree, "<test>")
    bed = build_bed(pre)
    e_cl, off = bed.topology.element_cluster, bed.topology.element_offset[:, 0]
    c, s = np.cos(bed.angle[e_cl]), np.sin(bed.angle[e_cl])
    state = {"cluster_position": bed.position, "cluster_angle": bed.angle, "cluster_velocity": bed.velocity,
             "cluster_omega": bed.omega, "element_coat": np.zeros(bed.n_elements),
             "element_position": bed.position[e_cl] + np.stack([c * off, s * off], axis=1)}
    p = A.packing_from_arrays(rundir.final_arrays(bed, state, 0.0, pre))
    assert p.area_model[0]["area_model"] == model and A.area_model_of(p) == model
    for window in ((0.005, 0.003, 0.07, 0.02), (0.0, 0.0, 0.1, 0.05)):
        x0, y0, w, h = window
        run_phi = packing_fraction(bed, bed.position, bed.angle, window)[0]
        ours = float(areas_in_rectangles(p.outlines, p.position, p.angle, [[x0, y0, x0 + w, y0 + h]])[0]) / (w * h)
        assert ours == pytest.approx(run_phi, abs=1e-14), f"{model}: phi {ours!r} from final.npz, {run_phi!r} from the bed"


def test_default_window_keeps_its_margin_and_falls_back():
    p, n = square_lattice(n=16)
    win = A.default_window(p)
    x0, y0, w, h = win["window"]
    top = float(p.position[:, 1].max()) + R
    right = float(p.position[:, 0].max()) + R
    assert win["margin_grains"] == A.DEFAULT_MARGIN and win["margin_m"] == pytest.approx(2 * D)
    assert x0 == pytest.approx(2 * D) and x0 + w == pytest.approx(right - 2 * D), \
        f"window x [{x0}, {x0 + w}], expected 2 d from the walls at 0 and {right}"
    assert y0 == pytest.approx(2 * D) and y0 + h == pytest.approx(top - 2 * D, abs=1e-9), \
        f"window y [{y0}, {y0 + h}], expected 2 d from the floor and from the surface at {top}"
    # a step in the surface (the upper right quarter taken away): the window keeps 2 d from
    # the surface below it and to either side, wherever it chooses to be
    for cut in (0.5, 0.25):
        keep = ~((p.position[:, 0] > cut * right) & (p.position[:, 1] > 0.5 * top))
        step = A.packing_from_arrays(disk_arrays(p.position[keep], walls=p.walls))
        sx0, sy0, sw, sh = A.default_window(step)["window"]
        surf = A.surface_profile(step, column=D / 8)
        mid = 0.5 * (surf["edges"][:-1] + surf["edges"][1:])
        near = (mid > sx0 - 2 * D + D / 4) & (mid < sx0 + sw + 2 * D - D / 4)
        clearance = float(np.min(surf["height"][near])) - (sy0 + sh)
        assert clearance >= 2 * D - 1e-9, \
            f"step at {cut} of the width: the window's top is {clearance / D:.3f} d below the surface within 2 d of it"
        assert sw * sh >= 0.9 * max((right - 4 * D) * (0.5 * top - 4 * D), (cut * right - 4 * D) * (top - 4 * D)), \
            "the window must be (nearly) the larger of the two clear rectangles"
    # a bed 3 grains deep has no room for 2 d margins: half the margin, then none
    small = A.packing_from_arrays(disk_arrays(p.position[p.position[:, 1] < 3 * D], walls=p.walls))
    sw = A.default_window(small)
    assert sw["fallback"] and sw["margin_grains"] < A.DEFAULT_MARGIN and sw["window"][3] > 0
    with pytest.raises(ValueError, match="margin"):
        A.default_window(p, margin=-1.0)


# ------------------------------------------------------------------ forces
def test_grain_contacts_sum_element_forces_and_force_distribution():
    # two 5-element ellipses side by side, two element pairs between them, forces given
    arrays = ellipse_arrays([[0.02, 0.02], [0.02, 0.0239]], [0.0, 0.0])
    pairs = np.array([[1, 6], [2, 7], [3, 8]])
    f = np.array([[0.1, -2.0], [0.0, -3.0], [-0.2, -1.0]])
    p = A.packing_from_arrays(arrays | {"contact_pairs": pairs, "contact_force": f})
    c = A.find_contacts(p)
    assert c.grain_pairs.tolist() == [[0, 1]]
    n = c.element_normal
    assert np.allclose(n, [[0.0, -1.0]] * 3), "element normals point from j (above) to i (below)"
    assert np.allclose(c.grain_force[0], f.sum(axis=0)) and c.grain_fn[0] == pytest.approx(6.0), \
        "the grain contact's normal force is the summed force's normal component"
    # the same contact seen from the other grain's side (pairs given the other way round are refused)
    with pytest.raises(ValueError, match="contact_pairs"):
        A.packing_from_arrays(arrays | {"contact_pairs": pairs[:, ::-1], "contact_force": f})
    # normal forces 0.7 N in the window's lower height bin and 2.1 N in its upper one (rows at
    # (k + 1/2) d, vertical contacts at k d, the bins' boundary at 6.25 d): divided by the local
    # mean, every f/<f> is 1, so P(f/<f>) is all in the bin holding 1
    sq, _ = square_lattice(n=12)
    cs = A.find_contacts(sq)
    f = np.where(cs.element_point[:, 1] < 6.25 * D, 0.7, 2.1)[:, None] * cs.element_normal
    pf = A.packing_from_arrays(disk_arrays(sq.position, walls=sq.walls)
                               | {"contact_pairs": cs.element_pairs, "contact_force": f})
    window = (2 * D, 2.25 * D, 8 * D, 8 * D)
    net = A.contact_network(pf, A.find_contacts(pf), window, friction=0.5, force_bin=4 * D)
    fd = net["force_distribution"]
    e, dens = np.asarray(fd["edges"]), np.asarray(fd["density"])
    at_one = (e[:-1] >= 0.9 - 1e-9) & (e[1:] <= 1.1 + 1e-9)      # the two bins meeting at 1 (rounding)
    assert fd["n"] > 50 and np.sum(dens[at_one]) * (e[1] - e[0]) == pytest.approx(1.0) and np.all(dens[~at_one] == 0.0), \
        f"P(f/<f>) must be a spike at 1 when forces are uniform in each height bin: {np.round(dens, 3)}"
    assert fd["mean_force_N"] == pytest.approx(1.4, rel=0.05)


# ------------------------------------------------------------------ the report
def test_analyze_run_writes_consistent_files(tmp_path):
    p_arrays = _random_ellipses("target", n=300)
    run = tmp_path / "run"
    run.mkdir()
    np.savez(run / "final.npz", **p_arrays)
    tree = explicit_tree([[0.05, 0.05]], young=3e7, density=RHO, friction=0.0, gravity=(0.0, -9.81))
    rundir.write_config(run / "config.resolved.yaml", preset.from_tree(tree, "<test>"))
    res = analyze.analyze_run(run)
    data = json.loads((run / "analysis.json").read_text())
    p = A.packing_from_arrays(p_arrays)
    scalars = A.cheap_scalars(p, friction=0.0, gravity=(0.0, -9.81))
    for k, v in scalars.items():
        if isinstance(v, float) and math.isnan(v):
            assert data["scalars"][k] is None, k          # JSON has no nan: null
        else:
            assert data["scalars"][k] == (pytest.approx(v) if isinstance(v, float) else v), k
    assert data["area_model"] == "target" and data["overlaps"]["young_Pa"] == 3e7
    assert data["contacts"]["rattler_contacts"] == 3, "friction 0 in the config: 3 contacts needed"
    assert any("no contact forces" in n for n in data["notes"])
    with open(run / "profiles.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0].keys()) == list(analyze.PROFILE_COLUMNS)
    phi = [float(r["value"]) for r in rows if r["profile"] == "phi_height"]
    assert np.allclose(phi, data["height_profile"]["phi"], rtol=0, atol=1e-15)
    names = {r["profile"] for r in rows}
    assert {"phi_height", "phi_wall_left", "phi_wall_right", "S_height", "overlap_measured", "overlap_curve"} <= names
    for name in ("analysis_profiles.png", "analysis_contacts.png", "analysis_orientation.png", "analysis_overlaps.png"):
        assert (run / name).stat().st_size > 10_000, name
    assert "phi bulk" in res["table"]
    both = analyze.analyze_all(tmp_path, plots=False)
    assert len(both["runs"]) == 1 and "run" in both["table"]


@pytest.mark.slow
def test_a_checkpoint_is_analysed_as_the_state_it_holds(ti_cpu, tmp_path):
    """No final.npz: the checkpoint's poses on the preset's bed give final.npz's arrays."""
    from workbench.run import Run
    pos = [[0.01 + 0.014 * k, 0.003 + 0.001 * k] for k in range(4)]
    tree = explicit_tree(pos, shape="ellipse", semi_axes=[0.006, 0.002], elements=3, angles=[0.1, -0.4, 0.7, 1.2],
                         gravity=(0.0, -9.81), walls=["left", "right", "floor"], width=0.07, height=0.05)
    run = Run(preset.from_tree(tree, "<test>"), tmp_path)
    rundir.write_config(tmp_path / "config.resolved.yaml", run.p)
    run.start()
    run.world.step(200)
    run.write_checkpoint()
    arrays, source = analyze.load_arrays(tmp_path)
    assert source == "checkpoint.npz"
    expect = rundir.final_arrays(run.bed, run.world.state(), run.s.t, run.p)
    for key in ("cluster_position", "cluster_angle", "element_position", "element_coat", "cluster_area",
                "element_offset", "cluster_start"):
        assert np.allclose(arrays[key], expect[key], rtol=0, atol=1e-14), key
    material, friction, src = analyze.bed_material(tmp_path, arrays)
    assert "checkpoint controls" in src and material.young == run.p.material.young and friction == 0.0


def test_bad_input_gives_clear_errors(tmp_path):
    with pytest.raises(WorkbenchError, match=r"final\.npz: no such file"):
        analyze.analyze_run(tmp_path)
    with pytest.raises(WorkbenchError, match="no run folder"):
        analyze.analyze_all(tmp_path)
    arrays = disk_arrays([[0.01, 0.01]])
    with pytest.raises(ValueError, match="element_radius"):
        A.packing_from_arrays({k: v for k, v in arrays.items() if k != "element_radius"})
    with pytest.raises(ValueError, match="cluster_area"):
        A.packing_from_arrays(arrays | {"cluster_area": np.array([1.0, 2.0])})
    with pytest.raises(ValueError, match="neither its target"):
        A.packing_from_arrays(ellipse_arrays([[0.0, 0.0]], [0.0]) | {"cluster_area": np.array([1e-5])})
