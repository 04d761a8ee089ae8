"""Closed-form contact mechanics: effective moduli, damping, time step and the imaginary coat.

Pure NumPy/math, no Taichi: the engine reads the scalars computed here, the
protocols call them when they change stiffness or radii, and the tests use
them as oracles. References: PHYSICS.md (shared), the ICA paper (Wang, Huang &
Xuan, Powders 2023, 2, 205-215), Tsuji et al. (Powder Technol. 1992),
LIGGGHTS `model hertz`, Johnson, *Contact Mechanics* (1985).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np


# --- moduli -----------------------------------------------------------------

def shear_modulus(young: float, poisson: float) -> float:
    """G = Y / (2 (1 + nu)), Pa."""
    return young / (2.0 * (1.0 + poisson))


def effective_young(y1: float, nu1: float, y2: float, nu2: float) -> float:
    """Y* = [(1 - nu1^2)/Y1 + (1 - nu2^2)/Y2]^-1; like materials: Y / (2 (1 - nu^2)), Pa."""
    return 1.0 / ((1.0 - nu1 ** 2) / y1 + (1.0 - nu2 ** 2) / y2)


def effective_shear(y1: float, nu1: float, y2: float, nu2: float) -> float:
    """G* = [(2 - nu1)/G1 + (2 - nu2)/G2]^-1; like materials: G / (2 (2 - nu)) (Mindlin), Pa."""
    g1, g2 = shear_modulus(y1, nu1), shear_modulus(y2, nu2)
    return 1.0 / ((2.0 - nu1) / g1 + (2.0 - nu2) / g2)


def beta_of_restitution(e: float) -> float:
    """beta = ln e / sqrt(ln^2 e + pi^2) (<= 0); the paper's kappa (Section 3)."""
    if e >= 1.0:
        return 0.0
    le = math.log(e)
    return le / math.sqrt(le * le + math.pi ** 2)


# --- the clipped (non-tensile) Hertz-Tsuji collision ---------------------------
#
# In units m* = 1, k_h = 4/3 Y* sqrt(R*) = 1, v0 = 1 the Tsuji-damped Hertz
# collision is  x'' = -(x^1.5 + sqrt(5)|beta| x^0.25 x')  (eta = 2 sqrt(5/6)|beta|
# sqrt(2 Y* sqrt(R*) m*) = sqrt(5)|beta| in these units), independent of Y, R, m
# and v: the realised restitution is a function of beta alone. Unclipped it is
# exactly e(beta); with the force clipped at zero it is higher (PHYSICS.md).

ELASTIC_CONTACT_TIME_UNITS = 2.8683 * (16.0 / 9.0) ** 0.2  # t_c with m* = k_h = v0 = 1


def _clipped_rhs(x: float, v: float, c: float) -> float:
    f = x ** 1.5 + c * x ** 0.25 * v if x > 0.0 else 0.0
    return -max(f, 0.0)


@lru_cache(maxsize=256)
def clipped_restitution(beta: float, n_steps: int = 2000) -> float:
    """Realised COR of a Hertz-Tsuji collision whose normal force is clipped at 0.

    Integrates the dimensionless collision with RK4 in the clock s = sqrt(t)
    near contact onset (smooth start) and stops when the force first vanishes
    during restitution (afterwards the bodies separate at constant speed).
    """
    c = math.sqrt(5.0) * abs(beta)
    dt = ELASTIC_CONTACT_TIME_UNITS / n_steps

    def acc(xx, vv):
        return _clipped_rhs(xx, vv, c)

    # x ~ t for small t: take the first step analytically to avoid x^0.25 at 0.
    x, v = dt, 1.0 - c * (dt ** 1.25) / 1.25
    for _ in range(n_steps * 4):  # a clipped contact lasts less than 2.3 elastic ones
        k1x, k1v = v, acc(x, v)
        k2x, k2v = v + 0.5 * dt * k1v, acc(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
        k3x, k3v = v + 0.5 * dt * k2v, acc(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
        k4x, k4v = v + dt * k3v, acc(x + dt * k3x, v + dt * k3v)
        x += dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v += dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if v < 0.0 and (x <= 0.0 or x ** 1.5 + c * x ** 0.25 * v <= 0.0):
            return -v
    return -v


def solve_monotone(f, target: float, lo: float, hi: float, iterations: int) -> float:
    """x in [lo, hi] with f(x) = target for f monotone on the interval (either way), by bisection."""
    increasing = f(hi) > f(lo)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if (f(mid) > target) == increasing:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


CLIPPED_COR_FLOOR = 0.145  # realised COR of a clipped collision as beta -> -1 (PHYSICS.md)


@lru_cache(maxsize=256)
def calibrated_beta_clipped(e_target: float) -> float:
    """beta that makes a clipped Hertz-Tsuji collision rebound with COR e_target.

    Bisection on the monotone map beta -> clipped_restitution(beta). Raises
    ValueError below the floor (about 0.145) that no clipped damping reaches.
    """
    if e_target >= 1.0:
        return 0.0
    lo, hi = -0.999, 0.0          # COR(lo) ~ floor, COR(hi) = 1
    if clipped_restitution(lo) > e_target:
        raise ValueError(
            f"restitution {e_target} is below {clipped_restitution(lo):.3f}, the lowest a "
            "clipped (non-tensile) Hertz contact can realise; set contact.clip_tensile: false")
    return solve_monotone(clipped_restitution, e_target, lo, hi, 40)


def contact_beta(e: float, clip_tensile: bool) -> float:
    """The damping parameter beta the engine uses so that the realised COR equals e."""
    return calibrated_beta_clipped(e) if clip_tensile else beta_of_restitution(e)


# --- elastic Hertz collision (PHYSICS.md) ------------------------------------------

def hertz_contact_time(m_eff: float, r_eff: float, y_eff: float, v: float) -> float:
    """Elastic Hertz contact duration t_c = 2.8683 (m*^2 / (R* Y*^2 v))^(1/5), s."""
    return 2.8683 * (m_eff ** 2 / (r_eff * y_eff ** 2 * v)) ** 0.2


def hertz_max_overlap(m_eff: float, r_eff: float, y_eff: float, v: float) -> float:
    """Elastic Hertz peak overlap (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5), m."""
    return (15.0 * m_eff * v ** 2 / (16.0 * y_eff * math.sqrt(r_eff))) ** 0.4


def hertz_static_overlap(force: float, r_eff: float, y_eff: float) -> float:
    """Overlap under a static normal load: F = 4/3 Y* sqrt(R*) delta^(3/2) inverted, m (arrays too)."""
    delta = (3.0 * force / (4.0 * y_eff * np.sqrt(r_eff))) ** (2.0 / 3.0)
    return float(delta) if np.ndim(delta) == 0 else delta


# --- the linear spring-dashpot (Cundall & Strack, Geotechnique 1979; LAMMPS `hooke`) -----
#
# F_n = k_n delta - c_n v_n.  With zeta = c_n / (2 sqrt(k_n m*)) = -beta and
# omega_0 = sqrt(k_n / m*), omega_d = omega_0 sqrt(1 - zeta^2), the collision is the
# damped oscillator delta(t) = v0 / omega_d exp(-zeta omega_0 t) sin(omega_d t):
# unclipped it ends at t_c = pi / omega_d with e = exp(-pi zeta / sqrt(1 - zeta^2))
# (so zeta = -ln e / sqrt(pi^2 + ln^2 e) = -beta_of_restitution(e)); clipped at F_n = 0
# it ends earlier, where k_n delta = c_n v_n (Schwager & Poeschel, Granular Matter 2008).

def hooke_damping(k_n: float, m_eff: float, beta: float) -> float:
    """c_n = -2 beta sqrt(k_n m*) = 2 sqrt(k_n m*) (-ln e) / sqrt(pi^2 + ln^2 e) for beta(e), kg/s."""
    return -2.0 * beta * math.sqrt(k_n * m_eff)


def hooke_contact_time(k_n: float, m_eff: float, beta: float) -> float:
    """t_c = pi / sqrt(k_n / m* - (c_n / 2 m*)^2) = pi / (omega_0 sqrt(1 - beta^2)), s (unclipped)."""
    return math.pi / math.sqrt(k_n / m_eff * (1.0 - beta * beta))


def hooke_restitution(beta: float) -> float:
    """The COR of the unclipped linear spring-dashpot: exp(-pi zeta / sqrt(1 - zeta^2)), zeta = -beta."""
    return math.exp(math.pi * beta / math.sqrt(1.0 - beta * beta))


def _hooke_clipped(zeta: float) -> tuple[float, float]:
    """(COR, duration x omega_0) of the linear collision whose force is clipped at 0 (zeta < 1).

    In units omega_0 = v0 = 1: k delta + c v = exp(-zeta t) [(1 - 2 zeta^2) sin(w t) / w
    + 2 zeta cos(w t)] = A sin(w t + phi), phi = atan2(2 zeta w, 1 - 2 zeta^2), vanishes
    first at w t* = pi - phi; the bodies leave at v(t*).
    """
    w = math.sqrt(1.0 - zeta * zeta)
    t = (math.pi - math.atan2(2.0 * zeta * w, 1.0 - 2.0 * zeta * zeta)) / w
    v = math.exp(-zeta * t) * (math.cos(w * t) - zeta * math.sin(w * t) / w)
    return -v, t


def hooke_clipped_restitution(beta: float) -> float:
    """Realised COR of a linear spring-dashpot collision with the force clipped at 0 (closed form)."""
    return _hooke_clipped(-beta)[0]


def hooke_clipped_contact_time(k_n: float, m_eff: float, beta: float) -> float:
    """Duration of the clipped linear collision (until k_n delta = c_n v_n), s."""
    return _hooke_clipped(-beta)[1] / math.sqrt(k_n / m_eff)


# the clipped COR falls with zeta to exp(-2) at critical damping (zeta = 1: delta = t exp(-t),
# the force (2 - t) exp(-t) vanishes at t = 2 with v = -exp(-2))
HOOKE_CLIPPED_COR_FLOOR = math.exp(-2.0)


@lru_cache(maxsize=256)
def hooke_beta(e: float, clip_tensile: bool) -> float:
    """beta (= -zeta) that makes the linear spring-dashpot realise the COR e, exactly.

    Unclipped: beta_of_restitution(e). Clipped: bisection of the closed-form clipped
    COR on its falling branch; ValueError below HOOKE_CLIPPED_COR_FLOOR.
    """
    if e >= 1.0:
        return 0.0
    if not clip_tensile:
        return beta_of_restitution(e)
    if e < HOOKE_CLIPPED_COR_FLOOR:
        raise ValueError(
            f"restitution {e} is below {HOOKE_CLIPPED_COR_FLOOR:.3f}, the lowest a clipped (non-tensile) "
            "linear spring-dashpot can realise; set contact.clip_tensile: false")
    return -solve_monotone(lambda z: _hooke_clipped(z)[0], e, 0.0, 1.0 - 1e-12, 60)


def hooke_static_overlap(force, k_n: float):
    """Overlap under a static normal load: delta = F / k_n, m (arrays too)."""
    return force / k_n


# --- time step ---------------------------------------------------------------------

def rayleigh_time(r_min: float, density: float, young: float, poisson: float) -> float:
    """dt_R = pi r_min sqrt(rho / G) / (0.1631 nu + 0.8766), s.

    The ICA paper (Section 4) prints 0.8677 + 0.163 nu, a typo (PHYSICS.md).
    """
    g = shear_modulus(young, poisson)
    return math.pi * r_min * math.sqrt(density / g) / (0.1631 * poisson + 0.8766)


def contact_point_mass(mass: np.ndarray, inertia: np.ndarray, element_offset: np.ndarray,
                       element_cluster: np.ndarray) -> np.ndarray:
    """Each cluster's lightest contact point: min over its surface of 1 / (1/m + (r x n)^2 / I), kg.

    A contact on element e with normal n sits at r = o_e - r_e n from the mass
    centre, so r x n = o_e x n, largest (|o_e|) for n normal to the offset: an
    ellipse's tip element touched on its side (about m / 4.5 for the paper's
    grain). A disk's is its mass. PHYSICS.md "Clumps respond with the contact
    point's mass". In 3-D (inertia (n, 3), the principal moments) the bound takes the
    smallest moment: about the axis of least inertia a moment arm lightens the point most.
    """
    reach2 = np.zeros(len(mass))
    np.maximum.at(reach2, element_cluster, np.einsum("ij,ij->i", element_offset, element_offset))
    inertia = np.asarray(inertia)
    least = inertia if inertia.ndim == 1 else np.min(inertia, axis=1)
    return 1.0 / (1.0 / np.asarray(mass) + reach2 / least)


def lengths(v) -> np.ndarray:
    """|v| of each row of v ((k, 2) or (k, 3)): np.hypot for 2-vectors (the 2-D code's own
    arithmetic, to the last bit), the Euclidean norm otherwise."""
    v = np.asarray(v, dtype=np.float64)
    return np.hypot(v[..., 0], v[..., 1]) if v.shape[-1] == 2 else np.linalg.norm(v, axis=-1)


def length(v) -> float:
    """|v| of one vector (lengths)."""
    return float(lengths(np.asarray(v, dtype=np.float64)))


def stable_time_step(r_min: float, m_point_min: float, density: float, young: float,
                     poisson: float, v_max: float, rayleigh_fraction: float = 0.2,
                     steps_per_contact: float = 50.0, r_contact: float | None = None) -> dict:
    """dt = min(rayleigh_fraction x dt_R, t_c,el(r_min, v_max) / steps_per_contact) (SPEC.md "Time step";
    the preset's timestep.rayleigh_fraction and steps_per_contact, 0.2 and 50 by default).

    The collision time is that of the two lightest contact points of the bed
    meeting head-on at v_max through the smallest contact radii (R* = r_min / 2,
    m* = m_point_min / 2, see `contact_point_mass`), the shortest contact the
    bed can produce: tip against tip for ellipses (r_contact, when coats enlarge
    the contact radii, else r_min). Returns dt and both limits, s.
    The dashpots summed over a body's contacts are resolved separately, from the
    measured state (workbench.run.Controls.stabilise).
    """
    y_eff = effective_young(young, poisson, young, poisson)
    t_r = rayleigh_time(r_min, density, young, poisson)
    r_c = r_min if r_contact is None else r_contact
    t_c = hertz_contact_time(0.5 * m_point_min, 0.5 * r_c, y_eff, max(v_max, 1e-6))
    dt = min(rayleigh_fraction * t_r, t_c / steps_per_contact)
    return {"dt": dt, "rayleigh_time": t_r, "contact_time": t_c,
            "limit": "rayleigh" if rayleigh_fraction * t_r <= t_c / steps_per_contact else "contact"}


# --- the imaginary coat (ICA paper Eq. (6)-(7), corrected) -------------------------

def column_force(radius: float, density: float, depth: float, g: float, c: float = 2.0 / 3.0) -> float:
    """ICA paper Eq. (7): |F_n| = C pi r^2 rho D g, C = 2/3 for a 1-D column, N."""
    return c * math.pi * radius ** 2 * density * depth * g


def column_overlap(radius: float, density: float, depth: float, g: float,
                   young: float, poisson: float, c: float = 2.0 / 3.0) -> float:
    """ICA paper Eq. (6) corrected: delta = (3F / (4 Y*))^(2/3) (r/2)^(-1/3), m.

    Hertz between two like spheres of radius r (R* = r/2) under the column load
    of Eq. (7) with coefficient c (the paper's 2/3 for a 1-D column). The
    paper's printed exponent of (r/2) is a typo; delta / r is independent of r.
    """
    y_eff = effective_young(young, poisson, young, poisson)
    return hertz_static_overlap(column_force(radius, density, depth, g, c), 0.5 * radius, y_eff)


def coat_thickness(radii: np.ndarray, coat_factor: float, density: float, depth: float,
                   g: float, young: float, poisson: float) -> np.ndarray:
    """d_c = coat_factor x delta_max(r) for every element radius (paper: 3x), m.

    delta_max is linear in r, so elements of one ellipse carry coats of
    different thickness, as the paper's Section 5 says.
    """
    ratio = column_overlap(1.0, density, depth, g, young, poisson)  # delta / r
    return coat_factor * ratio * np.asarray(radii, dtype=np.float64)


# --- the imaginary coat in 3-D: the column's load from the bed's stress ---------------
#
# Under its own weight (no wall friction) the bed's vertical stress at depth H is
# sigma_zz = phi rho g H. The Love-Weber stress of monodisperse spheres, sigma_ij =
# (1/V) sum_c f_i l_j with l = 2 r n (Christoffersen, Mehrabadi & Nemat-Nasser, J. Appl.
# Mech. 48 (1981) 339), with Z equally loaded contacts a grain and V = N (4/3 pi r^3) / phi,
# gives sigma_zz = phi Z <n_z^2> F 3 / (4 pi r^2): phi cancels, and
#
#     F = 4 pi r^2 rho g H / (3 Z <n_z^2>),  i.e. Eq. (7)'s C = 4 / (3 Z <n_z^2>).
#
# The paper's C = 2/3 is Z <n_z^2> = 2: its 1-D column (two vertical contacts a grain),
# and also an isotropic fabric (<n_z^2> = 1/3) at Z = 6, the isostatic coordination of
# frictionless spheres. An fcc stack on its (111) layers: 6 inter-layer contacts at
# n_z^2 = 2/3, C = 1/3; bcc on (001): 8 at 1/3, C = 1/2 (tests/test_coat3d.py).

ISOSTATIC_COORDINATION_3D = 6.0   # 2 d contacts a frictionless sphere (d = 3): the ICA's dense bed
ISOTROPIC_NZ2 = 1.0 / 3.0         # <n_z^2> of contact normals uniform on the sphere


def column_coefficient_3d(coordination: float = ISOSTATIC_COORDINATION_3D, nz2: float = ISOTROPIC_NZ2) -> float:
    """Eq. (7)'s C for a 3-D bed: 4 / (3 Z <n_z^2>), Z the load-carrying contacts a grain, equally
    loaded, <n_z^2> the mean squared vertical component of their normals (defaults: 2/3)."""
    if not (coordination > 0 and math.isfinite(coordination)):
        raise ValueError(f"coordination = {coordination!r}: must be a positive number of contacts a grain")
    if not 0.0 < nz2 <= 1.0:
        raise ValueError(f"nz2 = {nz2!r}: the mean squared vertical component of the normals must be in (0, 1]")
    return 4.0 / (3.0 * coordination * nz2)


def column_overlap_3d(radius: float, density: float, depth: float, g: float, young: float, poisson: float,
                      coordination: float = ISOSTATIC_COORDINATION_3D, nz2: float = ISOTROPIC_NZ2,
                      wall: bool = False, wall_young: float | None = None,
                      wall_poisson: float | None = None) -> float:
    """Hertz overlap of a sphere's contact at depth `depth` in a 3-D bed under its own weight, m.

    F = C pi r^2 rho g D with C = column_coefficient_3d (the bed's solid fraction cancels),
    inverted as delta = (3F / (4 Y* sqrt(R*)))^(2/3): a like grain, R* = r/2, so
    delta / r = (sqrt(2) pi rho g D / (Z <n_z^2> Y*))^(2/3); at a wall (R* = r; Y* with the
    wall's material, default the grains') 2^(-1/3) of that at equal Y*.
    """
    y_eff = effective_young(young, poisson, young if wall_young is None else wall_young,
                            poisson if wall_poisson is None else wall_poisson) if wall else \
        effective_young(young, poisson, young, poisson)
    force = column_force(radius, density, depth, g, column_coefficient_3d(coordination, nz2))
    return hertz_static_overlap(force, radius if wall else 0.5 * radius, y_eff)


def coat_thickness_3d(radii: np.ndarray, coat_factor: float, density: float, depth: float, g: float,
                      young: float, poisson: float, coordination: float = ISOSTATIC_COORDINATION_3D,
                      nz2: float = ISOTROPIC_NZ2) -> np.ndarray:
    """d_c = coat_factor x delta_max(r) of every element radius in a 3-D bed of depth `depth`, m.

    delta_max is the grain-grain contact's at the bottom (R* = r/2 overlaps 2^(1/3) more than
    a like wall's R* = r under the same load), linear in r as in 2-D.
    """
    ratio = column_overlap_3d(1.0, density, depth, g, young, poisson, coordination, nz2)   # delta / r
    return coat_factor * ratio * np.asarray(radii, dtype=np.float64)


def rotation_matrices(q) -> np.ndarray:
    """(n, 3, 3) rotation matrices (body -> world) of unit quaternions q (n, 4) (w, x, y, z), the
    matrix of fields/rotation3d.quat_to_matrix."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1)], axis=1)
