"""One model of the contact laws and the time step, for the engine and for every exporter.

A pure function of the preset's material, wall material and contact options
and of a stage's Young's modulus and restitution gives the pair law and the
wall law (:func:`contact_laws`); another gives the rule's time step for a bed
(:func:`rule_time_step`). The run (workbench.controls) sets the engine from
them, and the LAMMPS writers (workbench.exports.lammps) translate the very
same numbers, so they cannot disagree with the engine or with each other.
Formulas: PHYSICS.md (shared), workbench.physics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import physics


@dataclass(frozen=True)
class Law:
    """One Hertz-Mindlin contact law, as the engine takes it (fields/laws.py)."""
    y_eff: float          # effective Young's modulus Y*, Pa
    g_eff: float          # effective shear modulus G* (Mindlin), Pa
    beta: float           # damping parameter beta(e) (<= 0), calibrated for clipping where asked
    mu: float             # Coulomb friction coefficient, 1
    restitution: float    # the COR the law realises, 1


@dataclass(frozen=True)
class Laws:
    pair: Law             # grain-grain
    wall: Law             # grain-wall (every wall segment)


def contact_laws(material, wall_material, contact, young: float, restitution: float) -> Laws:
    """The pair and wall laws for grains of Young's modulus `young` (Pa) and restitution `restitution`.

    material, wall_material, contact: the preset's `material`, `container.material`
    and `contact` sections. Each unset wall value follows the grains' (at this
    stage's Y and e, so a softened stage softens the walls too unless the walls
    have their own modulus). beta = contact_beta(e, clip) (PHYSICS.md "Contact damping").
    """
    nu, clip = material.poisson, contact.clip_tensile
    pair = Law(physics.effective_young(young, nu, young, nu), physics.effective_shear(young, nu, young, nu),
               physics.contact_beta(restitution, clip), material.friction, restitution)
    wy = wall_material.young if wall_material.young is not None else young
    wn = wall_material.poisson if wall_material.poisson is not None else nu
    we = wall_material.restitution if wall_material.restitution is not None else restitution
    wmu = wall_material.friction if wall_material.friction is not None else material.friction
    wall = Law(physics.effective_young(young, nu, wy, wn), physics.effective_shear(young, nu, wy, wn),
               physics.contact_beta(we, clip), wmu, we)
    return Laws(pair, wall)


def lightest_contact_point(topology) -> float:
    """The bed's lightest contact-point mass (physics.contact_point_mass), kg."""
    return float(np.min(physics.contact_point_mass(topology.cluster_mass, topology.cluster_inertia,
                                                   topology.element_offset, topology.element_cluster)))


def free_fall_speed(bed, g: float, gravity_factor: float = 1.0) -> float:
    """The fastest initial speed plus free fall from the highest grain under gravity_factor x g, m/s."""
    if bed.n_clusters == 0:
        return 0.0
    top = float(np.max(bed.position[:, 1] + bed.cluster_semi_axes[:, 0]))
    v0 = float(np.max(np.hypot(bed.velocity[:, 0], bed.velocity[:, 1])))
    return v0 + math.sqrt(2.0 * g * gravity_factor * max(top, 0.0))


def rule_time_step(timestep, material, topology, young: float, v_max: float,
                   coat: np.ndarray | float = 0.0) -> dict:
    """The rule dt = min(rayleigh_fraction x dt_R, t_c(v_max) / steps_per_contact) (SPEC.md "Time step").

    timestep, material: the preset's sections. t_c is the elastic Hertz contact of
    the two lightest contact points of the bed through the smallest contact radii
    (element radius + `coat`, m). Returns physics.stable_time_step's dict with
    v_max added; the user's timestep.dt and timestep.factor are applied by the
    caller (the engine also keeps dt within the measured stability limit).
    """
    radius = topology.element_radius
    info = physics.stable_time_step(float(np.min(radius)), lightest_contact_point(topology), material.density,
                                    young, material.poisson, v_max, timestep.rayleigh_fraction,
                                    timestep.steps_per_contact,
                                    r_contact=float(np.min(radius + coat)))
    info["v_max"] = v_max
    return info
