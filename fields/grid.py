"""The uniform cell grid and the Verlet neighbour lists built on it.

Every element lists *all* its neighbours within its contact radius plus the
skin (both directions: j is in i's list exactly when i is in j's), so an
element can sum its own force, and a thread need write no other's slots
(contacts.py). Each cell's elements are sorted by index after the
scatter, so the lists' order -- and with it every force sum -- is the same on
one thread, many threads or a GPU. Tangential history lives beside the list
and is carried over by neighbour id at each rebuild. A pair's history is kept
in the lower element's slot (its canonical slot); the higher element's slot holds
a copy, made exact by _copy_lower_histories where a path evaluates the pair from
that side too (owner-computes everywhere after each rebuild, the threads across
their ranges) and kept exact there, stale elsewhere; a rebuild carries over the
canonical slots only.

The lists are packed end to end (element i's neighbours are nbr[nbr_start[i] ..
+ nbr_count[i]], its histories hist[...] at the same slots), not rows of
max_neighbours slots: a pass over the elements then streams through the lists
(measured on the 27 000-disk benchmark pour, 5.2 neighbours an element: rows of
32 slots took 8.4 ms a step 15 000 steps in on one thread, rows of 12 5.5 ms,
the packed lists 5.7 ms, on the AMD EPYC VM). Each element's slots are followed
by a few spare ones (LIST_SLACK), so a rebuild writes each element's new list,
sorted and with its history merged from the old one, in place where it still
fits: no staging and no second pass. A list that outgrew its slots goes to a
staging row of the element's own and sets `relayout`; then the lists written in
place are copied to their staging rows too, and all are packed again with fresh
spare slots (a prefix sum of the counts and a copy). Side by side on the
27 000-disk pour (bench/README.md), 2 spare slots re-laid 38-45 % of the
rebuilds, 4 13-19 % and 8 2-5 %, and 4 stepped fastest (8 slowed the force
pass's walk through the lists more than it saved).

The rebuild's loops are gated by `rebuild_needed`, so a step launches them
unconditionally and they cost one flag read per element when nothing moved.
"""

import math

import numpy as np
import taichi as ti

from .geometry import both, tangent_basis
from .options import capacity
from .walls import MovingWalls, cone_vector

# NOTE_COPIES: a list's copy loops have an exit that never happens (an element id below 0).
# LLVM cannot rule it out, so it does not vectorize them. Taichi 1.7's offline cache keeps
# optimised LLVM IR, not machine code, so LLVM's back end compiles every kernel again at every
# process start, and the vectorized copies were dear to build: a test kernel of one such loop
# loaded in 0.095 s, 0.046 s with the exit;
# with the four here the threads' kernel of the 27 000-disk benchmark bed loaded in 0.70-0.72 s
# instead of 0.82-0.85, the serial one (with 200 steps) in 0.27 s instead of 0.37. For lists of 5
# to 10 entries the vector loops gained nothing: the steps and rebuilds timed the same, with the
# same bits (2-core AMD EPYC VM).
LIST_SLACK = 4   # spare slots after each element's list at a re-layout (fewer where that passes max_neighbours)

# Wall joints. Segments that share an end point (within JOINT_TOLERANCE of the longest
# segment) form a polyline; an element meets each joint once (NeighbourGrid._wall_vector).
# A bend below JOINT_SMOOTH_DEGREES (the angle between one segment and the next one's
# continuation) is a smooth joint, where only the nearer of the two faces touches: in a
# crease that shallow the two contact points lie within one Hertz contact patch of each other
# (the patch radius sqrt(R delta) is 0.04 r at delta / r = 1.5e-3), and counting both faces
# makes the second contact appear at nearly full overlap where the element enters the second
# face's region (the distances to the faces differ there by r bend^2 / 2 only).
JOINT_TOLERANCE = 1e-9
JOINT_SMOOTH_DEGREES = 10.0
JOINT_SLOTS = 2   # segments joined at one end of a segment (three meeting at a point)


PERIODIC_CELLS_LEAST = 3   # cells across a period: the three columns an element searches are distinct


def periodic_cells(period: float, cell_least: float, what: str = "width") -> tuple[int, float]:
    """(cells across, cell width, m) of a grid that tiles the period `period` exactly with cells
    at least `cell_least` wide; ValueError where fewer than PERIODIC_CELLS_LEAST fit (`what`:
    the extent the message names)."""
    count = int(math.floor(period / cell_least))
    if count < PERIODIC_CELLS_LEAST:
        raise ValueError(f"a periodic {what} of {period:.6g} m holds {count} neighbour cells of "
                         f"{cell_least:.4g} m (twice the largest contact radius plus the skin); "
                         f"at least {PERIODIC_CELLS_LEAST} are needed")
    return count, period / count


def joint_partners(walls) -> list:
    """For each segment of `walls` ((k, 2, 2), m) and each of its ends: the (segment, its end,
    smooth) that share that end point, in segment order. ValueError where more than
    JOINT_SLOTS + 1 segments meet at one point."""
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 2, 2)
    k = len(walls)
    seg = walls[:, 1] - walls[:, 0]
    length = np.hypot(seg[:, 0], seg[:, 1])
    tol = JOINT_TOLERANCE * float(np.max(length)) if k else 0.0
    cos_smooth = math.cos(math.radians(JOINT_SMOOTH_DEGREES))
    ends = walls.reshape(-1, 2)                                    # end e of segment w at row 2 w + e
    away = np.stack([seg, -seg], axis=1).reshape(-1, 2) / np.repeat(length, 2)[:, None]  # leaving it
    cell = max(tol, 1e-300)
    buckets: dict = {}                                             # end points by cells of the tolerance
    for a, key in enumerate(map(tuple, np.floor(ends / cell).astype(np.int64))):
        buckets.setdefault(key, []).append(a)
    out = [[[], []] for _ in range(k)]
    for a, (cx, cy) in enumerate(np.floor(ends / cell).astype(np.int64)):
        near = sorted(b for dx in (-1, 0, 1) for dy in (-1, 0, 1) for b in buckets.get((cx + dx, cy + dy), ()))
        for b in near:
            if b // 2 != a // 2 and math.hypot(*(ends[b] - ends[a])) <= tol:
                # straight on: the two ways out of the joint point opposite ways
                out[a // 2][a % 2].append((b // 2, b % 2, bool(np.dot(away[a], away[b]) <= -cos_smooth)))
    for w in range(k):
        for e in (0, 1):
            if len(out[w][e]) > JOINT_SLOTS:
                x, y = walls[w, e]
                raise ValueError(f"{len(out[w][e]) + 1} wall segments meet at ({x:.6g}, {y:.6g}) m; "
                                 f"at most {JOINT_SLOTS + 1} may share an end point")
    return out


class NeighbourGrid(MovingWalls):
    WALL_SLOTS = 6   # wall segments listed per element (a corner needs 2; hoppers a few more)

    def _allocate_grid(self, topo, bounds, opts, vec) -> None:
        K = opts.max_neighbours
        self.pos_build = self._field(vec, "m")  # element centre at the last neighbour build, m
        self.nbr_count = self._field(ti.i32, "m")
        self.nbr_start = self._field(ti.i32, "m")       # element i's first slot in nbr and hist
        self.nbr = self._field(ti.i32, "slots")         # the lists, packed end to end
        self.hist = self._field(vec, "slots")           # Mindlin tangential displacement, m (lower side's slot)
        # the re-layout's staging rows (each element's new list, sorted, with its merged history)
        self.new_count = self._field(ti.i32, "m")
        self.new_nbr = self._field(ti.i32, "m", K)
        self.new_hist = self._field(vec, "m", K) if self._history else ti.field(vec, (1, 1))
        self.wall_hist = self._field(vec, "m", "w")
        # walls within reach of each element, listed at the same rebuilds as the pairs
        self.wall_slots = self.WALL_SLOTS
        self.wall_count = self._field(ti.i32, "m")
        self.touch_build = self._field(ti.i32, "m")   # its pairs and walls touching at the build (threads.py's balance)
        self.wall_nbr = self._field(ti.i32, "m", "wall_slots")
        # the segments joined at each end of each wall (load_joints): 1 + 4 q + 2 f + smooth for
        # segment q's end f, 0 for none; ends at [w, e * JOINT_SLOTS + k]
        self.wall_joint = self._field(ti.i32, "w", 2 * JOINT_SLOTS)
        self.has_joints = False   # read when the kernels compile: no joints, no joint code
        # walls that move at run time (MovingWalls below): each wall's translation velocity and
        # its start point at the last build; compiled in only where allow_moving_walls said so
        self.wall_vel = self._field(vec, "w")     # m/s
        self.wall_build = self._field(vec, "w")   # m
        self.moving_walls = False   # read when the kernels compile: fixed walls, no moving-wall code

        r_c = max(opts.max_contact_radius, float(topo.element_radius.max()))
        self.cell_size = 2.0 * r_c + opts.skin
        d = self.dim   # bounds: the lower corner, then the upper one
        lo, hi = [float(b) for b in bounds[:d]], [float(b) for b in bounds[d:]]
        cells = [max(1, int(math.ceil((hi[k] - lo[k]) / self.cell_size))) for k in range(d)]
        least = self.cell_size
        if self.periodic_x:   # the cells tile the period exactly, from x = 0
            cells[0], self.cell_size = periodic_cells(self.period, self.cell_size)
            lo[0] = 0.0
            cells[1:] = [max(1, int(math.ceil((hi[k] - lo[k]) / self.cell_size))) for k in range(1, d)]
        # 3-D, a periodic y: its cells tile [0, Ly) exactly too, at a width of their own (cell_y_live),
        # at least the least cell size; x and z keep cell_size
        self.cell_size_y = self.cell_size
        if self.periodic_y:
            cells[1], self.cell_size_y = periodic_cells(self.period_y, least, "depth")
            lo[1] = 0.0
        self.grid_origin = tuple(lo)
        self.grid_cells = tuple(cells)
        self.ncx, self.ncy = cells[0], cells[1]
        self.ncz = cells[2] if d == 3 else 1
        # (the kernels read the cell size, origin and grid dimensions from these, at run time;
        # the cells' fields hold a bucket of cells: capacity)
        self.cell_live = ti.field(self.real, ())      # cell size, m
        self.origin_live = ti.field(vec, ())          # the grid's lower corner, m
        self.ncx_live = ti.field(ti.i32, ())          # cells across
        self.ncy_live = ti.field(ti.i32, ())          # cells along y (2-D: up; cells are numbered cx * ncy + cy)
        self.ncz_live = ti.field(ti.i32, ())          # 3-D: cells up (numbered (cx * ncy + cy) * ncz + cz)
        self.period_live = ti.field(self.real, ())    # the x period L, m (periodic_x; 0 with side walls)
        self.period_y_live = ti.field(self.real, ())  # 3-D: the y period, m (periodic_y)
        self.cell_y_live = ti.field(self.real, ())    # 3-D, periodic_y: the cells' width along y, m
        self.cap_cells = capacity(self.ncx * self.ncy * self.ncz + opts.room)
        self.cell_count = self._field(ti.i32, "cells")
        self.cell_first = self._field(ti.i32, "cells")
        self.cell_fill = self._field(ti.i32, "cells")
        self.cell_elems = self._field(ti.i32, "m")
        # A build switch (read when the kernels compile): False stages every list and lays them
        # out again at every rebuild, as before the in-place lists (bench/ab_threads.py)
        self.in_place_lists = True
        self.list_slack = LIST_SLACK   # spare slots an element at a re-layout (read when compiling)

    @ti.func
    def _cell_of(self, p):
        o, size = self.origin_live[None], self.cell_live[None]
        cx = ti.cast(ti.floor((p[0] - o[0]) / size), ti.i32)
        size_y = size
        if ti.static(self.periodic_y):
            size_y = self.cell_y_live[None]
        cy = ti.cast(ti.floor((p[1] - o[1]) / size_y), ti.i32)
        # Clamping is monotone, so neighbours within one cell stay within one cell. Across a
        # period the column is taken modulo the columns (an element of a cluster whose centre
        # was wrapped into [0, L) may lie just outside it).
        if ti.static(self.periodic_x):
            cx = cx % self.ncx_live[None]
        if ti.static(self.periodic_y):
            cy = cy % self.ncy_live[None]
        cx, cy = ti.min(ti.max(cx, 0), self.ncx_live[None] - 1), ti.min(ti.max(cy, 0), self.ncy_live[None] - 1)
        if ti.static(self.dim == 2):
            return ti.Vector([cx, cy])
        else:
            cz = ti.cast(ti.floor((p[2] - o[2]) / size), ti.i32)
            return ti.Vector([cx, cy, ti.min(ti.max(cz, 0), self.ncz_live[None] - 1)])

    @ti.func
    def _cell_index(self, c):
        """The number of cell c: cx * ncy + cy (2-D), (cx * ncy + cy) * ncz + cz (3-D): the cells
        along the last axis are contiguous."""
        k = c[0] * self.ncy_live[None] + c[1]
        if ti.static(self.dim == 3):
            k = k * self.ncz_live[None] + c[2]
        return k

    @ti.func
    def _image(self, d):
        """The minimum image of the relative vector d, m: d_x - L round(d_x / L) across the x
        period L (Allen & Tildesley, Computer Simulation of Liquids, 2nd ed. (2017) Sec. 1.6),
        and so along a periodic y (3-D); d itself with side walls."""
        out = d
        if ti.static(self.periodic_x):
            L = self.period_live[None]
            out[0] = d[0] - L * ti.round(d[0] / L)
        if ti.static(self.periodic_y):
            L = self.period_y_live[None]
            out[1] = d[1] - L * ti.round(d[1] / L)
        return out

    @ti.func
    def _wrap(self, x):
        """The point x taken into the period on each periodic axis: x_k - L floor(x_k / L), in
        [0, L) (x itself along a walled axis)."""
        out = x
        if ti.static(self.periodic_x):
            L = self.period_live[None]
            out[0] = x[0] - L * ti.floor(x[0] / L)
        if ti.static(self.periodic_y):
            L = self.period_y_live[None]
            out[1] = x[1] - L * ti.floor(x[1] / L)
        return out

    def load_joints(self, walls) -> None:
        """The walls' joints (joint_partners) into wall_joint; before the first kernel compiles.
        (2-D segments only: 3-D planes and cylinders have none.)"""
        codes = np.zeros((self.cap_w, 2 * JOINT_SLOTS), dtype=np.int32)
        for w, ends in enumerate(joint_partners(walls) if self.n_walls and self.dim == 2 else ()):
            for e, here in enumerate(ends):
                for k, (q, f, smooth) in enumerate(here):
                    codes[w, e * JOINT_SLOTS + k] = 1 + 4 * q + 2 * f + int(smooth)
        self.has_joints = bool(np.any(codes))
        if self.has_joints:
            self.wall_joint.from_numpy(codes)

    @ti.func
    def _segment_vector(self, w, p):
        """Vector from the closest point of wall segment w to p, m (the segment alone). 3-D:
        from the closest point of the plane (kind 0), of the cylinder's surface (kind 1) or of
        the cone's (kind 2)."""
        rel = p - self.wall_p0[w]
        out = rel
        if ti.static(self.dim == 2):
            s = ti.min(ti.max(rel.dot(self.wall_u[w]), 0.0), self.wall_len[w])
            out = rel - s * self.wall_u[w]
        else:
            u = self.wall_u[w]
            along = rel.dot(u)
            if self.wall_kind[w] == 0:
                out = along * u
            elif self.wall_kind[w] == 2:   # a cone (fields/walls.py)
                out = cone_vector(rel, u, self.wall_cone[w])
            else:   # radial part times (1 - R / rho): towards the axis from the surface inside it
                radial = rel - along * u
                rho = radial.norm()
                if rho > 0.0:
                    out = radial * (1.0 - self.wall_len[w] / rho)
                else:   # on the axis: every direction is radial, the wall R away in each
                    e, _e2 = tangent_basis(u)
                    out = -self.wall_len[w] * e
        return out

    @ti.func
    def _wall_vector(self, w, p):
        """Vector from the closest point of wall segment w to p, m, or one longer than any
        contact radius (four cells) where a segment joined to w takes the contact: the
        contact and the overlap of an element with the walls.

        An element meets a joint once (the face / vertex hierarchy of mesh-wall DEM codes,
        e.g. Kremmer & Favier, Int. J. Numer. Meth. Eng. 51 (2001) 1407; Su, Gu & Xu, Chem.
        Eng. Sci. 66 (2011) 6069): w's contact at its end vertex V goes to a segment q joined
        at V where p lies in q's face region (q's face is at most |p - V| away), or to the
        lower-numbered of the two where both touch p at V (one vertex, one contact). At a
        smooth joint (JOINT_SMOOTH_DEGREES) where p lies in both face regions, the nearer face
        keeps it (the lower-numbered at a tie). Each side computes the other's projection with
        the other's own arithmetic, so exactly one of them keeps a contact.
        """
        d = self._zero_vector()
        if ti.static(self.dim == 2):
            rel = p - self.wall_p0[w]
            t = rel.dot(self.wall_u[w])
            s = ti.min(ti.max(t, 0.0), self.wall_len[w])
            d = rel - s * self.wall_u[w]
            if ti.static(self.has_joints):
                if self._joint_takes(w, p, t, d) != 0:
                    d = ti.Vector([4.0 * self.cell_live[None], 0.0])   # longer than any contact radius
        else:
            d = self._segment_vector(w, p)
        return d

    @ti.func
    def _joint_takes(self, w, p, t, d):
        """1 where a segment joined to w takes p's contact with w (_wall_vector); t: p's
        projection on w's line from its start, m; d: p's vector from w's closest point."""
        taken = 0
        for e in ti.static(range(2)):
            at_vertex = t <= 0.0
            if ti.static(e == 1):
                at_vertex = t >= self.wall_len[w]
            for k in ti.static(range(JOINT_SLOTS)):
                code = self.wall_joint[w, e * JOINT_SLOTS + k] - 1
                if code >= 0:
                    q, f, smooth = code // 4, (code // 2) % 2, code % 2
                    rq = p - self.wall_p0[q]
                    tq = rq.dot(self.wall_u[q])
                    inside_q = both(tq > 0.0, tq < self.wall_len[q])
                    if at_vertex:
                        q_at_vertex = tq <= 0.0 if f == 0 else tq >= self.wall_len[q]
                        if inside_q != 0 or (q_at_vertex and q < w):
                            taken = 1
                    elif smooth != 0 and inside_q != 0:
                        dq2 = (rq - tq * self.wall_u[q]).norm_sqr()
                        d2 = d.norm_sqr()
                        if dq2 < d2 or (dq2 == d2 and q < w):
                            taken = 1
        return taken

    def _rebuild_phases(self):
        """The rebuild, in order: (what each phase runs over, its per-index function, when it
        runs: "always", or "relayout", only when `relayout` is set: a list outgrew its slots).
        Every phase is finished before the next starts; "once" runs one index on one thread.
        The one list that both the loops below and the persistent threads (threads.py) run."""
        return (("cells", self._clear_cell, "always"), ("elements", self._count_element, "always"),
                ("once", self._scan_cells, "always"), ("elements", self._scatter_element, "always"),
                ("cells", self._sort_cell, "always"), ("elements", self._list_in_place, "always"),
                ("elements", self._stage_list, "relayout"), ("once", self._scan_lists, "relayout"),
                ("elements", self._pack_list, "relayout"))

    def _phase_capacity(self, over: str) -> int:
        """What a phase "over" cells, elements or "once" runs over at most: the fields' capacity
        (the loops' compiled-in count where the kernels run on a fixed grid, World.fixed_grid)."""
        return {"cells": self.cell_count.shape[0], "elements": self.pos.shape[0], "once": 1}[over]

    @ti.func
    def _cells_live(self):
        """The live grid's cells (a phase "over" cells runs over these)."""
        k = self.ncx_live[None] * self.ncy_live[None]
        if ti.static(self.dim == 3):
            k *= self.ncz_live[None]
        return k

    @ti.func
    def _clear_cell(self, k):
        self.cell_count[k] = 0
        self.cell_fill[k] = 0

    @ti.func
    def _count_element(self, e):
        ti.atomic_add(self.cell_count[self._cell_index(self._cell_of(self.pos[e]))], 1)

    @ti.func
    def _scan_cells(self, _):
        """Exclusive prefix sum of the cell counts, serially (PrefixSumExecutor does not run
        on ti.cpu); cheap next to the force pass. The argument is the phase index, unused."""
        acc = 0
        for k in range(self._cells_live()):
            self.cell_first[k] = acc
            acc += self.cell_count[k]

    @ti.func
    def _scatter_element(self, e):
        k = self._cell_index(self._cell_of(self.pos[e]))
        slot = ti.atomic_add(self.cell_fill[k], 1)
        self.cell_elems[self.cell_first[k] + slot] = e

    @ti.func
    def _sort_cell(self, k):
        """Insertion sort of cell k's elements by index: the scatter's order is a race."""
        s = self.cell_first[k]
        for p in range(s + 1, s + self.cell_count[k]):
            v = self.cell_elems[p]
            q = p - 1
            while q >= s:
                if self.cell_elems[q] <= v:
                    break
                self.cell_elems[q + 1] = self.cell_elems[q]
                q -= 1
            self.cell_elems[q + 1] = v

    @ti.func
    def _scan_lists(self, _):
        """Each element's first slot in the packed lists: the exclusive prefix sum of the new
        counts plus `list_slack` spare slots each (no more than max_neighbours slots an
        element, so the lists fit), serially (as _scan_cells)."""
        K = ti.static(self.opts.max_neighbours)
        acc = 0
        for i in range(self.m_live[None]):
            self.nbr_start[i] = acc
            c = self.new_count[i]
            self.nbr_count[i] = c
            acc += ti.min(c + ti.static(self.list_slack), K)

    @ti.func
    def _pack_list(self, i):
        """Element i's staging row into its slots of the packed lists."""
        s = self.nbr_start[i]
        for r in range(self.nbr_count[i]):
            j = self.new_nbr[i, r]
            if j < 0:   # never: an exit LLVM cannot rule out, so it does not vectorize (NOTE_COPIES)
                break
            self.nbr[s + r] = j
            if ti.static(self._history):
                self.hist[s + r] = self.new_hist[i, r]

    @ti.func
    def _stage_list(self, i):
        """A re-layout: element i's list, where the listing wrote it in place, into its staging
        row too (the packing then lays every list out afresh)."""
        if self.new_count[i] < 0:
            s, c = self.nbr_start[i], self.nbr_count[i]
            for r in range(c):
                j = self.nbr[s + r]
                if j < 0:   # never (NOTE_COPIES)
                    break
                self.new_nbr[i, r] = j
                if ti.static(self._history):
                    self.new_hist[i, r] = self.hist[s + r]
            self.new_count[i] = c

    @ti.func
    def _slot_in_list(self, owner, target):
        """The slot of `target` in `owner`'s packed list, or -1 (branch-free over the list)."""
        slot = -1
        for q in range(self.nbr_start[owner], self.nbr_start[owner] + self.nbr_count[owner]):
            slot = ti.select(self.nbr[q] == target, q, slot)
        return slot

    @ti.func
    def _copy_lower_histories(self, e, below):
        """Element e's copies of the histories of its pairs with the neighbours below `below`
        (all its lower neighbours for below = e), from their canonical slots."""
        for k in range(self.nbr_start[e], self.nbr_start[e] + self.nbr_count[e]):
            j = self.nbr[k]
            if j < below:
                slot = self._slot_in_list(j, e)   # always found: the lists are symmetric
                if slot >= 0:
                    self.hist[k] = self.hist[slot]

    @ti.func
    def _slots_of(self, i):
        """Element i's slots in the packed lists: up to the next element's first (or the end)."""
        m = self.m_live[None]
        end = m * ti.static(self.opts.max_neighbours)
        if i + 1 < m:
            end = self.nbr_start[i + 1]
        return end - self.nbr_start[i]

    @ti.func
    def _finish_rebuild(self):
        if ti.static(self.moving_walls):   # where the walls stood at this build (_drift_walls)
            if self.w_live[None] > 0:      # (inside an if: one thread, in order)
                for w in range(self.w_live[None]):
                    self.wall_build[w] = self.wall_p0[w]
        self.rebuild_needed[None] = 0
        self.rebuild_count[None] += 1
        self.relayout_count[None] += self.relayout[None]
        self.relayout[None] = 0

    @ti.func
    def _rebuilding(self, gated: ti.template()):
        """1 where the rebuild's loops run: always, or (gated) when rebuild_needed is set."""
        go = 1
        if ti.static(gated):
            go = self.rebuild_needed[None]
        return go

    @ti.func
    def _rebuild_body(self, gated: ti.template()):
        """The phases as parallel loops, one after the other. `gated`: each runs only when
        rebuild_needed is set (the serial chunk kernel decides in the kernel; the
        launch-per-step path decides on the host, where a skipped launch costs nothing)."""
        for over, phase, when in ti.static(self._rebuild_phases()):
            size = 1   # "once"
            if ti.static(over == "cells"):
                size = self._cells_live()
            elif ti.static(over == "elements"):
                size = self.m_live[None]
            for q in range(ti.static(self._phase_capacity(over)) if ti.static(self.fixed_grid) else size):
                if q < size and self._rebuilding(gated) != 0:
                    if ti.static(when == "relayout"):
                        if self.relayout[None] != 0:
                            phase(q)
                    else:
                        phase(q)
        if self._rebuilding(gated) != 0:
            self._finish_rebuild()

    @ti.func
    def _list_in_place(self, i):
        """Element i's new list: every neighbour within the contact radii plus the skin, sorted
        by id (the force sums' order), with its tangential history merged from its old list;
        written in its own slots of the packed lists where it fits them (new_count[i] = -1),
        else in its staging row (new_count[i] = its count), which sets `relayout`.

        The candidates of the three cells of a grid column (cx, cy - 1 .. cy + 1) sit
        contiguously in cell_elems (cells are numbered cx * ncy + cy), so each column is one
        loop; a candidate is appended branch-free. 3-D: nine columns (cx, cy) of the cells
        cz - 1 .. cz + 1 (Dimension.columns).
        """
        K = ti.static(self.opts.max_neighbours)
        skin = self.skin[None]
        pi = self.pos[i]
        ri = self.radius[i] + self.coat[i]
        ci = self.cluster[i]
        c = self._cell_of(pi)
        ids = ti.Vector.zero(ti.i32, K + 1)   # slot K takes the appends past the last slot
        cnt, touching = 0, 0
        ncx, ncy = self.ncx_live[None], self.ncy_live[None]
        up = ti.static(self.dim - 1)           # the last axis: each column's cells are contiguous along it
        n_up = ncy
        if ti.static(self.dim == 3):
            n_up = self.ncz_live[None]
        y_lo, y_hi = ti.max(c[up] - 1, 0), ti.min(c[up] + 1, n_up - 1)
        for col in ti.static(self.dimension.columns):
            cx = c[0] + col[0]
            if ti.static(self.periodic_x):   # (at least 3 columns: the three are distinct)
                cx = (cx + ncx) % ncx
            base, inside = cx, both(cx >= 0, cx < ncx)
            if ti.static(self.dim == 3):
                cy = c[1] + col[1]
                if ti.static(self.periodic_y):   # (at least 3 rows of columns along y, as along x)
                    cy = (cy + ncy) % ncy
                base = cx * ncy + cy
                inside = both(inside, both(cy >= 0, cy < ncy))
            if inside:
                k_lo, k_hi = base * n_up + y_lo, base * n_up + y_hi
                for p in range(self.cell_first[k_lo], self.cell_first[k_hi] + self.cell_count[k_hi]):
                    j = self.cell_elems[p]
                    # (r_i + c_i) + (r_j + c_j): the same bits on both sides, so the lists
                    # are symmetric even at the reach's last bit (the threads rely on it)
                    r_sum = ri + (self.radius[j] + self.coat[j])
                    d2 = self._image(pi - self.pos[j]).norm_sqr()
                    # same-cluster pairs never interact (nor i with itself)
                    near = both(d2 < (r_sum + skin) ** 2, self.cluster[j] != ci)
                    ids[ti.min(cnt, K)] = j
                    cnt += near
                    touching += both(near, d2 < r_sum * r_sum)
        if cnt > K:
            self.overflow[None] = 1
            cnt = K
        # Sorted by rank (the ids are distinct): each id's slot is the count of ids below it
        # (fixed-length loops without branches, which measured faster than an insertion sort
        # and a merge walk on lists this short). A higher neighbour's history comes from the
        # pair's slot in i's own old list (the canonical one); a lower neighbour's slot is a
        # copy, left for the paths that read copies to make exact (_copy_lower_histories):
        # reading the partner's old list for it cost about a third of the merge.
        # The sorted list and its histories gather in local rows first, as the merge reads the
        # old list where the new one may go.
        row = ti.Vector.zero(ti.i32, K)
        row_h = ti.Matrix.zero(self.real, K if ti.static(self._history) else 1, self.dim)
        for p in range(cnt):
            j = ids[p]
            rank = 0
            for q in range(cnt):
                rank += ti.cast(ids[q] < j, ti.i32)
            row[rank] = j
            if ti.static(self._history):   # canonical slots only: a copy is left zero (stale)
                if j > i:
                    old = self._slot_in_list(i, j)
                    if old >= 0:
                        h_old = self.hist[old]
                        for q in ti.static(range(self.dim)):
                            row_h[rank, q] = h_old[q]
        fits = cnt <= self._slots_of(i)
        if ti.static(not self.in_place_lists):
            fits = False
        if fits:
            s = self.nbr_start[i]
            for r in range(cnt):
                if row[r] < 0:   # never (NOTE_COPIES)
                    break
                self.nbr[s + r] = row[r]
                if ti.static(self._history):
                    self.hist[s + r] = ti.Vector([row_h[r, q] for q in ti.static(range(self.dim))])
            self.nbr_count[i] = cnt
            self.new_count[i] = -1
        else:
            for r in range(cnt):
                if row[r] < 0:   # never (NOTE_COPIES)
                    break
                self.new_nbr[i, r] = row[r]
                if ti.static(self._history):
                    self.new_hist[i, r] = ti.Vector([row_h[r, q] for q in ti.static(range(self.dim))])
            self.new_count[i] = cnt
            self.relayout[None] = 1   # a plain store: every writer writes 1
        self.pos_build[i] = pi
        # Walls within reach, so the force pass visits those only; a wall left out has
        # no contact until the next rebuild, and so no tangential history.
        nw = 0
        cut_w = ri + skin
        for w in range(self.w_live[None]):
            d2 = self._segment_vector(w, pi).norm_sqr()   # listed by the segment alone: a joint's
            if d2 < cut_w * cut_w:                          # contact may move to w before the next build
                touching += ti.cast(d2 < ri * ri, ti.i32)
                if nw < ti.static(self.wall_slots):
                    self.wall_nbr[i, nw] = w
                    nw += 1
                else:
                    self.overflow[None] = 2
            elif ti.static(self._history):
                self.wall_hist[i, w] = self._zero_vector()
        self.wall_count[i] = nw
        self.touch_build[i] = touching

