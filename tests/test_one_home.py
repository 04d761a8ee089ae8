"""Each value has one home: final.npz's layout is the one its writer and every reader use.

No Taichi needed: beds are built in NumPy and the arrays written and read back.
"""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from workbench import finalnpz, preset, rundir
from workbench.bed import build_bed, element_positions
from workbench.errors import PresetError
from workbench.exports import load_final

ROOT = Path(__file__).parents[1]


def _written(tmp_path: Path, name: str = "tiny_ica.yaml") -> tuple[dict, Path]:
    """final.npz of a preset's bed as built (at rest, two engine contacts), written and its path."""
    p = preset.load(ROOT / "presets" / name)
    bed = build_bed(p)
    state = {"cluster_position": bed.position, "cluster_angle": bed.angle, "cluster_velocity": bed.velocity,
             "cluster_omega": bed.omega, "element_coat": np.zeros(bed.n_elements),
             "element_position": element_positions(bed.topology, bed.position, bed.angle)}
    contacts = ([[0, 1], [2, -1]], [[1.0, 2.0], [0.0, -3.0]], [[0.1, 0.2], [0.3, 0.0]])
    arrays = rundir.final_arrays(bed, state, 0.5, p, contacts)
    path = tmp_path / "final.npz"
    rundir.write_final(path, arrays)
    return arrays, path


def test_a_run_writes_exactly_the_layout_and_load_final_reads_all_of_it(tmp_path):
    arrays, path = _written(tmp_path)
    assert list(arrays) == list(finalnpz.WRITTEN_LAYOUT), "the writer's keys, in the layout's order"
    dims = {"n": len(arrays["cluster_position"]), "m": len(arrays["element_position"]),
            "k": len(arrays["walls"]), "c": 2}
    for key, layout in finalnpz.WRITTEN_LAYOUT.items():
        assert np.shape(arrays[key]) == tuple(dims.get(d, d) for d in layout), key
        kind = np.integer if key in finalnpz.INTEGER_KEYS else np.str_ if key in finalnpz.STRING_KEYS \
            else np.floating
        assert np.issubdtype(np.asarray(arrays[key]).dtype, kind), (key, np.asarray(arrays[key]).dtype)
    loaded = load_final(path)
    assert list(loaded) == list(finalnpz.WRITTEN_LAYOUT), "load_final returns every array the run wrote"
    for key in finalnpz.WRITTEN_LAYOUT:
        assert np.array_equal(loaded[key], arrays[key]), key


def test_a_file_group_from_a_final_npz_lacking_an_array_is_one_preset_error(tmp_path):
    arrays, path = _written(tmp_path, "tiny_disks.yaml")
    del arrays["cluster_semi_axes"]
    np.savez(path, **arrays)
    p = preset.from_tree({"grains": [{"placement": "file", "from_run": str(tmp_path)}]})
    with pytest.raises(PresetError) as info:
        build_bed(p)
    msg = str(info.value)
    assert "grains[0].from_run" in msg and "cluster_semi_axes" in msg and "\n" not in msg, msg


def test_a_file_group_reloads_the_written_bed_exactly(tmp_path):
    arrays, _ = _written(tmp_path, "tiny_disks.yaml")
    bed = build_bed(preset.from_tree({"grains": [{"placement": "file", "from_run": str(tmp_path)}]}))
    assert np.array_equal(bed.position, arrays["cluster_position"])
    assert np.array_equal(bed.topology.element_radius, arrays["element_radius"])


def _literal_margin_defaults(tree: ast.AST) -> list[int]:
    """Lines where a `margin` parameter or a `--margin` flag has a number for its default."""
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.Lambda)):
            a = node.args
            pairs = list(zip(a.args[len(a.args) - len(a.defaults):], a.defaults)) + list(zip(a.kwonlyargs, a.kw_defaults))
            lines += [d.lineno for arg, d in pairs if arg.arg == "margin" and isinstance(d, ast.Constant)]
        if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "add_argument" and node.args \
                and isinstance(node.args[0], ast.Constant) and node.args[0].value == "--margin":
            lines += [k.value.lineno for k in node.keywords if k.arg == "default" and isinstance(k.value, ast.Constant)]
    return lines


def test_the_default_window_margin_is_written_once():
    """analysis.DEFAULT_MARGIN is the default window's margin in grain sizes: no function's
    `margin` parameter and no `--margin` flag writes the number again."""
    offenders = [f"{path.relative_to(ROOT)}:{line}" for path in sorted((ROOT / "workbench").rglob("*.py"))
                 for line in _literal_margin_defaults(ast.parse(path.read_text()))]
    assert not offenders, f"a margin default written beside analysis.DEFAULT_MARGIN: {offenders}"


@pytest.mark.parametrize("young", [6.5e6, 6.5e8])
def test_ica_coats_are_coat_factor_times_the_analytic_column_overlap_per_radius(young):
    """d_c / r = coat_factor x delta_max / r with ICA Eq. (6)-(7) corrected (PHYSICS.md): Hertz
    between like disks, R* = r/2, under F = 2/3 pi r^2 rho D g, gives delta / r =
    (3 sqrt 2 (2/3) pi rho D g / (4 Y*))^(2/3), Y* = Y / (2 (1 - nu^2)), the same for every r;
    the full coat of each element is that ratio x its radius."""
    from workbench import protocols
    p = preset.load(ROOT / "presets" / "tiny_ica.yaml", [f"protocol.ica.young={young}"])
    proto = protocols.make_protocol(p)
    bed = build_bed(p, proto.clearance_ratio)
    proto.prepare(bed)
    m, g = p.material, float(np.hypot(*p.gravity))
    y_eff = young / (2.0 * (1.0 - m.poisson ** 2))
    per_radius = (3.0 * np.sqrt(2.0) * (2.0 / 3.0) * np.pi * m.density * proto.depth * g / (4.0 * y_eff)) ** (2.0 / 3.0)
    assert proto.ratio == pytest.approx(p.protocol.ica.coat_factor * per_radius, rel=1e-12)
    assert np.allclose(proto.full_coat, proto.ratio * bed.topology.element_radius, rtol=1e-15, atol=0)


def test_analyze_help_states_the_analysis_own_defaults():
    """`workbench analyze --help` gives the margin and g(r) defaults from workbench.analysis."""
    from workbench import analysis
    from workbench.cli import build_parser
    sub = build_parser()._subparsers._group_actions[0].choices["analyze"]
    helps = {a.dest: a.help % {"default": a.default} for a in sub._actions if a.help}
    assert f"(default {analysis.DEFAULT_MARGIN:g})" in helps["margin"]
    assert f"(default {analysis.RDF_BIN:g})" in helps["rdf_bin"]
    assert f"(default {analysis.RDF_MAX:g};" in helps["rdf_max"]


@pytest.mark.parametrize("name", ["tiny_disks.yaml", "tiny_ica.yaml"])
def test_the_analysis_rebuilds_the_beds_own_outlines(tmp_path, name):
    """Outlines rebuilt from final.npz alone are the bed's, vertex for vertex (shapes.OUTLINE_VERTICES
    each), so a packing fraction measured on either is the same number."""
    from workbench import analysis, shapes
    arrays, _ = _written(tmp_path, name)
    bed = build_bed(preset.load(ROOT / "presets" / name))
    rebuilt = analysis.packing_from_arrays(arrays).outlines
    for c in range(bed.n_clusters):
        ours = bed.outlines[bed.cluster_group[c]] * bed.outline_scale[c]
        theirs = rebuilt.polygons[rebuilt.index[c]] * rebuilt.scale[c]
        assert ours.shape == (shapes.OUTLINE_VERTICES, 2)
        assert np.allclose(theirs, ours, rtol=0, atol=1e-15 * float(np.max(np.abs(ours)))), c


def test_element_positions_turn_each_offset_by_its_clusters_angle(tmp_path):
    """A quarter turn carries the body-frame offset (x, 0) to (0, x); a disk's element is its centre."""
    bed = build_bed(preset.load(ROOT / "presets" / "tiny_ica.yaml"))
    topo, n = bed.topology, bed.n_clusters
    centre = np.tile([[0.25, 0.5]], (n, 1))
    got = element_positions(topo, centre, np.full(n, np.pi / 2))
    off = topo.element_offset
    assert np.allclose(off[:, 1], 0.0) and np.ptp(off[:, 0]) > 0, "ellipse elements lie on the body x axis"
    assert np.allclose(got, np.stack([0.25 - off[:, 1], 0.5 + off[:, 0]], axis=1), rtol=0, atol=1e-15)
    assert np.array_equal(element_positions(topo, centre, np.zeros(n)), centre[topo.element_cluster] + off)


def test_a_finished_run_is_reused_only_for_the_same_resolved_preset(tmp_path):
    """compare/batch reuse a run folder whose config.resolved.yaml (rundir.write_config's, header
    and all) is the preset resolved; one override apart, they run it again."""
    from workbench.compare import _finished
    p = preset.load(ROOT / "presets" / "tiny_disks.yaml")
    rundir.write_config(tmp_path / "config.resolved.yaml", p)
    rundir.write_summary(tmp_path / "summary.json", {"preset": p.name, "packing_fraction": 0.8})
    assert _finished(tmp_path, p) == {"preset": p.name, "packing_fraction": 0.8}
    assert _finished(tmp_path, preset.load(ROOT / "presets" / "tiny_disks.yaml", ["seed=12345"])) is None


def test_the_expected_packing_is_written_once():
    """The packing fraction assumed to estimate a bed's depth before it packs (protocols.base's
    DEFAULT_PACKING, the default of protocol.ica.expected_packing too) is one number in the code."""
    from workbench.protocols.base import DEFAULT_PACKING
    places = [f"{path.relative_to(ROOT)}:{node.lineno}" for path in sorted((ROOT / "workbench").rglob("*.py"))
              for node in ast.walk(ast.parse(path.read_text()))
              if isinstance(node, ast.Constant) and type(node.value) is float and node.value == DEFAULT_PACKING]
    assert len(places) == 1, f"{DEFAULT_PACKING} written at {places}"
    from workbench.protocols import make_protocol
    p = preset.from_tree({"grains": [{"radius": 0.001}], "protocol": {"kind": "ica"}})
    assert p.protocol.ica.expected_packing is None and make_protocol(p).default_packing() == DEFAULT_PACKING
