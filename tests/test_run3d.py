"""A 3-D preset through `workbench run`: pour and ICA to packed, the files a 3-D run writes.

Small beds (a few dozen spheres and spheroids in a small box or cylinder) so that the
run layer's 3-D path is exercised end to end: the 3-D bed, the protocols' depth and
coats, the solid fraction in a box window, the packed criterion, final.npz in the 3-D
layout, read back by the exports and `analyze`.
"""
import json
import math

import numpy as np
import pytest

from helpers import run_to_files
from workbench import cli, finalnpz, physics, preset
from workbench.protocols import make_protocol
from workbench.protocols.base import DEFAULT_PACKING_3D

BASE = {
    "name": "tiny3d", "dimension": 3, "seed": 5, "gravity": 9.81,
    "container": {"shape": "box", "width": 0.024, "depth": 0.024, "height": 0.1},
    "material": {"density": 2600, "young": 6.5e6, "poisson": 0.25, "restitution": 0.3, "friction": 0.3},
    "contact": {"damping": "tsuji", "tangential": "mindlin"},
    "grains": [{"shape": "sphere", "count": 64, "radius": [0.0018, 0.0022]}],
    "protocol": {"kind": "pour"},
    "stop": {"max_time": 1.5, "packed": {"energy_ratio": 1.0e-4, "drift": 3.0e-3, "window": 0.05}},
    "measure": {"every": 0.01},
}


@pytest.fixture(scope="module")
def poured(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("pour3d")
    return run_to_files(tmp / "out", BASE)


def test_pour_packs_and_writes_a_3d_final(poured):
    """The poured bed settles (stop.packed), its grains at rest inside the box, final.npz in the 3-D
    layout: every grain's elements placed from its centre and unit quaternion."""
    s, f = poured.summary, poured.final
    assert s["dimension"] == 3 and s["packed"], s.get("warnings")
    assert not finalnpz_missing(f)
    q = f["cluster_orientation"]
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    r = f["element_radius"]
    pos = f["element_position"]
    assert np.all(pos[:, :2] >= r[:, None] * 0.99) and np.all(pos[:, :2] <= 0.024 - r[:, None] * 0.99)
    assert np.all(pos[:, 2] >= r * 0.99)
    speed = np.linalg.norm(f["cluster_velocity"], axis=1)
    assert float(np.max(speed)) < 0.01
    # the summary's solid fraction is the final window's, exact for spheres
    lo = np.array(s["window"][:3])
    hi = lo + np.array(s["window"][3:])
    from workbench.measure3d import window_solid_fraction
    assert s["packing_fraction"] == pytest.approx(window_solid_fraction(pos, r, lo, hi), rel=1e-9)
    assert 0.45 < s["packing_fraction"] < 0.68


def finalnpz_missing(f) -> list:
    return [k for k in finalnpz.WRITTEN3D_LAYOUT if k not in f]


def test_3d_run_exports_and_analyses(poured, tmp_path):
    """`workbench export` and `workbench analyze` read the 3-D run folder."""
    assert cli.main(["export", str(poured.out), "--format", "csv"]) == 0
    assert cli.main(["analyze", str(poured.out)]) == 0
    report = json.loads((poured.out / "analysis.json").read_text())
    assert report["dimension"] == 3
    assert report["scalars"]["phi_bulk"] == pytest.approx(poured.summary["structure"]["phi_bulk"], rel=1e-9)


def test_ica_coats_are_the_3d_column_overlap(tmp_path):
    """An ICA run's coats: coat_factor x the Love-Weber column overlap at the expected depth V /
    (floor area x 0.6), every element's d_c proportional to its radius."""
    tree = {**BASE, "protocol": {"kind": "ica", "ica": {"coat_factor": 3.0, "restitution": 0.05,
                                                        "release": {"max_time": 0.5}}},
            "stop": {"max_time": 0.3}}
    p = preset.from_tree(tree, "<test>")
    proto = make_protocol(p)
    files = run_to_files(tmp_path / "ica", tree)
    r = files.final["element_radius"]
    volume = float(np.sum(4.0 / 3.0 * math.pi * r ** 3))
    depth = volume / (0.024 * 0.024 * DEFAULT_PACKING_3D)
    assert files.summary["bed_depth"] == pytest.approx(depth, rel=1e-12)
    ratio = 3.0 * physics.column_overlap_3d(1.0, 2600, depth, 9.81, 6.5e6, 0.25)
    assert proto.clearance_ratio(volume) == pytest.approx(ratio, rel=1e-12)
    coat = np.array([row["coat_max"] for row in files.rows])
    stage = [row["stage"] for row in files.rows]
    assert coat[stage.index("coated")] == pytest.approx(ratio * float(np.max(r)), rel=1e-9)


def test_spheroids_pour_in_a_cylinder(tmp_path):
    """Prolate clumps poured into a cylinder: the run ends with every element inside the mantle and
    above the floor, and the bed's grains rotate as rigid bodies (offsets kept)."""
    tree = {**BASE, "container": {"shape": "cylinder", "radius": 0.015, "height": 0.1},
            "grains": [{"shape": "prolate", "count": 30, "semi_axes": [0.003, 0.0015], "elements": 3}],
            "stop": {"max_time": 0.25}}
    files = run_to_files(tmp_path / "cyl", tree)
    f = files.final
    pos, r = f["element_position"], f["element_radius"]
    rho = np.hypot(pos[:, 0], pos[:, 1])
    assert np.all(rho + r <= 0.015 * (1 + 1e-3)) and np.all(pos[:, 2] >= 0.99 * r)
    from workbench.bed3d import element_positions
    from fields.options import Topology
    topo = Topology(f["cluster_start"], f["cluster_end"], f["cluster_mass"], f["cluster_inertia"],
                    f["element_cluster"], f["element_offset"], r)
    assert np.allclose(element_positions(topo, f["cluster_position"], f["cluster_orientation"]), pos, atol=1e-12)
