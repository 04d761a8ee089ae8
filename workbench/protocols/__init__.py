"""The packing protocols, by preset `protocol.kind`.

Adding one: a module here with a `Protocol` subclass (its `kind`, parameters
from its preset section, `stages()`), its section in workbench.preset's
`Protocol`, and a line in REGISTRY. Nothing else tests the kind string: the
run loop and the LAMMPS deck both consume the protocol's stage plan.
"""
from __future__ import annotations

from . import ica, saa
from .base import STAGE_NAMES, End, Protocol, Ramp, Settle, Stage, drop_speed, value_at
from .ica import ICA
from .ica_saa import ICASAA
from .pour import Pour
from .saa import SAA

REGISTRY: dict[str, type[Protocol]] = {cls.kind: cls for cls in (Pour, SAA, ICA, ICASAA)}
KINDS = tuple(REGISTRY)
# preset section under `protocol` -> its cross-field checks, `check(preset, fail)`
SECTION_CHECKS = {"saa": saa.check, "ica": ica.check}


def make_protocol(preset) -> Protocol:
    """The protocol object of `preset.protocol.kind` (not yet prepared: call `prepare(bed)`)."""
    return REGISTRY[preset.protocol.kind](preset)


def check(preset, fail) -> None:
    """The cross-field checks of the preset's protocol sections."""
    for section in REGISTRY[preset.protocol.kind].sections:
        SECTION_CHECKS[section](preset, fail)


__all__ = ["KINDS", "REGISTRY", "STAGE_NAMES", "End", "Protocol", "Ramp", "Settle", "Stage",
           "check", "drop_speed", "make_protocol", "value_at"]
