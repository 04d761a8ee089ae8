"""3-D structure measures against oracles: closed-form sphere-box volumes, Monte Carlo, the three
cubic lattices' solid fractions, coordinations and Steinhardt invariants, spherical designs."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from workbench import measure3d as m

V1 = 4.0 / 3.0 * math.pi


def _rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def _lattice(kind: str, cells: int, a: float = 1.0):
    """Centres of `cells`^3 cubic cells of side a, the touching radius, and the period."""
    basis = {"sc": [[0, 0, 0]], "bcc": [[0, 0, 0], [0.5, 0.5, 0.5]],
             "fcc": [[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]]}[kind]
    nn = {"sc": 1.0, "bcc": math.sqrt(3) / 2, "fcc": 1 / math.sqrt(2)}[kind] * a
    grid = np.array(list(itertools.product(range(cells), repeat=3)), dtype=float)
    pts = (grid[:, None, :] + np.array(basis)[None]).reshape(-1, 3) * a
    return pts, 0.5 * nn, np.full(3, cells * a)


# ------------------------------------------------------------------ sphere-box volume
@pytest.mark.parametrize("lo, hi, exact", [
    ((-2, -2, -2), (2, 2, 2), V1),                 # inside
    ((0, -2, -2), (2, 2, 2), V1 / 2),              # a half
    ((0, 0, -2), (2, 2, 2), V1 / 4),               # a quarter
    ((0, 0, 0), (2, 2, 2), V1 / 8),                # an eighth at a corner
    ((-2, -2, 0.7), (2, 2, 2), math.pi * 0.3 ** 2 * (3 - 0.3) / 3),    # a cap h = 0.3
    ((-2, -2, -0.6), (2, 2, 2), math.pi * 1.6 ** 2 * (3 - 1.6) / 3),   # a cap h = 1.6
    ((-2, -2, 1.0), (2, 2, 2), 0.0),               # touching from outside
    ((0, 0, -2), (0.5, 2, 2), None),               # a wedge quarter minus a slab: checked below
])
def test_sphere_box_volume_closed_forms(lo, hi, exact):
    if exact is None:   # x in [0, 0.5], y > 0: the quarter minus x > 0.5, y > 0 (half the cap x > 0.5)
        exact = V1 / 4 - 0.5 * math.pi * 0.5 ** 2 * (3 - 0.5) / 3
    c = np.array([[0.3, -0.2, 0.1]])
    shift = c[0]
    got = m.sphere_box_volume(c, [1.0], np.array(lo) + shift, np.array(hi) + shift)[0]
    assert got == pytest.approx(exact, rel=1e-12, abs=1e-14), f"expected {exact} to 1e-12 relative"


def test_sphere_box_volume_is_scale_and_translation_exact_and_additive():
    """A box cut in two along each axis: the eight parts sum to the sphere (to 1e-12)."""
    r, c = 0.37e-3, np.array([1.1e-3, -0.4e-3, 2.0e-3])
    cut = c + np.array([0.13e-3, -0.21e-3, 0.3e-3])
    lo, hi = c - 1e-3, c + 1e-3
    total = 0.0
    for k in itertools.product((0, 1), repeat=3):
        blo = np.where(np.array(k) == 0, lo, cut)
        bhi = np.where(np.array(k) == 0, cut, hi)
        total += m.sphere_box_volume([c], [r], blo, bhi)[0]
    assert total == pytest.approx(V1 * r ** 3, rel=1e-12)


def test_sphere_box_volume_is_additive_for_random_cuts():
    """200 spheres each cut by a random box and that box cut again at a random point: the eight
    parts (each with its own breakpoints) sum to the whole to 1e-12 of the sphere."""
    rng = np.random.default_rng(11)
    c = rng.uniform(-1, 1, (200, 3))
    r = rng.uniform(0.2, 1.5, 200)
    lo, hi = np.array([-1.0, -0.7, -0.9]), np.array([0.8, 1.1, 0.6])
    cut = rng.uniform(lo, hi)
    whole = m.sphere_box_volume(c, r, lo, hi)
    parts = sum(m.sphere_box_volume(c, r, np.where(np.array(k) == 0, lo, cut), np.where(np.array(k) == 0, cut, hi))
                for k in itertools.product((0, 1), repeat=3))
    assert np.all(np.abs(parts - whole) <= 1e-12 * V1 * r ** 3)
    assert np.all(whole <= V1 * r ** 3 * (1 + 1e-14)) and np.any(whole < 0.5 * V1 * r ** 3)


def test_sphere_box_volume_against_monte_carlo():
    """A box cutting the sphere on five faces: within 4 standard errors of 4 million uniform draws."""
    lo, hi = np.array([-0.3, 0.2, -0.5]), np.array([0.6, 1.5, 0.4])
    exact = m.sphere_box_volume([[0, 0, 0]], [1.0], lo, hi)[0]
    rng = np.random.default_rng(7)
    hits, n = 0, 0
    for _ in range(4):
        p = rng.uniform(lo, hi, (1_000_000, 3))
        hits += int(np.count_nonzero(np.einsum("ij,ij->i", p, p) < 1.0))
        n += len(p)
    frac = hits / n
    box = float(np.prod(hi - lo))
    se = box * math.sqrt(frac * (1 - frac) / n)
    assert abs(box * frac - exact) < 4 * se, (exact, box * frac, se)


def test_circle_rectangle_area_closed_form():
    """A circular segment rho^2 acos(d / rho) - d sqrt(rho^2 - d^2), and a disk corner's quarter."""
    rho, d = 0.3, 0.2
    seg = rho ** 2 * math.acos(d / rho) - d * math.sqrt(rho ** 2 - d ** 2)
    assert m.circle_rectangle_area(-0.3, 0.6, 0.2, 1.5, rho) == pytest.approx(seg, rel=1e-14)
    assert m.circle_rectangle_area(0.0, 5.0, 0.0, 5.0, 2.0) == pytest.approx(math.pi, rel=1e-14)
    assert m.circle_rectangle_area(-0.1, 0.1, -0.1, 0.1, 2.0) == pytest.approx(0.04, rel=1e-14)


# ------------------------------------------------------------------ lattices
LATTICES = {   # solid fraction, coordination, Steinhardt cutoff (a), Q4, Q6 (Steinhardt et al. 1983, Table I)
    "sc": (math.pi / 6, 6, 1.2, 0.7638, 0.3536),
    "bcc": (math.pi * math.sqrt(3) / 8, 8, 1.2, 0.0364, 0.5106),   # 14 bonds: both shells (a sqrt 3 / 2, a)
    "fcc": (math.pi / (3 * math.sqrt(2)), 12, 0.85, 0.1909, 0.5745),
}


@pytest.mark.parametrize("kind", sorted(LATTICES))
def test_lattice_solid_fraction_coordination_and_bond_order(kind):
    phi, z, cut, q4, q6 = LATTICES[kind]
    pts, r, period = _lattice(kind, 4)
    radii = np.full(len(pts), r)
    assert m.window_solid_fraction(pts, radii, np.zeros(3), period, period) == pytest.approx(phi, rel=1e-12)
    lo = np.array([0.37, 0.11, 0.73])   # two cells at an arbitrary offset: every face cuts spheres
    assert m.window_solid_fraction(pts, radii, lo, lo + 2.0, period) == pytest.approx(phi, rel=1e-12)
    pairs = m.grain_contacts(pts, radii, period=period)
    co = m.coordination(len(pts), pairs)
    assert co["z"] == z and co["z_mechanical"] == z and co["rattlers"] == 0
    st = m.steinhardt(pts, cutoff=cut, period=period)
    assert st["Q4"] == pytest.approx(q4, abs=1e-3) and st["Q6"] == pytest.approx(q6, abs=1e-3)
    for l, q in ((4, q4), (6, q6)):   # every particle sees the same shell
        assert np.allclose(st[f"q{l}"], st[f"Q{l}"], atol=1e-12) and np.allclose(st[f"qbar{l}"], st[f"Q{l}"],
                                                                                   atol=1e-12)


def test_steinhardt_is_rotation_invariant_and_nearest_twelve_is_the_fcc_shell():
    pts, r, period = _lattice("fcc", 3)
    st = m.steinhardt(pts, nearest=12, period=period)
    assert st["Q6"] == pytest.approx(0.5745, abs=1e-3) and np.all(st["neighbours"] == 12)
    d = m.minimum_image(pts - pts[0], period)
    dist = np.linalg.norm(d, axis=1)
    shell = d[(dist > 0) & (dist < 0.8)]
    assert len(shell) == 12
    cluster = np.concatenate([[[0.0, 0.0, 0.0]], shell @ _rotation(3).T])
    got = m.steinhardt(cluster, cutoff=0.8)
    assert got["q6"][0] == pytest.approx(0.5745, abs=1e-3) and got["q4"][0] == pytest.approx(0.1909, abs=1e-3)


def test_spherical_harmonics_addition_theorem_and_closed_forms():
    """sum_m Y_lm(u) Y_lm(v)* = (2l + 1)/(4 pi) P_l(u . v); Y_1^0, Y_1^1, Y_2^2 in closed form."""
    rng = np.random.default_rng(1)
    u, v = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    cos = np.einsum("ij,ij->i", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
    for l in range(9):
        yu, yv = m.spherical_harmonics(l, u), m.spherical_harmonics(l, v)
        s = (yu[:, 0] * np.conj(yv[:, 0])).real + 2 * np.sum((yu[:, 1:] * np.conj(yv[:, 1:])).real, axis=1)
        pl = np.polynomial.legendre.legval(cos, np.eye(l + 1)[l])
        assert np.allclose(s, (2 * l + 1) / (4 * math.pi) * pl, atol=1e-12)
    theta, phi = np.arccos(u[:, 2] / np.linalg.norm(u, axis=1)), np.arctan2(u[:, 1], u[:, 0])
    y1, y2 = m.spherical_harmonics(1, u), m.spherical_harmonics(2, u)
    assert np.allclose(y1[:, 0], math.sqrt(3 / (4 * math.pi)) * np.cos(theta), atol=1e-14)
    assert np.allclose(y1[:, 1], -0.5 * math.sqrt(3 / (2 * math.pi)) * np.sin(theta) * np.exp(1j * phi), atol=1e-14)
    assert np.allclose(y2[:, 2], 0.25 * math.sqrt(15 / (2 * math.pi)) * np.sin(theta) ** 2 * np.exp(2j * phi),
                       atol=1e-14)


# ------------------------------------------------------------------ neighbours, rattlers, g(r)
def test_pairs_within_matches_brute_force_with_periodic_axes():
    rng = np.random.default_rng(4)
    period = np.array([3.0, 0.0, 2.5])
    pts = rng.uniform(0, 1, (400, 3)) * [3.0, 2.0, 2.5]
    cut = 0.31
    i, j = m.pairs_within(pts, cut, period)
    d = m.minimum_image(pts[None] - pts[:, None], period)
    bi, bj = np.nonzero(np.triu(np.linalg.norm(d, axis=2) < cut, 1))
    assert set(zip(i.tolist(), j.tolist())) == set(zip(bi.tolist(), bj.tolist())) and len(i) == len(bi)


def test_rattlers_are_removed_iteratively_and_walls_count():
    k5 = [(a, b) for a in range(5) for b in range(a + 1, 5)]          # each of 0..4 has 4 contacts
    pairs = np.array(k5 + [(5, 0), (5, 1), (5, 2), (6, 5), (6, 0), (6, 1), (6, 3)])
    # 5 has 4 contacts (0, 1, 2, 6) but 6 has 4 (5, 0, 1, 3): both held; drop (6, 3): 6 falls, then 5
    assert not np.any(m.rattlers(7, pairs))
    cascade = pairs[:-1]
    assert m.rattlers(7, cascade).tolist() == [False] * 5 + [True, True]
    co = m.coordination(7, cascade)
    assert co["rattlers"] == 2 and co["z_mechanical"] == pytest.approx(4.0) and co["z"] == pytest.approx(2 * 16 / 7)
    walled = np.concatenate([cascade, [(6, -1)]])                      # a wall holds 6, and so 5
    assert not np.any(m.rattlers(7, walled))


def test_a_loose_sphere_in_a_cubic_cage_is_a_rattler():
    pts, r, period = _lattice("sc", 3)
    centres = np.concatenate([pts, [[0.5, 0.5, 0.5]]])
    radii = np.concatenate([np.full(len(pts), r), [0.3]])   # the cage's hole fits 0.366
    co = m.coordination(len(centres), m.grain_contacts(centres, radii, period=period))
    assert co["rattlers"] == 1 and co["z_mechanical"] == 6 and co["z"] == pytest.approx(6 * 27 / 28)


def test_grain_contacts_count_a_cluster_pair_once():
    centres = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], dtype=float)
    pairs = m.grain_contacts(centres, np.full(4, 0.5), cluster=[0, 0, 1, 1])
    assert pairs.tolist() == [[0, 1]]


def test_rdf_counts_the_fcc_shell_and_is_one_for_an_ideal_gas():
    pts, r, period = _lattice("fcc", 4)
    g = m.radial_distribution(pts, np.zeros(3), period, r_max=0.8, dr=0.05, period=period)
    first = np.searchsorted(g["edges_m"], 1 / math.sqrt(2)) - 1
    assert g["counts"][first] == 12 * len(pts) and g["counts"].sum() == 12 * len(pts)
    shell = 4 / 3 * math.pi * (g["edges_m"][first + 1] ** 3 - g["edges_m"][first] ** 3)
    assert g["g"][first] == pytest.approx(12 / (g["number_density_m3"] * shell), rel=1e-12)
    rng = np.random.default_rng(5)
    n, box = 4000, 10.0
    gas = rng.uniform(0, box, (n, 3))
    g = m.radial_distribution(gas, np.zeros(3), np.full(3, box), r_max=2.0, dr=0.5, period=np.full(3, box))
    expect = n * (n - 1) / box ** 3 * 4 / 3 * math.pi * np.diff(g["edges_m"] ** 3)
    assert np.all(np.abs(g["counts"] - expect) < 5 * np.sqrt(2 * expect)), (g["counts"], expect)


# ------------------------------------------------------------------ fabric and nematic order
def _icosahedron() -> np.ndarray:
    t = (1 + math.sqrt(5)) / 2
    v = [(0, s1, s2 * t) for s1 in (-1, 1) for s2 in (-1, 1)]
    v = [p[k:] + p[:k] for p in v for k in range(3)]
    v = np.array(v, dtype=float)
    return v / np.linalg.norm(v, axis=1)[:, None]


def test_fabric_recovers_the_density_deviator_on_a_spherical_design():
    """The icosahedron's 12 vertices average every polynomial of degree <= 5 exactly over the sphere,
    so normals weighted by 1 + a_ij n_i n_j give F = I/3 + 2a/15: the deviator comes back exactly."""
    n = _icosahedron() @ _rotation(2).T
    assert np.allclose(m.fabric_tensor(n)["tensor"], np.eye(3) / 3, atol=1e-14)
    a = np.array([[0.4, 0.1, -0.2], [0.1, -0.1, 0.05], [-0.2, 0.05, -0.3]])
    w = 1 + np.einsum("ki,ij,kj->k", n, a, n)
    f = m.fabric_tensor(n, w)
    assert np.allclose(f["deviator"], a, atol=1e-13)
    assert f["anisotropy"] == pytest.approx(math.sqrt(1.5 * np.sum(a * a)), rel=1e-12)
    one = m.fabric_tensor(np.tile([[0, 0, 2.0]], (5, 1)))
    assert one["anisotropy"] == pytest.approx(7.5) and np.allclose(np.abs(one["directions"][:, 0]), [0, 0, 1])


def test_fabric_of_lattice_contacts_is_isotropic():
    pts, r, period = _lattice("fcc", 3)
    i, j = m.pairs_within(pts, 2 * r * 1.01, period)
    f = m.fabric_tensor(m.minimum_image(pts[j] - pts[i], period))
    assert f["anisotropy"] == pytest.approx(0.0, abs=1e-12)


def test_nematic_order_aligned_cone_and_isotropic():
    rot = _rotation(6)
    axis = rot[:, 0]
    aligned = np.outer(np.where(np.arange(20) % 2, 1.0, -1.0), axis)   # head-tail flips do not matter
    got = m.nematic_order(aligned)
    assert got["P2"] == pytest.approx(1.0, abs=1e-12) and abs(got["director"] @ axis) == pytest.approx(1.0)
    theta = 0.6
    az = 2 * math.pi * np.arange(8) / 8                      # 8 equal azimuths: the cone's Q exactly
    cone = np.stack([np.sin(theta) * np.cos(az), np.sin(theta) * np.sin(az), np.full(8, np.cos(theta))], 1)
    got = m.nematic_order(cone @ rot.T)
    assert got["P2"] == pytest.approx(1.5 * math.cos(theta) ** 2 - 0.5, abs=1e-12)
    assert abs(got["director"] @ rot[:, 2]) == pytest.approx(1.0, abs=1e-12)
    n = 20000
    iso = np.random.default_rng(8).normal(size=(n, 3))
    p2 = m.nematic_order(iso)["P2"]
    # E |Q|_F^2 = (3/5 + 6 * 3/20) / N = 1.5 / N and P2 <= |Q|_F: 4 sqrt(1.5 / N) is 16 times the mean square
    assert 0 < p2 < 4 * math.sqrt(1.5 / n), p2


# ------------------------------------------------------------------ unions clipped to a box
def test_union_box_volume_of_a_cut_sphere_and_of_two_overlapping_spheres():
    lo, hi = np.array([-0.3, 0.2, -0.5]), np.array([0.6, 1.5, 0.4])
    exact = m.sphere_box_volume([[0, 0, 0]], [1.0], lo, hi)[0]
    v, se = m.union_box_volume([[0, 0, 0]], [1.0], lo, hi)
    assert 0 < se < 5e-3 * exact and abs(v - exact) < 4 * se, (v, exact, se)
    r1, r2, d = 1.0, 0.7, 1.2
    lens = math.pi * (r1 + r2 - d) ** 2 * (d * d + 2 * d * r2 - 3 * r2 * r2 + 2 * d * r1 + 6 * r1 * r2
                                           - 3 * r1 * r1) / (12 * d)
    union = V1 * (r1 ** 3 + r2 ** 3) - lens
    v, se = m.union_box_volume([[0, 0, 0], [d, 0, 0]], [r1, r2], [-2, -2, -2], [3, 2, 2])
    assert 0 < se < 1e-3 * union and abs(v - union) < 4 * se, (v, union, se)
    far, far_se = m.union_box_volume([[10, 0, 0]], [1.0], lo, hi)
    assert far == far_se == 0.0


def test_cluster_window_fraction_of_a_dimer_lattice_is_the_grain_volume_per_cell():
    """Dimers on a cubic lattice (spacing 1) beyond a window of 3 x 3 x 3 whole cells at an
    arbitrary offset: phi = V / 1 exactly, within 4 standard errors; the counted volume scales it."""
    from workbench.shapes3d import chain_moments
    r, sep = 0.3, 0.3
    u = _rotation(9)[:, 0]
    cells = np.array(list(itertools.product(range(6), repeat=3)), dtype=float)
    centres = np.concatenate([cells + 0.5 * sep * u, cells - 0.5 * sep * u])
    cluster = np.concatenate([np.arange(len(cells))] * 2)
    v = chain_moments([0.0, sep], [r, r]).volume
    lo = np.array([1.37, 1.11, 1.73])
    union = np.full(len(cells), v)
    phi, se = m.window_solid_fraction_clusters(centres, np.full(len(centres), r), cluster, lo, lo + 3.0, union)
    assert 0 < se < 2e-3 * phi and abs(phi - v) < 4 * se, (phi, v, se)
    phi2, se2 = m.window_solid_fraction_clusters(centres, np.full(len(centres), r), cluster, lo, lo + 3.0,
                                                 union, volume=1.1 * union)
    assert phi2 == pytest.approx(1.1 * phi, rel=1e-12) and se2 == pytest.approx(1.1 * se, rel=1e-9)


def test_a_cutoff_beyond_half_the_period_is_refused_with_that_half():
    with pytest.raises(ValueError, match=r"cutoff 0.6 m exceeds half the shortest period, 0.5 m"):
        m.pairs_within(np.zeros((3, 3)), 0.6, [1.0, 0.0, 2.0])


def test_nearest_bonds_match_brute_force_and_a_bounded_rdf_counts_whole_shells():
    rng = np.random.default_rng(12)
    pts = rng.uniform(0, 1, (300, 3))
    a, b, vec = m.bonds(pts, nearest=12)
    dist = np.linalg.norm(pts[None] - pts[:, None], axis=2) + np.eye(300) * 9
    brute = np.argsort(dist, axis=1)[:, :12]
    assert all(set(b[a == i].tolist()) == set(brute[i].tolist()) for i in range(300))
    assert np.allclose(vec, pts[b] - pts[a])
    lattice, r, _ = _lattice("fcc", 5)          # not periodic: references lie r_max inside the box
    g = m.radial_distribution(lattice, np.zeros(3) - 0.25, np.full(3, 4.75), r_max=0.8, dr=0.1)
    assert g["n_reference"] > 0 and g["counts"].sum() == 12 * g["n_reference"]


def test_union_box_volume_in_slabs_of_rows_is_still_the_union(monkeypatch):
    """Batches of a few grid rows (as a big window takes them) keep every line's union whole."""
    monkeypatch.setattr(m, "_LINE_BATCH", 50)
    r1, r2, d = 1.0, 0.7, 1.2
    lens = math.pi * (r1 + r2 - d) ** 2 * (d * d + 2 * d * r2 - 3 * r2 * r2 + 2 * d * r1 + 6 * r1 * r2
                                           - 3 * r1 * r1) / (12 * d)
    union = V1 * (r1 ** 3 + r2 ** 3) - lens
    centres = np.array([[0, 0, 0], [0, d, 0]]) @ _rotation(5).T     # across the rows
    v, se = m.union_box_volume(centres, [r1, r2], [-3, -3, -3], [3, 3, 3])
    assert 0 < se < 1e-3 * union and abs(v - union) < 4 * se, (v, union, se)


def test_a_window_of_five_sphere_grains_at_the_default_lines_agrees_with_twice_as_many():
    """Randomly oriented 5-sphere chains (spheroid-like radii) across a window: at the default
    GRAIN_WINDOW_LINES the clusters' solid fraction has a standard error below 2e-4 of phi and
    agrees with the estimate at 16 lines within 4 of their combined standard errors."""
    rng = np.random.default_rng(4)
    n, k = 150, 5
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    centre = rng.uniform(0.0, 6.0, (n, 3))
    t = np.linspace(-0.6, 0.6, k)
    centres = (centre[:, None, :] + t[None, :, None] * axis[:, None, :]).reshape(-1, 3)
    radii = np.tile(0.5 - 0.3 * np.abs(t), n)
    cluster = np.repeat(np.arange(n), k)
    from workbench.shapes3d import chain_moments
    union = np.full(n, chain_moments(t, radii[:k]).volume)          # exact: spheres on one line
    lo, hi = np.array([0.7, 0.4, 1.1]), np.array([5.3, 5.6, 4.9])
    phi, se = m.window_solid_fraction_clusters(centres, radii, cluster, lo, hi, union)
    fine, fine_se = m.window_solid_fraction_clusters(centres, radii, cluster, lo, hi, union, lines_per_radius=16)
    assert m.GRAIN_WINDOW_LINES == 8 and 0 < se < 2e-4 * phi, (phi, se)
    assert abs(phi - fine) < 4 * math.hypot(se, fine_se), (phi, fine, se, fine_se)
