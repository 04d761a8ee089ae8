"""Grain groups placed together (mixing): well mixed, non-overlapping, at the asked initial solid
fraction, reproducible; layered when asked; a bad arrangement named by key."""
import numpy as np
import pytest

from workbench import preset
from workbench.bed import build_bed
from workbench.errors import PresetError

W = 0.06


def _tree(placement="random", mixing=None, counts=(150, 150)):
    t = {"name": "t", "seed": 11, "container": {"width": W, "height": 0.3},
         "material": {"density": 2600, "young": 6.5e6, "poisson": 0.25, "restitution": 0.2, "friction": 0.5},
         "grains": [{"shape": "disk", "count": counts[0], "radius": 1.0e-3, "placement": placement},
                    {"shape": "disk", "count": counts[1], "radius": 1.4e-3, "placement": placement}]}
    if mixing is not None:
        t["mixing"] = mixing
    return t


def _bed(tree):
    return build_bed(preset.from_tree(tree, "<test>"))


def _no_overlap(bed):
    x, r = bed.position, bed.cluster_semi_axes[:, 0]
    d = np.hypot(*(x[:, None, :] - x[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    return bool(np.all(d >= (r[:, None] + r[None, :]) * (1 - 1e-12)))


def _lower_share(bed, group):
    """The fraction of `group`'s grains in the lower half of the placed region."""
    y = bed.position[:, 1]
    mid = 0.5 * (y.min() + y.max())
    return float(np.mean(y[bed.cluster_group == group] < mid))


def test_two_random_groups_are_mixed_by_default():
    bed = _bed(_tree())
    assert _no_overlap(bed)
    assert np.bincount(bed.cluster_group).tolist() == [150, 150]
    # well mixed: each group half below the region's middle (binomial sd 0.04 at 150 grains)
    for g in (0, 1):
        assert abs(_lower_share(bed, g) - 0.5) < 0.15
    # and numbered in rows (the engine's memory order), not group by group
    assert set(bed.cluster_group[:20].tolist()) == {0, 1}
    np.testing.assert_array_equal(bed.position, _bed(_tree()).position)   # the seed's bed


def test_layers_put_each_group_above_the_one_before():
    """Each random layer drawn in its own region of the asked fraction, one above the other."""
    bed = _bed(_tree(mixing={"arrangement": "layers", "solid_fraction": 0.3}))
    y, r = bed.position[:, 1], bed.cluster_semi_axes[:, 0]
    g = bed.cluster_group
    assert np.min(y[g == 1] - r[g == 1]) >= np.max(y[g == 0] + r[g == 0]) - 1e-12


@pytest.mark.parametrize("phi0", [0.1, 0.3, 0.45])
def test_the_initial_solid_fraction_is_the_asked_one(phi0):
    bed = _bed(_tree(mixing={"solid_fraction": phi0}))
    assert _no_overlap(bed)
    area = np.sum(np.pi * bed.cluster_semi_axes[:, 0] ** 2)
    top = area / (W * phi0)
    assert np.max(bed.position[:, 1] + bed.cluster_semi_axes[:, 0]) <= top * (1 + 1e-12)
    # the grains fill their region: the upper tenth of it holds about a tenth of them
    upper = np.mean(bed.position[:, 1] > 0.9 * top)
    assert 0.04 < upper < 0.16


def test_mixed_lattice_groups_share_one_lattice():
    bed = _bed(_tree("lattice", {"arrangement": "mixed"}))
    assert _no_overlap(bed)
    for g in (0, 1):
        assert abs(_lower_share(bed, g) - 0.5) < 0.15
    xs = np.unique(np.round(bed.position[:, 0], 12))
    assert len(xs) == int(W // (2 * 1.4e-3 * 1.1))   # one pitch, from the larger grain (+ 10 %)


def test_mixed_groups_must_be_placed_alike():
    t = _tree(mixing={"arrangement": "mixed"})
    t["grains"][1]["placement"] = "lattice"
    with pytest.raises(PresetError) as exc:
        _bed(t)
    assert exc.value.key == "mixing.arrangement"


def test_a_fraction_the_container_cannot_hold_is_refused():
    t = _tree(mixing={"solid_fraction": 0.05})
    t["container"]["height"] = 0.1
    with pytest.raises(PresetError) as exc:
        _bed(t)
    assert exc.value.key == "mixing.solid_fraction" and "need" in str(exc.value)
