"""Measurements, shapes and closed-form physics against analytic references.

- workbench.measure.packing_fraction: the exact rule (every grain's area clipped
  to the window) against closed-form circle-rectangle intersections, and the
  paper's centre rule (whole areas of grains whose centre lies inside); a hex
  packing gives pi / (2 sqrt 3) = 0.9069.
- workbench.measure.coordination: distinct grains, not element pairs.
- workbench.measure.areas_in_rectangles: a few rectangles (every grain a candidate) and
  many (candidates from sorted centres) give the same bits.
- workbench.measure.unique_rows: the same rows, first occurrences and inverse as
  np.unique(axis=0), on rows with many repeats.
- max_overlap_ratio: (r_i + r_j - l) / min(r_i, r_j) of the real radii (walls: (r - l) / r)
  for grains placed at known overlaps, in the engine and in the run's time series.
- workbench.measure.SteadyCriterion (the release and packed criteria): which measurements
  its window holds, strict thresholds, restarts, latching.
- workbench.bed.auto_window: the rectangle measure.margin grain sizes clear of walls and expected surface.
- workbench.shapes: the equispaced inscribed placement (PHYSICS.md), union
  integrals against closed forms, masses and inertias from the shape (never the
  sum of overlapping elements).
- workbench.physics: PHYSICS.md's oracles (Rayleigh time, column overlap,
  coat thickness, the clipped COR curve and its inversion, the time step).
"""
import math

import numpy as np
import pytest

from helpers import circle_rect_area, collision_reference, explicit_tree, make_run, run_to_files
from workbench import physics, preset, shapes
from workbench.bed import auto_window, build_bed
from workbench.measure import (GrainOutlines, SteadyCriterion, areas_in_rectangles, coordination,
                               packing_fraction, unique_rows)

GLASS_RHO, GLASS_NU, G = 2600.0, 0.25, 9.81


def _bed(tree):
    return build_bed(preset.from_tree(tree, "<test>"))


WINDOW = (0.01, 0.01, 0.02, 0.015)   # x0, y0, width, height, m


def test_circle_rect_reference_is_exact():
    """The reference itself: whole, half and quarter disks and circular segments in closed form."""
    r = 2.7e-3
    assert circle_rect_area(0.0, 0.0, r, -1, -1, 1, 1) == pytest.approx(math.pi * r * r, rel=1e-14)
    assert circle_rect_area(0.0, 0.0, r, 0, -1, 1, 1) == pytest.approx(0.5 * math.pi * r * r, rel=1e-14)
    assert circle_rect_area(0.0, 0.0, r, 0, 0, 1, 1) == pytest.approx(0.25 * math.pi * r * r, rel=1e-14)
    # a chord at distance d: segment area r^2 acos(d/r) - d sqrt(r^2 - d^2)
    d = 1.1e-3
    seg = r * r * math.acos(d / r) - d * math.sqrt(r * r - d * d)
    assert circle_rect_area(0.0, 0.0, r, d, -1, 1, 1) == pytest.approx(seg, rel=1e-13)
    assert circle_rect_area(0.0, 0.0, r, -1, d, 1, 1) == pytest.approx(seg, rel=1e-13)


@pytest.mark.parametrize("centre", [(0.0105, 0.0112), (0.0295, 0.0245), (0.0085, 0.0125),
                                    (0.011, 0.0175), (0.02, 0.0238)],
                         ids=["corner_in", "corner_far", "edge_centre_out", "edge_left", "edge_top"])
def test_packing_fraction_disk_straddling_window(centre):
    r = 3.1e-3
    bed = _bed(explicit_tree([list(centre)], radius=r))
    phi, phi_paper = packing_fraction(bed, bed.position, bed.angle, WINDOW)
    x0, y0, w, h = WINDOW
    exact = circle_rect_area(centre[0], centre[1], r, x0, y0, x0 + w, y0 + h) / (w * h)
    assert 0.0 < exact < math.pi * r * r / (w * h), "the disk must straddle the window"
    assert phi == pytest.approx(exact, rel=1e-5), \
        f"exact rule: phi = {phi:.9f}, expected the clipped area / window = {exact:.9f} +- 1e-5 relative"
    inside = x0 <= centre[0] < x0 + w and y0 <= centre[1] < y0 + h
    paper = math.pi * r * r / (w * h) if inside else 0.0
    assert phi_paper == pytest.approx(paper, rel=1e-12, abs=1e-15), \
        f"centre rule: phi = {phi_paper:.9f}, expected {paper:.9f} (whole area if the centre is inside, else 0)"


@pytest.mark.parametrize("centre,angle", [((0.012, 0.015), 0.0), ((0.02, 0.0105), 0.0),
                                          ((0.0105, 0.0115), math.pi / 2)])
def test_packing_fraction_target_ellipse_straddling_window(centre, angle):
    """An axis-aligned ellipse is a circle stretched by a/b: its clipped area is a/b x a circle's."""
    a, b = 6.0e-3, 2.0e-3
    bed = _bed(explicit_tree([list(centre)], shape="ellipse", semi_axes=[a, b], elements=5, angles=[angle]))
    phi, _ = packing_fraction(bed, bed.position, bed.angle, WINDOW)
    x0, y0, w, h = WINDOW
    cx, cy = centre
    if angle == 0.0:
        area = a / b * circle_rect_area(cx, cy, b, cx + (x0 - cx) * b / a, y0, cx + (x0 + w - cx) * b / a, y0 + h)
    else:
        area = a / b * circle_rect_area(cx, cy, b, x0, cy + (y0 - cy) * b / a, x0 + w, cy + (y0 + h - cy) * b / a)
    assert phi == pytest.approx(area / (w * h), rel=1e-5), \
        f"exact rule, target ellipse: phi = {phi:.9f}, expected {area / (w * h):.9f} +- 1e-5 relative"


@pytest.mark.parametrize("elements", [5, 9])
def test_packing_fraction_union_ellipse_straddling_window(elements):
    """shape_model union: the clipped area of the union of the elements, against a fine quadrature.

    Axis-aligned, every element's vertical section is centred on the axis, so the union's
    section at x is [cy - H, cy + H] with H = max_k sqrt(r_k^2 - (x - x_k)^2).
    """
    a, b = 6.0e-3, 2.0e-3
    centre = (0.02, 0.0105)
    tree = explicit_tree([list(centre)], shape="ellipse", semi_axes=[a, b], elements=elements, angles=[0.0])
    tree["grains"][0]["shape_model"] = "union"
    bed = _bed(tree)
    phi, _ = packing_fraction(bed, bed.position, bed.angle, WINDOW)
    x0, y0, w, h = WINDOW
    xk, rk = shapes.inscribed_elements(a, b, elements)
    xs = np.linspace(centre[0] - a, centre[0] + a, 4_000_001)
    half = np.sqrt(np.clip(np.max(rk[:, None] ** 2 - (xs[None, :] - centre[0] - xk[:, None]) ** 2, axis=0), 0.0, None))
    section = np.clip(np.minimum(centre[1] + half, y0 + h) - np.maximum(centre[1] - half, y0), 0.0, None)
    area = float(np.trapezoid(section * ((xs >= x0) & (xs <= x0 + w)), xs))
    whole = float(np.trapezoid(2.0 * half, xs))
    assert whole == pytest.approx(bed.cluster_area[0], rel=1e-6), "the quadrature must reproduce the union area"
    assert phi == pytest.approx(area / (w * h), rel=1e-4), \
        (f"exact rule, union of {elements} elements: phi = {phi:.7f}, expected the clipped union area / window "
         f"= {area / (w * h):.7f} +- 1e-4 relative (error {phi / (area / (w * h)) - 1:+.2e})")


@pytest.mark.parametrize("shape_model", ["target", "union"])
def test_packing_fraction_ellipse_inside_window(shape_model):
    a, b = 6.0e-3, 2.0e-3
    tree = explicit_tree([[0.02, 0.0175]], shape="ellipse", semi_axes=[a, b], elements=9, angles=[0.3])
    tree["grains"][0]["shape_model"] = shape_model
    bed = _bed(tree)
    phi, phi_paper = packing_fraction(bed, bed.position, bed.angle, WINDOW)
    x0, y0, w, h = WINDOW
    s = shapes.make_ellipse(a, b, 9, 2600.0, shape_model=shape_model)
    area = math.pi * a * b if shape_model == "target" else s.union_area
    assert phi == pytest.approx(area / (w * h), rel=1e-9), \
        f"{shape_model}: an ellipse inside the window counts {area:.6e} m^2: phi = {phi:.9f}, expected {area / (w * h):.9f}"
    assert phi_paper == pytest.approx(area / (w * h), rel=1e-12), \
        f"{shape_model}: centre rule phi = {phi_paper:.9f}, expected {area / (w * h):.9f}"


def test_packing_fraction_hex_packing():
    """Equal disks on a hexagonal lattice; a window of whole lattice periods holds pi / (2 sqrt 3)."""
    r = 1.3e-3
    rows, cols = 22, 20
    pos = [[r + 2 * r * i + (r if j % 2 else 0.0), r + math.sqrt(3) * r * j] for j in range(rows) for i in range(cols)]
    bed = _bed(explicit_tree(pos, radius=r, width=0.06, height=0.06))
    kx, ky = 6, 4                              # periods 2r x 2 sqrt(3) r
    window = (0.01137, 0.00893, kx * 2 * r, ky * 2 * math.sqrt(3) * r)
    assert window[0] + window[2] < 2 * r * cols - r and window[1] + window[3] < math.sqrt(3) * r * (rows - 1)
    phi, phi_paper = packing_fraction(bed, bed.position, bed.angle, window)
    hexagonal = math.pi / (2.0 * math.sqrt(3.0))
    assert hexagonal == pytest.approx(0.9069, abs=5e-5)
    assert phi == pytest.approx(hexagonal, rel=1e-5), f"exact rule, hex packing: phi = {phi:.7f}, expected {hexagonal:.7f}"
    assert phi_paper == pytest.approx(hexagonal, rel=1e-12), \
        f"centre rule, hex packing over whole periods: phi = {phi_paper:.7f}, expected {hexagonal:.7f}"


# ------------------------------------------------------------------ coordination
def test_coordination_counts_grains_not_element_pairs():
    # clusters: ellipse 0 = elements 0-2, ellipse 1 = 3-5, disk 2 = element 6
    cluster = np.array([0, 0, 0, 1, 1, 1, 2])
    two_pairs = np.array([[0, 4], [1, 5]])
    assert coordination(two_pairs, cluster[:6], 2) == pytest.approx(1.0), \
        "two ellipses touching through two element pairs: one neighbour each, coordination 1"
    mixed = np.array([[0, 4], [1, 5], [2, 3], [2, 6], [6, -1], [3, -2]])   # walls as (i, -1 - w)
    assert coordination(mixed, cluster, 3) == pytest.approx(4.0 / 3.0), \
        "grain pairs {0-1, 0-2}: coordination 2 x 2 / 3 (walls excluded)"
    assert coordination(np.zeros((0, 2), dtype=int), cluster, 3) == 0.0


def test_areas_in_rectangles_few_and_many_agree():
    rng = np.random.default_rng(5)
    n = 400
    phi = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    circle = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    ellipse = np.stack([3.0 * np.cos(phi), np.sin(phi)], axis=1)
    index = rng.integers(0, 2, n)
    scale = rng.uniform(1e-3, 2e-3, n)
    outlines = GrainOutlines([circle, ellipse], index, scale,
                             np.where(index == 0, 1.0, 3.0) * np.pi * scale ** 2 * 0.99839)
    position, angle = rng.uniform(0.0, 0.1, (n, 2)), rng.uniform(0.0, np.pi, n)
    x0, y0 = rng.uniform(-0.01, 0.08, 12), rng.uniform(-0.01, 0.08, 12)
    rects = np.stack([x0, y0, x0 + rng.uniform(0.0, 0.05, 12), y0 + rng.uniform(0.0, 0.05, 12)], axis=1)
    many = areas_in_rectangles(outlines, position, angle, rects)
    few = np.concatenate([areas_in_rectangles(outlines, position, angle, r[None]) for r in rects])
    assert np.array_equal(few, many)
    assert np.count_nonzero(many) >= 10, "the rectangles hold grains, whole and cut"


def test_unique_rows_is_np_unique_axis_0():
    rng = np.random.default_rng(3)
    values = np.array([-1.5, -0.0, 0.0, 1e-300, 0.25, 7.0])   # -0.0 == 0.0, as np.unique has it
    for n, cols in ((1, 1), (7, 2), (500, 5), (4000, 3)):
        rows = values[rng.integers(0, len(values), size=(n, cols))]
        want = np.unique(rows, axis=0, return_index=True, return_inverse=True)
        got = unique_rows(rows)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]), (n, cols)
        assert np.array_equal(got[2], want[2].reshape(-1)), (n, cols)
        assert np.array_equal(got[0][got[2]], rows), "the inverse rebuilds the rows"
    empty = unique_rows(np.zeros((0, 5)))
    assert [len(a) for a in empty] == [0, 0, 0]


def test_coordination_of_engine_contacts(ti_cpu):
    """Two parallel 9-element ellipses offset by half an element pitch touch through three element pairs."""
    a, b, n = 6.0e-3, 2.0e-3, 9
    xk, rk = shapes.inscribed_elements(a, b, n)
    pitch = xk[1] - xk[0]
    h = 3.85e-3
    assert math.hypot(pitch / 2, h) < rk[4] + rk[3] and math.hypot(pitch / 2, h) > 2 * rk[3]
    tree = explicit_tree([[0.05, 0.02], [0.05 + pitch / 2, 0.02 + h]], shape="ellipse", semi_axes=[a, b],
                         elements=n, angles=[0.0, 0.0], young=1e7, walls=[])
    run = make_run(tree)
    run.start()
    contacts = run.world.contacts()
    cluster = run.bed.topology.element_cluster
    between = [(i, j) for i, j in contacts if j >= 0 and cluster[i] != cluster[j]]
    assert len(between) == 3, f"expected 3 touching element pairs, got {between}"
    assert coordination(contacts, cluster, 2) == pytest.approx(1.0), \
        f"coordination {coordination(contacts, cluster, 2)}, expected 1 (one neighbour each)"


# ------------------------------------------------------------------ largest overlap
OV_R1, OV_R2 = 2.0e-3, 3.0e-3      # radii, m: min(r) = r1, R* = 1.2 mm, max(r) = r2 tell the rules apart


def test_max_overlap_ratio_of_placed_disks_in_the_time_series(tmp_path):
    """Two disks placed 40 um into each other: the t = 0 row of `workbench run` reports
    (r1 + r2 - l) / min(r1, r2) = 0.02 (not / R* = 0.033, not / max(r) = 0.013)."""
    overlap = 4.0e-5
    # gravity and no walls: the blow-up guard's energy budget (initial E_k plus the work gravity
    # can do) does not count the elastic energy of a placed overlap; unbounded without walls
    tree = explicit_tree([[0.03, 0.05], [0.03 + OV_R1 + OV_R2 - overlap, 0.05]], gravity=(0.0, -9.81),
                         max_time=1e-3)
    tree["grains"][0].pop("radius")
    tree["grains"][0]["radii"] = [OV_R1, OV_R2]
    f = run_to_files(tmp_path / "run", tree)
    got = f.rows[0]["max_overlap_ratio"]
    assert f.rows[0]["t"] == 0.0
    assert got == pytest.approx(overlap / OV_R1, rel=1e-9), \
        f"t = 0: max_overlap_ratio = {got:.9g}, expected (r1 + r2 - l) / min(r) = {overlap / OV_R1:.9g}"
    assert f.summary["max_overlap_ratio"] == f.rows[-1]["max_overlap_ratio"], "the summary reports the last row"


def test_max_overlap_ratio_pairs_walls_and_coats(ti_cpu):
    """The engine's reduction for disks moved to known overlaps with a floor and with each other;
    ICA coats on (contact radius r + d_c) do not count: the ratio is of the real radii."""
    tree = explicit_tree([[0.02, 0.05], [0.06, 0.05]], walls=["floor"], gravity=(0.0, -9.81),
                         protocol={"kind": "ica", "ica": {"bed_depth": 0.05}})   # coats need gravity
    tree["grains"][0].pop("radius")
    tree["grains"][0]["radii"] = [OV_R1, OV_R2]
    run = make_run(tree)
    run.start()
    w = run.world
    coat = w.state()["element_coat"]
    assert np.all(coat > 5e-5), f"the check needs ICA coats on: {coat}"
    zero2 = np.zeros((2, 2))

    def ratio(p1, p2):
        w.set_state(np.array([p1, p2]), np.zeros(2), zero2, np.zeros(2))
        return w.max_overlap_ratio()

    y = 0.05
    cases = [   # (positions, expected ratio, what)
        (([0.02, y], [0.02 + OV_R1 + OV_R2 - 4e-5, y]), 4e-5 / OV_R1, "pair 40 um: / min(r)"),
        (([0.02, OV_R1 - 1e-5], [0.06, OV_R2 - 9e-5]), 9e-5 / OV_R2, "floor 10 um and 90 um: (r - y) / r, largest"),
        (([0.02, OV_R1 - 3e-5], [0.02 + OV_R1 + OV_R2 - 3e-5, OV_R2 - 2e-5]), 3e-5 / OV_R1,
         "pair 30 um, floor 30 and 20 um: the largest ratio"),
        (([0.02, y], [0.02 + OV_R1 + OV_R2 + 2e-5, y]), 0.0, "20 um apart, touching only through the coats"),
        (([0.02, y], [0.06, y]), 0.0, "apart"),
    ]
    for (p1, p2), want, what in cases:
        got = ratio(p1, p2)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-15), f"{what}: max_overlap_ratio = {got:.9g}, expected {want:.9g}"
    ratio([0.02, y], [0.02 + OV_R1 + OV_R2 + 2e-5, y])
    assert [0, 1] in w.contacts().tolist(), "the coated pair touches by its contact radii"


# ------------------------------------------------------------------ the steady criterion
def _feed(crit, samples):
    """Feed (t, E_k / E_ref, phi) samples in order; the times at which feed() said True."""
    return [t for t, ratio, phi in samples if crit.feed(t, ratio, phi)]


def test_steady_criterion_needs_a_full_window():
    """Constant, settled measurements every 10 ms, window 50 ms: reached at the first measurement
    with one at or before t - window (t = 0.05), and latched from then on."""
    c = SteadyCriterion(1e-4, 1e-3, 0.05)
    ts = [0.01 * k for k in range(10)]
    assert _feed(c, [(t, 5e-5, 0.8) for t in ts]) == ts[5:]
    assert c.reached == ts[5]
    assert c.feed(0.1, 1.0, 0.1) and c.reached == ts[5], "once reached it stays reached"


def test_steady_criterion_thresholds_are_strict_and_restart():
    """E_k / E_ref equal to the threshold breaks the run of settled measurements (the window
    starts again after it); a phi range equal to the drift tolerance is not below it."""
    c = SteadyCriterion(1e-4, 1e-3, 0.05)
    ts = [0.01 * k for k in range(12)]
    ratios = [5e-5, 5e-5, 5e-5, 1e-4] + [5e-5] * 8
    assert _feed(c, [(t, e, 0.8) for t, e in zip(ts, ratios)]) == ts[9:], "restarted at t = 0.04: reached at 0.09"
    step = 1.0 / 1024                        # phi rising by an exact binary step: the range over 6 samples is 5 steps
    samples = [(t, 5e-5, 0.5 + k * step) for k, t in enumerate(ts[:8])]
    assert _feed(SteadyCriterion(1e-4, 5 * step, 0.05), samples) == [], "range == drift: not below it"
    assert _feed(SteadyCriterion(1e-4, 5 * step * (1 + 1e-9), 0.05), samples) == ts[5:8]


def test_steady_criterion_window_reaches_back_to_its_start():
    """Sparse measurements (every 30 ms, window 50 ms): the window holds the newest measurement at or
    before t - window and all after it, so at t = 0.06 it still holds t = 0 (phi off by 0.1: not
    steady) and at 0.09 it holds 0.03, 0.06, 0.09 (steady). A window of only the measurements
    inside [t - window, t] would say steady at 0.06; one that needs them to span it, at 0.12."""
    c = SteadyCriterion(1e-4, 1e-3, 0.05)
    samples = [(0.0, 5e-5, 0.7), (0.03, 5e-5, 0.8), (0.06, 5e-5, 0.8), (0.09, 5e-5, 0.8), (0.12, 5e-5, 0.8)]
    assert _feed(c, samples) == [0.09, 0.12] and c.reached == 0.09
    assert [s[0] for s in c.samples] == [0.03, 0.06, 0.09], "kept: the newest at or before the window's start, and after"


# ------------------------------------------------------------------ the measurement window
def test_auto_window_is_the_rectangle_clear_of_walls_and_expected_surface():
    """measure.window unset, before the bed settles: the largest rectangle measure.margin grain sizes
    (d = mean 2a) clear of the side walls, the floor and the expected surface at depth D; half the
    margin where no d x d rectangle fits; else the whole expected bed [0, W] x [0, min(D, H)]."""
    tree = preset.read_tree("presets/tiny_disks.yaml")
    bed = build_bed(preset.from_tree(tree, "<test>"))
    d = float(np.mean(2.0 * bed.cluster_semi_axes[:, 0]))
    assert d == pytest.approx(float(np.mean(2.0 * bed.topology.element_radius)), rel=1e-12)
    W, H = 0.05, 0.12
    for depth, m in ((0.1, 2 * d), (5.5 * d, 2 * d), (4.5 * d, d)):     # full margin, then half of it
        x0, y0, w, h = auto_window(bed, depth)
        assert (x0, y0, w, h) == pytest.approx((m, m, W - 2 * m, depth - 2 * m), rel=1e-12), \
            f"D = {depth / d:.1f} d: window {(x0, y0, w, h)}, expected {m / d:g} d clear"
    assert auto_window(bed, 2.5 * d) == pytest.approx((0.0, 0.0, W, 2.5 * d), rel=1e-12), "no d x d room"
    assert auto_window(bed, 0.5) == pytest.approx((2 * d, 2 * d, W - 4 * d, H - 4 * d), rel=1e-12), \
        "never above the walls"
    assert auto_window(bed, 0.1, margin=3.0) == pytest.approx((3 * d, 3 * d, W - 6 * d, 0.1 - 6 * d), rel=1e-12)


# ------------------------------------------------------------------ shapes
def test_equispaced_inscribed_placement_matches_physics_md():
    a, b = 7.5e-3, 2.5e-3
    x, r = shapes.inscribed_elements(a, b, 9)
    centres_mm = [-6.6667, -5.0, -3.3333, -1.6667, 0.0, 1.6667, 3.3333, 5.0, 6.6667]
    radii_mm = [0.8333, 1.7678, 2.2048, 2.4296, 2.5000, 2.4296, 2.2048, 1.7678, 0.8333]
    assert np.allclose(x * 1e3, centres_mm, atol=5e-5), f"centres {np.round(x * 1e3, 4)} mm, expected {centres_mm}"
    assert np.allclose(r * 1e3, radii_mm, atol=5e-5), f"radii {np.round(r * 1e3, 4)} mm, expected {radii_mm}"
    # inside the ellipse and touching its four vertices
    phi = np.linspace(0, 2 * np.pi, 721)
    px = x[:, None] + r[:, None] * np.cos(phi)[None, :]
    py = r[:, None] * np.sin(phi)[None, :]
    assert np.max((px / a) ** 2 + (py / b) ** 2) <= 1.0 + 1e-9, "every element lies inside the ellipse"
    assert np.max(x + r) == pytest.approx(a, rel=1e-12) and np.max(r) == pytest.approx(b, rel=1e-12)
    s = shapes.make_ellipse(a, b, 9, GLASS_RHO)
    assert s.union_area / (math.pi * a * b) == pytest.approx(0.961, abs=5e-4), \
        f"union area {s.union_area / (math.pi * a * b):.4f} pi a b, expected 0.961 pi a b (PHYSICS.md)"
    assert s.union_area_error == pytest.approx(-0.039, abs=5e-4)


def test_union_integrals_one_circle():
    r = 1.7e-3
    u = shapes.union_integrals(np.array([0.0]), np.array([r]))
    assert u["area"] == pytest.approx(math.pi * r ** 2, rel=1e-12), "area pi r^2"
    assert u["volume"] == pytest.approx(4.0 / 3.0 * math.pi * r ** 3, rel=1e-12), "volume 4/3 pi r^3"
    assert u["j_area"] == pytest.approx(math.pi * r ** 4 / 2.0, rel=1e-12), "polar moment pi r^4 / 2"
    assert u["j_volume"] == pytest.approx(8.0 / 15.0 * math.pi * r ** 5, rel=1e-12), "sphere: 2/5 r^2 x 4/3 pi r^3"


def test_union_integrals_two_disjoint_circles():
    x = np.array([-3.0e-3, 2.5e-3])
    r = np.array([1.2e-3, 2.0e-3])
    u = shapes.union_integrals(x, r)
    area = float(np.sum(math.pi * r ** 2))
    vol = float(np.sum(4.0 / 3.0 * math.pi * r ** 3))
    j_area = float(np.sum(math.pi * r ** 4 / 2.0 + math.pi * r ** 2 * x ** 2))          # parallel axes
    j_vol = float(np.sum(8.0 / 15.0 * math.pi * r ** 5 + 4.0 / 3.0 * math.pi * r ** 3 * x ** 2))
    for key, ref in (("area", area), ("volume", vol), ("j_area", j_area), ("j_volume", j_vol)):
        assert u[key] == pytest.approx(ref, rel=1e-12), f"{key}: {u[key]:.12e}, expected {ref:.12e}"


def test_union_integrals_two_overlapping_circles():
    """Lens-corrected closed forms for the area and volume of two overlapping circles/spheres."""
    r1, r2, d = 2.0e-3, 1.4e-3, 2.6e-3
    u = shapes.union_integrals(np.array([0.0, d]), np.array([r1, r2]))
    lens = (r1 ** 2 * math.acos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
            + r2 ** 2 * math.acos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
            - 0.5 * math.sqrt((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2)))
    lens_vol = (math.pi * (r1 + r2 - d) ** 2
                * (d * d + 2 * d * r2 - 3 * r2 * r2 + 2 * d * r1 + 6 * r1 * r2 - 3 * r1 * r1) / (12 * d))
    area = math.pi * (r1 ** 2 + r2 ** 2) - lens
    vol = 4.0 / 3.0 * math.pi * (r1 ** 3 + r2 ** 3) - lens_vol
    assert u["area"] == pytest.approx(area, rel=1e-12), f"union area {u['area']:.12e}, expected {area:.12e}"
    assert u["volume"] == pytest.approx(vol, rel=1e-12), f"union volume {u['volume']:.12e}, expected {vol:.12e}"


def test_masses_come_from_the_shape():
    rho, a, b, t = 2200.0, 6.0e-3, 2.0e-3, 3.0e-3
    s = shapes.make_ellipse(a, b, 9, rho, mass_model="spheres")
    m = rho * 4.0 / 3.0 * math.pi * a * b * b
    assert s.mass == pytest.approx(m, rel=1e-12), f"spheroid mass {s.mass:.6e}, expected rho 4/3 pi a b^2 = {m:.6e} kg"
    assert s.inertia == pytest.approx(m * (a * a + b * b) / 5.0, rel=1e-12), "spheroid I = m (a^2 + b^2) / 5"
    s = shapes.make_ellipse(a, b, 9, rho, mass_model="lamina", thickness=t)
    m = rho * math.pi * a * b * t
    assert s.mass == pytest.approx(m, rel=1e-12), f"lamina mass {s.mass:.6e}, expected rho pi a b t = {m:.6e} kg"
    assert s.inertia == pytest.approx(m * (a * a + b * b) / 4.0, rel=1e-12), "lamina I = m (a^2 + b^2) / 4"
    r = 1.9e-3
    d = shapes.make_disk(r, rho)
    assert d.mass == pytest.approx(rho * 4 / 3 * math.pi * r ** 3, rel=1e-12)
    assert d.inertia == pytest.approx(0.4 * d.mass * r * r, rel=1e-12), "sphere I = 2/5 m r^2"
    d = shapes.make_disk(r, rho, mass_model="lamina", thickness=t)
    assert d.mass == pytest.approx(rho * math.pi * r * r * t, rel=1e-12)
    assert d.inertia == pytest.approx(0.5 * d.mass * r * r, rel=1e-12), "lamina disk I = m r^2 / 2"
    # union shape model: the integrals over the union of the elements' spheres
    s = shapes.make_ellipse(a, b, 9, rho, shape_model="union")
    u = shapes.union_integrals(*shapes.inscribed_elements(a, b, 9))
    assert s.mass == pytest.approx(rho * u["volume"], rel=1e-12)
    assert s.inertia == pytest.approx(rho * u["j_volume"], rel=1e-12)
    assert s.area == pytest.approx(u["area"], rel=1e-12)


def test_masses_are_not_the_sum_of_elements():
    """PHYSICS.md: summing overlapping elements overstates the mass (+77 % over the simulated union)."""
    a, b, rho = 7.5e-3, 2.5e-3, GLASS_RHO
    x, r = shapes.inscribed_elements(a, b, 9)
    naive = float(np.sum(rho * 4.0 / 3.0 * math.pi * r ** 3))
    target = shapes.make_ellipse(a, b, 9, rho)
    union = shapes.make_ellipse(a, b, 9, rho, shape_model="union")
    assert naive / union.mass == pytest.approx(1.77, abs=0.01), \
        f"naive element sum / union mass = {naive / union.mass:.4f}, expected 1.77 (+77 %)"
    assert naive / target.mass == pytest.approx(1.663, abs=0.005), \
        f"naive element sum / spheroid mass = {naive / target.mass:.4f}, expected 1.663"
    # and the bed uses the shape's mass and inertia, not the sum
    bed = _bed(explicit_tree([[0.05, 0.01]], shape="ellipse", semi_axes=[a, b], elements=9, density=rho))
    assert bed.topology.cluster_mass[0] == pytest.approx(target.mass, rel=1e-12), \
        f"bed mass {bed.topology.cluster_mass[0]:.6e} kg, expected the spheroid's {target.mass:.6e} kg (not {naive:.6e})"
    assert bed.topology.cluster_inertia[0] == pytest.approx(target.inertia, rel=1e-12)
    assert bed.cluster_area[0] == pytest.approx(math.pi * a * b, rel=1e-12)


# ------------------------------------------------------------------ physics oracles
def test_rayleigh_time_oracle():
    assert physics.rayleigh_time(1.5e-3, GLASS_RHO, 6.5e10, GLASS_NU) == pytest.approx(1.6244e-6, rel=1e-4)
    assert physics.rayleigh_time(1.5e-3, GLASS_RHO, 6.5e6, GLASS_NU) == pytest.approx(1.6244e-4, rel=1e-4)
    # the formula itself, with other values
    r, rho, y, nu = 0.9e-3, 2100.0, 3.3e7, 0.31
    gs = y / (2 * (1 + nu))
    ref = math.pi * r * math.sqrt(rho / gs) / (0.1631 * nu + 0.8766)
    assert physics.rayleigh_time(r, rho, y, nu) == pytest.approx(ref, rel=1e-12)


@pytest.mark.parametrize("young,ratios", [(6.5e10, (6.44e-6, 2.99e-5, 1.39e-4)),
                                          (6.5e6, (2.99e-3, 1.39e-2, 6.44e-2))])
def test_column_overlap_oracle(young, ratios):
    for r in (1.0e-3, 2.5e-3):                 # delta / r is independent of r
        for depth, ratio in zip((0.01, 0.1, 1.0), ratios):
            got = physics.column_overlap(r, GLASS_RHO, depth, G, young, GLASS_NU) / r
            assert got == pytest.approx(ratio, rel=5e-3), \
                f"Y = {young:g}, D = {depth} m, r = {r} m: delta/r = {got:.4e}, expected {ratio:.3g}"


def test_column_oracle_overlaps():
    """PHYSICS.md column: r = 2.5 mm, Y = 6.5e6, m = 1.701696e-4 kg; contact k carries k m g."""
    r, young = 2.5e-3, 6.5e6
    m = GLASS_RHO * 4 / 3 * math.pi * r ** 3
    assert m == pytest.approx(1.701696e-4, rel=1e-6)
    y_eff = physics.effective_young(young, GLASS_NU, young, GLASS_NU)
    for k, ref in ((1, 4.70793e-6), (5, 1.37661e-5), (9, 2.03700e-5)):
        assert physics.hertz_static_overlap(k * m * G, r / 2, y_eff) == pytest.approx(ref, rel=1e-5)
    assert physics.hertz_static_overlap(10 * m * G, r, y_eff) == pytest.approx(1.73442e-5, rel=1e-5)


def test_coat_thickness_oracle():
    for young, ratio in ((6.5e10, 8.97e-5), (6.5e6, 4.16e-2), (6.5e5, 0.193)):
        radii = np.array([1.5e-3, 2.5e-3])
        coat = physics.coat_thickness(radii, 3.0, GLASS_RHO, 0.1, G, young, GLASS_NU)
        assert np.allclose(coat / radii, ratio, rtol=5e-3), \
            f"Y = {young:g}: d_c / r = {coat / radii}, expected {ratio:.3g} for a 0.1 m bed at 3x"


def test_elastic_hertz_oracle():
    """PHYSICS.md table: glass r = 2.5 mm head-on at 1 m/s, elastic."""
    r = 2.5e-3
    m = GLASS_RHO * 4 / 3 * math.pi * r ** 3
    for young, tc, dmax in ((6.5e10, 1.56392e-5, 5.3135e-6), (6.5e6, 6.22606e-4, 2.1154e-4)):
        y_eff = physics.effective_young(young, GLASS_NU, young, GLASS_NU)
        assert physics.hertz_contact_time(m / 2, r / 2, y_eff, 1.0) == pytest.approx(tc, rel=1e-4)
        assert physics.hertz_max_overlap(m / 2, r / 2, y_eff, 1.0) == pytest.approx(dmax, rel=1e-4)


CLIPPED = [(0.02, 0.185), (0.05, 0.214), (0.1, 0.253), (0.2, 0.325), (0.3, 0.397),
           (0.5, 0.550), (0.7, 0.718), (0.9, 0.902)]


@pytest.mark.parametrize("e,realised", CLIPPED)
def test_clipped_cor_curve(e, realised):
    got = physics.clipped_restitution(physics.beta_of_restitution(e))
    assert got == pytest.approx(realised, abs=0.002), \
        f"clipped collision with input e = {e}: realised COR {got:.4f}, expected {realised} +- 0.002 (PHYSICS.md)"


@pytest.mark.parametrize("e", [0.2, 0.5, 0.9])
def test_calibrated_beta_realises_e(e):
    beta = physics.calibrated_beta_clipped(e)
    assert physics.clipped_restitution(beta) == pytest.approx(e, abs=1e-4)
    assert physics.contact_beta(e, True) == beta
    assert physics.contact_beta(e, False) == pytest.approx(physics.beta_of_restitution(e), rel=1e-15)
    # an independent integrator (tests/helpers.py, RK4 in t), dimensional values unlike the tables
    m_eff, r_eff, y_eff, v0 = 3.1e-5, 1.1e-3, physics.effective_young(4e7, 0.3, 4e7, 0.3), 0.37
    cor, _ = collision_reference(m_eff, r_eff, y_eff, beta, v0, clip=True, n=20000)
    assert cor == pytest.approx(e, rel=3e-3), f"clipped collision with calibrated beta: COR {cor:.5f}, expected {e}"


def test_calibrated_beta_refuses_below_floor():
    with pytest.raises(ValueError, match="clip_tensile"):
        physics.calibrated_beta_clipped(0.1)


def test_stable_time_step_picks_the_smaller_limit():
    r, rho, young, nu = 1.5e-3, GLASS_RHO, 6.5e10, GLASS_NU
    m = rho * 4 / 3 * math.pi * r ** 3
    t_r = physics.rayleigh_time(r, rho, young, nu)
    y_eff = physics.effective_young(young, nu, young, nu)
    for v, limit in ((1.0, "contact"), (0.01, "rayleigh")):
        info = physics.stable_time_step(r, m, rho, young, nu, v)
        t_c = physics.hertz_contact_time(m / 2, r / 2, y_eff, v)     # two lightest grains head-on
        assert info["rayleigh_time"] == pytest.approx(t_r, rel=1e-12)
        assert info["contact_time"] == pytest.approx(t_c, rel=1e-12)
        assert info["dt"] == pytest.approx(min(0.2 * t_r, t_c / 50.0), rel=1e-12), \
            f"v = {v}: dt = {info['dt']:.4e} s, expected min(0.2 t_R, t_c / 50) = {min(0.2 * t_r, t_c / 50):.4e} s"
        assert info["limit"] == limit, f"v = {v} m/s: limit {info['limit']}, expected {limit}"
    info = physics.stable_time_step(r, m, rho, young, nu, 1.0, rayleigh_fraction=0.5, steps_per_contact=10.0)
    assert info["dt"] == pytest.approx(min(0.5 * t_r, info["contact_time"] / 10.0), rel=1e-12)
