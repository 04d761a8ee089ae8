"""One model of the contact laws and the time step, for the engine and for every exporter.

A pure function of the preset's material, wall material and contact options
and of a stage's Young's modulus and restitution gives the pair law and the
wall law (:func:`contact_laws`, of the law workbench.contact_laws names by
contact.normal); another gives the rule's time step for a bed
(:func:`rule_time_step`). The run (workbench.controls) sets the engine from
them, and the LAMMPS writers (workbench.exports.lammps) translate the very
same numbers, so they cannot disagree with the engine or with each other.
Formulas: PHYSICS.md (shared), workbench.physics.
"""
from __future__ import annotations

import math

import numpy as np

from . import physics
from .contact_laws import Law, Laws, contact_laws

__all__ = ["Law", "Laws", "contact_laws", "lightest_contact_point", "free_fall_speed", "rule_time_step"]


def lightest_contact_point(topology) -> float:
    """The bed's lightest contact-point mass (physics.contact_point_mass), kg."""
    return float(np.min(physics.contact_point_mass(topology.cluster_mass, topology.cluster_inertia,
                                                   topology.element_offset, topology.element_cluster)))


def free_fall_speed(bed, g: float, gravity_factor: float = 1.0) -> float:
    """The fastest initial speed plus free fall from the highest grain under gravity_factor x g, m/s."""
    if bed.n_clusters == 0:
        return 0.0
    top = float(np.max(bed.position[:, -1] + bed.cluster_semi_axes[:, 0]))   # (the last axis is up)
    v0 = float(np.max(physics.lengths(bed.velocity)))
    return v0 + math.sqrt(2.0 * g * gravity_factor * max(top, 0.0))


def rule_time_step(timestep, material, topology, young: float, v_max: float,
                   coat: np.ndarray | float = 0.0, laws: Laws | None = None) -> dict:
    """The rule dt = min(rayleigh_fraction x dt_R, t_c(v_max) / steps_per_contact) (SPEC.md "Time step").

    timestep, material: the preset's sections; laws: the stage's (contact_laws; None: Hertz's). t_c is
    the law's (NormalLaw.rule_contact_time) for the two lightest contact points of the
    bed through the smallest contact radii (element radius + `coat`, m): Hertz's elastic
    contact at v_max; hooke's, the shorter of the grain-grain and the grain-wall contact,
    without the Rayleigh bound (NormalLaw.uses_rayleigh). Returns dt, rayleigh_time,
    contact_time, limit and v_max; the user's timestep.dt and timestep.factor are applied
    by the caller (the engine also keeps dt within the measured stability limit).
    """
    if laws is None:
        from .preset import Contact, WallMaterial
        laws = contact_laws(material, WallMaterial(), Contact(), young, material.restitution)
    radius = topology.element_radius
    t_r = physics.rayleigh_time(float(np.min(radius)), material.density, young, material.poisson)
    t_c = laws.model.rule_contact_time(laws, lightest_contact_point(topology), float(np.min(radius + coat)), v_max)
    by_contact = t_c / timestep.steps_per_contact
    if laws.model.uses_rayleigh() and timestep.rayleigh_fraction * t_r <= by_contact:
        dt, limit = timestep.rayleigh_fraction * t_r, "rayleigh"
    else:
        dt, limit = by_contact, "contact"
    return {"dt": dt, "rayleigh_time": t_r, "contact_time": t_c, "limit": limit, "v_max": v_max}
