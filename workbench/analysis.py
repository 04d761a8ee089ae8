"""The structure of a finished packing, from the arrays of its final.npz (a dict): pure NumPy, no Taichi.

What a packed bed is made to be studied for, beyond one packing fraction:

1. packing-fraction profiles with exact clipped areas (`measure.areas_in_rectangles`,
   the packed phi's own clipping, summed as the paper sums areas; the window and the
   wall profiles also give phi_union, overlapping target outlines counted once, which
   no strip exceeds 1 by): against height, and against distance from each
   side wall (the packed-bed wall effect, Benenati & Brosilow's profiles, the ICA
   paper's refs. 1-3); the bulk value with its standard error over height bins;
2. orientation of ellipses: angle histogram, 2-D nematic order S = |<exp(2i theta)>|
   and director, S against height;
3. the contact network: coordination distribution, rattlers (by the isostatic count,
   gravity counting as a constraint in a gravity-loaded bed), the mechanical
   coordination z_m, the fabric tensor of contact normals and its anisotropy with its
   standard error, the distribution of normal force magnitudes P(f/<f>) (when the run
   stored forces);
4. overlaps against depth beside the corrected ICA paper Eq. (6)-(7) for the bed's
   Y, density and packing (the paper's Fig. 4 measured on the bed itself), for beds
   under gravity;
5. the radial distribution function g(r) of grain centres and its peaks (disk beds);
6. a default window: the largest rectangle clear of the walls and of the measured
   free surface by a margin in grain sizes, with the standard error of its phi.

Grain size d: the mean of the grains' largest dimension 2a (a disk's diameter, an
ellipse's major axis). Bins and margins are given in units of d.

Geometry: each grain's outline is rebuilt from final.npz (cluster_shape,
cluster_semi_axes, cluster_area, element_offset, element_radius,
cluster_start/end) exactly as the bed built it (`shapes.outline_polygon`): the
target ellipse, or the union of its elements when the grain's recorded area is
the union's (the preset's `shape_model`); which one is reported as `area_model`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import finalnpz, physics
from .measure import GrainOutlines, areas_in_rectangles, outline_reach, unique_rows
from .preset import DEFAULT_MARGIN
from .shapes import outline_polygon, union_integrals

COLUMN = 0.5              # free-surface columns, grain sizes
WALL_BIN = 0.125          # wall-profile bins, grain sizes (the wall layering has period ~ d)
WALL_REACH = 6.0          # wall profiles reach this far into the bed, grain sizes (at most half the width)
LOAD_BIN = 1.0 / 16.0     # the mass-above profile behind the column load, grain sizes
FORCE_BIN = 2.0           # height bins over which the local mean normal force <f> is taken, grain sizes
RDF_MAX, RDF_BIN = 3.0, 0.05   # g(r): range and bin, grain sizes
RDF_PEAK_SIGMA = 3.0      # a g(r) peak stands this many standard errors of its count above 1
ORIENTATION_BINS = 18     # angle histograms over 180 degrees: 10-degree bins
RATTLER_CONTACTS = 2      # fewer load-bearing contacts than this: a rattler
MECHANICAL_CONTACTS = 3   # fewer than this (d + 1 in 2-D): excluded from the mechanical coordination z_m
LOAD_FLOOR = 1e-6         # a contact whose normal force is below this fraction of the mean carries no load
VERTICAL_TOLERANCE = 1e-6  # rad: a lone contact this close to straight beneath a grain bears its weight
AREA_TOLERANCE = 1e-9     # relative: a grain's recorded area is its target's or its union's to this


# ------------------------------------------------------------------ the packing
@dataclass(frozen=True)
class BedMaterial:
    """What item 4 needs beyond the packing: the bed's stiffness and gravity at the end of the run."""
    young: float              # grains' Young's modulus Y, Pa (the value the engine used last)
    poisson: float            # grains' Poisson's ratio nu
    density: float            # grain density rho, kg/m^3
    g: float                  # magnitude of the gravity acting at the end, m/s^2
    wall_young: float         # walls' Y, Pa
    wall_poisson: float       # walls' nu
    g_direction: tuple = (0.0, -1.0)   # unit vector along gravity (the preset's gravity, normalised)

    @property
    def gravity(self) -> np.ndarray:
        """The gravity vector acting at the end, m/s^2."""
        return self.g * np.asarray(self.g_direction, dtype=np.float64)


@dataclass(frozen=True)
class Packing:
    """A finished packing: grains (clusters of circular elements), walls and, when stored, contacts."""
    position: np.ndarray          # (n, 2) grain mass centres, m
    angle: np.ndarray             # (n,) grain angles (body x axis = major axis), rad
    shape: np.ndarray             # (n,) 0 disk, 1 ellipse
    semi_axes: np.ndarray         # (n, 2) [a, b] (disks [r, r]), m
    area: np.ndarray              # (n,) area each grain counts, m^2
    mass: np.ndarray | None       # (n,) kg (None when final.npz lacks it)
    start: np.ndarray             # (n,) first element of each grain
    end: np.ndarray               # (n,) one past its last element
    element_position: np.ndarray  # (m, 2) m
    element_radius: np.ndarray    # (m,) real radii, m
    element_coat: np.ndarray      # (m,) imaginary coats, m (contact radius = radius + coat)
    element_cluster: np.ndarray   # (m,) owning grain
    element_offset: np.ndarray    # (m, 2) body-frame offsets, m
    walls: np.ndarray             # (k, 2, 2) wall segments, m
    container: tuple              # (width, height), m
    outlines: GrainOutlines       # outline polygons (the same the bed built)
    area_model: list              # per distinct shape: kind, size, elements, count, area_model
    contact_pairs: np.ndarray | None   # (k, 2) element pairs (i, j), i < j, or (i, -1 - w); None: not stored
    contact_force: np.ndarray | None   # (k, 2) force on element i from j (or the wall), engine units (N)
    contact_point: np.ndarray | None   # (k, 2) m
    period: float = 0.0                # the x period L of a periodic bed, m (0: side walls)

    def image(self, d: np.ndarray) -> np.ndarray:
        """Relative vectors (k, 2) as their minimum images across the x period (as the engine);
        unchanged without one."""
        if not self.period:
            return d
        d = np.array(d, dtype=np.float64)
        d[..., 0] -= self.period * np.round(d[..., 0] / self.period)
        return d

    @property
    def n_grains(self) -> int:
        return int(len(self.position))

    @property
    def n_elements(self) -> int:
        return int(len(self.element_radius))

    @property
    def contact_radius(self) -> np.ndarray:
        return self.element_radius + self.element_coat


def _array(arrays: dict, key: str, n: int | None = None) -> np.ndarray:
    """final.npz's array `key` as its layout says (finalnpz: the shape after the first axis;
    int64 for the integer keys, else float64), `n` long where given."""
    dtype = np.int64 if key in finalnpz.INTEGER_KEYS else np.float64
    shape_tail = finalnpz.WRITTEN_LAYOUT[key][1:]
    a = np.asarray(arrays[key], dtype=dtype)
    if a.shape[1:] != shape_tail or (n is not None and len(a) != n):
        want = ("n" if n is None else str(n),) + tuple(str(s) for s in shape_tail)
        raise ValueError(f"final.npz array '{key}' has shape {a.shape}, expected ({', '.join(want)})")
    return a


def packing_from_arrays(arrays: dict) -> Packing:
    """A Packing from the arrays of a run's final.npz (a dict or an open NpzFile).

    Raises ValueError naming the missing or mis-shaped array, or the grain whose
    recorded area is neither its target shape's nor its elements' union's.
    """
    missing = finalnpz.missing_keys(arrays, finalnpz.GEOMETRY_KEYS)
    if missing:
        raise ValueError(f"final.npz lacks {', '.join(missing)}: not a packing written by the workbench")
    pos = _array(arrays, "cluster_position")
    n = len(pos)
    angle = _array(arrays, "cluster_angle", n)
    shape = _array(arrays, "cluster_shape", n)
    axes = _array(arrays, "cluster_semi_axes", n)
    area = _array(arrays, "cluster_area", n)
    start = _array(arrays, "cluster_start", n)
    end = _array(arrays, "cluster_end", n)
    epos = _array(arrays, "element_position")
    m = len(epos)
    radius = _array(arrays, "element_radius", m)
    ecl = _array(arrays, "element_cluster", m)
    offset = _array(arrays, "element_offset", m)
    coat = _array(arrays, "element_coat", m) if "element_coat" in arrays else np.zeros(m)
    mass = _array(arrays, "cluster_mass", n) if "cluster_mass" in arrays else None
    if np.any(end <= start) or (n and (start[0] != 0 or end[-1] != m or np.any(start[1:] != end[:-1]))):
        raise ValueError("final.npz: cluster_start/cluster_end are not contiguous half-open element ranges")
    if not set(np.unique(shape).tolist()) <= set(range(len(finalnpz.SHAPE_NAMES))):
        allowed = ", ".join(f"{code} ({name})" for code, name in enumerate(finalnpz.SHAPE_NAMES))
        raise ValueError(f"final.npz: cluster_shape holds {sorted(set(shape.tolist()))}; allowed: {allowed}")
    if np.any(area <= 0) or np.any(radius <= 0):
        raise ValueError("final.npz: every grain area and element radius must be positive")
    walls = np.asarray(arrays["walls"], dtype=np.float64).reshape(-1, 2, 2) if "walls" in arrays \
        else np.zeros((0, 2, 2))
    if "container" in arrays:
        container = tuple(float(v) for v in np.asarray(arrays["container"]).reshape(2))
    else:
        container = (float(np.max(pos[:, 0]) if n else 0.0), float(np.max(pos[:, 1]) if n else 0.0))
    outlines, models = _outlines(shape, axes, area, start, end, offset, radius)
    pairs = force = point = None
    if "contact_pairs" in arrays:
        pairs = np.asarray(arrays["contact_pairs"], dtype=np.int64).reshape(-1, 2)
        k = len(pairs)
        bad = (pairs[:, 0] < 0) | (pairs[:, 0] >= m) | (pairs[:, 1] >= m) | (pairs[:, 1] < -len(walls)) | \
              ((pairs[:, 1] >= 0) & (pairs[:, 1] <= pairs[:, 0]))
        if np.any(bad):
            raise ValueError(f"final.npz: contact_pairs row {int(np.argmax(bad))} = {pairs[np.argmax(bad)].tolist()} "
                             f"is not (i, j) with i < j < {m} or (i, -1 - w) with w < {len(walls)}")
        if "contact_force" in arrays:
            force = _array(arrays, "contact_force", k)
        if "contact_point" in arrays:
            point = _array(arrays, "contact_point", k)
    period = float(np.asarray(arrays["period"])) if "period" in arrays else 0.0
    return Packing(pos, angle, shape, axes, area, mass, start, end, epos, radius, coat, ecl, offset,
                   walls, container, outlines, models, pairs, force, point, period)


def _outlines(shape, axes, area, start, end, offset, radius):
    """The grains' outline polygons as the bed built them, one per distinct shape, and the area model of each."""
    n = len(shape)
    polygons = [outline_polygon("disk", 1.0, 1.0, np.zeros(1), np.ones(1), math.pi, "target")]
    index = np.zeros(n, dtype=np.int64)
    scale = axes[:, 0].copy()
    models = []
    disks = np.nonzero(shape == 0)[0]
    if len(disks):
        r = axes[disks, 0]
        bad = np.abs(area[disks] - math.pi * r * r) > AREA_TOLERANCE * area[disks]
        if np.any(bad):
            c = int(disks[np.argmax(bad)])
            raise ValueError(f"final.npz: disk {c} has area {area[c]:.6g} m^2, not pi r^2 = {math.pi * r[np.argmax(bad)] ** 2:.6g}")
        models.append({"kind": "disk", "radius_m": [float(r.min()), float(r.max())], "elements": 1,
                       "count": int(len(disks)), "area_model": "target"})
    ells = np.nonzero(shape == 1)[0]
    if len(ells):
        counts = end[ells] - start[ells]
        width = int(counts.max())
        col = np.arange(width)[None, :]
        idx = np.minimum(start[ells, None] + col, end[ells, None] - 1)
        pad = col >= counts[:, None]
        off = np.where(pad, 0.0, offset[idx, 0])
        rad = np.where(pad, 0.0, radius[idx])
        rows = np.concatenate([axes[ells], area[ells, None], counts[:, None], off, rad], axis=1)
        uniq, first, inverse = unique_rows(rows)
        for u in range(len(uniq)):
            c = int(ells[first[u]])
            a, b = axes[c]
            o, rr = offset[start[c]:end[c], 0], radius[start[c]:end[c]]
            target = math.pi * a * b
            union = union_integrals(o, rr)["area"]
            if abs(area[c] - target) <= AREA_TOLERANCE * target:
                model = "target"
            elif abs(area[c] - union) <= AREA_TOLERANCE * union:
                model = "union"
            else:
                raise ValueError(f"final.npz: ellipse {c} has area {area[c]:.9g} m^2, neither its target pi a b = "
                                 f"{target:.9g} nor its elements' union {union:.9g}")
            polygons.append(outline_polygon("ellipse", a, b, o, rr, area[c], model))
            members = ells[inverse.reshape(-1) == u]
            index[members] = len(polygons) - 1
            scale[members] = 1.0
            models.append({"kind": "ellipse", "semi_axes_m": [float(a), float(b)], "elements": int(end[c] - start[c]),
                           "count": int(len(members)), "area_model": model, "union_over_target": union / target})
    return GrainOutlines(polygons, index, scale, area), models


def area_model_of(p: Packing) -> str:
    """"target", "union" or "mixed": which shape the areas (and the run's masses) came from."""
    kinds = {m["area_model"] for m in p.area_model if m["kind"] == "ellipse"}
    return kinds.pop() if len(kinds) == 1 else ("mixed" if kinds else "target")


def grain_size(p: Packing) -> float:
    """Mean grain size d: the mean of the grains' largest dimension 2a (disks: the diameter), m."""
    if p.n_grains == 0:
        raise ValueError("the packing holds no grains")
    return float(np.mean(2.0 * p.semi_axes[:, 0]))


def grain_extents(p: Packing) -> tuple[np.ndarray, np.ndarray]:
    """Half-width and half-height of each grain's bounding box (its target ellipse at its angle), m.

    The union of elements lies inside the target ellipse, so for union grains this bounds them too.
    """
    a, b = p.semi_axes[:, 0], p.semi_axes[:, 1]
    c, s = np.cos(p.angle), np.sin(p.angle)
    return np.hypot(a * c, b * s), np.hypot(a * s, b * c)


# ------------------------------------------------------------------ walls, surface, window
def _is_vertical(seg: np.ndarray) -> bool:
    (x0, y0), (x1, y1) = seg
    return abs(x1 - x0) <= 1e-9 * max(abs(y1 - y0), 1e-300)


def side_walls(p: Packing) -> dict:
    """The vertical walls bounding the bed on the left and right: {"left": (index, x), "right": ...}, m.

    The innermost vertical wall on each side of the grains' mean x that spans
    the bed's lower part; a side without one is bounded by the grains' extent
    (index None).
    """
    if p.period:   # a periodic x: the period itself, no walls
        return {"left": (None, 0.0), "right": (None, p.period)}
    hx, hy = grain_extents(p)
    xc = float(np.mean(p.position[:, 0]))
    bottom = float(np.min(p.position[:, 1] - hy))
    out = {"left": (None, float(np.min(p.position[:, 0] - hx))), "right": (None, float(np.max(p.position[:, 0] + hx)))}
    for w, seg in enumerate(p.walls):
        if not _is_vertical(seg) or max(seg[0, 1], seg[1, 1]) <= bottom:
            continue
        x = float(seg[0, 0])
        side = "left" if x <= xc else "right"
        if out[side][0] is None or (x > out[side][1]) == (side == "left"):
            out[side] = (w, x)
    return out


def _columns(x_lo: float, x_hi: float, column: float) -> np.ndarray:
    """Edges of equal columns of width about `column` tiling [x_lo, x_hi], m."""
    if not column > 0:
        raise ValueError(f"column width must be positive, got {column}")
    return np.linspace(x_lo, x_hi, max(1, int(math.ceil((x_hi - x_lo) / column - 1e-9))) + 1)


def surface_profile(p: Packing, column: float | None = None, edges: np.ndarray | None = None) -> dict:
    """The free surface: in columns of width `column` (m, default COLUMN grain sizes) across the
    bed between its side walls (or between the given `edges`, m), the highest top of any grain
    overlapping the column (the upper envelope of the grains' bounding boxes), m. A column no
    grain reaches has the bed's bottom.
    """
    if edges is None:
        walls = side_walls(p)
        edges = _columns(walls["left"][1], walls["right"][1], COLUMN * grain_size(p) if column is None else float(column))
    n = len(edges) - 1
    hx, hy = grain_extents(p)
    px, py = p.position[:, 0], p.position[:, 1]
    if p.period:   # the grains' images beside the period reach its end columns too
        px = np.concatenate([px, px - p.period, px + p.period])
        py, hx, hy = np.tile(py, 3), np.tile(hx, 3), np.tile(hy, 3)
    top = py + hy
    bottom = float(np.min(py - hy))
    k0 = np.clip(np.searchsorted(edges, px - hx, "right") - 1, 0, n - 1)
    k1 = np.clip(np.searchsorted(edges, px + hx, "left") - 1, 0, n - 1)
    inside = (px + hx > edges[0]) & (px - hx < edges[-1])   # (an image beyond the edges: none of its columns)
    span = np.where(inside, k1 - k0 + 1, 0)
    grains = np.repeat(np.arange(len(px)), span)
    cols = np.repeat(k0, span) + (np.arange(span.sum()) - np.repeat(np.cumsum(span) - span, span))
    height = np.full(n, bottom)
    np.maximum.at(height, cols, top[grains])
    return {"edges": edges, "height": height, "bottom": bottom}


def _column_limits(p: Packing, edges: np.ndarray, surface: np.ndarray, margin: float,
                   bottom: float) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest y a rectangle may use in each column: `margin` clear of every wall
    segment other than the two side walls (those below the surface raise the floor, those above
    it lower the ceiling) and of the free surface, m."""
    lo_x, hi_x = edges[:-1] - margin, edges[1:] + margin
    floor = np.full(len(surface), bottom)
    ceiling = surface - margin
    sides = {w for w, _ in side_walls(p).values() if w is not None}
    for w, ((x0, y0), (x1, y1)) in enumerate(p.walls):
        if w in sides:
            continue
        if x0 > x1:
            x0, y0, x1, y1 = x1, y1, x0, y0
        a, b = np.maximum(lo_x, x0), np.minimum(hi_x, x1)
        hit = b >= a
        if not np.any(hit):
            continue
        if x1 > x0:
            ya = y0 + (y1 - y0) * (a - x0) / (x1 - x0)
            yb = y0 + (y1 - y0) * (b - x0) / (x1 - x0)
            s_lo, s_hi = np.minimum(ya, yb), np.maximum(ya, yb)
        else:
            s_lo, s_hi = np.full(len(a), min(y0, y1)), np.full(len(a), max(y0, y1))
        above = s_lo >= surface
        floor = np.where(hit & ~above, np.maximum(floor, s_hi + margin), floor)
        ceiling = np.where(hit & above, np.minimum(ceiling, s_lo - margin), ceiling)
    return floor, ceiling


def largest_clear_rectangle(p: Packing, margin: float, column: float | None = None) -> tuple | None:
    """The largest rectangle [x0, y0, w, h] (m) at least `margin` (m) from the side walls, every
    other wall segment and the free surface (`surface_profile`), over whole columns (width
    `column` m, default COLUMN d) between the side walls shrunk by the margin; None when none
    has positive area. Clear of the surface means below it by the margin over the columns
    within the margin to either side too (a step in the surface keeps the window away
    sideways as well as below)."""
    d = grain_size(p)
    walls = side_walls(p)
    side = 0.0 if p.period else margin   # a periodic x: the whole period, no side walls to keep clear of
    x_lo, x_hi = walls["left"][1] + side, walls["right"][1] - side
    if x_hi <= x_lo:
        return None
    edges = _columns(x_lo, x_hi, COLUMN * d if column is None else float(column))
    n = len(edges) - 1
    c = edges[1] - edges[0]
    k_ext = 0 if p.period else int(math.ceil(margin / c - 1e-9))
    ext = np.concatenate([edges[0] - c * np.arange(k_ext, 0, -1), edges, edges[-1] + c * np.arange(1, k_ext + 1)])
    surf = surface_profile(p, edges=ext)
    mid = 0.5 * (ext[:-1] + ext[1:])
    h = np.where((mid > walls["left"][1]) & (mid < walls["right"][1]), surf["height"], np.inf)
    surface = np.array([h[k:k + 2 * k_ext + 1].min() for k in range(n)])   # the lowest surface within the margin
    bottom = max(surf["bottom"], float(min((min(s[0, 1], s[1, 1]) for s in p.walls), default=surf["bottom"])))
    floor, ceiling = _column_limits(p, edges, surface, margin, bottom)
    best, rect = 0.0, None
    for i in range(n):
        f = np.maximum.accumulate(floor[i:])
        g = np.minimum.accumulate(ceiling[i:])
        area = (edges[i + 1:] - edges[i]) * (g - f)
        j = int(np.argmax(area))
        if area[j] > best * (1 + 1e-12):
            best, rect = float(area[j]), (float(edges[i]), float(f[j]), float(edges[i + j + 1] - edges[i]), float(g[j] - f[j]))
    return rect


def window_fraction(p: Packing, window, bin_size: float | None = None) -> dict:
    """phi in a window [x0, y0, w, h] (m) from equal horizontal bins of about `bin_size` (m, default d).

    phi is the mean of the bins' phi (exactly the window's phi: the bins tile it),
    phi_se the standard error of that mean over the bins (std / sqrt(n), None
    for one bin). Neighbouring bins one grain size high are nearly uncorrelated
    in a disordered bed; in a layered one the error is understated.
    """
    x0, y0, w, h = (float(v) for v in window)
    if not (w > 0 and h > 0):
        raise ValueError(f"window {list(window)}: width and height must be positive")
    b = grain_size(p) if bin_size is None else float(bin_size)
    n = max(1, int(round(h / b)))
    edges = np.linspace(y0, y0 + h, n + 1)
    phi = _strip_fractions(p, (x0, x0 + w), edges)
    union = float(areas_in_rectangles(p.outlines, p.position, p.angle, [[x0, y0, x0 + w, y0 + h]], period=p.period,
                                      once=True)[0]) / (w * h)
    return {"phi": float(np.mean(phi)), "phi_se": float(np.std(phi, ddof=1) / math.sqrt(n)) if n > 1 else None,
            "bins": n, "edges": edges, "phi_bins": phi, "phi_union": union}


def default_window(p: Packing, margin: float = DEFAULT_MARGIN, bin_size: float | None = None) -> dict:
    """The default measurement window and its phi with standard error.

    The largest rectangle clear of the walls and of the measured free surface by
    `margin` grain sizes (`largest_clear_rectangle`). Default 2: the layer at a
    flat wall is the strongest deviation (phi far below the bulk within half a
    grain size of it, then ordered layers; see the wall profiles), and the free
    surface's loose top layer is one to two grains deep. On the seven 1000-ellipse
    beds of the coat and restitution sweep (0.25 m box, d = 15 mm) phi at margins
    of 1, 1.5, 2 and 3 d agreed within one to two of its standard errors (about
    0.005), margins under 1 d took in the wall layers (up to +0.006), and wider
    margins only shrank the window and raised the error. Beds too small for a
    rectangle of at least one grain size each way at that margin fall back to half
    the margin, then to none (the whole bed below its lowest surface column); the
    result says which (`fallback`, `margin_grains`).
    """
    if not margin >= 0:
        raise ValueError(f"window margin must be >= 0 grain sizes, got {margin}")
    d = grain_size(p)
    rect, used = None, margin
    for used in (margin, 0.5 * margin, 0.0):
        rect = largest_clear_rectangle(p, used * d)
        if rect is not None and rect[2] >= d and rect[3] >= d:
            break
        rect = None
        if used == 0.0:
            break
    fallback = used != margin
    if rect is None:
        fallback = True
        walls = side_walls(p)
        surf = surface_profile(p)
        x0, x1 = walls["left"][1], walls["right"][1]
        top = float(np.min(surf["height"]))
        rect = (x0, surf["bottom"], x1 - x0, max(top - surf["bottom"], 0.0))
        if rect[3] <= 0.0:
            rect = (x0, surf["bottom"], x1 - x0, float(np.max(surf["height"]) - surf["bottom"]))
        note = "no rectangle of at least one grain size fits even without a margin: the whole bed below its lowest surface column"
    elif fallback:
        note = f"the bed is too small for a {margin:g}-grain margin: {used:g} grain sizes used"
    else:
        note = f"the largest rectangle {margin:g} grain sizes clear of the walls and the free surface"
    wf = window_fraction(p, rect, bin_size)
    return {"window": [float(v) for v in rect], "margin_grains": float(used), "margin_m": float(used * d),
            "fallback": bool(fallback), "note": note, "phi": wf["phi"], "phi_se": wf["phi_se"],
            "bins": wf["bins"], "phi_union": wf["phi_union"], "grain_size_m": d}


RUN_WINDOW_WHY = "the run's own window (its preset's measure.window, config.resolved.yaml)"


def given_window(p: Packing, window, source: str, why: str, margin: float = DEFAULT_MARGIN,
                 bin_size: float | None = None) -> dict:
    """The rectangle [x0, y0, w, h] (m) measured as given, with `default_window`'s keys: `source`
    "asked" (analyze's --window) or "run" (the run's measure.window), `why` the sentence saying so."""
    wf = window_fraction(p, window, bin_size)
    d = grain_size(p)
    return {"window": [float(v) for v in window], "margin_grains": float(margin), "margin_m": float(margin * d),
            "fallback": False, "note": why, "phi": wf["phi"], "phi_se": wf["phi_se"], "bins": wf["bins"],
            "phi_union": wf["phi_union"],
            "grain_size_m": d, "source": source, "why": why}


# ------------------------------------------------------------------ packing-fraction profiles (item 1)
def _strip_fractions(p: Packing, x_range, edges: np.ndarray, once: bool = False) -> np.ndarray:
    """phi in the horizontal strips [x0, x1] x [edges[k], edges[k+1]], exact clipped areas (`once`:
    overlapping target outlines counted once, measure.areas_in_rectangles)."""
    x0, x1 = x_range
    rects = np.stack([np.full(len(edges) - 1, x0), edges[:-1], np.full(len(edges) - 1, x1), edges[1:]], axis=1)
    area = areas_in_rectangles(p.outlines, p.position, p.angle, rects, period=p.period, once=once)
    return area / ((x1 - x0) * np.diff(edges))


def height_profile(p: Packing, x_range, y_range, bin_size: float | None = None) -> dict:
    """phi against height: strips of height about `bin_size` (m, default d) tiling y_range over x_range, m.

    Returns the bin edges (m) and phi per bin; the bins tile y_range, so the
    height-weighted mean of the profile is the phi of the rectangle x_range x y_range.
    """
    (x0, x1), (y0, y1) = (float(v) for v in x_range), (float(v) for v in y_range)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"height profile: x_range {list(x_range)} and y_range {list(y_range)} must be increasing")
    b = grain_size(p) if bin_size is None else float(bin_size)
    if not b > 0:
        raise ValueError(f"height profile: bin size must be positive, got {b}")
    n = max(1, int(round((y1 - y0) / b)))
    edges = np.linspace(y0, y1, n + 1)
    return {"x_range_m": [x0, x1], "edges_m": edges, "phi": _strip_fractions(p, (x0, x1), edges)}


def wall_profiles(p: Packing, y_range, bin_size: float | None = None, reach: float | None = None) -> dict:
    """phi against distance from each side wall (the packed-bed wall effect), m.

    For each vertical side wall (`side_walls`; a side without a wall is left out):
    vertical strips of width `bin_size` (m, default WALL_BIN d) from the wall into
    the bed up to `reach` (m, default WALL_REACH d, at most half the distance
    between the side walls), over the heights y_range (m; by default the
    analysis uses the window's, clear of the floor and the surface).
    """
    d = grain_size(p)
    y0, y1 = (float(v) for v in y_range)
    if not y1 > y0:
        raise ValueError(f"wall profile: y_range {list(y_range)} must be increasing")
    walls = side_walls(p)
    half = 0.5 * (walls["right"][1] - walls["left"][1])
    b = WALL_BIN * d if bin_size is None else float(bin_size)
    span = min(WALL_REACH * d if reach is None else float(reach), half)
    if not (b > 0 and span > 0):
        raise ValueError(f"wall profile: bin {b} m and reach {span} m must be positive")
    n = max(1, int(math.floor(span / b + 1e-9)))
    dist = np.arange(n + 1) * b if n * b <= half * (1 + 1e-12) else np.array([0.0, span])
    n = len(dist) - 1
    out = {}
    for side, (w, x) in walls.items():
        if w is None:
            continue
        xs = x + dist if side == "left" else x - dist[::-1]
        rects = np.stack([xs[:-1], np.full(n, y0), xs[1:], np.full(n, y1)], axis=1)
        area = np.diff(xs) * (y1 - y0)
        phi = areas_in_rectangles(p.outlines, p.position, p.angle, rects, period=p.period) / area
        union = areas_in_rectangles(p.outlines, p.position, p.angle, rects, period=p.period, once=True) / area
        out[side] = {"wall": int(w), "x_m": float(x), "distance_edges_m": dist,
                     "phi": phi if side == "left" else phi[::-1], "phi_union": union if side == "left" else union[::-1]}
    return out


# ------------------------------------------------------------------ orientation (item 2)
def nematic_order(angles) -> tuple[float, float]:
    """2-D nematic order S = |<exp(2i theta)>| (1) and director (rad, in [-pi/2, pi/2)) of head-tail symmetric axes."""
    angles = np.asarray(angles, dtype=np.float64)
    if angles.size == 0:
        return math.nan, math.nan
    q = np.mean(np.exp(2j * angles))
    return float(abs(q)), float((0.5 * np.angle(q) + 0.5 * math.pi) % math.pi - 0.5 * math.pi)


def orientation(p: Packing, window, bins: int = ORIENTATION_BINS, bin_size: float | None = None) -> dict | None:
    """Ellipses' orientations: angle histogram, S and director (bed and window), S against height.

    Angles of the major axis folded to [-90, 90) degrees from the +x axis. The
    window counts grains whose centre lies in it; S against height takes the
    grains whose centre lies in the window's x-range, in bins of `bin_size`
    (m, default d) over the bed's height. None for a bed without ellipses.
    """
    ell = p.shape == 1
    if not np.any(ell):
        return None
    if bins < 1:
        raise ValueError(f"orientation: bins must be >= 1, got {bins}")
    th = (p.angle[ell] + 0.5 * math.pi) % math.pi - 0.5 * math.pi
    pos = p.position[ell]
    counts, edges = np.histogram(np.degrees(th), bins=bins, range=(-90.0, 90.0))
    x0, y0, w, h = window
    inside = (pos[:, 0] >= x0) & (pos[:, 0] < x0 + w) & (pos[:, 1] >= y0) & (pos[:, 1] < y0 + h)
    s_bed, dir_bed = nematic_order(th)
    s_win, dir_win = nematic_order(th[inside])
    d = grain_size(p)
    b = d if bin_size is None else float(bin_size)
    col = (pos[:, 0] >= x0) & (pos[:, 0] < x0 + w)
    _, hy = grain_extents(p)
    lo, hi = float(np.min(p.position[:, 1] - hy)), float(np.max(p.position[:, 1] + hy))
    n = max(1, int(round((hi - lo) / b)))
    h_edges = np.linspace(lo, hi, n + 1)
    which = np.clip(np.searchsorted(h_edges, pos[col, 1], "right") - 1, 0, n - 1)
    q = np.exp(2j * th[col])
    num = np.bincount(which, minlength=n)
    qs = np.bincount(which, weights=q.real, minlength=n) + 1j * np.bincount(which, weights=q.imag, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        s_h = np.where(num > 0, np.abs(qs) / np.maximum(num, 1), np.nan)
    return {"n": int(ell.sum()), "histogram_edges_deg": edges, "histogram_counts": counts,
            "S_bed": s_bed, "director_bed_deg": math.degrees(dir_bed),
            "S_window": s_win, "director_window_deg": math.degrees(dir_win), "n_window": int(inside.sum()),
            "S_height_edges_m": h_edges, "S_height": s_h, "S_height_counts": num}


# ------------------------------------------------------------------ contacts (item 3)
def pairs_within(points: np.ndarray, cutoff: float, period: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """All pairs (i, j), i < j, of points (n, 2) closer than `cutoff` (m): a cell list in NumPy.

    Cells of side `cutoff`; each cell against itself and four neighbours (a half
    stencil), so every pair is found once. `period`: an x period L (at least 2 cutoff): pairs
    by their minimum image (the points near x = 0 join again as images at x + L).
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n < 2 or not cutoff > 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if period:
        if not period >= 2.0 * cutoff:
            raise ValueError(f"pairs_within: a period of {period:g} m is below twice the cutoff {cutoff:g} m")
        wrapped = points.copy()
        wrapped[:, 0] = np.mod(wrapped[:, 0], period)
        ghost = np.nonzero(wrapped[:, 0] < cutoff)[0]
        i, j = pairs_within(np.concatenate([wrapped, wrapped[ghost] + [period, 0.0]]), cutoff)
        j = np.where(j >= n, ghost[np.maximum(j - n, 0)], j)
        keep = (i < n) & (i != j)
        key = np.unique(np.minimum(i[keep], j[keep]) * n + np.maximum(i[keep], j[keep]))
        return key // n, key % n
    cell = np.floor((points - points.min(axis=0)) / cutoff).astype(np.int64)
    ny = int(cell[:, 1].max()) + 2
    key = cell[:, 0] * ny + cell[:, 1]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    out_i, out_j = [], []
    for ox, oy in ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1)):
        nb = (cell[:, 0] + ox) * ny + (cell[:, 1] + oy)
        s = np.searchsorted(skey, nb, "left")
        cnt = np.searchsorted(skey, nb, "right") - s
        if oy == -1:
            cnt = np.where(cell[:, 1] == 0, 0, cnt)
        i = np.repeat(np.arange(n), cnt)
        j = order[np.repeat(s, cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt))]
        keep = (j > i) if (ox, oy) == (0, 0) else np.ones(len(i), dtype=bool)
        dd = points[i] - points[j]
        keep &= np.einsum("ij,ij->i", dd, dd) < cutoff * cutoff
        out_i.append(np.minimum(i[keep], j[keep]))
        out_j.append(np.maximum(i[keep], j[keep]))
    return np.concatenate(out_i), np.concatenate(out_j)


def _wall_vectors(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """(m, k, 2): vector from the closest point of each wall segment to each point, m (as the engine)."""
    p0, p1 = walls[:, 0], walls[:, 1]
    u = p1 - p0
    length = np.hypot(u[:, 0], u[:, 1])
    u = u / np.where(length > 0, length, 1.0)[:, None]
    rel = points[:, None, :] - p0[None]
    s = np.clip(np.einsum("mkj,kj->mk", rel, u), 0.0, length[None])
    return rel - s[..., None] * u[None]


@dataclass(frozen=True)
class Contacts:
    """Element contacts and the grain contacts they make up.

    Grain contacts: every element pair between the same two grains (or a grain
    and a wall) is one grain contact. Its normal is the normalised sum of its
    element pairs' unit normals (line of centres, from the partner to the grain);
    its force the sum of their forces on the grain, and its normal force f_n the
    summed force's component along that normal (compressive positive). Forces are
    the engine's (N; per unit thickness in the lamina convention).
    """
    source: str                        # "engine" (final.npz contact_pairs) or "geometry" (overlaps)
    element_pairs: np.ndarray          # (k, 2) (i, j), i < j, or (i, -1 - w)
    element_normal: np.ndarray         # (k, 2) unit normal from j (or the wall) to i
    element_overlap: np.ndarray        # (k,) delta with contact radii (radius + coat), m
    element_point: np.ndarray          # (k, 2) m
    element_force: np.ndarray | None   # (k, 2) force on i, N; None: not stored
    grain_pairs: np.ndarray            # (c, 2) (A, B), A < B, or (A, -1 - w)
    grain_normal: np.ndarray           # (c, 2) unit normal from B (or the wall) to A
    grain_point: np.ndarray            # (c, 2) mean of the element contact points, m
    grain_force: np.ndarray | None     # (c, 2) summed force on A, N
    grain_fn: np.ndarray | None        # (c,) normal force, N (compressive positive)

    @property
    def forces(self) -> bool:
        return self.element_force is not None

    @property
    def load_bearing(self) -> np.ndarray:
        """Grain contacts that carry load: when forces are stored, f_n above LOAD_FLOOR times the mean
        compressive f_n (a touching contact with ~zero force carries nothing); else every touching one."""
        if not self.forces:
            return np.ones(len(self.grain_pairs), dtype=bool)
        pushing = self.grain_fn > 0.0
        floor = LOAD_FLOOR * float(np.mean(self.grain_fn[pushing])) if np.any(pushing) else 0.0
        return pushing & (self.grain_fn > floor)


def element_contacts(p: Packing) -> np.ndarray:
    """Touching element pairs by contact radii (radius + coat), found from the geometry: (k, 2)
    (i, j), i < j, of different grains with r_i + r_j > l, and (i, -1 - w) for wall w, sorted
    as the engine's `World.contacts`."""
    rc = p.contact_radius
    i, j = pairs_within(p.element_position, 2.0 * float(np.max(rc)), p.period)
    d = p.image(p.element_position[i] - p.element_position[j])
    keep = (p.element_cluster[i] != p.element_cluster[j]) & (rc[i] + rc[j] > np.hypot(d[:, 0], d[:, 1]))
    pairs = [np.stack([i[keep], j[keep]], axis=1)]
    if len(p.walls):
        v = _wall_vectors(p.element_position, p.walls)
        e, w = np.nonzero(np.hypot(v[..., 0], v[..., 1]) < rc[:, None])
        pairs.append(np.stack([e, -1 - w], axis=1))
    pairs = np.concatenate(pairs).astype(np.int64)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def find_contacts(p: Packing) -> Contacts:
    """The packing's contacts: final.npz's contact arrays when stored, else from the overlaps."""
    source = "engine" if p.contact_pairs is not None else "geometry"
    pairs = p.contact_pairs if p.contact_pairs is not None else element_contacts(p)
    force = p.contact_force if p.contact_pairs is not None else None
    i, j = pairs[:, 0], pairs[:, 1]
    wall = j < 0
    rc = p.contact_radius
    vec = np.zeros((len(pairs), 2))
    vec[~wall] = p.image(p.element_position[i[~wall]] - p.element_position[j[~wall]])
    if np.any(wall):
        v = _wall_vectors(p.element_position[i[wall]], p.walls)
        vec[wall] = v[np.arange(int(wall.sum())), -1 - j[wall]]
    length = np.hypot(vec[:, 0], vec[:, 1])
    normal = vec / np.where(length > 0, length, 1.0)[:, None]
    overlap = rc[i] + np.where(wall, 0.0, rc[np.where(wall, 0, j)]) - length
    point = p.contact_point if p.contact_point is not None else \
        p.element_position[i] - (rc[i] - 0.5 * overlap)[:, None] * normal
    # grain contacts (A, B): elements are numbered grain by grain (contiguous ranges, checked on
    # loading), so i < j gives A = grain(i) < B = grain(j), and i's normal and force are A's
    a = p.element_cluster[i]
    b = np.where(wall, j, p.element_cluster[np.where(wall, 0, j)])
    nw = len(p.walls)
    key = a * (p.n_grains + nw + 1) + (b + nw + 1)
    uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    c = len(uniq)

    def total(x):
        return np.stack([np.bincount(inv, weights=x[:, 0], minlength=c),
                         np.bincount(inv, weights=x[:, 1], minlength=c)], axis=1)

    nsum = total(normal)
    g_normal = nsum / np.maximum(np.hypot(nsum[:, 0], nsum[:, 1]), 1e-300)[:, None]
    g_point = total(point) / np.bincount(inv, minlength=c)[:, None]
    g_force = g_fn = None
    if force is not None:
        g_force = total(force)
        g_fn = np.einsum("ij,ij->i", g_force, g_normal)
    g_pairs = np.stack([a[first], b[first]], axis=1)
    return Contacts(source, pairs, normal, overlap, point, force, g_pairs, g_normal, g_point, g_force, g_fn)


def rattlers(n_grains: int, grain_pairs: np.ndarray, min_contacts: int, grain_normal: np.ndarray | None = None,
             up=None) -> np.ndarray:
    """Grains no load-bearing contacts hold, found iteratively (bool (n,)).

    grain_pairs: the load-bearing grain contacts (A, B), B < 0 for a wall; a wall contact
    counts for its grain. A grain is held by `min_contacts` contacts with held grains or
    walls (the isostatic count, `rattler_threshold`). In a gravity-loaded bed (`up`, the
    direction against gravity, with `grain_normal` (c, 2), the unit normals from B or the
    wall to A) gravity counts as a constraint too: a grain with fewer contacts is held when
    its weight can be borne by compressive forces along them, i.e. `up` lies in the cone
    of its contact normals: one contact straight beneath it (within VERTICAL_TOLERANCE rad:
    a floor, a grain below), or two on either side of the vertical less than 180 degrees
    apart (a pocket; a wall and a grain below). A frictionless disk then rests on 2
    contacts and a frictional one on 1 beneath it; on a single contact off the vertical
    it rolls off, friction or not (the force must pass through its centre). For grains that
    are not disks the cone is taken on the grain contacts' mean normals and their torque is
    not checked. Removing a
    rattler removes its contacts from its neighbours, which may then become rattlers
    too; repeated until none is found.
    """
    a, b = grain_pairs[:, 0], grain_pairs[:, 1]
    gg = b >= 0
    bs = np.where(gg, b, 0)
    gravity = up is not None and grain_normal is not None
    if gravity:
        u = np.asarray(up, dtype=np.float64)
        u = u / np.hypot(u[0], u[1])
        n = np.asarray(grain_normal, dtype=np.float64).reshape(-1, 2)
        phi_a = np.arctan2(u[0] * n[:, 1] - u[1] * n[:, 0], u @ n.T)        # A's normal from up, (-pi, pi]
        phi_b = np.arctan2(-(u[0] * n[:, 1] - u[1] * n[:, 0]), -(u @ n.T))   # B's normal is -n
    alive = np.ones(n_grains, dtype=bool)
    while True:
        live = alive[a] & (~gg | alive[bs])
        deg = np.bincount(a[live], minlength=n_grains) + np.bincount(bs[live & gg], minlength=n_grains)
        held = deg >= min_contacts
        if gravity:
            who = np.concatenate([a[live], bs[live & gg]])
            phi = np.concatenate([phi_a[live], phi_b[live & gg]])
            beneath = np.bincount(who, weights=np.abs(phi) <= VERTICAL_TOLERANCE, minlength=n_grains) > 0
            right = np.full(n_grains, math.inf)
            left = np.full(n_grains, -math.inf)
            np.minimum.at(right, who[phi > 0], phi[phi > 0])
            np.maximum.at(left, who[phi < 0], phi[phi < 0])
            held |= beneath | (right - left <= math.pi + VERTICAL_TOLERANCE)
        new = alive & ~held
        if not np.any(new):
            return ~alive
        alive &= ~new


def fabric_tensor(normals, bins: int = ORIENTATION_BINS, weights=None, groups=None) -> dict:
    """Fabric tensor F = <n n> (2 x 2, trace 1) of contact normals, its eigenvalues, anisotropy and
    direction, their standard errors, and the normals' angle histogram over [0, 180) degrees (a
    density per radian).

    In 2-D the normal density E(theta) = (1 + a cos 2(theta - theta_f)) / (2 pi)
    has F = I/2 + (a/4)[[cos 2 theta_f, sin 2 theta_f], [sin 2 theta_f, -cos 2 theta_f]],
    so the anisotropy a = 2 (lambda_1 - lambda_2): 0 isotropic, 2 all normals
    along one direction theta_f (degrees in [-90, 90)).

    That curve is the density's Fourier series over [0, 180) cut after the cos 2 theta term
    (a = 2 |<exp(2 i theta)>|), and it is negative near theta_f + 90 deg once a > 1, as in
    beds of flat-lying ellipses. The next term, a_4 cos 4(theta - theta_4) with
    a_4 = 2 |<exp(4 i theta)>| (Rothenburg & Bathurst's series taken one order further),
    is returned as `a4` and `direction4_deg` (degrees in [-45, 45)) for a closer curve.

    weights: each normal's weight in the means (default 1); groups: each normal's grain
    (default: each normal its own). `anisotropy_se` and `a4_se` are the standard errors of
    a and a_4 by the delta method over the groups (a ratio estimator's linearisation,
    clustered: Efron & Tibshirani, An Introduction to the Bootstrap, section 21.4, the
    bootstrap's large-sample value): with z = sum w exp(2 i theta) / W and each group's
    deviation d_g = sum_g w (exp(2 i theta) - z) / W, se(a)^2 = 4 k / (k - 1) sum_g
    (d_g . z / |z|)^2 over the k groups (both components averaged where z = 0). A grain's
    contacts are correlated (a lattice grain's are exactly isotropic together), so the
    grains, not the contacts, are the independent units. `isotropic_expectation`
    is sqrt(pi / N_eff), the mean a of N_eff = (sum w)^2 / sum w^2 independent isotropic
    normals (2 <exp(2 i theta)> has two components of variance 1 / N_eff: a is Rayleigh
    distributed); an a near it is isotropic within the sample's size.
    """
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    w = np.ones(len(n)) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    angle = np.arctan2(n[:, 1], n[:, 0])
    total = float(np.sum(w))
    counts, edges = np.histogram(np.degrees(angle) % 180.0, bins=bins, range=(0.0, 180.0), weights=w)
    density = counts / max(total, 1e-300) / math.radians(edges[1] - edges[0]) if total > 0 else counts * 0.0
    if len(n) == 0 or not total > 0:
        return {"tensor": [[math.nan] * 2] * 2, "eigenvalues": [math.nan] * 2, "anisotropy": math.nan,
                "direction_deg": math.nan, "a4": math.nan, "direction4_deg": math.nan, "n": 0,
                "anisotropy_se": None, "a4_se": None, "isotropic_expectation": math.nan, "groups": 0,
                "angle_edges_deg": edges, "angle_density": density}
    f = np.einsum("k,ki,kj->ij", w, n, n) / total
    ev, v = np.linalg.eigh(f)
    direction = (math.degrees(math.atan2(v[1, 1], v[0, 1])) + 90.0) % 180.0 - 90.0
    m4 = np.sum(w * np.exp(4j * angle)) / total
    g = np.arange(len(n)) if groups is None else np.unique(np.asarray(groups), return_inverse=True)[1].reshape(-1)
    a_se = _order_se(angle, w, g, 2)
    a4_se = _order_se(angle, w, g, 4)
    return {"tensor": f.tolist(), "eigenvalues": [float(ev[1]), float(ev[0])],
            "anisotropy": float(2.0 * (ev[1] - ev[0])), "direction_deg": direction,
            "a4": float(2.0 * abs(m4)), "direction4_deg": (math.degrees(np.angle(m4)) / 4.0 + 45.0) % 90.0 - 45.0,
            "n": int(np.count_nonzero(w > 0)), "anisotropy_se": a_se, "a4_se": a4_se, "groups": int(g.max()) + 1,
            "isotropic_expectation": math.sqrt(math.pi * float(np.sum(w * w))) / total,
            "angle_edges_deg": edges, "angle_density": density}


def _order_se(angle: np.ndarray, w: np.ndarray, groups: np.ndarray, order: int) -> float | None:
    """The delta-method standard error of 2 |<exp(i order theta)>| over the groups (`fabric_tensor`)."""
    k = int(groups.max()) + 1
    if k < 2:
        return None
    total = float(np.sum(w))
    e = np.exp(1j * order * angle)
    z = np.sum(w * e) / total
    dev = w * (e - z) / total
    dg = np.bincount(groups, weights=dev.real, minlength=k) + 1j * np.bincount(groups, weights=dev.imag, minlength=k)
    if abs(z) > 0:
        proj = (dg * np.conj(z / abs(z))).real
        var = float(np.sum(proj ** 2))
    else:
        var = 0.5 * float(np.sum(np.abs(dg) ** 2))
    return 2.0 * math.sqrt(var * k / (k - 1))


def normal_density(fabric: dict, theta, order: int = 2):
    """The contact-normal density's Fourier series at angles theta (rad, over [0, pi)), 1/rad,
    cut after the cos 2 theta term (order 2: the fabric tensor's curve) or the cos 4 theta
    term (order 4); see `fabric_tensor`."""
    theta = np.asarray(theta, dtype=np.float64)
    e = 1.0 + fabric["anisotropy"] * np.cos(2.0 * (theta - math.radians(fabric["direction_deg"])))
    if order == 4:
        e = e + fabric["a4"] * np.cos(4.0 * (theta - math.radians(fabric["direction4_deg"])))
    return e / math.pi


def _in_rect(xy: np.ndarray, window) -> np.ndarray:
    x0, y0, w, h = window
    return (xy[:, 0] >= x0) & (xy[:, 0] < x0 + w) & (xy[:, 1] >= y0) & (xy[:, 1] < y0 + h)


def rattler_threshold(friction: float | None, dim: int = 2) -> int:
    """Fewest load-bearing contacts a grain needs to be held without gravity's help: 2 with friction,
    3 (d + 1) without (in a gravity-loaded bed fewer may hold it: `rattlers`); 3-D (`dim` 3):
    2 with friction (a frictional sphere on two grains under its weight), d + 1 = 4 without.

    The issue's "fewer than 2 load-bearing contacts, or 3 for the mechanical
    count": two frictional contacts can hold a grain against gravity, a
    frictionless one needs d + 1 = 3 (the isostatic counting). Unknown friction
    (None): frictional.
    """
    frictionless = friction is not None and friction == 0.0
    if dim == 3:
        return 4 if frictionless else RATTLER_CONTACTS
    return MECHANICAL_CONTACTS if frictionless else RATTLER_CONTACTS


def grain_fabric(contacts: Contacts, use: np.ndarray, grains: np.ndarray) -> dict:
    """`fabric_tensor` of the grain-grain contacts `use` (bool (c,)) of the grains `grains` (bool (n,)):
    each contact counts half for each of its two grains among them, so a grain brings all of its
    contacts (Satake's fabric of the grains in a volume) and a window's edge cuts no grain's set
    (selecting contacts by their points would: a hexagonal lattice's window then read a = 0.02-0.04
    from its edge rows). The standard errors are over these grains."""
    gp = contacts.grain_pairs[use]
    nrm = contacts.grain_normal[use]
    a, b = gp[:, 0], np.maximum(gp[:, 1], 0)
    sa, sb = grains[a], grains[b]
    return fabric_tensor(np.concatenate([nrm[sa], nrm[sb]]), weights=np.full(int(sa.sum() + sb.sum()), 0.5),
                         groups=np.concatenate([a[sa], b[sb]]))


def gravity_up(gravity) -> np.ndarray | None:
    """The unit vector against `gravity` (m/s^2, a 2-vector), None for none (or zero): not gravity-loaded."""
    if gravity is None:
        return None
    g = np.asarray(gravity, dtype=np.float64).reshape(2)
    size = float(np.hypot(g[0], g[1]))
    return -g / size if size > 0 else None


def contact_network(p: Packing, contacts: Contacts, window, friction: float | None = None,
                    rattler_contacts: int | None = None, force_bin: float | None = None,
                    force_bins: int = 50, force_max: float = 5.0, gravity=None) -> dict:
    """Coordination, rattlers, mechanical coordination, fabric and force distribution.

    - coordination z: distinct grains touching a grain (walls excluded, as
      `measure.coordination`), its mean and distribution, over the bed and over
      the grains whose centre lies in the window;
    - rattlers: grains with fewer than `rattler_contacts` load-bearing contacts
      (default `rattler_threshold(friction)`: 2, or 3 for a frictionless bed),
      walls included, found iteratively (`rattlers`); with `gravity` (the vector
      acting on the bed, m/s^2) gravity counts as a constraint: a grain with fewer
      contacts is held when they can bear its weight (`rattlers`), so the free
      surface's grains resting in pockets are not rattlers; the mechanical coordination
      z_m is the mean over the other grains of their load-bearing contacts with
      other non-rattlers (walls excluded, as z); fractions and z_m for the bed
      and for the window's grains; z_maxwell_bed = 2 N_c / N over the bed's
      non-rattlers with the wall contacts in N_c (a wall has no degrees of freedom:
      its contact is a whole constraint on the grain), Maxwell's count: 2 d = 4
      (+ O(1/N)) for frictionless disks jammed without gravity;
    - fabric (`fabric_tensor`, `grain_fabric`) of the load-bearing grain-grain contact
      normals, with standard errors over the grains (bed; window: the contacts of the grains
      whose centre lies in it, each half for each such grain);
    - P(f/<f>): normal forces of the load-bearing grain-grain contacts whose point
      lies in the window, each divided by the mean over the window's contacts in
      its height bin (`force_bin` m, default FORCE_BIN d: under gravity the mean
      grows with depth); a probability density over [0, force_max]. None without
      stored forces.
    """
    n = p.n_grains
    k_min = rattler_threshold(friction) if rattler_contacts is None else int(rattler_contacts)
    gp = contacts.grain_pairs
    gg = gp[:, 1] >= 0
    a, b = gp[gg, 0], gp[gg, 1]
    z = np.bincount(a, minlength=n) + np.bincount(b, minlength=n)
    in_win = _in_rect(p.position, window)
    lb = contacts.load_bearing
    loaded = gp[lb]
    up = gravity_up(gravity)
    r = rattlers(n, loaded, k_min, contacts.grain_normal[lb], up)
    la, lb_ = loaded[loaded[:, 1] >= 0, 0], loaded[loaded[:, 1] >= 0, 1]
    live = ~r[la] & ~r[lb_]
    deg = np.bincount(la[live], minlength=n) + np.bincount(lb_[live], minlength=n)
    sel = ~r & in_win
    wall_held = np.bincount(loaded[(loaded[:, 1] < 0) & ~r[loaded[:, 0]], 0], minlength=n)
    out = {"n_grain_contacts": int(gg.sum()), "n_wall_contacts": int((~gg).sum()),
           "n_element_contacts": int(len(contacts.element_pairs)),
           "coordination_bed": float(2.0 * gg.sum() / n) if n else math.nan,
           "coordination_window": float(np.mean(z[in_win])) if np.any(in_win) else math.nan,
           "coordination_distribution_bed": np.bincount(z, minlength=1) / max(n, 1),
           "coordination_distribution_window": np.bincount(z[in_win], minlength=1) / max(int(in_win.sum()), 1),
           "load_bearing_fraction": float(np.mean(lb)) if len(lb) else math.nan,
           "rattler_contacts": k_min, "friction": friction, "gravity_loaded": up is not None,
           "rattler_rule": (f"held by {k_min} load-bearing contacts, or by fewer that bear its weight "
                            "(gravity counts as a constraint)" if up is not None else
                            f"held by {k_min} load-bearing contacts (the isostatic count; no gravity)"),
           "rattler_mask": r,
           "rattlers_bed": int(r.sum()), "rattler_fraction_bed": float(np.mean(r)) if n else math.nan,
           "rattler_fraction_window": float(np.mean(r[in_win])) if np.any(in_win) else math.nan,
           "z_mechanical_bed": float(np.mean(deg[~r])) if np.any(~r) else math.nan,
           "z_maxwell_bed": float(np.mean((deg + 2 * wall_held)[~r])) if np.any(~r) else math.nan,
           "z_mechanical_window": float(np.mean(deg[sel])) if np.any(sel) else math.nan}
    out["fabric_bed"] = grain_fabric(contacts, gg & lb, np.ones(n, dtype=bool))
    out["fabric_window"] = grain_fabric(contacts, gg & lb, in_win)
    out["force_distribution"] = None
    if contacts.forces:
        sel = gg & lb & _in_rect(contacts.grain_point, window)
        f = contacts.grain_fn[sel]
        y = contacts.grain_point[sel, 1]
        fb = FORCE_BIN * grain_size(p) if force_bin is None else float(force_bin)
        x0, y0, w, h = window
        nb = max(1, int(round(h / fb)))
        which = np.clip(((y - y0) / h * nb).astype(np.int64), 0, nb - 1)
        count = np.bincount(which, minlength=nb)
        mean = np.bincount(which, weights=f, minlength=nb) / np.maximum(count, 1)
        ratio = f / mean[which] if len(f) else f
        hist, edges = np.histogram(ratio, bins=force_bins, range=(0.0, force_max))
        width = edges[1] - edges[0]
        out["force_distribution"] = {
            "edges": edges, "density": hist / max(len(ratio), 1) / width, "n": int(len(ratio)),
            "height_bin_m": fb, "mean_force_N": float(np.mean(f)) if len(f) else math.nan,
            "fraction_above_mean": float(np.mean(ratio > 1.0)) if len(f) else math.nan,
            "second_moment": float(np.mean(ratio ** 2)) if len(f) else math.nan,
            "beyond_range": int(np.sum(ratio >= force_max))}
    return out


# ------------------------------------------------------------------ overlaps against depth (item 4)
def mass_above(p: Packing, heights: np.ndarray, bin_size: float | None = None) -> tuple[np.ndarray, float]:
    """Grain area above each height per unit width of the bed (m^2 / m = m), and that width (m).

    Every grain's own area (the one its mass came from), target-model outlines' overlaps counted
    with each grain: this is the weight above, not the solid fraction.

    The exact clipped area above a fine grid of levels (spacing `bin_size` m,
    default LOAD_BIN d), linearly interpolated to `heights`, divided by the
    distance between the side walls.
    """
    d = grain_size(p)
    b = LOAD_BIN * d if bin_size is None else float(bin_size)
    reach = outline_reach(p.outlines)
    lo, hi = float(np.min(p.position[:, 1] - reach)), float(np.max(p.position[:, 1] + reach))
    x_lo, x_hi = float(np.min(p.position[:, 0] - reach)), float(np.max(p.position[:, 0] + reach))
    n = max(1, int(math.ceil((hi - lo) / b)))
    levels = np.linspace(lo, hi, n + 1)
    rects = np.stack([np.full(n + 1, x_lo), levels, np.full(n + 1, x_hi), np.full(n + 1, hi + d)], axis=1)
    above = areas_in_rectangles(p.outlines, p.position, p.angle, rects, reach=reach, period=p.period)
    walls = side_walls(p)
    width = walls["right"][1] - walls["left"][1]
    return np.interp(heights, levels, above) / width, width


def overlap_profile(p: Packing, contacts: Contacts, material: BedMaterial, window,
                    bin_size: float | None = None) -> dict:
    """Overlap per contact against depth below the free surface, beside the corrected ICA paper Eq. (6)-(7).

    The load. The paper's Eq. (7) is the weight above depth D of a 1-D column of
    spheres of radius r: F = C pi r^2 rho D g, C = 2/3, i.e. the (D / 2r) spheres
    above, each m = 4/3 pi r^3 rho. Read as a 2-D bed, that column is a square
    stack of touching disks (area fraction pi/4), one column of width 2r per
    contact. A packed bed of packing fraction phi weighs, per unit width,
        p(y) = sigma_m g int_y^inf phi(y') dy'   (N/m)
    above height y, sigma_m = sum m / sum A its grains' mass per unit area
    (spheres: 4 rho r / 3 for disks, 4 rho b / 3 for ellipses; lamina: rho t);
    the integral is measured (`mass_above`: exact clipped areas). In the bulk
    p = phi sigma_m g D, and one contact per column of width w carries
        F = w p,   w = r_i + r_j (2 r at a wall),
    which for sphere-convention disks is Eq. (7) with C = 8 phi / (3 pi): the
    paper's 2/3 at phi = pi/4, the column's own packing fraction.
    The overlap. The corrected Eq. (6), Hertz inverted (physics.hertz_static_overlap):
    delta = (3 F / (4 Y* sqrt(R*)))^(2/3), R* = r_i r_j / (r_i + r_j) (a wall: r),
    Y* for the grains (walls: grain-wall), contact radii (radius + coat) as the engine.
    Depth. The free surface y_s is where a bed of uniform phi (the bed-wide phi
    at the window's heights) would end holding the mass measured above the
    window's top, so that depth D = y_s - y and p = phi sigma_m g D agree in the
    bulk. Per contact: depth, measured overlap,
    expected overlap; binned by depth (`bin_size` m, default d): mean measured
    and expected delta/r (r = (r_i + r_j)/2, a wall: r_i), their ratio, the
    largest delta/r; the curve delta/r(D) = physics.column_overlap(r, rho, D, g,
    Y, nu, C) / r at the bed's C (for the mean contact radius) and at the paper's
    C = 2/3 (how the ICA sizes its coats).
    """
    if p.mass is None:
        raise ValueError("final.npz lacks cluster_mass: the load per depth needs the grains' masses")
    d = grain_size(p)
    rc = p.contact_radius
    i, j = contacts.element_pairs[:, 0], contacts.element_pairs[:, 1]
    wall = j < 0
    ri = rc[i]
    rj = np.where(wall, 0.0, rc[np.where(wall, 0, j)])
    r_star = np.where(wall, ri, ri * rj / (ri + rj))
    width_c = np.where(wall, 2.0 * ri, ri + rj)
    r_mean = 0.5 * width_c
    sigma = float(np.sum(p.mass) / np.sum(p.area))
    y_c = contacts.element_point[:, 1]
    x0, y0, w, h = window
    above, width = mass_above(p, np.concatenate([y_c, [y0, y0 + h]]))
    above, top_above = above[:-2], above[-2:]
    phi_w = float((top_above[0] - top_above[1]) / h)
    surface = y0 + h + float(top_above[1]) / phi_w if phi_w > 0 else float(np.max(y_c))
    depth = surface - y_c
    load = width_c * sigma * material.g * above
    y_gg = physics.effective_young(material.young, material.poisson, material.young, material.poisson)
    y_gw = physics.effective_young(material.young, material.poisson, material.wall_young, material.wall_poisson)
    y_eff = np.where(wall, y_gw, y_gg)
    expected = physics.hertz_static_overlap(load, r_star, y_eff)          # Eq. (6) corrected
    measured = contacts.element_overlap
    b = d if bin_size is None else float(bin_size)
    deepest = float(np.max(depth)) if len(depth) else b
    n = max(1, int(math.ceil(max(deepest, b) / b)))
    edges = np.arange(n + 1) * b
    which = np.clip((depth / b).astype(np.int64), 0, n - 1)
    ok = depth >= 0
    cnt = np.bincount(which[ok], minlength=n)

    def mean(x):
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(cnt > 0, np.bincount(which[ok], weights=x[ok], minlength=n) / np.maximum(cnt, 1), np.nan)

    mx = np.full(n, np.nan)
    if np.any(ok):
        mx_ = np.full(n, -np.inf)
        np.maximum.at(mx_, which[ok], (measured / r_mean)[ok])
        mx = np.where(cnt > 0, mx_, np.nan)
    r_ref = float(np.mean(r_mean)) if len(r_mean) else float(np.mean(p.element_radius))
    c_bed = 2.0 * phi_w * sigma / (math.pi * material.density * r_ref)
    centres = 0.5 * (edges[:-1] + edges[1:])
    curve = np.array([physics.column_overlap(r_ref, material.density, D, material.g, material.young,
                                             material.poisson, c_bed) / r_ref for D in centres])
    paper = np.array([physics.column_overlap(r_ref, material.density, D, material.g, material.young,
                                             material.poisson) / r_ref for D in centres])
    m_mean, e_mean = mean(measured / r_mean), mean(expected / r_mean)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = m_mean / e_mean
    return {
        "surface_m": surface, "phi_for_load": phi_w, "mass_per_area_kg_m2": sigma, "bed_width_m": width,
        "young_Pa": material.young, "poisson": material.poisson, "density_kg_m3": material.density,
        "g_m_s2": material.g, "column_C": c_bed, "r_ref_m": r_ref,
        "depth_edges_m": edges, "count": cnt, "measured_mean": m_mean, "expected_mean": e_mean,
        "measured_over_expected": ratio, "measured_max": mx, "curve": curve, "curve_paper": paper,
        "overall_measured_over_expected": float(np.sum(measured[ok]) / np.sum(expected[ok])) if np.any(ok) and np.sum(expected[ok]) > 0 else math.nan,
        "max_overlap_ratio": float(np.max(measured / r_mean)) if len(measured) else math.nan,
        "per_contact": {"depth_m": depth, "overlap_m": measured, "expected_m": expected, "r_m": r_mean,
                        "wall": wall},
    }


# ------------------------------------------------------------------ g(r) (item 5)
def radial_distribution(p: Packing, region, r_max: float | None = None, dr: float | None = None) -> dict | None:
    """Radial distribution function g(r) of grain centres, for disk beds (None otherwise).

    Reference grains: centres at least r_max inside `region` [x0, y0, w, h]
    (m, the bed clear of walls and surface), so every annulus lies in the bed;
    neighbours: every grain. g(r) = N(r, r + dr) / (N_ref rho pi ((r + dr)^2 - r^2))
    (Allen & Tildesley, Computer Simulation of Liquids, section 2.6), with the
    number density rho = phi / <A>: phi the reference rectangle's packing fraction
    from exact clipped areas (`measure.areas_in_rectangles`), <A> the reference
    grains' mean area. A density counted from the centres in the rectangle jumps
    by a whole row as the rectangle's edge crosses one (a 20 x 20 hexagonal
    lattice: 2.2 % high, every g value low by as much); clipped areas move
    continuously (0.16 % there, 0.35 % on a 13 x 13 one). r_max (default RDF_MAX d)
    shrinks to fit a region too small for it; dr defaults to RDF_BIN d.

    Peaks (`rdf_peaks`) are placed from the pair distances themselves, not the bins.
    """
    if np.any(p.shape != 0):
        return None
    d = grain_size(p)
    r_max = RDF_MAX * d if r_max is None else float(r_max)
    dr = RDF_BIN * d if dr is None else float(dr)
    if not (r_max > 0 and dr > 0):
        raise ValueError(f"g(r): r_max {r_max} and dr {dr} must be positive")
    x0, y0, w, h = region
    r_asked = r_max
    r_max = min(r_max, 0.5 * min(w, h) - dr)
    if r_max <= dr:
        return None
    side = 0.0 if p.period else r_max   # a periodic x: the annuli wrap, every grain across is a reference
    ref_rect = (x0 + side, y0 + r_max, w - 2 * side, h - 2 * r_max)
    ref = _in_rect(p.position, ref_rect)
    n_ref = int(ref.sum())
    if n_ref == 0:
        return None
    rx, ry, rw, rh = ref_rect
    phi_ref = float(areas_in_rectangles(p.outlines, p.position, p.angle, [[rx, ry, rx + rw, ry + rh]],
                                        period=p.period)[0]) / (rw * rh)
    rho = phi_ref / float(np.mean(p.area[ref]))
    i, j = pairs_within(p.position, r_max, p.period)
    dist = np.hypot(*p.image(p.position[i] - p.position[j]).T)
    nb = int(math.floor(r_max / dr + 1e-9))
    edges = np.arange(nb + 1) * dr
    seen = np.concatenate([dist[ref[i]], dist[ref[j]]])       # each pair once from each reference end
    counts = np.histogram(seen, bins=edges)[0]
    distance_sum = np.histogram(seen, bins=edges, weights=seen)[0]
    shell = math.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    g = counts / (n_ref * rho * shell)
    return {"edges_m": edges, "g": g, "counts": counts, "n_reference": n_ref,
            "number_density_m2": rho, "phi_reference": phi_ref, "reference_rect_m": list(ref_rect),
            "r_max_m": float(edges[-1]), "r_max_asked_m": float(r_asked), "bin_m": dr,
            "peaks": rdf_peaks(edges, g, counts, distance_sum, n_ref)}


def rdf_peaks(edges: np.ndarray, g: np.ndarray, counts: np.ndarray, distance_sum: np.ndarray,
              n_ref: int, significance: float = RDF_PEAK_SIGMA) -> list:
    """The peaks of g(r), nearest first: local maxima of g that stand above 1, and above the
    deeper side's lowest g on the way to a higher maximum (their prominence), by more than
    `significance` standard errors of the counts (a bin's g has relative error sqrt(2 / N):
    each pair is counted from both ends). Noise on a broad peak (a polydisperse bed's
    contact peak) so makes no peaks of its own.

    A peak spans the bins around its top down to half its height, within the lowest bins
    between it and its neighbouring peaks; its position r_m is the mean distance of the
    reference pairs in those bins, so touching disks peak at d whatever the bins;
    neighbours: those pairs per reference grain; g: the top bin's value.
    """
    n = len(g)
    se = g * np.sqrt(2.0 / np.maximum(counts, 1))
    tops = []
    for k in range(n):
        left = g[k - 1] if k > 0 else -math.inf
        right = g[k + 1] if k + 1 < n else -math.inf
        if not (g[k] > left and g[k] >= right and counts[k] > 0 and g[k] - 1.0 > significance * se[k]):
            continue
        cols = []
        for step in (-1, 1):
            j, low = k + step, k
            while 0 <= j < n and not (g[j] > g[k] or (step < 0 and g[j] == g[k])):
                if g[j] < g[low]:
                    low = j
                j += step
            cols.append(low)
        col = max(cols, key=lambda c: g[c])
        if g[k] - g[col] > significance * math.hypot(se[k], se[col]):
            tops.append(k)
    out = []
    for m, k in enumerate(tops):
        lo_bound = tops[m - 1] + int(np.argmin(g[tops[m - 1]:k])) + 1 if m > 0 else 0
        hi_bound = k + int(np.argmin(g[k:tops[m + 1]])) - 1 if m + 1 < len(tops) else n - 1
        lo = k
        while lo > lo_bound and g[lo - 1] >= 0.5 * g[k]:
            lo -= 1
        hi = k
        while hi < hi_bound and g[hi + 1] >= 0.5 * g[k]:
            hi += 1
        c = int(counts[lo:hi + 1].sum())
        out.append({"r_m": float(distance_sum[lo:hi + 1].sum() / c), "g": float(g[k]),
                    "r_lo_m": float(edges[lo]), "r_hi_m": float(edges[hi + 1]), "neighbours": c / n_ref})
    return out


# ------------------------------------------------------------------ everything
def analysis_region(p: Packing) -> tuple:
    """The bed clear of walls and floor (no margin) up to its lowest surface column: [x0, y0, w, h], m."""
    walls = side_walls(p)
    surf = surface_profile(p)
    x0, x1 = walls["left"][1], walls["right"][1]
    return (x0, surf["bottom"], x1 - x0, float(np.min(surf["height"])) - surf["bottom"])


def cheap_scalars(p: Packing, margin: float = DEFAULT_MARGIN, friction: float | None = None,
                  window_info: dict | None = None, contacts: Contacts | None = None,
                  network: dict | None = None, gravity=None) -> dict:
    """The few numbers worth a column in summary.json and batch.csv (flat; bulk values, in the default window).

    phi_bulk (1) and phi_bulk_se (its standard error over the window's height
    bins), nematic_order S and nematic_director_deg (ellipses; None for disks),
    coordination and z_mechanical (window grains), rattler_fraction (fewer
    than rattler_contacts load-bearing contacts: 2, 3 for a frictionless bed,
    `rattler_threshold`; with `gravity`, the vector acting on the bed in m/s^2,
    fewer that bear the grain's weight hold it: `rattlers`), fabric_anisotropy
    (the window's grains' contacts) and fabric_anisotropy_se (its standard error over
    the grains, `fabric_tensor`), contacts_source ("engine" or "geometry"). Cost: the
    window and the contacts, no profiles.
    """
    win = window_info or default_window(p, margin)
    c = contacts or find_contacts(p)
    net = network or contact_network(p, c, win["window"], friction, gravity=gravity)
    ell = p.shape == 1
    s = direction = None
    if np.any(ell):
        inside = ell & _in_rect(p.position, win["window"])
        s_, dir_ = nematic_order(p.angle[inside])
        s, direction = s_, math.degrees(dir_)
    return {"phi_bulk": win["phi"], "phi_bulk_se": win["phi_se"], "phi_bulk_bins": win["bins"],
            "window_fallback": win["fallback"],
            "nematic_order": s, "nematic_director_deg": direction,
            "coordination": net["coordination_window"], "z_mechanical": net["z_mechanical_window"],
            "rattler_fraction": net["rattler_fraction_window"], "rattler_contacts": net["rattler_contacts"],
            "fabric_anisotropy": net["fabric_window"]["anisotropy"],
            "fabric_anisotropy_se": net["fabric_window"]["anisotropy_se"], "contacts_source": c.source}


def analyse(p: Packing, material: BedMaterial | None = None, margin: float = DEFAULT_MARGIN,
            bin_size: float | None = None, wall_bin: float | None = None,
            friction: float | None = None, rdf_bin: float | None = None, rdf_max: float | None = None,
            window: dict | None = None) -> dict:
    """Every item of the analysis for one packing, as a dict (NumPy arrays where a profile is).

    window: the window to read (`default_window`'s keys, measured on a given rectangle), else
    `default_window`'s.

    margin: default-window margin, grain sizes; bin_size: height bins (m,
    default d); wall_bin: wall-profile bins (m, default WALL_BIN d); friction:
    the grains' friction coefficient (sets the rattler threshold); the gravity
    the rattlers are judged under is `material.gravity`. Without
    `material` the overlaps against depth (item 4) are left out, the rattlers are by the isostatic count, and so is the
    force distribution without stored forces, and the overlaps in a bed without gravity at the
    end (nothing loads them by depth); `notes` says what was left out and why.
    """
    notes = []
    d = grain_size(p)
    win = default_window(p, margin, bin_size) if window is None else window
    x0, y0, w, h = win["window"]
    surf = surface_profile(p)
    top = float(np.max(surf["height"]))
    hp = height_profile(p, (x0, x0 + w), (surf["bottom"], top), bin_size)
    walls = wall_profiles(p, (y0, y0 + h), wall_bin)
    if not walls:
        notes.append("no vertical side walls: no wall profiles")
    orient = orientation(p, win["window"], bin_size=bin_size)
    if orient is None:
        notes.append("no ellipses: orientation (item 2) does not apply")
    contacts = find_contacts(p)
    gravity = None if material is None else material.gravity
    net = contact_network(p, contacts, win["window"], friction, gravity=gravity)
    if not contacts.forces:
        notes.append("final.npz holds no contact forces: contacts found from the overlaps (radius + coat), "
                     "every touching contact counted as load-bearing, no force distribution")
    overlaps = None
    if material is None:
        notes.append("no material (Y, nu, density, g): overlaps against depth (item 4) left out")
    elif not material.g > 0:
        notes.append("no gravity at the end of the run: overlaps against depth (item 4, Eq. (6)-(7): the "
                     "weight above each contact) left out")
    elif p.mass is None:
        notes.append("final.npz lacks cluster_mass: overlaps against depth (item 4) left out")
    elif len(contacts.element_pairs) == 0:
        notes.append("no contacts: overlaps against depth (item 4) left out")
    else:
        overlaps = overlap_profile(p, contacts, material, win["window"], bin_size)
    rdf = radial_distribution(p, analysis_region(p), rdf_max, rdf_bin)
    if rdf is not None and rdf["r_max_m"] < rdf["r_max_asked_m"] * (1 - 1e-9) - rdf["bin_m"]:
        notes.append(f"g(r) reaches {rdf['r_max_m'] / d:.3g} d, not the {rdf['r_max_asked_m'] / d:.3g} d asked: "
                     "the bed clear of walls and surface is too small")
    if rdf is None:
        notes.append("g(r) (item 5) is for disk beds with room for r_max inside the bed: left out"
                     if np.all(p.shape == 0) else "g(r) (item 5) is for disk beds: left out")
    return {
        "n_grains": p.n_grains, "n_elements": p.n_elements, "grain_size_m": d,
        "grain_size_note": "d = mean of the grains' largest dimension 2a (disk diameter, ellipse major axis)",
        "area_model": area_model_of(p), "shapes": p.area_model,
        "window": win, "surface": {"edges_m": surf["edges"], "height_m": surf["height"]},
        "height_profile": hp, "wall_profiles": walls, "orientation": orient,
        "contacts": net | {"source": contacts.source, "forces_available": contacts.forces},
        "overlaps": overlaps, "rdf": rdf, "scalars": cheap_scalars(p, margin, friction, win, contacts, net, gravity),
        "notes": notes,
    }
