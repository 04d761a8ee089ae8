"""The force pass: every element sums the forces of its own contacts (owner-computes).

Each element visits its full neighbour list and its listed walls and writes
only its own slots (force, moment, the explicit-step sums, the counters): no
atomics, no contention, and the pair work done twice. Each pair is evaluated
in the canonical order a = min(i, j), b = max(i, j) on both sides, so the two
sides compute the same force, with opposite signs, and keep the same
tangential history bit for bit.
"""

import taichi as ti

from .geometry import cross, perp


class ContactForces:
    @ti.func
    def _inv_point_mass(self, c, cp, d):
        """1/m + (r x d)^2 / I: inverse mass of body c for motion of its point cp along unit d."""
        rd = cross(cp - self.x[c], d)
        return self.inv_mass[c] + rd * rd * self.inv_inertia[c]

    @ti.func
    def _velocity_at(self, c, p):
        """Predicted and half-step velocities of cluster c at point p."""
        r = p - self.x[c]
        return self.v_pred[c] + self.w_pred[c] * perp(r), self.v[c] + self.omega[c] * perp(r)

    @ti.func
    def _forces_body(self, advance: ti.template()):
        """One pass over every element's pairs and walls."""
        y_eff, g_eff, beta, mu = self.pair_y[None], self.pair_g[None], self.pair_beta[None], self.pair_mu[None]
        dt = self.dt[None]
        for i in range(self.m):
            self._force_one(i, y_eff, g_eff, beta, mu, dt, advance)

    @ti.func
    def _force_one(self, i, y_eff, g_eff, beta, mu, dt, advance: ti.template()):
        """Element i's contact force, moment and step sums from its pairs and walls. With
        `advance` False (priming the forces at t) the Mindlin history is read, not advanced,
        and nothing is counted."""
        f_i = ti.Vector([0.0, 0.0])
        t_i, lam_i, ramp_i, om2_i = 0.0, 0.0, 0.0, 0.0
        touching, guarded = 0, 0
        for k in range(self.nbr_count[i]):
            j = self.nbr[i, k]
            a, b = ti.min(i, j), ti.max(i, j)
            d = self.pos[a] - self.pos[b]
            l = d.norm()
            ra = self.radius[a] + self.coat[a]
            rb = self.radius[b] + self.coat[b]
            delta = ra + rb - l
            if delta > 0.0 and l > 0.0:
                n = d * (1.0 / l)
                ca, cb = self.cluster[a], self.cluster[b]
                cp = self.pos[a] - (ra - 0.5 * delta) * n      # one contact point for both bodies
                va, va_h = self._velocity_at(ca, cp)
                vb, vb_h = self._velocity_at(cb, cp)
                t = perp(n)
                inv_mn = self._inv_point_mass(ca, cp, n) + self._inv_point_mass(cb, cp, n)
                inv_mt = self._inv_point_mass(ca, cp, t) + self._inv_point_mass(cb, cp, t)
                guard, guard_ramp = self.law.guards(dt, ti.max(self.lam_prev[ca], self.lam_prev[cb]),
                                                    ti.max(self.ramp_prev[ca], self.ramp_prev[cb]))
                f, h, lam, ramp, om2, hit = self.law.force(
                    delta, n, ra * rb / (ra + rb), inv_mn, inv_mt, va - vb, va_h - vb_h, self.hist[i, k],
                    y_eff, g_eff, beta, mu, dt, guard, guard_ramp, advance)
                if i != a:
                    f = -f
                else:                   # each pair counted once, by its lower element
                    touching += 1
                    if hit:
                        guarded += 1
                f_i += f
                t_i += cross(cp - self.pos[i], f)
                lam_i += lam
                ramp_i += ramp
                om2_i += om2
                if ti.static(self._history and advance):
                    self.hist[i, k] = h
            elif ti.static(self._history and advance):
                self.hist[i, k] = ti.Vector([0.0, 0.0])
        if ti.static(self.n_walls > 0):
            ri = self.radius[i] + self.coat[i]
            c = self.cluster[i]
            for k in range(self.wall_count[i]):
                w = self.wall_nbr[i, k]
                d = self._wall_vector(w, self.pos[i])
                l2 = d.norm_sqr()
                if l2 < ri * ri and l2 > 0.0:
                    l = ti.sqrt(l2)
                    delta = ri - l
                    n = d * (1.0 / l)
                    cp = self.pos[i] - (ri - 0.5 * delta) * n
                    vi, vi_h = self._velocity_at(c, cp)
                    # the wall: infinite radius and mass, R* = r (PHYSICS.md); m_n of the body alone
                    inv_mn = self._inv_point_mass(c, cp, n)
                    inv_mt = self._inv_point_mass(c, cp, perp(n))
                    guard, guard_ramp = self.law.guards(dt, self.lam_prev[c], self.ramp_prev[c])
                    f, h, lam, ramp, om2, hit = self.law.force(
                        delta, n, ri, inv_mn, inv_mt, vi, vi_h, self.wall_hist[i, w], self.wall_y[w],
                        self.wall_g[w], self.wall_beta[w], self.wall_mu[w], dt, guard, guard_ramp, advance)
                    touching += 1
                    if hit:
                        guarded += 1
                    f_i += f
                    t_i += cross(cp - self.pos[i], f)
                    lam_i += lam
                    ramp_i += ramp
                    om2_i += om2
                    if ti.static(self._history and advance):
                        self.wall_hist[i, w] = h
                elif ti.static(self._history and advance):
                    self.wall_hist[i, w] = ti.Vector([0.0, 0.0])
        self.f_el[i] = f_i
        self.t_el[i] = t_i
        self.lam_el[i] = lam_i
        self.ramp_el[i] = ramp_i
        self.om2_el[i] = om2_i
        if ti.static(advance):
            self.touch_el[i] = self.touch_el[i] + touching     # own slot: a store, not an atomic
            self.guard_el[i] = self.guard_el[i] + guarded
