"""The force pass: every element's force, moment and step sums from its contacts.

Lists are full (each pair listed on both sides) and every pair is evaluated in
the canonical order a = min(i, j), b = max(i, j), so both sides compute the same
force, with opposite signs, and any side that evaluates it keeps the same
tangential history bit for bit (grid.py: the lower element's slot is the
canonical one).
Two ways to sum, in one order:
- Newton (serial and CPU threads): each pair is evaluated once, by its lower
  element, which adds the partner's share to the partner's lower sum; a thread
  writes only its own range's elements, and a pair across two threads' ranges
  is evaluated by both, each for its own side. Half the pair work.
- owner-computes (the GPU's launches): each element evaluates all its pairs and
  writes only its own slots: no atomics, no ordering between elements, the
  pair work done twice.
"""

import numpy as np
import taichi as ti

from .geometry import both, cross, perp, spin, tangent_basis, zeros_like


class ContactForces:
    @ti.func
    def _inv_point_masses(self, c, cp, n):
        """1/m + (r x d)^2 / I for d = n and d = t = perp(n): inverse masses of body c for
        motion of its point cp along the contact's normal and tangent (one call for both: each
        call of a ti.func is translated and compiled anew, and the start pays for each).
        3-D: 1/m + (r x d) . I_w^-1 (r x d), I_w^-1 = R I^-1 R^T; the tangential one the mean
        over the tangent plane's directions (the mean of two orthonormal tangents, independent
        of the basis). A sphere's r is along n: 1/m and 1/m + |r|^2 / I, without the basis."""
        r = self._image(cp - self.x[c])
        out_n, out_t = 0.0, 0.0
        if ti.static(self.dim == 2):
            rn, rt = cross(r, n), cross(r, perp(n))
            out_n = self.inv_mass[c] + rn * rn * self.inv_inertia[c]
            out_t = self.inv_mass[c] + rt * rt * self.inv_inertia[c]
        else:
            if self.end[c] - self.start[c] == 1:   # a sphere: its lever arm lies along n, I isotropic
                out_n = self.inv_mass[c]
                out_t = self.inv_mass[c] + r.norm_sqr() * self.inv_inertia[c][0]
            else:
                m_inv = self.inv_inertia_w[c]
                t1, t2 = tangent_basis(n)
                un, u1, u2 = r.cross(n), r.cross(t1), r.cross(t2)
                out_n = self.inv_mass[c] + un.dot(m_inv @ un)
                out_t = self.inv_mass[c] + 0.5 * (u1.dot(m_inv @ u1) + u2.dot(m_inv @ u2))
        return out_n, out_t

    @ti.func
    def _velocity_at(self, c, p):
        """Predicted and half-step velocities of cluster c at point p."""
        r = self._image(p - self.x[c])
        return self.v_pred[c] + spin(self.w_pred[c], r), self.v[c] + spin(self.omega[c], r)

    @ti.func
    def _inv_spin(self, c):
        """1 / I of body c for a couple (3-D: its largest principal 1 / I, a bound on its response
        to a couple of any direction; a sphere's exact)."""
        out = 0.0
        if ti.static(self.dim == 2):
            out = self.inv_inertia[c]
        else:
            i = self.inv_inertia[c]
            out = ti.max(i[0], i[1], i[2])
        return out

    @ti.func
    def _rolled(self, moment, tr):
        """A contact's moment on an element plus its rolling couple tr where rolling resistance is
        compiled in (StateFields.set_rolling); the moment itself, untouched, where not."""
        out = moment
        if ti.static(self.rolling):
            out = moment + tr
        return out

    @ti.func
    def _pair_force(self, a, b, slot, y_eff, g_eff, beta, mu, dt, advance):
        """_pair_contact without the rolling couple: the contact's force (contact_forces())."""
        touch, f, h, lam, ramp, om2, hit, cp, _tr = self._pair_contact(a, b, slot, y_eff, g_eff, beta, mu, dt,
                                                                       advance)
        return touch, f, h, lam, ramp, om2, hit, cp

    @ti.func
    def _pair_contact(self, a, b, slot, y_eff, g_eff, beta, mu, dt, advance):
        """The contact of elements a < b with its tangential history in hist[slot]:
        (touching, force on a from b, new history, lam, ramp, om2, guarded, contact point, the
        rolling couple on a (b takes its negative; zero where rolling resistance is off));
        one contact point for both bodies. The history is read only where they touch."""
        d = self._image(self.pos[a] - self.pos[b])   # (the minimum image across a period: grid.py)
        l2 = d.norm_sqr()
        ra = self.radius[a] + self.coat[a]
        rb = self.radius[b] + self.coat[b]
        touch = both(l2 < (ra + rb) * (ra + rb), l2 > 0.0)   # no square root for listed pairs apart
        f, h, cp, tr = self._zero_vector(), self._zero_vector(), self.pos[a], self._zero_angular()
        lam, ramp, om2, hit = 0.0, 0.0, 0.0, False
        if touch:
            l = ti.sqrt(l2)
            delta = ra + rb - l
            n = d * (1.0 / l)
            ca, cb = self.cluster[a], self.cluster[b]
            cp = self.pos[a] - (ra - 0.5 * delta) * n
            va, va_h = self._velocity_at(ca, cp)
            vb, vb_h = self._velocity_at(cb, cp)
            an, at = self._inv_point_masses(ca, cp, n)
            bn, bt = self._inv_point_masses(cb, cp, n)
            inv_mn, inv_mt = an + bn, at + bt
            # the guard sees the explicit dashpots only: the Coulomb ramp is implicit (fields/laws.py)
            guard, _g = self.law.guards(dt, ti.max(self.lam_prev[ca], self.lam_prev[cb]), 0.0)
            f, h, lam, ramp, om2, hit = self.law.force(
                delta, n, ra * rb / (ra + rb), inv_mn, inv_mt, va - vb, va_h - vb_h, self.hist[slot],
                y_eff, g_eff, beta, mu, dt, guard, ti.max(self.ramp_prev[ca], self.ramp_prev[cb]), advance)
            if ti.static(self.rolling):
                tr, r_ramp = self.law.rolling(
                    n, ra * rb / (ra + rb), f.dot(n), self.w_pred[ca] - self.w_pred[cb],
                    self._inv_spin(ca) + self._inv_spin(cb), self.pair_mu_r[None], self.opts.slip_velocity, dt,
                    ti.max(self.ramp_prev[ca], self.ramp_prev[cb]))
                ramp += r_ramp
        return touch, f, h, lam, ramp, om2, hit, cp, tr

    @ti.func
    def _wall_force(self, i, w, dt, advance):
        """_wall_contact without the rolling couple: the contact's force (contact_forces())."""
        touch, f, h, lam, ramp, om2, hit, cp, _tr = self._wall_contact(i, w, dt, advance)
        return touch, f, h, lam, ramp, om2, hit, cp

    @ti.func
    def _wall_contact(self, i, w, dt, advance):
        """The contact of element i with wall w, as _pair_contact (the wall: infinite radius,
        mass and inertia, at rest in rotation; R* = r, PHYSICS.md; m_n of the body alone)."""
        ri = self.radius[i] + self.coat[i]
        c = self.cluster[i]
        d = self._wall_vector(w, self.pos[i])
        l2 = d.norm_sqr()
        touch = both(l2 < ri * ri, l2 > 0.0)
        f, h, cp, tr = self._zero_vector(), self._zero_vector(), self.pos[i], self._zero_angular()
        lam, ramp, om2, hit = 0.0, 0.0, 0.0, False
        if touch:
            l = ti.sqrt(l2)
            delta = ri - l
            n = d * (1.0 / l)
            cp = self.pos[i] - (ri - 0.5 * delta) * n
            vi, vi_h = self._velocity_at(c, cp)
            if ti.static(self.moving_walls):   # relative to the wall's translation (grid.MovingWalls)
                vi, vi_h = vi - self.wall_vel[w], vi_h - self.wall_vel[w]
            inv_mn, inv_mt = self._inv_point_masses(c, cp, n)
            guard, _g = self.law.guards(dt, self.lam_prev[c], 0.0)
            f, h, lam, ramp, om2, hit = self.law.force(
                delta, n, ri, inv_mn, inv_mt, vi, vi_h, self.wall_hist[i, w], self.wall_y[w], self.wall_g[w],
                self.wall_beta[w], self.wall_mu[w], dt, guard, self.ramp_prev[c], advance)
            if ti.static(self.rolling):
                tr, r_ramp = self.law.rolling(n, ri, f.dot(n), self.w_pred[c], self._inv_spin(c), self.wall_mu_r[w],
                                              self.opts.slip_velocity, dt, self.ramp_prev[c])
                ramp += r_ramp
        return touch, f, h, lam, ramp, om2, hit, cp, tr

    def wall_loads(self) -> np.ndarray:
        """What the grains exert on each wall, (k, dim + 2): the force (F_x, F_y[, F_z]) on the wall, N
        as the engine's forces (the negative of the forces contact_forces() gives the elements
        from it), the number of touching contacts, and the sum of their normal stiffnesses
        dF_n / d delta, N/m. Each wall's sum runs over the elements in order (the same bits on
        every backend); the forces as contact_forces() evaluates them (the history as it
        stands, the dashpots at the current velocities)."""
        out = np.zeros((max(self.n_walls, 1), self.dim + 2), dtype=self.np_real)
        if self.n_walls:
            if not self._primed:
                self.prime()
            self._wall_loads(out)
        return out[:self.n_walls].astype(np.float64)

    @ti.kernel
    def _wall_loads(self, out: ti.types.ndarray()):
        dt = self.dt[None]
        for w in range(self.w_live[None]):
            f = self._zero_vector()
            count, stiff = 0, 0.0
            for i in range(self.m_live[None]):
                for k in range(self.wall_count[i]):
                    if self.wall_nbr[i, k] == w:
                        touch, fi, _h, _lam, _ramp, om2, _hit, cp = self._wall_force(i, w, dt, 0)
                        if touch:
                            d = self._wall_vector(w, self.pos[i])
                            an, _at = self._inv_point_masses(self.cluster[i], cp, d.normalized())
                            f -= fi
                            count += 1
                            # k/m of the contact's springs over its normal inverse mass: the normal
                            # stiffness (a frictional contact adds its tangential spring: an upper bound)
                            stiff += om2 / an
            self._put_vector(out, w, 0, f, self.dim)
            out[w, self.dim], out[w, self.dim + 1] = ti.cast(count, self.real), stiff

    @ti.func
    def _forces_body(self, advance, newton: ti.template()):
        """One pass over every element's pairs and walls (`newton`: one thread, see _force_one)."""
        y_eff, g_eff, beta, mu = self.pair_y[None], self.pair_g[None], self.pair_beta[None], self.pair_mu[None]
        dt = self.dt[None]
        m = self.m_live[None]
        for i in range(self.pos.shape[0] if ti.static(self.fixed_grid) else self.m_live[None]):
            if i < m:
                self._force_one(i, y_eff, g_eff, beta, mu, dt, advance, newton, m)

    @ti.func
    def _partner_share(self, j, f, cp, lam, ramp, om2, tr):
        """Add the pair's share to element j's lower sum (f_lo, s_lo): -f at the contact point cp
        (and the rolling couple -tr).

        A load and a store, not +=: in the threads' kernel, a parallel loop, Taichi compiles a
        += on a field to an atomic (a compare-and-swap loop for each f64 component), and only
        one thread ever writes j's sums (threads.py: j is in its own range)."""
        self.f_lo[j] = self.f_lo[j] - f
        self.s_lo[j] = self.s_lo[j] + self._sums(self._rolled(cross(self._image(cp - self.pos[j]), -f), -tr),
                                                 lam, ramp, om2)

    @ti.func
    def _sums(self, moment, lam, ramp, om2):
        """A contact's share of an element's sums as one vector: (moment, lam, ramp, om2), the
        moment a scalar (2-D) or three components (3-D)."""
        if ti.static(self.dim == 2):
            return ti.Vector([moment, lam, ramp, om2])
        else:
            return ti.Vector([moment[0], moment[1], moment[2], lam, ramp, om2])

    @ti.func
    def _cross_lower(self, j, own_start, y_eff, g_eff, beta, mu, dt, advance):
        """The threads path, before its Newton pass: element j's pairs with the elements below
        `own_start` (another thread's range, which evaluates them too, for its own side),
        added to j's lower sum first, as the serial pass adds them (lower partners ascending),
        with the history in j's own slot (advanced and written back when `advance`)."""
        for k in range(self.nbr_start[j], self.nbr_start[j] + self.nbr_count[j]):
            i = self.nbr[k]
            if i >= own_start:
                break
            touch, f, h, lam, ramp, om2, _hit, cp, tr = self._pair_contact(i, j, k, y_eff, g_eff, beta, mu, dt,
                                                                           advance)
            if touch:
                self._partner_share(j, f, cp, lam, ramp, om2, tr)
            if ti.static(self._history):
                if advance != 0:
                    self.hist[k] = h   # zero where they do not touch

    @ti.func
    def _force_one(self, i, y_eff, g_eff, beta, mu, dt, advance, newton: ti.template(), own_end):
        """Element i's contact force, moment and step sums from its pairs and walls.

        The sums run in one order on every path, so every path gives the same bits: first
        the pairs with lower-numbered neighbours, ascending, then in a sum of its own the
        higher-numbered ones, ascending (lists are sorted at each rebuild), and the walls.
        Owner-computes (launches): element i evaluates all its pairs and writes only its own
        slots. `newton` (serial and threads): each pair is evaluated once, by its lower
        element, which also adds the partner's share to the partner's lower sum (f_lo, s_lo;
        complete before the partner's turn, as elements go in order) and keeps its history
        in its own slot (the canonical one); the partner skips the pair. A partner at or
        above `own_end` belongs to another thread, which evaluates the pair for its own side
        (_cross_lower), so i writes nothing of it. With `advance` 0 (priming the forces at
        t) the Mindlin history is read, not advanced, and nothing is counted.
        """
        lo_f, hi_f = self._zero_vector(), self._zero_vector()
        lo_s, hi_s = zeros_like(self.s_lo[i]), zeros_like(self.s_lo[i])   # moment, lam, ramp, om2
        touching, guarded = 0, 0
        for k in range(self.nbr_start[i], self.nbr_start[i] + self.nbr_count[i]):
            j = self.nbr[k]
            if ti.static(newton):
                if j < i:
                    continue           # evaluated by j (or _cross_lower), added to our lower sum
            a, b = ti.min(i, j), ti.max(i, j)
            touch, f, h, lam, ramp, om2, hit, cp, tr = self._pair_contact(a, b, k, y_eff, g_eff, beta, mu, dt, advance)
            mine = True
            if ti.static(newton):
                mine = j < own_end
            if touch:
                if i == a:                  # each pair counted once, by its lower element
                    touching += 1
                    if hit:
                        guarded += 1
                    hi_f += f
                    hi_s += self._sums(self._rolled(cross(self._image(cp - self.pos[i]), f), tr), lam, ramp, om2)
                    if ti.static(newton):   # the partner's share of the pair, in its lower sum
                        if mine:
                            self._partner_share(j, f, cp, lam, ramp, om2, tr)
                else:
                    lo_f += -f
                    lo_s += self._sums(self._rolled(cross(self._image(cp - self.pos[i]), -f), -tr), lam, ramp, om2)
            if ti.static(self._history):
                if advance != 0:
                    self.hist[k] = h        # zero where they do not touch
        for k in range(self.wall_count[i]):   # (none where the bed has no walls)
            w = self.wall_nbr[i, k]
            touch, f, h, lam, ramp, om2, hit, cp, tr = self._wall_contact(i, w, dt, advance)
            if touch:
                touching += 1
                if hit:
                    guarded += 1
                hi_f += f
                hi_s += self._sums(self._rolled(cross(self._image(cp - self.pos[i]), f), tr), lam, ramp, om2)
                if ti.static(self._history):
                    if advance != 0:
                        self.wall_hist[i, w] = h
            elif ti.static(self._history):
                if advance != 0:
                    self.wall_hist[i, w] = self._zero_vector()
        if ti.static(newton):
            lo_f, lo_s = self.f_lo[i], self.s_lo[i]
            self.f_lo[i] = self._zero_vector()
            self.s_lo[i] = zeros_like(self.s_lo[i])
        self.f_el[i] = lo_f + hi_f
        s = lo_s + hi_s
        a = ti.static(self.dimension.angular_size)
        if ti.static(a == 1):
            self.t_el[i] = s[0]
        else:
            self.t_el[i] = ti.Vector([s[0], s[1], s[2]])
        self.lam_el[i] = s[a]
        self.ramp_el[i] = s[a + 1]
        self.om2_el[i] = s[a + 2]
        if advance != 0:
            self.touch_el[i] = self.touch_el[i] + touching     # own slot: a store, not an atomic
            self.guard_el[i] = self.guard_el[i] + guarded
