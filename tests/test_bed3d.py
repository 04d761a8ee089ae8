"""The 3-D bed against brute force and statistics: no two grains' (coated) elements overlap, every
element inside every wall, the asked size distribution realised within derived bounds, Haar-uniform
orientations, the quaternion convention of the engine, and the same seed giving the same bed."""
from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import bed3d, measure3d
from workbench.bed3d import Container3D, Grains3D, build_bed3d
from workbench.errors import WorkbenchError
from workbench.shapes3d import make_prolate, write_clump

RHO = 2500.0


def _hamilton(a, b):
    """Quaternion products a b, (n, 4) (w, x, y, z)."""
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=1)


def _rotate(q, v):
    """q (0, v) q* by quaternion products: the engine's body -> world map, independent of bed3d."""
    qv = np.column_stack([np.zeros(len(v)), v])
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return _hamilton(_hamilton(q, qv), conj)[:, 1:]


def _elements(bed):
    t = bed.topology
    owner = t.element_cluster
    return bed.position[owner] + _rotate(bed.orientation[owner], t.element_offset)


def _wall_gap(walls, x):
    """Each point's distance (m, k) inside each wall row, written out row by row."""
    out = np.empty((len(x), len(walls)))
    for k, (kind, px, py, pz, ux, uy, uz, radius) in enumerate(walls):
        d = x - np.array([px, py, pz])
        u = np.array([ux, uy, uz])
        along = d @ u
        out[:, k] = along if kind == 0 else radius - np.sqrt(np.sum(d * d, axis=1) - along ** 2)
    return out


def _clump_file(tmp_path):
    path = tmp_path / "tetra.csv"
    c = 1.2e-3 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) + [0.01, 0.02, 0.0]
    write_clump(path, c, np.array([1.5e-3, 1.4e-3, 1.3e-3, 1.2e-3]))
    return path


def _mixed(tmp_path, container, coat_ratio=0.0, seed=3):
    groups = [Grains3D(180, "sphere", radius={"distribution": "lognormal", "median": 1.4e-3, "sigma": 0.25}),
              Grains3D(60, "prolate", semi_axes=(3.0e-3, 1.2e-3), elements=5),
              Grains3D(40, "oblate", semi_axes=(2.5e-3, 1.0e-3), rings=2),
              Grains3D(30, "ellipsoid", semi_axes=(3.0e-3, 2.0e-3, 1.2e-3), rings=2),
              Grains3D(40, "clump", clump=str(_clump_file(tmp_path)))]
    return build_bed3d(groups, container, RHO, seed=seed, coat_ratio=coat_ratio)


CONTAINERS = {"box": Container3D("box", lo=(-0.01, 0.0, 0.005), hi=(0.03, 0.025, 0.3)),
              "cylinder": Container3D("cylinder", radius=0.018, height=0.3, lid=True)}


@pytest.mark.parametrize("kind", sorted(CONTAINERS))
def test_no_overlap_and_every_element_inside(tmp_path, kind):
    """Brute force over all element pairs of different grains, coats included (d_c = 0.08 r each):
    |x_i - x_j| >= (1 + 0.08)(r_i + r_j); and every coated element inside every wall row."""
    ratio = 0.08
    bed = _mixed(tmp_path, CONTAINERS[kind], coat_ratio=ratio)
    assert bed.n_clusters == 350
    x, r, owner = _elements(bed), bed.topology.element_radius, bed.topology.element_cluster
    reach = (1.0 + ratio) * r
    worst = np.inf
    for i in range(len(x)):
        other = owner > owner[i]
        d = np.linalg.norm(x[other] - x[i], axis=1) - reach[i] - reach[other]
        if len(d):
            worst = min(worst, float(d.min()))
    assert worst >= 0.0, f"coated elements of two grains overlap by {-worst:.3g} m"
    gap = _wall_gap(bed.walls, x) - reach[:, None]
    assert gap.min() >= 0.0, f"an element reaches {-gap.min():.3g} m through a wall"
    np.testing.assert_allclose(bed3d.wall_distance(bed.walls, x), _wall_gap(bed.walls, x), rtol=0, atol=1e-15)


def test_wall_rows():
    """The rows of an open box, a closed box and a cylinder, and distances to them at a known point."""
    box = bed3d.box_walls((0.0, 0.0, 0.0), (0.1, 0.05, 0.2))
    assert box.shape == (5, 8) and np.all(box[:, 0] == 0) and np.all(box[:, 7] == 0)
    np.testing.assert_array_equal(box[:, 4:7], [[0, 0, 1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    p = np.array([[0.01, 0.02, 0.03]])
    np.testing.assert_allclose(bed3d.wall_distance(box, p)[0], [0.03, 0.01, 0.09, 0.02, 0.03], atol=1e-16)
    lid = bed3d.box_walls((0.0, 0.0, 0.0), (0.1, 0.05, 0.2), lid=True)
    assert lid.shape == (6, 8)
    np.testing.assert_allclose(bed3d.wall_distance(lid, p)[0, 5], 0.17, atol=1e-16)
    c = Container3D("cylinder", radius=0.02, height=0.1)
    assert math.isclose(c.floor_area(), math.pi * 4e-4, rel_tol=1e-15) and math.isclose(c.volume(), math.pi * 4e-5,
                                                                                          rel_tol=1e-15)
    b = Container3D("box", lo=(-0.01, 0.0, 0.005), hi=(0.03, 0.025, 0.3))
    assert math.isclose(b.floor_area(), 1e-3, rel_tol=1e-12) and math.isclose(b.volume(), 2.95e-4, rel_tol=1e-12)
    cyl = c.walls()
    np.testing.assert_array_equal(cyl, [[1, 0, 0, 0, 0, 0, 1, 0.02], [0, 0, 0, 0, 0, 0, 1, 0]])
    np.testing.assert_allclose(bed3d.wall_distance(cyl, [[0.003, 0.004, 0.01]])[0], [0.015, 0.01], atol=1e-16)


def test_lattice_pitch_and_layers():
    """Monodisperse spheres: nearest centres exactly one pitch 1.1 x 2r apart; floor(W / s)^2 a layer."""
    r, n = 1e-3, 200
    bed = build_bed3d([Grains3D(n, "sphere", radius=r)], Container3D("box", hi=(0.0125, 0.0125, 0.1)), RHO)
    s = 1.1 * 2 * r
    d = np.linalg.norm(bed.position[:, None] - bed.position[None], axis=2) + np.eye(n)
    np.testing.assert_allclose(d.min(axis=1), s, rtol=1e-12)
    per_layer = int(0.0125 // s) ** 2
    np.testing.assert_allclose(np.sort(np.unique(np.round(bed.position[:, 2] / s - 0.5, 9))),
                               np.arange(-(-n // per_layer)))
    assert np.sum(bed.position[:, 2] < s) == per_layer


def test_stratified_sizes_realised():
    """Stratified uniform radii on [lo, hi]: each draw in its own stratum of the inverse CDF Q, so
    |mean - (lo + hi)/2| <= (hi - lo)/n (the strata's errors telescope), likewise the mean of
    r^3 within (hi^3 - lo^3)/n, and the number CDF within 1/n of the asked one."""
    lo, hi, n = 1.0e-3, 2.0e-3, 300
    bed = build_bed3d([Grains3D(n, "sphere", radius={"distribution": "uniform", "min": lo, "max": hi})],
                      Container3D("cylinder", radius=0.03, height=0.3), RHO, seed=11)
    r = bed.topology.element_radius
    assert len(r) == n and bed.n_clusters == n
    assert abs(r.mean() - 0.5 * (lo + hi)) <= (hi - lo) / n
    assert abs(np.mean(r ** 3) - (hi ** 4 - lo ** 4) / (4 * (hi - lo))) <= (hi ** 3 - lo ** 3) / n
    s = np.sort(r)
    cdf = (s - lo) / (hi - lo)
    k = np.arange(1, n + 1) / n
    assert max(np.max(np.abs(k - cdf)), np.max(np.abs(k - 1 / n - cdf))) <= 1.0 / n + 1e-12
    np.testing.assert_allclose(bed.topology.cluster_mass, RHO * 4 / 3 * math.pi * r ** 3, rtol=1e-14)


def test_random_sizes_and_by_mass_counts():
    """Plain [min, max] draws: the mean within 3.29 standard errors (99.9 %); a discrete
    distribution by mass: number fractions f_k / r_k^3 normalised, realised in exact counts."""
    lo, hi, n = 1.0e-3, 2.0e-3, 400
    bed = build_bed3d([Grains3D(n, "sphere", radius=[lo, hi])], Container3D("cylinder", radius=0.03, height=0.3),
                      RHO, seed=5)
    r = bed.topology.element_radius
    assert r.min() >= lo and r.max() <= hi
    assert abs(r.mean() - 1.5e-3) <= 3.29 * (hi - lo) / math.sqrt(12 * n)
    # by mass half and half of r = 1 and 2 mm: by number 8 : 1, so 240 and 30 of 270
    bed = build_bed3d([Grains3D(270, "sphere", radius={"distribution": "discrete", "by": "mass",
                                                      "sizes": [1e-3, 2e-3], "fractions": [0.5, 0.5]})],
                      Container3D("cylinder", radius=0.03, height=0.3), RHO, seed=5)
    r = bed.topology.element_radius
    assert (np.sum(r == 1e-3), np.sum(r == 2e-3)) == (240, 30)
    m = bed.topology.cluster_mass
    assert math.isclose(m[r == 1e-3].sum(), m[r == 2e-3].sum(), rel_tol=1e-12)


def test_orientations_uniform():
    """The grains' major axes e: for e uniform on the sphere E[e e^T] = I/3, Var(e_x^2) = 1/5 - 1/9
    = 4/45 and Var(e_x e_y) = E[x^2 y^2] = 1/15, so the mean of n is within 4 standard errors;
    E[e] = 0 within 4 sqrt(1/(3n))."""
    n = 1500
    bed = build_bed3d([Grains3D(n, "prolate", semi_axes=(2e-3, 1e-3), elements=3)],
                      Container3D("box", hi=(0.1, 0.1, 0.2)), RHO, seed=2)
    e = _rotate(bed.orientation, np.tile([1.0, 0.0, 0.0], (n, 1)))
    t = e.T @ e / n - np.eye(3) / 3
    assert np.all(np.abs(np.diag(t)) <= 4 * math.sqrt(4 / 45 / n)), np.diag(t)
    assert np.all(np.abs(t[np.triu_indices(3, 1)]) <= 4 * math.sqrt(1 / 15 / n)), t
    assert np.all(np.abs(e.mean(axis=0)) <= 4 * math.sqrt(1 / (3 * n)))


def test_quaternions_haar():
    """Shoemake's quaternions: unit; the rotation angle theta = 2 acos |w| has the Haar law
    F(theta) = (theta - sin theta) / pi: Kolmogorov-Smirnov distance below 1.95 / sqrt(n) (99.9 %);
    E[q_i^2] = 1/4 (Var 1/16: E[q_i^4] = 1/8 on the 3-sphere) within 4 standard errors."""
    n = 20000
    q = bed3d.random_quaternions(n, np.random.default_rng(7))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    theta = np.sort(2 * np.arccos(np.clip(np.abs(q[:, 0]), 0, 1)))
    f = (theta - np.sin(theta)) / math.pi
    k = np.arange(1, n + 1) / n
    assert max(np.max(np.abs(k - f)), np.max(np.abs(k - 1 / n - f))) < 1.95 / math.sqrt(n)
    assert np.all(np.abs(np.mean(q ** 2, axis=0) - 0.25) <= 4 * math.sqrt(1 / 16 / n))


def test_rotation_convention():
    """rotation_matrices(q) v = q v q* (fields/rotation3d's body -> world), orthonormal, det 1."""
    rng = np.random.default_rng(1)
    q = bed3d.random_quaternions(50, rng)
    v = rng.normal(size=(50, 3))
    rot = bed3d.rotation_matrices(q)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", rot, v), _rotate(q, v), atol=1e-14)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", rot, rot), np.tile(np.eye(3), (50, 1, 1)), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-14)


def test_topology_and_rigid_clumps(tmp_path):
    """Per-grain mass and principal moments from the shapes; every clump's spheres at the file's
    mutual distances (a rigid copy); starts and ends half-open ranges; zero velocities."""
    bed = _mixed(tmp_path, CONTAINERS["cylinder"])
    t = bed.topology
    np.testing.assert_array_equal(t.cluster_start[1:], t.cluster_end[:-1])
    assert t.cluster_start[0] == 0 and t.cluster_end[-1] == t.n_elements
    assert t.element_offset.shape == (t.n_elements, 3) and t.cluster_inertia.shape == (bed.n_clusters, 3)
    prolate = make_prolate(3.0e-3, 1.2e-3, RHO, n_elements=5)
    sel = bed.cluster_group == 1
    np.testing.assert_allclose(t.cluster_inertia[sel], np.tile(prolate.inertia, (60, 1)), rtol=1e-14)
    np.testing.assert_allclose(t.cluster_mass[sel], prolate.mass, rtol=1e-14)
    file_c = 1.2e-3 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]])
    x = _elements(bed)
    for k in np.flatnonzero(bed.cluster_group == 4):
        el = x[t.cluster_start[k]:t.cluster_end[k]]
        np.testing.assert_allclose(np.linalg.norm(el[:, None] - el[None], axis=2),
                                   np.linalg.norm(file_c[:, None] - file_c[None], axis=2), atol=1e-15)
        np.testing.assert_allclose(t.element_radius[t.cluster_start[k]:t.cluster_end[k]],
                                   [1.5e-3, 1.4e-3, 1.3e-3, 1.2e-3])
    assert not np.any(bed.velocity) and not np.any(bed.omega)
    assert bed.velocity.shape == bed.omega.shape == (bed.n_clusters, 3)
    assert list(bed.cluster_shape[[0, 180, 240, 280, 310]]) == [0, 1, 2, 3, 4]


def test_same_seed_same_bed(tmp_path):
    a, b = _mixed(tmp_path, CONTAINERS["box"], seed=9), _mixed(tmp_path, CONTAINERS["box"], seed=9)
    for name in ("position", "orientation", "cluster_volume", "walls"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for name in ("cluster_mass", "cluster_inertia", "element_offset", "element_radius"):
        np.testing.assert_array_equal(getattr(a.topology, name), getattr(b.topology, name))
    c = _mixed(tmp_path, CONTAINERS["box"], seed=10)
    assert not np.array_equal(a.orientation, c.orientation)
    assert not np.array_equal(a.topology.element_radius, c.topology.element_radius)


def test_solid_fraction_inputs(tmp_path):
    """A window holding the whole bed: exactly the grains' volumes over its volume, spheres by
    window_solid_fraction, glued grains by window_solid_fraction_clusters (no grain cut)."""
    box = Container3D("box", hi=(0.02, 0.02, 0.1))
    spheres = build_bed3d([Grains3D(100, "sphere", radius=[1e-3, 1.5e-3])], box, RHO, seed=4)
    inp = spheres.solid_fraction_inputs()
    lo, hi = np.zeros(3), np.array([0.02, 0.02, 0.1])
    phi = measure3d.window_solid_fraction(inp["centres"], inp["radii"], lo, hi)
    assert math.isclose(box.volume(), 4e-5, rel_tol=1e-14)
    assert math.isclose(phi, np.sum(4 / 3 * math.pi * inp["radii"] ** 3) / box.volume(), rel_tol=1e-12)
    bed = _mixed(tmp_path, Container3D("box", hi=(0.04, 0.04, 0.3)))
    inp = bed.solid_fraction_inputs()
    phi, se = measure3d.window_solid_fraction_clusters(inp["centres"], inp["radii"], inp["cluster"],
                                                        np.zeros(3), np.array([0.04, 0.04, 0.3]),
                                                        inp["union_volume"], inp["volume"])
    assert math.isclose(phi, np.sum(bed.cluster_volume) / (0.04 * 0.04 * 0.3), rel_tol=1e-12) and se == 0.0


@pytest.mark.parametrize("group, container, key", [
    (Grains3D(5000, "sphere", radius=1e-3), Container3D("box", hi=(0.01, 0.01, 0.02)), "grains[0].count"),
    (Grains3D(10, "cube", radius=1e-3), Container3D("box", hi=(0.01, 0.01, 0.02)), "grains[0].shape"),
    (Grains3D(10, "prolate", semi_axes=(1e-3, 2e-3)), Container3D("box", hi=(0.01, 0.01, 0.02)),
     "grains[0].semi_axes"),
    (Grains3D(10, "sphere", radius={"distribution": "uniform", "min": 1e-3}), Container3D("box", hi=(0.1, 0.1, 0.1)),
     "grains[0].radius.max"),
    (Grains3D(10, "sphere", radius=-1.0), Container3D("box", hi=(0.1, 0.1, 0.1)), "grains[0].radius"),
    (Grains3D(10, "sphere", radius=1e-3), Container3D("cylinder", radius=0.0, height=0.1), "container.radius"),
    (Grains3D(10, "sphere", radius=1e-3), Container3D("cylinder", radius=1e-3, height=0.1), "container.radius"),
    (Grains3D(10, "sphere", radius=1e-3), Container3D("box", hi=(0.1, -0.1, 0.1)), "container.hi"),
    (Grains3D(10, "clump"), Container3D("box", hi=(0.1, 0.1, 0.1)), "grains[0].clump"),
])
def test_bad_input_one_line(group, container, key):
    with pytest.raises(WorkbenchError) as exc:
        build_bed3d([group], container, RHO, source="bed.yaml")
    msg = str(exc.value)
    assert msg.startswith(f"bed.yaml: {key} = ") and "\n" not in msg, msg
