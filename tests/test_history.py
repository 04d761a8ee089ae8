"""The Mindlin tangential history survives neighbour-list rebuilds.

Two glued 3-element ellipses, one lying on the other on a floor, under gravity tilted by 12
degrees (tan 12 deg = 0.21 < mu = 0.5): static friction holds the upper one on the lower only
through the pair springs' histories. Stepped with a skin so small that the list is rebuilt at
nearly every step, the stack must evolve bit for bit as with the default skin (a rebuild carries
each pair's history over by neighbour id, fields/grid.py) and come to rest; a rebuild that
dropped the history would let the upper ellipse slip a little at every rebuild.
"""
import math

import numpy as np

from helpers import explicit_tree, make_run

A, B, MU, TILT = 6.0e-3, 2.0e-3, 0.5, math.radians(12.0)


def _stack(skin):
    y0 = 2.46e-3                   # the union's lowest point 0.45 mm above the floor (test_statics)
    positions = [[0.05, y0], [0.05, y0 + 2.0 * B + 0.3e-3]]
    g = 9.81
    tree = explicit_tree(positions, shape="ellipse", semi_axes=[A, B], elements=3, angles=[0.0, 0.0],
                         young=5.0e7, restitution=0.2, density=2200.0, poisson=0.3, friction=MU,
                         gravity=(g * math.sin(TILT), -g * math.cos(TILT)), walls=["floor"],
                         width=0.1, height=0.05, contact={"tangential": "mindlin"})
    if skin is not None:
        tree["neighbour"] = {"skin": skin}
    run = make_run(tree)
    run.start()
    return run


def _track(run, chunks, steps):
    """Cluster positions after each chunk."""
    out = []
    for _ in range(chunks):
        run.world.step(steps)
        out.append(run.world.state()["cluster_position"].copy())
    return np.array(out)


def test_history_survives_rebuilds_bit_for_bit(ti_cpu):
    assert math.tan(TILT) < MU
    usual, eager = _stack(None), _stack(1e-8)
    dt = usual.ctl.timestep.dt
    assert eager.ctl.timestep.dt == dt
    steps = int(round(0.01 / dt))
    a, b = _track(usual, 30, steps), _track(eager, 30, steps)      # 0.3 s: the stack falls, loads and settles
    rebuilds_usual, rebuilds_eager = usual.world.rebuilds, eager.world.rebuilds
    assert rebuilds_eager > 10 * max(rebuilds_usual, 1) and rebuilds_eager > steps, \
        f"the tiny skin must rebuild often: {rebuilds_eager} rebuilds against {rebuilds_usual}"
    touching = eager.world.contacts()
    assert np.any(touching[:, 1] >= 0), "the upper ellipse must rest on the lower one (pair contacts)"
    np.testing.assert_array_equal(a, b, err_msg="a rebuild changed the stack's motion (history lost or reordered)")
    # and the physics: static friction holds the upper ellipse (it moves < 1 micron over the last 0.1 s)
    drift = float(np.max(np.hypot(*(b[-1] - b[-11]).T)))
    assert drift < 1e-6, f"the stack slips: {drift:.3e} m in 0.1 s, expected < 1e-6 m (static friction)"
