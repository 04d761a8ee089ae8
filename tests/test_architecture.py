"""The seams of the code: the protocol registry and stage plans, the one law model, the export
registry, and documented defaults that match the code (no Taichi needed)."""
from __future__ import annotations

import ast
import dataclasses
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench import physics, preset, protocols
from workbench.bed import build_bed
from workbench.exports import FORMATS
from workbench.laws import contact_laws
from workbench.protocols import STAGE_NAMES, Ramp
from workbench.protocols.base import DEFAULT_PACKING
from workbench.render import STAGE_COLORS

ROOT = Path(__file__).parents[1]


def _plan(name: str, *overrides: str):
    p = preset.load(ROOT / "presets" / name, list(overrides))
    proto = protocols.make_protocol(p)
    bed = build_bed(p, proto.clearance_ratio)
    proto.prepare(bed)
    return p, proto, bed


def test_every_preset_kind_has_a_registered_protocol_and_every_stage_a_colour():
    assert set(protocols.KINDS) == {"pour", "saa", "ica", "ica+saa", "compress"}
    for kind, cls in protocols.REGISTRY.items():
        assert cls.kind == kind
    assert set(STAGE_COLORS) == set(STAGE_NAMES), "the renderer colours exactly the stages plans use"
    from workbench.render import COLOR_MODES
    for mode in COLOR_MODES:      # every colour mode the renderer has is a valid preset value
        preset.from_tree({"grains": [{"radius": 0.001}], "render": {"color": mode}})


def test_no_module_outside_protocols_tests_the_kind_string():
    """Adding a protocol is one module: nothing else may branch on protocol.kind's value."""
    offenders = []
    for path in (ROOT / "workbench").rglob("*.py"):
        if "protocols" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare):
                names = {c.value for c in [node.left, *node.comparators]
                         if isinstance(c, ast.Constant) and isinstance(c.value, str)}
                names |= {e.value for c in node.comparators if isinstance(c, (ast.Tuple, ast.List, ast.Set))
                          for e in c.elts if isinstance(e, ast.Constant)}
                if names & {"saa", "ica", "ica+saa"}:
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not offenders, offenders


def test_saa_plan_ramps_gravity_then_holds():
    p, proto, _ = _plan("tiny_saa.yaml")
    ramp, hold = proto.plan
    s = p.protocol.saa
    assert (ramp.name, hold.name) == ("ramp", "hold") and hold.final and not ramp.final
    assert isinstance(ramp.gravity, Ramp) and ramp.end.at == s.ramp_time
    assert ramp.gravity.at(0.0) == s.gravity_factor and ramp.gravity.at(s.ramp_time) == 1.0
    assert ramp.gravity.at(0.5 * s.ramp_time) == pytest.approx(0.5 * (s.gravity_factor + 1.0))
    assert ramp.dt_gravity == hold.dt_gravity == s.gravity_factor, "dt assumes the ramp's largest gravity"
    assert proto.max_gravity_factor == s.gravity_factor


def test_ica_plan_sizes_the_coats_once_from_eq_6_7():
    p, proto, bed = _plan("tiny_ica.yaml")
    m, c = p.material, p.protocol.ica
    depth = float(np.sum(bed.cluster_area)) / (p.container.width * (c.expected_packing or DEFAULT_PACKING))
    assert proto.depth == pytest.approx(depth, rel=1e-12)
    ratio = c.coat_factor * physics.column_overlap(1.0, m.density, depth, 9.81, c.young or m.young, m.poisson)
    assert proto.ratio == pytest.approx(ratio, rel=1e-12)
    assert np.allclose(proto.full_coat, ratio * bed.topology.element_radius, rtol=1e-12)
    coated, released = proto.plan
    assert coated.coat == 1.0 and released.coat == 0.0 and released.final
    assert coated.restitution == c.restitution and released.restitution == m.restitution
    v_drop = math.sqrt(2 * 9.81 * ratio * depth)
    assert released.v_expected == pytest.approx(max(v_drop, 0.01), rel=1e-12)


def test_ica_shrink_and_ica_saa_plans():
    _, proto, _ = _plan("tiny_ica.yaml", "protocol.ica.removal=shrink", "protocol.ica.shrink_time=0.1")
    assert [st.name for st in proto.plan] == ["coated", "shrinking", "released"]
    shrink = proto.plan[1]
    assert shrink.coat_at(0.0) == 1.0 and shrink.coat_at(0.05) == pytest.approx(0.5) and shrink.coat_at(0.2) == 0.0
    p, proto, _ = _plan("tiny_ica.yaml", "protocol.kind=ica+saa", "protocol.saa.ramp_time=0.2")
    coated = proto.plan[0]
    assert coated.end.not_before == 0.2, "the release waits for the ramp's end"
    assert isinstance(coated.gravity, Ramp) and coated.gravity.start == p.protocol.saa.gravity_factor


def test_one_law_model_walls_follow_the_grains_unless_given_their_own():
    p = preset.load(ROOT / "presets" / "tiny_disks.yaml",
                    ["container.material.young=1e9", "container.material.restitution=0.5"])
    m = p.material
    laws = contact_laws(m, p.container.material, p.contact, m.young, m.restitution)
    assert laws.pair.y_eff == pytest.approx(physics.effective_young(m.young, m.poisson, m.young, m.poisson))
    assert laws.wall.y_eff == pytest.approx(physics.effective_young(m.young, m.poisson, 1e9, m.poisson))
    assert laws.wall.beta == pytest.approx(physics.beta_of_restitution(0.5))
    assert laws.pair.beta == pytest.approx(physics.beta_of_restitution(m.restitution))
    soft = contact_laws(m, preset.WallMaterial(), p.contact, 1e5, 0.02)
    assert soft.wall.y_eff == soft.pair.y_eff == physics.effective_young(1e5, m.poisson, 1e5, m.poisson), \
        "walls without their own modulus follow the stage's (a softened ICA stage softens them too)"
    assert soft.wall.restitution == soft.pair.restitution == 0.02


def test_export_formats_are_one_list():
    tree = preset.read_tree(ROOT / "presets" / "tiny_disks.yaml")
    tree["output"] = {"exports": ["nope"]}
    with pytest.raises(preset.PresetError, match="output.exports.*" + ", ".join(FORMATS)):
        preset.from_tree(tree, "<test>")
    help_text = subprocess.run([sys.executable, "-m", "workbench", "export", "--help"],
                               capture_output=True, text=True).stdout
    for name in FORMATS:
        assert name in help_text


def _doc_numbers(doc: str) -> list[float]:
    return [float(x.replace(" ", "")) for x in re.findall(r"\d+(?: \d{3})*(?:\.\d+)?", doc)]


def test_documented_defaults_are_the_defaults_the_code_applies(ti_cpu):
    """`validate --keys` says what an unset key means; the engine options of a run are exactly that."""
    from workbench.run import Run
    docs = {line.split(" = ")[0]: line.split(": ", 1)[1] for line in preset.docs()}
    skin_doc, slots_doc, serial_doc = docs["neighbour.skin"], docs["neighbour.max_per_element"], \
        docs["engine.serial_below"]
    assert "mean element radius" in skin_doc and "several elements" in slots_doc
    (factor,) = [x for x in _doc_numbers(skin_doc) if x < 1]
    multi, single = _doc_numbers(slots_doc)
    (serial,) = [x for x in _doc_numbers(serial_doc) if x > 100]
    for name, slots in (("tiny_disks.yaml", single), ("tiny_ica.yaml", multi)):
        run = Run(preset.load(ROOT / "presets" / name), None)
        opts, r = run.world.opts, run.bed.topology.element_radius
        assert opts.skin == pytest.approx(factor * float(np.mean(r)), rel=1e-12), name
        assert opts.max_neighbours == slots, name
        assert opts.serial_below == serial, name


def test_one_default_window_margin():
    """The preset's measure.margin, the analysis's and `workbench analyze --margin` agree."""
    from workbench import analysis
    from workbench.cli import build_parser
    args = build_parser().parse_args(["analyze", "somewhere"])
    assert preset.Measure().margin == analysis.DEFAULT_MARGIN == args.margin


def test_every_cli_option_has_help_and_version_prints():
    from workbench.cli import build_parser
    parser = build_parser()
    missing = []
    for action in parser._subparsers._group_actions[0].choices.items():
        name, sub = action
        for a in sub._actions:
            if a.dest != "help" and not a.help:
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}")
    assert not missing, missing
    out = subprocess.run([sys.executable, "-m", "workbench", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and re.match(r"workbench \d+\.\d+", out.stdout)


# The += on a field that may stay: reductions whose atomics are the point (reduce.py), a counter
# bumped once a rebuild, and the spin-count instrument (compiled only when asked for).
FIELD_AUGMENTED_ASSIGNMENTS = {("grid.py", "rebuild_count"), ("grid.py", "relayout_count"),
                               ("reduce.py", "e_trans"), ("reduce.py", "e_rot"),
                               ("threads.py", "barrier_spins")}


def test_no_field_augmented_assignment_in_the_stepping_code():
    """In a parallel loop (the threads' kernel is one) Taichi compiles `field[i] += x` to an
    atomic, a compare-and-swap loop for each f64 component: one such line in the pair pass made
    the threaded kernel 14-18 % slower on one thread than the serial one. Writes a single thread
    owns are a load and a store instead; this lists every `self.<field>[...] op= ...` in fields/."""
    found = set()
    for path in sorted((ROOT / "fields").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Subscript):
                base = node.target.value
                if isinstance(base, ast.Attribute) and isinstance(base.value, ast.Name) and base.value.id == "self":
                    found.add((path.name, base.attr))
    assert found == FIELD_AUGMENTED_ASSIGNMENTS, (
        f"new: {sorted(found - FIELD_AUGMENTED_ASSIGNMENTS)}; gone: {sorted(FIELD_AUGMENTED_ASSIGNMENTS - found)}")


def _source_words() -> dict[Path, str]:
    return {p: p.read_text() for d in ("workbench", "fields", "tests", "bench") for p in (ROOT / d).rglob("*.py")}


def test_every_definition_is_used():
    """Every function, method and class in workbench/ and fields/ is named somewhere besides its own
    definition (a caller, a registry, a test): nothing defined only to lie unused."""
    sources = _source_words()
    everything = "\n".join(sources.values())
    unused = []
    for path, text in sources.items():
        if path.relative_to(ROOT).parts[0] not in ("workbench", "fields"):
            continue
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("__"):
                if len(re.findall(rf"\b{re.escape(node.name)}\b", everything)) < 2:
                    unused.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}")
    assert not unused, f"defined and never named elsewhere: {unused}"



def test_engine_options_carry_no_defaults_of_their_own():
    """The preset and fields.options' neighbour and stepping defaults are the product's; the
    engine's options are all resolved from them (workbench.engine.Engine.options), none defaulted again."""
    import dataclasses as dc
    from fields.options import EngineOptions
    defaulted = [f.name for f in dc.fields(EngineOptions)
                 if f.default is not dc.MISSING or f.default_factory is not dc.MISSING]
    assert not defaulted, f"EngineOptions defaults {defaulted}, a second home beside the preset's"


def test_neighbour_and_stepping_defaults_live_in_fields_options(ti_cpu, monkeypatch):
    """A run's unset neighbour.skin, neighbour.max_per_element and engine.serial_below are
    fields.options' SKIN_PER_RADIUS x mean radius, SLOTS_* and SERIAL_BELOW: changing the home
    changes the run."""
    from fields import options
    from workbench.run import Run
    monkeypatch.setattr(options, "SKIN_PER_RADIUS", 0.5)
    monkeypatch.setattr(options, "SLOTS_SINGLE", 40)
    monkeypatch.setattr(options, "SLOTS_MULTI", 120)
    monkeypatch.setattr(options, "SERIAL_BELOW", 777)
    for name, slots in (("tiny_disks.yaml", 40), ("tiny_ica.yaml", 120)):
        run = Run(preset.load(ROOT / "presets" / name), None)
        opts, r = run.world.opts, run.bed.topology.element_radius
        assert opts.skin == 0.5 * float(np.mean(r)), name
        assert (opts.max_neighbours, opts.serial_below) == (slots, 777), name


# --------------------------------------------------------------------- the import graph
def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_only(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the modules of workbench/ and fields/ it imports, read from the source (ast):
    every import statement, at the top or inside a function (a lazy import ties modules as
    firmly), except annotations-only ones under `if TYPE_CHECKING:`. `from P import m` is an
    arrow to the module P.m where there is one, else to P; importing a submodule is not counted
    as importing its package's __init__ (the package's face)."""
    files = [p for d in ("workbench", "fields") for p in sorted((root / d).rglob("*.py"))]
    modules = {_module_name(p, root): p for p in files}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found: set[str] = set()

        def visit(node):
            if _type_checking_only(node):
                return
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                for a in node.names:
                    found.add(f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base)
            for child in ast.iter_child_nodes(node):
                visit(child)
        visit(ast.parse(path.read_text()))
        graph[name] = {m for m in found if m in modules and m != name}
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan): each is a circle."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                out.append(sorted(part))
    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def test_import_cycle_finder_finds_a_planted_circle():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert import_cycles(graph) == [["a", "b", "c"]]
    assert import_cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_and_the_preset_layer_imports_no_protocol_export_or_action():
    graph = import_graph()
    assert "workbench.preset" in graph and "workbench.protocols.ica" in graph and "fields.world" in graph
    assert "workbench.preset" in graph["workbench.bed"], "the graph reads the imports it should"
    assert import_cycles(graph) == []
    above = ("workbench.protocols", "workbench.exports", "workbench.actions")
    upward = sorted(m for m in graph["workbench.preset"] if m.startswith(above))
    assert upward == [], f"workbench.preset imports {upward}: it learns their names through workbench.schema"
    assert graph["workbench.schema"] <= {"workbench.distributions"}, "the registry sits below the preset"
    assert "fields.world" not in graph["workbench.bed"], \
        "the bed is NumPy: its Topology is fields.options', not through the Taichi world"


def test_a_fresh_interpreter_validates_a_preset_through_the_registry_alone():
    """The preset layer imports no registrant: the registry imports them when it is first asked
    (a preset naming a protocol, an export and an action validates in a fresh interpreter), and
    the command line's parser imports none of them (`--help` stays cheap)."""
    code = ("import sys\n"
            "from workbench import preset\n"
            "above = ('workbench.protocols', 'workbench.exports', 'workbench.actions')\n"
            "before = [m for m in above if m in sys.modules]\n"
            "p = preset.from_tree({'grains': [{'radius': 0.001}], 'protocol': {'kind': 'ica+saa'},\n"
            "                      'output': {'exports': ['csv']}, 'schedule': [{'t': 0.1, 'action': 'release'}]})\n"
            "import workbench.cli\n"
            "print(before, p.protocol.kind, p.protocol.ica.coat_factor, p.protocol.saa.gravity_factor)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["[]", "ica+saa", "3.0", "10.0"]
    cli = subprocess.run([sys.executable, "-c", "import sys, workbench.cli; print(sorted(m for m in sys.modules if "
                          "m.startswith(('workbench.protocols', 'workbench.exports', 'workbench.actions'))))"],
                         capture_output=True, text=True, cwd=ROOT)
    assert cli.returncode == 0 and cli.stdout.strip() == "[]", cli.stdout + cli.stderr


def test_the_registry_knows_every_protocol_section_format_and_action():
    """Every name the preset checks against is registered by its owner (workbench.schema)."""
    from workbench import actions, schema
    assert schema.names("protocol.kind") == protocols.KINDS
    assert schema.names("output.exports") == tuple(FORMATS)
    assert schema.names("schedule[].action") == actions.NAMES
    assert [s.name for s in schema.protocol_sections()] == ["saa", "ica", "compress"]
    for kind, cls in protocols.REGISTRY.items():
        assert tuple(s.name for s in schema.sections_read_by(kind)) == cls.sections
    assert type(preset.Preset().protocol) is preset.ProtocolSection
    with pytest.raises(preset.PresetError, match=r"protocol.kind = 'nope': must be one of pour, saa, ica, ica\+saa"):
        preset.from_tree({"grains": [{"radius": 0.001}], "protocol": {"kind": "nope"}})
    with pytest.raises(preset.PresetError, match=r"protocol.saa.young_start = None: the stiffness variant"):
        preset.from_tree({"grains": [{"radius": 0.001}], "protocol": {"kind": "saa", "saa": {"variant": "stiffness"}}})
    preset.from_tree({"grains": [{"radius": 0.001}], "protocol": {"kind": "ica", "saa": {"variant": "stiffness"}}})
    with pytest.raises(preset.PresetError, match=r"schedule\[0\].value = 2: release takes no value"):
        preset.from_tree({"grains": [{"radius": 0.001}], "schedule": [{"t": 0.1, "action": "release", "value": 2}]})


# --------------------------------------------------------------------- whose state is whose
def foreign_state_access(root: Path = ROOT) -> list[str]:
    """Every place in workbench/ that touches another object's private member (`x._name`, x not
    self or cls), or, outside workbench/protocols, the protocol's live settings (`overrides`,
    `_overrides`) or writes its coats (`full_coat`): what the protocol and the controls offer
    publicly (Protocol.held, coats_on, coat_factor, fit_coats; Controls.use_world) is the way in."""
    found = []
    for path in sorted((root / "workbench").rglob("*.py")):
        inside_protocols = "protocols" in path.relative_to(root).parts
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Attribute):
                continue
            where = f"{path.relative_to(root)}:{node.lineno} {ast.unparse(node)}"
            own = isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")
            if node.attr.startswith("_") and not node.attr.startswith("__") and not own:
                found.append(where)
            elif not inside_protocols and (node.attr in ("overrides", "_overrides")
                                           or (node.attr == "full_coat" and isinstance(node.ctx, ast.Store))):
                found.append(where)
    return found


def test_no_object_touches_another_objects_private_state():
    assert foreign_state_access() == []


def test_the_time_step_is_one_frozen_record_named_as_the_summary():
    """summary.json's `timestep` keys, in their order, are the record's fields (no dict renamed and
    mutated on the way): the rule's result, the step taken, what bounds it."""
    from workbench.controls import TimeStep
    names = [f.name for f in dataclasses.fields(TimeStep)]
    assert names == ["dt", "rayleigh_time", "contact_time", "limit", "v_max", "dt_rule", "rule_limit",
                     "dt_stability"]
    ts = TimeStep(1e-6, 5e-6, 1e-4, "rayleigh", 0.5, 1e-6, "rayleigh", None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        ts.dt = 2e-6
    assert list(ts.to_dict()) == names and TimeStep(**ts.to_dict()) == ts


def test_one_class_a_name():
    """The preset's section, the runtime protocol and the viewer's session interface are three names."""
    from workbench import viewer
    assert preset.ProtocolSection.__name__ == "ProtocolSection" and not hasattr(preset, "Protocol")
    assert protocols.Protocol.__module__ == "workbench.protocols.base"
    assert not hasattr(viewer, "Protocol") and not hasattr(viewer, "Session") and hasattr(viewer, "SessionLike")
