"""Walls: the 3-D cone wall's geometry, and the walls that move at run time (the moving-wall verbs
and per-step functions of the world, a mixin of fields.grid.NeighbourGrid, which lists the walls)."""

import math

import numpy as np
import taichi as ti

from .geometry import tangent_basis

WALL_KINDS_3D = {0: "plane", 1: "cylinder", 2: "cone"}   # a 3-D wall row's kind


def cone_numbers(half_angle: float, outlet: float) -> tuple[float, float, float]:
    """A cone wall's numbers as the kernels read them (wall_cone): cos and sin of its half angle
    (rad) and the slant distance from the apex to the outlet's rim, outlet / sin, m."""
    return math.cos(half_angle), math.sin(half_angle), outlet / math.sin(half_angle)


@ti.func
def cone_vector(rel, u, cone):
    """Vector from the closest point of a truncated cone's surface to the point at rel from its
    apex, m: the surface {apex + s (cos a u + sin a e) : s >= s_out, e a unit vector normal to
    the axis u}, `cone` = (cos a, sin a, s_out) (cone_numbers): the cone about u opening from the
    apex with half angle a, cut at the outlet circle of radius s_out sin a (0: none).

    Exact: the squared distance to the surface point at slant s and azimuth phi from p's own,
    (z - s cos a)^2 + rho^2 + s^2 sin^2 a - 2 rho s sin a cos phi (z along u, rho off it), is
    least at phi = 0 for every s >= 0, so the closest point lies on p's own generator (the
    meridian half-plane), at the projection s = z cos a + rho sin a clamped to s >= s_out (the
    rim where p lies beyond the outlet's edge). On the axis every generator is as near: one is
    taken. The radial part is taken off the axis twice (Gram-Schmidt): near the axis one
    subtraction leaves it a component along u of the rounding of rel, a large part of its own. Inside the cone the vector points from the surface into it (the bed's side)."""
    along = rel.dot(u)
    radial = rel - along * u
    radial -= radial.dot(u) * u   # again: off the axis to the rounding of radial itself, not of rel
    rho = radial.norm()
    e = tangent_basis(u)[0]
    if rho > 0.0:
        e = radial * (1.0 / rho)
    s = ti.max(along * cone[0] + rho * cone[1], cone[2])
    return rel - s * (cone[0] * u + cone[1] * e)


class MovingWalls:
    """Walls that translate at run time: a velocity per wall segment, the segments' ends advanced
    by it every step, and the rebuild asked for when a wall has moved half the skin.

    The wall coordinates are field values (wall_p0, wall_p1), so a moving wall needs no new
    compile; the code is compiled in only for a world told so before its first step
    (`allow_moving_walls`: `moving_walls`, read when the kernels compile), so a bed of fixed
    walls runs the code it ran before, bit for bit. A wall moves as a rigid translation at
    wall_vel (its direction and length unchanged): the contact's relative velocity is the
    element's contact point velocity minus the wall's (fields/contacts.py), in the dashpots
    and the tangential law alike.

    The neighbour criterion is the elements' own (fields/integrate.py): a wall is listed for
    an element within its contact radius plus the skin; an element that moved less than half
    the skin since the build and a wall that moved less than half the skin are still within
    the skin of each other, so a wall past half the skin sets rebuild_needed as an element does.
    A wall steps once a step, before the rebuild check and the force pass, in every path
    (serial, threads, launches), in wall order on one thread: the same bits on all three.
    """

    def allow_moving_walls(self, walls) -> None:
        """Compile the moving-wall code in and give the walls `walls` (segment indices) no
        joints: a moving segment's ends leave the points it shared. Before the first step
        (RuntimeError after: the kernels are compiled)."""
        if self.moving_walls:
            return
        if getattr(self, "_primed", False):
            raise RuntimeError("allow_moving_walls: the world has stepped; call it before the first step")
        moving = {int(w) for w in walls}
        for w in moving:
            if not 0 <= w < self.n_walls:
                raise ValueError(f"allow_moving_walls: wall {w} is not one of the {self.n_walls} segments")
        if self.has_joints:
            codes = self.wall_joint.to_numpy()
            slots = codes.shape[1] // 2   # codes per end of a segment (fields.grid.JOINT_SLOTS)
            for w in range(self.n_walls):   # (code 1 + 4 q + 2 f + smooth: load_joints)
                keep = np.zeros(codes.shape[1], dtype=np.int32)
                ends = [[c for c in codes[w, e * slots:(e + 1) * slots]
                         if c > 0 and (c - 1) // 4 not in moving] if w not in moving else [] for e in range(2)]
                for e, kept in enumerate(ends):
                    keep[e * slots:e * slots + len(kept)] = kept
                codes[w] = keep
            self.wall_joint.from_numpy(codes)
        self.moving_walls = True

    def set_wall_velocity(self, w: int, velocity) -> None:
        """Wall w's translation velocity (vx, vy[, vz]), m/s, from the next step on."""
        self._check_moving(w)
        if len(velocity) != self.dim:
            raise ValueError(f"set_wall_velocity: {len(velocity)} components for a {self.dim}-D world")
        self.wall_vel[w] = [float(v) for v in velocity]

    def wall_segments(self) -> np.ndarray:
        """The walls' two points where they stand now, (k, 2, dim), m (2-D: the segments' ends)."""
        if not self.n_walls:
            return np.zeros((0, 2, self.dim))
        return np.stack([self.live(self.wall_p0), self.live(self.wall_p1)], axis=1).astype(np.float64)

    def wall_motion(self) -> dict:
        """The moving walls' state, as lists (a checkpoint's part the host keeps):
        positions, velocities and the start points at the last build."""
        return {"segments": self.wall_segments().tolist(), "velocity": self.live(self.wall_vel).tolist(),
                "build": self.live(self.wall_build).tolist()}

    def set_wall_motion(self, motion: dict) -> None:
        """Restore `wall_motion()`'s state (the segments keep their directions and lengths)."""
        if not self.moving_walls:
            raise RuntimeError("set_wall_motion: the walls were not allowed to move (allow_moving_walls)")
        seg = np.asarray(motion["segments"], dtype=self.np_real).reshape(-1, 2, self.dim)
        if len(seg) != self.n_walls:
            raise ValueError(f"set_wall_motion: {len(seg)} segments, the world has {self.n_walls}")
        self.store_live(self.wall_p0, np.ascontiguousarray(seg[:, 0]))
        self.store_live(self.wall_p1, np.ascontiguousarray(seg[:, 1]))
        self.store_live(self.wall_vel, np.asarray(motion["velocity"], dtype=self.np_real).reshape(-1, self.dim))
        self.store_live(self.wall_build, np.asarray(motion["build"], dtype=self.np_real).reshape(-1, self.dim))

    def _check_moving(self, w: int) -> None:
        if not self.moving_walls:
            raise RuntimeError("the walls were not allowed to move (allow_moving_walls, before the first step)")
        if not 0 <= int(w) < self.n_walls:
            raise ValueError(f"wall {w} is not one of the {self.n_walls} segments")

    @ti.func
    def _drift_walls(self, dt):
        """Every wall's ends advanced by dt x its velocity, in wall order on one thread; 1 where a
        wall's start point has moved more than half the skin since the last build."""
        moved = 0
        if ti.static(self.moving_walls):
            half_skin2 = (0.5 * self.skin[None]) ** 2
            if self.w_live[None] > 0:   # (inside an if: one thread, in order)
                for w in range(self.w_live[None]):
                    step = dt * self.wall_vel[w]
                    self.wall_p0[w] = self.wall_p0[w] + step
                    self.wall_p1[w] = self.wall_p1[w] + step
                    moved |= ti.cast((self.wall_p0[w] - self.wall_build[w]).norm_sqr() > half_skin2, ti.i32)
        return moved

    @ti.func
    def _walls_step(self, go):
        """The serial and launch paths: the walls' step where `go` (not at the priming), the
        rebuild asked for where one moved half the skin. Nothing for fixed walls."""
        if ti.static(self.moving_walls):
            if go != 0:
                if self._drift_walls(self.dt[None]) != 0:
                    self.rebuild_needed[None] = 1

    @ti.func
    def _walls_step_threads(self, tid, s):
        """The persistent threads' path (fields/threads.py): thread 0 steps the walls at step s's
        kick, before its first barrier (every force pass of step s - 1 has ended: thread 0 passed
        their split barrier), and sets step s's rebuild flag where one moved half the skin."""
        if ti.static(self.moving_walls):
            if tid == 0:
                if s >= 0:
                    if self._drift_walls(self.dt[None]) != 0:
                        self.step_rebuild[s & 1] = 1
