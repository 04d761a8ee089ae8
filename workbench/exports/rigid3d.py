"""What the 3-D writers derive from a 3-D final packing: rotation matrices, world-frame inertia,
the periods, each grain in one piece across a periodic seam and its centre's image, element
velocities, each grain's major axis, its distinct clump shapes and the box the wall rows bound.
The periods, the grains in one piece and their centres' images serve a 2-D packing too (its
grains turned by cluster_angle, its x period final.npz's scalar period: finalnpz.PERIOD_LAYOUT).

Orientations are unit quaternions q = (w, x, y, z), body -> world (v_world = q v_body q*, the
matrix of fields.rotation3d.quat_to_matrix); the body frame is the principal frame of
workbench.shapes3d, its x axis the axis of least inertia (an ellipsoid's major axis).
Along a periodic axis of period L a position x stands for x + k L for every whole k (its images);
the image flag of a point x in the box [0, L) is the k that takes it there, x + k L (LAMMPS's
convention: unwrapped coordinate = x + image L).
"""
from __future__ import annotations

import numpy as np

from ..physics import rotation_matrices

AXIS_TOLERANCE = 1e-12     # |1 - |u_i||: a wall direction this close to a box axis is taken along it


def world_inertia(final: dict) -> np.ndarray:
    """(n, 3, 3) each grain's inertia tensor about its mass centre in the world frame,
    R diag(I1, I2, I3) R^T, kg m^2."""
    rot = rotation_matrices(final["cluster_orientation"])
    return np.einsum("nij,nj,nkj->nik", rot, final["cluster_inertia"], rot)


def tensor_components(tensor: np.ndarray) -> np.ndarray:
    """(n, 6) the components ixx iyy izz ixy ixz iyz of (n, 3, 3) symmetric tensors."""
    return np.stack([tensor[:, 0, 0], tensor[:, 1, 1], tensor[:, 2, 2],
                     tensor[:, 0, 1], tensor[:, 0, 2], tensor[:, 1, 2]], axis=1)


def angular_momentum(final: dict) -> np.ndarray:
    """(n, 3) each grain's angular momentum about its mass centre, L = I_world omega, kg m^2/s."""
    return np.einsum("nij,nj->ni", world_inertia(final), final["cluster_omega"])


def periods(final: dict) -> np.ndarray:
    """(Lx, Ly, Lz), m, 0 along a walled axis (final.npz's period; zeros without it); a 2-D packing's
    (Lx, 0), its scalar period the x one."""
    dim = np.shape(final["cluster_position"])[1]
    period = np.asarray(final.get("period", np.zeros(dim)), dtype=np.float64)
    return np.array([float(period), 0.0]) if period.ndim == 0 else period.reshape(dim)


def turned_offsets(final: dict) -> np.ndarray:
    """(m, 3) each element's body-frame offset turned into the world frame by its grain's
    orientation, R d (a 2-D packing's (m, 2), R the turn by cluster_angle), m."""
    owner, d = final["element_cluster"], final["element_offset"]
    if "cluster_orientation" not in final:
        angle = final["cluster_angle"][owner]
        c, s = np.cos(angle), np.sin(angle)
        return np.column_stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]])
    return np.einsum("mij,mj->mi", rotation_matrices(final["cluster_orientation"])[owner], d)


def whole_elements(final: dict) -> np.ndarray:
    """(m, 3) (2-D: (m, 2)) the element centres with every grain in one piece about its centre, m: along a periodic
    axis each element moved by the whole periods that bring it to its grain's centre plus its turned
    offset, x_c + R d (an element wrapped into the period on its own, its grain torn across the seam,
    comes back beside the others); along a walled axis, and where it lies there already (the engine
    keeps x_c + R d, reaching past the seam), as final.npz holds it, bit for bit."""
    pos = final["element_position"]
    period = periods(final)
    if not np.any(period > 0):
        return pos
    gap = pos - final["cluster_position"][final["element_cluster"]] - turned_offsets(final)
    whole = np.where(period > 0, np.rint(gap / np.where(period > 0, period, 1.0)), 0.0)
    return pos - whole * period


def centre_images(final: dict) -> tuple[np.ndarray, np.ndarray]:
    """Each grain's centre in the box and its image flags: (n, 3) x in [0, L) along a periodic axis
    (x_c itself along a walled one, image 0) and (n, 3) the whole periods k with x + k L = x_c
    (a 2-D packing's (n, 2) each)."""
    x = np.array(final["cluster_position"], dtype=np.float64)
    period = periods(final)
    image = np.zeros(x.shape, np.int64)
    for axis in np.flatnonzero(period > 0):
        L, c = period[axis], x[:, axis]
        inside = (c >= 0.0) & (c < L)      # kept bit for bit, image 0
        k = np.where(inside, 0.0, np.floor(c / L))
        wrapped = np.where(inside, c, c - k * L)
        top = wrapped >= L                 # a centre a rounding below a whole period: at 0 of the next
        k[top] += 1.0
        wrapped[top] = 0.0
        image[:, axis] = k.astype(np.int64)
        x[:, axis] = wrapped
    return x, image


def element_velocity(final: dict) -> np.ndarray:
    """(m, 3) each element's velocity as a point of its rigid grain, v + omega x (x_e - x_c), m/s
    (x_e in one piece with its grain: whole_elements)."""
    owner = final["element_cluster"]
    arm = whole_elements(final) - final["cluster_position"][owner]
    return final["cluster_velocity"][owner] + np.cross(final["cluster_omega"][owner], arm)


def director(final: dict) -> np.ndarray:
    """(n, 3) each grain's major axis in the world frame: its body x axis, R e_x (unit; a sphere's is
    its body x axis too)."""
    return rotation_matrices(final["cluster_orientation"])[:, :, 0]


def clump_shapes(final: dict) -> tuple[list[int], np.ndarray]:
    """The distinct grain shapes (equal body-frame offsets and radii, bit for bit): the first grain
    of each, in order of first appearance, and (n,) each grain's shape index."""
    first: dict[bytes, int] = {}
    index = np.empty(final["cluster_mass"].size, np.int64)
    for c, (a, b) in enumerate(zip(final["cluster_start"], final["cluster_end"])):
        key = final["element_offset"][a:b].tobytes() + b"|" + final["element_radius"][a:b].tobytes()
        index[c] = first.setdefault(key, len(first))
    reps = [int(np.flatnonzero(index == s)[0]) for s in range(len(first))]
    return reps, index


def wall_bounds(walls: np.ndarray) -> np.ndarray:
    """(3, 2) the container's extent [[xlo, xhi], [ylo, yhi], [zlo, zhi]] its wall rows bound, m;
    NaN where no wall bounds that side.

    A plane whose normal is +-e_i bounds axis i at p_i (below for +e_i, the normal pointing
    into the bed, above for -e_i); a cylinder about an axis along +-e_i bounds the two other
    axes at p_j -+ radius. Tilted planes and cylinders, and cones (kind 2: a hopper's funnel, inside
    its cylinder), bound nothing here.
    """
    out = np.full((3, 2), np.nan)
    walls = np.asarray(walls, dtype=np.float64)
    for kind, *p, ux, uy, uz, radius in walls.reshape(-1, walls.shape[-1] if walls.size else 8)[:, :8]:
        u = np.array([ux, uy, uz])
        axis = int(np.argmax(np.abs(u)))
        if abs(abs(u[axis]) - 1.0) > AXIS_TOLERANCE:
            continue
        if kind == 0:
            side = 0 if u[axis] > 0 else 1
            out[axis, side] = p[axis] if np.isnan(out[axis, side]) else (
                max(out[axis, side], p[axis]) if side == 0 else min(out[axis, side], p[axis]))
        elif kind == 1:
            for j in {0, 1, 2} - {axis}:
                out[j] = [p[j] - radius, p[j] + radius]
    return out
