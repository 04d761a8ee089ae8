"""Reductions and read-outs: energies, overlaps, contacts, counters."""

import numpy as np
import taichi as ti

from .state import FOLD_BLOCK


def state_columns(dim: int) -> dict:
    """The columns of _observe's cluster rows: position, orientation (the angle; the
    quaternion in 3-D), velocity, angular velocity, as slices."""
    o, a = (1, 1) if dim == 2 else (4, 3)
    edges = np.cumsum([0, dim, o, dim, a])
    return {k: slice(int(edges[q]), int(edges[q + 1]))
            for q, k in enumerate(("position", "orientation", "velocity", "omega"))}


class Reductions:
    @ti.kernel
    def _observe(self, clusters: ti.types.ndarray(), elements: ti.types.ndarray(), scalars: ti.types.ndarray()):
        """What a measurement reads, in one launch (each kernel costs its translation and load at
        a process's start, and each read of a field from the host is a launch of its own):
        cluster (x, theta, v, omega) and element (pos, coat) state into rows (state_columns; the
        elements' (m, dim + 1));
        the translational and rotational kinetic energy, J, and the largest overlap of the real
        radii relative to the smaller real radius (>= 0; over the current lists, so meaningful
        once primed) into scalars[0..2]. The energies are summed cluster by cluster in order
        (with a parallel loop's atomic adds, two identical runs on two threads had differed in
        their last digits)."""
        self.e_trans[None] = 0.0
        self.e_rot[None] = 0.0
        self.overlap_max[None] = 0.0
        ti.loop_config(serialize=True)   # the energies summed in one order: the same bits on every run
        d = ti.static(self.dim)
        o = ti.static(1 if self.dim == 2 else 4)
        for c in range(self.n_live[None]):
            self._put_vector(clusters, c, 0, self.x[c], d)
            if ti.static(d == 2):
                clusters[c, d] = self.theta[c]
            else:
                self._put_vector(clusters, c, d, self.theta[c], 4)
            self._put_vector(clusters, c, d + o, self.v[c], d)
            self._put_angular(clusters, c, 2 * d + o, self.omega[c])
            self.e_trans[None] += 0.5 * self.mass[c] * self.v[c].norm_sqr()
            if ti.static(d == 2):
                self.e_rot[None] += 0.5 * self.inertia[c] * self.omega[c] ** 2
            else:
                self.e_rot[None] += 0.5 * self.ang_mom[c].dot(self.omega[c])
        for i in range(self.pos.shape[0] if ti.static(self.fixed_grid) else self.m_live[None]):
            if i < self.m_live[None]:   # each element's largest overlap, then one atomic max (as above)
                self._put_vector(elements, i, 0, self.pos[i], d)
                elements[i, d] = self.coat[i]
                most = ti.cast(0.0, self.real)
                for k in range(self.nbr_start[i], self.nbr_start[i] + self.nbr_count[i]):
                    j = self.nbr[k]
                    ov = self.radius[i] + self.radius[j] - self._image(self.pos[i] - self.pos[j]).norm()
                    most = ti.max(most, ov / ti.min(self.radius[i], self.radius[j]))
                for w in range(self.w_live[None]):
                    ov = self.radius[i] - self._wall_vector(w, self.pos[i]).norm()
                    most = ti.max(most, ov / self.radius[i])
                ti.atomic_max(self.overlap_max[None], most)
        scalars[0] = self.e_trans[None]
        scalars[1] = self.e_rot[None]
        scalars[2] = self.overlap_max[None]

    @ti.kernel
    def _read_chunk(self, counts: ti.types.ndarray(), demand: ti.types.ndarray(), flags: ti.types.ndarray()):
        """A chunk's read-outs in one launch (each read of a field from the host is a launch):
        the per-element contact counters into 32-bit block sums counts[b] (FOLD_BLOCK elements a
        block), the clusters' largest stability demands into demand (stab_damp, stab_spring),
        all of them zeroed; the overflow flag and the pool's verdict (worker_go) into flags."""
        for e in range(self.pos.shape[0] if ti.static(self.fixed_grid) else self.m_live[None]):
            if e < self.m_live[None]:
                b = e // FOLD_BLOCK
                ti.atomic_add(counts[b, 0], self.touch_el[e])
                ti.atomic_add(counts[b, 1], self.guard_el[e])
                self.touch_el[e] = 0
                self.guard_el[e] = 0
        for c in range(self.x.shape[0] if ti.static(self.fixed_grid) else self.n_live[None]):
            if c < self.n_live[None]:
                ti.atomic_max(demand[0], self.stab_damp[c])
                ti.atomic_max(demand[1], self.stab_spring[c])
                self.stab_damp[c] = 0.0
                self.stab_spring[c] = 0.0
        flags[0] = self.overflow[None]
        flags[1] = self.worker_go[None]

    def _end_chunk(self) -> np.ndarray:
        """Fold the chunk's contact-steps into the host's 64-bit totals and its stability demands
        into demand_pending; returns (overflow flag, worker_go)."""
        counts = np.zeros((self.fold_blocks, 2), dtype=np.int32)
        demand = np.zeros(2, dtype=self.np_real)   # (the demands are >= 0)
        flags = np.zeros(2, dtype=np.int32)
        self._read_chunk(counts, demand, flags)
        sums = counts.astype(np.int64).sum(axis=0)
        self.contact_total += int(sums[0])
        self.guarded_total += int(sums[1])
        self.demand_pending = np.maximum(self.demand_pending, demand.astype(np.float64))
        return flags

    @ti.kernel
    def _collect_contacts(self, pairs: ti.types.ndarray()) -> ti.i32:
        """Touching pairs (contact radii, i < j) into pairs[:k]; walls as (i, -1 - w). Returns k.

        Each element counts its contacts, takes that many slots with one atomic add, then writes
        them: an add of 1 to the shared counter inside the loops over neighbours lost updates on
        software Vulkan (Mesa's lavapipe: 39 of 104 contacts counted)."""
        self.pair_n[None] = 0
        for i in range(self.pos.shape[0] if ti.static(self.fixed_grid) else self.m_live[None]):
            if i < self.m_live[None]:
                n = 0
                for k in range(self.nbr_start[i], self.nbr_start[i] + self.nbr_count[i]):
                    n += self._pair_touches(i, self.nbr[k])
                for w in range(self.w_live[None]):
                    n += self._wall_touches(i, w)
                slot = ti.atomic_add(self.pair_n[None], n)
                for k in range(self.nbr_start[i], self.nbr_start[i] + self.nbr_count[i]):
                    j = self.nbr[k]
                    if self._pair_touches(i, j) != 0:
                        pairs[slot, 0] = i
                        pairs[slot, 1] = j
                        slot += 1
                for w in range(self.w_live[None]):
                    if self._wall_touches(i, w) != 0:
                        pairs[slot, 0] = i
                        pairs[slot, 1] = -1 - w
                        slot += 1
        return self.pair_n[None]

    @ti.func
    def _pair_touches(self, i, j) -> ti.i32:
        """1 where elements i < j touch by their contact radii (r + d_c)."""
        reach = self.radius[i] + self.coat[i] + self.radius[j] + self.coat[j]
        return ti.cast(j > i and reach > self._image(self.pos[i] - self.pos[j]).norm(), ti.i32)

    @ti.func
    def _wall_touches(self, i, w) -> ti.i32:
        """1 where element i touches wall segment w by its contact radius."""
        return ti.cast(self.radius[i] + self.coat[i] > self._wall_vector(w, self.pos[i]).norm(), ti.i32)

    @ti.kernel
    def _contact_forces(self, pairs: ti.types.ndarray(), force: ti.types.ndarray(), point: ti.types.ndarray()):
        """The force of each contact pairs[s] ((i, j), i < j, or (i, -1 - w) for wall w) into
        force[s] (on i, from j or the wall, N) and point[s] (m): the force pass's own evaluation
        (fields/contacts.py), the Mindlin history read, not advanced."""
        y_eff, g_eff, beta, mu = self.pair_y[None], self.pair_g[None], self.pair_beta[None], self.pair_mu[None]
        dt = self.dt[None]
        for s in range(pairs.shape[0]):
            i, j = pairs[s, 0], pairs[s, 1]
            f, cp = self._zero_vector(), self.pos[i]
            if j >= 0:
                kk = 0
                for k in range(self.nbr_start[i], self.nbr_start[i] + self.nbr_count[i]):   # the pair's
                    if self.nbr[k] == j:                                                    # history slot
                        kk = k
                _t, f, _h, _l, _r, _o, _g, cp = self._pair_force(i, j, kk, y_eff, g_eff, beta, mu, dt, False)
            else:
                _t, f, _h, _l, _r, _o, _g, cp = self._wall_force(i, -1 - j, dt, False)
            self._put_vector(force, s, 0, f, self.dim)
            self._put_vector(point, s, 0, cp, self.dim)
