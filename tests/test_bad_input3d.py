"""Bad input in a 3-D preset: one line naming the key (or file), the value and what is allowed,
exit 2, no traceback, and a run folder that already holds a finished run left as it was."""
import copy
import hashlib

import pytest
import yaml

from workbench import cli, preset
from workbench.bed import build_bed
from workbench.errors import PresetError


def tree3d(**sections):
    """40 spheres of 2 mm in a 20 x 20 x 40 mm box."""
    tree = {"name": "bad3d", "dimension": 3, "seed": 1,
            "container": {"shape": "box", "width": 0.02, "depth": 0.02, "height": 0.04},
            "grains": [{"shape": "sphere", "count": 10, "radius": 0.002}],
            "stop": {"max_time": 0.001}}
    tree.update(copy.deepcopy(sections))
    return tree


def _one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _digest(folder) -> dict:
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(folder.iterdir())}


OBLATE = {"shape": "oblate", "count": 1, "semi_axes": [0.003, 0.0015]}
PROLATE = {"shape": "prolate", "count": 10, "semi_axes": [0.003, 0.0015]}
RAIN = {"shape": "sphere", "count": 10, "radius": 0.002, "placement": "rain", "rain": {"rate": 1000.0}}

# (what, preset sections, key, words of what is allowed): refused by the preset before a bed is built
BAD_PRESET_3D = [
    # a count past any bed: numpy asked for 8 TB before the lattice's fit check
    ("a trillion spheres", {"grains": [{"shape": "sphere", "count": 10 ** 12, "radius": 0.002}]},
     "grains[0].count", "in [1, 10000000]"),
    # 1 + 2 K (K + 1) spheres a grain: K = 99 asked union_moments for tens of GB
    ("oblate rings 99", {"grains": [dict(OBLATE, rings=99)]}, "grains[0].rings", "in [1, 20]"),
    ("oblate rings 21", {"grains": [dict(OBLATE, rings=21)]}, "grains[0].rings", "in [1, 20]"),
    # the type error names the whole range, as the range error does
    ("prolate elements as text", {"grains": [dict(PROLATE, elements="five")]}, "grains[0].elements",
     "must be an integer in [3, 99]"),
    ("rings as text", {"grains": [dict(OBLATE, rings="3")]}, "grains[0].rings", "must be an integer in [1, 20]"),
    # a funnel key of the wrong type is named, not the whole mapping
    ("a funnel angle as text", {"container": {"shape": "cylinder", "radius": 0.012, "height": 0.05,
                                              "funnel": {"half_angle": "steep", "outlet": 0.004}}},
     "container.funnel.half_angle", "degrees from the axis"),
    ("a funnel outlet as a list", {"container": {"shape": "cylinder", "radius": 0.012, "height": 0.05,
                                                 "funnel": {"half_angle": 30, "outlet": [0.004]}}},
     "container.funnel.outlet", "the outlet's radius, m"),
    # gravity as text: a magnitude or the components, not only "a positive number"
    ("gravity as text", {"gravity": "down"}, "gravity", "[gx, gy, gz]"),
    # the deck rebuilds 2-D protocols only: refused after the whole run before
    ("lammps-deck on a 3-D run", {"output": {"exports": ["csv", "lammps-deck"]}}, "output.exports",
     "lammps-deck exports dimension 2 runs only; dimension 3: lammps, vtk, csv, liggghts"),
]


@pytest.mark.parametrize("what,sections,key,allowed", BAD_PRESET_3D, ids=[b[0] for b in BAD_PRESET_3D])
def test_bad_3d_keys_say_which_in_one_line(what, sections, key, allowed):
    with pytest.raises(PresetError) as info:
        preset.from_tree(tree3d(**sections), "bad3d.yaml")
    e = info.value
    assert e.key == key, (what, str(e))
    assert allowed in e.allowed, (what, str(e))
    assert len(str(e).splitlines()) == 1 and str(e).startswith(f"bad3d.yaml: {key} = ")


# a floor narrower than one grain: the preset's key (width or depth), not the bed's container.hi
FLOOR_TOO_NARROW = [
    ("a box narrower than a grain", {"container": {"shape": "box", "width": 0.003, "depth": 0.02, "height": 0.04}},
     "container.width", 0.003),
    ("a box shallower than a grain", {"container": {"shape": "box", "width": 0.02, "depth": 0.003, "height": 0.04}},
     "container.depth", 0.003),
    ("a periodic box narrower than a grain", {"container": {"shape": "box", "width": 0.003, "depth": 0.02,
                                                            "height": 0.04, "periodic": ["x", "y"]}},
     "container.width", 0.003),
    ("grains wider than the box", {"grains": [{"shape": "sphere", "count": 10, "radius": 0.02}]},
     "container.width", 0.02),
]


@pytest.mark.parametrize("what,sections,key,value", FLOOR_TOO_NARROW, ids=[b[0] for b in FLOOR_TOO_NARROW])
def test_a_floor_narrower_than_a_grain_names_the_preset_key(what, sections, key, value):
    with pytest.raises(PresetError) as info:
        build_bed(preset.from_tree(tree3d(**sections), "bad3d.yaml"))
    e = info.value
    assert e.key == key and e.value == value, (what, str(e))
    assert "at least one grain of pitch" in e.allowed and len(str(e).splitlines()) == 1


@pytest.mark.parametrize("shape,axes,an", [("ellipsoid", [0.003, 0.002], "an ellipsoid group"),
                                            ("oblate", [0.003, 0.003], "an oblate group"),
                                            ("prolate", [0.001, 0.003], "a prolate group")])
def test_the_semi_axes_line_reads(shape, axes, an):
    with pytest.raises(PresetError) as info:
        preset.from_tree(tree3d(grains=[{"shape": shape, "count": 2, "semi_axes": axes}]), "bad3d.yaml")
    assert info.value.key == "grains[0].semi_axes" and info.value.allowed.startswith(f"{an} needs semi_axes ")


# lengths not in m (a box of 200 for 200 mm): the lattice's layer of 2e9 sites, and the engine's grid
# of as many cells, asked for tens of GB
CONTAINER_OUT_OF_SCALE = [
    ("a box in mm", {"container": {"shape": "box", "width": 200, "depth": 200, "height": 0.04}},
     "container.width", 200),
    ("a tall box in mm", {"container": {"shape": "box", "width": 0.02, "depth": 0.02, "height": 40000}},
     "container.height", 40000),
    ("a cylinder in mm", {"container": {"shape": "cylinder", "radius": 150.0, "height": 0.05}},
     "container.radius", 150.0),
    ("grains of 1e-300 m", {"grains": [{"shape": "sphere", "count": 10, "radius": 1e-300}]},
     "container.height", 0.04),
]


@pytest.mark.parametrize("what,sections,key,value", CONTAINER_OUT_OF_SCALE, ids=[b[0] for b in CONTAINER_OUT_OF_SCALE])
def test_a_container_out_of_scale_with_its_grains_is_one_line(what, sections, key, value):
    from workbench.bed3d import CELLS_MAX
    with pytest.raises(PresetError) as info:
        build_bed(preset.from_tree(tree3d(**sections), "bad3d.yaml"))
    e = info.value
    assert e.key == key and e.value == value, (what, str(e))
    assert f"at most {CELLS_MAX:.0e}" in e.allowed and "in m" in e.allowed, (what, str(e))
    assert len(str(e).splitlines()) == 1


def test_a_container_of_cells_max_grain_diameters_still_builds():
    """The bound is on the container's volume in cubes of the largest grain's diameter d: a
    container just inside it builds (the lattice's few layers only)."""
    from workbench.bed3d import CELLS_MAX
    d = 0.004
    side = 0.999 * CELLS_MAX / (2.5 * 10) * d      # 2.5 diameters deep, 10 tall
    bed = build_bed(preset.from_tree(tree3d(container={"shape": "box", "width": side, "depth": d * 2.5,
                                                       "height": 10 * d}), "ok.yaml"))
    assert bed.n_clusters == 10


def test_the_largest_rings_and_count_still_validate():
    """The bounds are the largest values taken, not below them."""
    p = preset.from_tree(tree3d(grains=[dict(OBLATE, rings=20)]), "ok.yaml")
    assert p.grains[0].rings == 20
    p = preset.from_tree(tree3d(grains=[{"shape": "sphere", "count": 10 ** 7, "radius": 0.002}]), "ok.yaml")
    assert p.grains[0].count == 10 ** 7


def test_a_3d_only_export_in_a_2d_preset_says_which_in_one_line():
    """liggghts writes a 3-D run's multisphere templates: a 2-D preset naming it is refused before the run."""
    tree = {"grains": [{"radius": 0.002, "count": 5}], "output": {"exports": ["liggghts"]}}
    with pytest.raises(PresetError) as info:
        preset.from_tree(tree, "bad2d.yaml")
    e = info.value
    assert e.key == "output.exports" and e.value == ["liggghts"], str(e)
    assert "dimension 3" in e.allowed and "lammps, vtk, csv, lammps-deck" in e.allowed, str(e)
    assert len(str(e).splitlines()) == 1


# rain regions that hold no grain of the group: the run's one line, without the insertion warning first
RAIN_NO_ROOM = [
    ("a region thinner than a grain", tree3d(grains=[dict(RAIN, rain={"rate": 1000.0, "region":
                                                                      [0, 0.02, 0, 0.02, 0.03, 0.0301]})])),
    ("a region narrower than a grain", tree3d(grains=[dict(RAIN, rain={"rate": 1000.0, "region":
                                                                       [0.01, 0.011, 0.01, 0.011, 0.03, 0.04]})])),
    ("a region outside the cylinder's mantle",
     tree3d(container={"shape": "cylinder", "radius": 0.012, "height": 0.05},
            grains=[dict(RAIN, rain={"rate": 1000.0, "region": [0.009, 0.012, 0.009, 0.012, 0.03, 0.04]})])),
]


@pytest.mark.parametrize("what,tree", RAIN_NO_ROOM, ids=[b[0] for b in RAIN_NO_ROOM])
def test_a_rain_region_without_room_is_one_line(what, tree, tmp_path, capsys):
    path = tmp_path / "rain.yaml"
    path.write_text(yaml.safe_dump(tree))
    out = tmp_path / "run"
    assert cli.main(["run", str(path), "--no-render", "--set", "stop.max_time=0.001", "--out", str(out)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"workbench run: {path}: grains[0].rain.region = "), line
    assert "fits in the region" in line, line


def test_a_bad_set_on_a_finished_run_leaves_it_as_it_was(tmp_path, capsys):
    """--out holding a finished run: an override refused (at load, or one only a run's end would
    have refused) writes nothing there."""
    path = tmp_path / "ok.yaml"
    path.write_text(yaml.safe_dump(tree3d()))
    out = tmp_path / "run"
    assert cli.main(["run", str(path), "--no-render", "--out", str(out)]) == 0
    before = _digest(out)
    assert {"config.resolved.yaml", "final.npz", "summary.json", "timeseries.csv"} <= set(before)
    capsys.readouterr()
    for bad, key in (("grains.0.radius=-0.002", "grains[0].radius"),
                     ("container.periodic=[z]", "container.periodic"),
                     ("output.exports=[lammps-deck]", "output.exports"),
                     ("grains.0.count=100000", "grains[0].count"),     # refused by the bed's build
                     ("container.height=40000", "container.height")):   # mm: past CELLS_MAX
        assert cli.main(["run", str(path), "--no-render", "--set", bad, "--out", str(out)]) == 2, bad
        line = _one_line(capsys.readouterr().err)
        assert f": {key} = " in line, line
        assert _digest(out) == before, bad


@pytest.mark.parametrize("checkpoint", [False, True], ids=["without a checkpoint", "with a checkpoint"])
def test_a_refused_resume_leaves_the_run_folder_as_it_was(checkpoint, tmp_path, capsys):
    """--resume with another configuration (or with no checkpoint to resume) is refused in one line
    before config.resolved.yaml is written: the folder's files still describe its run."""
    path = tmp_path / "ok.yaml"
    path.write_text(yaml.safe_dump(tree3d(checkpoint={"every": 1e-9, "enabled": checkpoint})))
    out = tmp_path / "run"
    assert cli.main(["run", str(path), "--no-render", "--out", str(out)]) == 0
    before = _digest(out)
    assert ("checkpoint.npz" in before) == checkpoint
    capsys.readouterr()
    assert cli.main(["run", str(path), "--no-render", "--resume", "--set", "material.friction=0.3",
                     "--out", str(out)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("workbench run: --resume: ") and \
        ("another configuration" if checkpoint else "no checkpoint") in line, line
    assert _digest(out) == before


@pytest.mark.parametrize("override,key", [("material.young=nan", "material.young"),
                                          ("stop.max_time=inf", "stop.max_time"),
                                          ("container.width=inf", "container.width"),
                                          ("container.height=1e999", "container.height"),
                                          ("material.friction=-inf", "material.friction"),
                                          ("grains.0.radius=[nan, 0.002]", "grains[0].radius")])
def test_a_number_given_as_text_must_be_finite(override, key, tmp_path, capsys):
    """--set values are YAML: nan, inf and 1e999 arrive as text, float() reads them as nan and inf;
    they are refused as the file's .nan and .inf are."""
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump(tree3d()))
    assert cli.main(["validate", str(path), "--set", override]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"workbench validate: {path}: {key} = ") and "(finite)" in line, line


# lengths whose volume or inertia (L^3, rho L^5) leave float64: a clump's spheres, a spheroid's axes
@pytest.mark.parametrize("line,says", [("0,0,0,1e-300", "r = 1e-300"), ("0,0,0,1e300", "r = 1e+300"),
                                       ("1e200,0,0,0.001", "x = 1e+200")])
def test_a_clump_of_lengths_out_of_float_range_is_one_line(line, says, tmp_path):
    from workbench.shapes3d import LENGTH_RANGE
    clump = tmp_path / "c.csv"
    clump.write_text(f"x,y,z,r\n{line}\n")
    with pytest.raises(PresetError) as info:
        build_bed(preset.from_tree(tree3d(grains=[{"shape": "clump", "count": 2, "file": str(clump)}]), "bad3d.yaml"))
    e = info.value
    assert e.key == "grains[0].file" and f"{clump}:2: {says}" in e.allowed, str(e)
    assert f"{LENGTH_RANGE[0]:g} to {LENGTH_RANGE[1]:g} m" in e.allowed and len(str(e).splitlines()) == 1


@pytest.mark.parametrize("shape,axes", [("prolate", [1e-300, 1e-301]), ("ellipsoid", [1e300, 1e299, 1e298])])
def test_semi_axes_out_of_float_range_are_one_line(shape, axes):
    from workbench.shapes3d import LENGTH_RANGE
    with pytest.raises(PresetError) as info:
        build_bed(preset.from_tree(tree3d(grains=[{"shape": shape, "count": 2, "semi_axes": axes}]), "bad3d.yaml"))
    e = info.value
    assert e.key == "grains[0].semi_axes" and e.value == axes, str(e)
    assert f"{LENGTH_RANGE[0]:g} to {LENGTH_RANGE[1]:g} m" in e.allowed and len(str(e).splitlines()) == 1


def test_an_explicit_grain_on_a_lattice_grain_is_one_line():
    """An explicit grain where the lattice tower stands a grain: refused with the preset, as an
    overlap with another explicit grain is (the run stopped as unphysical at t = 0 before)."""
    tree = tree3d(grains=[{"shape": "sphere", "count": 5, "radius": 0.002}])
    site = build_bed(preset.from_tree(tree, "ok.yaml")).position[0].tolist()
    tree["grains"].append({"shape": "sphere", "count": 1, "radius": 0.002, "placement": "explicit",
                           "positions": [site]})
    with pytest.raises(PresetError) as info:
        build_bed(preset.from_tree(tree, "bad3d.yaml"))
    e = info.value
    assert e.key == "grains[1].positions[0]" and e.value == site, str(e)
    assert e.allowed.startswith("overlaps grains[0]") and "by 2 x the smaller radius" in e.allowed, str(e)
    assert len(str(e).splitlines()) == 1
    tree["grains"][1]["positions"] = [[site[0], site[1], site[2] + 1.6 * 0.002]]    # 0.4 r: allowed
    assert build_bed(preset.from_tree(tree, "ok.yaml")).n_clusters == 6
