"""2-D vector helpers shared by the kernels (the one place that knows the dimension).

dot, norm2 and norm are Taichi's Vector.dot, norm_sqr and norm written out for
two components, in the same order (a0 b0 + a1 b1), so the kernels compute the
same bits. Taichi builds its own through sum and _reduce, ti.funcs translated
anew at each call, for every component. Taichi translates each kernel at every
start, before it looks in the offline cache; in the stepping kernel of the
27 000-element ellipse bed, these and Matrix.zero's fill made 2658 of the
10 954 syntax-tree nodes it visited, and with these helpers (and zero rows
written as literal lists, grid.py) it visits 8901.
"""

import taichi as ti


@ti.func
def dot(a, b):
    """a . b of 2-vectors."""
    return a[0] * b[0] + a[1] * b[1]


@ti.func
def norm2(v):
    """|v|^2 of a 2-vector."""
    return v[0] * v[0] + v[1] * v[1]


@ti.func
def norm(v):
    """|v| of a 2-vector."""
    return ti.sqrt(v[0] * v[0] + v[1] * v[1])


@ti.func
def cross(a, b):
    """z component of a x b for 2-vectors."""
    return a[0] * b[1] - a[1] * b[0]


@ti.func
def perp(r):
    """omega_z x r divided by omega: (-r_y, r_x)."""
    return ti.Vector([-r[1], r[0]])


@ti.func
def both(a, b):
    """a and b as 1 or 0, without branches: Taichi's `and` short-circuits through control
    flow (the candidate loop of a 27 000-element neighbour build: 2.98 ms with `and`, 1.76 ms
    with this)."""
    return ti.cast(a, ti.i32) & ti.cast(b, ti.i32)
