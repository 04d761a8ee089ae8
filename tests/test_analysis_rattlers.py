"""Rattlers under gravity (workbench.analysis.rattlers, contact_network) against statics.

In a gravity-loaded bed a grain's weight is a load its contacts must bear, so gravity
counts as a constraint: a frictionless disk in a pocket of two (2 contacts) is held,
as is a disk on a flat floor or wedged between a wall and a grain below; a disk on one
contact that is not beneath it falls off, and so does one whose contacts carry no force.
Without gravity the isostatic count d + 1 = 3 (frictionless) is unchanged.

- a hexagonal pyramid of touching frictionless disks between walls: no rattler with gravity
  (without it, its apex has 2 contacts and is one);
- a hexagonal bed with a sparse top layer, one disk in every other pocket: with gravity no
  rattler, without it exactly the top layer;
- single grains: on the floor (held), leaning on a disk's shoulder (rattler), wedged between
  a wall and a disk (held), resting on contacts that carry no force (rattler);
- `workbench analyze` says which rule it used and the summary's scalars follow it.
"""
import json
import math

import numpy as np
import pytest

from helpers import explicit_tree
from test_analysis import D, EPS, R, disk_arrays
from workbench import analysis as A
from workbench import analyze, preset, rundir

PITCH = D * (1 - EPS)
G = (0.0, -9.81)
ROW = PITCH * math.sqrt(3.0) / 2


def walls_around(x_right, height=0.1):
    return [[[0.0, 0.0], [0.0, height]], [[x_right, 0.0], [x_right, height]], [[-0.01, 0.0], [x_right + 0.01, 0.0]]]


def pyramid(n=7):
    """Rows of n, n - 1, ..., 1 touching disks, each row in the pockets of the one below; the base
    on the floor between two walls that touch its ends."""
    x0 = R * (1 - EPS)
    pos = [[x0 + k * 0.5 * PITCH + i * PITCH, x0 + k * ROW] for k in range(n) for i in range(n - k)]
    return np.array(pos), walls_around(2 * x0 + (n - 1) * PITCH)


def hex_bed_with_sparse_top(n=8, rows=6):
    """Rows alternating n and n - 1 touching disks (the long rows touch both walls), and on top one
    disk in every other pocket of the last row: those top disks touch two disks each."""
    x0 = R * (1 - EPS)
    pos = []
    for k in range(rows):
        m = n if k % 2 == 0 else n - 1
        shift = 0.0 if k % 2 == 0 else 0.5 * PITCH
        pos += [[x0 + shift + i * PITCH, x0 + k * ROW] for i in range(m)]
    top = rows                                    # rows is even: the last row (rows - 1) is a short one
    shift = 0.0 if top % 2 == 0 else 0.5 * PITCH
    sparse = [[x0 + shift + i * PITCH, x0 + top * ROW] for i in range(1, n - 1, 2)]
    return np.array(pos + sparse), walls_around(2 * x0 + (n - 1) * PITCH), len(sparse)


def network(pos, walls, friction=0.0, gravity=G, **extra):
    p = A.packing_from_arrays(disk_arrays(pos, walls=walls, **extra))
    c = A.find_contacts(p)
    window = (-1.0, -1.0, 3.0, 3.0)
    return p, c, A.contact_network(p, c, window, friction=friction, gravity=gravity)


def test_a_frictionless_pyramid_under_gravity_has_no_rattlers():
    pos, walls = pyramid()
    p, c, net = network(pos, walls)
    assert net["gravity_loaded"] and net["rattler_contacts"] == 3
    assert net["rattlers_bed"] == 0, f"a stable pyramid under gravity: rattlers {np.nonzero(net['rattler_mask'])[0]}"
    _, _, flat = network(pos, walls, gravity=None)
    apex = len(pos) - 1
    assert not flat["gravity_loaded"] and np.nonzero(flat["rattler_mask"])[0].tolist() == [apex], \
        "without gravity the apex (2 contacts) is the one rattler by the isostatic count"


def test_a_sparse_top_layer_is_held_by_gravity_alone():
    pos, walls, n_top = hex_bed_with_sparse_top()
    p, c, net = network(pos, walls)
    assert net["rattlers_bed"] == 0, \
        f"every top disk sits in a pocket of two: rattlers {np.nonzero(net['rattler_mask'])[0]}"
    z = np.bincount(c.grain_pairs[c.grain_pairs[:, 1] >= 0].ravel(), minlength=p.n_grains)
    assert np.all(z[-n_top:] == 2), "the top disks touch two disks each"
    _, _, flat = network(pos, walls, gravity=None)
    assert np.nonzero(flat["rattler_mask"])[0].tolist() == list(range(len(pos) - n_top, len(pos))), \
        "without gravity exactly the top layer falls to the isostatic count"
    # tilted gravity (30 degrees): the pockets still hold it (their normals span +-30 degrees about up)
    tilt = math.radians(29.0)
    _, _, tilted = network(pos, walls, gravity=(9.81 * math.sin(tilt), -9.81 * math.cos(tilt)))
    assert tilted["rattlers_bed"] == 0
    tilt = math.radians(31.0)
    _, _, steep = network(pos, walls, gravity=(9.81 * math.sin(tilt), -9.81 * math.cos(tilt)))
    assert np.nonzero(steep["rattler_mask"])[0].tolist() == list(range(len(pos) - n_top, len(pos))), \
        "gravity 31 degrees from the vertical lies outside a top disk's pocket: it rolls out"


def test_single_grains_by_statics():
    """0: alone on the floor (its one contact beneath it: held). 1 and 2: a disk on the floor and one on
    its shoulder at 45 degrees (rattler: its weight has no support on the far side). 3 and 4: a disk on
    the floor against the right wall and one wedged between the wall and it (held: the wall and the disk
    below-left bear the weight with compressive forces)."""
    w = 0.05
    pos = [[0.01, R * (1 - EPS)],
           [0.02, R * (1 - EPS)], [0.02 + PITCH / math.sqrt(2), R * (1 - EPS) + PITCH / math.sqrt(2)]]
    base = [w - R * (1 - EPS) - PITCH / math.sqrt(2), R * (1 - EPS)]
    wedged = [w - R * (1 - EPS), base[1] + PITCH / math.sqrt(2)]     # on the base's shoulder, against the wall
    pos += [base, wedged]
    walls = [[[0.0, 0.0], [w, 0.0]], [[w, 0.0], [w, 0.1]]]
    p, c, net = network(np.array(pos), walls)
    assert np.nonzero(net["rattler_mask"])[0].tolist() == [2], \
        f"held: alone on the floor, the shoulder's base, the wedge: rattlers {np.nonzero(net['rattler_mask'])[0]}"
    _, _, frictional = network(np.array(pos), walls, friction=0.5)
    assert np.nonzero(frictional["rattler_mask"])[0].tolist() == [2], \
        "friction does not hold a disk on one contact that is not beneath it (it rolls)"
    _, _, flat = network(np.array(pos), walls, friction=0.5, gravity=None)
    assert np.nonzero(flat["rattler_mask"])[0].tolist() == [0, 1, 2], \
        "no gravity, friction: 2 contacts needed (1 loses its second with 2)"


def test_grains_whose_contacts_carry_no_force_are_rattlers():
    """The pyramid with stored forces: the apex's two contacts carry none (it touches, but is loose),
    every other contact a positive normal force: the apex is a rattler, nothing else is."""
    pos, walls = pyramid()
    p0 = A.packing_from_arrays(disk_arrays(pos, walls=walls))
    c0 = A.find_contacts(p0)
    pairs, force = c0.element_pairs, 1e-3 * c0.element_normal
    apex = len(pos) - 1
    force[(pairs[:, 1] == apex) | (pairs[:, 0] == apex)] = 0.0
    p, c, net = network(pos, walls, contact_pairs=pairs, contact_force=force)
    assert c.forces and net["rattler_contacts"] == 3
    assert np.nonzero(net["rattler_mask"])[0].tolist() == [apex], \
        f"the loose apex alone is a rattler: {np.nonzero(net['rattler_mask'])[0]}"
    # a contact's force a billionth of the mean is no load either
    force[(pairs[:, 1] == apex) | (pairs[:, 0] == apex)] = 1e-12 * c0.element_normal[(pairs[:, 1] == apex) | (pairs[:, 0] == apex)]
    _, _, tiny = network(pos, walls, contact_pairs=pairs, contact_force=force)
    assert np.nonzero(tiny["rattler_mask"])[0].tolist() == [apex]


def test_analyze_reports_the_rule_and_the_summary_scalars_follow_it(tmp_path):
    pos, walls, n_top = hex_bed_with_sparse_top()
    run = tmp_path / "run"
    run.mkdir()
    rundir.write_final(run / "final.npz", disk_arrays(pos, walls=walls))
    tree = explicit_tree([[0.01, 0.01]], friction=0.0, gravity=G)
    rundir.write_config(run / "config.resolved.yaml", preset.from_tree(tree, "<test>"))
    res = analyze.analyze_run(run, plots=False)
    doc = json.loads((run / "analysis.json").read_text())
    assert doc["contacts"]["gravity_loaded"] and doc["contacts"]["rattlers_bed"] == 0
    assert "gravity" in doc["contacts"]["rattler_rule"]
    assert "gravity counts" in res["table"], res["table"]
    p = A.packing_from_arrays(disk_arrays(pos, walls=walls))
    assert A.cheap_scalars(p, friction=0.0, gravity=G)["rattler_fraction"] == doc["scalars"]["rattler_fraction"] == 0.0
    assert A.analyse(p, friction=0.0)["contacts"]["rattlers_bed"] == n_top, \
        "no material (gravity unknown): the isostatic count, the sparse top layer"


@pytest.mark.slow
def test_a_settled_frictionless_bed_has_no_rattlers_at_its_free_surface(ti_cpu):
    """120 frictionless disks poured by the engine until packed: every grain in the top layer (its
    top within one grain size of the free surface above it) rests on contacts that bear its weight,
    so none is a rattler; the isostatic count alone, blind to gravity, calls some of them rattlers
    and the bed loses more grains to it than it does under gravity."""
    from workbench.run import Run
    p = preset.load("presets/tiny_disks.yaml", ["material.friction=0", "grains.0.count=120",
                                                 "container.height=0.1", "stop.max_time=2.0"])
    run = Run(p, None)
    summary = run.run()
    assert summary["packed"], "the pour must come to rest"
    packing = A.packing_from_arrays(run.final_arrays())
    c = A.find_contacts(packing)
    assert c.source == "engine" and c.forces
    win = A.default_window(packing)["window"]
    net = A.contact_network(packing, c, win, friction=0.0, gravity=p.gravity)
    flat = A.contact_network(packing, c, win, friction=0.0)
    surf = A.surface_profile(packing)
    top = packing.position[:, 1] + packing.semi_axes[:, 0]
    column = np.clip(np.searchsorted(surf["edges"], packing.position[:, 0]) - 1, 0, len(surf["height"]) - 1)
    surface_layer = top > surf["height"][column] - A.grain_size(packing)
    assert surface_layer.sum() >= 8
    assert not np.any(net["rattler_mask"] & surface_layer), \
        f"surface grains called rattlers under gravity: {np.nonzero(net['rattler_mask'] & surface_layer)[0]}"
    assert np.any(flat["rattler_mask"] & surface_layer), "the isostatic count alone takes surface grains"
    assert net["rattlers_bed"] < flat["rattlers_bed"]
