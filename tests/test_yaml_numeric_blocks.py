"""A preset's large number lists read by string splitting and numpy (workbench.yamlfast) give
exactly the tree yaml.load gives: the same values, the same Python types (YAML 1.1 as PyYAML
resolves it), the same errors at the same line and column; and the fast path is the one taken."""
from __future__ import annotations

import random

import numpy as np
import pytest
import yaml

from workbench import preset, yamlfast
from workbench.errors import PresetError

LOADER = preset.YAML_LOADER


def outcome(load, text):
    """('tree', repr of the tree) or ('error', the YAML error's message, its line and column): a repr
    tells 1 from 1.0 from '1', True from 1, and -0.0 from 0.0, and keeps the mapping order."""
    try:
        return ("tree", repr(load(text)))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        return ("error", str(exc), mark and (mark.line, mark.column))


def plain(text):
    return yaml.load(text, Loader=LOADER)


def fast(text):
    return yamlfast.parse(text, LOADER, min_chars=0)[0]


def fast_keys(text):
    return {b.key for b in yamlfast.parse(text, LOADER, min_chars=0)[1]}


# ------------------------------------------------------------------ generated presets
def clean_token(r: random.Random) -> str:
    """A number YAML 1.1 resolves to an int or a float, written as people and dumpers write it."""
    x = r.choice([r.uniform(-10, 10), r.uniform(-1e-3, 1e-3), 10.0 ** r.uniform(-30, 30),
                  -(10.0 ** r.uniform(-30, 30)), 0.0, -0.0])
    kind = r.randrange(7)
    if kind == 0:
        return str(r.choice([0, 1, -1, 7, 12345, -98765, 10 ** 25, -(10 ** 30)]))
    if kind == 1:
        return r.choice(["+3", "-0", "+0", "0", "1.", "-2.", ".5", ".25e-3", "+1.5", "1.5E+3", "00.5",
                         "4.9406564584124654e-324", "2.4703282292062328e-324", "2.2250738585072014e-308",
                         "1.7976931348623157e+308", "1.0e+309", "-1.0e+400", "0.1000000000000000055511151231257827",
                         "9007199254740993.0", "1.00000000000000011102230246251565404236316680908203125"])
    if kind == 2:
        return f"{x:.{r.randrange(1, 17)}e}"          # 1.234e-05: a dot and a signed exponent
    if kind == 3:
        text = f"{x:.{r.randrange(0, 12)}f}"
        return text + ("0" if "." in text and r.random() < 0.2 else "")
    text = repr(x)
    return text if "." in text else text.replace("e", ".0e")


DIRTY = ["1e-3", "1E+5", "1.0e3", "-.5", "+.5", "007", "09", "1_000", "1_0.5", "0x1F", "0b101", "0o7",
         "+.inf", "-.inf", ".inf", ".nan", "~", "null", "1:30", "1:30.5", "2001-12-14", "abc", "'1.5'",
         '"2"', "true", "no", ".", "1.5.5", "--1", "1e", "e5", "1.e5", "2001-12-14t21:59:43.10-05:00",
         "1 2", "- 1", "{a: 1}", "&x 1", "*x", "!!float 1", "1 #c"]


def token(r, dirty):
    return r.choice(DIRTY) if r.random() < dirty else clean_token(r)


def nested(r, depth, dirty):
    """A list of tokens (depth 1), of such lists (depth 2), deeper or of mixed depth."""
    n = r.choice([0, 1, 2, 3, 4, 7]) if r.random() < 0.3 else r.randrange(1, 6)
    if depth == 1:
        return [token(r, dirty) for _ in range(n)]
    return [nested(r, depth - 1, dirty) if r.random() > 0.03 else token(r, dirty) for _ in range(n)]


def flow_text(r, value, ind):
    """`value` as a YAML flow sequence: random spaces, line breaks (continuation lines at any
    indentation, column 0 included) and trailing commas."""
    if not isinstance(value, list):
        return value
    parts = [flow_text(r, v, ind) for v in value]
    text = "["
    for k, part in enumerate(parts):
        text += " " * r.choice([0, 0, 1]) + part + " " * r.choice([0, 0, 0, 1])
        if k < len(parts) - 1 or (parts and r.random() < 0.1):
            text += ","
            if r.random() < 0.15:
                text += "\n" + " " * r.choice([0, len(ind), len(ind) + 2, len(ind) + 5])
    return text + "]"


def depth_of(value):
    if not isinstance(value, list):
        return 0
    depths = {depth_of(v) for v in value}
    return 1 + max(depths, default=0) if len(depths) <= 1 else -1


def numbers_entry(r, ind, key, dirty):
    """(lines, expected fast): `key` given a list of numbers, in flow or block style."""
    depth = r.choice([1, 2, 2, 2, 3])
    value = nested(r, depth, dirty)
    tokens = repr(value)
    clean = all(t not in tokens for t in map(repr, DIRTY)) and depth_of(value) in (1, 2) or value == []
    style = r.choice(["flow", "flow", "block", "dumper", "rows"])
    sub = ind + r.choice(["", "  "])
    comment = r.random() < 0.08
    if style == "block" and depth_of(value) == 1 and value:
        lines = [f"{ind}{key}:"] + [f"{sub}- {t}" for t in value]
    elif style == "dumper" and depth_of(value) == 2 and all(value):
        lines = [f"{ind}{key}:"] + [f"{sub}{'- ' if j == 0 else '  '}- {t}" for row in value
                                   for j, t in enumerate(row)]
    elif style == "rows" and depth_of(value) == 2:
        lines = [f"{ind}{key}:"] + [f"{sub}- [{', '.join(row)}]" for row in value]
    else:
        lines = (f"{ind}{key}: " + flow_text(r, value, ind)).split("\n")
    if comment:
        lines[-1] += "  # a note"
    if r.random() < 0.1:
        lines.append(f"{ind}# a comment line after the list")
    return lines, clean and not comment


def scalar(r):
    return r.choice(["1", "2.5", "-3", "abc", "'quoted: [1, 2]'", '"positions: [[1, 2]]"', "true", "~",
                     "1e-3", "0x1F", "[a, b]", "{x: 1, y: [1, 2]}", "2001-12-14", "[1, 2]"])


TRAPS = [
    ['{ind}text{n}: |', '{ind}  positions: [[1, 2]]', '{ind}  - - 1.0', '{ind}  angles:', '{ind}  - 2.5'],
    ['{ind}text{n}: >', '{ind}  positions: [[1, 2], [3, 4]]', '{ind}  more words'],
    ['{ind}note{n}: "a note', '{ind}  positions: [[1, 2]]', '{ind}  end"'],
    ["{ind}note{n}: 'a note", "{ind}  positions:", "{ind}  - 1.5", "{ind}  end'"],
]

ERRORS = ["{ind}bad{n}: [1, 2", "{ind} off{n}: 1", "{ind}bad{n}: - 1", "{ind}bad{n}:\t1", "{ind}- stray{n}",
          "{ind}bad{n}: [1, 2]]", "{ind}bad{n}: {{a: [1, 2}}", "{ind}bad{n}: 'open", "{ind}}}"]


def mapping(r, ind, depth, state, dirty):
    """The lines of a block mapping at indentation `ind`."""
    lines = []
    for _ in range(r.randrange(1, 6)):
        n = state["n"] = state["n"] + 1
        pick = r.random()
        if pick < 0.45:
            entry, clean = numbers_entry(r, ind, f"blk{n}", dirty)
            lines += entry
            state["blocks"] += 1
            if clean:
                state["fast"].add(f"blk{n}")
        elif pick < 0.6 and depth < 3:
            lines += [f"{ind}sec{n}:"] + mapping(r, ind + r.choice(["  ", "    "]), depth + 1, state, dirty)
        elif pick < 0.72 and depth < 3:
            lines.append(f"{ind}items{n}:")
            item_ind = ind + r.choice(["", "  "])
            for _ in range(r.randrange(1, 4)):
                item = mapping(r, item_ind + "  ", depth + 1, state, dirty)
                item[0] = item_ind + "- " + item[0][len(item_ind) + 2:]
                lines += item
        elif pick < 0.74:
            lines += [t.format(ind=ind, n=n) for t in r.choice(TRAPS)]
            state["trap"] = True
        elif pick < 0.755:
            lines.append(ERRORS[r.randrange(len(ERRORS))].format(ind=ind, n=n))
            state["error"] = True
        else:
            value = scalar(r)
            lines.append(f"{ind}key{n}: {value}")
            if value == "[1, 2]":
                state["fast"].add(f"key{n}")
    return lines


def document(seed):
    r = random.Random(seed)
    state = {"n": 0, "blocks": 0, "fast": set(), "trap": False, "error": False}
    lines = mapping(r, "", 0, state, dirty=r.choice([0.0, 0.0, 0.0, 0.02, 0.1]))
    if r.random() < 0.2:
        lines.insert(0, "# a preset")
    return "\n".join(lines) + r.choice(["\n", "", "\n\n"]), state


def test_generated_presets_load_exactly_as_yaml_does():
    counts = {"docs": 0, "errors": 0, "fast blocks": 0, "slow blocks": 0}
    for seed in range(1000):
        text, state = document(seed)
        expected = outcome(plain, text)
        assert outcome(fast, text) == expected, f"seed {seed}:\n{text}"
        counts["docs"] += 1
        if expected[0] == "error":
            counts["errors"] += 1
            continue
        got = fast_keys(text)
        if not state["error"]:         # an error line that YAML takes may end a list early
            want = set() if state["trap"] else state["fast"]
            assert got == want, f"seed {seed}: fast-parsed {sorted(got)}, expected {sorted(want)}:\n{text}"
        counts["fast blocks"] += len(got)
        counts["slow blocks"] += state["blocks"] - len(got)
    # the generator reaches every outcome often: errors, fast lists and lists left to yaml
    assert counts["errors"] > 100 and counts["fast blocks"] > 700 and counts["slow blocks"] > 300, counts


def test_the_pure_python_loader_too():
    """Where PyYAML has no libyaml, its SafeLoader reads presets: the same exactness, mark for mark."""
    taken = 0
    for seed in range(300):
        text, _ = document(seed)
        expected = outcome(lambda t: yaml.load(t, Loader=yaml.SafeLoader), text)
        assert outcome(lambda t: yamlfast.parse(t, yaml.SafeLoader, min_chars=0)[0], text) == expected, seed
        if expected[0] == "tree":
            taken += len(yamlfast.parse(text, yaml.SafeLoader, min_chars=0)[1])
    assert taken > 200, taken


def random_tree(r):
    rows = [[r.uniform(-1, 1) * 10.0 ** r.randrange(-25, 25) for _ in range(3)] for _ in range(r.randrange(1, 40))]
    return {"dimension": 3, "seed": r.randrange(100), "gravity": [0.0, 0.0, -9.81], "note": "positions: [[1, 2]]",
            "grains": [{"shape": "sphere", "radius": 1e-3, "count": len(rows), "placement": "explicit",
                        "positions": rows, "omegas": [[0, 1, 2.5] for _ in rows],
                        "angles": [r.random() for _ in rows], "radii": [1e-3 for _ in rows], "empty": []},
                       {"shape": "sphere", "radius": 2e-3, "count": 1}],
            "protocol": {"kind": "pour", "schedule": [{"at": 0.0, "set": {"gravity": [0, 0, -1.0]}}]}}


@pytest.mark.parametrize("flow", [False, None, True])
def test_the_dumpers_own_text_reads_back_exactly(flow):
    """What the workbench writes (YAML_DUMPER, block style) and the other styles yaml writes."""
    for seed in range(40):
        tree = random_tree(random.Random(seed))
        text = yaml.dump(tree, Dumper=preset.YAML_DUMPER, sort_keys=False, default_flow_style=flow, width=4096)
        assert outcome(fast, text) == outcome(plain, text) == ("tree", repr(tree))
        if flow is not True:       # all-flow text has no list value starting a line
            assert {"positions", "omegas", "angles", "radii", "empty"} <= fast_keys(text), text


# ------------------------------------------------------------------ what is left to yaml
@pytest.mark.parametrize("text, taken", [
    ('note: "positions: [[1, 2]]"\nblk: [[1.5, 2.5]]\n', {"blk"}),       # a string on one line: not a value
    ('note: "see\n  positions: [[1, 2]]\n  end"\nblk: [[1.5, 2.5]]\n', set()),
    ("text: |\n  positions: [[1, 2]]\n  angles:\n  - 1.5\nblk: [[1.5, 2.5]]\n", set()),
    ("text: >\n  positions:\n  - - 1.5\n    - 2.5\n", set()),
    ("blk: [[1.5, 2.5]]  # metres\n", set()),
    ("blk: [[1.5, 2.5], # metres\n  [3.5, 4.5]]\n", set()),
    ("blk: [[1e-3, 2.5]]\n", set()),
    ("blk: [1.0e3, 2.5]\n", set()),
    ("blk: [-.5, 2.5]\n", set()),
    ("blk: [1_000.5, 2.5]\n", set()),
    ("blk: [007, 2.5]\n", set()),
    ("blk: [1:30, 2.5]\n", set()),
    ("blk: [.inf, 2.5]\n", set()),
    ("blk: [[[1.5]]]\n", set()),
    ("blk: [1.5, [2.5]]\n", set()),
    ("blk: [1 2, 2.5]\n", set()),
    ("blk: &a [1.5, 2.5]\nother: *a\n", set()),
    ("blk: !!seq [1.5, 2.5]\n", set()),
    ("blk:\n- 1.5\n- abc\n", set()),
    ("blk:\n- - 1.5\n  - 2.5\n# comment\n- - 3.5\n", set()),
    ("blk:\n- - 1.5\n  - 2.5\n# comment\nnext: 1\n", {"blk"}),
    ("base: &b\n  blk: [1.5, 2.5]\nother:\n  <<: *b\n", set()),
    ("a: [\nblk:\n- 1.5\n]\n", set()),
    ("blk: [1.5, 2.5\n", set()),
])
def test_what_is_not_a_plain_number_list_is_left_to_yaml(text, taken):
    """Lists in strings, with comments, with tokens YAML 1.1 reads as strings or reads in ways
    other than int()/float(), deeper or mixed lists, aliases, tags, broken ones: yaml's tree or error."""
    assert outcome(fast, text) == outcome(plain, text)
    if outcome(plain, text)[0] == "tree":
        assert fast_keys(text) == taken


def test_a_number_list_after_a_trap_elsewhere_is_read_by_yaml_whole():
    text = "blk: [[1.5, 2.5]]\ntext: |\n  positions: [[1, 2]]\n"
    assert fast_keys(text) == set() and fast(text) == {"blk": [[1.5, 2.5]], "text": "positions: [[1, 2]]\n"}
    assert fast_keys("blk: [[1.5, 2.5]]\ntext: |\n  words\n") == {"blk"}


def test_values_and_types_of_a_fast_list():
    text = "blk: [[0, -0, +3, 1., .5, -0.0, 1.5E+3, 00.5, 123456789012345678901234567890]]\n"
    assert fast_keys(text) == {"blk"}
    got = fast(text)["blk"][0]
    assert [type(v) for v in got] == [int] * 3 + [float] * 5 + [int]
    assert repr(got) == repr([0, 0, 3, 1.0, 0.5, -0.0, 1500.0, 0.5, 123456789012345678901234567890])


# ------------------------------------------------------------------ through read_tree
def yaml_float(v: float) -> str:
    """repr, with the dot YAML 1.1 needs before an exponent (1e-05 is a string there, 1.0e-05 a float)."""
    text = repr(v)
    return text if "." in text or "e" not in text else text.replace("e", ".0e")


def spheres(n):
    side = int(np.ceil(n ** (1 / 3)))
    k = np.arange(n)
    rng = np.random.default_rng(3)
    pos = 1.1e-3 + 2.2e-3 * np.column_stack([k % side, (k // side) % side, k // side ** 2])
    q = rng.normal(size=(n, 4))
    return pos, q / np.linalg.norm(q, axis=1)[:, None], rng.normal(0.0, 0.01, (n, 3))


@pytest.mark.parametrize("style", ["dumper", "flow"])
def test_a_27000_sphere_preset_is_read_by_the_fast_path(tmp_path, monkeypatch, style):
    """27 000 rows, as the workbench writes them or as one writes `positions: [[x, y, z], ...]` by
    hand: read_tree takes the fast path for every list, and gives back the very numbers written."""
    n = 27000
    pos, q, vel = spheres(n)
    group = {"shape": "sphere", "radius": 1e-3, "count": n, "placement": "explicit",
             "positions": pos.tolist(), "orientations": q.tolist(), "velocities": vel.tolist()}
    tree = {"dimension": 3, "grains": [group], "protocol": {"kind": "pour"}}
    if style == "dumper":
        text = yaml.dump(tree, Dumper=preset.YAML_DUMPER, sort_keys=False)
    else:
        rows = {k: ",\n    ".join("[" + ", ".join(map(yaml_float, row)) + "]" for row in group[k])
                for k in ("positions", "orientations", "velocities")}
        text = ("dimension: 3\ngrains:\n- shape: sphere\n  radius: 1.0e-3\n  count: 27000\n  placement: explicit\n"
                + "".join(f"  {k}: [{v}]\n" for k, v in rows.items()) + "protocol:\n  kind: pour\n")
    path = tmp_path / "bed.yaml"
    path.write_text(text)
    seen = []
    real = yamlfast.parse

    def spy(*args, **kwargs):
        seen.append(real(*args, **kwargs))
        return seen[-1]
    monkeypatch.setattr(yamlfast, "parse", spy)
    got = preset.read_tree(path)
    assert len(seen) == 1
    assert sorted((b.key, b.items) for b in seen[0][1]) == [("orientations", n), ("positions", n), ("velocities", n)]
    g = got["grains"][0]
    for key, want in (("positions", pos), ("orientations", q), ("velocities", vel)):
        assert all(type(row) is list and len(row) == want.shape[1] for row in g[key])
        assert {type(v) for row in g[key] for v in row} == {float}
        assert np.array_equal(np.array(g[key]), want), key      # bit for bit: repr reads back exactly
    assert {k: v for k, v in g.items() if not isinstance(v, list)} == {
        "shape": "sphere", "radius": 1e-3, "count": n, "placement": "explicit"}


def bad_preset(lines_before: int, rows: int = 300) -> str:
    body = "".join(f"  - - {0.001 * i!r}\n    - 0.5\n" for i in range(rows))
    return ("# header\n" * lines_before + "grains:\n- shape: sphere\n  positions:\n" + body
            + "  count: 3\n bad: 1\n")


def test_a_malformed_preset_keeps_its_line_and_column(tmp_path):
    text = bad_preset(2)
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(yaml.YAMLError) as plain_err:
        plain(text)
    mark = plain_err.value.problem_mark
    assert (mark.line + 1, mark.column + 1) == (2 + 3 + 600 + 2, 2)
    with pytest.raises(PresetError, match=rf"is not valid YAML at line {mark.line + 1}, column {mark.column + 1}$"):
        preset.read_tree(path)
    unclosed = "blk: [[1.5, 2.5],\n  [3.5, 4.5]\nnext: 1\n" + "big: [" + "1.5, " * 400 + "2.5]\n"
    assert outcome(fast, unclosed) == outcome(plain, unclosed) and outcome(plain, unclosed)[0] == "error"
