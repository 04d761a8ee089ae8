"""Periodic sides in 3-D: a box that wraps along x, y or both (container.periodic).

Oracles: the neighbour lists against brute force with the minimum image for dense random
beds across the seams; a head-on collision across a seam realising the bulk's COR; the
momentum along the periodic axes of a bed without side walls conserved to round-off; a
periodic box's window solid fraction equal to the exact sphere volume over the box's.
"""
import json
import math

import numpy as np
import pytest

from test_engine3d import NU, RHO, Y, collision_reference, options, plane, sphere, topology
from workbench import physics

L_X, L_Y = 0.024, 0.018


def world3d(shapes, position, walls, velocity, bounds, period, e=0.5, mu=0.0, gravity=(0.0, 0.0, 0.0),
            dt=None, wall_mu=None):
    """test_engine3d's world of spheres, periodic along x and y by `period` (Lx, Ly; 0: walls)."""
    from fields.world import World
    n = len(shapes)
    walls = np.asarray(walls, dtype=float).reshape(-1, 8)
    w = World(topology(shapes), walls, bounds, options(), period=period)
    w.set_state(np.asarray(position, dtype=float), np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                np.asarray(velocity, dtype=float), np.zeros((n, 3)))
    y_eff, g_eff = physics.effective_young(Y, NU, Y, NU), physics.effective_shear(Y, NU, Y, NU)
    beta = physics.contact_beta(e, False)
    w.set_pair_params(y_eff, g_eff, beta, mu)
    for k in range(len(walls)):
        w.set_wall_params(k, y_eff, g_eff, beta, mu if wall_mu is None else wall_mu)
    w.set_gravity(*gravity)
    w.set_dt(dt if dt is not None else 0.05 * physics.rayleigh_time(min(s.radii[0] for s in shapes), RHO, Y, NU))
    return w


def _min_image(d, period):
    out = np.array(d, dtype=float)
    for k, L in enumerate(period):
        if L > 0:
            out[..., k] -= L * np.round(out[..., k] / L)
    return out


def _dense_bed(period, n=140, seed=5, height=0.006):
    """Spheres of two sizes placed at random without overlap (by the minimum image) across the
    whole periodic cross-section, about a third of the space filled, so many pairs straddle the
    seams; a floor below, side walls on the walled axes; random velocities."""
    rng = np.random.default_rng(seed)
    r = np.where(np.arange(n) % 2 == 0, 1.2e-3, 0.9e-3)
    lo = np.array([0.0 if L > 0 else 1.2e-3 for L in period] + [1.2e-3])
    hi = np.array([L if L > 0 else E - 1.2e-3 for L, E in zip(period, (L_X, L_Y))] + [height])
    pos = np.zeros((n, 3))
    placed = 0
    while placed < n:
        x = lo + rng.random(3) * (hi - lo)
        d = np.linalg.norm(_min_image(pos[:placed] - x, period), axis=1)
        if np.all(d > r[:placed] + r[placed] + 1e-5):
            pos[placed] = x
            placed += 1
    walls = [plane([0, 0, 0], [0, 0, 1])]
    if period[0] == 0:
        walls += [plane([0, 0, 0], [1, 0, 0]), plane([L_X, 0, 0], [-1, 0, 0])]
    if period[1] == 0:
        walls += [plane([0, 0, 0], [0, 1, 0]), plane([0, L_Y, 0], [0, -1, 0])]
    shapes = [sphere(float(x)) for x in r]
    return shapes, pos, walls, rng.normal(0, 0.1, (n, 3)), (0.0, 0.0, 0.0, L_X, L_Y, height + 0.004)


@pytest.mark.parametrize("period", [(L_X, 0.0), (0.0, L_Y), (L_X, L_Y)])
def test_neighbour_lists_match_brute_force_with_the_minimum_image(ti_cpu, period):
    """Every pair within its radii plus the skin by the minimum image is listed and nothing else,
    after the bed has fallen and its grains have crossed the seams; centres stay in the period."""
    shapes, pos, walls, v, bounds = _dense_bed(period)
    w = world3d(shapes, pos, walls=walls, velocity=v, bounds=bounds, gravity=(0, 0, -9.81), mu=0.3,
                period=period)
    w.step(3000)
    st = w.state()
    x = st["cluster_position"]
    for k, L in enumerate(period):
        if L > 0:
            assert np.all((x[:, k] >= 0.0) & (x[:, k] < L))
    radius = np.array([s.radii[0] for s in shapes])
    build = w.live(w.pos_build).astype(float)
    d = np.linalg.norm(_min_image(build[:, None] - build[None], period), axis=2)
    brute = {(i, j) for i, j in zip(*np.nonzero(d < radius[:, None] + radius[None] + w.opts.skin)) if i < j}
    assert w.neighbour_pairs() == brute
    across = [(i, j) for i, j in brute if np.any(np.abs(build[i, :2] - build[j, :2]) > 0.5 * np.array(
        [L if L > 0 else np.inf for L in period]))]
    assert len(across) >= 2           # pairs across a seam, listed
    assert len(brute) > len(shapes) // 3   # a bed with many pairs within reach


def _collision(p1, p2, v, e, period, bounds):
    r1, r2 = 2.0e-3, 1.5e-3
    m1, m2 = RHO * 4 / 3 * math.pi * r1 ** 3, RHO * 4 / 3 * math.pi * r2 ** 3
    m_eff, r_eff = m1 * m2 / (m1 + m2), r1 * r2 / (r1 + r2)
    y_eff = physics.effective_young(Y, NU, Y, NU)
    tc = physics.hertz_contact_time(m_eff, r_eff, y_eff, v)
    w = world3d([sphere(r1), sphere(r2)], [p1, p2], (), [[v, 0.4 * v, 0], [0, 0, 0]], bounds, period, e=e,
                dt=tc / 200)
    w.step(2000)
    vel = w.state()["cluster_velocity"]
    return vel, m_eff, r_eff, y_eff, m1, m2


@pytest.mark.parametrize("e", [0.3, 0.8])
def test_collision_across_the_seam_realises_the_bulk_cor(ti_cpu, e):
    """Two spheres meeting head-on across the x = 0 (and y = 0) seam: the velocities after are the
    same collision's in the middle of the box, and the COR is the Hertz-Tsuji ODE's."""
    v = 0.5
    u = np.array([1.0, 0.4, 0.0]) / np.linalg.norm([1.0, 0.4, 0.0])
    gap = 2e-5
    period = (L_X, L_Y)
    bounds = (0.0, 0.0, 0.0, L_X, L_Y, 0.01)
    mid = np.array([0.5 * L_X, 0.5 * L_Y, 0.005])
    d1, d2 = -u * (2.0e-3 + gap), u * (1.5e-3 + gap)
    bulk, m_eff, r_eff, y_eff, m1, m2 = _collision(mid + d1, mid + d2, v, e, period, bounds)
    seam = np.array([0.0, 0.0, 0.005])
    p1, p2 = seam + d1, seam + d2
    p1[:2] %= (L_X, L_Y)
    across, *_ = _collision(p1, p2, v, e, period, bounds)
    assert np.allclose(across, bulk, rtol=0, atol=1e-9 * v)
    speed = np.linalg.norm([v, 0.4 * v, 0])
    cor = -(across[0] - across[1]).dot(u) / speed
    ref_cor, _tc = collision_reference(m_eff, r_eff, y_eff, physics.contact_beta(e, False), speed)
    assert cor == pytest.approx(ref_cor, rel=5e-3)
    assert np.allclose(m1 * across[0] + m2 * across[1], m1 * speed * u, rtol=0, atol=1e-12 * m1 * v)


def test_momentum_along_the_periodic_axes_is_conserved(ti_cpu):
    """A bed in a doubly periodic box with a frictionless floor and frictional grains: nothing
    pushes along x or y, so the total momentum there keeps its value to round-off while the
    grains collide across the seams (z's changes: gravity and the floor)."""
    period = (L_X, L_Y)
    shapes, pos, walls, v, bounds = _dense_bed(period, n=100, seed=9)
    v[:, :2] += (0.3, -0.2)
    w = world3d(shapes, pos, walls=walls, velocity=v, bounds=bounds, gravity=(0, 0, -9.81), mu=0.4,
                period=period, wall_mu=0.0)
    mass = np.array([s.mass for s in shapes])
    p0 = mass @ w.state()["cluster_velocity"]
    w.step(4000)
    st = w.state()
    p1 = mass @ st["cluster_velocity"]
    scale = float(mass @ np.linalg.norm(v, axis=1))
    assert np.max(np.abs(p1[:2] - p0[:2])) < 1e-11 * scale
    assert abs(p1[2] - p0[2]) > 1e-3 * scale          # the floor and gravity acted: a live bed
    assert np.any(np.abs(st["cluster_position"][:, :2] - pos[:, :2]) > 0.5 * np.array(period))   # seams crossed


# ------------------------------------------------------------------ the preset, the bed, the measurement
def _tree(periodic, shape="box", **kw):
    tree = {"name": "p3", "dimension": 3, "seed": 4,
            "container": {"shape": shape, "width": 0.03, "depth": 0.024, "height": 0.08, "periodic": periodic},
            "grains": [{"shape": "sphere", "count": 150, "radius": [0.0015, 0.002]}]}
    if shape == "cylinder":
        tree["container"] = {"shape": "cylinder", "radius": 0.02, "height": 0.08, "periodic": periodic}
    tree.update(kw)
    return tree


@pytest.mark.parametrize("periodic", [["x"], ["y"], ["x", "y"]])
def test_a_periodic_box_bed_wraps_and_its_tower_fills_the_period(periodic):
    """No side walls along a periodic axis; the lattice sites tile the period evenly (the pitch
    across the seam the same as inside) and no two grains overlap by the minimum image."""
    from workbench import preset
    from workbench.bed import build_bed
    from workbench.bed3d import LATTICE_GAP
    p = preset.from_tree(_tree(periodic))
    bed = build_bed(p)
    L = (0.03, 0.024)
    assert bed.periodic == tuple(periodic)
    assert bed.periods == tuple(L[k] if a in periodic else 0.0 for k, a in enumerate("xy")) + (0.0,)
    normals = {tuple(np.abs(row[4:7]).astype(int)) for row in bed.walls}
    assert ((1, 0, 0) in normals) == ("x" not in periodic) and ((0, 1, 0) in normals) == ("y" not in periodic)
    x = bed.position
    r = bed.cluster_semi_axes[:, 0]
    s = (1.0 + LATTICE_GAP) * 2.0 * float(r.max())
    for k, a in enumerate("xy"):
        if a in periodic:
            first = np.sort(np.unique(np.round(x[:, k], 12)))
            pitch = L[k] / int(L[k] // s)
            assert np.allclose(np.diff(first), pitch) and first[0] == pytest.approx(0.5 * pitch)
            assert np.all((x[:, k] >= 0) & (x[:, k] < L[k]))
    d = np.linalg.norm(_min_image(x[:, None] - x[None], bed.periods), axis=2) + np.eye(len(x))
    assert np.all(d >= r[:, None] + r[None])


def test_periodic_sides_of_a_cylinder_are_one_preset_error():
    from workbench import preset
    from workbench.errors import PresetError
    with pytest.raises(PresetError) as exc:
        preset.from_tree(_tree(["x"], shape="cylinder"))
    assert exc.value.key == "container.periodic" and "only a box" in exc.value.allowed
    with pytest.raises(PresetError) as exc:
        preset.from_tree({**_tree(["y"]), "dimension": 2, "container": {"width": 0.03, "periodic": ["y"],
                                                                        "walls": ["floor"]},
                          "grains": [{"count": 10, "radius": 0.002}]})
    assert exc.value.key == "container.periodic" and "x only" in exc.value.allowed


def _straddling_spheres(period, n=60, seed=2):
    """Spheres at random without overlap by the minimum image in [0, Lx) x [0, Ly) x [r, 0.01 - r]."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(1.0e-3, 1.6e-3, n)
    box = np.array([period[0], period[1], 0.01])
    pos = np.zeros((n, 3))
    k = 0
    while k < n:
        x = rng.random(3) * box
        x[2] = r[k] + (0.01 - 2 * r[k]) * rng.random()
        if np.all(np.linalg.norm(_min_image(pos[:k] - x, (*period, 0.0)), axis=1) > r[:k] + r[k]):
            pos[k] = x
            k += 1
    return pos, r


def test_window_of_a_whole_periodic_box_counts_the_exact_sphere_volume():
    """The window spanning the whole period in x and y and the bed's height: phi is the spheres'
    volume over the box's, exactly, though many spheres cross the seams (their images count);
    without the period the seams' spheres would count only in part."""
    from workbench import measure3d
    period = (0.02, 0.016)
    pos, r = _straddling_spheres(period)
    cross = np.any((pos[:, :2] - r[:, None] < 0) | (pos[:, :2] + r[:, None] > period), axis=1)
    assert cross.sum() > 10
    exact = float(np.sum(4.0 / 3.0 * math.pi * r ** 3)) / (period[0] * period[1] * 0.01)
    lo, hi = [0, 0, 0], [period[0], period[1], 0.01]
    assert measure3d.window_solid_fraction(pos, r, lo, hi, (*period, 0.0)) == pytest.approx(exact, rel=1e-12)
    assert measure3d.window_solid_fraction(pos, r, lo, hi) < 0.97 * exact
    # the glued-sphere path (each grain one sphere here): the unions over the images
    phi, se = measure3d.window_solid_fraction_clusters(pos, r, np.arange(len(r)), lo, hi, 4 / 3 * math.pi * r ** 3,
                                                       period=(*period, 0.0))
    assert phi == pytest.approx(exact, abs=4 * se + 1e-12)


def _cubic_final(period, layers=3, r=1.0e-3):
    """A simple cubic lattice of touching spheres of radius r filling the period (pitch 2 r across the
    seams too) on a floor, as final.npz holds it: each sphere touches its 4 horizontal neighbours
    (2 across a seam for the edge columns), the one above and below (the floor for the first layer)."""
    nx, ny = (int(round(L / (2 * r))) for L in period)
    g = np.array([(i, j, k) for k in range(layers) for j in range(ny) for i in range(nx)], float)
    pos = (g + 0.5) * 2 * r
    pos[:, :2] = (pos[:, :2] + 0.37 * r) % period   # slid across the seams
    n = len(pos)
    return {"cluster_position": pos, "element_position": pos.copy(), "element_radius": np.full(n, r),
            "element_cluster": np.arange(n), "cluster_start": np.arange(n), "cluster_end": np.arange(1, n + 1),
            "cluster_mass": np.full(n, RHO * 4 / 3 * math.pi * r ** 3), "element_coat": np.zeros(n),
            "element_offset": np.zeros((n, 3)), "density": np.float64(RHO),
            "walls": np.array([plane([0, 0, 0], [0, 0, 1])]), "period": np.array([*period, 0.0])}


def test_analysis_reads_a_periodic_packing_through_its_seams():
    """A cubic lattice across the seams of a doubly periodic box: every sphere has 4 horizontal
    contacts by the minimum image, so the mean coordination is 6 - 2 / layers (the top layer has none
    above; the floor counts as the first layer's below); the window spans the whole period (no side
    walls to keep clear of) and its phi is the lattice's pi / 6, exactly."""
    from workbench import analysis3d
    period = (0.012, 0.010)
    final = _cubic_final(period)
    p = analysis3d.packing_from_final(final)
    pairs = analysis3d.element_contacts(p, gap=1e-6)
    grain = pairs[pairs[:, 1] >= 0]
    per = np.bincount(grain.ravel(), minlength=p.n_grains)
    floor = pairs[pairs[:, 1] < 0, 0]
    assert sorted(floor) == list(np.flatnonzero(p.position[:, 2] < 2e-3))   # the first layer, on the floor
    total = per + np.bincount(floor, minlength=p.n_grains)
    top = p.position[:, 2] > 4e-3
    assert np.all(total[~top] == 6) and np.all(total[top] == 5)
    c = analysis3d.container(p)
    assert np.allclose(c["box"], [[0, period[0]], [0, period[1]]]) and c["open"] == []
    lo, hi = [0, 0, 0], [period[0], period[1], 6e-3]
    phi, se = analysis3d.box_fraction(p, lo, hi)
    assert phi == pytest.approx(math.pi / 6, rel=1e-12) and se == 0.0


def test_a_periodic_run_measures_images_and_exports_a_periodic_box(tmp_path):
    """A short pour in a doubly periodic box: final.npz holds the periods, every centre lies in them;
    the run's window over the whole container counts exactly the spheres' volume over the box's
    (their images across the seams included) at every row; analyze reads it and the LAMMPS input
    declares x and y periodic over [0, L]."""
    from helpers import run_to_files
    from workbench import cli
    from workbench.exports import export_run
    L = (0.03, 0.024)
    tree = _tree(["x", "y"], grains=[{"shape": "sphere", "count": 60, "radius": [0.0015, 0.002], "jitter": 0.1}],
                 stop={"max_time": 0.03}, measure={"every": 0.01, "window": [0, 0, 0, L[0], L[1], 0.08]})
    run = run_to_files(tmp_path / "run", tree)
    f = run.final
    assert np.array_equal(f["period"], [L[0], L[1], 0.0])
    x = f["cluster_position"]
    assert np.all((x[:, :2] >= 0) & (x[:, :2] < L))
    crossing = np.any((x[:, :2] - f["element_radius"][:, None] < 0) | (x[:, :2] + f["element_radius"][:, None] > L))
    exact = float(np.sum(4 / 3 * math.pi * f["element_radius"] ** 3)) / (L[0] * L[1] * 0.08)
    assert run.col("packing_fraction") == pytest.approx(np.full(len(run.rows), exact), rel=1e-12)
    assert crossing.any()
    assert cli.main(["analyze", str(tmp_path / "run")]) == 0
    window = json.loads((tmp_path / "run" / "analysis.json").read_text())["window"]
    assert window["lo_m"][:2] == [0.0, 0.0] and window["hi_m"][:2] == pytest.approx(L, rel=1e-12)
    text = {p.name: p.read_text() for p in export_run(tmp_path / "run", "lammps")}
    assert "\nboundary        p p fm " in text["in.packing.lammps"]
    assert f"\n0.0 {L[0]!r} xlo xhi\n0.0 {L[1]!r} ylo yhi\n" in text["packing.data"]


def test_a_period_too_short_for_the_grid_is_one_line(tmp_path, capsys):
    """A periodic depth holding fewer than 3 neighbour cells: one line naming container.depth."""
    import yaml
    from workbench import cli
    tree = _tree(["x", "y"], grains=[{"shape": "sphere", "count": 8, "radius": 0.002}])
    tree["container"]["depth"] = 0.0105
    path = tmp_path / "narrow.yaml"
    path.write_text(yaml.safe_dump(tree))
    assert cli.main(["run", str(path), "--no-render", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "container.depth" in err[0] and "at least 3" in err[0] and "Traceback" not in err[0]


def test_the_2d_deck_export_of_a_3d_run_is_one_line(tmp_path, capsys):
    """lammps-deck rebuilds 2-D protocols: a 3-D run's is refused in one line, not a traceback."""
    from helpers import run_to_files
    from workbench import cli
    tree = _tree(["x"], grains=[{"shape": "sphere", "count": 20, "radius": 0.002}], stop={"max_time": 0.002})
    run_to_files(tmp_path / "run", tree)
    capsys.readouterr()
    assert cli.main(["export", str(tmp_path / "run"), "--format", "lammps-deck"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dimension = 3" in err[0] and "--format lammps" in err[0]
