"""The preset's vocabulary, below every module that reads or extends presets.

The value checks (`positive`, `interval`, ...) and key declarations (`opt`,
`section`) that workbench.preset and each protocol's own section are written
with, and the **registry** of what the packages above the preset contribute to
it: the protocol kinds and the preset section each protocol owns
(workbench.protocols), the export formats (workbench.exports) and the live
actions (workbench.actions). Those packages register themselves when they are
imported; the first question to the registry imports any not yet imported
(REGISTRANTS), so the preset layer learns their names without importing them
and a command that loads no preset (`--help`) imports none of them.
"""
from __future__ import annotations

import importlib
import math
import os
from dataclasses import dataclass, field
from typing import Callable


# --------------------------------------------------------------------- checks
class BadValue(Exception):
    """A value failed a check; the text says what is allowed (`key`, `value`: the part of a
    mapping value that failed, below the checked key)."""

    def __init__(self, allowed: str, key: str | None = None, value=None):
        super().__init__(allowed)
        self.key, self.value = key, value


def number(v, what="a number"):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        if isinstance(v, str):      # a --set value YAML left as text: 1e-3, and nan, inf, 1e999
            try:
                v = float(v)
            except ValueError:
                raise BadValue(f"must be {what}") from None
            if not math.isfinite(v):
                raise BadValue(f"must be {what} (finite)")
            return v
        raise BadValue(f"must be {what}")
    if not math.isfinite(float(v)):
        raise BadValue(f"must be {what} (finite)")
    return float(v)


def positive(v):
    v = number(v, "a positive number")
    if v <= 0:
        raise BadValue("must be a positive number")
    return v


def non_negative(v):
    v = number(v, "a number >= 0")
    if v < 0:
        raise BadValue("must be a number >= 0")
    return v


def interval(lo, hi, lo_open=False, hi_open=False):
    desc = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"

    def check(v):
        v = number(v, f"a number in {desc}")
        if v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi):
            raise BadValue(f"must be in {desc}")
        return v
    return check


def integer(lo=None, hi=None):
    allowed = "must be an integer" + (f" in [{lo}, {hi}]" if hi is not None else f" >= {lo}" if lo is not None else "")

    def check(v):
        if isinstance(v, bool) or not isinstance(v, int):
            raise BadValue(allowed)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise BadValue(allowed)
        return v
    return check


def choice(*options):
    def check(v):
        if v not in options:
            raise BadValue("must be one of " + ", ".join(map(str, options)))
        return v
    return check


def size(v):
    """A size: a positive value, [min, max], or a distribution mapping (checked by drawing it up)."""
    if isinstance(v, dict):
        from .distributions import DistributionError, from_mapping
        try:
            from_mapping(v, "")
        except DistributionError as exc:
            raise BadValue(exc.allowed, key=exc.key.lstrip("."), value=exc.value) from None
        return dict(v)
    return vector(2)(v) if isinstance(v, (list, tuple)) else positive(v)


def boolean(v):
    if not isinstance(v, bool):
        raise BadValue("must be true or false")
    return v


def text(v):
    if not isinstance(v, str) or not v:
        raise BadValue("must be a non-empty string")
    return v


def optional(check):
    def wrapped(v):
        return None if v is None else check(v)
    return wrapped


def vector(length, item=number, what="numbers"):
    def check(v):
        if not isinstance(v, (list, tuple)) or len(v) != length:
            raise BadValue(f"must be a list of {length} {what}")
        return tuple(item(x) for x in v)
    return check


def points(v):
    if not isinstance(v, (list, tuple)) or not v:
        raise BadValue("must be a list of [x, y] pairs")
    return tuple(vector(2)(p) for p in v)


def numbers(v):
    if not isinstance(v, (list, tuple)) or not v:
        raise BadValue("must be a list of numbers")
    return tuple(number(x) for x in v)


def opt(default, check, doc):
    """A preset key: default value, validator, one-line documentation with units."""
    return field(default=default, metadata={"check": check, "doc": doc})


def section(cls, doc):
    """A nested section: its frozen dataclass, or a function returning it (a section assembled
    from the registry on first use, as preset.py's `protocol`)."""
    if isinstance(cls, type):
        return field(default_factory=cls, metadata={"section": cls, "doc": doc})
    return field(default_factory=lambda: cls()(), metadata={"section": cls, "doc": doc})


def section_class(f) -> type:
    """The dataclass of a `section` field."""
    cls = f.metadata["section"]
    return cls if isinstance(cls, type) else cls()


def file_path(v):
    """A file or folder a preset names, made absolute: a relative one is the working directory's
    (read_tree has already anchored the relative paths of a preset file at the file's folder)."""
    return os.path.abspath(text(v))


def path_opt(doc):
    """A preset key naming a file or folder (unset by default): relative in a preset file, to
    that file's folder; relative on the command line (--set), to the working directory."""
    return field(default=None, metadata={"check": optional(file_path), "doc": doc, "path": True})


# --------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class OwnedSection:
    """A preset section under `protocol` that a protocol module owns: protocol.<name>."""
    name: str
    cls: type                       # its frozen dataclass (keys declared with `opt`)
    doc: str
    check: Callable | None = None   # cross-field checks, check(preset, fail(key, value, allowed))


# The packages that register here, imported by name on the registry's first use: they sit above
# the preset layer, which this module is below.
REGISTRANTS = ("workbench.protocols", "workbench.exports", "workbench.actions")

_NAMES: dict[str, tuple[str, ...]] = {}          # preset key -> the values it may take
_VALUE_CHECKS: dict[str, Callable] = {}          # preset key -> check(name, value)
_SECTIONS: dict[str, OwnedSection] = {}          # protocol.<name>, in registration order
_READS: dict[str, tuple[str, ...]] = {}          # protocol kind -> the sections it reads


def register_names(key: str, names, value_check: Callable | None = None) -> None:
    """The names preset key `key` may take, from the module that owns them; `value_check(name,
    value)`: the check of a value given with one of them (ValueError saying what it takes)."""
    _NAMES[key] = tuple(names)
    if value_check is not None:
        _VALUE_CHECKS[key] = value_check


def _load() -> None:
    for module in REGISTRANTS:
        importlib.import_module(module)


def names(key: str) -> tuple[str, ...]:
    """The registered names of preset key `key` (LookupError when no registrant names it)."""
    if key not in _NAMES:
        _load()
    if key not in _NAMES:
        raise LookupError(f"no package in {REGISTRANTS} registers the names of {key}")
    return _NAMES[key]


def value_check(key: str) -> Callable:
    """The registered check(name, value) of the values given with `key`'s names."""
    names(key)
    return _VALUE_CHECKS[key]


def register_section(section: OwnedSection) -> None:
    """A protocol module's own preset section, protocol.<section.name>."""
    _SECTIONS[section.name] = section


def register_protocol(kind: str, reads: tuple[str, ...]) -> None:
    """A protocol kind (preset protocol.kind) and the registered sections it reads."""
    unknown = [s for s in reads if s not in _SECTIONS]
    if unknown:
        raise LookupError(f"protocol {kind!r} reads unregistered sections {unknown}")
    _READS[kind] = tuple(reads)
    _NAMES["protocol.kind"] = tuple(_READS)


def protocol_sections() -> tuple[OwnedSection, ...]:
    """Every registered protocol section, in registration order."""
    names("protocol.kind")
    return tuple(_SECTIONS.values())


def sections_read_by(kind: str) -> tuple[OwnedSection, ...]:
    """The sections protocol `kind` reads (their cross-field checks apply to its presets)."""
    names("protocol.kind")
    return tuple(_SECTIONS[s] for s in _READS[kind])
