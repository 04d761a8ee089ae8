"""Reductions and read-outs: energies, overlaps, contacts, counters."""

import taichi as ti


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
            for k in range(self.nbr_count[i]):
                j = self.nbr[i, k]
                ov = self.radius[i] + self.radius[j] - (self.pos[i] - self.pos[j]).norm()
                ti.atomic_max(self.overlap_max[None], ov / ti.min(self.radius[i], self.radius[j]))
            for w in range(self.n_walls):
                ov = self.radius[i] - self._wall_vector(w, self.pos[i]).norm()
                ti.atomic_max(self.overlap_max[None], ov / self.radius[i])

    @ti.kernel
    def _fold_counts(self):
        """Per-element contact counters into the 64-bit totals (one reduction per chunk)."""
        for e in range(self.m):
            self.contact_total[None] += ti.cast(self.touch_el[e], ti.i64)
            self.guarded_total[None] += ti.cast(self.guard_el[e], ti.i64)
            self.touch_el[e] = 0
            self.guard_el[e] = 0

    @ti.kernel
    def _collect_contacts(self):
        """Touching pairs (contact radii, i < j) into pair_buf; walls as (i, -1 - w)."""
        self.pair_n[None] = 0
        for i in range(self.m):
            ri = self.radius[i] + self.coat[i]
            for k in range(self.nbr_count[i]):
                j = self.nbr[i, k]
                if j > i and ri + self.radius[j] + self.coat[j] > (self.pos[i] - self.pos[j]).norm():
                    slot = ti.atomic_add(self.pair_n[None], 1)
                    self.pair_buf[slot, 0] = i
                    self.pair_buf[slot, 1] = j
            for w in range(self.n_walls):
                if ri > self._wall_vector(w, self.pos[i]).norm():
                    slot = ti.atomic_add(self.pair_n[None], 1)
                    self.pair_buf[slot, 0] = i
                    self.pair_buf[slot, 1] = -1 - w
