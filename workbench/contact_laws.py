"""The normal contact laws, one class each: everything a law means, in one place.

A law carries its parameters (from the preset's `material`, `container.material`
and `contact` sections), its damping calibration (beta from e), its step rule
(the contact time of dt = t_c / steps_per_contact) and static overlap, the name
of its kernel branch in fields/laws.py (EngineOptions.normal, chosen statically)
and its LAMMPS translation (the normal model of pair_style granular / fix
wall/gran granular). The engine's parameter slots are the same for every law:
two stiffnesses, beta and mu per contact kind (World.set_pair_params). Adding a
law is one class here and its line in NORMAL_LAWS (and its kernel branch).
Formulas: workbench.physics, PHYSICS.md (shared).
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

from . import physics


@dataclass(frozen=True)
class Law:
    """One contact law's numbers for one contact kind (grain-grain or grain-wall)."""
    y_eff: float          # effective Young's modulus Y*, Pa
    g_eff: float          # effective shear modulus G* (Mindlin), Pa
    beta: float           # damping parameter beta(e) (<= 0), calibrated for clipping where asked
    mu: float             # Coulomb friction coefficient, 1
    restitution: float    # the COR the law realises, 1
    stiffness: tuple      # the engine's two stiffness slots: hertz (Y*, G*), Pa; hooke (k_n, k_t), N/m
    rolling: float = 0.0  # rolling resistance coefficient mu_r (contact.rolling, model cdt; 0: none), 1

    @property
    def engine(self) -> tuple:
        """The engine's parameters of this contact kind: (stiffness, shear stiffness, beta, mu)."""
        return (*self.stiffness, self.beta, self.mu)


@dataclass(frozen=True)
class Laws:
    pair: Law             # grain-grain
    wall: Law             # grain-wall (every wall segment)
    model: "NormalLaw"    # the law they are of


class NormalLaw(ABC):
    """What every normal law answers (the base: none of its own)."""
    name = ""
    kernel = ""       # EngineOptions.normal: the law's branch in fields/laws.py ContactLaw.force

    def __init__(self, contact):
        self.contact = contact

    def check(self, p, fail) -> None:
        """`fail(key, value, allowed)` for a contact key of preset `p` this law does not read or lacks
        (what a protocol needs of the law, its own checks ask: overlap_per_radius)."""

    @abstractmethod
    def beta(self, e: float, clip: bool) -> float:
        """The damping parameter that makes the law realise the COR e (clip: the force clipped at 0)."""

    @abstractmethod
    def stiffness(self, y_eff: float, g_eff: float, pair_y_eff: float, young_scale: float) -> tuple:
        """The engine's two stiffness slots of a contact of moduli (Y*, G*); pair_y_eff: the
        grains' own Y*; young_scale: the stage's Young's modulus / material.young."""

    @abstractmethod
    def contact_time(self, law: Law, m_eff: float, r_eff: float, v: float) -> float:
        """The contact time of two bodies of m*, R* meeting at v under `law`, s."""

    def rule_contact_time(self, laws: Laws, m_point: float, r_contact: float, v: float) -> float:
        """The step rule's t_c: the bed's shortest contact, of two of its lightest contact points
        (m* = m_point / 2) through its smallest contact radius (R* = r_contact / 2) at v, s."""
        return self.contact_time(laws.pair, 0.5 * m_point, 0.5 * r_contact, v)

    def uses_rayleigh(self) -> bool:
        """Whether the step rule also bounds dt by rayleigh_fraction x the Rayleigh time."""
        return True

    @abstractmethod
    def static_overlap(self, law: Law, force, r_eff):
        """The overlap under a static normal load `force` (N) at R* (m), m."""

    def overlap_per_radius(self, material, depth: float, g: float, young: float, dim: int = 2) -> float | None:
        """delta / r between like grains under the column load of a bed of depth D (ICA paper
        Eq. (6)-(7), corrected; 3-D, `dim` 3: its Love-Weber form, physics.column_overlap_3d) at
        Young's modulus `young`, the ICA coats' one ratio; None where delta / r depends on r (no
        one ratio sizes the coats)."""
        return None

    def tsuji_alpha(self, beta: float) -> float:
        """LAMMPS's `damping tsuji` prefactor alpha (F_d = -alpha sqrt(m* k_n) v_n) that is this
        law's dashpot."""

    def lammps_modulus(self, law: Law, wall: bool, poisson: float, young: float) -> float:
        """The stiffness number LAMMPS's normal model takes (young: the stage's grain modulus, Pa)."""

    def lammps_normal(self, modulus: str, damping: str, poisson: str) -> str:
        """The normal model's words of pair_coeff / fix wall/gran granular, from the numbers'
        texts (`damping`: the tsuji coefficient, a number or a LAMMPS variable)."""

    def lammps_mass_stiffness(self, law: Law, m_eff: float, r_eff: float, delta: float) -> float:
        """m* k_n, LAMMPS's k_n at overlap delta: what its tsuji dashpot alpha sqrt(m* k_n) takes, kg N/m."""

    def lammps_tangential(self, law: Law) -> tuple[str, float]:
        """(LAMMPS's tangential model with history, its stiffness number) of the law's history spring."""

    def lammps_header(self) -> str:
        """in.packing.lammps's comment lines on the contact laws (each starts "# ", ends with a newline)."""

    def lammps_comment(self, tangential: str) -> str:
        """The deck's comment line on the contact law (starts "# Contact: ", ends with a newline)."""



class Hertz(NormalLaw):
    """Hertz: F_n = 4/3 Y* sqrt(R*) delta^(3/2) - eta delta^p v_n, p = 1/4 (tsuji) or 1/2
    (kuwabara_kono); Mindlin k_t = 8 G* sqrt(R* delta) (ICA paper Eq. (4); Tsuji et al. 1992)."""
    name = "hertz"
    kernel = "hertz"
    lammps_wall_label = "E_wall"     # the deck's name of the wall's modulus number
    tsuji_alpha_text = "sqrt(5)|beta(e)|"   # tsuji_alpha, as the scripts' comments write it

    def check(self, p, fail) -> None:
        if self.contact.stiffness is not None:
            fail("contact.stiffness", self.contact.stiffness,
                 "only with contact.normal: hooke (hertz's stiffness is Young's modulus, material.young)")

    def beta(self, e: float, clip: bool) -> float:
        return physics.contact_beta(e, clip)

    def stiffness(self, y_eff, g_eff, pair_y_eff, young_scale) -> tuple:
        return (y_eff, g_eff)

    def contact_time(self, law, m_eff, r_eff, v) -> float:
        return physics.hertz_contact_time(m_eff, r_eff, law.y_eff, max(v, 1e-6))

    def static_overlap(self, law, force, r_eff):
        return physics.hertz_static_overlap(force, r_eff, law.y_eff)

    def overlap_per_radius(self, material, depth, g, young, dim=2) -> float | None:
        if dim == 3:
            return physics.column_overlap_3d(1.0, material.density, depth, g, young, material.poisson)
        return physics.column_overlap(1.0, material.density, depth, g, young, material.poisson)  # 1 m: delta / r

    def tsuji_alpha(self, beta: float) -> float:
        return math.sqrt(5.0) * abs(beta)

    def lammps_modulus(self, law, wall, poisson, young) -> float:
        # fix wall/gran hertz/material takes E/(2(1-nu)) as Y*, pairs E/(2(1-nu^2)) (workbench.exports.lammps)
        return 2.0 * (1.0 - poisson) * law.y_eff if wall else young

    def lammps_normal(self, modulus, damping, poisson) -> str:
        return f"hertz/material {modulus} {damping} {poisson}"

    def lammps_mass_stiffness(self, law, m_eff, r_eff, delta) -> float:
        return m_eff * 4.0 / 3.0 * law.y_eff * math.sqrt(r_eff * delta)

    def lammps_tangential(self, law) -> tuple[str, float]:
        return "mindlin", 8.0 * law.g_eff          # LAMMPS's k_t = kt a

    def lammps_header(self) -> str:
        return ("# Contact laws: the run's own (workbench.laws): Hertz, Tsuji damping with the COR asked for\n"
                "#   (LAMMPS's tsuji coefficient c = P^-1(sqrt(5)|beta(e)|)), walls with their real stiffness\n"
                "#   (E_wall = 2(1-nu) Y*) and explicit Mindlin stiffnesses k_t = 8 G* a.\n")

    def lammps_comment(self, tangential: str) -> str:
        return ("# Contact: Hertz (Y* = Y/(2(1-nu^2))), Tsuji damping with the COR asked for, "
                + ("Mindlin tangential spring k_t = 8 G* a capped at mu F_n (as the workbench's "
                   "mindlin).\n" if tangential == "mindlin" else _COULOMB_COMMENT))



class Hooke(NormalLaw):
    """The linear spring-dashpot (Cundall & Strack, Geotechnique 1979; LAMMPS `hooke`):
    F_n = k_n delta - c_n v_n, c_n = -2 beta sqrt(k_n m*) (exact COR e, workbench.physics);
    a history spring k_t = k_n x 4 G* / Y* (Mindlin's ratio of tangential to normal stiffness,
    2 (1 - nu) / (2 - nu) for like materials) with the dashpot -2 beta sqrt(k_t m_t).

    k_n = contact.stiffness (N/m) between two grains; a stage that sets Young's modulus
    (ICA's softened stages) scales it by Y / material.young; a wall contact by
    Y*_wall / Y*_grains (walls of the grains' material: the same k_n)."""
    name = "hooke"
    kernel = "hooke"
    lammps_wall_label = "k_n,wall"
    tsuji_alpha_text = "2|beta(e)|"

    def check(self, p, fail) -> None:
        if self.contact.stiffness is None:
            fail("contact.stiffness", None, "contact.normal: hooke needs the normal stiffness k_n, N/m")
        if self.contact.damping != "tsuji":
            fail("contact.damping", self.contact.damping,
                 "only with contact.normal: hertz (hooke's dashpot is linear, c_n from the restitution)")

    def beta(self, e: float, clip: bool) -> float:
        return physics.hooke_beta(e, clip)

    def stiffness(self, y_eff, g_eff, pair_y_eff, young_scale) -> tuple:
        k_n = self.contact.stiffness * young_scale * y_eff / pair_y_eff
        return (k_n, k_n * 4.0 * g_eff / y_eff)

    def contact_time(self, law, m_eff, r_eff, v) -> float:
        k_n = law.stiffness[0]
        if self.contact.clip_tensile:
            return physics.hooke_clipped_contact_time(k_n, m_eff, law.beta)
        return physics.hooke_contact_time(k_n, m_eff, law.beta)

    def rule_contact_time(self, laws, m_point, r_contact, v) -> float:
        # independent of R* and v: a wall of its own stiffness (m* = m_point) may be the shorter
        return min(self.contact_time(laws.pair, 0.5 * m_point, 0.5 * r_contact, v),
                   self.contact_time(laws.wall, m_point, r_contact, v))

    def uses_rayleigh(self) -> bool:
        return False     # k_n is not Young's modulus: the Rayleigh wave time of the grains says nothing of it

    def static_overlap(self, law, force, r_eff):
        return physics.hooke_static_overlap(force, law.stiffness[0])

    def tsuji_alpha(self, beta: float) -> float:
        return 2.0 * abs(beta)      # LAMMPS tsuji with hooke: alpha sqrt(m* k_n) = c_n

    def lammps_modulus(self, law, wall, poisson, young) -> float:
        return law.stiffness[0]

    def lammps_normal(self, modulus, damping, poisson) -> str:
        return f"hooke {modulus} {damping}"

    def lammps_mass_stiffness(self, law, m_eff, r_eff, delta) -> float:
        return m_eff * law.stiffness[0]

    def lammps_tangential(self, law) -> tuple[str, float]:
        return "linear_history", law.stiffness[1]   # a constant k_t, N/m

    def lammps_header(self) -> str:
        return ("# Contact laws: the run's own (workbench.laws): the linear spring-dashpot `hooke k_n`, Tsuji\n"
                "#   damping alpha sqrt(m* k_n) with alpha = 2|beta(e)| (the exact COR asked for; LAMMPS's\n"
                "#   coefficient c = P^-1(alpha)), a linear_history tangential spring k_t = k_n 4 G*/Y*.\n")

    def lammps_comment(self, tangential: str) -> str:
        return ("# Contact: linear spring-dashpot (hooke k_n), Tsuji damping alpha = 2|beta(e)|: "
                "c_n = alpha sqrt(m* k_n), the exact COR asked for, "
                + ("a linear_history tangential spring k_t capped at mu F_n (as the workbench's "
                   "mindlin for hooke).\n" if tangential == "mindlin" else _COULOMB_COMMENT))



_COULOMB_COMMENT = ("Coulomb friction mu F_n: LAMMPS linear_nohistory, a viscous ramp up to mu F_n "
                    "standing in\n#   for the workbench's regularised coulomb (x_gamma,t matched at "
                    "the bed's bottom contact): an approximation.\n")

NORMAL_LAWS = {"hertz": Hertz, "hooke": Hooke}

# Rolling resistance (contact.rolling.model): off, or cdt, the constant directional torque
# M = -mu_r R* F_n w_t / |w_t| on the relative rolling angular velocity w_t (Ai, Chen, Rotter &
# Ooi, Powder Technol. 206 (2011) 269, model type A; LIGGGHTS rolling_friction cdt), ramped to 0
# below the rolling speed R* |w_t| = contact.slip_velocity (fields/laws.py ContactLaw.rolling).
# Type A keeps no history (the elastic-plastic spring-dashpot, type C, needs a rolling
# displacement per contact beside the tangential one); its ramp holds a sphere on a slope below
# atan(mu_r) but for a creep of (1 + z) v_reg tan th / mu_r.
ROLLING_MODELS = ("off", "cdt")


LAMMPS_EXPORTS = ("lammps", "lammps-deck")   # output.exports that write LAMMPS's contact laws


def check_rolling(rolling, fail, exports=()) -> None:
    """`fail(key, value, allowed)` for contact.rolling keys that contradict its model, and for a
    LAMMPS export of a run with rolling resistance (LAMMPS's granular styles have no constant
    directional torque: their `rolling sds` is a spring, Ai et al.'s type C)."""
    if rolling.model != "off" and any(e in LAMMPS_EXPORTS for e in exports):
        fail("output.exports", list(exports), f"{' and '.join(LAMMPS_EXPORTS)} cannot translate "
             f"contact.rolling.model {rolling.model} (LAMMPS has no constant directional rolling torque)")
    if rolling.model == "off":
        for name in ("friction", "wall_friction"):
            value = getattr(rolling, name)
            if value not in (None, 0.0):
                fail(f"contact.rolling.{name}", value, "only with contact.rolling.model: cdt (rolling resistance is off)")
    elif not rolling.friction > 0.0 and not (rolling.wall_friction or 0.0) > 0.0:
        fail("contact.rolling.friction", rolling.friction,
             "model cdt needs a coefficient mu_r > 0 (friction, or wall_friction for the walls alone)")


def rolling_coefficients(contact) -> tuple[float, float]:
    """(grain-grain, grain-wall) mu_r of the preset's contact section (0, 0 with rolling off)."""
    r = contact.rolling
    if r.model == "off":
        return 0.0, 0.0
    return r.friction, r.friction if r.wall_friction is None else r.wall_friction


def normal_law(contact) -> NormalLaw:
    """The law of the preset's `contact` section (contact.normal)."""
    return NORMAL_LAWS[contact.normal](contact)


def contact_laws(material, wall_material, contact, young: float, restitution: float) -> Laws:
    """The pair and wall laws for grains of Young's modulus `young` (Pa) and restitution `restitution`.

    material, wall_material, contact: the preset's `material`, `container.material`
    and `contact` sections. Each unset wall value follows the grains' (at this
    stage's Y and e, so a softened stage softens the walls too unless the walls
    have their own modulus). beta = the law's beta(e, clip) (PHYSICS.md "Contact damping").
    """
    model = normal_law(contact)
    roll_pair, roll_wall = rolling_coefficients(contact)
    nu, clip = material.poisson, contact.clip_tensile
    scale = young / material.young
    y, g = physics.effective_young(young, nu, young, nu), physics.effective_shear(young, nu, young, nu)
    pair = Law(y, g, model.beta(restitution, clip), material.friction, restitution, model.stiffness(y, g, y, scale),
               roll_pair)
    wy = wall_material.young if wall_material.young is not None else young
    wn = wall_material.poisson if wall_material.poisson is not None else nu
    we = wall_material.restitution if wall_material.restitution is not None else restitution
    wmu = wall_material.friction if wall_material.friction is not None else material.friction
    y_w, g_w = physics.effective_young(young, nu, wy, wn), physics.effective_shear(young, nu, wy, wn)
    wall = Law(y_w, g_w, model.beta(we, clip), wmu, we, model.stiffness(y_w, g_w, y, scale), roll_wall)
    return Laws(pair, wall, model)
