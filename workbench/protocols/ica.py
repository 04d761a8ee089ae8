"""The Imaginary Coating Algorithm (Wang, Huang & Xuan, Powders 2023, Secs. 4-5).

Coated stage: contact radius r + d_c per element, d_c = coat_factor x delta_max(r)
from the corrected Eq. (6)-(7) at the bed depth D, for the stage's Young's
modulus; restitution lowered (paper: 0.02); optionally Y softened (a longer time
step) and the friction changed (protocol.ica.friction). Release, on a set time or
when E_k/E_ref and the packing fraction's drift settle: real restitution, Young's
modulus, friction and time step; coats removed at once (paper) or shrunk linearly
over `shrink_time` (the paper's conclusion). Optionally (protocol.ica.finish) the
real-stiffness settling after the release runs with Cundall's local non-viscous
damping (Cundall 1987; Yade's NewtonIntegrator.damping, PFC's default) until the
packed criterion (stop.packed) holds, then without it to the packed criterion again,
so the bed reported is an undamped equilibrium. Optionally (protocol.ica.stiffen_time, after a
softened coated stage) the release ramps Y up to the real one uniformly in log while the coats
follow the overlap they were sized for, d_c = coat_factor x delta_max(Y), and takes them off at
its end: the bed closes the coats' gaps as the stiffness rises, not in one drop at the real
time step. Stages: coated, shrinking (removal: shrink, or stiffen_time's ramp), finishing
(finish.damping > 0 with then_relax), released (final).
Preset section: protocol.ica (its keys and checks are this module's).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..contact_laws import normal_law
from ..measure import packed_window
from ..preset import check_restitution
from ..schema import OwnedSection, boolean, choice, interval, non_negative, opt, optional, positive, section
from .base import DEFAULT_PACKING, DEFAULT_PACKING_3D, End, Protocol, Ramp, Settle, Stage, drop_speed

DROP_SPEED_MIN = 0.01   # m/s: the release's impact-speed estimate never below this


@dataclass(frozen=True)
class ReleaseSection:
    """The preset's protocol.ica.release."""
    time: float | None = opt(None, optional(positive), "release at this simulated time, s (paper: 20); unset: criterion")
    energy_ratio: float = opt(1e-4, positive, "criterion: E_k / E_ref below this (E_ref = sum m g d)")
    drift: float = opt(2e-3, positive, "criterion: packing-fraction range over the window below this")
    window: float = opt(0.2, positive, "criterion: window over which both must hold, s")
    max_time: float | None = opt(None, optional(positive), "release at the latest at this time, s")


@dataclass(frozen=True)
class FinishSection:
    """The preset's protocol.ica.finish."""
    damping: float = opt(0.0, interval(0.0, 1.0, False, True),
                         "after the release, Cundall's local damping alpha (F_d = -alpha |F| sign(v)) until the "
                         "packed criterion holds (Yade's NewtonIntegrator default 0.2); 0: off")
    then_relax: bool = opt(True, boolean, "then relax without the damping to the packed criterion again "
                                          "(false: the damped bed is the one reported)")


@dataclass(frozen=True)
class ICASection:
    """The preset's protocol.ica."""
    coat_factor: float = opt(3.0, positive, "d_c = coat_factor x delta_max (paper: 3)")
    restitution: float = opt(0.02, interval(0.0, 1.0, True, False), "coated-stage restitution (paper: 0.02)")
    young: float | None = opt(None, optional(positive), "coated-stage Young's modulus, Pa (unset: real)")
    friction: float | None = opt(None, optional(non_negative),
                                 "coated-stage Coulomb friction mu (unset: the material's; walls follow unless "
                                 "container.material.friction is set); the release restores the material's")
    bed_depth: float | None = opt(None, optional(positive), "bed depth D for Eq. (7), m (unset: estimated)")
    expected_packing: float | None = opt(None, optional(interval(0.3, 0.95)),
                                         f"packing fraction used to estimate D (unset: {DEFAULT_PACKING:g}; "
                                         f"dimension 3: {DEFAULT_PACKING_3D:g})")
    removal: str = opt("instant", choice("instant", "shrink"), "coats removed at once (paper) or shrunk")
    shrink_time: float = opt(0.1, positive, "removal: shrink: duration of the linear shrink, s")
    stiffen_time: float | None = opt(None, optional(positive),
                                     "after the release criterion, Y rises from protocol.ica.young to material.young "
                                     "uniformly in log over this time, s, the coats following the overlap they were "
                                     "sized for (d_c = coat_factor x delta_max(Y)), then come off (needs a softened "
                                     "young, removal: instant); unset: Y and coats at once (paper)")
    stiffen_damping: float = opt(0.0, interval(0.0, 1.0, False, True),
                                 "stiffen_time: Cundall's local damping alpha during the ramp only (F_d = -alpha "
                                 "|F| sign(v); the real-stiffness bed after it relaxes undamped); 0: off")
    release: ReleaseSection = section(ReleaseSection, "when the coated stage ends")
    finish: FinishSection = section(FinishSection, "the real-stiffness settling after the release")


@dataclass(frozen=True)
class ICAParams:
    coat_factor: float          # d_c = coat_factor x delta_max, 1
    restitution: float          # coated-stage COR, 1
    young: float                # coated-stage Young's modulus (the real one unless softened), Pa
    friction: float | None      # coated-stage Coulomb friction (None: the material's), 1
    bed_depth: float | None     # D given by the user, m
    expected_packing: float | None   # phi assumed to estimate D, 1 (None: the protocol's default_packing)
    removal: str                # instant or shrink
    shrink_time: float          # s
    stiffen_time: float | None  # stiffen_time: the log ramp of Y with coats following delta_max(Y), s (None: off)
    stiffen_damping: float      # stiffen_damping: local damping alpha during that ramp, 1
    release_at: float | None    # release.time, s
    release_latest: float | None   # release.max_time, s
    settle: Settle              # the release criterion
    finish_damping: float       # finish.damping: local damping alpha after the release, 1 (0: off)
    finish_relax: bool          # finish.then_relax
    packed: Settle              # stop.packed's energy and drift (the finishing stage's end)

    @classmethod
    def from_preset(cls, preset) -> "ICAParams":
        c = preset.protocol.ica
        r, sp = c.release, preset.stop.packed
        return cls(c.coat_factor, c.restitution, c.young if c.young is not None else preset.material.young,
                   c.friction, c.bed_depth, c.expected_packing, c.removal, c.shrink_time, c.stiffen_time,
                   c.stiffen_damping, r.time, r.max_time,
                   Settle(r.energy_ratio, r.drift, r.window, "protocol.ica.release"),
                   c.finish.damping, c.finish.then_relax,
                   Settle(sp.energy_ratio, sp.drift, sp.window, "stop.packed"))


def check(preset, fail) -> None:
    """Cross-field checks of protocol.ica; `fail(key, value, allowed)` raises the preset error."""
    c, m = preset.protocol.ica, preset.material
    if c.removal == "shrink" and c.young is not None and c.young != m.young:
        # Shrinking coats keep the coated contacts' overlaps, sized for the soft stage,
        # while the real stiffness acts: forces jump by (Y/Y_soft) at release and the bed blows up.
        fail("protocol.ica.removal", "shrink",
             f"cannot follow a softened stage (protocol.ica.young = {c.young:g} Pa, material.young = "
             f"{m.young:g} Pa): use removal: instant, or leave protocol.ica.young unset")
    if c.stiffen_time is not None and (c.young is None or not c.young < m.young):
        fail("protocol.ica.stiffen_time", c.stiffen_time,
             f"ramps Y from a softened coated stage up to material.young = {m.young:g} Pa: set protocol.ica.young "
             f"below it (now {'unset' if c.young is None else f'{c.young:g} Pa'}), or unset stiffen_time")
    if c.stiffen_damping > 0.0 and c.stiffen_time is None:
        fail("protocol.ica.stiffen_damping", c.stiffen_damping, "damps stiffen_time's ramp: set "
             "protocol.ica.stiffen_time, or leave stiffen_damping 0")
    if c.stiffen_time is not None and c.removal != "instant":
        fail("protocol.ica.stiffen_time", c.stiffen_time, "its coats follow delta_max(Y) and come off at its end: "
             "use removal: instant, or unset stiffen_time")
    check_restitution(preset, "protocol.ica.restitution", c.restitution, fail)
    if normal_law(preset.contact).overlap_per_radius(m, 1.0, 1.0, m.young) is None:
        fail("contact.normal", preset.contact.normal,
             "the ICA protocols size coats as one ratio d_c / r of the column overlap (Eq. (6)), which "
             "this law's overlap is not proportional to r: use contact.normal: hertz")


SECTION = OwnedSection("ica", ICASection, "imaginary coating parameters (kinds ica, ica+saa)", check)


class ICA(Protocol):
    """Coated, then (shrinking, then) released."""

    kind = "ica"
    sections = ("ica",)   # the preset sections under protocol it reads
    release_stage = "coated"
    gravity_ramp = None          # ICA+SAA sets the SAA gravity ramp

    @staticmethod
    def params_from(preset) -> ICAParams:
        return ICAParams.from_preset(preset)

    def bed_depth(self, area: float) -> float:
        """D for Eq. (7): protocol.ica.bed_depth, else area / (width x expected_packing), m (3-D:
        volume / (floor area x expected_packing))."""
        c = self.params
        if c.bed_depth is not None:
            return c.bed_depth
        packing = c.expected_packing if c.expected_packing is not None else self.default_packing()
        return area / (self.floor_size() * packing)

    def coat_ratio(self, depth: float) -> float:
        """d_c / r = coat_factor x delta_max / r for the coated stage's Young's modulus (ICA paper
        Eq. (6)-(7), corrected): delta_max is linear in r, so this one ratio sizes every element's
        coat, ratio x r (the elements of one ellipse differ, Section 5)."""
        m, c = self.p.material, self.params
        overlap_per_radius = normal_law(self.p.contact).overlap_per_radius(m, depth, self.g, c.young,
                                                                           self.dim)  # delta / r
        return c.coat_factor * overlap_per_radius

    @property
    def coat_factor(self) -> float:
        """protocol.ica.coat_factor, scaled by the user's live `coat_factor` action."""
        return self.params.coat_factor * self._overrides.get("coat_factor", 1.0)

    def coat_scale(self, factor: float) -> float:
        """The scale of the preset's coat_factor that makes it `factor`."""
        return factor / self.params.coat_factor

    @property
    def stiffening(self) -> bool:
        """The current stage is stiffen_time's ramp (Y up in log, coats following delta_max(Y))."""
        return self.params.stiffen_time is not None and self.stage == "shrinking"

    def stiffened(self, t_in: float) -> tuple[float, float]:
        """(Y, coat fraction) t_in s into the stiffen_time ramp: Y = Y0 (Y / Y0)^(t_in / T) and the coat
        the fraction delta_max(Y) / delta_max(Y0) of the full one (Hertz: (Y / Y0)^(-2/3)), as the
        coated stage's coat_factor x delta_max sizing applied at every Y (ICA paper Eq. (6)-(7))."""
        m, c = self.p.material, self.params
        young = self._stiffen_ramp().at(t_in)
        law = normal_law(self.p.contact)
        ratio = law.overlap_per_radius(m, self.depth, self.g, young, self.dim) / \
            law.overlap_per_radius(m, self.depth, self.g, c.young, self.dim)
        return young, ratio

    def _stiffen_ramp(self) -> Ramp:
        """stiffen_time's Y, from protocol.ica.young to material.young uniformly in log, its time
        counted from the stage's start."""
        c = self.params
        return Ramp(c.young, self.p.material.young, c.stiffen_time, log=True, key="protocol.ica.stiffen_time")

    def _in_stage(self, s, t_in: float):
        """stiffen_time's ramp: Y (unless the user holds it) and the coats t_in s into it."""
        if not self.stiffening:
            return s
        young, ratio = self.stiffened(t_in)
        return dataclasses.replace(s, young=self._overrides.get("young", young), coat=s.coat * ratio)

    def update(self, t: float, ctl) -> None:
        """stiffen_time's ramp at t (Y, coats and the time step), then the base's ramps and stage ends."""
        if self.stiffening:
            s = self._settings(t)
            ctl.set_material(s.young, s.restitution, s.friction)
            ctl.set_coats(s.coat * self.full_coat)
            ctl.retime(gravity_factor=s.dt_gravity, v_expected=self.current.v_expected)
        super().update(t, ctl)

    def _release_end(self) -> End:
        c = self.params
        if c.release_at is not None:
            return End(at=c.release_at, at_key="protocol.ica.release.time")
        return End(settled=c.settle, latest=c.release_latest, latest_key="protocol.ica.release.max_time")

    def stages(self) -> tuple[Stage, ...]:
        m, c = self.p.material, self.params
        gravity = self.gravity_ramp if self.gravity_ramp is not None else 1.0
        k_max = gravity.largest if not isinstance(gravity, float) else 1.0
        v_drop = max(drop_speed(self.depth, self.ratio, self.g), DROP_SPEED_MIN)
        mu = f", mu = {c.friction:g}" if c.friction is not None else ""
        coated = Stage("coated", c.young, c.restitution, gravity=gravity, coat=1.0, end=self._release_end(),
                       dt_gravity=k_max, friction=c.friction,
                       note=f"coats d_c = {self.ratio:.4g} r, e = {c.restitution:g}, Y = {c.young:g} Pa{mu}")
        after = self._after_release(gravity, v_drop)
        if c.stiffen_time is not None:
            # young a Ramp, so that what reads the plan knows Y is not constant (the LAMMPS deck refuses
            # it); its times count from the stage's start, applied by _settings (stiffened)
            young = self._stiffen_ramp()
            stiffening = Stage("shrinking", young, c.restitution, gravity=gravity, coat=1.0,
                               end=End(after=c.stiffen_time, after_key="protocol.ica.stiffen_time"),
                               dt_gravity=k_max, friction=c.friction, local_damping=c.stiffen_damping,
                               note=f"Y from {c.young:g} to {m.young:g} Pa uniformly in log over "
                                    f"{c.stiffen_time:g} s, coats d_c = coat_factor x delta_max(Y), e = "
                                    f"{c.restitution:g}{mu}"
                                    + (f", local damping {c.stiffen_damping:g}" if c.stiffen_damping else "")
                                    + "; then coats off")
            return (coated, stiffening, *after)
        if c.removal == "instant":
            return (coated, *after)
        shrinking = Stage("shrinking", m.young, m.restitution, gravity=gravity, coat=1.0, coat_end=0.0,
                          end=End(after=c.shrink_time, after_key="protocol.ica.shrink_time"), v_expected=v_drop,
                          note=f"coats shrink linearly to 0 over {c.shrink_time:g} s, real e and Y")
        return (coated, shrinking, *after)

    def _after_release(self, gravity, v_drop: float) -> tuple[Stage, ...]:
        """The real-parameter stages: released (final); with finish.damping, first finishing
        (local damping until stop.packed's energy and drift criterion holds), or a damped release
        when finish.then_relax is false."""
        m, c = self.p.material, self.params
        alpha = c.finish_damping
        if alpha > 0.0 and not c.finish_relax:
            return (Stage("released", m.young, m.restitution, gravity=gravity, v_expected=v_drop, final=True,
                          local_damping=alpha, note=f"coats off, real e, Y and mu; local damping {alpha:g}"),)
        released = Stage("released", m.young, m.restitution, gravity=gravity, v_expected=v_drop, final=True,
                         note="coats off, real e, Y and mu" + ("; local damping off" if alpha > 0.0 else ""))
        if alpha == 0.0:
            return (released,)
        packed = dataclasses.replace(c.packed, window=packed_window(self.p, self.depth))   # as stop.packed's
        finishing = Stage("finishing", m.young, m.restitution, gravity=gravity, v_expected=v_drop,
                          local_damping=alpha, end=End(settled=packed),
                          note=f"coats off, real e, Y and mu; local damping {alpha:g} until stop.packed holds")
        return finishing, released
