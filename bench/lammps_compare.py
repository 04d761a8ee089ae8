"""Side-by-side benchmark: the workbench engine against LAMMPS on the reference bed, same physics.

The reference bed of ``workbench bench`` (workbench.throughput.reference_tree): glass disks
(rho = 2600 kg/m^3, nu = 0.25, e = 0.2, mu = 0.5, Y = 6.5e6 Pa unless --young), radii
uniform in 1.5-2.5 mm, in a 0.3 m wide open-top box, poured from a 5.5 mm square lattice,
Hertz normal force with Tsuji damping and a Mindlin tangential spring, gravity 9.81 m/s^2
down, masses of spheres (rho 4/3 pi r^3).  Both engines use one time step,
dt = 0.2 x the Rayleigh time of the smallest disk (r = 1.5 mm), given to the workbench as
the preset key ``timestep.dt``.

The workbench Run is built first; its initial state (positions and the lattice's random
initial velocities) is written by the LAMMPS writer (workbench.exports.lammps), and the
LAMMPS deck is assembled from that module's public sections and its translation of the
run's own contact laws (workbench.laws), so both engines start from the same state with
the same contact law.  Three corrections make LAMMPS 29 Sep 2021
realise the workbench's physics (shared/TAICHI-NOTES.md):

- ``damping tsuji`` realises a higher restitution than it is given (0.2 gives about 0.34),
  so the input that realises 0.2 is found by bisection on a two-disk collision run in
  LAMMPS itself, at the benchmark's time step (or taken from --e-input and verified);
- ``fix wall/gran`` uses E/(2(1-nu)) where pairs use E/(2(1-nu^2)), so the walls get
  2(1-nu) Y* (E/(1+nu) for like materials), as every LAMMPS export does;
- ``fix wall/gran`` turns ``tangential mindlin NULL`` into E(2-nu)(1+nu)/4 instead of the
  8 G* of pair_coeff, so every Mindlin stiffness is given explicitly, k_t = 8 G*.

Steps:

1. restitution check: a head-on two-disk collision (r = 2 mm, 1 m/s, no gravity) and a
   disk-floor rebound, in both engines at the benchmark dt; realised e should be 0.2;
2. throughput: LAMMPS on 1 and 2 MPI ranks and the workbench (CPU backend, all threads)
   for --steps steps from the same state, in particle-steps per second (LAMMPS from its
   "Loop time of X on N procs for S steps with A atoms" line; the workbench timed by
   workbench.throughput.time_steps, after its 50 warm-up steps);
3. optional (--settle): the 3000-disk bed settled for --settle-time s in both engines
   (LAMMPS on --settle-ranks ranks), packing fraction in the workbench's measurement window.

Usage (from the repository root; needs ``lmp`` and, for 2 ranks, ``mpirun``):

    .venv/bin/python bench/lammps_compare.py [--elements 27000] [--steps 5000]
        [--young 6.5e6] [--precision f64] [--threads N] [--ranks 1 2] [--repeats 1]
        [--e-input E] [--settle] [--settle-elements 3000] [--settle-time 1.5]
        [--settle-ranks 2] [--work outputs/lammps_compare]
        [--out bench/results/lammps_compare.json]

See bench/README_lammps.md.

All quantities SI (m, s, kg, Pa).  Writes the JSON summary to --out and every LAMMPS
file (data, decks, logs, dumps) under --work.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from workbench import physics, preset, rundir
from workbench.exports import export_run, lammps, load_final
from workbench.exports.text import num
from workbench.atomic import write_text
from workbench.throughput import reference_tree, time_steps
from workbench.session import start_taichi
from workbench.measure import packing_fraction
from workbench.run import Run
from workbench.shapes import inscribed_elements

REPO = Path(__file__).resolve().parents[1]

COLLISION_RADIUS = 2.0e-3    # disk radius of the restitution check, m (the bed's mean)
COLLISION_SPEED = 1.0        # approach speed of the restitution check, m/s
COLLISION_GAP = 1e-7         # initial surface gap of the restitution check, m
CALIBRATION_TOL = 1e-4       # |realised - target| restitution at which the bisection stops
DUMP_COLUMNS = ("id", "mass", "x", "y", "vx", "vy", "omegaz")
LOOP_LINE = re.compile(r"Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms")
NEIGHBOUR_LINE = re.compile(r"Neighbor list builds = (\d+)")
DANGEROUS_LINE = re.compile(r"Dangerous builds = (\d+)")   # rebuilt after a grain moved > skin / 2
BENCH_YOUNG = 6.5e6          # Y of the benchmark bed, Pa (--young)
LAMMPS_DECK = "in.bench.lammps"   # the benchmark deck, next to packing.data


# --------------------------------------------------------------------------- presets

def smallest_radius(tree: dict) -> float:
    """The smallest element radius the tree's first grain group can hold, m: a disk group's
    lower radius, or the tip elements of its glued-particle ellipses."""
    group = tree["grains"][0]
    if group["shape"] == "ellipse":
        a, b = group["semi_axes"]
        return float(np.min(inscribed_elements(a, b, group["elements"])[1]))
    radius = group["radius"]
    return float(min(radius) if isinstance(radius, (list, tuple)) else radius)


def bench_dt(tree: dict) -> float:
    """0.2 x the Rayleigh time of the smallest element the tree can hold, s."""
    m = tree["material"]
    return 0.2 * physics.rayleigh_time(smallest_radius(tree), m["density"], m["young"], m["poisson"])


def bed_tree(elements: int, young: float, precision: str, threads: int | None,
             dt: float | None = None, shape: str = "disk") -> dict:
    """The reference bed (workbench.throughput.reference_tree) of `elements` elements, disks or
    9-element ellipses, with Young's modulus `young` (Pa) and the fixed time step `dt` (s;
    default: :func:`bench_dt`).  The neighbour skin is LAMMPS's in the deck (``neighbor
    ${rmin} bin``: the smallest radius), so both engines rebuild their lists about as often."""
    tree = reference_tree(shape, elements, precision, threads)
    tree["name"] = f"bed_{elements}" if shape == "disk" else f"bed_{shape}_{elements}"
    tree["material"]["young"] = young
    tree["neighbour"] = {"skin": smallest_radius(tree)}
    tree["timestep"] = {"dt": dt if dt is not None else bench_dt(tree)}
    return tree


def collision_tree(case: str, bed: dict) -> dict:
    """Two disks meeting head-on (``pair``) or one disk falling onto the floor (``wall``).

    Material, contact law, precision, threads and dt are the bed's; no gravity.  Radius
    COLLISION_RADIUS, approach speed COLLISION_SPEED (pair: +-v/2 each), surfaces
    COLLISION_GAP apart, in a 0.1 m box whose only wall (``wall`` case) is the floor.
    """
    r, v, gap, mid = COLLISION_RADIUS, COLLISION_SPEED, COLLISION_GAP, 0.05
    if case == "pair":
        positions = [[mid - r - gap / 2, mid], [mid + r + gap / 2, mid]]
        velocities, walls = [[v / 2, 0.0], [-v / 2, 0.0]], []
    else:
        positions, velocities, walls = [[mid, r + gap]], [[0.0, -v]], ["floor"]
    group = {"shape": "disk", "count": len(positions), "radius": r, "placement": "explicit",
             "positions": positions, "velocities": velocities}
    return {"name": f"collision_{case}", "seed": 1, "precision": bed["precision"],
            "threads": bed["threads"], "gravity": [0.0, 0.0],
            "container": {"width": 0.1, "height": 0.1, "walls": walls},
            "material": dict(bed["material"]), "contact": dict(bed["contact"]),
            "grains": [group], "stop": {"max_time": 1.0, "when_packed": False},
            "timestep": dict(bed["timestep"])}


def collision_steps(case: str, tree: dict) -> int:
    """Steps that cover the collision and the separation: 3 elastic Hertz contact times."""
    m = tree["material"]
    mass = m["density"] * 4.0 / 3.0 * math.pi * COLLISION_RADIUS ** 3
    share = 0.5 if case == "pair" else 1.0           # m* and R* of like disks, or disk-wall
    y_eff = physics.effective_young(m["young"], m["poisson"], m["young"], m["poisson"])
    t_el = physics.hertz_contact_time(share * mass, share * COLLISION_RADIUS, y_eff,
                                      COLLISION_SPEED)
    return math.ceil(3.0 * t_el / tree["timestep"]["dt"]) + 5


def realised_restitution(case: str, before: np.ndarray, after: np.ndarray) -> float:
    """Normal restitution from (n, 2) velocities (m/s) before and after: pair along x, wall along y."""
    if case == "pair":
        return -float(after[0, 0] - after[1, 0]) / float(before[0, 0] - before[1, 0])
    return -float(after[0, 1]) / float(before[0, 1])


# --------------------------------------------------------------------------- workbench

def start_run(tree: dict, before=None) -> Run:
    """Start Taichi (CPU backend, the tree's precision and threads) and a started Run of `tree`;
    `before(world)` first, where given (a build switch must be set before the stepping kernels
    compile, and the start's priming compiles them)."""
    start_taichi("cpu", tree["precision"], tree["threads"])
    run = Run(preset.from_tree(tree, f"<lammps_compare {tree['name']}>"), None, arch="cpu")
    if before is not None:
        before(run.world)
    run.start()
    return run


def export_initial_state(run: Run, run_dir: Path) -> tuple[dict, Path]:
    """Write the run's current state as a finished run (final.npz, config.resolved.yaml) in
    `run_dir` and export it for LAMMPS (export_run: packing.data and in.packing.lammps).

    Returns the arrays as the exporter read them back, and the LAMMPS folder.
    """
    rundir.write_config(run_dir / "config.resolved.yaml", run.p)
    rundir.write_final(run_dir / "final.npz",
                       rundir.final_arrays(run.bed, run.world.state(), 0.0, run.p))
    lammps_dir = export_run(run_dir, "lammps")[0].parent
    return load_final(run_dir / "final.npz"), lammps_dir


def step_world(run: Run, steps: int, chunk: int = 200) -> None:
    """Advance the run's world `steps` steps, `chunk` at a time (no protocol, no measurement)."""
    done = 0
    while done < steps:
        n = min(chunk, steps - done)
        run.world.step(n)
        done += n


def kinetic_energy(run: Run, velocity: np.ndarray, omega: np.ndarray) -> float:
    """Translational plus rotational kinetic energy of the run's grains at the given state, J."""
    topo = run.bed.topology
    return 0.5 * float(np.sum(topo.cluster_mass * np.sum(velocity ** 2, axis=1))
                       + np.sum(topo.cluster_inertia * omega ** 2))


def max_overlap_ratio(position: np.ndarray, radius: np.ndarray, width: float) -> float:
    """Largest overlap over disk pairs, (r_i + r_j - |x_i - x_j|) / min(r_i, r_j), and over the
    floor and side walls, (r - distance) / r; 0 when nothing overlaps.  Brute force in blocks."""
    worst = 0.0
    for lo in range(0, len(radius), 512):
        p, r = position[lo:lo + 512], radius[lo:lo + 512]
        d = np.hypot(p[:, None, 0] - position[None, :, 0], p[:, None, 1] - position[None, :, 1])
        ov = (r[:, None] + radius[None, :] - d) / np.minimum(r[:, None], radius[None, :])
        ov[np.arange(len(r)), lo + np.arange(len(r))] = 0.0          # not with itself
        worst = max(worst, float(ov.max()))
    walls = np.column_stack([position[:, 1], position[:, 0], width - position[:, 0]])
    return max(worst, float(np.max((radius[:, None] - walls) / radius[:, None])), 0.0)


# --------------------------------------------------------------------------- LAMMPS

def lammps_deck(final: dict, run_dir: Path, dt: float, e_input: float, dump: str | None) -> str:
    """The benchmark deck: its settings, then the lammps export's system, contacts, motion and
    run sections, with the run's own laws (workbench.laws) except the tsuji input, ``${e}``.

    ``e``, ``dt`` and ``nsteps`` are index variables (``-var NAME VALUE`` overrides them);
    `e_input` is the restitution given to ``damping tsuji``, `dt` the time step (s).
    With `dump`, the atoms are written to that file (DUMP_COLUMNS) after the run.
    """
    p = lammps.run_preset(run_dir)
    topo = lammps.final_topology(final)
    pair, wall = lammps.lammps_laws(p, topo, float(np.max(final["element_position"][:, 1])),
                                    p.material.young, p.material.restitution)
    pair, wall = (dataclasses.replace(law, damping="${e}") for law in (pair, wall))
    settings = (
        f"# LAMMPS deck of bench/lammps_compare.py on the initial state of {run_dir.name}.\n"
        f"# Checked with LAMMPS {lammps.LAMMPS_VERSION}:  lmp -in {LAMMPS_DECK} "
        "[-var nsteps N] [-var e E] [-var dt DT]\n\n"
        f"variable e       index {num(e_input)}   # given to damping tsuji: realises "
        f"e = {num(p.material.restitution)} head-on at dt (see lammps_compare.json)\n"
        f"variable dt      index {num(dt)}   # time step, s (the workbench's)\n"
        "variable nsteps  index 1000\n")
    sections = [settings, lammps.system_section(final), lammps.contacts_section(final, p, pair, wall),
                lammps.motion_section(final, tuple(p.gravity)), lammps.run_section(final)]
    if dump is not None:
        sections.append(f"write_dump      all custom {dump} {' '.join(DUMP_COLUMNS)} "
                        "modify sort id format float %.17g\n")
    return "\n".join(sections)


def write_deck(final: dict, run_dir: Path, lammps_dir: Path, dt: float, e_input: float,
               dump: str | None = None) -> Path:
    """Write :func:`lammps_deck` as LAMMPS_DECK next to packing.data; returns its path."""
    return write_text(lammps_dir / LAMMPS_DECK, lammps_deck(final, run_dir, dt, e_input, dump))


def lammps_command(ranks: int) -> list[str]:
    """The command line that starts `lmp` on `ranks` MPI ranks (mpirun, as root if need be)."""
    lmp = shutil.which("lmp")
    if lmp is None:
        sys.exit("lammps_compare: LAMMPS (lmp) is not on PATH: apt-get install -y lammps")
    mpirun = shutil.which("mpirun")
    if mpirun is None:
        if ranks == 1:
            return [lmp]
        sys.exit("lammps_compare: mpirun is missing: apt-get install -y -qq openmpi-bin")
    root = ["--allow-run-as-root"] if os.geteuid() == 0 else []
    return [mpirun, *root, "-np", str(ranks), lmp]


def run_lammps(deck: Path, ranks: int, variables: dict, log: str) -> dict:
    """Run `deck` in its folder on `ranks` ranks with ``-var`` `variables`; parse its timing.

    Returns ranks, steps, atoms, loop_s (LAMMPS's loop time, s), particle_steps_per_s
    and neighbour_builds.  Exits with LAMMPS's last lines when it fails.
    """
    args = [*lammps_command(ranks), "-nocite", "-screen", "none", "-log", log, "-in", deck.name]
    for name, value in variables.items():
        args += ["-var", name, str(value)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(args, cwd=deck.parent, env=env, capture_output=True, text=True)
    text = (deck.parent / log).read_text() if (deck.parent / log).is_file() else ""
    loops = LOOP_LINE.findall(text)
    if proc.returncode != 0 or not loops:
        tail = "\n".join((text + proc.stdout + proc.stderr).strip().splitlines()[-15:])
        sys.exit(f"lammps_compare: LAMMPS failed on {deck} ({' '.join(args)}):\n{tail}")
    loop_s, procs, steps, atoms = loops[-1]
    builds = NEIGHBOUR_LINE.findall(text)
    dangerous = DANGEROUS_LINE.findall(text)
    if dangerous and int(dangerous[-1]):
        sys.exit(f"lammps_compare: LAMMPS reports {dangerous[-1]} dangerous neighbour builds on {deck} "
                 "(a list rebuilt after a grain had moved more than half the skin): not the "
                 "workbench's physics; the deck needs neigh_modify delay 0 every 1 check yes")
    return {"ranks": int(procs), "steps": int(steps), "atoms": int(atoms),
            "loop_s": float(loop_s),
            "particle_steps_per_s": int(atoms) * int(steps) / float(loop_s),
            "neighbour_builds": int(builds[-1]) if builds else None,
            "dangerous_builds": int(dangerous[-1]) if dangerous else None}


def read_dump(path: Path) -> dict[str, np.ndarray]:
    """The columns DUMP_COLUMNS of a LAMMPS text dump (one snapshot, sorted by id), SI."""
    lines = path.read_text().splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    if lines[head].split()[2:] != list(DUMP_COLUMNS):
        sys.exit(f"lammps_compare: {path}: unexpected columns {lines[head]!r}")
    data = np.loadtxt(lines[head + 1:], ndmin=2)
    return {name: data[:, i] for i, name in enumerate(DUMP_COLUMNS)}


def lammps_final_state(lammps_dir: Path, dump: str) -> dict[str, np.ndarray]:
    """A LAMMPS run's dumped atoms as position (n, 2), velocity (n, 2), omega (n,), mass (n,)."""
    d = read_dump(lammps_dir / dump)
    return {"position": np.column_stack([d["x"], d["y"]]),
            "velocity": np.column_stack([d["vx"], d["vy"]]), "omega": d["omegaz"],
            "mass": d["mass"]}


# --------------------------------------------------------------------------- step 1: restitution

class LammpsCollision:
    """One collision case: run in the workbench at once, exported for LAMMPS, where it
    realises a restitution for any ``damping tsuji`` input."""

    DUMP = "after.dump"

    def __init__(self, case: str, tree: dict, work: Path):
        self.case, self.steps = case, collision_steps(case, tree)
        self.dt = tree["timestep"]["dt"]
        run = start_run(tree)
        self.before = run.world.state()["cluster_velocity"]
        self.mass = run.bed.topology.cluster_mass.copy()
        run_dir = work / tree["name"]
        final, self.lammps_dir = export_initial_state(run, run_dir)
        self.deck = write_deck(final, run_dir, self.lammps_dir, self.dt,
                               tree["material"]["restitution"], self.DUMP)
        step_world(run, self.steps)
        self.workbench = realised_restitution(case, self.before,
                                              run.world.state()["cluster_velocity"])
        self.runs = 0

    def restitution(self, e_input: float, dt: float | None = None) -> float:
        """Realised restitution in LAMMPS for the tsuji input `e_input`, at `dt` (s; default
        the bench dt) over the same simulated time."""
        dt = dt or self.dt
        variables = {"e": num(e_input), "dt": num(dt),
                     "nsteps": math.ceil(self.steps * self.dt / dt)}
        run_lammps(self.deck, 1, variables, "log.collision")
        self.runs += 1
        return realised_restitution(self.case, self.before,
                                    lammps_final_state(self.lammps_dir, self.DUMP)["velocity"])

    def mass_mismatch(self) -> float:
        """Largest relative difference between LAMMPS's atom masses (last run) and the
        workbench's, 1."""
        lammps_mass = lammps_final_state(self.lammps_dir, self.DUMP)["mass"]
        return float(np.max(np.abs(lammps_mass - self.mass) / self.mass))


def calibrate_tsuji(collision: LammpsCollision, target: float, tol: float = CALIBRATION_TOL,
                    iterations: int = 30) -> dict:
    """The ``damping tsuji`` input whose realised head-on restitution in LAMMPS is `target`.

    Bisection in log e on [1e-3, 0.999] (the realised value rises with the input).
    Returns e_input, realised, and the (input, realised) history.
    """
    lo, hi = 1e-3, 0.999
    history = [(lo, collision.restitution(lo)), (hi, collision.restitution(hi))]
    if not history[0][1] < target < history[1][1]:
        sys.exit(f"lammps_compare: no tsuji input in [{lo}, {hi}] realises e = {target} "
                 f"(realised {history[0][1]:.4f} to {history[1][1]:.4f})")
    for _ in range(iterations):
        mid = math.sqrt(lo * hi)
        cor = collision.restitution(mid)
        history.append((mid, cor))
        if abs(cor - target) <= tol:
            break
        lo, hi = (mid, hi) if cor < target else (lo, mid)
    e_input, realised = min(history, key=lambda h: abs(h[1] - target))
    return {"e_input": e_input, "realised": realised, "tolerance": tol,
            "history": [{"e_input": e, "realised": c} for e, c in history]}


def restitution_check(bed: dict, work: Path, e_input: float | None) -> dict:
    """Step 1: the tsuji input for LAMMPS (calibrated unless `e_input` is given) and the
    realised restitution of a head-on pair and a floor rebound in both engines at the bench dt."""
    target = bed["material"]["restitution"]
    cases = {case: LammpsCollision(case, collision_tree(case, bed), work) for case in ("pair", "wall")}
    pair = cases["pair"]
    if e_input is None:
        calibration = calibrate_tsuji(pair, target)
    else:
        calibration = {"e_input": e_input, "realised": pair.restitution(e_input),
                       "tolerance": None, "history": []}
    e_input = calibration["e_input"]
    calibration.update({
        "target": target, "dt": pair.dt, "lammps_runs": pair.runs,
        "uncorrected_realised": pair.restitution(target),
        "fine_dt": pair.dt / 10, "realised_at_fine_dt": pair.restitution(e_input, pair.dt / 10)})
    result = {"calibration": calibration}
    for case, collision in cases.items():
        result[case] = {"steps": collision.steps, "speed": COLLISION_SPEED,
                        "radius": COLLISION_RADIUS, "lammps": collision.restitution(e_input),
                        "lammps_mass_mismatch": collision.mass_mismatch(),
                        "workbench": collision.workbench}
    return result


# --------------------------------------------------------------------------- steps 2 and 3

def load_average() -> float:
    """1-minute load average of the machine (number of runnable processes)."""
    return os.getloadavg()[0]


def throughput(bed: dict, work: Path, e_input: float, steps: int, ranks: list[int],
               repeats: int = 1) -> dict:
    """Step 2: particle-steps per second of LAMMPS on each of `ranks` and of the workbench,
    `steps` steps each from the same initial state, `repeats` times each (the workbench
    restored from a checkpoint of that state before each repeat); the fastest counts."""
    run = start_run(bed)
    run_dir = work / bed["name"]
    final, lammps_dir = export_initial_state(run, run_dir)
    deck = write_deck(final, run_dir, lammps_dir, bed["timestep"]["dt"], e_input)
    results = {"elements": run.world.m, "dt": float(run.world.dt[None]), "steps": steps,
               "repeats": repeats, "data_file": str(lammps_dir / "packing.data"),
               "deck": str(deck), "lammps": []}
    for n in ranks:
        tries = []
        for k in range(repeats):
            load = load_average()
            tries.append(run_lammps(deck, n, {"nsteps": steps}, f"log.bench.{n}.{k}")
                         | {"load_1min_before": load})
            r = tries[-1]
            print(f"  LAMMPS {n} rank(s): {r['particle_steps_per_s']:.3e} particle-steps/s "
                  f"({r['loop_s']:.2f} s loop, {r['neighbour_builds']} neighbour builds, "
                  f"load {load:.2f})", flush=True)
        best = max(tries, key=lambda r: r["particle_steps_per_s"])
        results["lammps"].append(best | {"tries": [r["particle_steps_per_s"] for r in tries]})
    start = run.world.checkpoint()
    tries = []
    for _ in range(repeats):
        run.world.restore(start)
        load = load_average()
        tries.append(time_steps(run, steps) | {"load_1min_before": load})
        w = tries[-1]
        print(f"  workbench ({bed['threads'] or os.cpu_count()} threads, {bed['precision']}): "
              f"{w['element_steps_per_s']:.3e} particle-steps/s ({w['wall_s']:.2f} s, "
              f"{w['rebuilds']} neighbour rebuilds, load {load:.2f})", flush=True)
    best = max(tries, key=lambda r: r["element_steps_per_s"])
    results["workbench"] = best | {
        "particle_steps_per_s": best["element_steps_per_s"],
        "tries": [r["element_steps_per_s"] for r in tries], "warnings": run.ctl.warnings,
        "threads": bed["threads"] or os.cpu_count(), "precision": bed["precision"]}
    return results


def settle_check(bed: dict, work: Path, e_input: float, settle_time: float, ranks: int) -> dict:
    """Step 3: the bed settled for `settle_time` s (same steps) in both engines; packing
    fraction (exact, and the paper's rule) in the workbench's window, E_k / E_ref, and the
    wall time of each (s; LAMMPS's start-up and the workbench's first-step JIT included)."""
    run = start_run(bed)
    run_dir = work / bed["name"]
    final, lammps_dir = export_initial_state(run, run_dir)
    dt = bed["timestep"]["dt"]
    steps = math.ceil(settle_time / dt)
    dump = "settled.dump"
    deck = write_deck(final, run_dir, lammps_dir, dt, e_input, dump)
    t0 = time.perf_counter()
    timing = run_lammps(deck, ranks, {"nsteps": steps}, "log.settle")
    lammps_wall = time.perf_counter() - t0
    lmp = lammps_final_state(lammps_dir, dump)
    t0 = time.perf_counter()
    step_world(run, steps)
    workbench_wall = time.perf_counter() - t0
    st = run.world.state()
    states = {"lammps": (lmp["position"], lmp["velocity"], lmp["omega"], lammps_wall),
              "workbench": (st["cluster_position"], st["cluster_velocity"], st["cluster_omega"],
                            workbench_wall)}
    result = {"elements": run.world.m, "time": steps * dt, "steps": steps, "dt": dt,
              "window": list(run.window), "lammps_ranks": timing["ranks"]}
    for name, (pos, vel, om, wall) in states.items():
        phi, phi_paper = packing_fraction(run.bed, pos, np.zeros(len(pos)), run.window)
        result[name] = {"packing_fraction": phi, "packing_fraction_paper": phi_paper,
                        "e_k_over_e_ref": kinetic_energy(run, vel, om) / run.e_ref,
                        "max_overlap_ratio": max_overlap_ratio(pos, run.bed.topology.element_radius,
                                                               run.bed.container[0]),
                        "wall_s": wall}
    return result


# --------------------------------------------------------------------------- whole pours

def workbench_pour(tree: dict, run_dir: Path, threads: int | None, serial: bool, arch: str = "cpu") -> dict:
    """One whole run of `tree` through ``workbench run`` (a subprocess, as a user runs it):
    `threads` CPU threads (None: all), the serial path or the default (auto) one, on Taichi's
    `arch` backend.  Returns the process's wall time (start-up and JIT included), the run's
    own wall time and its step count."""
    tree = dict(tree, threads=threads, engine={"stepping": "serial" if serial else "auto"})
    run_dir.mkdir(parents=True, exist_ok=True)
    preset_file = write_text(run_dir / "preset.yaml", yaml.safe_dump(tree, sort_keys=False))
    out = run_dir / "out"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "workbench", "run", str(preset_file), "--no-render",
                           "--arch", arch, "--out", str(out)], cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"lammps_compare: workbench run failed on {preset_file}:\n{proc.stderr[-3000:]}")
    s = json.loads((out / "summary.json").read_text())
    return {"threads": threads, "path": "serial" if serial else "auto", "arch": arch, "stepping": s["stepping"],
            "precision": s["precision"], "process_wall_s": wall,
            "run_wall_s": s["wall_time_s"], "steps": s["steps"], "packing_fraction": s["packing_fraction"],
            "contact_steps": s["contact_steps"], "neighbour_rebuilds": s["neighbour_rebuilds"]}


def pour_tree(elements: int, steps: int, young: float, precision: str, shape: str = "disk",
              dt: float | None = None) -> dict:
    """The benchmark bed (:func:`bed_tree`) poured from the lattice for `steps` steps at its dt,
    ten measurements along the way and no stop when packed."""
    bed = bed_tree(elements, young, precision, None, dt, shape=shape)
    dt = bed["timestep"]["dt"]
    bed["stop"] = {"max_time": steps * dt * (1 - 1e-9), "when_packed": False}
    bed["measure"] = {"every": steps * dt / 10}
    return bed


def wall_summary(tries: list[dict]) -> dict:
    """The median and the best of the tries' process wall times, s."""
    walls = sorted(t["process_wall_s"] for t in tries)
    return {"median_wall_s": walls[len(walls) // 2], "best_wall_s": walls[0]}


def pour_compare(beds: list[tuple[int, int]], young: float, precision: str, work: Path, e_input: float,
                 ranks: list[int], threads: list[int], repeats: int, shape: str = "disk",
                 dt: float | None = None) -> list[dict]:
    """Whole pours from the lattice, `steps` steps at the bench dt in both engines from the same
    state: LAMMPS on each of `ranks` (its process wall time, start-up included, and its loop
    time) and ``workbench run`` on each of `threads` (the default path, after one untimed
    warm-up run each), `repeats` rounds with the engines interleaved, so a drift of the machine's
    speed falls on all of them alike."""
    results = []
    for elements, steps in beds:
        bed = pour_tree(elements, steps, young, precision, shape, dt)
        bed_dt = bed["timestep"]["dt"]
        run = start_run(bed)
        run_dir = work / (f"pour_{elements}" if shape == "disk" else f"pour_{shape}_{elements}")
        final, lammps_dir = export_initial_state(run, run_dir)
        deck = write_deck(final, run_dir, lammps_dir, bed_dt, e_input)
        run_clusters = run.bed.topology.n_clusters
        del run
        configs = [("lammps", n, None) for n in ranks] + [("workbench", t, False) for t in threads]
        tries = {c: [] for c in configs}
        cold = {}   # a first, untimed run of each workbench configuration: Taichi compiles and
        for c in configs:   # caches the kernels of a new bed (about 5-15 s), later runs load them
            if c[0] == "workbench":
                r = workbench_pour(bed, run_dir / f"wb_{c[1]}_warm_up", c[1], c[2])
                cold[c] = r["process_wall_s"]
                print(f"  {elements} {shape} elements, workbench {c[1]} thread(s), warm-up run "
                      f"(kernel cache filled): {r['process_wall_s']:.2f} s", flush=True)
        for k in range(repeats):
            for c in configs:
                engine, n, serial = c
                load = load_average()
                if engine == "lammps":
                    t0 = time.perf_counter()
                    r = run_lammps(deck, n, {"nsteps": steps}, f"log.pour.{n}.{k}")
                    r["process_wall_s"] = time.perf_counter() - t0
                    label = f"LAMMPS {n} rank(s)"
                else:
                    r = workbench_pour(bed, run_dir / f"wb_{n}_{'serial' if serial else 'parallel'}_{k}", n, serial)
                    label = f"workbench {n} thread(s), {r['path']}"
                r["load_1min_before"] = load
                tries[c].append(r)
                print(f"  {elements} {shape} elements, {steps} steps, {label}: {r['process_wall_s']:.2f} s "
                      f"(load {load:.2f})", flush=True)
        rows = []
        for c, rs in tries.items():
            rows.append({"engine": c[0], "ranks_or_threads": c[1],
                         "path": None if c[2] is None else ("serial" if c[2] else "auto"),
                         **wall_summary(rs), "tries": rs, "warm_up_wall_s": cold.get(c)})
        lmp2 = min((r for r in rows if r["engine"] == "lammps"), key=lambda r: abs(r["ranks_or_threads"] - 2))
        for r in rows:
            r["ratio_lammps_over_this"] = lmp2["median_wall_s"] / r["median_wall_s"]
        results.append({"shape": shape, "elements": elements, "clusters": int(run_clusters),
                        "steps": steps, "dt": bed_dt, "reference": f"LAMMPS "
                        f"{lmp2['ranks_or_threads']} ranks, median", "rows": rows})
    return results


# --------------------------------------------------------------------------- main

def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--elements", type=int, default=27000, help="disks in the timed bed")
    ap.add_argument("--steps", type=int, default=5000, help="timed steps in each engine")
    ap.add_argument("--young", type=float, default=BENCH_YOUNG, help="Young's modulus Y, Pa")
    ap.add_argument("--precision", choices=["f64", "f32"], default="f64",
                    help="workbench float type (LAMMPS is double precision)")
    ap.add_argument("--threads", type=int, default=None, help="workbench CPU threads (default all)")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2], help="LAMMPS MPI rank counts")
    ap.add_argument("--repeats", type=int, default=1,
                    help="timed runs per engine from the same state; the fastest counts")
    ap.add_argument("--e-input", type=float, default=None,
                    help="restitution given to LAMMPS's damping tsuji (default: calibrated)")
    ap.add_argument("--settle", action="store_true", help="also compare settled packing fractions")
    ap.add_argument("--settle-elements", type=int, default=3000, help="disks in the settled bed")
    ap.add_argument("--settle-time", type=float, default=1.5, help="settling time, s")
    ap.add_argument("--settle-ranks", type=int, default=2, help="LAMMPS MPI ranks of the settle run")
    ap.add_argument("--pour", nargs="+", default=None, metavar="ELEMENTS:STEPS",
                    help="time whole pours instead (e.g. 3000:24000 27000:15000) through workbench run")
    ap.add_argument("--pour-shape", choices=["disk", "ellipse"], default="disk",
                    help="grains of the whole pours: disks, or 9-element ellipses (LAMMPS: rigid/small)")
    ap.add_argument("--pour-dt", type=float, default=None,
                    help="time step of the whole pours and of the restitution calibration, s (default "
                         "0.2 x the Rayleigh time of the smallest element)")
    ap.add_argument("--pour-threads", type=int, nargs="+", default=[1, 2],
                    help="workbench thread counts of the whole pours")
    ap.add_argument("--work", type=Path, default=REPO / "outputs" / "lammps_compare",
                    help="folder for the exported runs and every LAMMPS file")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "lammps_compare.json",
                    help="JSON summary")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    bed = bed_tree(a.elements, a.young, a.precision, a.threads, a.pour_dt if a.pour else None,
                   shape=a.pour_shape if a.pour else "disk")
    doc = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, "
                      f"python {platform.python_version()}",
           "load_1min_start": load_average(),
           "command": " ".join(["bench/lammps_compare.py",
                                *(argv if argv is not None else sys.argv[1:])]),
           "lammps_version": lammps.LAMMPS_VERSION,
           "material": bed["material"], "contact": bed["contact"], "dt": bed["timestep"]["dt"],
           "lammps_laws": "the run's own laws (workbench.laws via workbench.exports.lammps.lammps_laws): "
                          "pair_coeff * * hertz/material E ${e} nu tangential mindlin 8G* x_t mu damping "
                          "tsuji; walls E_wall = 2(1-nu) Y*, explicit k_t = 8 G*"}
    print(f"dt = {doc['dt']:.5g} s (0.2 x Rayleigh time at r = {smallest_radius(bed) * 1e3:.3g} mm: "
          f"{bench_dt(bed):.5g} s; Y = {a.young:g} Pa); "
          f"load {doc['load_1min_start']:.2f}", flush=True)

    print("1. restitution (head-on, no gravity, at the bench dt)", flush=True)
    rest = restitution_check(bed, a.work, a.e_input)
    cal = rest["calibration"]
    print(f"  LAMMPS tsuji input {cal['e_input']:.5f} realises {cal['realised']:.4f} "
          f"(input {cal['target']} realises {cal['uncorrected_realised']:.4f}; "
          f"at dt/10 the input {cal['e_input']:.5f} realises {cal['realised_at_fine_dt']:.4f})")
    for case in ("pair", "wall"):
        r = rest[case]
        print(f"  {case}: LAMMPS {r['lammps']:.4f}, workbench {r['workbench']:.4f} "
              f"(LAMMPS masses off by {r['lammps_mass_mismatch']:.1e})", flush=True)
    doc["restitution"] = rest

    if a.pour:
        beds = [tuple(int(v) for v in b.split(":")) for b in a.pour]
        print(f"2. whole pours: {beds}, {a.repeats} rounds", flush=True)
        doc["pours"] = pour_compare(beds, a.young, a.precision, a.work, cal["e_input"], a.ranks,
                                    a.pour_threads, a.repeats, a.pour_shape, a.pour_dt)
        for p in doc["pours"]:
            for r in p["rows"]:
                print(f"  {p['shape']} {p['elements']} x {p['steps']}: {r['engine']} {r['ranks_or_threads']} "
                      f"{r['path'] or ''}: median {r['median_wall_s']:.2f} s, "
                      f"LAMMPS-2/this {r['ratio_lammps_over_this']:.2f}")
        doc["load_1min_end"] = load_average()
        write_text(a.out, json.dumps(doc, indent=2) + "\n")
        print(f"written {a.out}")
        return 0

    print(f"2. throughput: {a.elements} disks, {a.steps} steps", flush=True)
    tp = throughput(bed, a.work, cal["e_input"], a.steps, a.ranks, a.repeats)
    ref = next((r for r in tp["lammps"] if r["ranks"] == 2), tp["lammps"][-1])
    tp["ratio_workbench_over_lammps"] = {
        "ranks": ref["ranks"],
        "value": tp["workbench"]["particle_steps_per_s"] / ref["particle_steps_per_s"]}
    print(f"  workbench / LAMMPS {ref['ranks']} ranks = "
          f"{tp['ratio_workbench_over_lammps']['value']:.2f}", flush=True)
    doc["throughput"] = tp

    doc["settle"] = None
    if a.settle:
        print(f"3. settle: {a.settle_elements} disks for {a.settle_time} s", flush=True)
        settle_bed = bed_tree(a.settle_elements, a.young, a.precision, a.threads, bed["timestep"]["dt"])
        s = settle_check(settle_bed, a.work, cal["e_input"], a.settle_time, a.settle_ranks)
        for name in ("lammps", "workbench"):
            r = s[name]
            print(f"  {name}: phi = {r['packing_fraction']:.4f} (paper's rule "
                  f"{r['packing_fraction_paper']:.4f}), E_k/E_ref = {r['e_k_over_e_ref']:.2e}, "
                  f"max overlap {r['max_overlap_ratio']:.2e} r, {r['wall_s']:.0f} s", flush=True)
        doc["settle"] = s

    doc["load_1min_end"] = load_average()
    write_text(a.out, json.dumps(doc, indent=2) + "\n")
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
