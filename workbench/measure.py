"""Measurements on a bed's state: packing fraction two ways, coordination, reference energy,
the unbalanced force and the Love-Weber stress, of 2-D and 3-D beds (3-D volumes:
workbench.measure3d).

The paper (Sec. 5) calls alpha = sum A_e,i / A_s the "void fraction"; it is
the *solid* (packing) fraction phi. We report phi (and 1 - phi), computed
- the paper's way: the whole area of every grain whose centre lies in the window;
- exactly: every grain's area clipped to the window (polygon outlines scaled to
  the exact area, `workbench.shapes.outline_polygon`; the part of each outline
  in a rectangle by Green's theorem, `clipped_polygon_areas`), summed as the paper
  sums them. Target-model ellipses' outlines overlap where their inscribed elements
  touch, and the sum counts those overlaps twice; the area of the union of the
  outlines (`overlap_excess`, `areas_in_rectangles(once=True)`), which never exceeds
  the rectangle, is reported beside it by `workbench analyze` (phi_union).

`areas_in_rectangles` is the one implementation of clipped grain areas: the
packing fraction here and every profile of `workbench.analysis` use it.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .contact_laws import normal_law
from .physics import length, lengths, rotation_matrices

if TYPE_CHECKING:   # annotations only: importing the bed would start Taichi (fields.world)
    from .bed import Bed

_CHUNK = 1 << 20    # polygon edges evaluated per batch (memory: a few arrays of this many floats)


class GrainOutlines(NamedTuple):
    """Every grain's outline, as `Bed` holds them: a few unit polygons shared by many grains."""
    polygons: list            # (k_i, 2) body-frame outline polygons, each counter-clockwise
    index: np.ndarray         # (n,) which polygon each grain uses
    scale: np.ndarray         # (n,) the polygon's scale for each grain (disks: the radius)
    area: np.ndarray          # (n,) the area each grain counts, m^2 (the scaled polygon's area)


def bed_outlines(bed: Bed) -> GrainOutlines:
    """The bed's grain outlines (Bed.outlines per group or per drawn ellipse, scaled per cluster)."""
    index = bed.cluster_group if bed.outline_index is None else bed.outline_index
    return GrainOutlines(bed.outlines, index, bed.outline_scale, bed.cluster_area)


def _edge_parts(px: np.ndarray, py: np.ndarray, dx: np.ndarray, dy: np.ndarray,
                s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """-int (y - t) dx over the part of each edge inside the quadrant {x <= s, y <= t}, m^2.

    px, py, dx, dy: (B, L), each edge from (px, py) to (px + dx, py + dy); s, t: (B,).
    The part of a segment inside a quadrant is one parameter interval [lo, hi].
    """
    s, t = s[:, None], t[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (s - px) / dx
        uy = (t - py) / dy
    hi = np.where(dx > 0.0, np.minimum(1.0, ux), 1.0)
    lo = np.where(dx < 0.0, np.maximum(0.0, ux), 0.0)
    hi = np.where(dy > 0.0, np.minimum(hi, uy), hi)
    lo = np.where(dy < 0.0, np.maximum(lo, uy), lo)
    hi = np.where((dy == 0.0) & (py > t), lo, hi)      # a horizontal edge above the quadrant
    hi = np.maximum(hi, lo)
    part = dx * ((py - t) * (hi - lo) + 0.5 * dy * (hi * hi - lo * lo))
    return -np.sum(np.where(dx == 0.0, 0.0, part), axis=1)


_RUN = 16    # edges per run: a quadrant's boundary crosses few runs; the others are summed whole or skipped


class _Runs(NamedTuple):
    """Unit polygons' edges in runs of _RUN consecutive edges, in the body frame, each run with a
    bounding circle and the integrals that give its whole contribution at any rotation."""
    edges: np.ndarray     # (4, P, C, _RUN) x, y, dx, dy (each component contiguous: the rotation
                          # reads them as whole rows)
    centre: np.ndarray    # (P, C, 2) centre of each run's bounding circle
    radius: np.ndarray    # (P, C) its radius
    moments: np.ndarray   # (P, C, 4) sums over the run of int x dx, int x dy, int y dx, int y dy
    delta: np.ndarray     # (P, C, 2) sums of dx and dy over the run
    area: np.ndarray      # (P,) signed area (counter-clockwise positive)
    reach: np.ndarray     # (P,) farthest vertex from the origin


def _runs(polygons: list) -> _Runs:
    """The runs of polygons (k_i, 2), each padded by repeating its last vertex (zero-length edges add nothing)."""
    k = -(-max(len(q) for q in polygons) // _RUN) * _RUN
    poly = np.empty((len(polygons), k, 2))
    for i, q in enumerate(polygons):
        poly[i, :len(q)] = q
        poly[i, len(q):] = q[-1]
    p, c = len(polygons), k // _RUN
    nxt = np.roll(poly, -1, axis=1)
    d = nxt - poly
    mid = 0.5 * (poly + nxt)                 # int x dy over a segment = mid_x dy, and so on
    moments = np.stack([mid[..., 0] * d[..., 0], mid[..., 0] * d[..., 1],
                        mid[..., 1] * d[..., 0], mid[..., 1] * d[..., 1]], axis=2)
    ends = np.stack([poly, nxt], axis=2).reshape(p, c, 2 * _RUN, 2)
    centre = 0.5 * (ends.min(axis=2) + ends.max(axis=2))
    radius = np.max(np.hypot(*(ends - centre[:, :, None]).transpose(3, 0, 1, 2)), axis=2)
    edges = np.ascontiguousarray(np.concatenate([poly, d], axis=2).reshape(p, c, _RUN, 4).transpose(3, 0, 1, 2))
    return _Runs(edges, centre, radius,
                 moments.reshape(p, c, _RUN, 4).sum(axis=2), d.reshape(p, c, _RUN, 2).sum(axis=2),
                 -np.sum(mid[..., 1] * d[..., 0], axis=1), np.max(np.hypot(poly[..., 0], poly[..., 1]), axis=1))


def _quadrant_areas(r: _Runs, u: np.ndarray, cos: np.ndarray, sin: np.ndarray,
                    s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Signed area of unit polygon u[b], rotated by (cos, sin)[b], inside {x <= s[b], y <= t[b]}.

    Green's theorem with A = -oint (y - t) dx: on the quadrant's two edges the
    integrand vanishes (dx = 0 on x = s, y - t = 0 on y = t), so the area is the
    sum over the polygon's edges of -int (y - t) dx over the part of each edge
    inside the quadrant. A run of edges wholly inside adds -int y dx + t sum(dx)
    (from its body-frame moments: with x = cX - sY, y = sX + cY, int y dx =
    sc int X dX - s^2 int X dY + c^2 int Y dX - sc int Y dY), one wholly outside
    nothing; only the runs the quadrant's boundary crosses are rotated and
    integrated edge by edge (`_edge_parts`). Exact for any simple polygon.
    """
    c, sn = cos[:, None], sin[:, None]
    X, Y = r.centre[u, :, 0], r.centre[u, :, 1]
    rad = r.radius[u]
    cx, cy = c * X - sn * Y, sn * X + c * Y
    s_, t_ = s[:, None], t[:, None]
    inside = (cx + rad <= s_) & (cy + rad <= t_)
    outside = (cx - rad >= s_) | (cy - rad >= t_)
    m, dl = r.moments[u], r.delta[u]
    trap = c * sn * (m[..., 0] - m[..., 3]) - sn * sn * m[..., 1] + c * c * m[..., 2]
    out = np.sum(np.where(inside, -trap + t_ * (c * dl[..., 0] - sn * dl[..., 1]), 0.0), axis=1)
    qi, ci = np.nonzero(~inside & ~outside)
    step = max(1, _CHUNK // _RUN)
    for k in range(0, len(qi), step):
        q, ch = qi[k:k + step], ci[k:k + step]
        uq = u[q]
        ex, ey, edx, edy = (comp[uq, ch] for comp in r.edges)
        cq, sq = cos[q, None], sin[q, None]
        np.add.at(out, q, _edge_parts(cq * ex - sq * ey, sq * ex + cq * ey, cq * edx - sq * edy,
                                      sq * edx + cq * edy, s[q], t[q]))
    return out


def unique_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """np.unique(rows, axis=0, return_index=True, return_inverse=True) of a 2-D array, the
    same three arrays (the inverse flat), by a lexsort of its columns: 3.6x faster on the
    52 835 quadrants of a 27 000-disk bed's height profile (15.7 against 56.2 ms), where
    np.unique sorts the rows as structured records. Rows are equal where every column is
    (==, so -0.0 equals 0.0; no NaN expected)."""
    if len(rows) == 0:
        return rows[:0], np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.lexsort(rows.T[::-1])     # stable: each group's first is its first occurrence
    s = rows[order]
    new = np.empty(len(s), dtype=bool)
    new[0] = True
    np.any(s[1:] != s[:-1], axis=1, out=new[1:])
    inverse = np.empty(len(s), dtype=np.int64)
    inverse[order] = np.cumsum(new) - 1
    return s[new], order[new], inverse


def _rect_areas(r: _Runs, u: np.ndarray, scale: np.ndarray, angle: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Area of unit polygon u[b], scaled by scale[b] and rotated by angle[b] about the origin,
    inside rectangle b [x0, y0, x1, y1] (same frame), m^2.

    Inclusion-exclusion over the rectangle's corners: Q(x1, y1) - Q(x0, y1)
    - Q(x1, y0) + Q(x0, y0), Q the quadrant areas (`_quadrant_areas`, in the unit
    polygon's scale). Corners are clamped to the polygon's bounding circle first
    (Q does not change), so every term is of the polygon's own size and nothing
    is lost to rounding; quadrants holding none or all of the polygon are not
    integrated, and each distinct quadrant (neighbouring profile bins share
    corners) only once.
    """
    reach = r.reach[u]
    local = rects / scale[:, None]
    xs = np.clip(local[:, [0, 2]], -reach[:, None], reach[:, None])
    ys = np.clip(local[:, [1, 3]], -reach[:, None], reach[:, None])
    total = np.zeros(len(rects))
    todo = []          # (row, sign, s, t) of the quadrants to integrate
    for (ix, iy, sign) in ((1, 1, 1.0), (0, 1, -1.0), (1, 0, -1.0), (0, 0, 1.0)):
        s, t = xs[:, ix], ys[:, iy]
        empty = (s <= -reach) | (t <= -reach)
        whole = (s >= reach) & (t >= reach)
        total += sign * np.where(whole & ~empty, r.area[u], 0.0)
        rows = np.nonzero(~empty & ~whole)[0]
        todo.append((rows, np.full(len(rows), sign), s[rows], t[rows]))
    rows, signs, s, t = (np.concatenate(c) for c in zip(*todo))
    # a quadrant is fixed by (polygon, scale, angle, s, t): integrate each distinct one once
    key = np.stack([u[rows].astype(np.float64), scale[rows], angle[rows], s, t], axis=1)
    uniq, first, inverse = unique_rows(key)
    q = rows[first]
    value = np.empty(len(uniq))
    cos, sin = np.cos(angle[q]), np.sin(angle[q])
    step = max(1, _CHUNK // (8 * r.centre.shape[1]))
    for k in range(0, len(q), step):
        sl = slice(k, k + step)
        value[sl] = _quadrant_areas(r, u[q[sl]], cos[sl], sin[sl], uniq[sl, 3], uniq[sl, 4])
    np.add.at(total, rows, signs * value[inverse])
    return np.abs(total) * scale * scale


def clipped_polygon_areas(poly: np.ndarray, rects: np.ndarray, which: np.ndarray | None = None) -> np.ndarray:
    """Area of polygons (P, k, 2) inside rectangles (B, 4) [x0, y0, x1, y1], m^2: row b clips
    polygon which[b] (default: polygon b) to rectangle b (exactly, `_rect_areas`)."""
    poly = np.asarray(poly, dtype=np.float64)
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    which = np.arange(len(rects)) if which is None else np.asarray(which, dtype=np.int64)
    if poly.ndim != 3 or poly.shape[2] != 2 or len(which) != len(rects) or \
            (len(which) and (which.min() < 0 or which.max() >= len(poly))):
        raise ValueError(f"clipped_polygon_areas: polygons must be (P, k, 2), rectangles (B, 4) and which (B,) "
                         f"indices below P; got {poly.shape}, {rects.shape}, {which.shape}")
    if len(rects) == 0:
        return np.zeros(0)
    return _rect_areas(_runs(list(poly)), which, np.ones(len(rects)), np.zeros(len(rects)), rects)


def outline_reach(outlines: GrainOutlines) -> np.ndarray:
    """Each grain's farthest outline vertex from its centre, m (a bounding circle of the polygon)."""
    reach = np.array([float(np.max(np.hypot(q[:, 0], q[:, 1]))) for q in outlines.polygons])
    return reach[outlines.index] * outlines.scale


def merged_outline(poly: np.ndarray) -> bool:
    """Whether grains of this unit outline polygon count their overlaps once: a convex outline
    that is not a circle, i.e. a target-model ellipse's (it bulges beyond its inscribed elements,
    so neighbours' outlines overlap where only their elements touch). A disk's outline is its
    element, and a union-model ellipse's is its elements' union (not convex): their overlaps are
    the contacts' overlaps, which stand for the grains' deformation, and each grain counts its
    whole area."""
    q = np.asarray(poly, dtype=np.float64)
    e = np.roll(q, -1, axis=0) - q
    turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    return bool(np.all(turn > 0.0)) and not _circle(q)


def _circle(poly: np.ndarray) -> bool:
    """A disk's outline: a polygon on a circle about the centre."""
    r = np.hypot(poly[:, 0], poly[:, 1])
    return float(np.ptp(r)) <= 1e-9 * float(np.max(r))


_WINDOW = 8   # boundary edges of the other outline tried against each edge (its angular span)


class _Convex(NamedTuple):
    """Convex unit outlines, padded to K vertices by repeating the last, for `_covered_pieces`."""
    ends: np.ndarray      # (P, K, 2) vertices, counter-clockwise
    count: np.ndarray     # (P,) real vertices
    box: np.ndarray       # (P, 4) x_min, x_max, y_min, y_max
    edge: np.ndarray      # (P,) longest edge
    first: np.ndarray     # (P,) angle of the first vertex about the centre
    flat: np.ndarray      # (P K,) vertex angles from the first, in [0, 2 pi) (padding: 2 pi), 4 pi p added


def _convex(polys: list) -> _Convex:
    k_max = max(len(q) for q in polys)
    ends = np.empty((len(polys), k_max, 2))
    count = np.array([len(q) for q in polys])
    for p, q in enumerate(polys):
        ends[p, :len(q)] = q
        ends[p, len(q):] = q[-1]
    box = np.stack([ends[..., 0].min(1), ends[..., 0].max(1), ends[..., 1].min(1), ends[..., 1].max(1)], axis=1)
    ang = np.arctan2(ends[..., 1], ends[..., 0])
    first = ang[:, 0]
    rel = np.mod(ang - first[:, None], 2.0 * math.pi)
    rel[np.arange(k_max)[None, :] >= count[:, None]] = 2.0 * math.pi
    rel[:, 0] = 0.0
    edge = np.array([float(np.max(np.hypot(*(np.roll(q, -1, axis=0) - q).T))) for q in polys])
    return _Convex(ends, count, box, edge, first, (rel + 4.0 * math.pi * np.arange(len(polys))[:, None]).reshape(-1))


def _covered_pieces(cv: _Convex, pidx: np.ndarray, pos: np.ndarray, ang: np.ndarray, scale: np.ndarray,
                    src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The parts of grain src[k]'s outline edges inside grain dst[k]'s outline (both convex about
    their centres; pidx: each grain's polygon in cv), as rows (src grain, edge, lo, hi): the
    parameter interval along the edge.

    Each edge of src is taken into dst's unit frame; edges whose bounding box misses dst's are
    dropped. An endpoint lies inside dst where it is left of the boundary edge of its angular
    sector about dst's centre; the crossings with dst's boundary lie on the edges whose sectors the
    segment sweeps (a short edge sweeps a few; one sweeping more than _WINDOW is clipped against
    every half-plane of dst instead, Cyrus-Beck). Convex: the inside part is one interval.
    """
    K = cv.ends.shape[1]
    two_pi = 2.0 * math.pi
    ps, pd = pidx[src], pidx[dst]
    cs, ss = np.cos(ang[src] - ang[dst]), np.sin(ang[src] - ang[dst])
    cd, sd = np.cos(ang[dst]), np.sin(ang[dst])
    rel = pos[src] - pos[dst]
    ox, oy = (cd * rel[:, 0] + sd * rel[:, 1]) / scale[dst], (-sd * rel[:, 0] + cd * rel[:, 1]) / scale[dst]
    ratio = scale[src] / scale[dst]
    # dst's bounding box in src's unit frame (its corners taken back: the inverse of the map above),
    # widened by src's longest edge: only src's vertices in it can begin or end an edge that enters dst
    box = cv.box[pd]
    cx = box[:, [0, 1, 1, 0]] - ox[:, None]
    cy = box[:, [2, 2, 3, 3]] - oy[:, None]
    bx = (cs[:, None] * cx + ss[:, None] * cy) / ratio[:, None]
    by = (-ss[:, None] * cx + cs[:, None] * cy) / ratio[:, None]
    pad = cv.edge[ps]
    lo_x, hi_x = bx.min(1) - pad, bx.max(1) + pad
    lo_y, hi_y = by.min(1) - pad, by.max(1) + pad
    sb = cv.box[ps]
    meet = (lo_x <= sb[:, 1]) & (hi_x >= sb[:, 0]) & (lo_y <= sb[:, 3]) & (hi_y >= sb[:, 2])
    u = cv.ends[ps]                                # (D, K, 2) src unit vertices
    vin = (u[..., 0] >= lo_x[:, None]) & (u[..., 0] <= hi_x[:, None]) & \
          (u[..., 1] >= lo_y[:, None]) & (u[..., 1] <= hi_y[:, None]) & meet[:, None]
    nxt = np.mod(np.arange(K)[None, :] + 1, cv.count[ps][:, None])
    rows_d = np.arange(len(src))[:, None]
    near = (vin | vin[rows_d, nxt]) & (np.arange(K)[None, :] < cv.count[ps][:, None])
    k, e = np.nonzero(near)
    if len(k) == 0:
        return np.zeros((0, 4))
    e1 = nxt[k, e]
    def frame(vx, vy):   # src unit vertices into dst's unit frame
        return (ox[k] + ratio[k] * (cs[k] * vx - ss[k] * vy), oy[k] + ratio[k] * (ss[k] * vx + cs[k] * vy))
    p0 = np.stack(frame(u[k, e, 0], u[k, e, 1]), axis=1)
    d = np.stack(frame(u[k, e1, 0], u[k, e1, 1]), axis=1) - p0
    j = pd[k]
    n_j = cv.count[j]

    def sector(pt):
        th = np.mod(np.arctan2(pt[:, 1], pt[:, 0]) - cv.first[j], two_pi)
        return np.clip(np.searchsorted(cv.flat, th + 2.0 * two_pi * j, side="right") - 1 - j * K, 0, n_j - 1)

    def left_of(kk, pt):
        a, b = cv.ends[j, kk], cv.ends[j, (kk + 1) % n_j]
        return (b[:, 0] - a[:, 0]) * (pt[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (pt[:, 0] - a[:, 0]) > 0.0

    p1 = p0 + d
    k0, k1 = sector(p0), sector(p1)
    in0, in1 = left_of(k0, p0), left_of(k1, p1)
    sweep = np.mod(np.arctan2(p1[:, 1], p1[:, 0]) - np.arctan2(p0[:, 1], p0[:, 0]) + math.pi, two_pi) - math.pi
    start = np.where(sweep >= 0.0, k0, k1)
    count = np.mod(np.where(sweep >= 0.0, k1 - k0, k0 - k1), n_j) + 1
    win = np.mod(start[:, None] + np.arange(_WINDOW)[None, :], n_j[:, None])
    va, vb = cv.ends[j[:, None], win], cv.ends[j[:, None], (win + 1) % n_j[:, None]]
    ev = vb - va
    den = d[:, None, 0] * ev[..., 1] - d[:, None, 1] * ev[..., 0]
    w = va - p0[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * ev[..., 1] - w[..., 1] * ev[..., 0]) / den
        s = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / den
    ok = (den != 0.0) & (t >= 0.0) & (t <= 1.0) & (s >= 0.0) & (s < 1.0) & \
         (np.arange(_WINDOW)[None, :] < count[:, None])
    t_lo = np.min(np.where(ok, t, np.inf), axis=1)
    t_hi = np.max(np.where(ok, t, -np.inf), axis=1)
    lo = np.select([in0, in1], [0.0, t_hi], t_lo)
    hi = np.select([in0 & in1, in0, in1], [1.0, t_lo, 1.0], t_hi)
    wide = count > _WINDOW
    if np.any(wide):   # Cyrus-Beck against every half-plane of dst
        wv = cv.ends[j[wide]]
        nw = np.mod(np.arange(K)[None, :] + 1, n_j[wide][:, None])
        ew = np.take_along_axis(wv, nw[..., None], axis=1) - wv
        a_ = ew[..., 0] * (p0[wide, None, 1] - wv[..., 1]) - ew[..., 1] * (p0[wide, None, 0] - wv[..., 0])
        b_ = ew[..., 0] * d[wide, None, 1] - ew[..., 1] * d[wide, None, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            root = -a_ / b_
        lo_w = np.maximum(0.0, np.max(np.where(b_ > 0.0, root, -np.inf), axis=1))
        hi_w = np.minimum(1.0, np.min(np.where(b_ < 0.0, root, np.inf), axis=1))
        never = np.any((b_ == 0.0) & (a_ <= 0.0) & (np.hypot(ew[..., 0], ew[..., 1]) > 0.0), axis=1)
        lo[wide], hi[wide] = lo_w, np.where(never, lo_w, hi_w)
    keep = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    return np.stack([src[k][keep].astype(np.float64), e[keep].astype(np.float64), lo[keep], hi[keep]], axis=1)


def overlap_excess(outlines: GrainOutlines, position: np.ndarray, angle: np.ndarray, rects,
                   reach: np.ndarray | None = None) -> np.ndarray:
    """What summing the grains' clipped areas counts twice in each rectangle (R, 4) [x0, y0, x1,
    y1], m^2: the area inside each rectangle of the overlaps of convex outlines of which at least
    one is a target-model ellipse's (`merged_outline`; disks beside them are convex too), each
    point once.

    The sum of clipped areas minus this is the area of the union of those outlines (the other
    grains counted whole). By Green's theorem, as `_quadrant_areas`: sum_i |P_i & Q| - |U & Q| is
    -int (y - t) dx over the parts of the outlines' edges inside another outline (the union's
    boundary is the rest), a closed cycle, here integrated over each rectangle's four corner
    quadrants. Each edge's covered intervals are merged, so a point inside several outlines is
    removed once. Exact for the polygons, as the clipped areas are; outlines sharing an edge
    exactly (a degenerate contact) are not resolved.
    """
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    out = np.zeros(len(rects))
    polys = outlines.polygons
    index = np.asarray(outlines.index)
    merged = np.array([merged_outline(q) for q in polys])
    if len(rects) == 0 or len(index) == 0 or not np.any(merged[index]):
        return out
    convex = merged | np.array([_circle(np.asarray(q, dtype=np.float64)) for q in polys])
    position = np.asarray(position, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    scale = np.asarray(outlines.scale, dtype=np.float64)
    rb = outline_reach(outlines) if reach is None else np.asarray(reach, dtype=np.float64)
    cv = _convex([q if convex[p] else polys[int(np.argmax(convex))] for p, q in enumerate(polys)])
    candidate = convex[index]
    for r, rect in enumerate(rects):   # each on its own: its value does not depend on the others asked with it
        out[r] = _rect_excess(cv, index, merged, candidate, position, angle, scale, rb, rect)
    return out


def _rect_excess(cv: _Convex, index: np.ndarray, merged: np.ndarray, candidate: np.ndarray,
                 position: np.ndarray, angle: np.ndarray, scale: np.ndarray, rb: np.ndarray, rect) -> float:
    """`overlap_excess` in one rectangle [x0, y0, x1, y1], m^2, from the grains whose bounding
    circles reach it (an overlap inside it lies in both its grains' circles)."""
    x0, y0, x1, y1 = (float(v) for v in rect)
    cx, cy = position[:, 0], position[:, 1]
    use = np.nonzero(candidate & (cx + rb > x0) & (cx - rb < x1) & (cy + rb > y0) & (cy - rb < y1))[0]
    if len(use) < 2:
        return 0.0
    order = use[np.argsort(position[use, 0], kind="stable")]
    x = position[order, 0]
    r_max = float(np.max(rb[order]))
    src, dst = [], []
    for shift in range(1, len(order)):   # pairs whose bounding circles overlap, by a sweep along x
        if not np.any(x[shift:] - x[:-shift] <= 2.0 * r_max):
            break
        i, j = order[:-shift], order[shift:]
        dist = np.hypot(*(position[j] - position[i]).T)
        hit = (dist < rb[i] + rb[j]) & (merged[index[i]] | merged[index[j]])
        src += [i[hit], j[hit]]
        dst += [j[hit], i[hit]]
    if not src:
        return 0.0
    src, dst = np.concatenate(src), np.concatenate(dst)
    K = cv.ends.shape[1]
    step = max(1, _CHUNK // (4 * K))
    pieces = np.concatenate([np.zeros((0, 4))] + [
        _covered_pieces(cv, index, position, angle, scale, src[k:k + step], dst[k:k + step])
        for k in range(0, len(src), step)])
    if len(pieces) == 0:
        return 0.0
    # merge each edge's intervals (a point covered by several outlines counts once)
    key = pieces[:, 0] * K + pieces[:, 1]
    order = np.lexsort((pieces[:, 2], key))
    edge, lo, hi = key[order], pieces[order, 2], pieces[order, 3]
    group = np.unique(edge, return_inverse=True)[1].reshape(-1)
    lo_g, hi_g = lo + 2.0 * group, hi + 2.0 * group
    covered_to = np.maximum.accumulate(hi_g)
    first = np.nonzero(np.concatenate([[True], lo_g[1:] > covered_to[:-1]]))[0]
    lo, hi = lo_g[first] - 2.0 * group[first], np.maximum.reduceat(hi_g, first) - 2.0 * group[first]
    edge = edge[first].astype(np.int64)
    g, e = edge // K, edge % K
    c, s = np.cos(angle[g]), np.sin(angle[g])
    pg = index[g]
    a, b = cv.ends[pg, e], cv.ends[pg, (e + 1) % cv.count[pg]]
    ax, ay = c * a[:, 0] - s * a[:, 1], s * a[:, 0] + c * a[:, 1]
    bx, by = c * b[:, 0] - s * b[:, 1], s * b[:, 0] + c * b[:, 1]
    ox, oy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)   # a local origin
    px = position[g, 0] - ox + scale[g] * (ax + lo * (bx - ax))
    py = position[g, 1] - oy + scale[g] * (ay + lo * (by - ay))
    dx, dy = scale[g] * (hi - lo) * (bx - ax), scale[g] * (hi - lo) * (by - ay)
    # the pieces form closed cycles: a quadrant corner beyond them all gives what one at their extent does
    xs = np.clip([x0 - ox, x1 - ox], float(np.min(np.minimum(px, px + dx))), float(np.max(np.maximum(px, px + dx))))
    ys = np.clip([y0 - oy, y1 - oy], float(np.min(np.minimum(py, py + dy))), float(np.max(np.maximum(py, py + dy))))
    q = _edge_parts(px[None], py[None], dx[None], dy[None], xs[[1, 0, 1, 0]], ys[[1, 1, 0, 0]])
    return float(q[0] - q[1] - q[2] + q[3])


_FEW_RECTANGLES = 4   # areas_in_rectangles: up to this many, every grain is a candidate


def periodic_images(outlines: GrainOutlines, position: np.ndarray, angle: np.ndarray, reach: np.ndarray,
                    period: float, x_lo: float, x_hi: float):
    """The grains and their images at x + k L for every k whose copies reach into [x_lo, x_hi]:
    (outlines, positions, angles, reaches) of them all, the grains themselves first."""
    position = np.asarray(position, dtype=np.float64)
    r_max = float(np.max(reach)) if len(reach) else 0.0
    lo = int(math.floor((x_lo - r_max - float(np.max(position[:, 0]))) / period))
    hi = int(math.ceil((x_hi + r_max - float(np.min(position[:, 0]))) / period))
    shifts = [0] + [k for k in range(lo, hi + 1) if k != 0]
    n = len(position)
    pos = np.concatenate([position + [k * period, 0.0] for k in shifts])
    rep = len(shifts)
    out = GrainOutlines(outlines.polygons, np.tile(np.asarray(outlines.index), rep),
                        np.tile(np.asarray(outlines.scale, dtype=np.float64), rep),
                        np.tile(np.asarray(outlines.area, dtype=np.float64), rep))
    return out, pos, np.tile(np.asarray(angle, dtype=np.float64)[:n], rep), np.tile(reach, rep)


def areas_in_rectangles(outlines: GrainOutlines, position: np.ndarray, angle: np.ndarray,
                        rects, reach: np.ndarray | None = None, period: float = 0.0,
                        once: bool = False) -> np.ndarray:
    """Solid area inside each rectangle (R, 4) [x0, y0, x1, y1], m^2, exactly.

    A grain whose bounding circle (`outline_reach`) lies inside a rectangle
    counts its whole area; one crossing an edge counts its outline polygon's
    area inside (`_rect_areas`: the polygon at the grain's angle and scale); the
    rest count nothing. `period`: the x period L of a periodic bed (0: none): every grain's
    images at x + k L count too (a grain across the seam counts in full, each part clipped where
    it lies).

    Every grain's own clipped area, summed: the paper's alpha = sum A / A_s (Wang, Huang & Xuan
    2023), the area that carries the grains' masses, and the run's phi. Target-model ellipses'
    outlines bulge beyond the inscribed elements that touch, so neighbours' outlines overlap and
    the sum counts each overlap twice (a strip next to a wall can read above 1). `once`: the
    area of the union of the outlines instead, each overlap counted once (`overlap_excess`
    subtracted; exact for the polygons): what `workbench analyze` reports beside it as phi_union.
    """
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4)
    if np.any(rects[:, 2] < rects[:, 0]) or np.any(rects[:, 3] < rects[:, 1]):
        raise ValueError(f"areas_in_rectangles: every rectangle needs x0 <= x1 and y0 <= y1, got {rects.tolist()}")
    position = np.asarray(position, dtype=np.float64)
    rb = outline_reach(outlines) if reach is None else reach
    if period > 0.0 and len(position) and len(rects):
        outlines, position, angle, rb = periodic_images(outlines, position, angle, rb, period,
                                                        float(np.min(rects[:, 0])), float(np.max(rects[:, 2])))
    out = np.zeros(len(rects))
    if len(position) == 0 or len(rects) == 0:
        return out
    cx, cy = position[:, 0], position[:, 1]
    lo_x, hi_x, lo_y, hi_y = cx - rb, cx + rb, cy - rb, cy + rb
    # Each rectangle looks only at the grains whose centres lie within the largest reach of
    # it along x or along y, whichever holds fewer (centres sorted once): a profile's
    # hundreds of strips then cost about one pass over the bed, not one pass each. A few
    # rectangles (the run's window, at every measurement) look at every grain instead, which
    # costs less than the two sorts (27 000 disks: 0.3 against 3.5 ms a rectangle).
    few = len(rects) <= _FEW_RECTANGLES
    if not few:
        order_x, order_y = np.argsort(cx, kind="stable"), np.argsort(cy, kind="stable")
        sx, sy, reach_max = cx[order_x], cy[order_y], float(np.max(rb))
    area = np.asarray(outlines.area, dtype=np.float64)
    ri, gi = [], []
    for k, (x0, y0, x1, y1) in enumerate(rects):
        if few:   # the grains not wholly outside, ascending, as the sorted candidates below
            cand = np.nonzero((hi_x > x0) & (hi_y > y0) & (lo_x < x1) & (lo_y < y1))[0]
        else:
            ax = np.searchsorted(sx, [x0 - reach_max, x1 + reach_max], side="left")
            ay = np.searchsorted(sy, [y0 - reach_max, y1 + reach_max], side="left")
            cand = np.sort(order_x[ax[0]:ax[1]] if ax[1] - ax[0] <= ay[1] - ay[0] else order_y[ay[0]:ay[1]])
        inside = (lo_x[cand] >= x0) & (lo_y[cand] >= y0) & (hi_x[cand] <= x1) & (hi_y[cand] <= y1)
        outside = (hi_x[cand] <= x0) | (hi_y[cand] <= y0) | (lo_x[cand] >= x1) | (lo_y[cand] >= y1)
        out[k] += float(np.sum(area[cand[inside]]))
        crossing = cand[~inside & ~outside]
        ri.append(np.full(len(crossing), k))
        gi.append(crossing)
    ri, gi = np.concatenate(ri), np.concatenate(gi)
    if once:
        out -= overlap_excess(outlines, position, angle, rects, rb)
    if len(gi) == 0:
        return out
    shifted = rects[ri] - np.concatenate([position[gi], position[gi]], axis=1)   # the grain's frame
    idx = np.asarray(outlines.index)[gi]
    np.add.at(out, ri, _rect_areas(_runs(outlines.polygons), idx, np.asarray(outlines.scale, dtype=np.float64)[gi],
                                   np.asarray(angle, dtype=np.float64)[gi], shifted))
    return out


def packing_fraction(bed: Bed, position: np.ndarray, angle: np.ndarray,
                     window: tuple[float, ...]) -> tuple[float, float]:
    """(exact, paper) packing fraction in the window, 1 (a periodic bed's: with the images, Bed.period;
    the paper's counts a centre at its image in the window). 3-D (`angle` the orientations,
    window (x0, y0, z0, width, depth, height)): solid_fraction_3d."""
    if len(window) == 6:
        return solid_fraction_3d(bed, position, angle, window)
    x0, y0, w, h = window
    x1, y1 = x0 + w, y0 + h
    area = bed.cluster_area
    cx, cy = position[:, 0], position[:, 1]
    if bed.period:   # the centre's image at or after x0
        cx = x0 + np.mod(cx - x0, bed.period)
    centre_in = (cx >= x0) & (cx < x1) & (cy >= y0) & (cy < y1)
    paper = float(np.sum(area[centre_in])) / (w * h)
    total = float(areas_in_rectangles(bed_outlines(bed), position, angle, [[x0, y0, x1, y1]], period=bed.period)[0])
    return total / (w * h), paper


def solid_fraction_3d(bed, position: np.ndarray, orientation: np.ndarray, window) -> tuple[float, float]:
    """(exact, paper) solid fraction of a 3-D bed in the box window (x0, y0, z0, width, depth,
    height), 1: spheres clipped exactly (measure3d.window_solid_fraction); grains of several
    spheres, their unions clipped (measure3d.window_solid_fraction_clusters, a quadrature
    with a standard error of about 1e-4). The paper's rule counts each grain whose centre
    lies in the window whole. A periodic box (Bed3D.periods): the grains count with their images
    one period either way, a centre by its image at or after the window's corner."""
    from . import measure3d
    from .bed3d import element_positions
    lo = np.asarray(window[:3], dtype=np.float64)
    hi = lo + np.asarray(window[3:], dtype=np.float64)
    topo = bed.topology
    centres = element_positions(topo, position, orientation)
    period = np.asarray(bed.periods, dtype=np.float64) if any(bed.periods) else None
    if topo.n_elements == topo.n_clusters:
        exact = measure3d.window_solid_fraction(centres, topo.element_radius, lo, hi, period)
    else:
        exact, _se = measure3d.window_solid_fraction_clusters(centres, topo.element_radius, topo.element_cluster,
                                                              lo, hi, bed.cluster_union_volume, bed.cluster_volume,
                                                              period=period)
    if period is not None:
        position = np.where(period > 0, lo + np.mod(position - lo, np.where(period > 0, period, 1.0)), position)
    inside = np.all((position >= lo) & (position < hi), axis=1)
    return float(exact), float(np.sum(bed.cluster_volume[inside]) / np.prod(hi - lo))


def coordination(contacts: np.ndarray, element_cluster: np.ndarray, n_clusters: int) -> float:
    """Mean number of distinct grains touching a grain (walls excluded), 1.

    Two ellipses touching through several element pairs count once.
    """
    pp = contacts[contacts[:, 1] >= 0]
    if len(pp) == 0 or n_clusters == 0:
        return 0.0
    a = element_cluster[pp[:, 0]].astype(np.int64)
    b = element_cluster[pp[:, 1]].astype(np.int64)
    pairs = np.unique(np.minimum(a, b) * n_clusters + np.maximum(a, b))   # one key a grain pair
    return 2.0 * len(pairs) / n_clusters


def contacts_per_cluster(contacts: np.ndarray, element_cluster: np.ndarray, n_clusters: int) -> np.ndarray:
    """Element contacts (with grains and walls) per cluster, for colouring."""
    out = np.bincount(element_cluster[contacts[:, 0]], minlength=n_clusters)
    pp = contacts[contacts[:, 1] >= 0]
    return out + np.bincount(element_cluster[pp[:, 1]], minlength=n_clusters)


def reference_energy(bed: Bed, g: float) -> float:
    """E_ref = sum m g d (d the equivalent diameter), J: the packed criterion's yardstick."""
    return float(np.sum(bed.topology.cluster_mass * g * bed.equivalent_diameter()))


# The bed's fundamental vertical elastic mode, by Rayleigh's quotient with the static deflection as
# the trial shape (Rayleigh, Theory of Sound, 1877, Sec. 88; Timoshenko, Vibration Problems in
# Engineering, Ch. 1): a column of like grains (the ICA paper's Eq. (7) column, F = m g D / 2r at
# the foot) on Hertz contacts, the overlap at depth s delta(s) = delta_max (s / D)^(2/3), the
# strain delta / 2r; oscillations about the loaded state see the tangent stiffness dF/d delta
# = (3/2) F / delta. The static displacement at height h is u = (3/10) D (delta_max / r)
# (1 - (1 - h/D)^(5/3)), and omega^2 = (3/2) g int u / int u^2 = 6.5 g / (D delta_max / r).
# A discrete chain's lowest mode agrees within 2 % from 40 grains up (tests/test_glass_finish.py).
BED_PERIOD_RAYLEIGH = 6.5


def bed_period(depth: float, overlap_ratio: float, g: float) -> float:
    """T = 2 pi sqrt(D (delta_max / r) / (6.5 g)), s: the fundamental vertical period of a bed of
    depth D whose grains overlap delta_max / r = `overlap_ratio` at its foot (see above). It
    scales as Y^(-1/3) D^(5/6) (delta_max / r ∝ (D / Y)^(2/3), Hertz)."""
    return 2.0 * math.pi * math.sqrt(depth * overlap_ratio / (BED_PERIOD_RAYLEIGH * g))


def packed_window(preset, depth: float) -> float:
    """stop.packed's window, s: `window`, or with `window_periods` set that many bed_period of
    the bed of depth `depth` (m) at the material's Young's modulus (the real one, whatever a
    protocol's stage softens), delta_max / r from the normal law (ICA paper Eq. (6)-(7))."""
    packed = preset.stop.packed
    if packed.window_periods is None:
        return packed.window
    m = preset.material
    ratio = normal_law(preset.contact).overlap_per_radius(m, depth, length(preset.gravity), m.young,
                                                          preset.dimension)
    return packed.window_periods * bed_period(depth, ratio, length(preset.gravity))


class SteadyCriterion:
    """E_k / E_ref below a threshold and phi's range below a tolerance, both over a time window,
    and (where `unbalanced` is set) the unbalanced force below it at the window's end.

    Fed one measurement at a time; `reached` becomes the time at which the
    criterion first held over a full window (the window's end), else None. The
    unbalanced force (`unbalanced_force`) fluctuates from sample to sample in a
    bed that is still creaking, so it is asked of the sample that closes the
    window, not of every sample in it: the bed is called packed at a moment its
    grains are in force balance, after a window of quiet.
    """

    def __init__(self, energy_ratio: float, drift: float, window: float, unbalanced: float | None = None):
        self.energy_ratio, self.drift, self.window = energy_ratio, drift, window
        self.unbalanced = unbalanced
        self.samples: list[tuple[float, float, float]] = []
        self.reached: float | None = None

    def feed(self, t: float, energy_ratio: float, phi: float, unbalanced: float = float("nan"),
             held: bool = True) -> bool:
        """One measurement; `held`: the protocol's own condition at this sample (the compress
        piston's pressure within its tolerance), asked of every sample in the window: a bed
        not yet at its protocol's condition is not settling, however quiet (a gas at rest
        before the piston reaches it)."""
        if self.reached is not None:
            return True
        if not (energy_ratio < self.energy_ratio and held):
            self.samples.clear()
            return False
        self.samples.append((t, energy_ratio, phi))
        # keep the newest sample at or before the window's start, and all after it
        while len(self.samples) > 1 and self.samples[1][0] <= t - self.window + 1e-12:
            self.samples.pop(0)
        phis = [s[2] for s in self.samples]
        balanced = self.unbalanced is None or unbalanced < self.unbalanced
        if self.samples[0][0] <= t - self.window + 1e-12 and max(phis) - min(phis) < self.drift and balanced:
            self.reached = t
            return True
        return False


def grain_kinetic_energies(mass: np.ndarray, inertia: np.ndarray, velocity: np.ndarray,
                           omega: np.ndarray) -> np.ndarray:
    """Each 2-D grain's kinetic energy m |v|^2 / 2 + I omega^2 / 2, J (the terms the measurement's
    E_k sums: fields.reduce)."""
    v = np.asarray(velocity, dtype=np.float64)
    w = np.asarray(omega, dtype=np.float64)
    return 0.5 * np.asarray(mass, dtype=np.float64) * np.einsum("ij,ij->i", v, v) + \
        0.5 * np.asarray(inertia, dtype=np.float64) * w * w


def grain_kinetic_energies3d(mass: np.ndarray, inertia: np.ndarray, velocity: np.ndarray, omega: np.ndarray,
                             orientation: np.ndarray) -> np.ndarray:
    """Each 3-D grain's kinetic energy m |v|^2 / 2 + sum_k I_k wb_k^2 / 2, J, wb = R^T omega the body-frame
    spin of the world-frame omega, I_k the principal moments about the body axes and R the unit
    quaternion's rotation (physics.rotation_matrices): the terms the measurement's E_k sums
    (fields.rotation3d.rotational_energy, sum_k Lb_k^2 / (2 I_k) with Lb = I wb)."""
    v = np.asarray(velocity, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(omega, dtype=np.float64).reshape(-1, 3)
    wb = np.einsum("nji,nj->ni", rotation_matrices(np.asarray(orientation, dtype=np.float64).reshape(-1, 4)), w)
    return 0.5 * np.asarray(mass, dtype=np.float64) * np.einsum("ij,ij->i", v, v) + \
        0.5 * np.einsum("ij,ij->i", np.asarray(inertia, dtype=np.float64).reshape(-1, 3), wb * wb)


def packed_energy_ratio(grain_energy: np.ndarray, rattler: np.ndarray, e_ref: float, limit: float) -> float:
    """stop.packed.rattlers: exclude's energy ratio: the kinetic energy of the grains that are not
    rattlers over E_ref (the whole bed's), 1; inf (not packed) where the rattlers are more than
    `limit` of the grains (a pour in free fall: every grain without contacts, its non-rattler
    energy 0) or there is no grain. Jamming judged on the load-bearing network, the rattlers
    removed, as packing generators do (O'Hern, Silbert, Liu & Nagel, Phys. Rev. E 68, 011306, 2003)."""
    rattler = np.asarray(rattler, dtype=bool)
    if len(rattler) == 0 or np.count_nonzero(rattler) > limit * len(rattler):
        return math.inf
    return float(np.sum(np.asarray(grain_energy, dtype=np.float64)[~rattler])) / e_ref


def unbalanced_force(pairs: np.ndarray, forces: np.ndarray, element_cluster: np.ndarray,
                     cluster_mass: np.ndarray, gravity) -> float:
    """Yade's unbalanced force: mean |net force| over the grains / mean |contact force|, 1.

    The net force on a grain is the sum of its contact forces (grains and walls; `pairs` and
    `forces` as World.contact_forces: the force on the first element from the second or the
    wall) plus its weight m g (g the gravity acting now, gravity_factor x g). A bed in static
    equilibrium has every net force zero, whatever its size or stiffness; the ratio is the
    standard quasi-static measure (Yade `utils.unbalancedForce`; Smilauer et al., Yade
    documentation, 3rd ed., 2021). nan where the bed has no contact.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    forces = np.asarray(forces, dtype=np.float64).reshape(len(pairs), -1) if len(pairs) else np.zeros((0, 2))
    if len(pairs) == 0 or len(cluster_mass) == 0:
        return float("nan")
    mean_contact = float(np.mean(lengths(forces)))
    if not mean_contact > 0.0:
        return float("nan")
    net = np.outer(np.asarray(cluster_mass, dtype=np.float64), np.asarray(gravity, dtype=np.float64))
    np.add.at(net, element_cluster[pairs[:, 0]], forces)
    pp = pairs[:, 1] >= 0
    np.subtract.at(net, element_cluster[pairs[pp, 1]], forces[pp])
    return float(np.mean(lengths(net))) / mean_contact


class Stress(NamedTuple):
    """The mean stress of the grains in a window (Love-Weber), tension positive, N/m: the engine's
    contact forces (N) over the window's area (m^2) times a length (m); divide by the bed's
    thickness for Pa."""
    xx: float
    yy: float
    xy: float

    @property
    def pressure(self) -> float:
        """p = -tr(sigma) / dim: positive in compression."""
        return -0.5 * (self.xx + self.yy)

    @property
    def deviator(self) -> float:
        """q = (sigma_1 - sigma_2) / 2, the radius of Mohr's circle (2-D), >= 0."""
        return float(math.hypot(0.5 * (self.xx - self.yy), self.xy))

    @property
    def major_direction(self) -> float:
        """The angle of the most compressive principal direction from +x, rad, in (-pi/2, pi/2]."""
        ang = 0.5 * math.atan2(2.0 * self.xy, self.xx - self.yy) + 0.5 * math.pi
        return ang - math.pi if ang > 0.5 * math.pi else ang


class Stress3D(NamedTuple):
    """The mean stress of a 3-D bed's grains in a box window (Love-Weber), tension positive, Pa."""
    tensor: tuple   # ((xx, xy, xz), (xy, yy, yz), (xz, yz, zz)), symmetric

    @property
    def pressure(self) -> float:
        """p = -tr(sigma) / 3: positive in compression."""
        return -float(np.trace(np.asarray(self.tensor))) / 3.0

    @property
    def deviator(self) -> float:
        """q = (sigma_1 - sigma_3) / 2, the largest shear stress (the radius of Mohr's largest circle), >= 0."""
        w = np.linalg.eigvalsh(np.asarray(self.tensor))
        return 0.5 * float(w[-1] - w[0])

    @property
    def xx(self) -> float:
        return float(self.tensor[0][0])

    @property
    def yy(self) -> float:
        return float(self.tensor[1][1])

    @property
    def zz(self) -> float:
        return float(self.tensor[2][2])

    @property
    def xy(self) -> float:
        return float(self.tensor[0][1])


def love_stress(pairs: np.ndarray, forces: np.ndarray, points: np.ndarray, element_cluster: np.ndarray,
                cluster_position: np.ndarray, window, period: float = 0.0) -> Stress | Stress3D:
    """sigma_ij = (1 / A) sum over the grains whose centre is in the window of sum over their
    contacts c of (x_c - x_p)_i f_j^c (Love 1927, Weber 1966; Christoffersen, Mehrabadi &
    Nemat-Nasser 1981): f^c the force on grain p at contact point x_c, A the window's area
    (3-D: its volume; the window (x0, y0, z0, width, depth, height), a Stress3D).
    `pairs`, `forces`, `points` as World.contact_forces (the force on the first element from
    the second or the wall). Symmetric for grains in moment balance; the symmetric part is
    returned. `period`: the bed's x period L, m (0: none): each branch vector x_c - x_p is then
    its minimum image (a contact across the seam lies a period from one of its grains' centres)."""
    pos = np.asarray(cluster_position, dtype=np.float64)
    d = pos.shape[1]
    lo, size = [float(v) for v in window[:d]], [float(v) for v in window[d:]]
    inside = np.ones(len(pos), dtype=bool)
    for k in range(d):
        inside &= (pos[:, k] >= lo[k]) & (pos[:, k] < lo[k] + size[k])
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    forces = np.asarray(forces, dtype=np.float64).reshape(-1, d)
    points = np.asarray(points, dtype=np.float64).reshape(-1, d)
    def branch(x_c, x_p):
        v = x_c - x_p
        if period > 0.0:
            v[:, 0] -= period * np.round(v[:, 0] / period)
        return v

    s = np.zeros((d, d))
    a = element_cluster[pairs[:, 0]]
    sel = inside[a]
    s += np.einsum("ki,kj->ij", branch(points[sel], pos[a[sel]]), forces[sel])
    pp = pairs[:, 1] >= 0
    b = element_cluster[pairs[pp, 1]]
    sel = inside[b]
    s -= np.einsum("ki,kj->ij", branch(points[pp][sel], pos[b[sel]]), forces[pp][sel])
    s /= size[0] * size[1] if d == 2 else size[0] * size[1] * size[2]
    if d == 3:
        sym = 0.5 * (s + s.T)
        return Stress3D(tuple(tuple(float(v) for v in row) for row in sym))
    return Stress(float(s[0, 0]), float(s[1, 1]), float(0.5 * (s[0, 1] + s[1, 0])))


def stress_summary(row: dict) -> dict | None:
    """A measurement row's stress for summary.json: the tensor, pressure, deviator (N/m, as Stress)
    and the major principal direction (rad from +x)."""
    if "stress_xx" not in row:
        return None
    s = Stress(row["stress_xx"], row["stress_yy"], row["stress_xy"])
    return {"tensor": [[s.xx, s.xy], [s.xy, s.yy]], "pressure": s.pressure, "deviator": s.deviator,
            "major_direction": s.major_direction, "units": "N/m (force per unit length of the 2-D bed)",
            "convention": "tension positive; pressure = -tr / 2"}
