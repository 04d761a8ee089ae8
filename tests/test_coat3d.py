"""The ICA coat in 3-D against independent statics: the load on a vertical chain's contacts, the
equilibrium of the grains above a cut through explicit sc, fcc and bcc crystals (three solid
fractions, one law), Hertz inverted by bisection; its scaling laws and limits; the 2-D numbers kept."""
from __future__ import annotations

import math

import numpy as np
import pytest

from workbench import physics

RHO, G, Y, NU = 2600.0, 9.81, 6.5e6, 0.25
Y_STAR = Y / (2.0 * (1.0 - NU ** 2))       # like materials, written out


def _hertz_overlap(force, r_eff, y_eff):
    """delta with 4/3 Y* sqrt(R*) delta^(3/2) = F, by bisection (the test's own inversion)."""
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if 4.0 / 3.0 * y_eff * math.sqrt(r_eff) * mid ** 1.5 < force else (lo, mid)
    return 0.5 * (lo + hi)


def test_vertical_chain_loads():
    """A chain of N = 10 spheres (r = 2.5 mm) on a floor: its k-th contact from the top carries k m g
    at depth 2 r k, the floor N m g at 2 r N (R* = r). The 3-D law with the chain's fabric (two
    vertical contacts a grain: Z = 2, n_z^2 = 1) and with an isotropic Z = 6 (both C = 2/3) gives
    the bisection's overlaps, and PHYSICS.md's column oracle."""
    r, n = 2.5e-3, 10
    m = RHO * 4.0 / 3.0 * math.pi * r ** 3
    assert math.isclose(m, 1.701696e-4, rel_tol=1e-6)
    for k in range(1, n):
        want = _hertz_overlap(k * m * G, 0.5 * r, Y_STAR)
        for z, nz2 in ((2.0, 1.0), (6.0, 1.0 / 3.0)):
            got = physics.column_overlap_3d(r, RHO, 2 * r * k, G, Y, NU, coordination=z, nz2=nz2)
            assert math.isclose(got, want, rel_tol=1e-12), (k, z, got, want)
    floor = physics.column_overlap_3d(r, RHO, 2 * r * n, G, Y, NU, coordination=2.0, nz2=1.0, wall=True)
    assert math.isclose(floor, _hertz_overlap(n * m * G, r, Y_STAR), rel_tol=1e-12)
    for k, ref in ((1, 4.70793e-6), (5, 1.37661e-5), (9, 2.03700e-5)):
        assert math.isclose(physics.column_overlap_3d(r, RHO, 2 * r * k, G, Y, NU), ref, rel_tol=1e-5)
    assert math.isclose(floor, 1.73442e-5, rel_tol=1e-5)


def _crystal(kind: str, r: float):
    """(layer sites per layer kind in a periodic cell (L_x, L_y), the cell, the layer spacing) of
    sc on (001), fcc on (111) (ABC) and bcc on (001) (AB), nearest neighbours 2 r apart; the
    cell 3 x 3 primitive cells so that every contact is its nearest image."""
    if kind == "sc":
        layers, cell, h = [np.array([[0.0, 0.0]])], np.array([2 * r, 2 * r]), 2 * r
    elif kind == "fcc":
        a = np.array([[0.0, 0.0], [r, r * math.sqrt(3)]])
        shift = np.array([r, r / math.sqrt(3)])
        layers, cell, h = [a, a + shift, a + 2 * shift], np.array([2 * r, 2 * r * math.sqrt(3)]), 2 * r * math.sqrt(2 / 3)
    else:
        side = 4 * r / math.sqrt(3)
        layers, cell, h = [np.array([[0.0, 0.0]]), np.array([[0.5 * side, 0.5 * side]])], np.array([side, side]), 0.5 * side
    reps = [np.array([i, j]) * cell for i in range(3) for j in range(3)]
    return [np.concatenate([lay + s for s in reps]) for lay in layers], 3 * cell, h


def _cut_statics(kind: str, r: float, layers_above: int):
    """Equilibrium of the grains above a horizontal cut of the crystal: their weight (per cell)
    against the contacts crossing the cut, all equally loaded by symmetry, F sum |n_z| = W.
    Returns (F, the depth phi rho g H = W / A gives, phi, Z of the loaded contacts, <n_z^2>)."""
    layers, cell, h = _crystal(kind, r)
    total = layers_above + 3
    pts = np.concatenate([np.column_stack([layers[k % len(layers)], np.full(len(layers[k % len(layers)]), k * h)])
                          for k in range(total)])
    level = np.round(pts[:, 2] / h).astype(int)
    d = pts[None] - pts[:, None]
    d[..., :2] -= cell * np.round(d[..., :2] / cell)
    dist = np.linalg.norm(d, axis=2)
    touch = np.abs(dist - 2 * r) < 1e-9 * r
    cut = total - layers_above
    above = level >= cut
    crossing = touch & above[:, None] & ~above[None, :]
    nz = np.abs(d[..., 2][crossing]) / (2 * r)
    assert np.allclose(nz, nz[0]), "the crossing contacts are alike"
    m = RHO * 4 / 3 * math.pi * r ** 3
    weight = np.sum(above) * m * G
    force = weight / np.sum(nz)
    per_layer = len(layers[0])
    area = float(np.prod(cell))
    phi = per_layer * 4 / 3 * math.pi * r ** 3 / (area * h)
    depth = weight / area / (phi * RHO * G)
    mid = int(np.flatnonzero(level == 1)[0])                  # a grain with neighbours above and below
    nzs = np.abs(d[mid][touch[mid], 2]) / (2 * r)
    loaded = nzs[nzs > 1e-12]
    return force, depth, phi, len(loaded), float(np.mean(loaded ** 2))


@pytest.mark.parametrize("kind, phi, z, nz2, c", [
    ("sc", math.pi / 6, 2, 1.0, 2 / 3),
    ("fcc", math.pi / (3 * math.sqrt(2)), 6, 2 / 3, 1 / 3),
    ("bcc", math.pi * math.sqrt(3) / 8, 8, 1 / 3, 1 / 2),
])
def test_crystal_statics(kind, phi, z, nz2, c):
    """Three crystals, three solid fractions: the force on a contact crossing the cut, from the
    weight above it, is C pi r^2 rho g H with C = 4 / (3 Z <n_z^2>) of the loaded contacts (phi
    cancels), and the 3-D overlap is that force's Hertz overlap."""
    r, k = 1.5e-3, 7
    force, depth, got_phi, got_z, got_nz2 = _cut_statics(kind, r, k)
    assert math.isclose(got_phi, phi, rel_tol=1e-12) and got_z == z and math.isclose(got_nz2, nz2, rel_tol=1e-12)
    assert math.isclose(physics.column_coefficient_3d(z, nz2), c, rel_tol=1e-14)
    assert math.isclose(force, c * math.pi * r ** 2 * RHO * G * depth, rel_tol=1e-12)
    got = physics.column_overlap_3d(r, RHO, depth, G, Y, NU, coordination=z, nz2=nz2)
    assert math.isclose(got, _hertz_overlap(force, 0.5 * r, Y_STAR), rel_tol=1e-12)


def test_scaling_laws():
    """delta / r = (sqrt(2) pi rho g H / (Z <n_z^2> Y*))^(2/3): independent of r at fixed H (not at
    fixed H / r, where it grows as r^(2/3)); as H^(2/3), Y*^(-2/3), (Z <n_z^2>)^(-2/3); a like
    wall 2^(-1/3) of the grain pair's, a rigid wall (Y* = Y / (1 - nu^2)) 1/2 of it."""
    f = lambda r, h, **kw: physics.column_overlap_3d(r, RHO, h, G, Y, NU, **kw) / r   # noqa: E731
    base = f(1e-3, 0.1)
    assert math.isclose(base, (math.sqrt(2) * math.pi * RHO * G * 0.1 / (2 * Y_STAR)) ** (2 / 3), rel_tol=1e-12)
    for r in (1e-5, 1e-4, 1e-2, 1.0):
        assert math.isclose(f(r, 0.1), base, rel_tol=1e-12)
        assert math.isclose(f(r, 100 * r), f(1e-3, 0.1) * (r / 1e-3) ** (2 / 3), rel_tol=1e-12)
    assert math.isclose(f(1e-3, 0.8), base * 8 ** (2 / 3), rel_tol=1e-12)
    assert math.isclose(physics.column_overlap_3d(1e-3, RHO, 0.1, G, 8 * Y, NU) / 1e-3, base / 4, rel_tol=1e-12)
    assert math.isclose(f(1e-3, 0.1, coordination=12.0, nz2=2 / 3), base / 4 ** (2 / 3), rel_tol=1e-12)
    assert math.isclose(f(1e-3, 0.1, wall=True), base * 2 ** (-1 / 3), rel_tol=1e-12)
    rigid = f(1e-3, 0.1, wall=True, wall_young=1e30, wall_poisson=0.3)
    assert math.isclose(rigid, base / 2, rel_tol=1e-9)


def test_limits_and_the_two_dimensional_numbers():
    """No depth, no overlap; the 3-D default (Z = 6, isotropic) is the 2-D coat, whose numbers stay
    PHYSICS.md's (delta / r 6.44e-6 / 2.99e-5 / 1.39e-4 at D = 0.01 / 0.1 / 1 m, glass); the coat is
    coat_factor delta / r times each radius; a coordination or fabric outside its range is refused."""
    assert physics.column_overlap_3d(1e-3, RHO, 0.0, G, Y, NU) == 0.0
    for depth, ref in ((0.01, 6.44e-6), (0.1, 2.99e-5), (1.0, 1.39e-4)):
        two = physics.column_overlap(1.0, 2600.0, depth, 9.81, 6.5e10, 0.25)
        assert math.isclose(two, ref, rel_tol=5e-3)
        assert physics.column_overlap_3d(1.0, 2600.0, depth, 9.81, 6.5e10, 0.25) == two
    radii = np.array([0.8e-3, 2.5e-3, 4e-3])
    coat = physics.coat_thickness_3d(radii, 3.0, RHO, 0.1, G, Y, NU)
    np.testing.assert_array_equal(coat, physics.coat_thickness(radii, 3.0, RHO, 0.1, G, Y, NU))
    np.testing.assert_allclose(coat / radii, 3.0 * physics.column_overlap_3d(1.0, RHO, 0.1, G, Y, NU), rtol=1e-14)
    loose = physics.coat_thickness_3d(radii, 3.0, RHO, 0.1, G, Y, NU, coordination=4.0)
    np.testing.assert_allclose(loose / coat, 1.5 ** (2 / 3), rtol=1e-12)
    for kw in ({"coordination": 0.0}, {"coordination": math.inf}, {"nz2": 0.0}, {"nz2": 1.5}):
        with pytest.raises(ValueError, match="coordination|nz2"):
            physics.column_overlap_3d(1e-3, RHO, 0.1, G, Y, NU, **kw)
