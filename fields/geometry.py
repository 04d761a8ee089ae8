"""2-D vector helpers shared by the kernels (the one place that knows the dimension)."""

import taichi as ti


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
