"""The unbalanced force (Yade's measure of static equilibrium) and the packed criterion that asks for it.

- workbench.measure.unbalanced_force against a hand-solved stack and a brute-force loop;
- SteadyCriterion with `unbalanced`: a quiet window is not packed until the closing sample balances;
- a run: packed later with the criterion than without it, and at a moment the bed is balanced.
"""
import math

import numpy as np
import pytest

from helpers import run_to_files
from workbench.measure import SteadyCriterion, unbalanced_force

G = np.array([0.0, -9.81])


def test_a_stack_at_rest_is_balanced_and_its_weightless_twin_is_not():
    # two disks (clusters 0, 1; one element each) on a floor: element 0 on wall 0, element 1 on element 0
    m1, m2 = 2.0e-3, 3.0e-3
    g = 9.81
    pairs = np.array([[0, -1], [0, 1]])
    forces = np.array([[0.0, (m1 + m2) * g],      # the floor on the lower disk
                       [0.0, -m2 * g]])           # the upper disk on the lower one
    cluster = np.array([0, 1])
    assert unbalanced_force(pairs, forces, cluster, np.array([m1, m2]), G) == pytest.approx(0.0, abs=1e-15)
    # without gravity the same forces leave m1 g and m2 g unbalanced (both upwards)
    ratio = unbalanced_force(pairs, forces, cluster, np.array([m1, m2]), [0.0, 0.0])
    assert ratio == pytest.approx(((m1 + m2) / 2) / ((m1 + 2 * m2) / 2), rel=1e-12)


def test_against_a_loop_over_grains_and_contacts():
    rng = np.random.default_rng(5)
    n_clusters, per = 30, 3
    cluster = np.repeat(np.arange(n_clusters), per)
    m = len(cluster)
    pairs = []
    for _ in range(120):
        i, j = sorted(rng.choice(m, 2, replace=False))
        pairs.append([i, j] if rng.random() < 0.8 else [i, -1 - int(rng.integers(4))])
    pairs = np.array(pairs)
    forces = rng.normal(size=(len(pairs), 2))
    mass = rng.uniform(1e-3, 2e-3, n_clusters)
    gravity = np.array([0.3, -9.81])
    net = [mass[c] * gravity for c in range(n_clusters)]
    for (i, j), f in zip(pairs, forces):
        net[cluster[i]] = net[cluster[i]] + f
        if j >= 0:
            net[cluster[j]] = net[cluster[j]] - f
    expect = np.mean([math.hypot(*v) for v in net]) / np.mean([math.hypot(*f) for f in forces])
    assert unbalanced_force(pairs, forces, cluster, mass, gravity) == pytest.approx(expect, rel=1e-12)


def test_no_contact_is_not_a_number():
    assert math.isnan(unbalanced_force(np.zeros((0, 2), int), np.zeros((0, 2)), np.array([0]), np.array([1.0]), G))


def _feed(crit, samples):
    return [t for t, ratio, phi, ub in samples if crit.feed(t, ratio, phi, ub)]


def test_the_criterion_waits_for_a_balanced_sample_at_the_window_end():
    ts = [0.01 * k for k in range(12)]
    quiet = [(t, 1e-6, 0.8, 0.05 if t < 0.085 else 0.001) for t in ts]   # balanced from t = 0.09 on
    assert _feed(SteadyCriterion(1e-4, 1e-3, 0.05, None), quiet)[0] == pytest.approx(0.05)
    reached = _feed(SteadyCriterion(1e-4, 1e-3, 0.05, 0.01), quiet)
    assert reached[0] == pytest.approx(0.09), "packed at the first balanced sample after a quiet window"
    never = [(t, 1e-6, 0.8, math.nan) for t in ts]   # no contact: never balanced
    assert _feed(SteadyCriterion(1e-4, 1e-3, 0.05, 0.01), never) == []


@pytest.mark.slow
def test_a_pour_is_packed_only_once_its_grains_balance(tmp_path):
    free = run_to_files(tmp_path / "free", "presets/tiny_disks.yaml", ["stop.packed.unbalanced=null"])
    assert free.summary["packed"]
    ub_free = free.col("unbalanced_force")
    limit = float(0.5 * ub_free[-1])   # quiet at its packing, but not balanced to this
    strict = run_to_files(tmp_path / "strict", "presets/tiny_disks.yaml", [f"stop.packed.unbalanced={limit!r}"])
    assert strict.summary["packed"]
    ub_strict = strict.col("unbalanced_force")
    # the same run up to the first packing (same bed, same steps): the criterion only moves the stop
    n = len(free.rows)
    np.testing.assert_array_equal(ub_free, ub_strict[:n])
    assert strict.summary["time_to_packed_s"] > free.summary["time_to_packed_s"]
    assert strict.summary["unbalanced_force"] == ub_strict[-1] < limit
    assert strict.summary["packing_fraction"] == pytest.approx(free.summary["packing_fraction"], abs=0.01)
