"""The structure of a finished 3-D packing, from its final.npz (finalnpz.FINAL3D_LAYOUT): pure NumPy.

The 2-D analysis (workbench.analysis) carried over to spheres and glued-sphere grains in a
container of wall rows (planes and cylinders), z up:

1. a default window: the box clear of the side walls, the floor and the measured free
   surface by a margin in grain sizes (the 2-D rule, `default_window`), its solid fraction
   from equal horizontal slabs with the standard error over them; solid-fraction profiles
   against height (slabs over the window's footprint, aligned with the window's slabs) and
   against the distance to the nearest side wall (shells between nested boxes, over the
   window's heights; box containers). Volumes: spheres exactly (measure3d.sphere_box_volume),
   clusters as their unions clipped to the box with a standard error
   (measure3d.window_solid_fraction_clusters);
2. contacts from the geometry (radius + coat, walls included), coordination z of the
   window's grains, z without rattlers (fewer than d + 1 = 4 contacts, measure3d.rattlers),
   the rattler fraction, overlaps (delta / r, mean and largest), the fabric tensor of the
   contact normals and its anisotropy (measure3d.fabric_tensor);
3. orientation of non-spherical grains (their body x axis, the major axis): nematic P2 and
   director, the distribution of |cos| of the axis to the vertical (uniform for isotropic axes);
4. Steinhardt Q4, Q6 of the window's grains' bonds, and the distributions of the local q6 and
   of Lechner & Dellago's averaged qbar6 (measure3d.steinhardt);
5. g(r) of grain centres with its peaks (workbench.analysis.rdf_peaks).

Grain size d: the mean of the grains' largest dimension, twice the radius of the smallest
sphere about the grain's centre holding its elements (a sphere's diameter, a prolate's 2a).
Each grain counts the volume a run wrote (cluster_volume), else mass / density (the volume its mass was
made from). Contacts: final.npz's (contact_pairs, contact_force) where the run stored them, else the
geometry's; with forces, rattlers and z_m count only the load-bearing ones (as 2-D).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import measure3d as M
from .bed3d import CONE_BOX_SIDE, cone_box, cone_geometry
from .analysis import (COLUMN, LOAD_FLOOR, RDF_BIN, RDF_MAX, RUN_WINDOW_WHY, WALL_BIN, rattler_threshold,
                       rdf_peaks)
from .exports.rigid3d import clump_shapes, director, wall_bounds
from .finalnpz import CONTACT3D_LAYOUT, RUN3D_LAYOUT
from .preset import DEFAULT_MARGIN
from .shapes3d import union_moments

STEINHARDT_CUTOFF = 1.2   # bonds to centres closer than this, grain sizes: the touching shell of a dense bed,
                          # and BCC's second shell (1.155 d), not SC's or FCC's (1.414 d)
COS_BINS = 10             # |cos| of the major axis to the vertical: bins over [0, 1]
MIX_CELL = 3.0            # `mixing`'s cells, grain sizes a side: some 15-30 grains a cell in a dense bed
Q_BINS = 20               # local q6 and qbar6 histograms: bins over [0, 1]
CYLINDER_NODES = 32       # Gauss-Legendre nodes per piece of `sphere_cylinder_volume`
AXIS_TOLERANCE = 1e-9     # |1 - |u_z||: a cylinder this close to vertical bounds the bed sideways
QUADRATURE_PER_GRAIN = 16           # `nearest_wall_profile`'s cubes per grain size d (its stated error)
QUADRATURE_MAX_POINTS = 3_000_000   # ... and at most this many cubes (larger ones beyond)
WALL_DISTANCE = {"box": "the nearest side wall", "cylinder": "the mantle",   # the wall profile's distance
                 "cone": "the nearest wall (the cone or the mantle)"}         # (its `wall`), for labels



@dataclass(frozen=True)
class Packing3D:
    """A 3-D packing's arrays (exports.final.load_final3d's dict), with what the analysis derives."""
    final: dict
    position: np.ndarray        # (n, 3) grain centres, m
    element_position: np.ndarray
    element_radius: np.ndarray
    contact_radius: np.ndarray  # radius + coat, m
    element_cluster: np.ndarray
    volume: np.ndarray          # (n,) mass / density, m^3
    union_volume: np.ndarray    # (n,) the union of each grain's elements, m^3
    single: np.ndarray          # (n,) bool: a one-sphere grain
    lo: np.ndarray              # (n, 3) each grain's bounding box, m
    hi: np.ndarray
    size: float                 # grain size d, m
    walls: np.ndarray           # (k, 8) wall rows, (k, 9) with a cone (finalnpz.WALL3D_COLUMNS)

    @property
    def n_grains(self) -> int:
        return len(self.position)

    @property
    def period(self) -> np.ndarray | None:
        """(Lx, Ly, Lz), m, 0 along a walled axis (final.npz's period), or None where nothing wraps."""
        L = np.asarray(self.final.get("period", np.zeros(3)), dtype=np.float64).reshape(-1)
        return L if L.size == 3 and np.any(L > 0) else None

    def image(self, d: np.ndarray) -> np.ndarray:
        """Separation vectors (.., 3) by the minimum image across the periodic axes (d itself without)."""
        return d if self.period is None else M.minimum_image(d, self.period)


def packing_from_final(final: dict) -> Packing3D:
    """The analysis' view of a loaded 3-D final packing (exports.final.load_final3d; a run's arrays with
    finalnpz.RUN3D_LAYOUT's cluster_volume and cluster_union_volume take those, else mass / density and
    the union of each distinct clump shape, shapes3d.union_moments)."""
    pos = np.asarray(final["cluster_position"], dtype=np.float64)
    ep = np.asarray(final["element_position"], dtype=np.float64)
    er = np.asarray(final["element_radius"], dtype=np.float64)
    owner = np.asarray(final["element_cluster"], dtype=np.int64)
    start = np.asarray(final["cluster_start"], dtype=np.int64)
    n = len(pos)
    density = float(final["density"])
    if not density > 0:
        raise ValueError(f"density = {density!r}: a grain's volume is its mass / density, so it must be > 0")
    for key, shape in ((k, (n,)) for k in ("cluster_volume", "cluster_union_volume")):
        if key in final and np.shape(final[key]) != shape:
            raise ValueError(f"{key} has shape {np.shape(final[key])}, expected {shape}")
    volume = np.asarray(final["cluster_volume"], dtype=np.float64) if "cluster_volume" in final \
        else np.asarray(final["cluster_mass"], dtype=np.float64) / density
    single = np.bincount(owner, minlength=n) == 1
    union = np.zeros(n)
    union[single] = 4.0 / 3.0 * math.pi * er[start[single]] ** 3
    if "cluster_union_volume" in final:
        union = np.asarray(final["cluster_union_volume"], dtype=np.float64)
    elif not np.all(single):
        reps, index = clump_shapes(final)
        for s, c in enumerate(reps):
            if single[c]:
                continue
            a, b = start[c], final["cluster_end"][c]
            union[index == s] = union_moments(final["element_offset"][a:b], er[a:b]).volume
    lo = np.minimum.reduceat(ep - er[:, None], start, axis=0)
    hi = np.maximum.reduceat(ep + er[:, None], start, axis=0)
    reach = np.maximum.reduceat(np.linalg.norm(ep - pos[owner], axis=1) + er, start)
    return Packing3D(final, pos, ep, er, er + np.asarray(final["element_coat"], dtype=np.float64), owner,
                     volume, union, single, lo, hi, float(np.mean(2.0 * reach)),
                     _wall_rows(final["walls"]))


def _wall_rows(walls) -> np.ndarray:
    """The wall rows (k, 8) or, with a cone, (k, 9) (finalnpz.WALL3D_COLUMNS)."""
    walls = np.asarray(walls, dtype=np.float64)
    return walls.reshape(-1, walls.shape[-1] if walls.ndim == 2 and walls.shape[-1] == 9 else 8)


def optional_arrays(raw: dict, final: dict) -> dict:
    """The arrays of finalnpz.RUN3D_LAYOUT and CONTACT3D_LAYOUT in `raw` (a 3-D final.npz's) beside its
    checked FINAL3D_LAYOUT arrays `final`, checked in turn: their shapes, the contacts all three or none,
    their element indices within the elements and walls. ValueError naming the key otherwise."""
    sizes = {"n": len(final["cluster_position"]), "m": len(final["element_position"])}
    if "contact_pairs" in raw:
        sizes["c"] = len(raw["contact_pairs"])
    contacts = [k for k in CONTACT3D_LAYOUT if k in raw]
    if contacts and len(contacts) != len(CONTACT3D_LAYOUT):
        raise ValueError(f"holds {', '.join(contacts)} but not all of {', '.join(CONTACT3D_LAYOUT)}")
    out = {}
    for key, layout in (RUN3D_LAYOUT | CONTACT3D_LAYOUT).items():
        if key not in raw:
            continue
        shape = tuple(sizes.get(dim, dim) for dim in layout)
        if np.shape(raw[key]) != shape:
            raise ValueError(f"{key} has shape {np.shape(raw[key])}, expected {shape}")
        out[key] = np.asarray(raw[key])
    if contacts:
        pairs = out["contact_pairs"].astype(np.int64)
        k = len(final["walls"])
        bad = np.flatnonzero((pairs[:, 0] < 0) | (pairs[:, 0] >= sizes["m"]) | (pairs[:, 1] >= sizes["m"])
                             | (pairs[:, 1] < -k))
        if bad.size:
            raise ValueError(f"contact_pairs[{bad[0]}] = {pairs[bad[0]].tolist()}: allowed are element indices "
                             f"0 .. {sizes['m'] - 1} and walls -1 .. -{k}")
        out["contact_pairs"] = pairs
    return out


# ------------------------------------------------------------------ solid fraction of boxes
def box_fraction(p: Packing3D, lo, hi) -> tuple[float, float]:
    """Solid fraction of the box [lo, hi] (m) and its standard error (0 for sphere grains: exact).

    One-sphere grains: the exact part of the sphere inside (measure3d.sphere_box_volume), scaled
    to the grain's volume; the others: measure3d.window_solid_fraction_clusters.
    A periodic packing's grains count with their images one period either way (a box at most one
    period wide: measure3d.periodic_images).
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    box = float(np.prod(hi - lo))
    el = p.single[p.element_cluster]
    centres, src = M.periodic_images(p.element_position[el], p.period)
    grain = p.element_cluster[el][src]
    part = M.sphere_box_volume(centres, p.element_radius[el][src], lo, hi)
    phi = float(np.sum(part * p.volume[grain] / p.union_volume[grain])) / box
    se = 0.0
    if not np.all(el):
        clumps = np.flatnonzero(~p.single)
        renumber = np.full(p.n_grains, -1)
        renumber[clumps] = np.arange(len(clumps))
        phi_c, se = M.window_solid_fraction_clusters(p.element_position[~el], p.element_radius[~el],
                                                     renumber[p.element_cluster[~el]], lo, hi,
                                                     p.union_volume[clumps], p.volume[clumps], period=p.period)
        phi += phi_c
    return phi, se


# ------------------------------------------------------------------ solid volume in a vertical cylinder
def disk_lens_area(s, e, rho) -> np.ndarray:
    """Area of a disk of radius s, its centre e from the centre of a disk of radius rho, inside that disk.

    The circle-circle intersection: s^2 acos((e^2 + s^2 - rho^2) / (2 e s)) + rho^2 acos((e^2 + rho^2 - s^2)
    / (2 e rho)) - sqrt((-e + s + rho)(e + s - rho)(e - s + rho)(e + s + rho)) / 2 where they cross,
    pi s^2 inside, pi rho^2 covering, 0 apart.
    """
    s, e, rho = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (s, e, rho)))
    inside, covers, apart = e + s <= rho, e + rho <= s, e >= s + rho
    with np.errstate(invalid="ignore", divide="ignore"):
        c1 = np.clip((e * e + s * s - rho * rho) / (2.0 * e * s), -1.0, 1.0)
        c2 = np.clip((e * e + rho * rho - s * s) / (2.0 * e * rho), -1.0, 1.0)
        k = np.sqrt(np.clip((-e + s + rho) * (e + s - rho) * (e - s + rho) * (e + s + rho), 0.0, None))
        lens = s * s * np.arccos(c1) + rho * rho * np.arccos(c2) - 0.5 * k
    return np.where(inside, math.pi * s * s, np.where(covers, math.pi * rho * rho,
                                                       np.where(apart, 0.0, np.nan_to_num(lens))))


_CYL_X, _CYL_W = np.polynomial.legendre.leggauss(CYLINDER_NODES)
_CYL_PHI = 0.5 * math.pi * (_CYL_X + 1.0)
_CYL_S = 0.5 * (1.0 - np.cos(_CYL_PHI))                       # u = a + (b - a)(1 - cos phi) / 2
_CYL_SW = 0.25 * math.pi * np.sin(_CYL_PHI) * _CYL_W          # du / dphi dphi, per unit length


def sphere_cylinder_volume(centres, radii, axis_xy, rho: float, z0: float, z1: float) -> np.ndarray:
    """Volume (n,) of each sphere inside the vertical cylinder of radius rho about axis_xy between the
    heights z0 and z1, m^3: int A(z) dz, A the lens area of the slice (`disk_lens_area`), by
    CYLINDER_NODES-point Gauss-Legendre on the pieces between the heights where A's formula changes
    (the slice's radius reaching |rho - e| or rho + e, e the centre's distance from the axis), each
    piece mapped by u = a + (b - a)(1 - cos phi)/2 so the square-root branches at its ends are smooth.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    e = np.hypot(c[:, 0] - axis_xy[0], c[:, 1] - axis_xy[1])
    ua, ub = np.maximum(z0 - c[:, 2], -r), np.minimum(z1 - c[:, 2], r)
    out = np.zeros(len(r))
    whole = (e + r <= rho) & (ua <= -r) & (ub >= r)
    out[whole] = 4.0 / 3.0 * math.pi * r[whole] ** 3
    cut = np.flatnonzero(~whole & (ub > ua) & (e - r < rho))
    if len(cut) == 0:
        return out
    rr, ee, a, b = r[cut, None], e[cut, None], ua[cut, None], ub[cut, None]
    with np.errstate(invalid="ignore"):
        t = np.sqrt(rr * rr - np.concatenate([np.abs(rho - ee), rho + ee], axis=1) ** 2)   # NaN: never reached
    br = np.concatenate([t, -t], axis=1)
    pts = np.sort(np.concatenate([a, b, np.where(np.isnan(br), a, np.clip(br, a, b))], axis=1), axis=1)
    lo, hi = pts[:, :-1, None], pts[:, 1:, None]
    u = lo + (hi - lo) * _CYL_S                                  # (spheres, pieces, nodes)
    slice_r = np.sqrt(np.clip(rr[:, :, None] ** 2 - u * u, 0.0, None))
    area = disk_lens_area(slice_r, ee[:, :, None], rho)
    out[cut] = np.sum(area * (hi - lo) * _CYL_SW, axis=(1, 2))
    return out


def clump_cylinder_volumes(p: Packing3D, axis_xy, radii_out, z0: float, z1: float,
                           lines_per_radius: float = M.WINDOW_LINES, shifts: int = M.WINDOW_SHIFTS,
                           seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Solid volume of the glued-sphere grains inside vertical cylinders of the radii `radii_out` (k,) about
    axis_xy between the heights z0 and z1, and its standard error, m^3 (each grain counted at its volume
    over its union's). Vertical lines, one at a uniformly random point of each square cell (side the
    grain's smallest radius / lines_per_radius) over each grain's footprint: along a line the union of
    its elements' chords clipped to [z0, z1] is exact (shapes3d.interval_union_moments), so each of the
    `shifts` draws is unbiased; a line counts for the cylinders it lies in."""
    from .shapes3d import interval_union_moments
    radii_out = np.asarray(radii_out, dtype=np.float64)
    rng = np.random.default_rng(seed)
    draws = np.zeros((shifts, len(radii_out)))
    x, r = p.element_position, p.element_radius
    start, end = p.final["cluster_start"], p.final["cluster_end"]
    for g in np.flatnonzero(~p.single):
        xe, re = x[start[g]:end[g]], r[start[g]:end[g]]
        if p.lo[g, 2] >= z1 or p.hi[g, 2] <= z0:
            continue
        h = float(np.min(re)) / lines_per_radius
        nx, ny = (max(1, int(math.ceil((p.hi[g, k] - p.lo[g, k]) / h))) for k in (0, 1))
        scale = p.volume[g] / p.union_volume[g] * h * h
        px = (p.lo[g, 0] + (np.arange(nx)[None, :, None] + rng.random((shifts, nx, ny))) * h).reshape(shifts, -1)
        py = (p.lo[g, 1] + (np.arange(ny)[None, None] + rng.random((shifts, nx, ny))) * h).reshape(shifts, -1)
        w2 = re ** 2 - (px[..., None] - xe[:, 0]) ** 2 - (py[..., None] - xe[:, 1]) ** 2      # (shifts, lines, k)
        w = np.sqrt(np.clip(w2, 0.0, None))
        s0 = np.where(w2 > 0, np.clip(xe[:, 2] - w, z0, z1), z0).reshape(-1, len(re))
        s1 = np.where(w2 > 0, np.clip(xe[:, 2] + w, z0, z1), z0).reshape(-1, len(re))
        length = interval_union_moments(s0, s1, 1)[:, 0].reshape(shifts, -1)
        rho = np.hypot(px - axis_xy[0], py - axis_xy[1])
        for t in range(shifts):          # each cylinder's lines: those nearer the axis than its radius
            order = np.argsort(rho[t])
            total = np.concatenate([[0.0], np.cumsum(length[t, order])])
            draws[t] += scale * total[np.searchsorted(rho[t, order], radii_out, "left")]
    return draws.mean(axis=0), draws.std(axis=0, ddof=1) / math.sqrt(shifts)


# ------------------------------------------------------------------ container, surface, window
def container(p: Packing3D) -> dict:
    """The bed's lateral bounds, floor and lid from its wall rows, m.

    box: [[xlo, xhi], [ylo, yhi]] of the innermost axis-aligned side planes (a side without one:
    the grains' extent, `open` names it); cylinder: (cx, cy, R) of a vertical cylinder, or None;
    floor: the innermost plane facing +z (else the grains' lowest point); lid: one facing -z, or None.
    A hopper (an upright cone coaxial with the cylinder, kind 2): funnel_rim, the height where the
    cone meets the mantle, apex z + R / tan(half angle), is the floor of the packed region the
    window and the profiles read (the cylinder part, above the cone); None without one.
    """
    b = wall_bounds(p.walls) if len(p.walls) else np.full((3, 2), np.nan)
    cyl = None
    for kind, px, py, pz, ux, uy, uz, radius in p.walls[:, :8].tolist():
        if kind == 1 and abs(abs(uz) - 1.0) <= AXIS_TOLERANCE and (cyl is None or radius < cyl[2]):
            cyl = (px, py, radius)
    planes = np.full((2, 2), np.nan)
    for kind, *pt, ux, uy, uz, radius in p.walls[:, :8].tolist():
        u = np.array([ux, uy, uz])
        axis = int(np.argmax(np.abs(u)))
        if kind == 0 and axis < 2 and abs(abs(u[axis]) - 1.0) <= AXIS_TOLERANCE:
            side = 0 if u[axis] > 0 else 1
            old = planes[axis, side]
            inner = max(old, pt[axis]) if side == 0 else min(old, pt[axis])
            planes[axis, side] = pt[axis] if np.isnan(old) else inner
    box = planes.copy()
    if p.period is not None:   # a periodic axis spans its period, [0, L)
        for a in np.flatnonzero(p.period[:2] > 0):
            box[a] = (0.0, p.period[a])
    grains = np.stack([p.lo.min(axis=0)[:2], p.hi.max(axis=0)[:2]], axis=1)
    if cyl is not None:
        circle = np.array([[cyl[0] - cyl[2], cyl[0] + cyl[2]], [cyl[1] - cyl[2], cyl[1] + cyl[2]]])
        box = np.where(np.isnan(box), circle, box)
    open_sides = [f"{'xy'[a]} {('low', 'high')[s]}" for a in range(2) for s in range(2) if np.isnan(box[a, s])]
    box = np.where(np.isnan(box), grains, box)
    floor = float(b[2, 0]) if np.isfinite(b[2, 0]) else float(p.lo[:, 2].min())
    lid = float(b[2, 1]) if np.isfinite(b[2, 1]) else None
    rim = None
    for row in (p.walls[p.walls[:, 0] == 2] if cyl is not None and p.walls.shape[1] == 9 else ()):
        if abs(row[6] - 1.0) <= AXIS_TOLERANCE and math.hypot(row[1] - cyl[0], row[2] - cyl[1]) <= AXIS_TOLERANCE:
            rim = float(row[3] + cyl[2] / math.tan(row[8]))
            floor = max(floor, rim)
    return {"box": box, "planes": planes, "cylinder": cyl, "floor": floor, "lid": lid, "open": open_sides,
            "funnel_rim": rim}


def _edges(lo: float, hi: float, width: float) -> np.ndarray:
    return np.linspace(lo, hi, max(1, int(math.ceil((hi - lo) / width - 1e-9))) + 1)


def surface_grid(p: Packing3D, x_range, y_range, column: float | None = None) -> dict:
    """The free surface over [x_range] x [y_range] (m): in square-ish columns of about `column` (m,
    default COLUMN d), the highest top of any grain whose bounding box overlaps the column; a
    column no grain reaches has the bed's lowest point (the 2-D `analysis.surface_profile`). Along a
    periodic axis the grains' images one period either way reach the columns too (a grain whose
    centre lies just before the seam covers the columns just after it)."""
    w = COLUMN * p.size if column is None else float(column)
    ex, ey = _edges(*x_range, w), _edges(*y_range, w)
    nx, ny = len(ex) - 1, len(ey) - 1
    bottom = float(p.lo[:, 2].min())
    lo, hi = p.lo, p.hi
    period = p.period
    for axis in range(2) if period is not None else ():
        if period[axis] > 0:
            shift = np.zeros(3)
            shift[axis] = period[axis]
            lo, hi = np.concatenate([lo, lo - shift, lo + shift]), np.concatenate([hi, hi - shift, hi + shift])
    inside = (hi[:, 0] > ex[0]) & (lo[:, 0] < ex[-1]) & (hi[:, 1] > ey[0]) & (lo[:, 1] < ey[-1])
    i0 = np.clip(np.searchsorted(ex, lo[inside, 0], "right") - 1, 0, nx - 1)
    i1 = np.clip(np.searchsorted(ex, hi[inside, 0], "left") - 1, 0, nx - 1)
    j0 = np.clip(np.searchsorted(ey, lo[inside, 1], "right") - 1, 0, ny - 1)
    j1 = np.clip(np.searchsorted(ey, hi[inside, 1], "left") - 1, 0, ny - 1)
    top = hi[inside, 2]
    height = np.full(nx * ny, bottom)
    for g in range(len(top)):
        cols = (np.arange(i0[g], i1[g] + 1)[:, None] * ny + np.arange(j0[g], j1[g] + 1)[None]).ravel()
        height[cols] = np.maximum(height[cols], top[g])
    return {"x_edges_m": ex, "y_edges_m": ey, "height_m": height.reshape(nx, ny), "bottom_m": bottom}


def clear_box(p: Packing3D, margin: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The window [lo, hi] (m) `margin` (m) clear of the side walls (a vertical cylinder: the square
    inscribed in the circle of radius R - margin), the floor, a lid and the free surface over the
    window's footprint widened by the margin (`surface_grid`; in a cylinder its columns wholly inside
    the mantle); None when it has no volume."""
    c = container(p)
    box = c["box"].copy()
    side = np.ones(2) if p.period is None else (p.period[:2] == 0).astype(float)   # no wall across a period
    lo_xy, hi_xy = box[:, 0] + side * margin, box[:, 1] - side * margin
    if c["cylinder"] is not None:
        cx, cy, radius = c["cylinder"]
        half = (radius - margin) / math.sqrt(2.0)
        lo_xy = np.maximum(lo_xy, [cx - half, cy - half])
        hi_xy = np.minimum(hi_xy, [cx + half, cy + half])
    if np.any(hi_xy <= lo_xy):
        return None
    reach_lo, reach_hi = np.maximum(lo_xy - margin, box[:, 0]), np.minimum(hi_xy + margin, box[:, 1])
    surf = surface_grid(p, (reach_lo[0], reach_hi[0]), (reach_lo[1], reach_hi[1]))
    height = surf["height_m"]
    if c["cylinder"] is not None:   # only the columns wholly inside the mantle bound the window
        cx, cy, radius = c["cylinder"]
        ex, ey = surf["x_edges_m"], surf["y_edges_m"]
        fx = np.maximum(np.abs(ex[:-1] - cx), np.abs(ex[1:] - cx))
        fy = np.maximum(np.abs(ey[:-1] - cy), np.abs(ey[1:] - cy))
        height = np.where(np.hypot(fx[:, None], fy[None]) <= radius, height, np.inf)
    top = float(np.min(height)) - margin
    if c["lid"] is not None:
        top = min(top, c["lid"] - margin)
    z0 = c["floor"] + margin
    if not top > z0:
        return None
    return np.array([lo_xy[0], lo_xy[1], z0]), np.array([hi_xy[0], hi_xy[1], top])


def slab_fractions(p: Packing3D, lo, hi, edges) -> tuple[np.ndarray, np.ndarray]:
    """Solid fraction (and standard error) of the horizontal slabs of [lo, hi] cut at heights `edges`, m."""
    out = [box_fraction(p, [lo[0], lo[1], a], [hi[0], hi[1], b]) for a, b in zip(edges[:-1], edges[1:])]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out])


class NoWindow(ValueError):
    """No box of at least a grain size each way fits the bed inside its container: the bulk phi is
    refused (a hopper's bed in its cone; the caller names where to give a window)."""


def _cone_row(p: Packing3D, c: dict) -> np.ndarray | None:
    """The cone row of a hopper (container's funnel_rim set), else None."""
    if c["funnel_rim"] is None:
        return None
    return p.walls[p.walls[:, 0] == 2][0]


def cone_clear_box(p: Packing3D, margin: float) -> tuple[np.ndarray, np.ndarray] | None:
    """A hopper's window in its cone: `cone_box` `margin` (m) clear of the cone and the outlet, its
    top `margin` below the measured free surface (and a lid); None when it has no volume.

    The free surface in a cone: the highest z at which every `surface_grid` column wholly inside the
    cone's section at z (at most the mantle's) reaches z -- the columns beyond where the surface
    meets the wall hold no grain, and those inside the section below it all count."""
    c = container(p)
    row = _cone_row(p, c)
    cx, cy, radius = c["cylinder"]
    reach = radius
    surf = surface_grid(p, (cx - reach, cx + reach), (cy - reach, cy + reach))
    ex, ey = surf["x_edges_m"], surf["y_edges_m"]
    fx = np.maximum(np.abs(ex[:-1] - cx), np.abs(ex[1:] - cx))
    fy = np.maximum(np.abs(ey[:-1] - cy), np.abs(ey[1:] - cy))
    far, height = np.hypot(fx[:, None], fy[None]).ravel(), surf["height_m"].ravel()
    surface = None
    for z in np.unique(height)[::-1]:
        inside = far <= min((z - row[3]) * math.tan(row[8]), radius)
        if np.any(inside) and np.min(height[inside]) >= z:
            surface = float(z)
            break
    if surface is None:
        return None
    top = surface - margin
    if c["lid"] is not None:
        top = min(top, c["lid"] - margin)
    return cone_box(row, margin, top, radius - margin)


def window_fraction3d(p: Packing3D, lo, hi, bin_size: float | None = None) -> dict:
    """The solid fraction of the box [lo, hi] (m) with its standard error: the mean of equal slabs of
    about `bin_size` (m, default d) tiling it (exactly the box's phi), phi_se their standard error
    (std / sqrt(n); None for one slab) combined with the clusters' quadrature error."""
    lo, hi = (np.asarray(v, dtype=np.float64) for v in (lo, hi))
    b = p.size if bin_size is None else float(bin_size)
    n = max(1, int(round((hi[2] - lo[2]) / b)))
    edges = np.linspace(lo[2], hi[2], n + 1)
    phi, se = slab_fractions(p, lo, hi, edges)
    quad = float(np.sqrt(np.sum(se ** 2))) / n
    spread = float(np.std(phi, ddof=1) / math.sqrt(n)) if n > 1 else None
    total_se = None if spread is None else math.hypot(spread, quad)
    return {"lo_m": lo, "hi_m": hi, "phi": float(np.mean(phi)), "phi_se": total_se,
            "phi_quadrature_se": quad, "bins": n, "edges_m": edges, "phi_bins": phi, "grain_size_m": p.size,
            "volume_method": "exact sphere-box volumes" if np.all(p.single)
            else "exact for spheres, clusters' unions on stratified lines (standard error)"}


def given_window(p: Packing3D, box, source: str, why: str, margin: float = DEFAULT_MARGIN,
                 bin_size: float | None = None) -> dict:
    """The window [x0, y0, z0, width, depth, height] (m) measured as given: `source` "asked" (analyze's
    --window) or "run" (the run's measure.window), `why` the sentence saying so; margin (grain
    sizes) only marks the wall profile's shells beyond it."""
    box = np.asarray(box, dtype=np.float64).reshape(-1)
    if box.size != 6 or not np.all(np.isfinite(box)) or not np.all(box[3:] > 0):
        raise ValueError(f"window {box.tolist()}: must be [x0, y0, z0, width, depth, height] in m, "
                         "the sizes > 0")
    return window_fraction3d(p, box[:3], box[:3] + box[3:], bin_size) | {
        "margin_grains": float(margin), "margin_m": float(margin * p.size), "fallback": False,
        "source": source, "why": why, "note": why}


def default_window(p: Packing3D, margin: float = DEFAULT_MARGIN, bin_size: float | None = None) -> dict:
    """The default window and its solid fraction with standard error (the 2-D `analysis.default_window`).

    The box `margin` grain sizes clear of the walls and the free surface (`clear_box`); a hopper
    whose bed lies in its cone, below the rim: the largest box in the cone as clear of it, the outlet
    and the surface (`cone_clear_box`). A bed too small for a box of at least one grain size each
    way (in a cone, CONE_BOX_SIDE) falls back to half the margin, then none; then a box or cylinder
    bed to the whole bed inside the walls (`_whole_bed`: in a cylinder the inscribed square), and a
    hopper's is refused (NoWindow: no box that size fits inside its cone). phi and its error: `window_fraction3d`.
    source: "default" at the asked margin, else "fallback"; why: the sentence saying which.
    """
    if not margin >= 0:
        raise ValueError(f"window margin must be >= 0 grain sizes, got {margin}")
    d = p.size
    c = container(p)
    hopper = _cone_row(p, c) is not None
    rect, used, where = None, margin, "box"
    for used in (margin, 0.5 * margin, 0.0):
        for where, find, side in (("box", clear_box, 1.0), ("cone", cone_clear_box if hopper else None, CONE_BOX_SIDE)):
            rect = find(p, used * d) if find is not None else None
            if rect is not None and np.all(rect[1] - rect[0] >= side * d):
                break
            rect = None
        if rect is not None:
            break
    fallback = used != margin or rect is None
    if rect is None and hopper:
        raise NoWindow(f"the bed lies in the hopper's cone and no box of {CONE_BOX_SIDE:g} grain sizes a side "
                       f"(d = {d:.4g} m) fits inside the cone below its free surface, even without a margin: "
                       "give the box to measure, --window x0 y0 z0 width depth height (m)")
    if rect is None:
        used = 0.0
        rect = clear_box(p, 0.0) or _whole_bed(p, c)
        note = ("no box of at least one grain size fits even without a margin: "
                "the whole bed below its lowest surface column")
    elif fallback:
        note = f"the bed is too small for a {margin:g}-grain margin: {used:g} grain sizes used"
    elif where == "cone":
        note = (f"the largest box in the hopper's cone {margin:g} grain sizes clear of the cone, the outlet "
                "and the free surface (the bed lies below the rim)")
    else:
        under_lid = c["lid"] is not None and rect[1][2] >= c["lid"] - used * d - 1e-9 * d   # the lid bounds it
        note = (f"the box {margin:g} grain sizes clear of the side walls, the floor and "
                + ("the lid" if under_lid else "the free surface"))
    if fallback and where == "cone":
        note += " (in the hopper's cone)"
    return window_fraction3d(p, rect[0], rect[1], bin_size) | {
        "margin_grains": float(used), "margin_m": float(used * d), "fallback": bool(fallback),
        "source": "fallback" if fallback else "default", "why": note, "note": note}


def _whole_bed(p: Packing3D, c: dict) -> tuple[np.ndarray, np.ndarray]:
    """The grains' extent inside the walls: across, clipped to the side planes' box (in a cylinder,
    to its inscribed square, never the bounding one), at most the period along a periodic axis (the
    images count once); up, the grains' lowest point to their highest top."""
    lo, hi = p.lo.min(axis=0), p.hi.max(axis=0)
    box = c["box"]
    lo_xy, hi_xy = np.maximum(lo[:2], box[:, 0]), np.minimum(hi[:2], box[:, 1])
    if c["cylinder"] is not None:
        cx, cy, radius = c["cylinder"]
        half = radius / math.sqrt(2.0)
        lo_xy, hi_xy = np.maximum(lo_xy, [cx - half, cy - half]), np.minimum(hi_xy, [cx + half, cy + half])
    lo, hi = np.array([*lo_xy, lo[2]]), np.array([*hi_xy, hi[2]])
    if p.period is not None:
        lo, hi = (np.where(p.period > 0, edge, v) for v, edge in zip((lo, hi), (0.0, p.period)))
    return lo, hi


# ------------------------------------------------------------------ profiles
def height_profile(p: Packing3D, window: dict, bin_size: float | None = None) -> dict:
    """phi against height over the window's footprint, floor to the highest grain top: the window's
    own slabs, and slabs of `bin_size` (m, default d) below and above it (the end ones cut at the floor
    and the top)."""
    lo, hi, e = window["lo_m"], window["hi_m"], window["edges_m"]
    b = p.size if bin_size is None else float(bin_size)
    bottom, top = container(p)["floor"], float(p.hi[:, 2].max())
    below = e[0] - b * np.arange(int(math.ceil((e[0] - bottom) / b - 1e-9)), 0, -1)
    above = e[-1] + b * np.arange(1, int(math.ceil((top - e[-1]) / b - 1e-9)) + 1)
    edges = np.concatenate([below, e, above])
    if len(below):
        edges[0] = bottom
    if len(above):
        edges[-1] = top
    phi, se = slab_fractions(p, lo, hi, edges)
    in_window = (edges[:-1] >= e[0] - 1e-12 * b) & (edges[1:] <= e[-1] + 1e-12 * b)
    return {"edges_m": edges, "phi": phi, "phi_se": se, "in_window": in_window,
            "footprint_m": [[float(lo[0]), float(hi[0])], [float(lo[1]), float(hi[1])]]}


def wall_profile(p: Packing3D, window: dict, bin_size: float | None = None) -> dict | None:
    """phi against the distance s to the nearest side wall, over the window's heights: a hopper's (a
    cylinder with a cone) by `nearest_wall_profile`; a plain cylinder's by `cylinder_wall_profile`; for
    a bed in a box of four side planes (None otherwise): shells between the boxes shrunk by s_k and s_k+1,
    from the walls to the centre (edges every `bin_size`, m, default WALL_BIN d, and at the window's
    margin, so the shells beyond the margin tile the window). phi_k = (solid volume in box(s_k) -
    in box(s_k+1)) / (the shell's volume); `volume_m3` the shells' volumes."""
    c = container(p)
    if _cone_row(p, c) is not None:
        return nearest_wall_profile(p, window, c, bin_size)
    if c["cylinder"] is not None and np.any(np.isnan(c["planes"])):
        return cylinder_wall_profile(p, window, c["cylinder"], bin_size)
    if np.any(np.isnan(c["planes"])):
        return None
    box = c["planes"]
    half = 0.5 * float(np.min(box[:, 1] - box[:, 0]))
    b = WALL_BIN * p.size if bin_size is None else float(bin_size)
    s = np.unique(np.concatenate([np.arange(0.0, half, b), [min(window["margin_m"], half), half]]))
    z0, z1 = window["lo_m"][2], window["hi_m"][2]
    solid, err = [], []
    for sk in s:
        lo, hi = np.array([box[0, 0] + sk, box[1, 0] + sk, z0]), np.array([box[0, 1] - sk, box[1, 1] - sk, z1])
        if np.any(hi[:2] <= lo[:2]):
            solid.append(0.0)
            err.append(0.0)
            continue
        phi, se = box_fraction(p, lo, hi)
        v = float(np.prod(hi - lo))
        solid.append(phi * v)
        err.append(se * v)
    vol = np.array([max(float(np.prod(box[:, 1] - box[:, 0] - 2 * sk)), 0.0) for sk in s]) * (z1 - z0)
    shell = vol[:-1] - vol[1:]
    solid, err = np.array(solid), np.array(err)
    return {"distance_edges_m": s, "phi": (solid[:-1] - solid[1:]) / shell,
            "phi_se": np.hypot(err[:-1], err[1:]) / shell, "volume_m3": shell,
            "beyond_margin": s[:-1] >= window["margin_m"] - 1e-12 * b, "wall": "box",
            "distance_to": WALL_DISTANCE["box"]}


def cylinder_wall_profile(p: Packing3D, window: dict, cylinder, bin_size: float | None = None) -> dict:
    """phi against the distance s = R - rho to a vertical cylinder's mantle, over the window's heights:
    shells between the coaxial cylinders of radii R - s_k (edges every `bin_size`, m, default WALL_BIN d,
    out to the axis). One-sphere grains exactly (`sphere_cylinder_volume`), clusters on vertical lines
    (`clump_cylinder_volumes`, with its standard error)."""
    cx, cy, radius = cylinder
    b = WALL_BIN * p.size if bin_size is None else float(bin_size)
    s = np.unique(np.concatenate([np.arange(0.0, radius, b), [radius]]))
    rho = radius - s
    z0, z1 = window["lo_m"][2], window["hi_m"][2]
    el = p.single[p.element_cluster]
    grain = p.element_cluster[el]
    weight = p.volume[grain] / p.union_volume[grain]
    solid = np.array([float(np.sum(weight * sphere_cylinder_volume(p.element_position[el], p.element_radius[el],
                                                                     (cx, cy), ro, z0, z1))) for ro in rho])
    err = np.zeros(len(rho))
    if not np.all(p.single):
        extra, err = clump_cylinder_volumes(p, (cx, cy), rho, z0, z1)
        solid = solid + extra
    vol = math.pi * rho ** 2 * (z1 - z0)
    shell = vol[:-1] - vol[1:]
    return {"distance_edges_m": s, "phi": (solid[:-1] - solid[1:]) / shell,
            "phi_se": np.hypot(err[:-1], err[1:]) / shell, "volume_m3": shell,
            "beyond_margin": s[:-1] >= window["margin_m"] - 1e-12 * b, "wall": "cylinder",
            "distance_to": WALL_DISTANCE["cylinder"]}


def _side_rows(p: Packing3D) -> np.ndarray:
    """The wall rows bounding the bed sideways: all but the floor and the lid (planes facing +-z)."""
    flat = (p.walls[:, 0] == 0) & (np.abs(np.abs(p.walls[:, 6]) - 1.0) <= AXIS_TOLERANCE)
    return p.walls[~flat]


def _nearest_wall(x: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For points x (k, 3): inside every side wall row (each `_wall_geometry` distance > 0), and the
    distance to the nearest, m. A cone's surface ends at its rim on the cylinder's mantle, while
    bed3d.cone_geometry's runs on past it; where its closest point lies beyond the rim, outside the
    mantle, the segment to it crosses the mantle, which is then nearer: the minimum is the true one."""
    inside = np.ones(len(x), dtype=bool)
    near = np.full(len(x), np.inf)
    for row in rows:
        dist = _wall_geometry(x, row)[0]
        inside &= dist > 0
        near = np.minimum(near, dist)
    return inside, near


def _quadrature_box(p: Packing3D, c: dict, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """The horizontal box the interior between the heights z0 and z1 lies in: the container's box,
    narrowed to each upright cone's section at z1 (its radius (z1 - z_apex) tan a there)."""
    lo, hi = c["box"][:, 0].astype(np.float64), c["box"][:, 1].astype(np.float64)
    for row in p.walls[p.walls[:, 0] == 2] if p.walls.shape[1] == 9 else ():
        if abs(row[6] - 1.0) <= AXIS_TOLERANCE:
            reach = max(z1 - row[3], 0.0) * math.tan(row[8])
            lo, hi = np.maximum(lo, row[1:3] - reach), np.minimum(hi, row[1:3] + reach)
    return np.array([lo[0], lo[1], z0]), np.array([hi[0], hi[1], z1])


def nearest_wall_profile(p: Packing3D, window: dict, c: dict | None = None, bin_size: float | None = None,
                         per_grain: float = QUADRATURE_PER_GRAIN, max_points: int = QUADRATURE_MAX_POINTS,
                         seed: int = 0) -> dict:
    """phi against the distance s to the nearest wall the bed sees (a hopper's cone or its mantle,
    whichever is nearer at each point), over the window's heights, by a stratified quadrature.

    The box of `_quadrature_box` is cut into cubes of side h = d / per_grain (larger where that would
    exceed max_points cubes), one point at a uniformly random place in each (seeded); a point inside
    every side wall (floor and lid left out, as the other profiles leave them) is binned by its
    distance to the nearest one (`_nearest_wall`, `_wall_geometry`'s distances), edges every
    `bin_size` (m, default WALL_BIN d) from the wall out to the deepest point (the last bin up to 1.5
    of them, never a sliver). Per bin: `volume_m3`
    its points x h^3 (`volume_se_m3` the binomial error of that count over all the cubes); phi the
    mean over its points of the grains holding the point, each at its volume over its union's (a
    sphere: 1; a point in one grain's several elements counts once; periodic images do not apply),
    `phi_se` the binomial standard error sqrt(phi (1 - phi) / N_k) (for overlapping grains the sample's
    sqrt(var / N_k)).

    The error: phi_se <= 0.5 / sqrt(N_k), N_k = V_k / h^3; with h = d / 16 a shell of area A and width
    d / 8 holds 512 A / d^2 points, so phi_se <= 0.022 / sqrt(A / d^2) (0.0022 for A = 100 d^2). The
    binomial error is an upper bound: on the stratified grid only the cubes a sphere's surface cuts
    vary from draw to draw. The same for the volumes, whose true error comes from the cubes the walls cut.
    The deepest bins, where the section narrows, hold few points and read the few grains there.
    """
    c = container(p) if c is None else c
    b = WALL_BIN * p.size if bin_size is None else float(bin_size)
    z0, z1 = float(window["lo_m"][2]), float(window["hi_m"][2])
    lo, hi = _quadrature_box(p, c, z0, z1)
    span = hi - lo
    h = max(p.size / per_grain, float(np.prod(span) / max_points) ** (1.0 / 3.0))
    n = np.maximum(np.ceil(span / h - 1e-9), 1).astype(np.int64)
    step = span / n
    cell = float(np.prod(step))
    rows = _side_rows(p)
    rng = np.random.default_rng(seed)
    slot = np.full(tuple(n), -1, dtype=np.int64)
    ii, jj = np.meshgrid(np.arange(n[0]), np.arange(n[1]), indexing="ij")
    base = np.stack([ii, jj], axis=-1).reshape(-1, 2)
    points, dist, count = [], [], 0
    for k in range(n[2]):            # a layer of cubes at a time
        u = rng.random((len(base), 3))
        x = lo + (np.column_stack([base, np.full(len(base), k)]) + u) * step
        inside, near = _nearest_wall(x, rows)
        keep = np.flatnonzero(inside)
        slot[base[keep, 0], base[keep, 1], k] = count + np.arange(len(keep))
        count += len(keep)
        points.append(x[keep])
        dist.append(near[keep])
    if count == 0:
        raise ValueError(f"no point of the window's heights [{z0:g}, {z1:g}] m lies inside the walls: "
                         "no profile against the distance to the wall")
    x, dist = np.concatenate(points), np.concatenate(dist)
    top = float(dist.max())
    s = np.unique(np.concatenate([np.arange(0.0, top, b), [top]]))
    if len(s) > 2 and top - s[-2] < 0.5 * b:     # a sliver at the deepest point joins the bin before it
        s = np.delete(s, -2)
    if len(s) < 2:
        s = np.array([0.0, top])
    k_bin = np.clip(np.searchsorted(s, dist, side="right") - 1, 0, len(s) - 2)
    v = _grain_cover(p, x, slot, lo, step, n)
    points_k = np.bincount(k_bin, minlength=len(s) - 1)
    total = np.bincount(k_bin, v, minlength=len(s) - 1)
    square = np.bincount(k_bin, v * v, minlength=len(s) - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        phi = total / points_k
        se = np.sqrt(np.clip(square / points_k - phi * phi, 0.0, None) / points_k)
    grid = float(np.prod(n))
    frac = points_k / grid
    return {"distance_edges_m": s, "phi": phi, "phi_se": se, "volume_m3": points_k * cell,
            "volume_se_m3": np.sqrt(grid * frac * (1.0 - frac)) * cell, "points": points_k,
            "beyond_margin": s[:-1] >= window["margin_m"] - 1e-12 * b, "wall": "cone",
            "distance_to": WALL_DISTANCE["cone"], "quadrature_spacing_m": float(h), "seed": int(seed)}


def _grain_cover(p: Packing3D, x: np.ndarray, slot: np.ndarray, lo: np.ndarray, step: np.ndarray,
                 n: np.ndarray) -> np.ndarray:
    """For the quadrature's points x (its cubes' `slot`s, -1 outside the walls): the sum over the grains
    holding each point of the grain's volume over its union's (a point in several elements of one grain
    once). Each element visits the same block of cubes about it, in chunks of elements."""
    r = p.element_radius
    keep = np.flatnonzero(np.all(p.element_position + r[:, None] > lo, axis=1)
                          & np.all(p.element_position - r[:, None] < lo + n * step, axis=1))
    weight = p.volume / p.union_volume
    out = np.zeros(len(x))
    if len(keep) == 0:
        return out
    m = np.minimum(np.ceil(2.0 * float(r[keep].max()) / step).astype(np.int64) + 1, n)
    block = np.stack(np.meshgrid(*(np.arange(k) for k in m), indexing="ij"), axis=-1).reshape(-1, 3)
    chunk = max(1, 2_000_000 // len(block))
    hits = []
    for a in range(0, len(keep), chunk):
        e = keep[a:a + chunk]
        c, re = p.element_position[e], r[e]
        start = np.clip(np.floor((c - re[:, None] - lo) / step).astype(np.int64), 0, n - m)
        cells = start[:, None, :] + block[None]                               # (elements, block, 3)
        sl = slot[cells[..., 0], cells[..., 1], cells[..., 2]]
        ok = sl >= 0
        q = np.where(ok, sl, 0)
        inside = ok & (np.sum((x[q] - c[:, None, :]) ** 2, axis=2) < (re * re)[:, None])
        row, col = np.nonzero(inside)
        hits.append(sl[row, col] * p.n_grains + p.element_cluster[e[row]])
    key = np.unique(np.concatenate(hits))
    np.add.at(out, key // p.n_grains, weight[key % p.n_grains])
    return out


# ------------------------------------------------------------------ contacts
def _wall_geometry(x: np.ndarray, wall: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (m) of the points x (k, 3) from a wall row inside the bed, and the unit normals from the
    wall to them: a plane's signed distance (x - p).u; a cylinder's R - the distance from its axis; a
    cone's, bed3d.cone_geometry (the engine's closest point)."""
    if wall[0] == 2:
        return cone_geometry(x, wall)
    kind, px, py, pz, ux, uy, uz, radius = wall[:8].tolist()
    u, pt = np.array([ux, uy, uz]), np.array([px, py, pz])
    if kind == 0:
        return (x - pt) @ u, np.tile(u, (len(x), 1))
    rel = x - pt
    radial = rel - np.outer(rel @ u, u)
    rho = np.linalg.norm(radial, axis=1)
    return radius - rho, -radial / np.maximum(rho, 1e-300)[:, None]


def element_contacts(p: Packing3D, gap: float = M.CONTACT_GAP) -> np.ndarray:
    """Touching element pairs from the geometry (contact radii, radius + coat): (i, j), i < j, of different
    grains closer than (1 + gap)(rc_i + rc_j), and (i, -1 - w) for an element within (1 + gap) rc of wall w
    (`_wall_geometry`); the layout of final.npz's contact_pairs (finalnpz.CONTACT3D_LAYOUT)."""
    x, rc, g = p.element_position, p.contact_radius, p.element_cluster
    i, j = M.pairs_within(x, (1.0 + gap) * 2.0 * float(np.max(rc)) * (1.0 + 1e-12), p.period)
    keep = (g[i] != g[j]) & (np.linalg.norm(p.image(x[i] - x[j]), axis=1) < (1.0 + gap) * (rc[i] + rc[j]))
    out = [np.stack([i[keep], j[keep]], axis=1)]
    for w, row in enumerate(p.walls):
        hit = np.flatnonzero(_wall_geometry(x, row)[0] < (1.0 + gap) * rc)
        out.append(np.stack([hit, np.full(len(hit), -1 - w)], axis=1))
    return np.concatenate(out).astype(np.int64)


def contacts(p: Packing3D, gap: float = M.CONTACT_GAP) -> dict:
    """The packing's contacts: final.npz's contact_pairs and contact_force where it holds them (source
    "engine"), else `element_contacts` (source "geometry"). Overlaps delta = rc_i + rc_j - distance (a
    wall: rc - its distance), relative to the smaller element radius. Grain contacts: each grain pair
    (A, B), A < B, or grain and wall (A, -1 - w) once, its normal (from B to A) the normalised sum of its
    element pairs' normals; with forces, its normal force f_n the summed force on A along it, and it bears
    load where f_n > analysis.LOAD_FLOOR times the mean compressive f_n (else every touching one does)."""
    x, rc, r, g = p.element_position, p.contact_radius, p.element_radius, p.element_cluster
    stored = "contact_pairs" in p.final and "contact_force" in p.final
    pairs = np.asarray(p.final["contact_pairs"], dtype=np.int64).reshape(-1, 2) if stored else element_contacts(p, gap)
    force = np.asarray(p.final["contact_force"], dtype=np.float64).reshape(-1, 3) if stored else None
    i, j = pairs[:, 0], pairs[:, 1]
    wall = j < 0
    jj = np.where(wall, 0, j)
    vec = p.image(x[i] - x[jj])
    normal = np.zeros((len(pairs), 3))
    dist = np.linalg.norm(vec, axis=1)
    normal[~wall] = vec[~wall] / np.maximum(dist[~wall], 1e-300)[:, None]
    overlap = rc[i] + rc[jj] - dist
    for w in np.unique(-1 - j[wall]):
        on = np.flatnonzero(j == -1 - w)
        d, n = _wall_geometry(x[i[on]], p.walls[w])
        normal[on], overlap[on] = n, rc[i[on]] - d
    ratio = overlap / np.where(wall, r[i], np.minimum(r[i], r[jj]))
    a = g[i]
    b = np.where(wall, j, g[jj])
    flip = ~wall & (a > b)
    a, b = np.where(flip, b, a), np.where(flip, a, b)
    sign = np.where(flip, -1.0, 1.0)[:, None]
    nw = len(p.walls)
    key = a * (p.n_grains + nw + 1) + (b + nw + 1)
    uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)

    def total(v):
        return np.stack([np.bincount(inv, weights=v[:, k], minlength=len(uniq)) for k in range(3)], axis=1)
    nsum = total(sign * normal)
    grain_normal = nsum / np.maximum(np.linalg.norm(nsum, axis=1), 1e-300)[:, None]
    load = np.ones(len(uniq), dtype=bool)
    fn = None
    if force is not None:
        fn = np.einsum("ij,ij->i", total(sign * force), grain_normal)
        pushing = fn > 0.0
        floor = LOAD_FLOOR * float(np.mean(fn[pushing])) if np.any(pushing) else 0.0
        load = pushing & (fn > floor)
    return {"source": "engine" if stored else "geometry", "element_pairs": pairs, "element_overlap": overlap,
            "element_overlap_ratio": ratio, "wall": wall, "grain_pairs": np.stack([a[first], b[first]], axis=1),
            "grain_normal": grain_normal, "grain_fn": fn, "load_bearing": load}


def in_box(points, lo, hi) -> np.ndarray:
    return np.all((points >= lo) & (points < hi), axis=1)


def contact_network(p: Packing3D, c: dict, window: dict, min_contacts: int = M.RATTLER_CONTACTS_3D) -> dict:
    """Coordination of the window's grains (centres in the window): z (grain-grain contacts a grain, every
    touching one), rattlers (fewer than 4 load-bearing contacts with held grains or walls, measure3d.rattlers,
    over the whole bed), z_m (the non-rattlers' load-bearing contacts with non-rattlers), overlaps of their
    element contacts, fabric of their load-bearing grain-grain contact normals (each end in the window counted)."""
    n = p.n_grains
    win = in_box(p.position, window["lo_m"], window["hi_m"])
    pairs, normal, load = c["grain_pairs"], c["grain_normal"], c["load_bearing"]
    gg = pairs[:, 1] >= 0
    a, b = pairs[gg, 0], pairs[gg, 1]
    rat = M.rattlers(n, pairs[load], min_contacts)
    deg = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    held = ~rat[a] & ~rat[b] & load[gg]
    deg_m = np.bincount(a[held], minlength=n) + np.bincount(b[held], minlength=n)
    nwin, use = int(win.sum()), win & ~rat
    lb = load[gg]
    ends = np.concatenate([normal[gg][lb & win[a]], normal[gg][lb & win[b]]])
    fab = M.fabric_tensor(ends)
    ep, wall = c["element_pairs"], c["wall"]
    mine = win[p.element_cluster[ep[:, 0]]] | (~wall & win[p.element_cluster[np.where(wall, 0, ep[:, 1])]])
    gr, wr = c["element_overlap_ratio"][mine & ~wall], c["element_overlap_ratio"][mine & wall]
    lpairs = pairs[load]
    n_held = int(np.count_nonzero(~rat))
    lgg = lpairs[lpairs[:, 1] >= 0]
    return {"n_window": nwin, "rattler_contacts": int(min_contacts),
            "coordination_window": float(np.mean(deg[win])) if nwin else math.nan,
            "z_mechanical_window": float(np.mean(deg_m[use])) if np.any(use) else math.nan,
            "rattlers_window": int(np.count_nonzero(rat & win)),
            "rattler_fraction_window": float(np.mean(rat[win])) if nwin else math.nan,
            "coordination_bed": 2.0 * int(np.count_nonzero(gg)) / n,
            "z_mechanical_bed": 2.0 * int(np.count_nonzero(~rat[lgg[:, 0]] & ~rat[lgg[:, 1]])) / n_held
            if n_held else math.nan,
            "rattler_fraction_bed": float(np.mean(rat)),
            "coordination_distribution_window": np.bincount(deg[win]) / nwin if nwin else np.zeros(0),
            "grain_contacts": int(np.count_nonzero(gg)), "wall_contacts": int(np.count_nonzero(~gg)),
            "load_bearing_contacts": int(np.count_nonzero(load)),
            "overlaps": {"grain_mean_ratio": float(np.mean(gr)) if len(gr) else math.nan,
                         "grain_max_ratio": float(np.max(gr)) if len(gr) else math.nan,
                         "wall_mean_ratio": float(np.mean(wr)) if len(wr) else math.nan,
                         "wall_max_ratio": float(np.max(wr)) if len(wr) else math.nan,
                         "note": "delta / r over the window's grains' element contacts: delta = rc_i + rc_j - "
                                 "distance (contact radii, radius + coat; a wall: rc - its distance), r the "
                                 "smaller element radius"},
            "fabric_window": {k: fab[k] for k in ("tensor", "eigenvalues", "directions", "deviator",
                                                  "anisotropy", "n")},
            "rattler_mask": rat}


# ------------------------------------------------------------------ orientation, bond order, g(r)
def orientation(p: Packing3D, window: dict, bins: int = COS_BINS) -> dict | None:
    """Nematic order of the window's non-spherical grains' major axes (body x, exports.rigid3d.director):
    P2 and director (measure3d.nematic_order), and the density of |cos| of the axis to the vertical in
    `bins` bins over [0, 1] (1 everywhere for isotropic axes); None without such grains."""
    use = ~p.single & in_box(p.position, window["lo_m"], window["hi_m"])
    if not np.any(use):
        return None
    axes = director(p.final)[use]
    nem = M.nematic_order(axes)
    edges = np.linspace(0.0, 1.0, bins + 1)
    counts = np.histogram(np.abs(axes[:, 2]), bins=edges)[0]
    return {"n": int(use.sum()), "P2": nem["P2"], "director": nem["director"], "Q": nem["Q"],
            "cos_edges": edges, "cos_counts": counts, "cos_density": counts / (len(axes) / bins)}


def bond_order(p: Packing3D, window: dict, cutoff: float | None = None) -> dict:
    """Steinhardt Q4, Q6 of the window's grains' bonds (Steinhardt, Nelson & Ronchetti, PRB 28, 784 (1983):
    bonds to every centre within `cutoff`, m, default STEINHARDT_CUTOFF d; the mean Y_lm over the bonds
    from the window's grains, so grains beyond it with missing neighbours do not count), and the means
    and distributions of their local q6 and averaged qbar6 (measure3d.steinhardt)."""
    cut = STEINHARDT_CUTOFF * p.size if cutoff is None else float(cutoff)
    win = in_box(p.position, window["lo_m"], window["hi_m"])
    st = M.steinhardt(p.position, (4, 6), cutoff=cut, period=p.period)
    a, b, vec = M.bonds(p.position, cutoff=cut, period=p.period)
    keep = win[a]
    out = {"cutoff_m": cut, "n": int(win.sum()), "bonds_window": int(keep.sum()),
           "neighbours_mean": float(np.mean(st["neighbours"][win])) if np.any(win) else math.nan}
    edges = np.linspace(0.0, 1.0, Q_BINS + 1)
    for l in (4, 6):
        if np.any(keep):   # Q_l = sqrt(4 pi / (2l + 1) sum_m |Q_lm|^2), |Q_l,-m| = |Q_lm| (ibid., eq. 1.5)
            qlm = M.spherical_harmonics(l, vec[keep]).mean(axis=0)
            out[f"Q{l}"] = math.sqrt(4.0 * math.pi / (2 * l + 1)
                                     * float(abs(qlm[0]) ** 2 + 2.0 * np.sum(np.abs(qlm[1:]) ** 2)))
        else:
            out[f"Q{l}"] = math.nan
        for name in (f"q{l}", f"qbar{l}"):
            v = st[name][win]
            v = v[np.isfinite(v)]
            out[f"{name}_mean"] = float(np.mean(v)) if len(v) else math.nan
            if l == 6:
                out[f"{name}_counts"] = np.histogram(v, bins=edges)[0]
    out["q_edges"] = edges
    return out


def radial_distribution(p: Packing3D, region: dict, r_max: float | None = None, dr: float | None = None) -> dict | None:
    """g(r) of grain centres (measure3d.radial_distribution) in `region` (the bed clear of the walls
    and the surface, no margin): reference centres r_max inside it, number density phi / <V> of the
    reference box, peaks by workbench.analysis.rdf_peaks; r_max (default RDF_MAX d) shrinks to fit.
    None when the region has no room."""
    d = p.size
    lo, hi = region["lo_m"], region["hi_m"]
    dr = RDF_BIN * d if dr is None else float(dr)
    asked = RDF_MAX * d if r_max is None else float(r_max)
    r_max = min(asked, 0.5 * float(np.min(hi - lo)) - dr)
    r_max = math.floor(r_max / dr + 1e-9) * dr
    if r_max <= dr:
        return None
    ref = in_box(p.position, lo + r_max, hi - r_max)
    if not np.any(ref):
        return None
    phi_ref = box_fraction(p, lo + r_max, hi - r_max)[0]
    rho = phi_ref / float(np.mean(p.volume[ref]))
    g = M.radial_distribution(p.position, lo, hi, r_max, dr, number_density=rho)
    i, j = M.pairs_within(p.position, r_max)
    dist = np.linalg.norm(p.position[j] - p.position[i], axis=1)
    seen = np.concatenate([dist[ref[i]], dist[ref[j]]])
    dsum = np.histogram(seen, bins=g["edges_m"], weights=seen)[0]
    return {"edges_m": g["edges_m"], "g": g["g"], "counts": g["counts"], "n_reference": g["n_reference"],
            "number_density_m3": rho, "phi_reference": phi_ref, "r_max_m": float(g["edges_m"][-1]),
            "r_max_asked_m": asked, "bin_m": dr,
            "peaks": rdf_peaks(g["edges_m"], g["g"], g["counts"], dsum, g["n_reference"])}


# ------------------------------------------------------------------ everything
# ------------------------------------------------------------------ mixtures
def mixing(p: Packing3D, window: dict, cell: float | None = None) -> dict | None:
    """Lacey's mixing index of each grain group against the rest in the window's cells (Lacey, J. Appl.
    Chem. 4 (1954) 257; the index of Fan, Chen & Lai, Powder Technol. 61 (1990) 255):
    M = (sigma_0^2 - sigma^2) / (sigma_0^2 - sigma_R^2), with p the group's volume fraction of the
    window's grains, sigma^2 = sum_i V_i (c_i - p)^2 / sum_i V_i over the cells (c_i the group's volume
    fraction of cell i's grains, V_i their volume), sigma_0^2 = p (1 - p) (fully segregated: M = 0) and
    sigma_R^2 = p (1 - p) / N, N the mean count a non-empty cell (a random mixture: M ~ 1). Grains count
    by their centres; cubes of about `cell` (m, default MIX_CELL d) tile the window. None for fewer than
    two groups (final.npz's cluster_group; without it every grain is group 0) or empty groups.
    Also each group's mean centre height, m (segregation by size: the larger ones rise)."""
    group = np.asarray(p.final.get("cluster_group", np.zeros(p.n_grains, dtype=np.int64)), dtype=np.int64)
    lo, hi = np.asarray(window["lo_m"], dtype=np.float64), np.asarray(window["hi_m"], dtype=np.float64)
    x = p.position if p.period is None else \
        np.where(p.period > 0, lo + np.mod(p.position - lo, np.where(p.period > 0, p.period, 1.0)), p.position)
    inside = in_box(x, lo, hi)
    groups = np.unique(group[inside])
    if len(groups) < 2:
        return None
    size = MIX_CELL * p.size if cell is None else float(cell)
    n = np.maximum(1, np.round((hi - lo) / size).astype(np.int64))
    k = np.minimum(np.floor((x[inside] - lo) / ((hi - lo) / n)).astype(np.int64), n - 1)
    index = (k[:, 0] * n[1] + k[:, 1]) * n[2] + k[:, 2]
    vol, g = p.volume[inside], group[inside]
    count = np.bincount(index, minlength=int(np.prod(n)))
    total = np.bincount(index, weights=vol, minlength=len(count))
    full = count > 0
    lacey, fraction, height = [], [], []
    for q in groups:
        mine = np.bincount(index, weights=vol * (g == q), minlength=len(count))
        frac = float(np.sum(vol[g == q]) / np.sum(vol))
        c = mine[full] / total[full]
        sigma2 = float(np.sum(total[full] * (c - frac) ** 2) / np.sum(total[full]))
        s0 = frac * (1.0 - frac)
        s_r = s0 / float(np.mean(count[full]))
        lacey.append((s0 - sigma2) / (s0 - s_r) if s0 > s_r else math.nan)
        fraction.append(frac)
        height.append(float(np.mean(x[inside][g == q, 2])))
    return {"groups": [int(q) for q in groups], "lacey": lacey, "fraction": fraction, "mean_height_m": height,
            "cells": int(full.sum()), "grains_per_cell": float(np.mean(count[full])), "cell_m": float(size)}


def analyse(final: dict | Packing3D, margin: float = DEFAULT_MARGIN, bin_size: float | None = None,
            rdf_bin: float | None = None, rdf_max: float | None = None, friction: float | None = None,
            window: dict | tuple | None = None) -> dict:
    """Every item of the 3-D analysis of a loaded final packing (exports.final.load_final3d, or its
    `packing_from_final`), as a dict.

    margin: the window's clearance, grain sizes; bin_size: slab height, m (default d);
    rdf_bin, rdf_max: g(r)'s bin and range, m (default RDF_BIN d, RDF_MAX d); friction: the grains'
    (rattlers: fewer than 2 load-bearing contacts with friction, 4 without, analysis.rattler_threshold;
    None, unknown: frictional); window: the window to read (`given_window`'s, or a run's measure.window,
    [x0, y0, z0, width, depth, height], m), else `default_window`'s.
    """
    p = final if isinstance(final, Packing3D) else packing_from_final(final)
    win, c, net, orient, bo, mix, scalars = _structure(p, margin, bin_size, friction, window)
    notes = []
    hp = height_profile(p, win, bin_size)
    wp = wall_profile(p, win)
    if wp is None:
        notes.append("the bed is in neither a box of four side planes nor a vertical cylinder: "
                     "no profile against the distance to the wall")
    if orient is None:
        notes.append("no non-spherical grains in the window: orientation order does not apply")
    region = clear_box(p, 0.0)
    rdf = None if region is None else radial_distribution(p, {"lo_m": region[0], "hi_m": region[1]}, rdf_max, rdf_bin)
    if rdf is None:
        notes.append("g(r): the bed clear of walls and surface has no room for r_max: left out")
    if c["source"] == "geometry":
        notes.append("final.npz holds no contacts: contacts found from the overlaps (radius + coat), every "
                     "touching contact counted as load-bearing")
    notes.append("overlaps against depth (ICA Eq. (6)-(7)) and grain-size distributions are 2-D analyses")
    return {"dimension": 3, "n_grains": p.n_grains, "n_elements": len(p.element_radius), "grain_size_m": p.size,
            "grain_size_note": "d = mean of the grains' largest dimension (twice the bounding radius about the centre)",
            "container": {k: v for k, v in container(p).items()}, "window": win, "height_profile": hp,
            "wall_profile": wp,
            "contacts": net | {"source": c["source"], "forces_available": c["grain_fn"] is not None},
            "orientation": orient,
            "bond_order": bo, "mixing": mix, "rdf": rdf, "scalars": scalars, "notes": notes}


def cheap_scalars(final: dict | Packing3D, margin: float = DEFAULT_MARGIN, friction: float | None = None,
                  window: dict | tuple | None = None) -> dict:
    """`analyse`'s scalars alone (summary.json's `structure`), without the profiles and g(r) that
    only analyze's files show (a clump bed's profile against the wall distance is most of
    analyse's time: a window fraction of every grain's union on each nested box)."""
    p = final if isinstance(final, Packing3D) else packing_from_final(final)
    return _structure(p, margin, None, friction, window)[-1]


def _structure(p: Packing3D, margin: float, bin_size: float | None, friction: float | None, window):
    """The window and what the scalars read of it: (window, contacts, network, orientation, bond
    order, mixing, scalars)."""
    if window is not None and not isinstance(window, dict):
        window = given_window(p, window, "run", RUN_WINDOW_WHY, margin, bin_size)
    win = default_window(p, margin, bin_size) if window is None else window
    c = contacts(p)
    net = contact_network(p, c, win, rattler_threshold(friction, 3))
    orient = orientation(p, win)
    bo = bond_order(p, win)
    mix = mixing(p, win)
    scalars = {"phi_bulk": win["phi"], "phi_bulk_se": win["phi_se"], "phi_bulk_bins": win["bins"],
               "window_fallback": win["fallback"], "window_source": win["source"],
               "nematic_order": None if orient is None else orient["P2"],
               "nematic_director": None if orient is None else [float(v) for v in orient["director"]],
               "coordination": net["coordination_window"], "z_mechanical": net["z_mechanical_window"],
               "rattler_fraction": net["rattler_fraction_window"], "rattler_contacts": net["rattler_contacts"],
               "fabric_anisotropy": net["fabric_window"]["anisotropy"], "fabric_anisotropy_se": None,
               "Q4": bo["Q4"], "Q6": bo["Q6"], "qbar6_mean": bo["qbar6_mean"], "contacts_source": c["source"],
               "mixing_index": None if mix is None else float(np.mean(mix["lacey"]))}
    return win, c, net, orient, bo, mix, scalars


def profiles(result: dict) -> list[tuple]:
    """The 3-D profiles, each (name, edges, values, x_unit, value_unit, counts or None) for profiles.csv
    (analyze.PROFILE_COLUMNS): phi_height, phi_wall (distance to the profile's `distance_to`: the nearest side
    wall, a cylinder's mantle, a hopper's nearest wall; count: a quadrature's points), coordination_window,
    cos_vertical_density, q6_histogram, qbar6_histogram, rdf."""
    hp, out = result["height_profile"], []
    out.append(("phi_height", hp["edges_m"], hp["phi"], "m (height)", "1 (solid fraction)", None))
    wp = result["wall_profile"]
    if wp:
        out.append(("phi_wall", wp["distance_edges_m"], wp["phi"],
                    f"m (distance to {wp.get('distance_to', WALL_DISTANCE['box'])})", "1 (solid fraction)",
                    wp.get("points")))
    dist = np.asarray(result["contacts"]["coordination_distribution_window"])
    out.append(("coordination_window", np.arange(len(dist) + 1) - 0.5, dist, "contacts (z)",
                "1 (fraction of grains)", None))
    o = result["orientation"]
    if o:
        out.append(("cos_vertical_density", o["cos_edges"], o["cos_density"], "1 (|cos| of the major axis to z)",
                    "1 (probability density)", o["cos_counts"]))
    bo = result["bond_order"]
    for name in ("q6", "qbar6"):
        out.append((f"{name}_histogram", bo["q_edges"], bo[f"{name}_counts"], f"1 ({name})", "grains",
                    bo[f"{name}_counts"]))
    if result["rdf"]:
        out.append(("rdf", result["rdf"]["edges_m"], result["rdf"]["g"], "m (r)", "1 (g(r))", result["rdf"]["counts"]))
    return out


def format_table(result: dict) -> str:
    """A short text table of one 3-D analysis."""
    s, w, c = result["scalars"], result["window"], result["contacts"]
    lo, hi = w["lo_m"], w["hi_m"]

    def f(v, k):
        return "-" if v is None or not math.isfinite(v) else f"{v:.{k}f}"
    se = "" if w["phi_se"] is None else f" +- {w['phi_se']:.4f}"
    lines = [f"{result.get('run_dir', '')} ({result.get('source', 'final.npz')}, 3-D, {result['n_grains']} grains)",
             "  window     [" + ", ".join(f"{a:.4g}..{b:.4g}" for a, b in zip(lo, hi)) + f"] m, "
             f"{w['source']}: {w['why']}",
             f"  phi bulk   {w['phi']:.4f}{se} over {w['bins']} slabs ({w['volume_method']})",
             f"  z          {f(s['coordination'], 3)}  z_m {f(s['z_mechanical'], 3)} (window); rattlers "
             f"{f(s['rattler_fraction'], 3)} (< {c['rattler_contacts']} contacts)",
             f"  overlaps   delta/r mean {f(c['overlaps']['grain_mean_ratio'], 4)}, largest "
             f"{f(c['overlaps']['grain_max_ratio'], 4)} (grain-grain)",
             f"  fabric     anisotropy {f(s['fabric_anisotropy'], 3)} ({c['fabric_window']['n']} load-bearing "
             f"contact ends; contacts from the {'run (forces)' if c['source'] == 'engine' else 'geometry'})",
             f"  bond order Q4 {f(s['Q4'], 4)}  Q6 {f(s['Q6'], 4)}  <qbar6> {f(s['qbar6_mean'], 4)}"]
    if s["nematic_order"] is not None:
        lines.append(f"  P2         {s['nematic_order']:.3f} (director "
                     + ", ".join(f"{v:.3f}" for v in s["nematic_director"]) + ")")
    rdf = result.get("rdf")
    if rdf and rdf["peaks"]:
        d = result["grain_size_m"]
        lines.append(f"  g(r)       first peak {rdf['peaks'][0]['g']:.2f} at r = {rdf['peaks'][0]['r_m'] / d:.3f} d")
    return "\n".join(lines)
