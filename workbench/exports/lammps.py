"""LAMMPS: the ``lammps`` export (the packing, to run on) and what the deck shares with it.

``lammps``: ``packing.data`` for ``read_data``, ``packing.rigid`` (the exact mass,
centre and inertia of every multi-element grain, for ``fix rigid/small ...
infile``) and ``in.packing.lammps``, an input script that runs the packing on with
the run's own contact laws (workbench.laws, translated by :func:`lammps_laws`:
the calibrated tsuji coefficient and the real wall stiffness, as the deck does).
Checked against LAMMPS 29 Sep 2021 (Debian's ``lmp``); every LAMMPS fact relied
on is stated where it is used:

 - pair granular `damping tsuji` does not take the restitution e: it takes a number c
   and uses alpha = P(c) (Tsuji's polynomial, TSUJI_POLYNOMIAL) in
   F_d = -alpha sqrt(m* k_n) v_n with k_n = 4/3 Y* sqrt(R* delta).  The workbench's
   tsuji law (exact COR e, unclipped) is alpha = sqrt(5) |beta(e)|, so we pass
   c = P^-1(sqrt(5) |beta(e)|): e = 0.2 gives c = 0.0704 (c = 0.2 would realise 0.343),
   e = 0.02 gives c = -0.0867 (P is monotone on [-1, 1] and LAMMPS accepts c < 0; no
   c >= 0 reaches a COR below 0.114).  Head-on disks realise 0.2000 and 0.0200.
 - fix wall/gran applies that polynomial in its init(), i.e. again at EVERY `run`: a
   wall fix that lives through two runs realises e = 0.51 on the second when asked
   0.2.  Scripts therefore create the wall fixes anew before every run.
 - fix wall/gran hertz/material takes E/(2(1-nu)) as Y*, pairs take E/(2(1-nu^2)): the
   wall gets E_wall = 2 (1-nu) Y*_wall (like materials: E/(1+nu)).  Its Mindlin `NULL`
   stiffness is not 8 G* (a compliance, 4(2-nu)(1+nu)/E, is used), so every Mindlin
   stiffness is given explicitly: k_t = 8 G* a.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from workbench import physics
from workbench.contact_laws import NormalLaw, normal_law
from workbench.laws import contact_laws, rule_time_step
from workbench.preset import Contact

from .final import ExportError, is_3d
from .rigid3d import centre_images, whole_elements
from .text import lines, num

LAMMPS_VERSION = "29 Sep 2021 - Update 2"
TYPE_SINGLE, TYPE_RIGID = 1, 2            # LAMMPS atom types (see _data_file)
# Material of in.packing.lammps when the run has no config.resolved.yaml: the paper's
# glass (Y, e) with a typical glass Poisson ratio and friction.
PLACEHOLDER_MATERIAL = {"young": 6.5e10, "poisson": 0.25, "restitution": 0.2, "friction": 0.5}


# --------------------------------------------------------------------------- contact laws

TSUJI_POLYNOMIAL = (1.2728, -4.2783, 11.087, -22.348, 27.467, -18.022, 4.8218)


def tsuji_polynomial(c: float) -> float:
    """LAMMPS's damping prefactor alpha for a `damping tsuji` coefficient c (pair granular)."""
    return sum(k * c**i for i, k in enumerate(TSUJI_POLYNOMIAL))


def lammps_tsuji_coefficient(alpha: float) -> float:
    """The c in [-1, 1] with tsuji_polynomial(c) = alpha (bisection; P falls monotonically).

    alpha <= P(1) (about 3e-4: no damping) gives 1.  Raises ExportError above P(-1).
    """
    lo, hi = -1.0, 1.0
    if alpha <= tsuji_polynomial(hi):
        return hi
    if alpha > tsuji_polynomial(lo):
        raise ExportError(f"damping prefactor {alpha:.4g} is beyond LAMMPS's tsuji "
                          f"polynomial on [-1, 1] (at most {tsuji_polynomial(lo):.4g})")
    return physics.solve_monotone(tsuji_polynomial, alpha, lo, hi, 100)


def lammps_damping_coefficient(restitution: float, clip_tensile: bool = False, contact=None) -> float:
    """The `damping tsuji` coefficient that makes LAMMPS 29 Sep 2021 realise ``restitution``.

    The workbench's damping is alpha = the law's tsuji_alpha(beta) with beta = its beta(e, clip)
    (workbench.contact_laws: hertz sqrt(5) |beta|, hooke 2 |beta|; clip: calibrated for a
    force clipped at 0, LAMMPS's `limit_damping`); contact: the preset's section (None: hertz).
    """
    model = normal_law(contact if contact is not None else Contact())
    return lammps_tsuji_coefficient(model.tsuji_alpha(model.beta(restitution, clip_tensile)))


@dataclass(frozen=True)
class LammpsLaw:
    """One contact law in LAMMPS's terms (a pair_coeff or a fix wall/gran), with Tsuji damping."""
    modulus: float        # the normal model's stiffness: hertz/material's E, Pa (a wall: 2 (1-nu) Y*); hooke's k_n, N/m
    poisson: float        # nu given to hertz/material
    restitution: float    # the COR asked for (realised), 1
    damping: float | str  # the `damping tsuji` coefficient that realises it (or a LAMMPS variable)
    kt: float             # the history spring: Mindlin 8 G*, Pa (k_t = kt a); hooke's linear_history k_t, N/m
    xt: float             # tangential damping / normal damping prefactor
    mu: float             # friction coefficient
    model: NormalLaw      # the workbench's law it translates (workbench.contact_laws)
    history: str          # LAMMPS's tangential model of the history spring: mindlin or linear_history

    def args(self, tangential: str, clip: bool) -> str:
        """The law's arguments of pair_coeff / fix wall/gran (`damping` may be a variable: "${e}")."""
        law = (f"tangential {self.history} {num(self.kt)} {num(self.xt)} {num(self.mu)}"
               if tangential == "mindlin" else
               f"tangential linear_nohistory {num(self.xt)} {num(self.mu)}")
        damping = self.damping if isinstance(self.damping, str) else num(self.damping)
        return (f"{self.model.lammps_normal(num(self.modulus), damping, num(self.poisson))} "
                f"{law} damping tsuji" + (" limit_damping" if clip else ""))


def lammps_laws(p, topology, depth: float, young: float,
                restitution: float) -> tuple[LammpsLaw, LammpsLaw]:
    """(grain-grain, grain-wall) laws of one stage in LAMMPS's terms, from workbench.laws.

    p: the run's preset; topology: cluster_mass, cluster_inertia, element_radius (the
    bed's means set the tangential damping ratio and the coulomb stand-in); depth: the
    bed's depth, m (the coulomb stand-in's reference load).
    """
    laws = contact_laws(p.material, p.container.material, p.contact, young, restitution)
    if laws.pair.rolling or laws.wall.rolling:   # (LAMMPS's `rolling sds` is a spring, Ai et al.'s type C)
        raise ExportError(f"contact.rolling.model = {p.contact.rolling.model}: LAMMPS's granular styles have no "
                          "constant directional rolling torque (theirs is `rolling sds`); the deck is refused")
    model = laws.model
    mass, inertia = float(np.mean(topology.cluster_mass)), float(np.mean(topology.cluster_inertia))
    r = float(np.mean(topology.element_radius))
    out = []
    for law, wall in ((laws.pair, False), (laws.wall, True)):
        alpha = model.tsuji_alpha(law.beta)
        m_eff, r_eff = (mass, r) if wall else (0.5 * mass, 0.5 * r)
        m_t = 1.0 / ((1 if wall else 2) * (1.0 / mass + r * r / inertia))
        # the engine's tangential dashpot is sqrt(k_t m_t) against the normal one's sqrt(S_n m_n)
        # (contact-point masses; a disk's m_n is its m*; k_t / S_n = 4 G* / Y* for either law):
        # LAMMPS scales its normal one by xt
        xt = (math.sqrt(4.0 * law.g_eff / law.y_eff * m_t / m_eff) if p.contact.tangential == "mindlin" else
              _coulomb_xt(p, model, law, r, depth, alpha, m_eff, r_eff))
        history, kt = model.lammps_tangential(law)
        out.append(LammpsLaw(model.lammps_modulus(law, wall, p.material.poisson, young), p.material.poisson,
                             law.restitution, lammps_tsuji_coefficient(alpha), kt, xt, law.mu, model, history))
    return out[0], out[1]


def stage_time_step(p, topology, young: float, v_max: float, coat=0.0, restitution: float | None = None) -> float:
    """The engine's rule time step (workbench.laws.rule_time_step) x timestep.factor, or timestep.dt, s.

    The engine also keeps dt within the dashpots' measured stability limit, which a
    fixed-step LAMMPS script cannot follow. restitution: the stage's (None: material.restitution).
    """
    if restitution is None:
        restitution = p.material.restitution
    if p.timestep.dt is not None:
        return p.timestep.dt
    laws = contact_laws(p.material, p.container.material, p.contact, young, restitution)
    return p.timestep.factor * rule_time_step(p.timestep, p.material, topology, young, v_max, coat, laws)["dt"]


def _coulomb_xt(p, model, law, radius: float, depth: float, alpha: float, m_eff: float,
                r_eff: float) -> float:
    """x_gamma,t of LAMMPS's `linear_nohistory` standing in for the workbench's `coulomb`.

    The workbench ramps |F_t| = mu F_n min(1, v_t / v_reg) (slope mu F_n / v_reg, resolved
    by its step); LAMMPS gives min(mu F_n, x_t eta_n v_t).  x_t is set so that both
    slopes agree at the bed's bottom contact (the column load of the ICA paper's Eq. (7)
    on an element of mean ``radius``; R*, m* of that contact, the law's static overlap):
    an approximation, the two regularisations of Coulomb's law differ.
    """
    if law.mu <= 0.0:
        return 0.0
    force = physics.column_force(radius, p.material.density, depth, gravity_magnitude(p))
    delta = model.static_overlap(law, force, r_eff)
    eta_n = alpha * math.sqrt(model.lammps_mass_stiffness(law, m_eff, r_eff, delta))
    slope = law.mu * force / p.contact.slip_velocity
    return slope / eta_n if eta_n > 0 else 0.0



# --------------------------------------------------------------------------- data files

def rigid_mask(final: dict) -> np.ndarray:
    """(n,) True for grains of more than one element: LAMMPS holds those by fix rigid/small.

    LAMMPS 29 Sep 2021 refuses single-particle rigid bodies ("One or more rigid bodies
    are a single particle"), so one-element grains are integrated as free spheres.
    """
    return (final["cluster_end"] - final["cluster_start"]) > 1


def atom_density(final: dict) -> np.ndarray:
    """(m,) the density column of packing.data, kg/m^3.

    LAMMPS read_data (atom_style sphere) sets mass = density * 4/3 pi r^3 also when
    ``dimension 2`` (checked in LAMMPS 29 Sep 2021 and its current source), so each
    grain's elements get the density that makes their masses sum to the grain's mass:
    density = m_grain / sum(4/3 pi r_i^3).  A disk's atom thus has its grain's mass
    under either mass model.
    """
    volume = 4.0 / 3.0 * math.pi * final["element_radius"] ** 3
    grain_volume = np.bincount(final["element_cluster"], weights=volume,
                               minlength=final["cluster_mass"].size)
    return (final["cluster_mass"] / grain_volume)[final["element_cluster"]]


def lammps_box(final: dict) -> np.ndarray:
    """(3, 2) box bounds [[xlo, xhi], [ylo, yhi], [zlo, zhi]], m.

    The container [0, width] x [0, height] and every element, widened by the largest
    element radius r_max so that nothing sits on the edge; z spans [-r_max, r_max]
    (a 2-D LAMMPS box must be periodic in z and contain z = 0). A periodic x spans the
    period [0, L] exactly.
    """
    pos, r = final["element_position"], final["element_radius"]
    margin = float(r.max())
    lo = np.minimum(0.0, (pos - r[:, None]).min(axis=0)) - margin
    hi = np.maximum(final["container"], (pos + r[:, None]).max(axis=0)) + margin
    period = float(final.get("period", 0.0))
    if period:   # a periodic x: the box is the period (read_data maps the elements beyond it back in)
        lo[0], hi[0] = 0.0, period
    return np.array([[lo[0], hi[0]], [lo[1], hi[1]], [-margin, margin]])


def boundary_line(period: float) -> str:
    """The boundary command: x periodic where the container is (`period` > 0, m), else fixed; y
    fixed below and shrink-wrapped above (the open top follows the grains); z periodic (2-D)."""
    if period:
        return "boundary        p fm p          # x periodic (container.periodic); open top\n"
    return "boundary        f fm p          # open top: the upper y bound follows the grains\n"


def _data_header(final: dict, run_dir: Path) -> str:
    """The title line and the comment block of packing.data: how to read it, what it holds."""
    m, n = final["element_radius"].size, final["cluster_mass"].size
    coat = float(final["element_coat"].max())
    return (
        f"LAMMPS data file: packing of {run_dir.name}, t = {num(final['t'])} s, "
        f"{n} grains, {m} elements (packing workbench)\n"
        "# SI units, 2-D (dimension 2, every z = 0).  Read it as in.packing.lammps does:\n"
        "#   atom_style sphere / atom_modify map array / fix mol all property/atom mol ghost yes\n"
        "#   read_data packing.data fix mol NULL Molecules\n"
        "# One atom per element; diameter = 2 x the element's real radius"
        + (f" (imaginary coats, up to {num(coat)} m, left out)" if coat > 0 else "") + ".\n"
        f"# Type {TYPE_SINGLE}: one-element grains (disks), free spheres.\n"
        f"# Type {TYPE_RIGID}: elements of multi-element grains (ellipses), one rigid body per "
        "molecule (packing.rigid).\n"
        "# Molecule ID = grain index + 1, unique per grain, disks included.\n"
        "# Density column: LAMMPS read_data sets mass = density * 4/3 pi r^3 even in 2-D, so "
        "it is\n"
        "#   m_grain / sum(4/3 pi r_i^3) over the grain's elements, not the material density "
        f"({num(final['density'])} kg/m^3):\n"
        "#   a disk atom has its grain's mass and a grain's elements sum to its mass "
        f"(mass model {final['mass_model']!r}).\n"
        "# Velocities: each element's velocity; angular velocity (0, 0, omega of its grain).\n")


def atoms_sections(state: dict) -> str:
    """Counts, box, Atoms (sphere: diameter = 2 x real radius, grain-mass density) and Velocities.

    A periodic x writes each grain's elements in one piece about its centre (rigid3d.whole_elements:
    an element wrapped into the period on its own, its ellipse torn across the seam, comes back
    beside the others, past the box's side; the engine's own, x_c + R d, bit for bit as stored):
    fix rigid/small builds a body from its atoms' unwrapped coordinates (x + image L), and
    read_data maps an atom beyond a periodic side into the box and counts the period in its image
    flag (LAMMPS 29 Sep 2021).
    """
    m = state["element_radius"].size
    owner = state["element_cluster"]
    zeros = np.zeros(m)
    return sphere_atoms(state, lammps_box(state), np.column_stack([whole_elements(state), zeros]),
                        np.column_stack([state["element_velocity"], zeros]),
                        np.column_stack([zeros, zeros, state["cluster_omega"][owner]]))


def sphere_atoms(state: dict, box: np.ndarray, position: np.ndarray, velocity: np.ndarray,
                 omega: np.ndarray) -> str:
    """The counts, box (3, 2), Atoms (atom_style sphere: id type diameter density x y z) and
    Velocities (id vx vy vz wx wy wz) of one atom per element, in either dimension.

    position, velocity, omega: (m, 3) per element, m, m/s, rad/s; the type is TYPE_RIGID for
    the elements of multi-element grains (rigid_mask), TYPE_SINGLE otherwise; the density
    column is atom_density's (each grain's atoms sum to its mass).
    """
    m = state["element_radius"].size
    types = np.where(rigid_mask(state)[state["element_cluster"]], TYPE_RIGID, TYPE_SINGLE)
    ids = np.arange(1, m + 1)
    return (f"\n{m} atoms\n2 atom types\n\n"
            + "".join(f"{num(lo)} {num(hi)} {axis}lo {axis}hi\n" for (lo, hi), axis in zip(box, "xyz"))
            + "\nAtoms # sphere\n\n"
            + lines([ids, types, 2.0 * state["element_radius"], atom_density(state), *position.T])
            + "\nVelocities\n\n"
            + lines([ids, *velocity.T, *omega.T]))


def _data_file(final: dict, run_dir: Path) -> str:
    """packing.data: one atom per element, atom_style sphere plus a Molecules section."""
    ids = np.arange(1, final["element_radius"].size + 1)
    return (_data_header(final, run_dir) + atoms_sections(final)
            + "\nMolecules\n\n" + lines([ids, final["element_cluster"] + 1]))


def planar_inertia(final: dict, rigid: np.ndarray) -> np.ndarray:
    """(r, 4) inertia tensor parts [ixx, iyy, izz, ixy] of the rigid grains, kg m^2.

    izz is the grain's own moment of inertia.  Only izz enters a 2-D run; the in-plane
    moments split it as a planar ellipse does (perpendicular-axis theorem, I about the
    major axis : I about the minor axis = b^2 : a^2), major axis along the grain's
    angle, so z stays the largest principal axis and the body axes follow the grain.
    ixy is the tensor component (-sum m x y), as LAMMPS expects.
    """
    izz = final["cluster_inertia"][rigid]
    a, b = final["cluster_semi_axes"][rigid].T
    i_major, i_minor = izz * b**2 / (a**2 + b**2), izz * a**2 / (a**2 + b**2)
    c, s = np.cos(final["cluster_angle"][rigid]), np.sin(final["cluster_angle"][rigid])
    ixx = i_major * c**2 + i_minor * s**2
    iyy = i_major * s**2 + i_minor * c**2
    ixy = (i_major - i_minor) * s * c
    return np.column_stack([ixx, iyy, izz, ixy])


def rigid_file(final: dict, run_dir: Path) -> str:
    """packing.rigid: the ``infile`` of fix rigid/small for every multi-element grain.

    The elements of a grain overlap, so the mass and inertia LAMMPS would sum from them
    are wrong; this file gives the grain's own (from final.npz): mass, mass centre,
    inertia, centre velocity and angular momentum L_z = I omega. A periodic x puts each
    centre in the box [0, L) with the image flag that takes it back to the grain's
    (rigid3d.centre_images: xcm + ixcm L = x_c, the frame of its atoms in packing.data;
    a centre in the period bit for bit, image 0).
    """
    rigid = rigid_mask(final)
    count = int(np.count_nonzero(rigid))
    zeros = np.zeros(count)
    centre, image = centre_images(final)
    izz = final["cluster_inertia"][rigid]
    ixx, iyy, _, ixy = planar_inertia(final, rigid).T
    return rigid_infile(
        f"the packing of {run_dir.name}",
        "# izz is the grain's moment of inertia; ixx, iyy, ixy split it as a planar "
        "ellipse does and do not enter 2-D runs.\n",
        final, rigid, np.column_stack([centre[rigid], zeros]),
        np.column_stack([ixx, iyy, izz, ixy, zeros, zeros]),
        np.column_stack([final["cluster_velocity"][rigid], zeros]),
        np.column_stack([zeros, zeros, izz * final["cluster_omega"][rigid]]),
        np.column_stack([image[rigid], np.zeros(count, np.int64)]))


def rigid_infile(title: str, note: str, final: dict, rigid: np.ndarray, centre: np.ndarray,
                 inertia: np.ndarray, velocity: np.ndarray, angmom: np.ndarray,
                 image: np.ndarray | None = None) -> str:
    """The text of a fix rigid/small ``infile``: one line per rigid grain (``rigid``, a mask).

    ID = molecule ID (grain + 1); centre (r, 3), m; inertia (r, 6) the tensor's components
    ixx iyy izz ixy ixz iyz about the centre in the box frame (ixy = -sum m x y), kg m^2;
    velocity (r, 3), m/s; angmom (r, 3) the angular momentum about the centre, kg m^2/s;
    image (r, 3) the centre's image flags ixcm iycm izcm (LAMMPS places the body at centre +
    image x box length), 0 without it. ``note``: comment lines on how the columns were made.
    """
    ids = np.flatnonzero(rigid) + 1
    count = ids.size
    image = np.zeros((count, 3), np.int64) if image is None else np.asarray(image, np.int64).reshape(count, 3)
    return (f"# fix rigid/small infile for {title}: {count} rigid grains.\n"
            "# ID = molecule ID.  Columns: ID masstotal xcm ycm zcm ixx iyy izz ixy ixz iyz "
            "vxcm vycm vzcm lx ly lz ixcm iycm izcm\n"
            + note + f"{count}\n"
            + lines([ids, final["cluster_mass"][rigid], *centre.T, *inertia.T, *velocity.T, *angmom.T,
                     *image.T]))


def _box_sides(final: dict) -> tuple[np.ndarray, dict[str, bool]]:
    """Which wall segments lie on a side of the open-top box, and which sides have one.

    Returns a (k,) mask of segments on the lines x = 0 ("left"), x = width ("right") or
    y = 0 ("floor"), and for each of those sides whether some segment lies on it.
    """
    walls = final["walls"]
    width = final["container"][0]
    tol = 1e-12 * float(np.max(final["container"]))
    on = {"left": np.all(np.abs(walls[:, :, 0]) <= tol, axis=1),
          "right": np.all(np.abs(walls[:, :, 0] - width) <= tol, axis=1),
          "floor": np.all(np.abs(walls[:, :, 1]) <= tol, axis=1)}
    return on["left"] | on["right"] | on["floor"], {side: bool(np.any(m)) for side, m in on.items()}


def comm_line(reach: float | None) -> str:
    """comm_modify: velocities to the ghosts and, where there are rigid grains, a ghost cutoff of
    `reach` (m: a whole grain, 2 a plus the skin and any coat), or fix rigid/small stops with
    "Rigid body extent > ghost cutoff"."""
    if reach is None:
        return "comm_modify     vel yes\n"
    return f"comm_modify     vel yes cutoff {num(reach)}   # ghosts cover a whole rigid grain\n"


def system_section(final: dict) -> str:
    """Reading packing.data: 2-D, SI, spheres with molecule IDs, open top.

    Where there are rigid grains, the ghost cutoff covers a whole grain (2 a plus the
    neighbour skin): fix rigid/small stops with "Rigid body extent > ghost cutoff" once a
    grain is longer than the largest element diameter plus the skin (3000 ellipses of
    7.5 x 2.5 mm did).
    """
    rigid = rigid_mask(final)
    reach = None
    if np.any(rigid):
        reach = 2.0 * float(np.max(final["cluster_semi_axes"][rigid, 0])) + float(final["element_radius"].min())
    return ("units           si\n"
            "dimension       2\n"
            "atom_style      sphere\n"
            "atom_modify     map array       # fix rigid/small needs an atom map\n"
            + boundary_line(float(final.get("period", 0.0)))
            + comm_line(reach) +
            "fix             mol all property/atom mol ghost yes\n"
            "read_data       packing.data fix mol NULL Molecules\n")


def motion_section(final: dict, gravity: tuple) -> str:
    """Gravity (m/s^2, (gx, gy) in 2-D, (gx, gy, gz) in 3-D), and the integrators: free spheres
    for one-element grains, rigid bodies for the others.

    A disk's inertia follows the run's mass model: 2/5 m r^2 (``spheres``, fix
    nve/sphere) or m r^2 / 2 (``lamina``, fix nve/sphere disc); a sphere's is 2/5 m r^2.
    Rigid grains take gravity through fix rigid/small's ``gravity`` keyword, which applies
    each body's weight at its mass centre whatever its elements' masses.
    """
    rigid = rigid_mask(final)
    g = math.hypot(*gravity)
    lamina = final.get("mass_model") == "lamina"
    text = (f"group           single type {TYPE_SINGLE}\n"
            f"group           rigid type {TYPE_RIGID}\n")
    if g > 0:
        text += (f"fix             weight single gravity {num(g)} vector "
                 + " ".join([num(v) for v in gravity] + ["0"] * (3 - len(gravity))) + "\n")
    if np.any(~rigid):
        text += ("fix             move_single single "
                 + ("nve/sphere disc   # disk inertia m r^2/2 (lamina)\n" if lamina
                    else "nve/sphere   # " + ("disk inertia 2/5 m r^2 (spheres)\n" if len(gravity) == 2
                                              else "sphere inertia 2/5 m r^2\n"))
                 + "compute         ke_single single ke\n"
                 "compute         erot_single single erotate/sphere\n")
    if np.any(rigid):
        text += ("# Multi-element grains: exact mass and inertia from packing.rigid.  LAMMPS 29 Sep 2021 "
                 "leaves gravity out of\n# a body's first half-step (its velocity lags g dt/2).\n"
                 "fix             move_rigid rigid rigid/small molecule infile packing.rigid"
                 + (" gravity weight\n" if g > 0 else "\n")
                 + "compute         ke_rigid all ke/rigid move_rigid\n"
                 "compute         erot_rigid all erotate/rigid move_rigid\n")
    return text


# --------------------------------------------------------------------------- in.packing.lammps

def run_preset(run_dir: Path):
    """The run's resolved preset (config.resolved.yaml), or None where the run has none.

    ExportError naming the file when it is there but not a valid preset.
    """
    from workbench import preset as presets
    from workbench.errors import PresetError
    path = run_dir / "config.resolved.yaml"
    if not path.is_file():
        return None
    try:
        return presets.load(path)
    except PresetError as exc:
        raise ExportError(f"{path}: not a valid resolved preset: {exc}") from None


def placeholder_preset():
    """The preset of a run without config.resolved.yaml: defaults, PLACEHOLDER_MATERIAL."""
    from workbench import preset as presets
    return presets.Preset(material=presets.Material(**PLACEHOLDER_MATERIAL))


def final_topology(final: dict) -> SimpleNamespace:
    """The masses, radii and offsets of final.npz, in the names of fields.options.Topology."""
    return SimpleNamespace(**{k: final[k] for k in ("cluster_mass", "cluster_inertia", "element_radius",
                                                    "element_offset", "element_cluster")})


def settings_section(final: dict, run_dir: Path, p, source: str, pair: LammpsLaw, dt: float, v_max: float) -> str:
    """The script's header and its variables: what the laws below were made from."""
    return (
        f"# LAMMPS input: run on the packing of {run_dir.name} (t = {num(final['t'])} s), "
        "exported by the packing workbench.\n"
        f"# Checked with LAMMPS {LAMMPS_VERSION}:  lmp -in in.packing.lammps [-var nsteps N]\n"
        f"# Material: {source}.\n"
        + pair.model.lammps_header()
        + "\n"
        f"variable E       equal {num(p.material.young)}   # Young's modulus, Pa\n"
        f"variable nu      equal {num(p.material.poisson)}   # Poisson ratio\n"
        f"variable e       equal {num(p.material.restitution)}   # restitution asked for; "
        f"realised by damping tsuji {num(pair.damping)}\n"
        f"variable mu      equal {num(p.material.friction)}   # Coulomb friction coefficient\n"
        f"variable dt      equal {num(dt)}   # the workbench's rule: "
        + (f"min(0.2 x Rayleigh time, Hertz contact time / 50) at {v_max:.3g} m/s, s\n"
           if pair.model.uses_rayleigh() else "the contact time / timestep.steps_per_contact, s\n")
        + "variable nsteps  index 1000\n")


def contacts_section(final: dict, p, pair: LammpsLaw, wall: LammpsLaw) -> str:
    """Grain-grain and grain-wall laws; walls on the box sides (x = 0, x = width, y = 0) as planes.

    Any other segment (hopper, slope) is only noted.
    """
    tangential, clip = p.contact.tangential, p.contact.clip_tensile
    fix = f"wall/gran granular {wall.args(tangential, clip)}"
    on_box, sides = _box_sides(final)
    text = pair_section(final, pair, tangential, clip)
    if sides["left"] or sides["right"]:
        lo = "0" if sides["left"] else "NULL"
        hi = num(final["container"][0]) if sides["right"] else "NULL"
        text += f"fix             side_walls all {fix} xplane {lo} {hi}\n"
    if sides["floor"]:
        text += f"fix             floor all {fix} yplane 0 NULL\n"
    extra = int(np.count_nonzero(~on_box))
    if extra:
        text += (f"# {extra} wall segments of the run off the box sides are not represented.\n")
    return text


def pair_section(final: dict, pair: LammpsLaw, tangential: str, clip: bool) -> str:
    """pair_style and pair_coeff of the grain-grain law, the exclusion of a grain's own elements
    and the neighbour list (skin: the smallest element radius)."""
    return ("pair_style      granular\n"
            f"pair_coeff      * * {pair.args(tangential, clip)}\n"
            # delay 0: LAMMPS 29 Sep 2021 defaults to delay 10, which in a pour rebuilt too late
            # (787 "dangerous builds" of 1138 on bench/lammps_compare.py's 27 000-disk pour)
            "neigh_modify    exclude molecule/intra all delay 0 every 1 check yes   # elements of one "
            "grain never interact; rebuild as soon as a grain moved half the skin\n"
            f"neighbor        {num(float(final['element_radius'].min()))} bin\n")


def run_section(final: dict) -> str:
    """Plane constraint (2-D packings), time step, energies on the
    thermo line (J), and the run."""
    rigid = rigid_mask(final)
    energies = ((" c_ke_single c_erot_single" if np.any(~rigid) else "")
                + (" c_ke_rigid c_erot_rigid" if np.any(rigid) else ""))
    return (("" if is_3d(final) else "fix             plane all enforce2d\n")
            + "timestep        ${dt}\n"
            f"thermo_style    custom step time atoms{energies}\n"
            "thermo          100\n"
            "run             ${nsteps}\n")


@dataclass(frozen=True)
class RunLaws:
    """What an in.packing.lammps runs with: the preset, where it came from, both laws, dt and v_max."""
    preset: object        # the run's resolved preset, or placeholder_preset()
    source: str           # said in the script's header
    pair: LammpsLaw
    wall: LammpsLaw
    dt: float             # s
    v_max: float          # the speed the dt rule was taken at, m/s


def gravity_magnitude(p) -> float:
    """|g| of the preset, m/s^2: [gx, gy] (2-D) or [gx, gy, gz] (3-D)."""
    g = p.gravity
    return float(np.hypot(*g)) if len(g) == 2 else float(np.linalg.norm(np.asarray(g, dtype=np.float64)))


def run_laws(run_dir: Path, topology, depth: float, speed: float) -> RunLaws:
    """The run's preset (or the placeholders), its laws (lammps_laws) and time step (stage_time_step)
    for a bed of ``topology`` (fields.options names) and ``depth`` (m) whose fastest element moves at
    ``speed`` (m/s): v_max is timestep.v_max, else speed + sqrt(2 g depth)."""
    p = run_preset(run_dir)
    source = "config.resolved.yaml of the run"
    if p is None:
        p, source = placeholder_preset(), "placeholders (no config.resolved.yaml in the run): edit them"
    g = gravity_magnitude(p)
    v_max = p.timestep.v_max or (speed + math.sqrt(2.0 * g * max(depth, 0.0)))
    pair, wall = lammps_laws(p, topology, depth, p.material.young, p.material.restitution)
    return RunLaws(p, source, pair, wall, stage_time_step(p, topology, p.material.young, v_max), v_max)


def _input(final: dict, run_dir: Path) -> str:
    """in.packing.lammps: reads the packing and runs it on (``-var nsteps N``, default 1000)."""
    top = float(np.max(final["element_position"][:, 1] + final["element_radius"]))
    law = run_laws(run_dir, final_topology(final), top, float(np.max(np.hypot(*final["element_velocity"].T))))
    p = law.preset
    return "\n".join([settings_section(final, run_dir, p, law.source, law.pair, law.dt, law.v_max),
                      system_section(final), contacts_section(final, p, law.pair, law.wall),
                      motion_section(final, tuple(p.gravity)), run_section(final)])


def files(final: dict, run_dir: Path) -> list[tuple[str, str]]:
    """packing.data, packing.rigid (only when some grain has several elements), the input."""
    out = [("packing.data", _data_file(final, run_dir))]
    if np.any(rigid_mask(final)):
        out.append(("packing.rigid", rigid_file(final, run_dir)))
    out.append(("in.packing.lammps", _input(final, run_dir)))
    return out
