"""Periodic sides (container.periodic: [x]): the engine's contacts against a brute force over
the images, the seam crossing, momentum conservation, and the measurement across the seam."""
import math

import numpy as np
import pytest

from helpers import explicit_tree, make_run
from workbench import preset
from workbench.errors import PresetError

W = 0.04   # the period, m
R = 2.0e-3


def _periodic(tree):
    tree["container"]["periodic"] = ["x"]
    return tree


def _seam_bed(seed, n=40):
    """n disks of radii R .. 1.4 R near both sides of the seam (some touching across it), no overlap
    deeper than 20 % of the smaller radius."""
    rng = np.random.default_rng(seed)
    pos, radii = [], []
    while len(pos) < n:
        r = R * (1.0 + 0.4 * rng.random())
        x = (rng.uniform(-0.012, 0.012)) % W
        y = rng.uniform(r, 0.03)
        ok = True
        for (px, py), pr in zip(pos, radii):
            dx = (x - px) - W * round((x - px) / W)
            if math.hypot(dx, y - py) < 0.8 * (r + pr):
                ok = False
                break
        if ok:
            pos.append((x, y))
            radii.append(r)
    return np.array(pos), np.array(radii)


def _brute_pairs(pos, radii):
    """Touching pairs (i, j), i < j, by the minimum image, in NumPy."""
    d = pos[:, None, :] - pos[None, :, :]
    d[..., 0] -= W * np.round(d[..., 0] / W)
    touch = np.hypot(d[..., 0], d[..., 1]) < radii[:, None] + radii[None, :]
    return {(i, j) for i, j in zip(*np.nonzero(np.triu(touch, 1)))}


def _disk_run(pos, vel, radii, width, periodic, **kw):
    tree = explicit_tree(pos.tolist(), vel.tolist(), width=width, height=0.05, **kw)
    if periodic:
        _periodic(tree)
    tree["grains"][0]["radii"] = radii.tolist()
    del tree["grains"][0]["radius"]
    run = make_run(tree)
    run.start()
    return run


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_periodic_contacts_and_forces_equal_a_brute_force_over_images(ti_cpu, seed):
    """The engine's contact pairs are the minimum-image pairs of a NumPy brute force, and each
    force is the one the same law gives between the disk and its partner's nearest image in a
    bed with no period, made of the disks and their images at x - L and x + L."""
    pos, radii = _seam_bed(seed)
    n = len(pos)
    vel = np.random.default_rng(seed + 10).normal(0.0, 0.05, pos.shape)
    w = _disk_run(pos, vel, radii, W, True, friction=0.3).world
    pairs, forces, _points = w.contact_forces()
    got = {(int(i), int(j)): f for (i, j), f in zip(pairs, forces)}
    want = _brute_pairs(pos, radii)
    assert set(got) == want
    assert any(abs(pos[i, 0] - pos[j, 0]) > W / 2 for i, j in want), "no contact across the seam"
    shift = np.array([W, 0.0])
    edge = np.array([0.01, 0.0])   # clear of the wide box's sides
    images = np.concatenate([pos + shift, pos, pos + 2 * shift]) + edge   # the originals at [L, 2L)
    ref = _disk_run(images, np.concatenate([vel] * 3), np.concatenate([radii] * 3), 3 * W + 0.02, False,
                    friction=0.3).world
    rp, rf, _ = ref.contact_forces()
    ref_force = {}
    for (a, b), f in zip(rp, rf):
        if a < n:   # an original (first) and one of its partner's copies
            ref_force[(int(a), int(b) % n)] = f
    for (i, j) in want:
        # (to round-off: the wide bed's coordinates are shifted by up to 0.1 m)
        np.testing.assert_allclose(got[(i, j)], ref_force[(i, j)], rtol=0,
                                   atol=1e-10 * float(np.hypot(*ref_force[(i, j)])))


def test_a_disk_crossing_the_seam_keeps_its_velocity_and_reappears_at_x_minus_L(ti_cpu):
    v = 0.5
    x0 = W - 1.5 * R
    tree = _periodic(explicit_tree([[x0, 0.02]], [[v, 0.0]], radius=R, width=W, height=0.05))
    run = make_run(tree)
    run.start()
    w = run.world
    dt = float(w.dt[None])
    steps = int(round(4 * R / (v * dt)))
    w.step(steps)
    st = w.state()
    x_free = x0 + v * steps * dt
    assert x_free > W
    np.testing.assert_allclose(st["cluster_position"][0], [x_free - W, 0.02], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(st["cluster_velocity"][0], [v, 0.0])


def test_a_glued_ellipse_crossing_the_seam_stays_whole_and_meets_a_disk_beyond_it(ti_cpu):
    """An ellipse moving across the seam: its elements keep their offsets (the shape is whole on
    both sides), and it meets a disk resting just beyond the seam at the far side: a head-on
    frictionless hit of a glued body on a disk moves the disk as the same hit far from the seam."""
    a, b = 4e-3, 2e-3

    def hit(x_ell, x_disk, width):
        tree = explicit_tree([[x_ell, 0.02], [x_disk, 0.02]], [[0.3, 0.0], [0.0, 0.0]], shape="ellipse",
                             semi_axes=[a, b], elements=5, width=width, height=0.05)
        if width == W:
            _periodic(tree)
        tree["grains"] = [dict(tree["grains"][0], count=1, positions=[[x_ell, 0.02]], velocities=[[0.3, 0.0]]),
                          {"shape": "disk", "count": 1, "radius": R, "placement": "explicit",
                           "positions": [[x_disk, 0.02]], "velocities": [[0.0, 0.0]]}]
        run = make_run(tree)
        run.start()
        w = run.world
        before = w.state()
        n_el = 5
        w.step(600)
        st = w.state()
        rel = st["element_position"][:n_el] - st["cluster_position"][0]
        rel[:, 0] -= width * np.round(rel[:, 0] / width) if width == W else 0.0
        rel0 = before["element_position"][:n_el] - before["cluster_position"][0]
        return st, rel, rel0

    gap = 1e-4
    # periodic: the ellipse's centre just left of the seam, the disk beyond it at x ~ 0
    xe = W - 0.5 * a
    xd = (xe + a + R + gap) - W
    st_p, rel, rel0 = hit(xe, xd, W)
    np.testing.assert_allclose(rel, rel0, rtol=0, atol=1e-13)   # the shape, whole across the seam
    # the same hit in the middle of a walled-free wide box
    xe2 = 0.05
    st_f, _, _ = hit(xe2, xe2 + a + R + gap, 0.1)
    assert st_f["cluster_velocity"][1, 0] > 0.05   # the disk was hit
    np.testing.assert_allclose(st_p["cluster_velocity"], st_f["cluster_velocity"], rtol=1e-9, atol=1e-12)


def test_momentum_of_a_periodic_bed_without_walls_or_gravity_is_conserved(ti_cpu):
    pos, radii = _seam_bed(4, n=30)
    vel = np.random.default_rng(7).normal(0.0, 0.2, pos.shape)
    w = _disk_run(pos, vel, radii, W, True, friction=0.5).world
    mass = w.live(w.mass)
    p0 = (mass[:, None] * w.state()["cluster_velocity"]).sum(axis=0)
    crossed = False
    for _ in range(10):
        w.step(200)
        st = w.state()
        crossed |= bool(np.any(np.abs(st["cluster_position"][:, 0] - pos[:, 0]) > W / 2))
        p = (mass[:, None] * st["cluster_velocity"]).sum(axis=0)
        np.testing.assert_allclose(p, p0, rtol=0, atol=1e-13 * np.sum(mass * np.hypot(*vel.T)))
    assert w.contact_steps > 0 and crossed


def test_periodic_x_with_a_side_wall_is_one_preset_error():
    tree = _periodic(explicit_tree([[0.01, 0.01]], walls=["left", "floor"]))
    with pytest.raises(PresetError, match=r"container.walls.*periodic.*allowed: floor, top"):
        preset.from_tree(tree, "<test>")


def test_a_period_of_fewer_than_three_cells_is_one_preset_error(ti_cpu):
    tree = _periodic(explicit_tree([[0.005, 0.01]], radius=2e-3, width=0.012, walls=["floor"]))
    with pytest.raises(PresetError, match=r"container.width = 0.012: .*holds 2 neighbour cells.*at least 3"):
        make_run(tree)


def _hex_bed(per_row=8, rows=10, r=R, gap=1.1):
    """A hexagonal lattice of disks (pitch a = 2 gap r) whose rows tile the period L = per_row a."""
    a = 2.0 * gap * r
    h = a * math.sqrt(3.0) / 2.0
    pos = [((i + 0.5 * (j % 2) + 0.25) * a, r + j * h) for j in range(rows) for i in range(per_row)]
    return np.array(pos), a, h, per_row * a


def test_the_phi_of_a_hex_lattice_across_the_seam_is_exact():
    """A window of one period by two lattice cells, across the seam: phi = 2 pi r^2 / (sqrt 3 a^2),
    the lattice's own, exactly (each disk's part beyond the seam counted at its image)."""
    from workbench.bed import build_bed
    from workbench.measure import packing_fraction

    pos, a, h, L = _hex_bed()
    tree = _periodic(explicit_tree(pos.tolist(), radius=R, width=L, height=0.05, walls=["floor"]))
    bed = build_bed(preset.from_tree(tree, "<test>"))
    assert bed.period == L
    want = 2.0 * math.pi * R ** 2 / (math.sqrt(3.0) * a * a)
    for x0 in (0.37 * L, 0.9 * L, -0.2 * L):
        window = (x0, 2 * h + 0.3 * a, L, 4 * h)
        phi, paper = packing_fraction(bed, bed.position, bed.angle, window)
        assert phi == pytest.approx(want, rel=1e-12)
    # the paper's count, by centres: a window from row to row holds two disks a cell
    phi, paper = packing_fraction(bed, bed.position, bed.angle, (0.37 * L, 2 * h - 1e-9, L, 4 * h))
    assert paper == pytest.approx(want, rel=1e-12)


def _hex_packing(gap):
    """The hex lattice of _hex_bed as the analysis reads it (final.npz's arrays of its bed)."""
    from workbench import analysis, rundir
    from workbench.bed import build_bed, element_positions

    pos, a, h, L = _hex_bed(per_row=10, rows=12, gap=gap)
    p = preset.from_tree(_periodic(explicit_tree(pos.tolist(), radius=R, width=L, height=0.06, walls=["floor"])),
                         "<test>")
    bed = build_bed(p)
    state = {"cluster_position": bed.position, "cluster_angle": bed.angle, "cluster_velocity": bed.velocity,
             "cluster_omega": bed.omega, "element_position": element_positions(bed.topology, bed.position, bed.angle),
             "element_coat": np.zeros(bed.n_elements)}
    return analysis.packing_from_arrays(rundir.final_arrays(bed, state, 0.0, p)), a, h, L


def test_g_of_r_and_the_fabric_see_the_neighbours_across_the_seam():
    """A hexagonal lattice that tiles the period: every reference grain of g(r) has its 6
    nearest neighbours at a (the grains at the seam too), and every grain of the interior rows 6
    contacts whose fabric is isotropic (a = 0)."""
    from workbench import analysis

    p, a, h, L = _hex_packing(0.9995)   # touching: overlap 0.05 % of the diameter
    assert p.period == pytest.approx(L)
    region = (0.0, 2 * h, L, 7 * h)
    rdf = analysis.radial_distribution(p, region, r_max=1.5 * a, dr=0.3 * a)   # a: in [0.9, 1.2] a
    assert rdf["reference_rect_m"][0] == 0.0 and rdf["reference_rect_m"][2] == pytest.approx(L)
    first = int(np.searchsorted(rdf["edges_m"], a) - 1)
    assert rdf["counts"][first] == 6 * rdf["n_reference"]
    assert rdf["n_reference"] % 10 == 0 and rdf["n_reference"] >= 20   # whole rows, the seam's grains in
    c = analysis.find_contacts(p)
    grain_pairs = c.grain_pairs[c.grain_pairs[:, 1] >= 0]
    per_grain = np.bincount(grain_pairs.ravel(), minlength=p.n_grains)
    interior = (p.position[:, 1] > 1.5 * h) & (p.position[:, 1] < 9.5 * h)
    assert np.all(per_grain[interior] == 6)
    fab = analysis.grain_fabric(c, c.grain_pairs[:, 1] >= 0, interior)
    assert fab["anisotropy"] == pytest.approx(0.0, abs=1e-9)


def test_the_default_window_spans_the_period():
    """No side margin on a periodic bed: the default window is the whole period across."""
    from workbench import analysis

    p, a, h, L = _hex_packing(1.05)
    win = analysis.default_window(p)
    x0, y0, w, hh = win["window"]
    assert x0 == 0.0 and w == pytest.approx(L, rel=1e-12)
    assert y0 > 0.0 and hh > 0.0


def test_exports_state_the_periodic_x():
    """LAMMPS: boundary p fm p and the box's x the period exactly (read_data maps the elements
    beyond the seam back in); VTK: BOX and PERIODIC in every file's FieldData. A walled bed keeps
    boundary f fm p and PERIODIC 0 0."""
    import re
    from pathlib import Path

    from workbench import rundir
    from workbench.bed import build_bed, element_positions
    from workbench.exports import lammps, vtkxml

    pos, a, h, L = _hex_bed(per_row=6, rows=3)
    pos[0, 0] = 0.1 * R   # across the seam
    for periodic in (True, False):
        width = L if periodic else L + 4 * R
        tree = explicit_tree(pos.tolist(), radius=R, width=width, height=0.03, walls=["floor"] if periodic else
                             ["left", "right", "floor"])
        if periodic:
            _periodic(tree)
        else:   # the lattice moved clear of the left wall
            tree["grains"][0]["positions"] = [[x + 2 * R, y] for x, y in pos.tolist()]
            tree["grains"][0]["positions"][0][0] = 2 * R
        p = preset.from_tree(tree, "<test>")
        bed = build_bed(p)
        state = {"cluster_position": bed.position, "cluster_angle": bed.angle, "cluster_velocity": bed.velocity,
                 "cluster_omega": bed.omega, "element_coat": np.zeros(bed.n_elements),
                 "element_position": element_positions(bed.topology, bed.position, bed.angle)}
        final = rundir.final_arrays(bed, state, 0.0, p)
        text = lammps.system_section(final)
        assert re.search(r"^boundary +p fm p\b" if periodic else r"^boundary +f fm p\b", text, re.M)
        box = lammps.lammps_box(final)
        if periodic:
            assert box[0].tolist() == [0.0, L]
        else:
            assert box[0, 0] < 0.0 and box[0, 1] > width
        for name, doc in vtkxml.files(final, Path(".")):
            assert f'Name="PERIODIC" NumberOfTuples="1" NumberOfComponents="2" format="ascii">{int(periodic)} 0<' in doc
            m = re.search(r'Name="BOX"[^>]*>([^<]*)<', doc)
            assert [float(v) for v in m.group(1).split()] == pytest.approx([0.0, 0.0, width, 0.03], rel=1e-12)


def _pour_tree(periodic: bool) -> dict:
    """400 frictionless disks, radii r and 1.4 r in equal numbers, poured into a box about 17 mean
    diameters wide: walled, or periodic over the same width."""
    tree = {"name": "pour", "seed": 3, "gravity": 9.81,
            "container": {"width": 0.06, "height": 0.3, "walls": ["floor"] if periodic else ["left", "right", "floor"]},
            "material": {"density": 2600, "young": 6.5e6, "poisson": 0.25, "restitution": 0.2, "friction": 0.0},
            "grains": [{"shape": "disk", "count": 400, "placement": "random",
                        "radius": {"distribution": "discrete", "sizes": [0.0015, 0.0021], "fractions": [0.5, 0.5]}}],
            "mixing": {"solid_fraction": 0.3}, "protocol": {"kind": "pour"},
            "stop": {"max_time": 1.5}, "measure": {"every": 0.02}}
    if periodic:
        tree["container"]["periodic"] = ["x"]
    return tree


def test_a_periodic_pour_has_no_wall_layering(tmp_path):
    """The packing fraction of strips d/2 wide across the bed: beside a side wall the walled pour's
    edge strips are depleted (no centre comes closer than r to the wall, so a strip there holds
    mostly the grains' outer caps), far below the strips of its middle; the periodic pour's strips
    at the seam are the bulk's, within the strips' own scatter."""
    from helpers import run_to_files
    from workbench import analysis
    from workbench.measure import areas_in_rectangles

    d = 0.0036   # the mean diameter
    out = {}
    for periodic in (False, True):
        f = run_to_files(tmp_path / f"p{int(periodic)}", _pour_tree(periodic))
        p = analysis.packing_from_arrays(f.final)
        top = float(np.min(analysis.surface_profile(p)["height"]))
        edges = np.linspace(0.0, 0.06, int(round(0.06 / (d / 2))) + 1)   # strips about d/2 wide, wall to wall
        rects = [[x0, 2 * d, x1, top - 2 * d] for x0, x1 in zip(edges[:-1], edges[1:])]
        phi = areas_in_rectangles(p.outlines, p.position, p.angle, rects, period=p.period) / (
            (edges[1] - edges[0]) * (top - 4 * d))
        out[periodic] = phi
    walled, periodic = out[False], out[True]
    mid = slice(len(walled) // 3, 2 * len(walled) // 3)
    note = f"walled strips {np.round(walled, 3).tolist()}, periodic {np.round(periodic, 3).tolist()}"
    bulk_w, sigma_w = float(np.mean(walled[mid])), float(np.std(walled[mid]))
    assert 0.5 * (walled[0] + walled[-1]) < bulk_w - 3 * sigma_w, note   # the walls' depleted strips
    bulk, scatter = float(np.mean(periodic)), float(np.std(periodic))
    assert abs(0.5 * (periodic[0] + periodic[-1]) - bulk) < 3 * scatter, note   # the seam is bulk
    assert scatter < 2 * float(np.std(walled[mid])) + 0.02, note


def test_the_lammps_deck_of_a_periodic_bed_wraps_x(tmp_path):
    """The deck's system: boundary p fm p, its data file's x bounds the period [0, L]; no side-wall fix."""
    import re

    from test_export import config_only_run, deck_tree
    from workbench.exports import export_run

    tree = deck_tree("pour")
    tree["container"] = {"width": 0.08, "height": 0.2, "walls": ["floor"], "periodic": ["x"]}
    paths = export_run(config_only_run(tmp_path / "deck", tree), "lammps-deck")
    deck = next(q for q in paths if q.name == "in.deck.lammps").read_text()
    data = next(q for q in paths if q.name == "deck.data").read_text()
    assert re.search(r"^boundary +p fm p\b", deck, re.M)
    assert re.search(r"^0(\.0)? 0\.08 xlo xhi$", data, re.M)
    assert "xplane" not in deck


def test_serial_threads_and_launches_step_a_periodic_bed_to_the_same_bits(ti_cpu):
    """The three ways to step share the wrapped grid and the minimum images: one state, bit for bit
    (a fixed step, the same for the three)."""
    pos, radii = _seam_bed(5, n=40)
    vel = np.random.default_rng(9).normal(0.0, 0.2, pos.shape) + [1.0, 0.0]   # drifting across the seam
    states = {}
    for stepping in ("serial", "threads", "launches"):
        run = _disk_run(pos, vel, radii, W, True, friction=0.4, gravity=(0.0, -9.81), walls=["floor"],
                        contact={"tangential": "mindlin"}, engine={"stepping": stepping}, timestep={"dt": 2e-6})
        assert run.world.stepping == stepping
        run.world.step(3000)
        states[stepping] = run.world.state()
    assert np.any(np.abs(states["serial"]["cluster_position"][:, 0] - pos[:, 0]) > W / 2), "none crossed"
    for stepping in ("threads", "launches"):
        for key, value in states["serial"].items():
            np.testing.assert_array_equal(states[stepping][key], value, err_msg=f"{stepping}: {key}")
