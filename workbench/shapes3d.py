"""Grain geometry in 3-D: spheres, glued-sphere ellipsoids and clumps as rigid clusters of spheres.

A grain is k spherical elements at `offsets` (k, 3) in its body frame: the mass
centre at the origin and the principal axes of inertia along x, y, z, the
smallest moment about x (the major axis of an ellipsoid a >= b >= c).

Placement (the 2-D `workbench.shapes.inscribed_elements` taken to 3-D): every
element is the largest sphere inside the ellipsoid about its centre, and the
centres lie on the ellipsoid's medial set, where such spheres touch the surface.
For a point (x, y, 0) the nearest surface points have
q = (x a^2 / (a^2 - c^2), y b^2 / (b^2 - c^2), +-z_q) (Lagrange's condition with
multiplier -c^2), at distance

    r_in(x, y) = c sqrt(1 - x^2 / (a^2 - c^2) - y^2 / (b^2 - c^2))            (1)

inside the medial ellipse x^2 / x_c^2 + y^2 / y_c^2 <= 1, x_c = (a^2 - c^2) / a,
y_c = (b^2 - c^2) / b; a sphere centred on its rim touches a vertex (x_c + c^2 / a = a).

- prolate spheroid (a > b = c): the medial ellipse is the segment |x| <= x_c
  and (1) is the 2-D profile: a chain of n spheres equispaced on it, exactly
  `workbench.shapes.inscribed_elements(a, b, n)`;
- oblate spheroid (a = b > c) and general ellipsoid (b > c): `rings` K: a
  sphere at the centre and K rings, ring k at scale s = k / K of the medial
  ellipse holding 4k centres at parameter angles 2 pi j / (4k), so each ring
  has the points on both axes and the placement keeps the ellipsoid's three
  mirror planes: 1 + 2K(K + 1) spheres, radii by (1).

The union lies inside the ellipsoid and touches its vertices. Its volume
against 4/3 pi a b c (`union_volume_error`; chains exact by `chain_moments`,
rings by `union_moments` to +- 2e-4, four standard errors):

    prolate (7.5, 2.5, 2.5) mm   n = 5: -0.248   n = 9: -0.0625   n = 15: -0.0204   n = 25: -0.0069
    oblate (5, 5, 2) mm          K = 2: -0.453   K = 3: -0.221    K = 5: -0.082     K = 8: -0.032
    ellipsoid (6, 4, 2.5) mm     K = 2: -0.268   K = 3: -0.129    K = 5: -0.048     K = 8: -0.019

(K = 2, 3, 5, 8: 13, 25, 61, 145 spheres.) The 2-D ellipse's n = 9 covers
0.961 of its area; the same chain fills 0.9375 of the spheroid's volume.

Mass and inertia come from the grain's *shape*, never from summing overlapping
spheres: `shape_model` target uses the ellipsoid, m = rho 4/3 pi a b c,
I = m/5 (b^2 + c^2, a^2 + c^2, a^2 + b^2); union uses the union of the spheres:
exact for spheres on one axis (`chain_moments`, a body of revolution whose
profile is piecewise one sphere's, integrated in closed form) and otherwise by
`union_moments`: the union along each of a grid of lines parallel to x is a
union of intervals, integrated exactly; the lines form a randomly shifted
square grid over (y, z), so each shift is an unbiased estimate, and the mean of
`shifts` independent shifts comes with its standard error.

Clumps: a CSV of sphere centres and radii (x,y,z,r per line, m; an optional
header `x,y,z,r`; `#` comments), the template LIGGGHTS multisphere and Yade
clumps use (`read_clump`, `write_clump`, `make_clump`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
import numpy as np
from numpy.polynomial import polynomial as P

from .errors import WorkbenchError
from .shapes import axis_pieces, inscribed_elements

UNION_LINES = 192     # lines per side of the (y, z) grid of `union_moments`
UNION_SHIFTS = 16     # independent random shifts of that grid (the standard error's sample)
CLUMP_COLUMNS = ("x", "y", "z", "r")
LENGTH_RANGE = (1e-30, 1e30)   # m: a grain's lengths, its volume and inertia (L^3, rho L^5) within float64
RINGS_MAX = 20        # the most rings of `medial_elements`: 1 + 2K(K + 1) = 841 spheres; `union_moments`
                      # holds (UNION_LINES^2, spheres) arrays, about 1.2 MB a sphere (1 GB at K = 20)


@dataclass(frozen=True)
class MassProperties:
    """Mass, centre and inertia of a body, with standard errors where a quadrature gave them."""
    mass: float               # kg
    centre: np.ndarray        # (3,) mass centre, m
    tensor: np.ndarray        # (3, 3) inertia tensor about the centre, kg m^2
    moments: np.ndarray       # (3,) principal moments, ascending, kg m^2
    axes: np.ndarray          # (3, 3) principal axes as columns (right-handed), 1
    volume: float             # m^3
    volume_se: float          # standard error of volume (0: exact), m^3
    tensor_se: np.ndarray     # (3, 3) standard errors of tensor (0: exact), kg m^2


@dataclass(frozen=True)
class GrainShape3D:
    kind: str                 # "sphere", "prolate", "oblate", "ellipsoid" or "clump"
    axes: tuple               # semi-axes (a, b, c), a >= b >= c, m (clump: of the ellipsoid of equal m and I)
    offsets: np.ndarray       # (k, 3) element centres in the body frame, m
    radii: np.ndarray         # (k,) element radii, m
    volume: float             # volume the solid fraction counts, m^3
    mass: float               # kg
    inertia: np.ndarray       # (3,) principal moments about the body x, y, z axes, kg m^2
    target_volume: float      # 4/3 pi a b c (clump: the union's), m^3
    union_volume: float       # volume of the union of the elements, m^3
    union_volume_se: float    # standard error of union_volume (0: exact), m^3
    shape_model: str          # "target" or "union": which shape gave volume, mass, inertia
    frame: np.ndarray         # (3, 3) body axes as columns in the input frame (ellipsoids: identity)
    origin: np.ndarray        # (3,) mass centre in the input frame, m (ellipsoids: 0)

    @property
    def n_elements(self) -> int:
        return int(self.radii.shape[0])

    @cached_property
    def bounding_radius(self) -> float:
        """Radius of the smallest sphere about the mass centre holding every element, m (read once:
        a bed asks it of every grain)."""
        return float(np.max(np.linalg.norm(self.offsets, axis=1) + self.radii))

    def inertia_tensor(self, orientation=None) -> np.ndarray:
        """Inertia tensor (3, 3) about the mass centre, kg m^2: in the input frame (default), or of
        the body turned by `orientation` (a rotation matrix, body to world): Q diag(inertia) Q^T."""
        q = self.frame if orientation is None else np.asarray(orientation, dtype=np.float64)
        return q @ np.diag(self.inertia) @ q.T

    @property
    def union_volume_error(self) -> float:
        """(union volume - 4/3 pi a b c) / (4/3 pi a b c): how closely the elements fill the ellipsoid."""
        return self.union_volume / self.target_volume - 1.0


# ------------------------------------------------------------------ target shapes
def ellipsoid_mass_properties(a: float, b: float, c: float, density: float) -> MassProperties:
    """Solid ellipsoid: m = rho 4/3 pi a b c, I = m/5 diag(b^2 + c^2, a^2 + c^2, a^2 + b^2) (a sphere: 2/5 m r^2)."""
    v = 4.0 / 3.0 * math.pi * a * b * c
    m = density * v
    moments = m / 5.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    tensor = np.diag(moments)
    order = np.argsort(moments, kind="stable")
    return MassProperties(m, np.zeros(3), tensor, moments[order], np.eye(3)[:, order] * _handed(order),
                          v, 0.0, np.zeros((3, 3)))


def _handed(order) -> np.ndarray:
    """Column signs making the permuted identity right-handed."""
    s = np.ones(3)
    if np.linalg.det(np.eye(3)[:, order]) < 0:
        s[2] = -1.0
    return s


def medial_elements(a: float, b: float, c: float, rings: int) -> tuple[np.ndarray, np.ndarray]:
    """Centres (k, 3) and radii (k,) of the ring placement on the medial ellipse, eq. (1), m."""
    if rings < 1:
        raise ValueError(f"medial_elements: rings must be >= 1, got {rings}")
    xc, yc = (a * a - c * c) / a, (b * b - c * c) / b
    pts = [np.zeros((1, 2))]
    for k in range(1, rings + 1):
        t = 2.0 * math.pi * np.arange(4 * k) / (4 * k)
        s = k / rings
        pts.append(np.stack([s * xc * np.cos(t), s * yc * np.sin(t)], axis=1))
    xy = np.concatenate(pts)
    xy[np.abs(xy) < 1e-15 * a] = 0.0        # cos(pi/2) is 6e-17, not 0: keep the mirror planes exact
    centres = np.column_stack([xy, np.zeros(len(xy))])
    arg = 1.0 - xy[:, 0] ** 2 / (a * a - c * c) - xy[:, 1] ** 2 / (b * b - c * c)
    return centres, c * np.sqrt(np.clip(arg, 0.0, None))


# ------------------------------------------------------------------ exact union on one axis
def chain_moments(x, r, density: float = 1.0) -> MassProperties:
    """Exact mass properties of the union of spheres centred on the x axis at x (k,), radii r (k,).

    On each piece h^2 = r_k^2 - (x - x_k)^2 is a polynomial, so V = int pi h^2 dx,
    int x dV, int x^2 dV and int pi h^4 / 2 dx (the axial moment) are integrated in
    closed form; the transverse moment is int (x - x_G)^2 dV + int pi h^4 / 4 dx.
    """
    x, r = np.asarray(x, dtype=np.float64), np.asarray(r, dtype=np.float64)
    v = m1 = m2 = h4 = 0.0
    for lo, hi, k in axis_pieces(x, r):
        h2 = np.array([r[k] ** 2 - x[k] ** 2, 2.0 * x[k], -1.0])    # h^2 as a polynomial in x
        for coef, acc in ((h2, "v"), (P.polymul(h2, [0.0, 1.0]), "m1"), (P.polymul(h2, [0.0, 0.0, 1.0]), "m2"),
                          (P.polymul(h2, h2), "h4")):
            antider = P.polyint(coef)
            val = float(P.polyval(hi, antider) - P.polyval(lo, antider))
            if acc == "v":
                v += math.pi * val
            elif acc == "m1":
                m1 += math.pi * val
            elif acc == "m2":
                m2 += math.pi * val
            else:
                h4 += math.pi * val
    xg = m1 / v
    axial = 0.5 * h4
    transverse = (m2 - v * xg * xg) + 0.25 * h4
    moments = density * np.array([axial, transverse, transverse])
    centre = np.array([xg, 0.0, 0.0])
    return MassProperties(density * v, centre, np.diag(moments), moments, np.eye(3), v, 0.0, np.zeros((3, 3)))


# ------------------------------------------------------------------ union of spheres by exact chords
def interval_union_moments(starts: np.ndarray, ends: np.ndarray, powers: int = 1, counts=None) -> np.ndarray:
    """int x^p dx over the union of the intervals on each line, p = 0 .. powers - 1: (L, powers), exact.

    starts, ends (L, K): K intervals a line (empty where end <= start). Sorted by
    start, an interval adds only its part beyond the largest end before it (the
    interval reaching that end starts earlier, so it covers the rest).
    counts (L,), lengths alone (powers 1): line i's intervals are its first counts[i]
    columns, the rest empty; the lines are then sorted and summed in groups of a width
    (a power of two, at most K) holding their intervals, the pieces summed K wide as
    without counts (the same bits; a line of a few intervals no longer pays K's work).
    """
    if powers == 1 and counts is not None:
        n_lines, k = starts.shape
        width = np.minimum(2 ** np.ceil(np.log2(np.maximum(counts, 1))).astype(np.int64), k)
        pieces = np.zeros((n_lines, k))
        for w in np.unique(width).tolist():
            rows = np.flatnonzero(width == w)
            lo, e, new = _union_pieces(starts[rows, :w], ends[rows, :w])
            pieces[rows, :w] = np.where(new, e - lo, 0.0)
        return np.sum(pieces, axis=1)[:, None]
    lo, e, new = _union_pieces(starts, ends)
    if powers == 1:
        return np.sum(np.where(new, e - lo, 0.0), axis=1)[:, None]
    lo = np.where(new, lo, 0.0)
    hi = np.where(new, e, 0.0)
    return np.stack([np.sum((hi ** (p + 1) - lo ** (p + 1)) / (p + 1), axis=1) for p in range(powers)], axis=1)


def _union_pieces(starts: np.ndarray, ends: np.ndarray):
    """Each line's intervals sorted by start: where each one's new part begins, its end, and
    whether it has one ((L, K) each; an empty interval sorts last and has none)."""
    ok = ends > starts
    s = np.where(ok, starts, np.inf)
    e = np.where(ok, ends, -np.inf)
    n_lines, k = s.shape
    order = np.argsort(s, axis=1)
    order += (np.arange(n_lines) * k)[:, None]           # flat indices: one gather a row
    s, e = np.take(s, order), np.take(e, order)
    prev = np.empty_like(e)                              # the largest end before each interval
    prev[:, 0] = -np.inf
    if k > 1:
        run = e[:, 0].copy()
        prev[:, 1] = run
        for j in range(1, k - 1):                        # column by column: every line at once
            np.maximum(run, e[:, j], out=run)
            prev[:, j + 1] = run
    lo = np.maximum(s, prev)
    return lo, e, e > lo


def union_moments(centres, radii, density: float = 1.0, lines: int = UNION_LINES, shifts: int = UNION_SHIFTS,
                  seed: int = 0) -> MassProperties:
    """Mass properties of the union of spheres (centres (k, 3), radii (k,), m) with standard errors.

    Each of `shifts` estimates integrates the union exactly along lines parallel
    to x (`interval_union_moments`) on a lines x lines grid over the (y, z)
    bounding square, shifted by a uniform random fraction of a cell in y and z
    (a randomly shifted lattice rule, seeded by `seed`): E[h^2 sum f(y_j, z_k)] =
    int f dy dz, so each shift is unbiased. Returned: the mean's volume, centre
    and tensor; volume_se and tensor_se are the shifts' standard deviation /
    sqrt(shifts) (the error is within 4 of them at 99.9 %: Student's t with
    15 degrees of freedom at the default 16 shifts). Two overlapping unit
    spheres (r 1 and 0.7, 1.2 apart, the test's): volume_se 6e-6 of the volume.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if shifts < 2 or lines < 1:
        raise ValueError(f"union_moments: shifts must be >= 2 and lines >= 1, got {shifts}, {lines}")
    ref = 0.5 * (np.min(c - r[:, None], axis=0) + np.max(c + r[:, None], axis=0))
    c = c - ref                                    # centred: the powers of x lose no digits
    lo = np.min(c[:, 1:] - r[:, None], axis=0)
    span = float(np.max(np.max(c[:, 1:] + r[:, None], axis=0) - lo))
    h = span / lines
    rng = np.random.default_rng(seed)
    raw = []
    for _ in range(shifts):
        u = rng.random(2)
        gy = lo[0] + (np.arange(lines) + u[0]) * h
        gz = lo[1] + (np.arange(lines) + u[1]) * h
        yy, zz = (g.reshape(-1) for g in np.meshgrid(gy, gz, indexing="ij"))
        w2 = r[None] ** 2 - (yy[:, None] - c[None, :, 1]) ** 2 - (zz[:, None] - c[None, :, 2]) ** 2
        hit = np.any(w2 > 0.0, axis=1)
        w = np.sqrt(np.clip(w2[hit], 0.0, None))
        mom = interval_union_moments(c[None, :, 0] - w, np.where(w > 0, c[None, :, 0] + w, -np.inf), 3)
        y, z = yy[hit], zz[hit]
        l0, l1, l2 = mom[:, 0], mom[:, 1], mom[:, 2]
        raw.append(h * h * np.array([np.sum(l0), np.sum(l1), np.sum(y * l0), np.sum(z * l0),
                                     np.sum(l2), np.sum(y * y * l0), np.sum(z * z * l0),
                                     np.sum(y * l1), np.sum(z * l1), np.sum(y * z * l0)]))
    raw = np.array(raw)
    derived = [_derive(row) for row in raw]
    v, centre, tensor = _derive(raw.mean(axis=0))
    se = math.sqrt(shifts)
    v_se = float(np.std([d[0] for d in derived], ddof=1)) / se
    t_se = np.std([d[2] for d in derived], axis=0, ddof=1) / se
    moments, axes = principal(density * tensor)
    return MassProperties(density * v, centre + ref, density * tensor, moments, axes, v, v_se, density * t_se)


def _derive(row: np.ndarray):
    """Volume, centre and inertia per unit density from the raw moments of `union_moments`."""
    v, mx, my, mz, sxx, syy, szz, sxy, sxz, syz = row
    g = np.array([mx, my, mz]) / v
    s = np.array([[sxx, sxy, sxz], [sxy, syy, syz], [sxz, syz, szz]]) - v * np.outer(g, g)
    return float(v), g, np.trace(s) * np.eye(3) - s


def principal(tensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments (ascending) and axes (columns, right-handed) of a symmetric inertia tensor."""
    moments, axes = np.linalg.eigh(0.5 * (tensor + tensor.T))
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return moments, axes


# ------------------------------------------------------------------ grains
def make_sphere(radius: float, density: float) -> GrainShape3D:
    """A one-element grain: m = rho 4/3 pi r^3, I = 2/5 m r^2 (`ellipsoid_mass_properties`' terms
    with a = b = c, without its sorting of the three equal moments: a bed makes one a grain)."""
    v = 4.0 / 3.0 * math.pi * radius * radius * radius
    m = density * v
    moments = np.full(3, m / 5.0 * (radius * radius + radius * radius))
    return GrainShape3D("sphere", (radius, radius, radius), np.zeros((1, 3)), np.array([radius]), v,
                        m, moments, v, v, 0.0, "target", np.eye(3), np.zeros(3))


def make_ellipsoid(a: float, b: float, c: float, density: float, n_elements: int = 9, rings: int = 3,
                   shape_model: str = "target", lines: int = UNION_LINES, shifts: int = UNION_SHIFTS,
                   seed: int = 0) -> GrainShape3D:
    """A glued-sphere ellipsoid a >= b >= c (m): a chain of n_elements if b == c (prolate), else `rings`.

    shape_model target: volume, mass and inertia of the ellipsoid; union: of the
    union of the elements (exact for a chain, else `union_moments` with its
    lines, shifts and seed).
    """
    if not (a >= b >= c > 0):
        raise ValueError(f"make_ellipsoid: semi-axes must satisfy a >= b >= c > 0, got {a}, {b}, {c}")
    if shape_model not in ("target", "union"):
        raise ValueError(f"make_ellipsoid: shape_model must be 'target' or 'union', got {shape_model!r}")
    if a == c:
        return make_sphere(a, density)
    if b == c:
        kind = "prolate"
        x, radii = inscribed_elements(a, b, n_elements)
        offsets = np.column_stack([x, np.zeros((len(x), 2))])
        union = chain_moments(x, radii, density)
    else:
        kind = "oblate" if a == b else "ellipsoid"
        offsets, radii = medial_elements(a, b, c, rings)
        union = union_moments(offsets, radii, density, lines, shifts, seed)
        # the placement keeps the three mirror planes: the union's centre is 0, its axes x, y, z
        union = replace(union, centre=np.zeros(3), tensor=np.diag(np.diag(union.tensor)),
                               moments=np.diag(union.tensor).copy(), axes=np.eye(3))
    target = ellipsoid_mass_properties(a, b, c, density)
    use = target if shape_model == "target" else union
    return GrainShape3D(kind, (a, b, c), offsets, radii, use.volume, use.mass, np.diag(use.tensor).copy(),
                        target.volume, union.volume, union.volume_se, shape_model, np.eye(3), np.zeros(3))


def make_prolate(a: float, b: float, density: float, n_elements: int = 9, **kw) -> GrainShape3D:
    """Prolate spheroid (a, b, b), a > b: a chain of n_elements on its axis (`make_ellipsoid`)."""
    return make_ellipsoid(a, b, b, density, n_elements=n_elements, **kw)


def make_oblate(a: float, c: float, density: float, rings: int = 3, **kw) -> GrainShape3D:
    """Oblate spheroid (a, a, c), a > c: `rings` rings on its equatorial medial disk (`make_ellipsoid`)."""
    return make_ellipsoid(a, a, c, density, rings=rings, **kw)


def make_clump(centres, radii, density: float, lines: int = UNION_LINES, shifts: int = UNION_SHIFTS,
               seed: int = 0) -> GrainShape3D:
    """A clump of spheres (centres (k, 3), radii (k,), m, in any frame): mass properties of their union.

    The body frame is the union's principal frame (`frame` its axes in the input
    frame, `origin` its mass centre there); one sphere is exact (`make_sphere`),
    spheres on one line exactly too (`chain_moments`), others by `union_moments`.
    `axes` are those of the ellipsoid of the same mass and principal moments.
    """
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    line = _common_line(c)
    if line is not None:
        base, u = line
        mp = chain_moments((c - base) @ u, r, density)
        frame = _frame_with_x(u)
        mp = replace(mp, centre=base + mp.centre[0] * u, axes=frame)
    else:
        mp = union_moments(c, r, density, lines, shifts, seed)
    frame = mp.axes
    offsets = (c - mp.centre) @ frame
    i1, i2, i3 = mp.moments
    semi = np.sqrt(np.clip(2.5 / mp.mass * np.array([i2 + i3 - i1, i1 + i3 - i2, i1 + i2 - i3]), 0.0, None))
    return GrainShape3D("clump", tuple(float(s) for s in semi), offsets, r, mp.volume, mp.mass, mp.moments.copy(),
                        mp.volume, mp.volume, mp.volume_se, "union", frame, mp.centre)


def _common_line(c: np.ndarray):
    """(a point, unit direction) of the line through every centre, or None (several lines or one point)."""
    if len(c) == 1:
        return c[0].copy(), np.array([1.0, 0.0, 0.0])
    d = c - c[0]
    far = int(np.argmax(np.linalg.norm(d, axis=1)))
    length = float(np.linalg.norm(d[far]))
    if length == 0.0:
        return c[0].copy(), np.array([1.0, 0.0, 0.0])
    u = d[far] / length
    off = d - np.outer(d @ u, u)
    if np.max(np.linalg.norm(off, axis=1)) <= 1e-12 * length:
        return c[0].copy(), u
    return None


def _frame_with_x(u: np.ndarray) -> np.ndarray:
    """A right-handed frame (columns) whose first axis is u."""
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    v = np.cross(u, helper)
    v /= np.linalg.norm(v)
    return np.column_stack([u, v, np.cross(u, v)])


# ------------------------------------------------------------------ clump files
def read_clump(path) -> tuple[np.ndarray, np.ndarray]:
    """Sphere centres (k, 3) and radii (k,) of a clump CSV (x,y,z,r a line, m); WorkbenchError naming the line."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise WorkbenchError(f"{path}: cannot read the clump file ({exc.__class__.__name__}): "
                             "give a CSV of sphere centres and radii, x,y,z,r a line") from None
    rows = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        cells = [s.strip() for s in line.split(",")]
        if not rows and [s.lower() for s in cells] == list(CLUMP_COLUMNS):
            continue
        if len(cells) != 4:
            raise WorkbenchError(f"{path}:{number}: '{line}' has {len(cells)} values: a line is x,y,z,r (m)")
        try:
            vals = [float(s) for s in cells]
        except ValueError:
            raise WorkbenchError(f"{path}:{number}: '{line}' is not four numbers: a line is x,y,z,r (m)") from None
        if not all(math.isfinite(v) for v in vals):
            raise WorkbenchError(f"{path}:{number}: '{line}': the values must be finite")
        if not vals[3] > 0.0:
            raise WorkbenchError(f"{path}:{number}: r = {vals[3]:g}: a sphere's radius must be > 0")
        lo, hi = LENGTH_RANGE
        far = max(range(3), key=lambda k: abs(vals[k]))
        if not lo <= vals[3] <= hi or abs(vals[far]) > hi:
            name, v = ("r", vals[3]) if not lo <= vals[3] <= hi else ("xyz"[far], vals[far])
            raise WorkbenchError(f"{path}:{number}: {name} = {v:g}: a clump's lengths lie within {lo:g} to {hi:g} m "
                                 "(its volume and inertia in floating point)")
        rows.append(vals)
    if not rows:
        raise WorkbenchError(f"{path}: no spheres: a clump file has one line x,y,z,r (m) a sphere")
    arr = np.array(rows)
    return arr[:, :3].copy(), arr[:, 3].copy()


def write_clump(path, centres, radii) -> None:
    """Write a clump CSV (header x,y,z,r; values to full float64 precision) that `read_clump` reads back exactly."""
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    lines = [",".join(CLUMP_COLUMNS)] + [",".join(repr(float(v)) for v in (*ci, ri)) for ci, ri in zip(c, r)]
    Path(path).write_text("\n".join(lines) + "\n")
