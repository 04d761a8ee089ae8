"""YAML text to tree with its large lists of numbers read by string splitting and numpy, the rest
by yaml.

A preset that gives a bed inline (`positions`, `orientations`, `velocities`, ... of 10^4 rows)
is mostly numbers, and yaml builds a node, an event and a resolver match for each one. Here a
block value that is a list of numbers or of lists of numbers — flow (`key: [[x, y], ...]`, over
any number of lines) or block (`key:` then `- - x` / `  - y` lines, as the workbench's dumper
writes it, or `- [x, y]` lines, or `- x` lines) — is cut out of the text, a placeholder scalar
put in its place (padded with the same line breaks, so every later mark keeps its line and
column), the rest loaded by the given yaml Loader and the lists put back. All-float lists and
tables of equal rows (what the workbench writes) are read by np.fromstring and built by tolist();
lists with ints, or ragged tables, token by token against the two patterns below.

The tree is exactly `yaml.load(text, Loader)`'s: a token is taken only where it matches the YAML
1.1 int or float pattern PyYAML resolves (yaml/resolver.py) in a form its constructor turns into
a number by the same `int(text)` or `float(text)` (yaml/constructor.py, construct_yaml_int and
construct_yaml_float: no `_`, no base-60 `:`, no leading-zero octal, no `.inf`/`.nan`), so
`1e-3` (no dot) or `1.0e3` (exponent unsigned), strings to YAML 1.1, are left to yaml. Anything
else — a comment, an anchor, a tag, a quote in or after the list, a deeper or mixed nesting — and
the list is left to yaml; the whole text is loaded by yaml alone where a placeholder does not
come back as the plain value of its key at its own line and column (a list-like line inside a
quoted or block scalar), where the loader shares a node (aliases), uses a tag other than a plain
mapping or sequence, or raises: then a malformed text gets yaml's own error, mark for mark.
"""
from __future__ import annotations

import functools
import re
import typing

import numpy as np
import yaml

# lists shorter than this (characters) are left to yaml: nothing to gain
MIN_CHARS = 1000

PREFIX = "__yamlfast_numbers_"

# a key at the start of a line (after indentation and list dashes) whose value is a flow
# sequence on the same line, or nothing on the line (a block value follows)
_KEY = re.compile(r"^(?P<lead>[ ]*(?:-[ ]+)*)(?P<key>[A-Za-z_][A-Za-z0-9_]*):"
                  r"(?:(?P<gap>[ ]+)\[|[ ]*$)", re.M)
# the longest stretch a flow list of numbers can span
_FLOW_CHARS = re.compile(r"[-+.0-9eE,\[\] \n]*")
# the numbers taken: floats (a dot, a signed exponent) and decimal ints, as PyYAML's resolver has
# them; ints bounded so that int() takes them (Python's int string-length limit)
_NUM = r"(?:[-+]?[0-9]+\.[0-9]*(?:[eE][-+][0-9]+)?|\.[0-9]+(?:[eE][-+][0-9]+)?|[-+]?(?:0|[1-9][0-9]{0,99}))"
_ROW = rf"\[(?:{_NUM}(?:,{_NUM})*,?)?\]"
_FLAT = re.compile(rf"\[(?:{_NUM}(?:,{_NUM})*,?)?\]")
_TABLE = re.compile(rf"\[(?:{_ROW}(?:,{_ROW})*,?)?\]")
_HAS_INT = re.compile(r"[\[,][-+]?[0-9]+[,\]]")
# the characters of a list of numbers without white space
_LIST_CHARS = np.zeros(256, dtype=bool)
_LIST_CHARS[np.frombuffer(b"-+.0123456789eE,[]", dtype=np.uint8)] = True
_TOKEN_CHARS = np.zeros(256, dtype=bool)
_TOKEN_CHARS[np.frombuffer(b"-+.0123456789eE", dtype=np.uint8)] = True
_SPACES = re.compile(r"[ ]*")


class Block(typing.NamedTuple):
    """A list read here, not by yaml: its key, its line (1-based) and its number of items."""
    key: str
    line: int
    items: int


class _Cut(typing.NamedTuple):
    start: int            # the text replaced: [start, end)
    end: int
    key: str
    line: int             # 0-based, as yaml's marks
    column: int           # where the placeholder starts
    block: bool           # block style: its mapping must be a block mapping
    value: list


def _floats(compact: str) -> list | None:
    """The fast reading of `compact` (see _numbers) where it is a list of floats or a table of
    rows of floats, all rows as long; None where it is anything else or not surely so.

    numpy reads the tokens (np.fromstring: NumPyOS_ascii_strtod, numpy/_core/src/common/numpyos.c,
    is CPython's PyOS_string_to_double, as float() is) or raises at one that is not a number or
    holds a stray bracket or an empty slot; as many values as commas + 1 (no empty last slot), as
    many dots as tokens (one each: none holds two, numpy took them all), no sign before a dot
    (`-.5`) and a sign after every exponent mark: then each token is of PyYAML's float pattern
    and the value its constructor's float()."""
    if len(compact) < 3 or not compact.isascii():
        return None
    codes = np.frombuffer(compact.encode("ascii"), dtype=np.uint8)
    sign = (codes == ord("-")) | (codes == ord("+"))
    mark = (codes == ord("e")) | (codes == ord("E"))
    if (not _LIST_CHARS[codes].all() or (sign[:-1] & (codes[1:] == ord("."))).any()
            or (mark[:-1] & ~sign[1:]).any() or mark[-1]):
        return None
    table = compact[1] == "["
    if table and compact[-2] != "]":
        return None
    flat = compact[2:-2].replace("],[", ",") if table else compact[1:-1]
    try:
        values = np.fromstring(flat, dtype=np.float64, sep=",")
    except ValueError:
        return None
    commas = np.flatnonzero(codes == ord(","))
    if values.size != commas.size + 1 or np.count_nonzero(codes == ord(".")) != values.size:
        return None
    if not table:
        return values.tolist()
    # commas before each row's `]`: (j + 1) width - 1 for row j of a table `width` wide
    before = np.searchsorted(commas, np.flatnonzero(codes == ord("]"))[:-1])
    width = int(before[0]) + 1
    if np.any(np.diff(before, prepend=-1) != width):
        return None
    return values.reshape(-1, width).tolist()


def _numbers(compact: str) -> list | None:
    """A flow sequence without white space, of numbers or of sequences of numbers, as the lists
    yaml would build; None for anything else."""
    value = _floats(compact)
    if value is not None:
        return value
    if _FLAT.fullmatch(compact):
        body = compact[1:-1].rstrip(",")
        rows = None
    elif _TABLE.fullmatch(compact):
        body = compact[1:-1].rstrip(",")
        rows = body[1:-1].split("],[") if body else []
    else:
        return None
    if _HAS_INT.search(compact):
        def convert(items):
            return [float(t) if "." in t else int(t) for t in items.rstrip(",").split(",")] if items else []
    else:
        def convert(items):
            return list(map(float, items.rstrip(",").split(","))) if items else []
    return convert(body) if rows is None else [convert(r) for r in rows]


def _squeeze(text: str) -> str | None:
    """`text` without its spaces and line breaks, all of which must touch a bracket or a comma;
    None where one separates two token characters (`[1 2]` holds the one string '1 2')."""
    if " " not in text and "\n" not in text:
        return text
    text = text.replace("\n", " ")
    while "  " in text:
        text = text.replace("  ", " ")
    text = text.replace(" ,", ",").replace(", ", ",").replace("[ ", "[").replace(" ]", "]")
    return None if " " in text else text


def _flow(content: str, start: int) -> tuple[int, str | None] | None:
    """The flow sequence opening at content[start] ('['), made of list characters only: (where it
    ends, its text without spaces and line breaks, or None where one of them separates two token
    characters: `[1 2]` holds the one string '1 2'); None where another character comes first."""
    stretch = _FLOW_CHARS.match(content, start).group()
    codes = np.frombuffer(stretch.encode("ascii"), dtype=np.uint8)
    depth = np.cumsum((codes == ord("[")).astype(np.int32) - (codes == ord("]")))
    closed = np.flatnonzero(depth == 0)
    if not closed.size:
        return None
    codes = codes[:closed[0] + 1]
    kept = np.flatnonzero((codes != ord(" ")) & (codes != ord("\n")))
    gaps = np.flatnonzero(np.diff(kept) > 1)
    split = (_TOKEN_CHARS[codes[kept[gaps]]] & _TOKEN_CHARS[codes[kept[gaps + 1]]]).any()
    return start + int(closed[0]) + 1, None if split else codes[kept].tobytes().decode("ascii")


@functools.lru_cache(maxsize=64)
def _block_ends(indent: int) -> tuple[re.Pattern, re.Pattern]:
    """Where a block sequence at `indent` ends (the first line break not followed by one of its
    entries): of sequences (`- - x`, then `  - y` lines) and of single entries (`- x` lines)."""
    s = " " * indent
    return re.compile(rf"\n(?!{s}- - |{s}  - )"), re.compile(rf"\n(?!{s}- )")


def _ends_block(content: str, end: int, column: int) -> bool:
    """Whether the first line after `end` that is neither blank nor a comment leaves the block
    value of a key at `column`: indented less, or as much but not a list entry (or none at all)."""
    while end < len(content):
        nl = content.find("\n", end + 1)
        line = content[end + 1:nl if nl >= 0 else len(content)]
        end = nl if nl >= 0 else len(content)
        stripped = line.lstrip(" ")
        if stripped == "" or stripped.startswith("#"):
            continue
        indent = len(line) - len(stripped)
        return indent < column or (indent == column and not stripped.startswith("-"))
    return True


def _cuts(content: str, min_chars: int) -> list[_Cut]:
    cuts, pos, line, counted = [], 0, 0, 0
    while True:
        m = _KEY.search(content, pos)
        if m is None:
            return cuts
        pos = m.end()
        column = len(m.group("lead"))
        if m.group("gap") is not None:              # key: [ ...
            start = m.end() - 1
            flow = _flow(content, start)
            if flow is None:
                continue
            (end, compact), block = flow, False
            nl = content.find("\n", end)
            if content[end:nl if nl >= 0 else len(content)].strip(" "):
                continue                             # a comment or more after the list
        else:                                        # key: then block entries
            if m.end() >= len(content) or content[m.end()] != "\n":
                continue
            first = m.end() + 1
            indent = _SPACES.match(content, first).end() - first
            if indent < column or not content.startswith("- ", first + indent):
                continue
            tables, items = _block_ends(indent)
            s = " " * indent
            table = content.startswith("- - ", first + indent)
            found = (tables if table else items).search(content, first)
            end = found.start() if found else len(content)
            if table:
                compact = "[[" + content[first + indent + 4:end].replace(f"\n{s}  - ", ",").replace(
                    f"\n{s}- - ", "],[") + "]]"
            else:
                compact = "[" + content[first + indent + 2:end].replace(f"\n{s}- ", ",") + "]"
            if not _ends_block(content, end, column):
                continue
            start, block = m.start() + column + len(m.group("key")) + 1, True
            compact = _squeeze(compact)
        value = None if compact is None or end - start < min_chars else _numbers(compact)
        if value is None:
            continue
        pos = end
        line += content.count("\n", counted, start)
        counted = start
        col = start - (content.rfind("\n", 0, start) + 1)
        cuts.append(_Cut(start, end, m.group("key"), line, col + 1 if block else col, block, value))


def _placeholder(k: int) -> str:
    return f"{PREFIX}{k}__"


def _substituted(content: str, cuts: list[_Cut]) -> str:
    parts, at = [], 0
    for k, c in enumerate(cuts):
        parts += [content[at:c.start], " " if c.block else "", _placeholder(k),
                  "\n" * content.count("\n", c.start, c.end)]
        at = c.end
    parts.append(content[at:])
    return "".join(parts)


def _placed(node, cuts: list[_Cut]) -> bool:
    """Whether each placeholder is the plain value of its key, at its own line and column, in a
    mapping (a block mapping for a block list), in a graph of plain mappings, sequences and
    scalars with no node shared and no other scalar naming a placeholder."""
    want = {_placeholder(k): c for k, c in enumerate(cuts)}
    seen, found, stack = set(), set(), [(node, None, False)]
    map_tag, seq_tag = "tag:yaml.org,2002:map", "tag:yaml.org,2002:seq"
    while stack:
        n, parent, is_value = stack.pop()
        if id(n) in seen:
            return False
        seen.add(id(n))
        if isinstance(n, yaml.MappingNode):
            if n.tag != map_tag:
                return False
            for k, v in n.value:
                stack += [(k, None, False), (v, (n, k), True)]
        elif isinstance(n, yaml.SequenceNode):
            if n.tag != seq_tag:
                return False
            stack += [(v, None, False) for v in n.value]
        elif PREFIX in n.value:
            c = want.get(n.value)
            if (c is None or not is_value or n.style not in (None, "") or n.value in found
                    or (n.start_mark.line, n.start_mark.column) != (c.line, c.column)
                    or parent[1].value != c.key or (c.block and parent[0].flow_style is not False)):
                return False
            found.add(n.value)
    return len(found) == len(cuts)


def _put_back(tree, values: dict) -> None:
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            for k, v in node.items():
                if type(v) is str and v in values:
                    node[k] = values[v]
                elif isinstance(v, (dict, list)):
                    stack.append(v)
        elif isinstance(node, list):
            stack += [v for v in node if isinstance(v, (dict, list))]


def parse(content: str, loader=yaml.SafeLoader, min_chars: int = MIN_CHARS) -> tuple[object, tuple[Block, ...]]:
    """(yaml.load(content, Loader=loader)'s tree, the lists read here rather than by yaml)."""
    cuts = [] if PREFIX in content else _cuts(content, min_chars)
    if cuts:
        try:
            parser = loader(_substituted(content, cuts))
            try:
                node = parser.get_single_node()
                if node is not None and _placed(node, cuts):
                    tree = parser.construct_document(node)
                    _put_back(tree, {_placeholder(k): c.value for k, c in enumerate(cuts)})
                    return tree, tuple(Block(c.key, c.line + 1, len(c.value)) for c in cuts)
            finally:
                parser.dispose()
        except Exception:                   # yaml's own load below raises it, or the right one
            pass
    return yaml.load(content, Loader=loader), ()


def load(content: str, loader=yaml.SafeLoader) -> object:
    """yaml.load(content, Loader=loader), the large lists of numbers in it read by splitting."""
    return parse(content, loader)[0]
