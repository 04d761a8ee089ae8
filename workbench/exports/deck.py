"""The ``lammps-deck`` export: the run's whole protocol for LAMMPS, translated from its stage plan.

From the run's ``config.resolved.yaml`` the bed is rebuilt exactly as the run
built it (workbench.bed.build_bed, the protocol's own preparation), and the
protocol's stage plan (workbench.protocols) is written stage by stage: each
stage's contact laws (workbench.laws via :func:`lammps_laws`), its time step (the
engine's rule, at most the smallest step the run took in that stage), its
gravity (a Ramp becomes an equal-style variable of elapsed time), its coats
(``fix adapt``: constant, or shrinking over the stage) and its end. This module
holds no protocol logic of its own; what it cannot evaluate (a settling
criterion) it replaces by a time, said in the deck. LAMMPS facts relied on are
in workbench.exports.lammps, and:

 - changing diameters during a run needs `atom_style sphere 1`; `fix adapt N atom
   diameter v_s scale yes mass no reset yes` scales every diameter by v_s from the
   value the atom had when the fix was defined, keeps each mass, and restores the
   original diameters at the end of the run.
 - read_data takes one `fix` section here: molecule ID and grain area share one
   fix property/atom (mol d_parea) and one "Properties" section.

The deck ends by printing ``PACKING_FRACTION <phi>`` (the paper's centre rule, real
areas, the run's window; disk beds also ``PACKING_FRACTION_EXACT``) and writing
``final.dump``. ``-var t_end T`` shortens (or lengthens) it.
"""
from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from fields import options
from workbench.contact_laws import normal_law
from workbench.laws import free_fall_speed
from workbench.protocols import Ramp, Stage, make_protocol

from .final import ExportError
from .lammps import (LAMMPS_VERSION, TYPE_RIGID, TYPE_SINGLE, LammpsLaw, atoms_sections, boundary_line, comm_line,
                     lammps_laws, rigid_file, rigid_mask, run_preset, stage_time_step)
from .text import lines, num

DECK_INPUT, DECK_DATA, DECK_RIGID = "in.deck.lammps", "deck.data", "deck.rigid"


def files(final, run_dir: Path) -> list[tuple[str, str]]:
    """in.deck.lammps, deck.data and, for ellipses, deck.rigid (`final` is not used: the
    deck starts from the initial bed). ExportError for what it cannot reproduce
    (kuwabara_kono damping, a Young's modulus ramp, extra wall segments) and for a
    missing or invalid config.resolved.yaml."""
    path = run_dir / "config.resolved.yaml"
    p = run_preset(run_dir)
    if p is None:
        raise ExportError(f"{path}: no such file: the lammps-deck export needs the run's resolved preset "
                          "(config.resolved.yaml, written when a run starts)")
    if p.dimension == 3:
        raise ExportError(f"{path}: dimension = 3: the lammps-deck export rebuilds 2-D protocols only; "
                          "a 3-D run exports its packing with --format lammps (or liggghts)")
    from workbench.bed import auto_window, build_bed
    protocol = make_protocol(p)
    bed = build_bed(p, protocol.clearance_ratio)
    protocol.prepare(bed)
    _unsupported(p, protocol.plan, path)
    ran = _run_record(run_dir)
    # the run's own window where it is on record (measured on its bed), else the starting estimate
    window = tuple(p.measure.window or ran.get("window") or auto_window(bed, protocol.depth, p.measure.margin))
    state = initial_state(bed, p)
    out = [(DECK_DATA, _data(state, run_dir, _host_area(state)))]
    if np.any(rigid_mask(state)):
        out.append((DECK_RIGID, rigid_file(state, run_dir)))
    out.append((DECK_INPUT, _input(p, run_dir, bed, state, protocol, window, ran)))
    return out


def _unsupported(p, plan: tuple[Stage, ...], path: Path) -> None:
    """ExportError for what the deck cannot run as the workbench does."""
    if p.contact.damping != "tsuji":
        raise ExportError(
            f"{path}: contact.damping = {p.contact.damping!r}: the lammps-deck export needs "
            "tsuji (LAMMPS's delta^1/2 `viscoelastic` damping takes one coefficient per "
            "type pair, the workbench's depends on every contact's R* and m*)")
    for st in plan:
        if getattr(st, "piston", None) is not None:   # (workbench.protocols.compress.PistonStage)
            raise ExportError(
                f"{path}: protocol.kind = 'compress': stage {st.name!r} drives the top wall by a servo "
                f"to {st.piston.pressure:g} Pa, which the lammps-deck export does not translate (LAMMPS's "
                "fix wall/gran moves a wall on a set trajectory, not on a servo); export a run of another protocol")
        if st.local_damping > 0.0:
            raise ExportError(
                f"{path}: protocol.ica.finish.damping: stage {st.name!r} runs Cundall's local damping, "
                "which the lammps-deck export does not translate (export the run with finish.damping: 0)")
        if isinstance(st.young, Ramp):
            raise ExportError(
                f"{path}: {st.young.key}: stage {st.name!r} ramps Young's modulus; the lammps-deck "
                "export runs constant moduli per stage (a ramp would need the pair coefficients "
                "redefined in steps)")
    ramps = {st.gravity for st in plan if isinstance(st.gravity, Ramp)}
    if len(ramps) > 1:
        raise ExportError(f"{path}: the stage plan has {len(ramps)} different gravity ramps; "
                          "the deck writes one")
    if p.schedule:
        raise ExportError(
            f"{path}: schedule: the lammps-deck export translates the protocol's stage plan, not the "
            f"{len(p.schedule)} timed live actions of a saved session (export the run without them)")
    if p.container.segments:
        raise ExportError(
            f"{path}: container.segments: the lammps-deck export represents the box walls "
            "(left, right, floor, top) only, as fix wall/gran planes")


def _run_record(run_dir: Path) -> dict:
    """What the run itself did, where it is on record: stage start times (summary.json) and
    the smallest dt per stage (timeseries.csv)."""
    out = {"stage_times": {}, "dt": _run_time_steps(run_dir)}
    summary = run_dir / "summary.json"
    if summary.is_file():
        try:
            s = json.loads(summary.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            s = {}
        out["stage_times"] = s.get("stage_times_s") or {}
        out["release"] = s.get("release_time_s")
        out["window"] = s.get("window")
    return out


def _end_time(p, plan, i: int, ran: dict) -> tuple[float | None, str]:
    """When stage i ends in the deck, s, and where that time comes from (None: at t_end).

    A set time, else the run's own time for it (summary.json: the settling criterion
    fired then; the deck does not evaluate it), else the latest time, else half of
    stop.max_time; never before `not_before`.
    """
    end = plan[i].end
    if end.never or end.after is not None:
        return None, ""
    nxt = plan[i + 1].name if i + 1 < len(plan) else None
    own = ran["stage_times"].get(nxt) if nxt else None
    if own is None and end.settled is not None:
        own = ran.get("release")
    if end.at is not None:
        t, why = end.at, end.at_key
    elif isinstance(own, (int, float)) and own > 0:
        t, why = float(own), ("the run's own release (summary.json release_time_s: its settling "
                              "criterion fired then; the deck does not evaluate it)")
    elif end.latest is not None:
        t, why = end.latest, (f"{end.latest_key} (the settling criterion is not evaluated by the deck)")
    else:
        t, why = 0.5 * p.stop.max_time, ("half of stop.max_time (no time set and the settling "
                                         "criterion is not evaluated by the deck)")
    if end.not_before is not None and t < end.not_before:
        t, why = end.not_before, why + f"; waits for {end.not_before_key}"
    return t, why


def initial_state(bed, p) -> dict:
    """The bed at t = 0 in the layout of final.npz (rundir.final_arrays), for the data writers."""
    from workbench.rundir import final_arrays
    topo = bed.topology
    owner = topo.element_cluster
    ang = bed.angle[owner]
    off = topo.element_offset
    d = np.column_stack([np.cos(ang) * off[:, 0] - np.sin(ang) * off[:, 1],
                         np.sin(ang) * off[:, 0] + np.cos(ang) * off[:, 1]])
    state = {"cluster_position": bed.position, "cluster_angle": bed.angle, "cluster_velocity": bed.velocity,
             "cluster_omega": bed.omega, "element_position": bed.position[owner] + d,
             "element_coat": np.zeros(topo.n_elements)}
    out = final_arrays(bed, state, 0.0, p)
    out["t"] = 0.0
    return out


def _host_area(state: dict) -> np.ndarray:
    """(m,) each grain's area on its host element (the one at the mass centre), 0 elsewhere.

    The paper's packing fraction counts a grain's whole area when its centre lies in the
    window; the host element's position is that centre (disks: the only element).
    """
    out = np.zeros(state["element_radius"].size)
    dist = np.hypot(*state["element_offset"].T)
    for c, (a, b) in enumerate(zip(state["cluster_start"], state["cluster_end"])):
        out[a + int(np.argmin(dist[a:b]))] = state["cluster_area"][c]
    return out


def _lmp_min(a: str, b: str) -> str:
    """A LAMMPS formula for min(a, b) (the 2021 formulas have no min())."""
    return f"(({a})<({b}))*({a})+(({a})>=({b}))*({b})"


def _run_time_steps(run_dir: Path) -> dict:
    """Smallest dt the run took in each of its stages (timeseries.csv), s; {} without one.

    The engine keeps dt within the measured stability limit of its dashpots, which a
    fixed-step deck cannot follow: the deck takes the smallest step the run needed.
    """
    path = run_dir / "timeseries.csv"
    if not path.exists():
        return {}
    out: dict = {}
    with path.open(encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            try:
                dt = float(row["dt"])
            except (KeyError, ValueError):
                continue
            if math.isfinite(dt) and dt > 0:
                out[row["stage"]] = min(out.get(row["stage"], math.inf), dt)
    return out


def _walls(p, bed, wall: LammpsLaw) -> list[tuple[str, str]]:
    """(fix ID, fix wall/gran arguments) for each box side of the run."""
    names = set(p.container.walls)
    W, H = bed.container
    law = f"wall/gran granular {wall.args(p.contact.tangential, p.contact.clip_tensile)}"
    fixes = []
    if names & {"left", "right"}:
        lo = "0" if "left" in names else "NULL"
        hi = num(W) if "right" in names else "NULL"
        fixes.append(("wall_x", f"all {law} xplane {lo} {hi}"))
    if names & {"floor", "top"}:
        lo = "0" if "floor" in names else "NULL"
        hi = num(H) if "top" in names else "NULL"
        fixes.append(("wall_y", f"all {law} yplane {lo} {hi}"))
    return fixes


def _data(state: dict, run_dir: Path, area: np.ndarray) -> str:
    """deck.data: the initial bed, one atom per element, with molecule IDs and grain areas."""
    m = state["element_radius"].size
    owner = state["element_cluster"]
    ids = np.arange(1, m + 1)
    return (f"LAMMPS data file: initial bed of {run_dir.name}, {owner.max() + 1} grains, {m} "
            "elements (packing workbench, lammps-deck)\n"
            "# SI, 2-D.  Read by in.deck.lammps:  fix props all property/atom mol d_parea ghost "
            "yes\n#   read_data deck.data fix props NULL Properties\n"
            "# Diameter: 2 x the element's real radius (the deck adds coats itself).  Density: "
            "m_grain / sum(4/3 pi r^3)\n#   over the grain's elements (read_data's mass is "
            "density * 4/3 pi r^3 also in 2-D), so each atom has its grain's mass.\n"
            f"# Type {TYPE_SINGLE}: disks (free spheres); type {TYPE_RIGID}: elements of "
            "ellipses (one rigid body per molecule, deck.rigid).\n"
            "# Properties: molecule ID (grain + 1) and d_parea, the grain's area (m^2) on the "
            "element at its centre, 0 elsewhere.\n"
            + atoms_sections(state)
            + "\nProperties\n\n"
            + lines([ids, owner + 1, area]))


def _window(window, disks_only: bool) -> str:
    """Atom-style variables and the reduce compute of the packing fraction in the window.

    Paper's rule: the whole area of every grain whose centre lies in [x0, x1) x [y0, y1).
    Disk beds also get the clipped ("exact") fraction: each disk's area inside the
    window, the product of its fractions inside in x and in y (exact unless it holds a
    window corner).  Areas are the real ones (d_parea), whatever the coats.
    """
    x0, y0, w, h = (float(v) for v in window)
    x1, y1 = x0 + w, y0 + h
    text = (f"variable win_area equal {num(w * h)}   # window [{num(x0)}, {num(x1)}) x "
            f"[{num(y0)}, {num(y1)}), m\n"
            "compute parea all property/atom d_parea\n"
            f"variable in_window atom (x>={num(x0)})*(x<{num(x1)})*(y>={num(y0)})*"
            f"(y<{num(y1)})\n"
            "variable area_paper atom c_parea*v_in_window\n")
    reduce = "v_area_paper"
    if disks_only:
        for side, dist in (("l", f"x-{num(x0)}"), ("r", f"{num(x1)}-x"),
                           ("b", f"y-{num(y0)}"), ("t", f"{num(y1)}-y")):
            text += (f"variable s_{side} atom ({dist})/sqrt(c_parea/PI)\n"
                     f"variable c_{side} atom (v_s_{side}>1)-(v_s_{side}<-1)"
                     f"+(v_s_{side}>=-1)*(v_s_{side}<=1)*v_s_{side}\n"
                     f"variable f_{side} atom (acos(-v_c_{side})+v_c_{side}*"
                     f"sqrt(1-v_c_{side}*v_c_{side}))/PI\n")
        text += "variable area_exact atom c_parea*(v_f_l+v_f_r-1)*(v_f_b+v_f_t-1)\n"
        reduce += " v_area_exact"
    text += (f"compute phi all reduce sum {reduce}\n"
             f"variable phi_paper equal {'c_phi[1]' if disks_only else 'c_phi'}/v_win_area\n")
    if disks_only:
        text += "variable phi_exact equal c_phi[2]/v_win_area\n"
    return text



def _ramp_formula(r: Ramp) -> str:
    """A LAMMPS equal-style formula of elapsed time for a linear Ramp."""
    if r.until <= 0:
        return num(r.end)
    u = num(r.until)
    held = "" if r.end == 1.0 else f"*{num(r.end)}"
    return f"(time<{u})*({num(r.start)}+({num(r.end - r.start)})*time/{u})+(time>={u}){held}"


def _stage_dt(p, bed, protocol, st: Stage, ran: dict) -> float:
    """The stage's time step: the engine's rule at the stage's start, at most the run's smallest there."""
    ts = p.timestep
    v_max = ts.v_max if ts.v_max is not None else (
        st.v_expected if st.v_expected is not None else
        free_fall_speed(bed, protocol.g, st.dt_gravity))
    dt = stage_time_step(p, bed.topology, float(st.young), v_max, st.coat * protocol.full_coat, st.restitution)
    return min(dt, ran["dt"].get(st.name, math.inf))


def _input(p, run_dir: Path, bed, state, protocol, window, ran: dict) -> str:
    """in.deck.lammps: the stage plan, stage by stage."""
    m, kind, plan = p.material, p.protocol.kind, protocol.plan
    tangential, clip = p.contact.tangential, p.contact.clip_tensile
    rigid = rigid_mask(state)
    disks_only = not np.any(rigid)
    ratio = protocol.ratio
    coats = any(st.coat > 0 for st in plan)
    ramp = next((st.gravity for st in plan if isinstance(st.gravity, Ramp)), None)
    gx, gy = (float(v) for v in p.gravity)
    g = math.hypot(gx, gy)
    lamina = m.mass_model == "lamina"
    r = state["element_radius"]
    skin = p.neighbour.skin if p.neighbour.skin is not None else options.default_skin(r)
    skin += 2.0 * ratio * float(np.max(r))
    ends = [_end_time(p, plan, i, ran) for i in range(len(plan))]
    release = next(((i, t, why) for i, (st, (t, why)) in enumerate(zip(plan, ends))
                    if st.coat > 0 and st.coat_end is None and t is not None), None)
    out = [
        f"# LAMMPS input: the {kind} protocol of the packing workbench's run {run_dir.name}, "
        "from its initial bed.\n"
        f"# Checked with LAMMPS {LAMMPS_VERSION} (GRANULAR):  lmp -in {DECK_INPUT} "
        "[-var t_end SECONDS]   (also under mpirun)\n"
        f"# Prints PACKING_FRACTION <phi> (the paper's centre rule in the run's window"
        + (", and PACKING_FRACTION_EXACT, areas clipped to it" if disks_only else "")
        + ") and writes final.dump.\n"
        f"# Preset: {run_dir / 'config.resolved.yaml'}; {bed.n_clusters} grains, "
        f"{bed.n_elements} elements; mass model {m.mass_model!r}.\n"
        f"# Stages (the protocol's stage plan): {', '.join(st.name for st in plan)}.\n"
        + normal_law(p.contact).lammps_comment(tangential)
        + ("# Forces are clipped at 0 (limit_damping), the damping calibrated for it "
           "(contact.clip_tensile).\n" if clip else "")
        + "# LAMMPS 29 Sep 2021 quirks handled here: `damping tsuji` takes a polynomial "
        f"coefficient, not e (c = P^-1({normal_law(p.contact).tsuji_alpha_text}));\n"
        "#   fix wall/gran re-applies that polynomial at every run (walls re-created before "
        "each run) and reads E/(2(1-nu))\n"
        "#   as Y* (E_wall = 2(1-nu) Y*); its Mindlin NULL stiffness is wrong (given "
        "explicitly).\n",
        "\n# ---- protocol times, s\n"
        f"variable t_end     index {num(p.stop.max_time)}   # stop.max_time (the deck runs "
        "it all; override: -var t_end T)\n",
    ]
    if release is not None:
        out.append(f"variable t_release index {num(release[1])}   # release time: {release[2]}\n")
    if coats:
        out.append(f"variable coat_scale equal {num(1.0 + ratio)}   # coated diameter / real "
                   "= 1 + d_c/r (d_c = coat_factor x delta_max, per element)\n")
    out.append(
        "\n# ---- system: SI, 2-D, spheres with molecule IDs and grain areas\n"
        "units           si\n"
        "dimension       2\n"
        + ("atom_style      sphere 1        # 1: diameters change during runs (coats)\n"
           if coats else "atom_style      sphere\n")
        + "atom_modify     map array\n"
        + boundary_line(bed.period)
        + comm_line(None if disks_only else 2.0 * float(np.max(bed.cluster_semi_axes[:, 0])) * (1 + ratio) + skin)
        + "fix             props all property/atom mol d_parea ghost yes\n"
        f"read_data       {DECK_DATA} fix props NULL Properties\n"
        "pair_style      granular\n"
        "neigh_modify    exclude molecule/intra all delay 0 every 1 check yes   # a grain's "
        "elements never interact\n"
        f"neighbor        {num(skin)} bin   # skin: the workbench's plus 2 x the largest coat\n"
        f"group           single type {TYPE_SINGLE}\n"
        f"group           rigid type {TYPE_RIGID}\n")
    if ramp is not None:
        out.append("\n# ---- gravity: the stage plan's ramp k0 g -> g at a uniform rate over "
                   f"{num(ramp.until)} s, then held (equal-style, of elapsed time; {ramp.key})\n"
                   f"variable ramp    equal {_ramp_formula(ramp)}\n"
                   f"variable g_mag   equal {num(g)}*v_ramp\n"
                   "fix             weight single gravity v_g_mag vector "
                   f"{num(gx)} {num(gy)} 0\n")
    elif g > 0:
        out.append("\n# ---- gravity\n"
                   f"fix             weight single gravity {num(g)} vector {num(gx)} {num(gy)} 0\n")
    out.append("\n# ---- integration\n")
    if np.any(~rigid):
        out.append("fix             move_single single "
                   + ("nve/sphere disc   # disk inertia m r^2/2 (lamina)\n" if lamina
                      else "nve/sphere   # disk inertia 2/5 m r^2 (spheres)\n"))
    if np.any(rigid):
        out.append("fix             move_rigid rigid rigid/small molecule infile "
                   f"{DECK_RIGID}" + (" gravity weight" if (g > 0 or ramp is not None) else "")
                   + "   # exact grain mass and inertia\n")
    if coats:
        out.append("# Coats keep every mass (fix adapt mass no); nve/sphere takes a disk's "
                   "inertia from its current, coated\n#   radius (2/5 m (r + d_c)^2: "
                   f"{num((1 + ratio) ** 2 - 1)} relative more than the workbench's) while "
                   "coated; rigid bodies keep theirs.\n")
    out.append("\n# ---- packing fraction in the run's measurement window (real areas)\n"
               + _window(window, disks_only))
    energies = ""
    if np.any(~rigid):
        out.append("compute         ke_single single ke   # J (no thermo `ke`: rigid bodies "
                   "leave it negative degrees of freedom)\n"
                   "compute         erot_single single erotate/sphere\n")
        energies += " c_ke_single c_erot_single"
    if np.any(rigid):
        out.append("compute         ke_rigid all ke/rigid move_rigid\n"
                   "compute         erot_rigid all erotate/rigid move_rigid\n")
        energies += " c_ke_rigid c_erot_rigid"
    out.append(f"thermo_style    custom step time{energies} v_phi_paper"
               + (" v_phi_exact" if disks_only else "") + (" v_ramp" if ramp is not None else "") + "\n"
               "thermo_modify   norm no\n")
    wall_ids: list[str] = []
    for i, st in enumerate(plan):
        dt = _stage_dt(p, bed, protocol, st, ran)
        stage_p = p if st.friction is None else replace(p, material=replace(p.material, friction=st.friction))
        pair, wall = lammps_laws(stage_p, bed.topology, protocol.depth, float(st.young), st.restitution)
        every = max(1, int(round(p.measure.every / dt)))
        t_end, _ = ends[i]
        if release is not None and i == release[0]:
            end = _lmp_min("v_t_release", "v_t_end")
        elif st.end.after is not None:
            end = _lmp_min(f"v_t_start_{st.name}+{num(st.end.after)}", "v_t_end")
        elif t_end is not None:
            end = _lmp_min(num(t_end), "v_t_end")
        else:
            end = "v_t_end"
        out.append(f"\n# ---- stage {i + 1}: {st.name}: {st.note}; until t = {end}\n"
                   f"variable t_start_{st.name} equal $(time)\n")
        if i > 0 and release is not None and i == release[0] + 1:
            out.append("variable t_released equal $(time)\n"
                       'print "RELEASE at t = ${t_released} s"\n')
            if st.coat == 0:
                out.append("# (the coated run's end restored the real diameters: fix coat has "
                           "reset yes; coats removed at once, as the paper)\n")
        out.append(f"# grain-grain: e = {num(st.restitution)} (tsuji coefficient "
                   f"{num(pair.damping)}), Y = {num(float(st.young))} Pa; walls: e = "
                   f"{num(wall.restitution)}, {wall.model.lammps_wall_label} = {num(wall.modulus)}\n"
                   f"pair_coeff      * * {pair.args(tangential, clip)}\n")
        walls = _walls(p, bed, wall)
        out.append("".join(f"unfix           {fid}\n" for fid in wall_ids)
                   + ("unfix           plane\n" if i > 0 else "")
                   + "".join(f"fix             {fid} {args}\n" for fid, args in walls)
                   + "fix             plane all enforce2d\n")
        wall_ids = [fid for fid, _ in walls]
        if st.coat > 0 and st.coat_end is None:
            out.append("fix             coat all adapt 0 atom diameter v_coat_scale scale yes "
                       "mass no reset yes\n")
        if st.coat_end is not None:
            out.append(f"variable shrink_f equal (time-v_t_start_{st.name})/{num(st.end.after)}\n"
                       f"variable shrink_scale equal 1+{num(ratio)}*({num(st.coat)}+"
                       f"({num(st.coat_end - st.coat)})*({_lmp_min('v_shrink_f', '1')}))\n"
                       "fix             shrink all adapt 1 atom diameter v_shrink_scale scale yes "
                       "mass no reset yes\n")
        out.append(f"timestep        {num(dt)}   # the workbench's: min(0.2 Rayleigh time, "
                   "Hertz contact time / 50), at most the run's smallest in this stage\n"
                   f"thermo          {every}\n"
                   f"variable n_{st.name} equal round((({end})-time>0)*(({end})-time)/dt)\n"
                   f'print "STAGE {st.name} from t = $(time) s: ${{n_{st.name}}} steps"\n'
                   f"run             ${{n_{st.name}}}\n")
        if st.coat > 0 and st.coat_end is None:
            out.append("unfix           coat\n")
        if st.coat_end is not None:
            out.append("unfix           shrink   # reset yes: exactly the real diameters\n")
    out.append("\n# ---- results\n"
               'print "PACKING_FRACTION $(v_phi_paper:%.10f)"\n'
               + ('print "PACKING_FRACTION_EXACT $(v_phi_exact:%.10f)"\n' if disks_only else "")
               + "write_dump      all custom final.dump id mol type x y vx vy radius d_parea "
               "modify sort id format float %.17g\n")
    return "".join(out)
