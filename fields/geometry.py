"""The dimension: the one place that knows whether the bed is 2-D or 3-D.

`Dimension` gives the engine its types (positions and forces are vectors of
`dim`; orientation, angular velocity, moment and inertia are scalars in 2-D and
a unit quaternion and 3-vectors in 3-D) and its neighbour stencil. The ti.func
helpers below dispatch on the length of the vectors they are given, at compile
time, so a kernel written once with them compiles to 2-D or 3-D arithmetic; the
2-D arithmetic is the same, operation for operation, as the 2-D engine's.

Conventions in 3-D (fields/rotation3d.py): a quaternion is (w, x, y, z), scalar
first, body -> world; angular velocities and moments are world-frame vectors.
Gravity points along -y in 2-D and along -z in 3-D (the last axis is up).
"""

from dataclasses import dataclass
from itertools import product

import taichi as ti


@dataclass(frozen=True)
class Dimension:
    dim: int   # 2 or 3

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"dimension {self.dim!r}: the engine runs in 2 or 3 dimensions")

    def vector(self, real):
        """Positions, velocities, forces, tangential histories."""
        return ti.types.vector(self.dim, real)

    def orientation(self, real):
        """The angle (2-D, rad) or the unit quaternion (3-D)."""
        return real if self.dim == 2 else ti.types.vector(4, real)

    def angular(self, real):
        """Angular velocity, moment, angular momentum: a scalar (about z) or a world 3-vector."""
        return real if self.dim == 2 else ti.types.vector(3, real)

    @property
    def angular_size(self) -> int:
        return 1 if self.dim == 2 else 3

    @property
    def columns(self) -> list:
        """The neighbour stencil's columns: the offsets in every axis but the last of the cells
        an element searches (each column's cells along the last axis are contiguous in the
        cells' numbering, so a column is one loop): 3 columns in 2-D, 9 in 3-D."""
        return list(product(range(-1, 2), repeat=self.dim - 1))


@ti.func
def cross(a, b):
    """a x b: its z component for 2-vectors (a moment about z), the vector for 3-vectors."""
    if ti.static(a.n == 3):
        return a.cross(b)
    else:
        return a[0] * b[1] - a[1] * b[0]


@ti.func
def perp(r):
    """omega_z x r divided by omega: (-r_y, r_x) (2-D)."""
    return ti.Vector([-r[1], r[0]])


@ti.func
def spin(w, r):
    """The velocity w x r of the point at r from the centre of a body spinning at w (w a
    scalar about z for a 2-vector r; a 3-vector otherwise)."""
    if ti.static(r.n == 3):
        return w.cross(r)
    else:
        return w * perp(r)


@ti.func
def tangent_basis(n):
    """Two unit vectors completing the unit 3-vector n to a right-handed orthonormal basis,
    without branches on n's direction but its sign (Duff, Burgess, Christensen, Hery,
    Kensler, Liani & Villemin, "Building an orthonormal basis, revisited", J. Computer
    Graphics Techniques 6 (2017) 1)."""
    s = 1.0 if n[2] >= 0.0 else -1.0
    a = -1.0 / (s + n[2])
    b = n[0] * n[1] * a
    return ti.Vector([1.0 + s * n[0] * n[0] * a, s * b, -s * n[0]]), ti.Vector([b, s + n[1] * n[1] * a, -n[1]])


@ti.func
def onto_tangent(hist, n):
    """A tangential history carried into the current tangent plane of the unit normal n,
    keeping its length: the contact frame turns with the contact (LIGGGHTS
    tangential_history: the shear displacement projected and rescaled). In 2-D the tangent
    line is perp(n) and the history becomes +-|h| perp(n) by the sign of its component."""
    out = zeros_like(hist)
    if ti.static(hist.n == 3):
        p = hist - hist.dot(n) * n
        p2 = p.norm_sqr()
        if p2 > 0.0:
            out = p * ti.sqrt(hist.norm_sqr() / p2)
    else:
        t = perp(n)
        h_t = hist.dot(t)
        out = ti.Vector([0.0, 0.0])
        if h_t != 0.0:
            out = (hist.norm() if h_t > 0.0 else -hist.norm()) * t
    return out


@ti.func
def zeros_like(v):
    """A vector of +0.0 (the default float type) as long as v (ti.zero(v) is v * 0: -0.0 where v < 0)."""
    return ti.Vector([0.0 for _ in ti.static(range(v.n))])


@ti.func
def both(a, b):
    """a and b as 1 or 0, without branches: Taichi's `and` short-circuits through control
    flow (the candidate loop of a 27 000-element neighbour build: 2.98 ms with `and`, 1.76 ms
    with this)."""
    return ti.cast(a, ti.i32) & ti.cast(b, ti.i32)
