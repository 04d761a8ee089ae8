"""The contact laws: force, tangential history and explicit-step demand of one contact.

Pure functions of the contact's geometry, masses and velocities (no fields): the
pair pass and the wall pass (fields/contacts.py) call the same law. Equations:
PHYSICS.md (shared) and the ICA paper (Wang, Huang & Xuan, Powders 2023).
Sign conventions: n points from body b to body a, v_r = v_a - v_b,
v_n = v_r . n < 0 while approaching.
"""

import taichi as ti

from .geometry import onto_tangent, zeros_like
from .options import GUARD_DEMAND, EngineOptions


@ti.data_oriented
class ContactLaw:
    """The normal law (opts.normal: hertz with tsuji or kuwabara_kono damping, or hooke, the
    linear spring-dashpot) and the tangential law (coulomb or mindlin) chosen by the options,
    compiled in as static branches. The numbers of each law: workbench.contact_laws."""

    def __init__(self, opts: EngineOptions):
        self.opts = opts

    @ti.func
    def force(self, delta, n, r_eff, inv_mn, inv_mt, vr, vr_half, hist, y_eff, g_eff, beta, mu, dt,
                 guard, ramp_body, advance):
        """Force on body i at one contact, its updated tangential history, and its explicit-step demand.

        Normal, hertz (PHYSICS.md; ICA paper Eq. (4) with the Hertz exponent):
            F_n = 4/3 Y* sqrt(R*) delta^{3/2} - eta delta^{p} v_n,
            eta = -2 sqrt(5/6) beta sqrt(2 Y* sqrt(R*) m_n),
        p = 1/4 (tsuji: S_n = 2 Y* sqrt(R* delta) inside the square root) or
        p = 1/2 (kuwabara_kono, as the paper's code).
        Normal, hooke (Cundall & Strack 1979; y_eff, g_eff are then k_n, k_t in N/m):
            F_n = k_n delta - c_n v_n,   c_n = -2 beta sqrt(k_n m_n)
        (zeta = -beta: the COR exp(-pi zeta / sqrt(1 - zeta^2)) = e unclipped).

        Tangential, never beyond the cap mu F_n (F_n >= 0), and none where the cap is 0
        (mu = 0 or no compression): no force, no history, no dashpot in the demand.
        - coulomb, |F_t| = mu F_n min(1, |v_t| / v_reg) against v_t (ICA paper Eq. (5),
          regularised below the slip speed `slip_velocity`): below v_reg a dashpot of
          c = mu F_n / v_reg, integrated implicitly so that it is stable at any step. The
          history holds the tangential force the last step applied, F_t^-. With the
          predicted velocity v_t (which already carries F_t^-'s kick) and the velocity's
          response to a change of the force, dv_t = dt / m_t dF_t per contact, backward
          Euler F_t = -c (v_t + dt (F_t - F_t^-) / m_t) gives
              F_t = (-c v_t + z F_t^-) / (1 + z),   z = dt Lambda,
          then capped at mu F_n along itself (the implicit solution of the capped ramp).
          Lambda >= c / m_t is the busier body's sum of c / m_t over its contacts in the
          previous pass (`ramp_body`) or this contact's own, the larger: a body's contacts
          move one body, and each must answer for the sum (explicit-Verlet stability
          analysis of this update: stable for every dt while Lambda bounds the body's
          rate). Steady states are exact: F_t = -c v_t whatever z (a block on an incline
          creeps at v_reg tan th / mu at any step); as dt -> 0 it is the explicit ramp.
        - mindlin, k_t = 8 G* sqrt(R* delta) history spring with the dashpot
          -2 sqrt(5/6) beta sqrt(k_t m_t) (hooke: the constant k_t, dashpot -2 beta sqrt(k_t m_t)): sliding (|k_t h| > mu F_n) the history is
          rescaled to the cap, without the dashpot (LIGGGHTS tangential_history);
          sticking, the spring and the dashpot, their sum capped at mu F_n.

        m_n = 1 / inv_mn and m_t = 1 / inv_mt are the contact point's effective
        masses along n and t (translation and rotation of both bodies, PHYSICS.md
        "Clumps respond with the contact point's mass"): a rigid clump then
        realises the restitution e at its contact point for any geometry.

        Returns (force, history, lam, ramp, om2, guarded): lam = sum of c / m over
        the contact's explicit dashpots (normal and Mindlin tangential, sticking), 1/s:
        the time step is chosen so that dt * sum_k lam_k over a body's contacts stays
        well below 1 (workbench.run.Controls); ramp = the Coulomb ramp's c / m_t, 1/s
        (counted sliding or not: a sliding contact may stick in the next step), summed
        per body for Lambda and no part of the step's demand; om2 = sum of k / m over
        its springs (dF_n/d delta and k_t), 1/s^2. `guard` (<= 1) scales the explicit
        dashpots down only where their demand failed (the last-resort guard);
        `guarded` says whether that changed the force.
        With `advance` 0 (priming the forces at t, contact_forces()) the history is used
        as it stands, without this step's increment (a value, not a template: the
        stepping kernels prime in the same code as they step, World.prime): Mindlin's
        spring at its displacement, Coulomb's force as the last step applied it.
        """
        vn = vr.dot(n)
        s_n, fn, eta, kt, t_damp = 0.0, 0.0, 0.0, 0.0, 0.0
        if ti.static(self.opts.normal == "hertz"):
            sqrt_rd = ti.sqrt(r_eff * delta)
            s_n = 2.0 * y_eff * sqrt_rd                  # normal contact stiffness dF_n/d delta, N/m
            fn = s_n * delta * (2.0 / 3.0)               # = 4/3 Y* sqrt(R*) delta^{3/2}
            damp0 = -2.0 * ti.sqrt(5.0 / 6.0) * beta * ti.sqrt(2.0 * y_eff / inv_mn)
            if ti.static(self.opts.damping == "tsuji"):
                eta = damp0 * ti.sqrt(sqrt_rd)           # (R* delta)^(1/4): sqrt(sqrt(R*)) delta^(1/4), no pow
            else:
                eta = damp0 * ti.sqrt(sqrt_rd * ti.sqrt(delta))   # R*^(1/4) delta^(1/2)
            kt = 8.0 * g_eff * sqrt_rd
            t_damp = -2.0 * ti.sqrt(5.0 / 6.0) * beta
        else:   # hooke: y_eff, g_eff carry k_n, k_t (N/m), workbench.contact_laws.Hooke
            s_n = y_eff
            fn = s_n * delta
            eta = -2.0 * beta * ti.sqrt(y_eff / inv_mn)  # c_n = -2 beta sqrt(k_n m_n)
            kt = g_eff
            t_damp = -2.0 * beta
        lam = eta * inv_mn
        ramp = 0.0
        om2 = s_n * inv_mn
        guarded = guard < 1.0
        fn -= guard * eta * vn
        if ti.static(self.opts.clip_tensile):
            fn = ti.max(fn, 0.0)
        f = fn * n
        cap = mu * ti.max(fn, 0.0)
        vt = vr - vn * n
        h_new = onto_tangent(hist, n)   # the history in the current tangent plane, its length kept
        if ti.static(self.opts.tangential == "coulomb"):
            if cap > 0.0:
                c = cap / self.opts.slip_velocity
                ramp = c * inv_mt
                ft = h_new                     # the force the last step applied
                if advance != 0:
                    z = dt * ti.max(ramp, ramp_body)
                    ft = (z * h_new - c * vt) / (1.0 + z)
                ft2 = ft.norm_sqr()
                if ft2 > cap * cap:   # sliding (the square root only here)
                    ft *= cap / ti.sqrt(ft2)
                h_new = ft
                f += ft
            else:
                h_new = zeros_like(hist)
        else:
            if cap > 0.0:
                om2 += kt * inv_mt
                if advance != 0:
                    vt_half = vr_half - vr_half.dot(n) * n
                    h_new += vt_half * dt
                ft_el = -kt * h_new
                ft2 = ft_el.norm_sqr()
                if ft2 > cap * cap:   # sliding (the square root only here)
                    h_new *= cap / ti.sqrt(ft2)
                    f += -kt * h_new
                else:
                    gt = t_damp * ti.sqrt(kt / inv_mt)
                    lam += gt * inv_mt
                    ft = ft_el - guard * gt * vt
                    ft2 = ft.norm_sqr()
                    if ft2 > cap * cap:   # the dashpot would push it past the cap
                        ft *= cap / ti.sqrt(ft2)
                    f += ft
            else:
                h_new = zeros_like(hist)
        return f, h_new, lam, ramp, om2, guarded

    @ti.func
    def guards(self, dt, lam, ramp):
        """The last-resort guard's scales of a contact's explicit dashpots and ramps.

        lam, ramp: the busier body's sums of c/m in the previous force pass, 1/s, of the
        explicit demands `force` reports (ramp 0 where the ramp is implicit, as Coulomb's
        is). The explicit step diverges near dt x (lam + ramp) = 1 of all of them together
        (PHYSICS.md "Stability is per body"), so the one limit is on their sum:
        both scales are 1 unless dt x (lam + ramp) exceeded GUARD_DEMAND, then both are
        GUARD_DEMAND / (dt x (lam + ramp)), which brings the scaled sum to GUARD_DEMAND.
        """
        g = 1.0
        demand = dt * (lam + ramp)
        if demand > GUARD_DEMAND:
            g = GUARD_DEMAND / demand
        return g, g

    @ti.func
    def rolling(self, n, r_eff, fn, dw, inv_i, mu_r, v_reg, dt, ramp_body):
        """The rolling resistance couple on body a at one contact and its ramp's c / I, 1/s.

        The constant directional torque (Ai, Chen, Rotter & Ooi, Powder Technol. 206 (2011)
        269, model type A; Zhou, Wright, Yang, Xu & Yu, Physica A 269 (1999) 536; LIGGGHTS
        `rolling_friction cdt`): M_a = -mu_r R* F_n w_t / |w_t| against the relative rolling
        angular velocity w_t, the tangential part of w_a - w_b (2-D: w_a - w_b itself, about
        z); body b takes -M_a (a pure couple: no force, the momenta untouched). The rolling
        velocity R* w_t x n has the length R* |w_t|.

        Regularised as the coulomb law is: below the rolling speed R* |w_t| = v_reg (the slip
        speed, `slip_velocity`) the couple ramps to 0, a rotational dashpot of slope
        c = mu_r R*^2 F_n / v_reg; without a history it is taken as c / (1 + z), z = dt Lambda,
        Lambda >= c / I the busier body's sum of ramps in the previous pass (`ramp_body`, the
        Coulomb ramps' Lambda, fields/laws.py force) or this contact's own, the larger: the
        explicit response dt c / ((1 + z) I) = z / (1 + z) < 1 of a body's ramps together, so
        no step ever outruns it. Steady states: a sphere held by it on an incline creeps at
        R* |w_t| = (1 + z) v_reg tan th / mu_r; rolling (R* |w_t| >= (1 + z) v_reg) the couple is
        mu_r R* F_n exactly. inv_i: 1 / I of the two bodies summed (3-D clumps: each body's
        largest principal 1 / I, which bounds its response to a couple of any direction)."""
        wt = dw
        if ti.static(n.n == 3):
            wt = dw - dw.dot(n) * n
        cap = mu_r * r_eff * ti.max(fn, 0.0)
        c = cap * r_eff / v_reg
        ramp = c * inv_i
        z = dt * ti.max(ramp, ramp_body)
        m = -(c / (1.0 + z)) * wt
        if ti.static(n.n == 3):
            m2 = m.norm_sqr()
            if m2 > cap * cap:   # rolling: the constant torque (the square root only here)
                m *= cap / ti.sqrt(m2)
        else:
            if ti.abs(m) > cap:
                m = cap if m > 0.0 else -cap
        return m, ramp
