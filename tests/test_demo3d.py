"""presets/demo3d.yaml: the 3-D demo's choices hold what its header states, and a shortened run of
it (the same laws, protocol and criteria on a few dozen of its spheroids) keeps the physics'
invariants: no energy from nowhere, grains inside the box, unit orientations, small overlaps."""
import math

import numpy as np
import pytest

from helpers import run_to_files
from workbench import preset
from workbench.contact_laws import normal_law
from workbench.protocols.base import DEFAULT_PACKING_3D

DEMO = "presets/demo3d.yaml"


def test_the_demo_is_an_ica_of_spheroids_whose_static_overlap_is_below_one_percent():
    """The softened Y's static overlap at the bed's expected depth (Hertz column load, the coat's
    own rule: workbench.physics via the normal law) is below 1 % of an element's radius, as the
    header states; the grains are 5-sphere prolates."""
    p = preset.load(DEMO)
    assert p.dimension == 3 and p.protocol.kind == "ica" and p.container.shape == "box"
    g = p.grains[0]
    assert g.shape == "prolate" and g.elements == 5 and g.count >= 1000
    a, b = g.semi_axes
    volume = g.count * 4.0 / 3.0 * math.pi * a * b * b
    depth = volume / (p.container.width * p.container.depth * DEFAULT_PACKING_3D)
    per_radius = normal_law(p.contact).overlap_per_radius(p.material, depth, 9.81, p.material.young, 3)
    assert 0.0 < per_radius < 0.01, per_radius


@pytest.fixture(scope="module")
def shortened(tmp_path_factory):
    """The demo's first 0.12 s (the fall and the first impacts) with 40 of its grains in a box
    narrowed to fit them."""
    out = tmp_path_factory.mktemp("demo3d") / "out"
    return run_to_files(out, DEMO, ["grains.0.count=40", "container.width=0.03", "container.depth=0.03",
                                    "stop.max_time=0.12"])


def test_a_shortened_demo_keeps_the_physics_invariants(shortened):
    """Energy: E_k never exceeds E_k(0) plus the potential energy the grains have lost (the
    dashpots only take energy away); every grain's elements stay in the box (within the largest
    overlap), orientations stay unit quaternions, the largest overlap stays below 5 % of a radius
    and the stage is the coated one with its coats on."""
    f = shortened.final
    p = preset.load(DEMO, ["grains.0.count=40"])
    a, b = p.grains[0].semi_axes
    mass = p.material.density * 4.0 / 3.0 * math.pi * a * b * b
    t = shortened.col("t")
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(0.12, abs=0.011)
    ek = shortened.col("kinetic_energy")
    # the potential energy lost can be no more than every grain falling from the tower's top to the floor
    top = 0.25
    assert np.all(ek <= ek[0] + 40 * mass * 9.81 * top + 1e-12), float(ek.max())
    assert float(ek[-1]) > 0.0
    pos, r = f["element_position"], f["element_radius"]
    worst = float(np.max(shortened.col("max_overlap_ratio")))
    assert worst < 0.05, worst
    slack = worst * float(np.max(r)) + 1e-12
    assert np.all(pos[:, :2] >= r[:, None] - slack) and np.all(pos[:, :2] <= 0.03 - r[:, None] + slack)
    assert np.all(pos[:, 2] >= r - slack)
    q = f["cluster_orientation"]
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    stages = [row["stage"] for row in shortened.rows]
    assert stages[-1] == "coated"
    assert np.all(shortened.col("coat_max") > 0.0)
