"""ICA and SAA at once (the ICA paper's Sec. 6): the coats and the gravity ramp; release waits for 1 g.

Uses protocol.saa's gravity_factor and ramp_time (the gravity variant) and every
protocol.ica key.
"""
from __future__ import annotations

import dataclasses

from .base import Stage
from .ica import ICA
from .saa import SAAParams


class ICASAA(ICA):
    kind = "ica+saa"
    sections = ("saa", "ica")   # the preset sections under protocol it reads

    def stages(self) -> tuple[Stage, ...]:
        saa = SAAParams.from_preset(self.p)
        self.gravity_ramp = saa.gravity()
        coated, *rest = super().stages()
        coated = dataclasses.replace(coated, end=dataclasses.replace(
            coated.end, not_before=saa.ramp_time, not_before_key="protocol.saa.ramp_time"))
        return (coated, *rest)
