"""2-D vector helpers shared by the kernels (the one place that knows the dimension).

dot and norm2 are Taichi's Vector.dot and Vector.norm_sqr written out for two
components, in the same order (a0 b0 + a1 b1), so the kernels compute the same
bits. Taichi translates its own through sum and _reduce, ti.funcs built anew at
each call, for every component: in the 27 000-element ellipse bed's stepping
kernel they and Matrix.zero's fill made 2658 of the 10 954 syntax-tree nodes
its translator visits at every start (workbench run translates each kernel, in
every process, before it looks in the offline cache).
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
