"""Reductions and read-outs: energies, overlaps, contacts, counters."""

import numpy as np
import taichi as ti

from .state import FOLD_BLOCK

FORCE_CHUNK = 65_536   # contacts whose forces are read back per launch (cf_force, cf_point)


class Reductions:
    @ti.kernel
    def _kinetic_energy(self):
        self.e_trans[None] = 0.0
        self.e_rot[None] = 0.0
        for c in range(self.n):
            self.e_trans[None] += 0.5 * self.mass[c] * self.v[c].norm_sqr()
            self.e_rot[None] += 0.5 * self.inertia[c] * self.omega[c] ** 2

    @ti.kernel
    def _max_overlap(self):
        """Largest overlap of the real radii relative to the smaller real radius (>= 0)."""
        self.overlap_max[None] = 0.0
        for i in range(self.m):
            for k in range(self.nbr_start[i], self.nbr_start[i] + self.nbr_count[i]):
                j = self.nbr[k]
                ov = self.radius[i] + self.radius[j] - (self.pos[i] - self.pos[j]).norm()
                ti.atomic_max(self.overlap_max[None], ov / ti.min(self.radius[i], self.radius[j]))
            for w in range(self.n_walls):
                ov = self.radius[i] - self._wall_vector(w, self.pos[i]).norm()
                ti.atomic_max(self.overlap_max[None], ov / self.radius[i])

    @ti.kernel
    def _fold_block_sums(self):
        """Per-element contact counters into 32-bit block sums (count_fold), zeroed."""
        for e in range(self.m):
            b = e // FOLD_BLOCK
            ti.atomic_add(self.count_fold[b, 0], self.touch_el[e])
            ti.atomic_add(self.count_fold[b, 1], self.guard_el[e])
            self.touch_el[e] = 0
            self.guard_el[e] = 0

    def _fold_counts(self) -> None:
        """The chunk's contact-steps into the host's 64-bit totals (one reduction per chunk)."""
        self._fold_block_sums()
        sums = self.count_fold.to_numpy().astype(np.int64).sum(axis=0)
        self.contact_total += int(sums[0])
        self.guarded_total += int(sums[1])
        self.count_fold.fill(0)

    @ti.kernel
    def _collect_contacts(self):
        """Touching pairs (contact radii, i < j) into pair_buf; walls as (i, -1 - w)."""
        self.pair_n[None] = 0
        for i in range(self.m):
            ri = self.radius[i] + self.coat[i]
            for k in range(self.nbr_start[i], self.nbr_start[i] + self.nbr_count[i]):
                j = self.nbr[k]
                if j > i and ri + (self.radius[j] + self.coat[j]) > (self.pos[i] - self.pos[j]).norm():
                    slot = ti.atomic_add(self.pair_n[None], 1)
                    self.pair_buf[slot, 0] = i
                    self.pair_buf[slot, 1] = j
            for w in range(self.n_walls):
                if ri > self._wall_vector(w, self.pos[i]).norm():
                    slot = ti.atomic_add(self.pair_n[None], 1)
                    self.pair_buf[slot, 0] = i
                    self.pair_buf[slot, 1] = -1 - w

    @ti.kernel
    def _contact_forces(self, count: ti.i32):
        """The force of each contact cf_pair[:count] ((i, j), i < j, or (i, -1 - w) for wall w) into
        cf_force (on i, from j or the wall, N) and cf_point (m): the force pass's own evaluation
        (fields/contacts.py), the Mindlin history read, not advanced."""
        y_eff, g_eff, beta, mu = self.pair_y[None], self.pair_g[None], self.pair_beta[None], self.pair_mu[None]
        dt = self.dt[None]
        for s in range(count):
            i, j = self.cf_pair[s, 0], self.cf_pair[s, 1]
            f, cp = ti.Vector([0.0, 0.0]), self.pos[i]
            if j >= 0:
                kk = 0
                for k in range(self.nbr_start[i], self.nbr_start[i] + self.nbr_count[i]):   # the pair's
                    if self.nbr[k] == j:                                                    # history slot
                        kk = k
                _t, f, _h, _l, _r, _o, _g, cp = self._pair_force(i, j, kk, y_eff, g_eff, beta, mu, dt, False)
            else:
                _t, f, _h, _l, _r, _o, _g, cp = self._wall_force(i, -1 - j, dt, False)
            self.cf_force[s] = f
            self.cf_point[s] = cp
