"""Grains inserted into a running world: clusters and elements written past the live counts.

The engine's side of insertion over time (LIGGGHTS `fix insert/rate/region`, LAMMPS
`fix pour`): the fields are allocated in capacity buckets (fields/state.py), so new
grains go into the slots past `n_live` / `m_live` and the live counts are raised; nothing
is allocated or compiled again, and the grains already there keep their state and contact
history bit for bit. The new grains start with no contacts (the caller places them clear
of everything), so their acceleration at insertion is gravity's alone; the next step
rebuilds the neighbour lists, which then list them.
"""

import numpy as np
import taichi as ti

from .geometry import zeros_like
from .rotation3d import rotate, rotate_inverse
from .state import FOLD_BLOCK
from .threads import _equal_cuts


class InsertVerbs:
    def insert(self, mass, inertia, sizes, offset, radius, coat, position, angle, velocity, omega) -> None:
        """Append k clusters (mass, kg; inertia, kg m^2, 3-D (k, 3) principal; sizes: elements
        each) and their elements (body-frame offset, m; radius, m; coat d_c, m), with their poses
        (position, m; angle, rad, 3-D unit quaternions (k, 4)) and velocities (m/s; rad/s, 3-D
        world 3-vectors), past the live counts, which are then raised.

        ValueError where the buckets have no room for them (EngineOptions.room)."""
        r = self.np_real
        sizes = np.asarray(sizes, dtype=np.int32)
        k, e = len(sizes), int(np.sum(sizes))
        if k == 0:
            return
        n0, m0 = self.n, self.m
        if n0 + k > self.cap_n or m0 + e > self.cap_m:
            raise ValueError(f"insert: {k} clusters of {e} elements do not fit: room for {self.cap_n - n0} "
                             f"clusters and {self.cap_m - m0} elements (EngineOptions.room)")
        mass = np.asarray(mass, dtype=np.float64).reshape(k, 1)
        inertia = np.asarray(inertia, dtype=np.float64).reshape(k, -1)
        clusters = np.concatenate([mass, inertia, 1.0 / mass, 1.0 / inertia], axis=1).astype(r)
        end = m0 + np.cumsum(sizes)
        bounds = np.stack([end - sizes, end], axis=1).astype(np.int32)
        state = np.concatenate([np.asarray(position, np.float64).reshape(k, -1), np.reshape(angle, (k, -1)),
                                np.asarray(velocity, np.float64).reshape(k, -1), np.reshape(omega, (k, -1))],
                               axis=1).astype(r)
        elements = np.concatenate([np.asarray(offset, np.float64).reshape(e, -1), np.reshape(radius, (e, 1)),
                                   np.reshape(coat, (e, 1))], axis=1).astype(r)
        owner = np.repeat(np.arange(n0, n0 + k), sizes).astype(np.int32)
        self._insert(clusters, bounds, state, elements, owner, np.array([n0, m0, k, e], dtype=np.int32))
        self.n, self.m = n0 + k, m0 + e
        self.fold_blocks = (self.m + FOLD_BLOCK - 1) // FOLD_BLOCK
        self._radius_host = np.concatenate([self._radius_host, np.asarray(radius, dtype=r)])
        # the threads' first ranges over the larger bed (each rebuild cuts them again)
        starts = self.live(self.start)
        part = _equal_cuts((self.live(self.end) - starts).astype(np.int64), self.threads)
        self._load_cuts(part, np.append(starts, self.m)[part].astype(np.int32))

    @ti.kernel
    def _insert(self, clusters: ti.types.ndarray(), bounds: ti.types.ndarray(), state: ti.types.ndarray(),
                elements: ti.types.ndarray(), owner: ti.types.ndarray(), counts: ti.types.ndarray()):
        """The new clusters' info (mass, inertia and inverses, element range) and state (pose,
        velocity; acceleration gravity's, with the local damping's factor as _gather_one
        applies it), their elements' info (offset, radius, coat, cluster) and placement, empty
        neighbour and wall lists with zero history in slots of their own past the last list,
        and the raised live counts; the next step rebuilds the lists. counts: n0, m0 (the live
        counts before), k clusters, e elements."""
        K = ti.static(self.opts.max_neighbours)
        d = ti.static(self.dim)
        na = ti.static(self.dimension.angular_size)
        o = ti.static(1 if self.dim == 2 else 4)   # the orientation's columns
        n0, m0, k, e = counts[0], counts[1], counts[2], counts[3]
        g = self.gravity[None]
        damp = self.local_damping[None]
        for q in range(e):
            i = m0 + q
            self.offset[i] = self._row_vector(elements, q, 0, d)
            self.radius[i] = elements[q, d]
            self.coat[i] = elements[q, d + 1]
            self.cluster[i] = owner[q]
            self.f_el[i] = self._zero_vector()
            self.t_el[i] = self._zero_angular()
            self.lam_el[i], self.ramp_el[i], self.om2_el[i] = 0.0, 0.0, 0.0
            self.f_lo[i] = self._zero_vector()
            self.s_lo[i] = zeros_like(self.s_lo[i])
            self.touch_el[i], self.guard_el[i] = 0, 0
            self.nbr_count[i], self.new_count[i], self.wall_count[i], self.touch_build[i] = 0, 0, 0, 0
            self.nbr_start[i] = i * K   # (the old last list ends at m0 K at the latest, grid._slots_of)
            for s in range(K):
                self.nbr[i * K + s] = 0
                self.hist[i * K + s] = self._zero_vector()
            for w in range(self.w_live[None]):
                self.wall_hist[i, w] = self._zero_vector()
        for q in range(k):
            c = n0 + q
            self.mass[c], self.inertia[c] = clusters[q, 0], self._row_angular(clusters, q, 1)
            self.inv_mass[c], self.inv_inertia[c] = clusters[q, 1 + na], self._row_angular(clusters, q, 2 + na)
            self.start[c], self.end[c] = bounds[q, 0], bounds[q, 1]
            v = self._row_vector(state, q, d + o, d)
            self.x[c] = self._row_vector(state, q, 0, d)
            self.theta[c] = self._row_orientation(state, q, d)
            self.v[c] = v
            w = self._row_angular(state, q, 2 * d + o)
            self.omega[c] = w
            self.v_pred[c] = v
            self.w_pred[c] = w
            if ti.static(d == 3):   # L = R I R^T omega, and R I^-1 R^T
                self.ang_mom[c] = rotate(self.theta[c], self.inertia[c] * rotate_inverse(self.theta[c], w))
                self._update_rotation(c)
            a = g
            if damp > 0.0:
                a = a * (1.0 - damp * ti.math.sign(a * v))
            self.acc[c] = a
            self.alpha[c] = self._zero_angular()
            self.lam_prev[c], self.ramp_prev[c], self.stab_damp[c], self.stab_spring[c] = 0.0, 0.0, 0.0, 0.0
            self.shared[c] = 0
        for q in range(k):   # (after the loop above: a cluster's placement reads its elements' offsets)
            c = n0 + q
            self._place_one(c)
            for i in range(self.start[c], self.end[c]):
                self.pos_build[i] = self.pos[i]
        self.n_live[None] = n0 + k
        self.m_live[None] = m0 + e
        self.rebuild_needed[None] = 1
