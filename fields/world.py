"""The DEM state in Taichi fields and the kernels that advance it.

A `World` holds rigid clusters of circular elements (the ICA paper's Glued
Particle Method) in a container of straight walls, and advances them by
velocity Verlet with Hertz contacts found through a Verlet neighbour list
built on a uniform cell grid. Python drives small kernels, one verb each;
protocols change the world only through the `set_*` methods, and read it only
through the reductions and `state()`.

Equations: PHYSICS.md (shared) and the ICA paper (Wang, Huang & Xuan,
Powders 2023), cited inline. Sign conventions: n points from j to i,
v_r = v_i - v_j, v_n = v_r . n < 0 while approaching.
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti


@dataclass(frozen=True)
class EngineOptions:
    precision: str = "f64"             # "f64" or "f32": float type of every field
    damping: str = "tsuji"             # "tsuji" (delta^1/4 damping) or "kuwabara_kono" (delta^1/2)
    tangential: str = "coulomb"        # "coulomb" (regularised sliding) or "mindlin" (history spring)
    clip_tensile: bool = False         # clip the normal force at zero
    max_neighbours: int = 24           # neighbour-list slots per element (j > i)
    skin: float = 1e-4                 # Verlet skin, m
    slip_velocity: float = 1e-4        # Coulomb regularisation speed, m/s
    max_contact_radius: float = 0.0    # largest element radius + coat the grid must serve, m
    serial_below: int = 1024           # beds with at most this many elements step in one serial kernel
                                       # per chunk (no launch overhead, no atomics; one thread)


@dataclass(frozen=True)
class Topology:
    """Clusters and elements built in NumPy (workbench.bed), uploaded once."""
    cluster_start: np.ndarray     # (n,) first element of each cluster
    cluster_end: np.ndarray       # (n,) one past the last element (half-open)
    cluster_mass: np.ndarray      # (n,) kg
    cluster_inertia: np.ndarray   # (n,) kg m^2
    element_cluster: np.ndarray   # (m,) owning cluster
    element_offset: np.ndarray    # (m, 2) body-frame offset from the mass centre, m
    element_radius: np.ndarray    # (m,) real radius, m

    @property
    def n_clusters(self) -> int:
        return int(self.cluster_start.shape[0])

    @property
    def n_elements(self) -> int:
        return int(self.element_cluster.shape[0])


class NeighbourOverflow(RuntimeError):
    """The neighbour list ran out of slots; raise `neighbour.max_per_element`."""


# The last-resort guard: a body whose dashpots summed to dt * sum c/m above this in the
# previous force pass has them scaled down to it, and likewise its Coulomb ramps (the
# explicit step diverges near dt * sum c/m = 1 of both together, PHYSICS.md "Stability is
# per body"). The time step is chosen so that it never binds; World.guarded_contact_steps
# counts the contact-steps whose force it changed.
GUARD_DEMAND = 0.5


@ti.func
def _cross(a, b):
    """z component of a x b for 2-vectors."""
    return a[0] * b[1] - a[1] * b[0]


@ti.func
def _perp(r):
    """omega_z x r divided by omega: (-r_y, r_x)."""
    return ti.Vector([-r[1], r[0]])


@ti.data_oriented
class World:
    WALL_SLOTS = 6   # wall segments listed per element (a corner needs 2; hoppers a few more)

    def __init__(self, topo: Topology, walls: np.ndarray, bounds: tuple[float, float, float, float],
                 options: EngineOptions):
        self.opts = options
        self._history = options.tangential == "mindlin"   # per-contact tangential history kept
        self.n = topo.n_clusters
        self.m = topo.n_elements
        self.n_walls = int(len(walls))
        real = ti.f64 if options.precision == "f64" else ti.f32
        self.real = real
        self.np_real = np.float64 if options.precision == "f64" else np.float32
        vec = ti.types.vector(2, real)
        K = options.max_neighbours

        # --- cluster state (dynamic) and info (static) ---
        self.x = ti.field(vec, self.n)          # mass centre, m
        self.theta = ti.field(real, self.n)     # angle, rad
        self.v = ti.field(vec, self.n)          # velocity, m/s
        self.omega = ti.field(real, self.n)     # angular velocity, rad/s
        self.acc = ti.field(vec, self.n)        # acceleration from the last force pass, m/s^2
        self.alpha = ti.field(real, self.n)     # angular acceleration, rad/s^2
        self.v_pred = ti.field(vec, self.n)     # predicted full-step velocity, m/s
        self.w_pred = ti.field(real, self.n)    # predicted full-step angular velocity, rad/s
        self.rot = ti.field(vec, self.n)        # (cos theta, sin theta), multi-element clusters only
        # explicit-step demand of the cluster's contacts (PHYSICS.md "Stability is per body"):
        self.lam = ti.field(real, self.n)       # sum_k c_k / m_k of its dashpots in this force pass, 1/s
        self.lam_prev = ti.field(real, self.n)  # ... in the previous one (read by the last-resort guard)
        self.ramp = ti.field(real, self.n)      # the same of the Coulomb ramps' slopes mu F_n / v_reg, 1/s
        self.ramp_prev = ti.field(real, self.n)
        self.om2 = ti.field(real, self.n)       # sum_k k_k / m_k of its contact springs, 1/s^2
        self.force = ti.field(vec, self.n)      # total force, N
        self.torque = ti.field(real, self.n)    # total torque about the mass centre, N m
        self.mass = ti.field(real, self.n)      # kg
        self.inertia = ti.field(real, self.n)   # kg m^2
        self.inv_mass = ti.field(real, self.n)     # 1/kg (the force pass multiplies)
        self.inv_inertia = ti.field(real, self.n)  # 1/(kg m^2)
        self.start = ti.field(ti.i32, self.n)   # first element
        self.end = ti.field(ti.i32, self.n)     # one past the last element

        # --- element state and info ---
        self.pos = ti.field(vec, self.m)        # centre, m
        self.pos_build = ti.field(vec, self.m)  # centre at the last neighbour build, m
        self.offset = ti.field(vec, self.m)     # body-frame offset, m
        self.radius = ti.field(real, self.m)    # real radius, m
        self.coat = ti.field(real, self.m)      # imaginary coat d_c, m
        self.cluster = ti.field(ti.i32, self.m) # owning cluster
        self.f_el = ti.field(vec, self.m)       # contact force on the element, N
        self.t_el = ti.field(real, self.m)      # moment of contact forces about the element centre, N m

        # --- neighbour list (j > i) with per-contact tangential history ---
        self.nbr_count = ti.field(ti.i32, self.m)
        self.nbr = ti.field(ti.i32, (self.m, K))
        self.hist = ti.field(vec, (self.m, K))          # Mindlin tangential displacement, m
        self.nbr_count_old = ti.field(ti.i32, self.m)
        self.nbr_old = ti.field(ti.i32, (self.m, K))
        self.hist_old = ti.field(vec, (self.m, K))
        self.wall_hist = ti.field(vec, (self.m, max(self.n_walls, 1)))
        # walls within reach of each element, listed at the same rebuilds as the pairs
        self.wall_slots = max(1, min(self.n_walls, self.WALL_SLOTS))
        self.wall_count = ti.field(ti.i32, self.m)
        self.wall_nbr = ti.field(ti.i32, (self.m, self.wall_slots))

        # --- walls and contact parameters (changed by protocols, no recompilation) ---
        self.wall_p0 = ti.field(vec, max(self.n_walls, 1))
        self.wall_p1 = ti.field(vec, max(self.n_walls, 1))
        self.wall_u = ti.field(vec, max(self.n_walls, 1))      # unit vector p0 -> p1
        self.wall_len = ti.field(real, max(self.n_walls, 1))   # segment length, m
        self.wall_y = ti.field(real, max(self.n_walls, 1))     # Y* grain-wall, Pa
        self.wall_g = ti.field(real, max(self.n_walls, 1))     # G* grain-wall, Pa
        self.wall_beta = ti.field(real, max(self.n_walls, 1))  # damping beta, 1
        self.wall_mu = ti.field(real, max(self.n_walls, 1))    # friction coefficient, 1
        self.pp = ti.field(real, 4)          # grain-grain Y*, G*, beta, mu
        self.gravity = ti.field(vec, ())     # m/s^2
        self.dt = ti.field(real, ())         # s
        self.skin = ti.field(real, ())       # m

        # --- cell grid: count, scan, scatter ---
        r_c = max(options.max_contact_radius, float(np.max(topo.element_radius)))
        self.cell_size = 2.0 * r_c + options.skin
        x0, y0, x1, y1 = bounds
        self.grid_origin = (float(x0), float(y0))
        self.ncx = max(1, int(math.ceil((x1 - x0) / self.cell_size)))
        self.ncy = max(1, int(math.ceil((y1 - y0) / self.cell_size)))
        self.cell_count = ti.field(ti.i32, self.ncx * self.ncy)
        self.cell_first = ti.field(ti.i32, self.ncx * self.ncy)
        self.cell_fill = ti.field(ti.i32, self.ncx * self.ncy)
        self.cell_elems = ti.field(ti.i32, self.m)

        # --- flags and reduction results ---
        self.flags = ti.field(ti.i32, 3)     # [0] neighbour overflow, [1] rebuild needed, [2] rebuilds
        self.counts = ti.field(ti.i64, 2)    # [0] contact-steps, [1] of them whose force the guard changed
        self.stab = ti.field(real, 2)        # since the last stability() call: max over clusters of
                                             # sum c/m, dashpots and ramps (1/s), and of sum k/m (1/s^2)
        self.red = ti.field(real, 4)         # reductions: E_trans, E_rot, max overlap ratio, -
        self.pair_buf = ti.field(ti.i32, (self.m * K + self.m * max(self.n_walls, 1), 2))
        self.pair_n = ti.field(ti.i32, ())

        self._upload(topo, walls)
        self.steps_done = 0
        self._primed = False

    # ------------------------------------------------------------------ set-up
    def _upload(self, topo: Topology, walls: np.ndarray) -> None:
        self.mass.from_numpy(topo.cluster_mass.astype(self.np_real))
        self.inertia.from_numpy(topo.cluster_inertia.astype(self.np_real))
        self.inv_mass.from_numpy((1.0 / topo.cluster_mass).astype(self.np_real))
        self.inv_inertia.from_numpy((1.0 / topo.cluster_inertia).astype(self.np_real))
        self.start.from_numpy(topo.cluster_start.astype(np.int32))
        self.end.from_numpy(topo.cluster_end.astype(np.int32))
        self.cluster.from_numpy(topo.element_cluster.astype(np.int32))
        self.offset.from_numpy(topo.element_offset.astype(self.np_real))
        self.radius.from_numpy(topo.element_radius.astype(self.np_real))
        if self.n_walls:
            self.wall_p0.from_numpy(np.ascontiguousarray(walls[:, 0, :], dtype=self.np_real))
            self.wall_p1.from_numpy(np.ascontiguousarray(walls[:, 1, :], dtype=self.np_real))
            seg = walls[:, 1, :] - walls[:, 0, :]
            length = np.hypot(seg[:, 0], seg[:, 1])
            if np.any(length <= 0):
                raise ValueError("a wall segment has zero length")
            self.wall_u.from_numpy(np.ascontiguousarray(seg / length[:, None], dtype=self.np_real))
            self.wall_len.from_numpy(length.astype(self.np_real))
        self.skin[None] = self.opts.skin
        self.flags[1] = 1

    def set_state(self, position, angle, velocity, omega) -> None:
        """Cluster poses (m, rad) and velocities (m/s, rad/s); the next step rebuilds everything."""
        self.x.from_numpy(np.asarray(position, dtype=self.np_real))
        self.theta.from_numpy(np.asarray(angle, dtype=self.np_real))
        self.v.from_numpy(np.asarray(velocity, dtype=self.np_real))
        self.omega.from_numpy(np.asarray(omega, dtype=self.np_real))
        self._primed = False

    def set_gravity(self, gx: float, gy: float) -> None:
        self.gravity[None] = [gx, gy]

    def set_dt(self, dt: float) -> None:
        self.dt[None] = dt

    def set_pair_params(self, y_eff: float, g_eff: float, beta: float, mu: float) -> None:
        """Grain-grain Y* (Pa), G* (Pa), damping beta (<= 0) and friction mu."""
        for k, val in enumerate((y_eff, g_eff, beta, mu)):
            self.pp[k] = val

    def set_wall_params(self, k: int, y_eff: float, g_eff: float, beta: float, mu: float) -> None:
        """Grain-wall Y*, G*, beta and mu of wall k."""
        self.wall_y[k], self.wall_g[k], self.wall_beta[k], self.wall_mu[k] = y_eff, g_eff, beta, mu

    def set_coats(self, coat: np.ndarray) -> None:
        """Per-element imaginary coat d_c, m; contact radius becomes r + d_c (ICA paper Sec. 4)."""
        coat = np.asarray(coat, dtype=self.np_real)
        r_c = float(np.max(self.radius.to_numpy() + coat))
        if 2.0 * r_c + 1e-12 > self.cell_size - self.opts.skin * 0.999:
            raise ValueError(f"contact radius {r_c:.4g} m exceeds the grid's {0.5 * (self.cell_size - self.opts.skin):.4g} m")
        self.coat.from_numpy(coat.astype(self.np_real))
        self.flags[1] = 1

    # ------------------------------------------------------------------ kernels
    @ti.func
    def _update_rotation(self, c):
        """cos and sin of cluster c's angle, kept only for clusters of several elements."""
        if self.end[c] - self.start[c] > 1:
            self.rot[c] = ti.Vector([ti.cos(self.theta[c]), ti.sin(self.theta[c])])

    @ti.func
    def _element_position(self, e):
        """Element centre from its cluster's pose: x_c + R(theta) offset."""
        c = self.cluster[e]
        o = self.offset[e]
        p = self.x[c]
        if o[0] != 0.0 or o[1] != 0.0:
            r = self.rot[c]
            p += ti.Vector([r[0] * o[0] - r[1] * o[1], r[1] * o[0] + r[0] * o[1]])
        return p

    @ti.func
    def _place_body(self):
        for c in range(self.n):
            self._update_rotation(c)
        for e in range(self.m):
            self.pos[e] = self._element_position(e)

    @ti.func
    def _kick_drift_body(self):
        """Velocity Verlet first half: v += dt/2 a, x += dt v; predicted v_{n+1} = v + dt/2 a."""
        dt = self.dt[None]
        for c in range(self.n):
            self.v[c] += 0.5 * dt * self.acc[c]
            self.omega[c] += 0.5 * dt * self.alpha[c]
            self.x[c] += dt * self.v[c]
            self.theta[c] += dt * self.omega[c]
            self.v_pred[c] = self.v[c] + 0.5 * dt * self.acc[c]
            self.w_pred[c] = self.omega[c] + 0.5 * dt * self.alpha[c]
            self._update_rotation(c)
        half_skin2 = (0.5 * self.skin[None]) ** 2
        for e in range(self.m):
            p = self._element_position(e)
            self.pos[e] = p
            if (p - self.pos_build[e]).norm_sqr() > half_skin2:
                self.flags[1] = 1

    @ti.func
    def _cell_of(self, p):
        cx = ti.cast(ti.floor((p[0] - self.grid_origin[0]) / self.cell_size), ti.i32)
        cy = ti.cast(ti.floor((p[1] - self.grid_origin[1]) / self.cell_size), ti.i32)
        # Clamping is monotone, so neighbours within one cell stay within one cell.
        return ti.Vector([ti.min(ti.max(cx, 0), self.ncx - 1), ti.min(ti.max(cy, 0), self.ncy - 1)])

    @ti.func
    def _grid_count_body(self):
        for k in range(self.ncx * self.ncy):
            self.cell_count[k] = 0
        for e in range(self.m):
            c = self._cell_of(self.pos[e])
            ti.atomic_add(self.cell_count[c[0] * self.ncy + c[1]], 1)
        if ti.static(self._history):
            for e in range(self.m):   # keep the old list for the history lookup
                self.nbr_count_old[e] = self.nbr_count[e]
                for k in range(self.nbr_count[e]):
                    self.nbr_old[e, k] = self.nbr[e, k]
                    self.hist_old[e, k] = self.hist[e, k]

    @ti.func
    def _grid_scan_body(self):
        # One outer iteration, so the scan is serial on every backend (PrefixSumExecutor
        # does not run on ti.cpu); cheap next to the force pass.
        for _ in range(1):
            acc = 0
            for k in range(self.ncx * self.ncy):
                self.cell_first[k] = acc
                acc += self.cell_count[k]
                self.cell_fill[k] = 0

    @ti.func
    def _grid_scatter_body(self):
        for e in range(self.m):
            c = self._cell_of(self.pos[e])
            k = c[0] * self.ncy + c[1]
            slot = ti.atomic_add(self.cell_fill[k], 1)
            self.cell_elems[self.cell_first[k] + slot] = e

    @ti.func
    def _build_lists_body(self):
        K = ti.static(self.opts.max_neighbours)
        skin = self.skin[None]
        for i in range(self.m):
            pi = self.pos[i]
            ri = self.radius[i] + self.coat[i]
            ci = self.cluster[i]
            c = self._cell_of(pi)
            cnt = 0
            for dx, dy in ti.static(ti.ndrange((-1, 2), (-1, 2))):
                cx, cy = c[0] + dx, c[1] + dy
                if 0 <= cx < self.ncx and 0 <= cy < self.ncy:
                    k = cx * self.ncy + cy
                    for p in range(self.cell_first[k], self.cell_first[k] + self.cell_count[k]):
                        j = self.cell_elems[p]
                        if j > i and self.cluster[j] != ci:   # same-cluster pairs never interact
                            cut = ri + self.radius[j] + self.coat[j] + skin
                            if (pi - self.pos[j]).norm_sqr() < cut * cut:
                                if cnt < K:
                                    self.nbr[i, cnt] = j
                                    h = ti.Vector([0.0, 0.0])
                                    if ti.static(self._history):
                                        for q in range(self.nbr_count_old[i]):
                                            if self.nbr_old[i, q] == j:
                                                h = self.hist_old[i, q]
                                    self.hist[i, cnt] = h
                                    cnt += 1
                                else:
                                    self.flags[0] = 1
            self.nbr_count[i] = cnt
            self.pos_build[i] = pi
            # Walls within reach, so the force pass visits those only; a wall left out has
            # no contact until the next rebuild, and so no tangential history.
            nw = 0
            cut_w = ri + skin
            for w in range(self.n_walls):
                if self._wall_vector(w, pi).norm_sqr() < cut_w * cut_w:
                    if nw < ti.static(self.wall_slots):
                        self.wall_nbr[i, nw] = w
                        nw += 1
                    else:
                        self.flags[0] = 2
                elif ti.static(self._history):
                    self.wall_hist[i, w] = ti.Vector([0.0, 0.0])
            self.wall_count[i] = nw

    @ti.func
    def _contact(self, delta, n, r_eff, inv_mn, inv_mt, vr, vr_half, hist, y_eff, g_eff, beta, mu, dt,
                 guard, guard_ramp, advance: ti.template()):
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
        With `advance` False (priming the forces at t) the Mindlin history is
        used as it stands, without this step's increment.
        """
        vn = vr.dot(n)
        sqrt_rd = ti.sqrt(r_eff * delta)
        s_n = 2.0 * y_eff * sqrt_rd                  # normal contact stiffness dF_n/d delta, N/m
        fn = s_n * delta * (2.0 / 3.0)               # = 4/3 Y* sqrt(R*) delta^{3/2}
        eta0 = -2.0 * ti.sqrt(5.0 / 6.0) * beta * ti.sqrt(2.0 * y_eff * ti.sqrt(r_eff) / inv_mn)
        eta = eta0 * ti.sqrt(delta)
        if ti.static(self.opts.damping == "tsuji"):
            eta = eta0 * ti.sqrt(ti.sqrt(delta))     # delta^(1/4), far cheaper than pow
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
            t = _perp(n)
            h_t = hist.dot(t)
            h_new = ti.Vector([0.0, 0.0])
            if h_t != 0.0:
                h_new = (hist.norm() if h_t > 0.0 else -hist.norm()) * t
            if ti.static(advance):
                vt_half = vr_half - vr_half.dot(n) * n
                h_new += vt_half * dt
            kt = 8.0 * g_eff * sqrt_rd
            om2 += kt * inv_mt
            ft_el = -kt * h_new
            cap = mu * fn_pos
            ft_mag = ft_el.norm()
            if ft_mag > cap:
                if ft_mag > 0.0:
                    h_new *= cap / ft_mag
                f += -kt * h_new
            else:
                gt = -2.0 * ti.sqrt(5.0 / 6.0) * beta * ti.sqrt(kt / inv_mt)
                lam += gt * inv_mt
                f += ft_el - guard * gt * vt
        return f, h_new, lam, ramp, om2, guarded

    @ti.func
    def _guards(self, dt, lam, ramp):
        """The last-resort guard's scales of the dashpots and of the Coulomb ramps at a contact.

        lam, ramp: the busier body's sums of c/m in the previous force pass, 1/s. Each
        scale is 1 unless dt x its sum exceeded GUARD_DEMAND, then GUARD_DEMAND / (dt x sum).
        """
        g_lam, g_ramp = 1.0, 1.0
        if dt * lam > GUARD_DEMAND:
            g_lam = GUARD_DEMAND / (dt * lam)
        if dt * ramp > GUARD_DEMAND:
            g_ramp = GUARD_DEMAND / (dt * ramp)
        return g_lam, g_ramp

    @ti.func
    def _wall_vector(self, w, p):
        """Vector from the closest point of wall segment w to p, m."""
        rel = p - self.wall_p0[w]
        s = ti.min(ti.max(rel.dot(self.wall_u[w]), 0.0), self.wall_len[w])
        return rel - s * self.wall_u[w]

    @ti.func
    def _inv_point_mass(self, c, cp, d):
        """1/m + (r x d)^2 / I: inverse mass of body c for motion of its point cp along unit d."""
        rd = _cross(cp - self.x[c], d)
        return self.inv_mass[c] + rd * rd * self.inv_inertia[c]

    @ti.func
    def _velocity_at(self, c, p):
        """Predicted and half-step velocities of cluster c at point p."""
        r = p - self.x[c]
        return self.v_pred[c] + self.w_pred[c] * _perp(r), self.v[c] + self.omega[c] * _perp(r)

    @ti.func
    def _pair_forces_body(self, advance: ti.template()):
        y_eff, g_eff, beta, mu = self.pp[0], self.pp[1], self.pp[2], self.pp[3]
        dt = self.dt[None]
        for i in range(self.m):
            touching, guarded = 0, 0
            for k in range(self.nbr_count[i]):
                j = self.nbr[i, k]
                d = self.pos[i] - self.pos[j]
                l = d.norm()
                ri = self.radius[i] + self.coat[i]
                rj = self.radius[j] + self.coat[j]
                delta = ri + rj - l
                if delta > 0.0 and l > 0.0:
                    n = d * (1.0 / l)
                    ci, cj = self.cluster[i], self.cluster[j]
                    cp = self.pos[i] - (ri - 0.5 * delta) * n      # one contact point for both bodies
                    vi, vi_h = self._velocity_at(ci, cp)
                    vj, vj_h = self._velocity_at(cj, cp)
                    t = _perp(n)
                    inv_mn = self._inv_point_mass(ci, cp, n) + self._inv_point_mass(cj, cp, n)
                    inv_mt = self._inv_point_mass(ci, cp, t) + self._inv_point_mass(cj, cp, t)
                    guard, guard_ramp = self._guards(dt, ti.max(self.lam_prev[ci], self.lam_prev[cj]),
                                                     ti.max(self.ramp_prev[ci], self.ramp_prev[cj]))
                    f, h, lam, ramp, om2, hit = self._contact(
                        delta, n, ri * rj / (ri + rj), inv_mn, inv_mt, vi - vj, vi_h - vj_h, self.hist[i, k],
                        y_eff, g_eff, beta, mu, dt, guard, guard_ramp, advance)
                    touching += 1
                    if hit:
                        guarded += 1
                    self.lam[ci] += lam
                    self.lam[cj] += lam
                    self.ramp[ci] += ramp
                    self.ramp[cj] += ramp
                    self.om2[ci] += om2
                    self.om2[cj] += om2
                    self.f_el[i] += f
                    self.f_el[j] -= f
                    self.t_el[i] += _cross(cp - self.pos[i], f)
                    self.t_el[j] -= _cross(cp - self.pos[j], f)
                    if ti.static(self._history and advance):
                        self.hist[i, k] = h
                elif ti.static(self._history and advance):
                    self.hist[i, k] = ti.Vector([0.0, 0.0])
            if ti.static(advance):
                self._count(touching, guarded)

    @ti.func
    def _count(self, touching, guarded):
        """Contact-steps and guarded contact-steps, in 64 bits (one atomic per element, not per contact)."""
        if touching > 0:
            self.counts[0] += ti.cast(touching, ti.i64)
            if guarded > 0:
                self.counts[1] += ti.cast(guarded, ti.i64)

    @ti.func
    def _wall_forces_body(self, advance: ti.template()):
        dt = self.dt[None]
        for i in range(self.m):
            touching, guarded = 0, 0
            ri = self.radius[i] + self.coat[i]
            for k in range(self.wall_count[i]):
                w = self.wall_nbr[i, k]
                d = self._wall_vector(w, self.pos[i])
                l2 = d.norm_sqr()
                if l2 < ri * ri and l2 > 0.0:
                    l = ti.sqrt(l2)
                    delta = ri - l
                    n = d * (1.0 / l)
                    c = self.cluster[i]
                    cp = self.pos[i] - (ri - 0.5 * delta) * n
                    vi, vi_h = self._velocity_at(c, cp)
                    # the wall: infinite radius and mass, R* = r (PHYSICS.md); m_n of the body alone
                    inv_mn = self._inv_point_mass(c, cp, n)
                    inv_mt = self._inv_point_mass(c, cp, _perp(n))
                    guard, guard_ramp = self._guards(dt, self.lam_prev[c], self.ramp_prev[c])
                    f, h, lam, ramp, om2, hit = self._contact(
                        delta, n, ri, inv_mn, inv_mt, vi, vi_h, self.wall_hist[i, w], self.wall_y[w],
                        self.wall_g[w], self.wall_beta[w], self.wall_mu[w], dt, guard, guard_ramp, advance)
                    touching += 1
                    if hit:
                        guarded += 1
                    self.lam[c] += lam
                    self.ramp[c] += ramp
                    self.om2[c] += om2
                    self.f_el[i] += f
                    self.t_el[i] += _cross(cp - self.pos[i], f)
                    if ti.static(self._history and advance):
                        self.wall_hist[i, w] = h
                elif ti.static(self._history and advance):
                    self.wall_hist[i, w] = ti.Vector([0.0, 0.0])
            if ti.static(advance):
                self._count(touching, guarded)

    @ti.func
    def _gather_body(self, kick):
        """Sum element forces into cluster force and torque, then v += dt/2 a (second half kick)."""
        dt = self.dt[None]
        g = self.gravity[None]
        for c in range(self.n):
            f = ti.Vector([0.0, 0.0])
            t = 0.0
            for e in range(self.start[c], self.end[c]):
                f += self.f_el[e]
                t += _cross(self.pos[e] - self.x[c], self.f_el[e]) + self.t_el[e]
                self.f_el[e] = ti.Vector([0.0, 0.0])
                self.t_el[e] = 0.0
            self.force[c] = f
            self.torque[c] = t
            self.lam_prev[c] = self.lam[c]
            self.ramp_prev[c] = self.ramp[c]
            ti.atomic_max(self.stab[0], self.lam[c] + self.ramp[c])
            ti.atomic_max(self.stab[1], self.om2[c])
            self.lam[c] = 0.0
            self.ramp[c] = 0.0
            self.om2[c] = 0.0
            self.acc[c] = f * self.inv_mass[c] + g
            self.alpha[c] = t * self.inv_inertia[c]
            if kick:
                self.v[c] += 0.5 * dt * self.acc[c]
                self.omega[c] += 0.5 * dt * self.alpha[c]

    @ti.kernel
    def _kinetic_energy(self):
        self.red[0] = 0.0
        self.red[1] = 0.0
        for c in range(self.n):
            self.red[0] += 0.5 * self.mass[c] * self.v[c].norm_sqr()
            self.red[1] += 0.5 * self.inertia[c] * self.omega[c] ** 2

    @ti.kernel
    def _max_overlap(self):
        """Largest overlap of the real radii relative to the smaller real radius (>= 0)."""
        self.red[2] = 0.0
        for i in range(self.m):
            for k in range(self.nbr_count[i]):
                j = self.nbr[i, k]
                ov = self.radius[i] + self.radius[j] - (self.pos[i] - self.pos[j]).norm()
                ti.atomic_max(self.red[2], ov / ti.min(self.radius[i], self.radius[j]))
            for w in range(self.n_walls):
                ov = self.radius[i] - self._wall_vector(w, self.pos[i]).norm()
                ti.atomic_max(self.red[2], ov / self.radius[i])

    @ti.kernel
    def _collect_contacts(self):
        """Touching pairs (contact radii) into pair_buf; walls as (i, -1 - w)."""
        self.pair_n[None] = 0
        for i in range(self.m):
            ri = self.radius[i] + self.coat[i]
            for k in range(self.nbr_count[i]):
                j = self.nbr[i, k]
                if ri + self.radius[j] + self.coat[j] > (self.pos[i] - self.pos[j]).norm():
                    slot = ti.atomic_add(self.pair_n[None], 1)
                    self.pair_buf[slot, 0] = i
                    self.pair_buf[slot, 1] = j
            for w in range(self.n_walls):
                if ri > self._wall_vector(w, self.pos[i]).norm():
                    slot = ti.atomic_add(self.pair_n[None], 1)
                    self.pair_buf[slot, 0] = i
                    self.pair_buf[slot, 1] = -1 - w

    @ti.func
    def _rebuild_body(self):
        self._grid_count_body()
        self._grid_scan_body()
        self._grid_scatter_body()
        self._build_lists_body()
        self.flags[1] = 0
        self.flags[2] += 1

    @ti.func
    def _forces_body(self, advance: ti.template()):
        self._pair_forces_body(advance)
        if ti.static(self.n_walls > 0):
            self._wall_forces_body(advance)

    # Parallel path: one kernel per stage, driven from Python (large beds).
    @ti.kernel
    def _place_elements(self):
        self._place_body()

    @ti.kernel
    def _kick_drift(self):
        self._kick_drift_body()

    @ti.kernel
    def _rebuild(self):
        self._rebuild_body()

    @ti.kernel
    def _forces(self, advance: ti.template()):
        self._forces_body(advance)

    @ti.kernel
    def _predict_as_current(self):
        """Priming evaluates the forces at t: the damping then sees the current velocities."""
        for c in range(self.n):
            self.v_pred[c] = self.v[c]
            self.w_pred[c] = self.omega[c]

    @ti.kernel
    def _gather(self, kick: ti.i32):
        self._gather_body(kick)

    # Serial path: a whole chunk of steps in one launch (small beds, where launch
    # overhead would dominate; also bit-reproducible).
    @ti.kernel
    def _steps_serial(self, n: ti.i32):
        ti.loop_config(serialize=True)
        for _ in range(n):
            self._kick_drift_body()
            if self.flags[1] != 0:
                self._rebuild_body()
            self._forces_body(True)
            self._gather_body(1)

    # ------------------------------------------------------------------ driving
    def _check_overflow(self) -> None:
        if self.flags[0] == 2:
            raise NeighbourOverflow(
                f"an element is within reach of more than {self.wall_slots} wall segments "
                "(World.WALL_SLOTS); use fewer, longer container.segments")
        if self.flags[0]:
            raise NeighbourOverflow(
                f"an element has more than {self.opts.max_neighbours} neighbours within its "
                "contact radius plus the skin; raise neighbour.max_per_element")

    @property
    def rebuilds(self) -> int:
        return int(self.flags[2])

    @property
    def contact_steps(self) -> int:
        """Contact-steps so far (touching element pairs and element-wall pairs, summed over steps)."""
        return int(self.counts[0])

    @property
    def guarded_contact_steps(self) -> int:
        """Contact-steps so far whose force the last-resort guard changed (should be ~0)."""
        return int(self.counts[1])

    def stability(self) -> tuple[float, float]:
        """Largest explicit-step demand of any cluster since the last call, then reset.

        Returns (max over clusters and steps of sum_k c_k/m_k, 1/s; of sum_k k_k/m_k, 1/s^2):
        the step resolves every dashpot while dt x the first stays well below 1 and
        every spring while dt x sqrt(the second) stays well below 2 (PHYSICS.md).
        """
        s = self.stab.to_numpy()
        self.stab.fill(0.0)
        return float(s[0]), float(s[1])

    def rebuild(self) -> None:
        """Rebuild the cell grid and the neighbour list (count, scan, scatter, list)."""
        self._rebuild()
        self._check_overflow()

    def prime(self) -> None:
        """Place elements, build the neighbour list and compute the accelerations at t."""
        self._place_elements()
        self.rebuild()
        self._predict_as_current()
        self._forces(False)
        self._gather(0)
        self._primed = True

    @property
    def serial(self) -> bool:
        return self.m <= self.opts.serial_below

    def step(self, n_steps: int = 1) -> None:
        """Advance n_steps of velocity Verlet, rebuilding the neighbour list when needed."""
        if not self._primed:
            self.prime()
        if self.serial:
            self._steps_serial(n_steps)
        else:
            for _ in range(n_steps):
                self._kick_drift()
                if self.flags[1]:
                    self._rebuild()
                self._forces(True)
                self._gather(1)
        self._check_overflow()
        self.steps_done += n_steps

    # ------------------------------------------------------------------ reductions
    def kinetic_energy(self) -> tuple[float, float]:
        """Translational and rotational kinetic energy, J."""
        self._kinetic_energy()
        r = self.red.to_numpy()
        return float(r[0]), float(r[1])

    def max_overlap_ratio(self) -> float:
        """max over contacts of (r_i + r_j - l) / min(r_i, r_j), real radii; walls (r - l)/r."""
        if not self._primed:
            self.prime()
        self._max_overlap()
        return float(self.red.to_numpy()[2])

    def contacts(self) -> np.ndarray:
        """(k, 2) touching pairs by contact radii: (i, j) elements, or (i, -1 - w) for wall w."""
        if not self._primed:
            self.prime()
        self._collect_contacts()
        k = int(self.pair_n[None])
        return self.pair_buf.to_numpy()[:k]

    def neighbour_pairs(self) -> set[tuple[int, int]]:
        """The neighbour list as a set of (i, j), i < j (for tests against brute force)."""
        cnt = self.nbr_count.to_numpy()
        nbr = self.nbr.to_numpy()
        return {(i, int(nbr[i, k])) for i in range(self.m) for k in range(cnt[i])}

    def wall_pairs(self) -> set[tuple[int, int]]:
        """The wall list as a set of (element, wall) (for tests against brute force)."""
        cnt = self.wall_count.to_numpy()
        nbr = self.wall_nbr.to_numpy()
        return {(i, int(nbr[i, k])) for i in range(self.m) for k in range(cnt[i])}

    def state(self) -> dict:
        """Cluster and element state as NumPy arrays (float64), SI units."""
        return {
            "cluster_position": self.x.to_numpy().astype(np.float64),
            "cluster_angle": self.theta.to_numpy().astype(np.float64),
            "cluster_velocity": self.v.to_numpy().astype(np.float64),
            "cluster_omega": self.omega.to_numpy().astype(np.float64),
            "element_position": self.pos.to_numpy().astype(np.float64),
            "element_coat": self.coat.to_numpy().astype(np.float64),
        }

    _CHECKPOINT_FIELDS = ("x", "theta", "v", "omega", "acc", "alpha", "v_pred", "w_pred", "coat", "dt", "gravity",
                          "lam_prev", "ramp_prev", "stab", "counts",
                          "pos_build", "nbr_count", "nbr", "hist", "wall_count", "wall_nbr", "wall_hist",
                          "flags")

    def checkpoint(self) -> dict:
        """Everything the integrator carries between steps (with the contact history), as arrays.

        Restoring it continues the run exactly (bit-identical on one thread).
        """
        if not self._primed:
            self.prime()
        return {f"world_{k}": getattr(self, k).to_numpy() for k in self._CHECKPOINT_FIELDS}

    def restore(self, data: dict) -> None:
        """Load a `checkpoint()`; the next step continues where it was taken.

        A checkpoint without the wall list (written before it existed) rebuilds the lists.
        """
        stale = False
        for k in self._CHECKPOINT_FIELDS:
            if f"world_{k}" in data:
                getattr(self, k).from_numpy(np.asarray(data[f"world_{k}"]))
            elif k in ("wall_count", "wall_nbr"):
                stale = True
            else:
                raise KeyError(f"world_{k}")
        if stale:
            self.flags[1] = 1
        self._place_elements()
        self._primed = True
