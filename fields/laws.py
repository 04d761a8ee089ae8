"""The contact laws: force, tangential history and explicit-step demand of one contact.

Pure functions of the contact's geometry, masses and velocities (no fields): the
pair pass and the wall pass (fields/contacts.py) call the same law. Equations:
PHYSICS.md (shared) and the ICA paper (Wang, Huang & Xuan, Powders 2023).
Sign conventions: n points from body b to body a, v_r = v_a - v_b,
v_n = v_r . n < 0 while approaching.
"""

import taichi as ti

from .geometry import perp
from .options import GUARD_DEMAND, EngineOptions


@ti.data_oriented
class ContactLaw:
    """The normal law (Hertz with tsuji or kuwabara_kono damping) and the tangential law
    (coulomb or mindlin) chosen by the options, compiled in as static branches."""

    def __init__(self, opts: EngineOptions):
        self.opts = opts

    @ti.func
    def force(self, delta, n, r_eff, inv_mn, inv_mt, vr, vr_half, hist, y_eff, g_eff, beta, mu, dt,
                 guard, guard_ramp, advance):
        """Force on body i at one contact, its updated tangential history, and its explicit-step demand.

        Normal (PHYSICS.md; ICA paper Eq. (4) with the Hertz exponent):
            F_n = 4/3 Y* sqrt(R*) delta^{3/2} - eta delta^{p} v_n,
            eta = -2 sqrt(5/6) beta sqrt(2 Y* sqrt(R*) m_n),
        p = 1/4 (tsuji: S_n = 2 Y* sqrt(R* delta) inside the square root) or
        p = 1/2 (kuwabara_kono, as the paper's code). Tangential: coulomb,
        |F_t| = mu F_n (ICA paper Eq. (5)) ramped linearly below the slip speed
        `slip_velocity`; mindlin, k_t = 8 G* sqrt(R* delta) history spring with
        the dashpot -2 sqrt(5/6) beta sqrt(k_t m_t), capped at mu F_n on its
        elastic part (LIGGGHTS tangential_history).

        m_n = 1 / inv_mn and m_t = 1 / inv_mt are the contact point's effective
        masses along n and t (translation and rotation of both bodies, PHYSICS.md
        "Clumps respond with the contact point's mass"): a rigid clump then
        realises the restitution e at its contact point for any geometry.

        Returns (force, history, lam, ramp, om2, guarded): lam = sum of c / m over
        the contact's dashpots (normal and Mindlin tangential), 1/s; ramp = the
        Coulomb ramp's slope mu F_n / v_reg over m_t, 1/s (counted sliding or
        not: a sliding contact may stick in the next step); om2 = sum of k / m
        over its springs (dF_n/d delta and k_t), 1/s^2. The time step is chosen
        so that dt * sum_k (lam_k + ramp_k) over a body's contacts stays well
        below 1 (workbench.run.Controls). `guard` and `guard_ramp` (<= 1) scale
        the dashpots and the ramp's slope down only where that failed (the
        last-resort guard); `guarded` says whether that changed the force.
        With `advance` 0 (priming the forces at t) the Mindlin history is used as
        it stands, without this step's increment (a value, not a template: the
        stepping kernels prime in the same code as they step, World.prime).
        """
        vn = vr.dot(n)
        sqrt_rd = ti.sqrt(r_eff * delta)
        s_n = 2.0 * y_eff * sqrt_rd                  # normal contact stiffness dF_n/d delta, N/m
        fn = s_n * delta * (2.0 / 3.0)               # = 4/3 Y* sqrt(R*) delta^{3/2}
        damp0 = -2.0 * ti.sqrt(5.0 / 6.0) * beta * ti.sqrt(2.0 * y_eff / inv_mn)
        eta = 0.0
        if ti.static(self.opts.damping == "tsuji"):
            eta = damp0 * ti.sqrt(sqrt_rd)           # (R* delta)^(1/4): sqrt(sqrt(R*)) delta^(1/4), no pow
        else:
            eta = damp0 * ti.sqrt(sqrt_rd * ti.sqrt(delta))   # R*^(1/4) delta^(1/2)
        lam = eta * inv_mn
        ramp = 0.0
        om2 = s_n * inv_mn
        guarded = guard < 1.0
        fn -= guard * eta * vn
        if ti.static(self.opts.clip_tensile):
            fn = ti.max(fn, 0.0)
        f = fn * n
        fn_pos = ti.max(fn, 0.0)
        vt = vr - vn * n
        h_new = hist
        if ti.static(self.opts.tangential == "coulomb"):
            vt_mag = vt.norm()
            v_reg = self.opts.slip_velocity
            ramp = mu * fn_pos / v_reg * inv_mt   # the ramp is a dashpot, sliding or not (it may stick next)
            if vt_mag > 0.0:   # mu F_n min(1, |v_t| / v_reg) along -v_t
                f -= mu * fn_pos / ti.max(vt_mag, v_reg / guard_ramp) * vt
            if vt_mag < v_reg / guard_ramp and guard_ramp < 1.0:
                guarded = True   # the guard changed a sticking contact's force (sliding ones keep mu F_n)
        else:
            # rotate into the current tangent line t, keeping its length (2-D: h -> +-|h| t)
            t = perp(n)
            h_t = hist.dot(t)
            h_new = ti.Vector([0.0, 0.0])
            if h_t != 0.0:
                h_new = (hist.norm() if h_t > 0.0 else -hist.norm()) * t
            if advance != 0:
                vt_half = vr_half - vr_half.dot(n) * n
                h_new += vt_half * dt
            kt = 8.0 * g_eff * sqrt_rd
            om2 += kt * inv_mt
            ft_el = -kt * h_new
            cap = mu * fn_pos
            ft2 = ft_el.norm_sqr()
            if ft2 > cap * cap:   # sliding (the square root only here)
                h_new *= cap / ti.sqrt(ft2)
                f += -kt * h_new
            else:
                gt = -2.0 * ti.sqrt(5.0 / 6.0) * beta * ti.sqrt(kt / inv_mt)
                lam += gt * inv_mt
                f += ft_el - guard * gt * vt
        return f, h_new, lam, ramp, om2, guarded

    @ti.func
    def guards(self, dt, lam, ramp):
        """The last-resort guard's scales of the dashpots and of the Coulomb ramps at a contact.

        lam, ramp: the busier body's sums of c/m in the previous force pass, 1/s (whatever
        demands `force` returns). The explicit step diverges near dt x (lam + ramp) = 1 of
        both together (PHYSICS.md "Stability is per body"), so the one limit is on their sum:
        both scales are 1 unless dt x (lam + ramp) exceeded GUARD_DEMAND, then both are
        GUARD_DEMAND / (dt x (lam + ramp)), which brings the scaled sum to GUARD_DEMAND.
        """
        g = 1.0
        demand = dt * (lam + ramp)
        if demand > GUARD_DEMAND:
            g = GUARD_DEMAND / demand
        return g, g
