"""Target-model ellipses: neighbouring target outlines overlap where only their inscribed elements
touch. The run's phi and the profiles sum every grain's clipped area (the paper's alpha = sum A / A_s),
which counts those overlaps twice; the union of the outlines, each overlap counted once, is given
beside them (phi_union) and never exceeds 1.

Oracle: the exact union area of two convex polygons clipped to a rectangle, by Sutherland-Hodgman
clipping (each convex polygon against the rectangle and against the other) and the shoelace
formula: |P1 & S| + |P2 & S| - |P1 & P2 & S|, independent of the Green's-theorem integrals of
workbench.measure.
"""
from __future__ import annotations

import math

import numpy as np

from tests.test_analysis import box, ellipse_arrays
from workbench import analysis as A
from workbench import shapes
from workbench.measure import GrainOutlines, areas_in_rectangles


def _clip(poly: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """poly clipped to the half-plane left of the directed line a -> b (Sutherland-Hodgman)."""
    if len(poly) == 0:
        return poly
    e = b - a
    side = e[0] * (poly[:, 1] - a[1]) - e[1] * (poly[:, 0] - a[0])
    out = []
    for k in range(len(poly)):
        p, q, sp, sq = poly[k], poly[(k + 1) % len(poly)], side[k], side[(k + 1) % len(poly)]
        if sp >= 0:
            out.append(p)
        if (sp >= 0) != (sq >= 0):
            out.append(p + (q - p) * (sp / (sp - sq)))
    return np.array(out).reshape(-1, 2)


def _clip_convex(poly: np.ndarray, by: np.ndarray) -> np.ndarray:
    """poly & by, `by` convex and counter-clockwise."""
    for k in range(len(by)):
        poly = _clip(poly, by[k], by[(k + 1) % len(by)])
    return poly


def _area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _rect(x0, y0, x1, y1) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def _union_in_rect(p1, p2, rect) -> float:
    s1, s2 = _clip_convex(p1, rect), _clip_convex(p2, rect)
    return _area(s1) + _area(s2) - _area(_clip_convex(s1, p2))


A_AX, B_AX, ELEMENTS = 6e-3, 2e-3, 5


def _world(poly, pos, angle):
    c, s = math.cos(angle), math.sin(angle)
    return poly @ np.array([[c, s], [-s, c]]) + pos


def _touching_pair():
    """Two parallel target ellipses, one above the other and offset by half an element pitch,
    their elements just touching: their target outlines overlap (the outline bulges beyond the
    inscribed elements between them)."""
    s = shapes.make_ellipse(A_AX, B_AX, ELEMENTS, 2600.0, "spheres", "target")
    x, r = s.offsets, s.radii
    dx = 0.5 * (x[1] - x[0])
    gap = (x[None, :] + dx) - x[:, None]
    dy = float(np.max(np.sqrt(np.clip((r[:, None] + r[None, :]) ** 2 - gap ** 2, 0.0, None))))
    assert 2 * B_AX - dy > 1e-4, "the outlines reach beyond the elements: a real overlap"
    pos = np.array([[A_AX + 1e-3, 2 * B_AX], [A_AX + 1e-3 + dx, 2 * B_AX + dy]])
    return s, pos, dx


def test_strips_give_the_summed_areas_and_the_union_beside_them():
    s, pos, dx = _touching_pair()
    arrays = ellipse_arrays(pos, np.zeros(2), A_AX, B_AX, ELEMENTS, "target")
    arrays["walls"] = np.asarray(box(0.0, 4 * A_AX, 0.0, 6 * B_AX), dtype=float)
    arrays["container"] = np.array([4 * A_AX, 6 * B_AX])
    p = A.packing_from_arrays(arrays)
    poly = p.outlines.polygons[p.outlines.index[0]] * p.outlines.scale[0]
    p1, p2 = _world(poly, pos[0], 0.0), _world(poly, pos[1], 0.0)
    lens = _area(_clip_convex(p1, p2))
    assert lens > 1e-8, "the target outlines overlap"
    y0, y1 = pos[0, 1] - B_AX, pos[1, 1] + B_AX
    bin_ = 0.5e-3
    walls = A.wall_profiles(p, (y0, y1), bin_size=bin_, reach=2 * A_AX)
    left = walls["left"]
    edges = left["distance_edges_m"] + left["x_m"]
    want = np.array([_union_in_rect(p1, p2, _rect(edges[k], y0, edges[k + 1], y1)) for k in range(len(edges) - 1)])
    want /= np.diff(edges) * (y1 - y0)
    summed = np.array([_area(_clip_convex(p1, _rect(edges[k], y0, edges[k + 1], y1))) +
                       _area(_clip_convex(p2, _rect(edges[k], y0, edges[k + 1], y1)))
                       for k in range(len(edges) - 1)]) / (np.diff(edges) * (y1 - y0))
    assert np.max(summed - want) > 1e-3, "some strip holds the overlap: the sum counts it twice"
    np.testing.assert_allclose(left["phi_union"], want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(left["phi"], summed, rtol=0, atol=1e-12)
    assert np.all(left["phi_union"] <= 1.0 + 1e-12)
    # the window: the union's area over the window's, and the height profile's bins tile it
    x0, x1 = pos[0, 0] - 0.5 * A_AX, pos[1, 0] + 0.5 * A_AX
    win = A.window_fraction(p, (x0, y0, x1 - x0, y1 - y0), bin_size=B_AX)
    area = (x1 - x0) * (y1 - y0)
    assert abs(win["phi_union"] - _union_in_rect(p1, p2, _rect(x0, y0, x1, y1)) / area) < 1e-12
    r = _rect(x0, y0, x1, y1)
    assert abs(win["phi"] - (_area(_clip_convex(p1, r)) + _area(_clip_convex(p2, r))) / area) < 1e-12


def test_strip_packed_full_reads_one():
    """A rectangle inside the overlap of two target outlines is solid once: phi = 1, not 2."""
    phi = np.linspace(0.0, 2.0 * np.pi, 256, endpoint=False)
    a, b = 3.0, 1.0
    unit = shapes.outline_polygon("ellipse", a, b, np.zeros(1), np.ones(1), math.pi * a * b, "target")
    assert len(unit) == len(phi)
    scale = 1e-3
    outlines = GrainOutlines([unit], np.zeros(2, dtype=np.int64), np.full(2, scale), np.full(2, math.pi * a * b * scale ** 2))
    position = np.array([[0.0, 0.0], [1.0e-3, 0.2e-3]])
    angle = np.array([0.1, -0.2])
    rect = [[0.2e-3, -0.1e-3, 0.8e-3, 0.3e-3]]
    inside = areas_in_rectangles(outlines, position, angle, rect, once=True)[0] / (0.6e-3 * 0.4e-3)
    assert abs(inside - 1.0) < 1e-12
    # and one rectangle about both grains reads their union exactly
    p1 = _world(unit * scale, position[0], angle[0])
    p2 = _world(unit * scale, position[1], angle[1])
    big = [-4e-3, -2e-3, 5e-3, 2e-3]
    got = areas_in_rectangles(outlines, position, angle, [big], once=True)[0]
    assert abs(got - _union_in_rect(p1, p2, _rect(*big))) < 1e-12 * abs(got)
    assert got < 2 * math.pi * a * b * scale ** 2 - 1e-7


def test_disks_and_masses_keep_their_own_areas():
    """Disks overlap only by their contacts' overlap (the deformation the contact law stands for):
    each counts its whole area. The mass above a level (the column load) counts every grain's
    own area, target ellipses included."""
    circle = shapes.outline_polygon("disk", 1.0, 1.0, np.zeros(1), np.ones(1), math.pi, "target")
    r = 1e-3
    outlines = GrainOutlines([circle], np.zeros(2, dtype=np.int64), np.full(2, r), np.full(2, math.pi * r * r))
    position = np.array([[0.0, 0.0], [1.9e-3, 0.0]])   # overlapping by 0.1 r
    got = areas_in_rectangles(outlines, position, np.zeros(2), [[-2e-3, -2e-3, 4e-3, 2e-3]], once=True)[0]
    assert abs(got - 2 * math.pi * r * r) < 1e-15
    s, pos, dx = _touching_pair()
    arrays = ellipse_arrays(pos, np.zeros(2), A_AX, B_AX, ELEMENTS, "target")
    arrays["walls"] = np.asarray(box(0.0, 4 * A_AX, 0.0, 6 * B_AX), dtype=float)
    p = A.packing_from_arrays(arrays)
    above, width = A.mass_above(p, np.array([0.0]))
    assert abs(above[0] * width - 2 * math.pi * A_AX * B_AX) < 1e-9 * 2 * math.pi * A_AX * B_AX


def test_many_overlapping_outlines_read_their_union():
    """Forty target ellipses thrown at random, overlapping two and three deep: each rectangle reads
    the union of the outlines, against a raster of the same polygons (cell h: its error is about
    the clipped perimeter times h / 4 at most, here under 4e-3 of the area)."""
    from matplotlib.path import Path
    rng = np.random.default_rng(1)
    a, b, n = 3.0, 1.0, 40
    unit = shapes.outline_polygon("ellipse", a, b, np.zeros(1), np.ones(1), math.pi * a * b, "target")
    scale = rng.uniform(0.8, 1.2, n)
    outlines = GrainOutlines([unit], np.zeros(n, dtype=np.int64), scale, math.pi * a * b * scale ** 2)
    pos, ang = rng.uniform(0.0, 12.0, (n, 2)), rng.uniform(0.0, np.pi, n)
    rects = np.array([[2.0, 2.0, 9.0, 9.0], [0.0, 0.0, 12.0, 3.0], [5.0, -3.0, 6.0, 15.0]])
    got = areas_in_rectangles(outlines, pos, ang, rects, once=True)
    summed = areas_in_rectangles(outlines, pos, ang, rects)
    h = 0.02
    for r, g, s_ in zip(rects, got, summed):
        xs, ys = np.arange(r[0] + h / 2, r[2], h), np.arange(r[1] + h / 2, r[3], h)
        pts = np.stack([c.ravel() for c in np.meshgrid(xs, ys)], axis=1)
        hit = np.zeros(len(pts), dtype=bool)
        for i in range(n):
            hit |= Path(_world(unit * scale[i], pos[i], ang[i])).contains_points(pts)
        raster = hit.sum() * h * h
        assert abs(g - raster) < 4e-3 * raster, (r, g, raster)
        assert s_ - g > 0.05 * raster, "the rectangle holds overlaps worth testing"
    assert np.all(got <= (rects[:, 2] - rects[:, 0]) * (rects[:, 3] - rects[:, 1]))
