"""Invariants of the engine: energy, momentum, rigidity, neighbour search, precision.

- An elastic (e = 1), frictionless gas in a closed box keeps its kinetic energy
  (measured at instants without any contact) over hundreds of collisions:
  velocity Verlet is symplectic, so the error stays bounded.
- Two spinning glued ellipses colliding obliquely with friction in free space
  conserve linear momentum and angular momentum about the origin (one contact
  point for both bodies, +-F applied there), and their mechanical energy
  (kinetic + Hertz elastic + tangential spring) never increases: no step raises
  it by more than 1e-6 E0, the rises add up to less than 1e-5 E0, and it never
  exceeds E0 (measured: no step raises it at all).
- A cluster in free flight stays rigid and moves uniformly; elements of one
  cluster never interact.
- The cell-grid Verlet list equals a brute-force search right after a rebuild,
  and always holds every touching pair.
- float32 reproduces float64 physics within stated tolerances.

Parameter values differ from PHYSICS.md's tables on purpose.
"""
import dataclasses
import math

import numpy as np
import pytest

from conftest import init_taichi
from fields.world import World
from helpers import explicit_tree, floor_rebound, make_run
from workbench import physics


# ------------------------------------------------------------------ elastic gas
GAS_R, GAS_L, GAS_N, GAS_Y, GAS_RHO, GAS_NU = 1.8e-3, 0.05, 40, 2.0e7, 2300.0, 0.3


def _gas_tree(precision="f64"):
    rng = np.random.default_rng(7)
    pos = [[GAS_L * (i + 0.5) / 8 + rng.uniform(-1e-3, 1e-3), GAS_L * (j + 0.5) / 5 + rng.uniform(-1e-3, 1e-3)]
           for i in range(8) for j in range(5)]
    vel = rng.normal(0.0, 0.5, (GAS_N, 2))
    tree = explicit_tree(pos, vel.tolist(), radius=GAS_R, young=GAS_Y, restitution=1.0, friction=0.0,
                         density=GAS_RHO, poisson=GAS_NU, walls=["left", "right", "floor", "top"],
                         width=GAS_L, height=GAS_L, precision=precision)
    tree["grains"][0]["jitter"] = 0.0
    return tree


def _run_gas(precision="f64", duration=0.2, chunk=20):
    """Kinetic energy relative to E_k(0) at contact-free instants, and the number of collisions."""
    run = make_run(_gas_tree(precision))
    run.start()
    w = run.world
    dt = run.ctl.timestep.dt
    # a contact lasts >= ~40 steps (50 at v_max, shorter for faster relative speeds), so a
    # pair touching now and not `chunk` steps ago is a new collision
    assert run.ctl.timestep.contact_time / dt > 2 * chunk
    e0 = sum(w.kinetic_energy())
    prev, n_pair, n_wall, samples = set(), 0, 0, []
    steps = 0
    while steps * dt < duration:
        w.step(chunk)
        steps += chunk
        c = w.contacts()
        now = set(map(tuple, c.tolist()))
        new = now - prev
        n_pair += sum(1 for p in new if p[1] >= 0)
        n_wall += sum(1 for p in new if p[1] < 0)
        prev = now
        if len(c) == 0:
            samples.append(sum(w.kinetic_energy()) / e0 - 1.0)
    return np.array(samples), n_pair, n_wall


def test_set_state_and_coats_name_a_wrong_shape(ti_cpu):
    """The bulk uploads check their arrays' shapes first (a mis-sized array would be read past
    its end by the copy kernel) and say which array is wrong; the state is left as it was."""
    run = make_run(_gas_tree())
    w, bed = run.world, run.bed
    before = w.state()
    with pytest.raises(ValueError, match=r"set_state: velocity has shape \(39, 2\), expected \(40, 2\)"):
        w.set_state(bed.position, bed.angle, bed.velocity[:-1], bed.omega)
    with pytest.raises(ValueError, match=r"set_coats: coat has shape \(41,\), expected \(40,\)"):
        w.set_coats(np.zeros(41))
    after = w.state()
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_elastic_gas_conserves_kinetic_energy(ti_cpu):
    dev, n_pair, n_wall = _run_gas("f64")
    assert n_pair >= 100, f"expected at least 100 grain-grain collisions in 0.2 s, got {n_pair}"
    assert n_wall >= 20, f"expected at least 20 wall collisions in 0.2 s, got {n_wall}"
    assert len(dev) >= 50, f"expected at least 50 contact-free instants, got {len(dev)}"
    worst = float(np.max(np.abs(dev)))
    assert worst < 1e-3, \
        f"E_k at contact-free instants drifts by {worst:.3e} of E_k(0) over {n_pair} collisions, expected < 1e-3"


# ------------------------------------------------------------------ momentum
MOM_A, MOM_B, MOM_RHO, MOM_Y, MOM_NU = 5.0e-3, 2.0e-3, 2400.0, 3.0e7, 0.28


def _mechanical_energy(w, topo, y_eff, g_eff, tangential):
    """E_k + Hertz elastic energy 8/15 Y* sqrt(R*) delta^(5/2) (+ 1/2 k_t |xi|^2 for mindlin), J."""
    ek = sum(w.kinetic_energy())
    s = w.state()
    p, r = s["element_position"], topo.element_radius + s["element_coat"]
    lists, hists = w.neighbour_lists(), w.neighbour_histories()   # list + history
    e_el = 0.0
    n_touch = 0
    for i in range(len(r)):
        for k, j in enumerate(lists[i]):
            if j < i:
                continue       # each pair is listed on both sides; its history read once
            delta = r[i] + r[j] - float(np.hypot(*(p[i] - p[j])))
            if delta > 0.0:
                n_touch += 1
                r_eff = r[i] * r[j] / (r[i] + r[j])
                e_el += 8.0 / 15.0 * y_eff * math.sqrt(r_eff) * delta ** 2.5
                if tangential == "mindlin":
                    kt = 8.0 * g_eff * math.sqrt(r_eff * delta)
                    e_el += 0.5 * kt * float(np.sum(hists[i][k] ** 2))
    return ek, ek + e_el, n_touch


def _momenta(w, topo):
    s = w.state()
    m, inertia = topo.cluster_mass, topo.cluster_inertia
    x, v, om = s["cluster_position"], s["cluster_velocity"], s["cluster_omega"]
    p = (m[:, None] * v).sum(axis=0)
    ang = float(np.sum(m * (x[:, 0] * v[:, 1] - x[:, 1] * v[:, 0]) + inertia * om))
    return p, ang, om.copy()


@pytest.mark.parametrize("tangential", ["coulomb", "mindlin"])
def test_oblique_spinning_collision_conserves_momentum(ti_cpu, tangential):
    """Two 9-element ellipses, friction 0.4, e = 0.5, zero gravity, no walls."""
    tree = explicit_tree([[0.03, 0.05], [0.042, 0.055]], [[0.4, 0.05], [-0.3, 0.0]], shape="ellipse",
                         semi_axes=[MOM_A, MOM_B], elements=9, angles=[0.3, -0.8], omegas=[20.0, -15.0],
                         young=MOM_Y, restitution=0.5, density=MOM_RHO, poisson=MOM_NU, friction=0.4,
                         walls=[], contact={"tangential": tangential})
    run = make_run(tree)
    run.start()
    w, topo = run.world, run.bed.topology
    y_eff = physics.effective_young(MOM_Y, MOM_NU, MOM_Y, MOM_NU)
    g_eff = physics.effective_shear(MOM_Y, MOM_NU, MOM_Y, MOM_NU)
    p0, l0, om0 = _momenta(w, topo)
    ek0, e0, n0 = _mechanical_energy(w, topo, y_eff, g_eff, tangential)
    assert n0 == 0, "the ellipses must start apart"
    p_scale = float(np.sum(topo.cluster_mass * np.hypot(*run.bed.velocity.T)))
    e_prev, touched, max_pairs, free_after = e0, False, 0, 0
    worst_rise, total_rise, peak = 0.0, 0.0, 0.0
    for k in range(8000):
        w.step(1)
        p, ang, om = _momenta(w, topo)
        assert np.all(np.abs(p - p0) <= 1e-9 * p_scale), \
            f"step {k}: linear momentum changed by {p - p0} kg m/s, expected < 1e-9 x {p_scale:.3e}"
        assert abs(ang - l0) <= 1e-6 * abs(l0), \
            f"step {k}: angular momentum about the origin {ang:.12e}, expected {l0:.12e} +- 1e-6 relative"
        ek, e, n_touch = _mechanical_energy(w, topo, y_eff, g_eff, tangential)
        worst_rise = max(worst_rise, (e - e_prev) / e0)
        total_rise += max(e - e_prev, 0.0) / e0
        peak = max(peak, (e - e0) / e0)
        # dissipative contacts: no rise beyond velocity Verlet's O(dt^2) energy fluctuation
        assert e <= e_prev + 1e-4 * e0, \
            f"step {k}: mechanical energy rose from {e_prev:.9e} to {e:.9e} J, expected no rise (tolerance 1e-4 E0)"
        assert ek <= e0 * (1.0 + 1e-9), f"step {k}: E_k = {ek:.9e} J above the initial {e0:.9e} J"
        e_prev = e
        max_pairs = max(max_pairs, n_touch)
        touched = touched or n_touch > 0
        free_after = free_after + 1 if (touched and n_touch == 0) else 0
        if free_after >= 50:
            break
    assert touched and free_after >= 50, "the ellipses must collide and separate within 8000 steps"
    # the dashpots and friction dissipate at every step of the contact: velocity Verlet's O(dt^2)
    # error in the elastic exchange stays below their loss (measured: no rise at all, either law)
    assert worst_rise <= 1e-6, f"the largest one-step rise of the mechanical energy was {worst_rise:.3e} E0, expected <= 1e-6 E0"
    assert total_rise <= 1e-5, f"the mechanical energy's rises add up to {total_rise:.3e} E0, expected <= 1e-5 E0"
    assert peak <= 1e-9, f"the mechanical energy rose {peak:.3e} E0 above its initial value, expected never (1e-9)"
    ek_end, _, _ = _mechanical_energy(w, topo, y_eff, g_eff, tangential)
    assert ek_end < 0.95 * ek0, f"e = 0.5 with friction dissipates: E_k {ek_end:.4e} J, expected < 0.95 x {ek0:.4e}"
    _, _, om_end = _momenta(w, topo)
    assert np.all(np.abs(om_end - om0) > 1.0), \
        f"an oblique frictional impact changes both spins: omega {om0} -> {om_end} rad/s"


# ------------------------------------------------------------------ rigidity
def test_glued_ellipse_in_free_flight_is_rigid_and_uniform(ti_cpu):
    a, b, n_el = 6.5e-3, 1.8e-3, 9
    x0, theta0 = np.array([0.05, 0.05]), 0.4
    v, omega = np.array([0.3, -0.2]), 25.0
    tree = explicit_tree([x0.tolist()], [v.tolist()], shape="ellipse", semi_axes=[a, b], elements=n_el,
                         angles=[theta0], omegas=[omega], young=1e7, walls=[])
    run = make_run(tree)
    run.start()
    w = run.world
    dt = float(w.dt[None])
    off = run.bed.topology.element_offset

    def pairwise(p):
        return np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))

    s = w.state()
    d0 = pairwise(s["element_position"])
    steps = 0
    for _ in range(5):
        w.step(400)
        steps += 400
        s = w.state()
        t = steps * dt
        p = s["element_position"]
        err_d = float(np.max(np.abs(pairwise(p) - d0)))
        assert err_d < 1e-12, f"t = {t:.4g} s: element distances changed by {err_d:.3e} m, expected < 1e-12 m"
        x_exp, th_exp = x0 + v * t, theta0 + omega * t
        err_x = float(np.max(np.abs(s["cluster_position"][0] - x_exp)))
        err_th = abs(float(s["cluster_angle"][0]) - th_exp)
        assert err_x < 1e-9, f"t = {t:.4g} s: x = {s['cluster_position'][0]}, expected x0 + v t = {x_exp} (1e-9 m)"
        assert err_th < 1e-9, f"t = {t:.4g} s: theta = {s['cluster_angle'][0]:.12f}, expected {th_exp:.12f} (1e-9 rad)"
        c, sn = math.cos(th_exp), math.sin(th_exp)
        p_exp = x_exp + off @ np.array([[c, sn], [-sn, c]])
        err_p = float(np.max(np.abs(p - p_exp)))
        assert err_p < 1e-9, f"t = {t:.4g} s: elements {err_p:.3e} m from x + R(theta) offset, expected < 1e-9 m"
        vel_err = float(np.max(np.abs(s["cluster_velocity"][0] - v))) + abs(float(s["cluster_omega"][0]) - omega)
        assert vel_err < 1e-12, f"free flight keeps v and omega: error {vel_err:.3e}, expected < 1e-12"


def test_elements_of_one_cluster_never_interact(ti_cpu):
    """A 9-element ellipse at rest, no gravity, no walls: its overlapping elements exert nothing."""
    tree = explicit_tree([[0.05, 0.05]], shape="ellipse", semi_axes=[7.0e-3, 2.2e-3], elements=9,
                         angles=[0.7], young=1e7, walls=[])
    run = make_run(tree)
    run.start()
    w = run.world
    off, r = run.bed.topology.element_offset[:, 0], run.bed.topology.element_radius
    assert np.all(np.diff(off) < r[1:] + r[:-1]), "neighbouring elements of the ellipse overlap each other"
    w.step(1000)
    s = w.state()
    assert np.all(s["cluster_velocity"] == 0.0), f"velocity {s['cluster_velocity']}, expected exactly 0"
    assert np.all(s["cluster_omega"] == 0.0), f"omega {s['cluster_omega']}, expected exactly 0"
    assert len(w.contacts()) == 0, f"contacts {w.contacts().tolist()}, expected none"
    assert len(w.neighbour_pairs()) == 0, f"neighbour list {w.neighbour_pairs()}, expected empty"


# ------------------------------------------------------------------ neighbour search
NB_W, NB_A, NB_B = 0.06, 3.5e-3, 1.4e-3


def _dense_tree():
    """56 five-element ellipses below 91 polydisperse disks, random speeds and spins, ICA coats on."""
    rng = np.random.default_rng(11)
    ell = np.array([[NB_W * (k + 0.5) / 7, 4e-3 + row * 7.4e-3] for row in range(8) for k in range(7)])
    ell += rng.uniform(-2e-4, 2e-4, ell.shape)
    dsk = np.array([[NB_W * (k + 0.5) / 13, 0.062 + row * 4.6e-3] for row in range(7) for k in range(13)])
    dsk += rng.uniform(-1e-4, 1e-4, dsk.shape)
    return {
        "name": "neighbours", "seed": 3, "gravity": [0.0, -9.81],
        "container": {"width": NB_W, "height": 0.1, "walls": ["left", "right", "floor", "top"]},
        "material": {"density": 2400.0, "young": 2e6, "poisson": 0.3, "restitution": 0.5, "friction": 0.3},
        "grains": [
            {"shape": "disk", "count": len(dsk), "radii": rng.uniform(1.2e-3, 2.2e-3, len(dsk)).tolist(),
             "placement": "explicit", "positions": dsk.tolist(),
             "velocities": rng.normal(0.0, 0.3, dsk.shape).tolist()},
            {"shape": "ellipse", "count": len(ell), "semi_axes": [NB_A, NB_B], "elements": 5,
             "placement": "explicit", "positions": ell.tolist(),
             "angles": rng.uniform(0.0, math.pi, len(ell)).tolist(),
             "velocities": rng.normal(0.0, 0.3, ell.shape).tolist(),
             "omegas": rng.normal(0.0, 30.0, len(ell)).tolist()}],
        "protocol": {"kind": "ica", "ica": {"bed_depth": 0.05}},   # contact radius r + d_c
        "stop": {"max_time": 1.0, "when_packed": False},
    }


def _check_neighbours(w, radius, cluster, exact, where):
    """Neighbour list vs brute force in NumPy; returns (#pairs within the cut, #touching pairs)."""
    s = w.state()
    p, rc = s["element_position"], radius + s["element_coat"]
    d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
    upper = np.triu(np.ones_like(d, dtype=bool), 1) & (cluster[:, None] != cluster[None, :])
    reach = rc[:, None] + rc[None, :]
    cut = reach + w.opts.skin
    tie = 1e-12 * cut   # pairs this close to a threshold may fall either way in floating point
    lists = w.neighbour_lists()
    directed = {(i, j) for i, row in enumerate(lists) for j in row}
    assert all(len(set(row)) == len(row) for row in lists), f"{where}: an element lists a neighbour twice"
    assert directed == {(j, i) for i, j in directed}, \
        f"{where}: the lists must be symmetric (j in i's list exactly when i is in j's, owner-computes)"
    nb = w.neighbour_pairs()
    assert nb == {(i, j) for i, j in directed if i < j}
    same = [(i, j) for i, j in nb if cluster[i] == cluster[j]]
    assert not same, f"{where}: pairs within one cluster in the list: {same[:5]}, expected none"
    touch_sure = set(zip(*np.nonzero(upper & (d < reach - tie))))
    touch_maybe = set(zip(*np.nonzero(upper & (d < reach + tie))))
    missing = touch_sure - nb
    assert not missing, f"{where}: touching pairs missing from the neighbour list: {sorted(missing)[:5]}"
    c = w.contacts()
    engine_touch = {(int(i), int(j)) for i, j in c if j >= 0}
    assert touch_sure <= engine_touch <= touch_maybe, \
        (f"{where}: contacts() pairs differ from brute force: missing {sorted(touch_sure - engine_touch)[:5]}, "
         f"extra {sorted(engine_touch - touch_maybe)[:5]}")
    _check_walls(w, rc, engine_touch_walls={(int(i), int(-1 - j)) for i, j in c if j < 0}, exact=exact,
                 where=where)
    if exact:
        sure = set(zip(*np.nonzero(upper & (d < cut - tie))))
        maybe = set(zip(*np.nonzero(upper & (d < cut + tie))))
        assert sure <= nb <= maybe, \
            (f"{where}: after a rebuild the list must equal brute force (|x_i - x_j| < r_i + c_i + r_j + c_j + skin): "
             f"missing {sorted(sure - nb)[:5]}, extra {sorted(nb - maybe)[:5]}")
    return len(nb), len(touch_sure)


def _check_walls(w, rc, engine_touch_walls, exact, where):
    """The wall list holds every touching (element, wall); after a rebuild it equals brute force."""
    p = w.state()["element_position"]
    p0, p1 = w.wall_p0.to_numpy()[:w.n_walls], w.wall_p1.to_numpy()[:w.n_walls]
    seg = p1 - p0
    s = np.clip(np.einsum("ewk,wk->ew", p[:, None, :] - p0[None], seg) / np.einsum("wk,wk->w", seg, seg), 0, 1)
    dist = np.linalg.norm(p[:, None, :] - (p0[None] + s[..., None] * seg[None]), axis=2)
    listed = w.wall_pairs()
    touching = set(zip(*np.nonzero(dist < rc[:, None] * (1 - 1e-12))))
    assert touching, f"{where}: the check needs grains on the walls"
    assert touching <= listed, f"{where}: touching walls missing from the wall list: {sorted(touching - listed)[:5]}"
    assert touching <= engine_touch_walls, f"{where}: contacts() misses wall contacts {sorted(touching - engine_touch_walls)[:5]}"
    if exact:
        cut = rc[:, None] + w.opts.skin
        sure = set(zip(*np.nonzero(dist < cut * (1 - 1e-12))))
        maybe = set(zip(*np.nonzero(dist < cut * (1 + 1e-12))))
        assert sure <= listed <= maybe, \
            f"{where}: after a rebuild the wall list must equal brute force: missing {sorted(sure - listed)[:5]}, " \
            f"extra {sorted(listed - maybe)[:5]}"


def _on_stepping(run, stepping: str):
    """The run's bed on a World that steps by `stepping` (serial, threads or launches)."""
    if stepping != run.world.stepping:
        w0 = run.world
        gx, gy = w0.grid_origin
        bounds = (gx, gy, gx + w0.ncx * w0.cell_size, gy + w0.ncy * w0.cell_size)
        w = World(run.bed.topology, run.bed.walls, bounds, dataclasses.replace(w0.opts, stepping=stepping))
        w.set_state(run.bed.position, run.bed.angle, run.bed.velocity, run.bed.omega)
        run.engine.drive(w)
    run.start()
    assert run.world.stepping == stepping
    return run


@pytest.mark.parametrize("stepping", ["serial", "threads", "launches"])
def test_grid_neighbours_equal_brute_force(ti_cpu, stepping):
    run = _on_stepping(make_run(_dense_tree()), stepping)
    w = run.world
    radius, cluster = run.bed.topology.element_radius, run.bed.topology.element_cluster
    assert np.max(w.state()["element_coat"]) > 0.0, "the ICA coated stage must put coats on"
    w.prime()
    _check_neighbours(w, radius, cluster, True, "after prime()")
    rebuilds0 = w.rebuilds
    for k in range(20):                       # 500 steps, checked every 25 between rebuilds
        w.step(25)
        _check_neighbours(w, radius, cluster, False, f"step {25 * (k + 1)}")
    assert w.rebuilds > rebuilds0, "the list must have been rebuilt during 500 steps of motion"
    assert w.relayouts < w.rebuilds - rebuilds0, "some rebuilds must have rewritten the lists in place"
    w.rebuild()
    n_nb, _ = _check_neighbours(w, radius, cluster, True, "after 500 steps and a forced rebuild")
    if stepping == "serial":                 # pour on to a dense bed and check again
        w.step(int(round(0.15 / float(w.dt[None]))))
        w.rebuild()
        n_nb, n_touch = _check_neighbours(w, radius, cluster, True, "after 0.15 s of pouring")
        assert n_touch >= 150, f"the poured bed should be dense: {n_touch} touching pairs, expected >= 150"
    assert n_nb >= 50, f"the check needs many neighbour pairs: {n_nb}, expected >= 50"


@pytest.mark.parametrize("tangential", ["coulomb", "mindlin"])
def test_checkpoint_restores_the_run_exactly(ti_cpu, tangential):
    """A world restored from a checkpoint into a fresh World steps bit-identically on the
    serial path: positions, contact history, neighbour and wall lists all carried."""
    tree = _dense_tree()
    tree["contact"] = {"tangential": tangential}
    run = make_run(tree)
    run.start()
    w = run.world
    assert w.serial
    w.step(int(round(0.08 / float(w.dt[None]))))        # well into the pour: grains on every wall
    saved = w.checkpoint()
    assert {j for _, j in w.wall_pairs()} >= {0, 1, 2}, "the check needs grains listed on three walls"
    w.step(400)
    again = make_run(tree)
    again.start()
    again.world.restore(saved)
    again.world.step(400)
    a, b = w.state(), again.world.state()
    for k in ("cluster_position", "cluster_velocity", "cluster_omega"):
        assert np.array_equal(a[k], b[k]), f"{k} differs after restore + 400 steps ({tangential})"
    assert w.wall_pairs() == again.world.wall_pairs() and w.neighbour_pairs() == again.world.neighbour_pairs()


def test_kinetic_energy_is_summed_in_one_order(ti_cpu):
    """A measurement's kinetic energies on two threads are the clusters' sum in index order, bit
    for bit, for 4096 disks, and observe() reads the same state as state(). With a parallel
    loop's atomic adds, as before, two identical runs differed in their last digits, and this
    check failed once the pool's threads were awake (pin_workers). Then, on a dense bed
    stepped on two threads, the same, and observe()'s overlap is max_overlap_ratio()'s."""
    init_taichi("f64", 2)
    rng = np.random.default_rng(4)
    grid = np.stack(np.meshgrid(np.arange(64), np.arange(64)), axis=-1).reshape(-1, 2) * 6e-3 + 3e-3
    tree = explicit_tree(grid, velocities=rng.normal(0.0, 0.5, grid.shape), omegas=rng.normal(0.0, 20.0, len(grid)),
                         width=0.4, height=0.4)

    def check(run):
        w = run.world
        obs, st = w.observe(prime=False), w.state()
        mass, inertia = run.bed.topology.cluster_mass, run.bed.topology.cluster_inertia
        v, om = st["cluster_velocity"], st["cluster_omega"]
        e_t = e_r = 0.0
        for c in range(len(mass)):
            e_t += 0.5 * float(mass[c]) * (float(v[c, 0]) * float(v[c, 0]) + float(v[c, 1]) * float(v[c, 1]))
            e_r += 0.5 * float(inertia[c]) * (float(om[c]) * float(om[c]))
        assert e_t > 0.0 and e_r > 0.0
        assert (obs["kinetic_energy_trans"], obs["kinetic_energy_rot"]) == (e_t, e_r) == w.kinetic_energy()
        assert all(np.array_equal(obs[k], st[k]) for k in st)

    run = make_run(tree)
    run.world.pin_workers()   # the pool's threads awake and on a core each, as in a threaded run
    for _ in range(5):
        check(run)
    run = _on_stepping(make_run(_dense_tree()), "threads")
    run.world.step(300)
    check(run)
    assert run.world.observe()["max_overlap_ratio"] == run.world.max_overlap_ratio() > 0.0


MIXED_CHUNK = 100   # steps a path in the "mixed" pour before the next takes over


def _pour_state(tree, stepping: str, threads: int | None, steps: int, lag: int = -1, split: bool = True,
                in_place: bool = True):
    """The state after `steps` of the tree's pour by `stepping`, or "mixed": chunks of
    MIXED_CHUNK steps by serial, threads and launches in turn, on one world. `lag`: the
    thread that trails the others at every barrier (threads.py's lag_thread; -1: none);
    `split`: the threads' split barrier after the force pass (False: a full one);
    `in_place`: lists rewritten in their slots where they fit (grid.py's in_place_lists;
    False: laid out again at every rebuild)."""
    init_taichi("f64", threads)
    run = _on_stepping(make_run(tree), "threads" if stepping == "mixed" else stepping)
    w = run.world
    w.lag_thread, w.split_barrier, w.in_place_lists = lag, split, in_place
    assert threads is None or stepping not in ("threads", "mixed") or w.threads == threads
    if stepping == "mixed":
        paths = ("serial", "threads", "launches")
        for k in range(0, steps, MIXED_CHUNK):
            w.opts = dataclasses.replace(w.opts, stepping=paths[(k // MIXED_CHUNK) % 3])
            w.step(min(MIXED_CHUNK, steps - k))
    else:
        assert w.stepping == stepping
        w.step(steps)
    assert w.thread_aborts == 0, "the pool did not staff every threaded chunk"
    lists = w.neighbour_lists()
    crossing = set()   # pairs across the threads' ranges: evaluated on both sides
    if stepping == "threads":
        cut = np.array([w.start[c] if c < w.n else w.m for c in w.part.to_numpy()[1:-1]])   # first elements
        crossing = {(i, j) for i, row in enumerate(lists) for j in row if j > i and np.any((i < cut) & (cut <= j))}
        assert len(crossing) >= 5, f"the check needs pairs across the threads' ranges: {len(crossing)}"
    start, count, hist = w.live(w.nbr_start), w.live(w.nbr_count), w.live(w.hist)
    slots = [hist[s:s + c] for s, c in zip(start, count)]   # as stored: each side's own slots
    return w.state(), w.rebuilds, w.contact_steps, w.neighbour_histories(), lists, slots, crossing, w.relayouts


@pytest.mark.parametrize("tangential", ["coulomb", "mindlin"])
def test_parallel_step_equals_serial_bit_for_bit(ti_cpu, tangential):
    """Every path sums every force in the same order: the serial chunk kernel and two
    persistent threads (each pair evaluated once, by its lower element, but across the
    threads' ranges on both sides) and launch by launch (the GPU path, owner-computes; cells
    sorted after the scatter, pairs in canonical order, fast_math off): the same dense pour,
    with rebuilds, re-balanced thread ranges and contact history, gives the same state bit
    for bit, Mindlin histories included, also when the paths take turns on one world (each
    keeps its own set of history slots exact: grid.py). The launches (owner-computes) keep
    every pair's history on both sides; after the threaded pass the slots of the pairs
    across the threads' ranges hold the same history on both sides.

    With Mindlin, the threads also run with one of them trailing the other at every barrier
    (it waits until the other has reached its next barrier): orders a loaded machine makes
    now and then, such as a thread reading a step's rebuild flag after the other's early
    kicks of the next step (threads.py; with one flag for all steps, the first trailing run
    fails); the second with a full barrier after the force pass instead of the split one
    (threads.py's split_barrier). The lists are rewritten in place at most rebuilds and laid
    out again at some (grid.py); a serial pour that lays them out again at every rebuild
    gives the same state too."""
    tree = _dense_tree()
    tree["contact"] = {"tangential": tangential}
    steps = 1500
    ref = _pour_state(tree, "serial", 1, steps)
    assert ref[1] >= 5 and ref[2] >= 10_000, f"the check needs rebuilds and contacts: {ref[1]}, {ref[2]}"
    assert 0 < ref[7] < ref[1], f"the check needs rebuilds in place and re-layouts: {ref[7]} of {ref[1]} re-laid"
    paths = [("threads", 2, -1, True, True), ("launches", 2, -1, True, True), ("mixed", 2, -1, True, True)]
    if tangential == "mindlin":   # (the history copies too; each pour compiles its own kernels)
        paths += [("threads", 2, 1, True, True), ("threads", 2, 0, False, True), ("serial", 1, -1, True, False)]
    for stepping, threads, lag, split, in_place in paths:
        got = _pour_state(tree, stepping, threads, steps, lag, split, in_place)
        for k in ("cluster_position", "cluster_velocity", "cluster_omega"):
            assert np.array_equal(ref[0][k], got[0][k]), \
                (f"{k}: stepping {stepping} on {threads} thread(s) (trailing: {lag}, split: {split}, "
                 f"in place: {in_place}) differs from serial")
        assert got[1:3] == ref[1:3], f"rebuilds / contact-steps differ: {got[1:3]} vs {ref[1:3]}"
        if in_place:   # the same lists outgrow their slots on every path
            assert got[7] == ref[7], f"{stepping}: {got[7]} re-layouts against the serial path's {ref[7]}"
        if tangential == "mindlin":
            assert all(np.array_equal(a, b) for a, b in zip(ref[3], got[3])), \
                f"the Mindlin histories differ between the serial path and {stepping}"
            lists, slots, crossing = got[4], got[5], got[6]
            for i, row in enumerate(lists):
                for k, j in enumerate(row):
                    if stepping == "launches" or (i, j) in crossing:
                        kk = lists[j].index(i)
                        assert np.array_equal(slots[i][k], slots[j][kk]), \
                            f"{stepping}: the history of ({i}, {j}) differs between its sides"
    if tangential == "mindlin":
        pairs = sum(1 for i, row in enumerate(ref[4]) for k, j in enumerate(row)
                    if j > i and np.any(ref[3][i][k] != 0.0))
        assert pairs >= 6, f"the check needs pairs with tangential history: {pairs}"


# ------------------------------------------------------------------ single precision
BOUNCE_E = 0.6


def _bounce_cor(precision, lift=5e-4):
    """Throw a disk down at the floor under gravity; return the realised COR v_out / v_in
    (velocities at the last step before contact and the first step after it)."""
    r, g, v0 = 3.0e-3, 9.81, 0.7
    y0 = r + lift
    tree = explicit_tree([[0.01, y0]], [[0.0, -v0]], radius=r, young=1e7, restitution=BOUNCE_E, density=2300.0,
                         poisson=0.3, gravity=(0.0, -g), walls=["floor"], width=0.02, height=0.05,
                         precision=precision, timestep={"steps_per_contact": 200})
    tree["grains"][0]["jitter"] = 0.0
    run = make_run(tree)
    run.start()
    v_in, v_out, prev, touching = floor_rebound(run.world)
    assert v_in is not None and not touching, "the disk must hit the floor and leave it"
    v_free = math.sqrt(v0 ** 2 + 2.0 * g * (y0 - float(prev["cluster_position"][0, 1])))
    assert v_in == pytest.approx(v_free, rel=1e-4), \
        f"{precision}: impact speed {v_in:.6f} m/s, expected sqrt(v0^2 + 2 g h) = {v_free:.6f} m/s +- 1e-4"
    return v_out / v_in


def test_single_precision_agrees(ti_cpu32):
    """float32 vs float64, tolerances:
    - elastic gas: E_k at contact-free instants within 1e-3 of E_k(0) over >= 100 collisions
      (float32 rounding gives a few 1e-4; float64 stays below 1e-4);
    - a throw down under gravity and bounce (e = 0.6, 200 steps per contact): float32's realised
      COR within 1e-3 relative of float64's (observed ~1e-5). The throw starts 0.5 mm above the floor
      on purpose: where the first overlapping step lands in [0, v dt] moves the realised COR by up to
      ~1e-3 in either precision (first-order damping error of velocity Verlet), and after a long
      float32 free fall that phase differs from float64's; both within 1 % of e.
    """
    dev, n_pair, _ = _run_gas("f32")
    assert n_pair >= 100, f"expected at least 100 collisions, got {n_pair}"
    worst = float(np.max(np.abs(dev)))
    assert worst < 1e-3, f"f32 elastic gas: E_k drifts by {worst:.3e} of E_k(0), expected < 1e-3"
    cor32 = _bounce_cor("f32")
    init_taichi("f64")
    cor64 = _bounce_cor("f64")
    for name, cor in (("f32", cor32), ("f64", cor64)):
        assert cor == pytest.approx(BOUNCE_E, rel=0.01), f"{name}: realised COR {cor:.5f}, expected {BOUNCE_E} +- 1 %"
    assert cor32 == pytest.approx(cor64, rel=1e-3), \
        f"f32 realised COR {cor32:.6f}, expected the f64 value {cor64:.6f} +- 1e-3 relative"
