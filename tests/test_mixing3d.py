"""Mixtures in 3-D: Lacey's mixing index of a packing's grain groups (workbench.analysis3d.mixing).

Oracles on constructed packings: groups in separate layers whose boundary lies on the cells' faces
give every cell one group alone, sigma^2 = sigma_0^2 and M = 0 exactly; an ordered (checkerboard)
mixture gives every cell of 2 x 2 x 2 sites the overall volume fraction, sigma^2 = 0 and
M = N / (N - 1) exactly (Lacey, J. Appl. Chem. 4 (1954) 257: sigma_R^2 = p (1 - p) / N); a random
assignment lands near 1.
"""
import math

import numpy as np
import pytest

from workbench import analysis3d

PITCH = 2.2e-3
R = (1.0e-3, 0.8e-3)


def _lattice_final(group, n=(8, 8, 8)):
    """A simple cubic lattice of spheres (pitch PITCH) on a floor, grain k of group[k], radius R[group]."""
    g = np.array([(i, j, k) for k in range(n[2]) for j in range(n[1]) for i in range(n[0])], float)
    pos = (g + 0.5) * PITCH
    m = len(pos)
    r = np.asarray(R)[group]
    vol = 4 / 3 * math.pi * r ** 3
    return {"cluster_position": pos, "element_position": pos.copy(), "element_radius": r,
            "element_cluster": np.arange(m), "cluster_start": np.arange(m), "cluster_end": np.arange(1, m + 1),
            "cluster_mass": 2500 * vol, "element_coat": np.zeros(m), "element_offset": np.zeros((m, 3)),
            "density": np.float64(2500), "cluster_group": np.asarray(group),
            "walls": np.array([[0.0, 0, 0, 0, 0, 0, 1, 0]])}, g


def _window(n=(8, 8, 8)):
    return {"lo_m": np.zeros(3), "hi_m": np.asarray(n, float) * PITCH}


def test_layers_on_the_cells_faces_are_segregated_exactly():
    _, g = _lattice_final(np.zeros(512, int))
    group = (g[:, 2] >= 4).astype(int)
    p = analysis3d.packing_from_final(_lattice_final(group)[0])
    out = analysis3d.mixing(p, _window(), cell=2 * PITCH)
    assert out["lacey"] == [pytest.approx(0.0, abs=1e-12), pytest.approx(0.0, abs=1e-12)]
    assert out["cells"] == 64 and out["grains_per_cell"] == 8
    assert out["mean_height_m"][1] - out["mean_height_m"][0] == pytest.approx(4 * PITCH, rel=1e-12)


def test_an_ordered_mixture_is_mixed_beyond_random():
    _, g = _lattice_final(np.zeros(512, int))
    group = (g.sum(axis=1) % 2).astype(int)
    p = analysis3d.packing_from_final(_lattice_final(group)[0])
    out = analysis3d.mixing(p, _window(), cell=2 * PITCH)
    assert out["lacey"] == [pytest.approx(8 / 7, rel=1e-12)] * 2
    v = 4 / 3 * math.pi * np.asarray(R) ** 3
    assert out["fraction"] == pytest.approx(list(v / v.sum()), rel=1e-12)


def test_a_random_mixture_reads_near_one_and_a_single_group_has_none():
    group = np.random.default_rng(4).integers(0, 2, 512)
    p = analysis3d.packing_from_final(_lattice_final(group)[0])
    out = analysis3d.mixing(p, _window(), cell=2 * PITCH)
    assert all(0.8 < m < 1.2 for m in out["lacey"])
    assert analysis3d.mixing(analysis3d.packing_from_final(_lattice_final(np.zeros(512, int))[0]), _window()) is None


def test_analyse_reports_the_mixing_index_of_a_layered_packing():
    """analyse: the window's Lacey index among its scalars (the two layers meet on the cells' faces)."""
    _, g = _lattice_final(np.zeros(512, int))
    final, _ = _lattice_final((g[:, 2] >= 4).astype(int))
    out = analysis3d.analyse(final, margin=0.0)
    assert out["mixing"]["groups"] == [0, 1]
    assert out["scalars"]["mixing_index"] == pytest.approx(float(np.mean(out["mixing"]["lacey"])), rel=1e-12)
    assert out["scalars"]["mixing_index"] < 0.3


def _tree3d(arrangement=None):
    t = {"name": "m3", "dimension": 3, "seed": 6,
         "container": {"shape": "box", "width": 0.03, "depth": 0.03, "height": 0.1},
         "grains": [{"shape": "sphere", "count": 120, "radius": 0.0012},
                    {"shape": "sphere", "count": 120, "radius": {"distribution": "uniform", "min": 0.0015, "max": 0.002}}]}
    if arrangement is not None:
        t["mixing"] = {"arrangement": arrangement}
    return t


@pytest.mark.parametrize("arrangement", [None, "layers", "mixed"])
def test_3d_groups_stand_in_layers_or_share_one_lattice_mixed(arrangement):
    """layers (the default): each group on the tower above the one before (M = 0 in cells split at
    the boundary is not asked here: the groups' heights do not interleave); mixed: both groups on one
    lattice of the larger pitch in a random order, no overlap, interleaved heights, the same bed
    for the same seed."""
    from workbench import preset
    from workbench.bed import build_bed
    p = preset.from_tree(_tree3d(arrangement))
    bed = build_bed(p)
    z, g, r = bed.position[:, 2], bed.cluster_group, bed.cluster_semi_axes[:, 0]
    d = np.linalg.norm(bed.position[:, None] - bed.position[None], axis=2) + np.eye(len(z))
    assert np.all(d >= r[:, None] + r[None])
    if arrangement != "mixed":
        assert z[g == 0].max() < z[g == 1].min()
        return
    assert z[g == 0].max() > z[g == 1].min() and z[g == 1].max() > z[g == 0].min()
    low = z < np.median(z)
    assert 0.35 < np.mean(g[low] == 0) < 0.65
    levels = np.diff(np.unique(np.round(z, 9)))
    assert np.allclose(levels, levels[0], rtol=1e-9)   # one pitch for every layer
    again = build_bed(p)
    assert np.array_equal(again.position, bed.position) and np.array_equal(again.cluster_group, g)
