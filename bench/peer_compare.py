"""Whole pours: `workbench run` against LAMMPS running the lean reference deck of the P1 pour.

    .venv/bin/python bench/peer_compare.py [--peers ../shared/peers] [--pour 3000:24000 27000:5000]
        [--rounds 3] [--ranks 2] [--threads 2] [--skin 0.001] [--work outputs/peer_compare]
        [--out bench/results/peer_compare.json]

The peer's side is the standard deck of the peers folder (`lammps/in.p1`, `-var mode tput`, its
initial state written by `gen_lattice.py N`; see that folder's README.md), not a deck exported
by the workbench: no per-atom property fixes or molecule exclusions, which slow LAMMPS down.
The workbench's side is the benchmark bed of `bench/lammps_compare.py --pour` (the same
distribution: glass disks of radii uniform in 1.5-2.5 mm on a 5.5 mm lattice in a 0.3 m open
box, Y = 6.5e6 Pa, e = 0.2, mu = 0.5, Hertz-Tsuji with Mindlin, dt = 0.2 x the Rayleigh time
of the smallest disk) with the deck's neighbour skin (`--skin`, 1 mm), poured for the same
number of steps. The two beds are drawn by different generators, so they are two
realisations of one bed, not one state.

Every try is a whole process, as a user runs it. Per bed, first one `workbench run` with an
empty kernel cache of its own (TI_OFFLINE_CACHE_FILE_PATH under --work): the first run of a
bed of that size, when Taichi compiles every kernel. Then `--rounds` rounds, the engines
taking turns, so a drift of the machine's speed falls on both alike; the workbench loads
its kernels from that cache. Recorded for each try: the process's wall time and the loop's
(LAMMPS: its "Loop time"; the workbench: summary.json's wall_time_s, from the world's
priming, kernel loads included, to the summary). Prints a Markdown table of the ranges and
writes every try to --out.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from lammps_compare import (BENCH_YOUNG, LOOP_LINE, load_average, lammps_command,  # noqa: E402
                            pour_tree, workbench_pour)

DEFAULT_PEERS = REPO.parent / "shared" / "peers"
DECK = Path("lammps") / "in.p1"
BED = re.compile(r"^(\d+):(\d+)$")


def peer_lammps(peers: Path, data: Path, steps: int, ranks: int, young: float, log: Path) -> dict:
    """One LAMMPS process of the lean deck on `ranks` ranks (a 2 x 1 processor grid on two):
    its wall time and its loop time, s."""
    px, py = (ranks, 1)
    args = [*lammps_command(ranks), "-nocite", "-screen", "none", "-log", str(log),
            "-in", str(peers / DECK), "-var", "Y", repr(young), "-var", "data", str(data),
            "-var", "mode", "tput", "-var", "nsteps", str(steps), "-var", "px", str(px),
            "-var", "py", str(py), "-var", "out", str(log.with_suffix(""))]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    t0 = time.perf_counter()
    proc = subprocess.run(args, cwd=log.parent, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    text = log.read_text() if log.is_file() else ""
    loops = LOOP_LINE.findall(text)
    if proc.returncode != 0 or not loops:
        tail = "\n".join((text + proc.stdout + proc.stderr).strip().splitlines()[-15:])
        sys.exit(f"peer_compare: LAMMPS failed ({' '.join(args)}):\n{tail}")
    loop_s, procs, done, atoms = loops[-1]
    return {"engine": "lammps", "ranks": int(procs), "steps": int(done), "atoms": int(atoms),
            "process_wall_s": wall, "loop_s": float(loop_s)}


def workbench_try(tree: dict, run_dir: Path, threads: int) -> dict:
    r = workbench_pour(tree, run_dir, threads, serial=False)
    return {"engine": "workbench", "threads": threads, "steps": r["steps"],
            "process_wall_s": r["process_wall_s"], "loop_s": r["run_wall_s"],
            "stepping": r["stepping"], "packing_fraction": r["packing_fraction"]}


def span(values: list[float]) -> str:
    return f"{min(values):.1f}-{max(values):.1f} s" if len(values) > 1 else f"{values[0]:.1f} s"


def compare_bed(elements: int, steps: int, args: argparse.Namespace) -> dict:
    work = args.work / f"p1_{elements}"
    work.mkdir(parents=True, exist_ok=True)
    data = work / f"p1_N{elements}.data"
    subprocess.run([sys.executable, str(args.peers / "gen_lattice.py"), str(elements), str(data)],
                   check=True, capture_output=True)
    tree = pour_tree(elements, steps, args.young, "f64")
    tree["neighbour"] = {"skin": args.skin}
    cache = work / "ticache"        # empty at first: the first run compiles every kernel
    subprocess.run(["rm", "-rf", str(cache)], check=True)
    os.environ["TI_OFFLINE_CACHE_FILE_PATH"] = str(cache)
    first = workbench_try(tree, work / "wb_first", args.threads)
    print(f"{elements} disks, {steps} steps: workbench first run of the size "
          f"{first['process_wall_s']:.1f} s (loop {first['loop_s']:.1f} s)", flush=True)
    tries = []
    for k in range(args.rounds):
        for engine in ("lammps", "workbench"):
            load = load_average()
            if engine == "lammps":
                r = peer_lammps(args.peers, data, steps, args.ranks, args.young, work / f"log.p1.{k}")
            else:
                r = workbench_try(tree, work / f"wb_{k}", args.threads)
            r["round"], r["load_1min_before"] = k, load
            tries.append(r)
            print(f"  round {k} {engine}: process {r['process_wall_s']:.2f} s, loop {r['loop_s']:.2f} s "
                  f"(load {load:.2f})", flush=True)
    return {"elements": elements, "steps": steps, "dt": tree["timestep"]["dt"], "skin": args.skin,
            "lammps_ranks": args.ranks, "workbench_threads": args.threads,
            "workbench_first_run": first, "tries": tries}


def table(beds: list[dict]) -> str:
    lines = ["| bed | kernels | workbench loop | LAMMPS loop | workbench process | LAMMPS process |",
             "|---|---|---|---|---|---|"]
    for b in beds:
        wb = [t for t in b["tries"] if t["engine"] == "workbench"]
        lm = [t for t in b["tries"] if t["engine"] == "lammps"]
        name = f"{b['elements']} disks, {b['steps']} steps"
        lines.append(f"| {name} | cached | {span([t['loop_s'] for t in wb])} | {span([t['loop_s'] for t in lm])} "
                     f"| {span([t['process_wall_s'] for t in wb])} | {span([t['process_wall_s'] for t in lm])} |")
        f = b["workbench_first_run"]
        lines.append(f"| {name} | first run of the size | {f['loop_s']:.1f} s | | {f['process_wall_s']:.1f} s | |")
    return "\n".join(lines)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--peers", type=Path, default=DEFAULT_PEERS,
                    help="the peers folder holding gen_lattice.py and lammps/in.p1 (default ../shared/peers)")
    ap.add_argument("--pour", nargs="+", default=["3000:24000", "27000:5000"], metavar="N:STEPS",
                    help="beds of N disks poured for STEPS steps")
    ap.add_argument("--rounds", type=int, default=3, help="timed rounds, the engines taking turns")
    ap.add_argument("--ranks", type=int, default=2, help="LAMMPS MPI ranks (1 or 2)")
    ap.add_argument("--threads", type=int, default=2, help="workbench CPU threads")
    ap.add_argument("--young", type=float, default=BENCH_YOUNG, help="Young's modulus, Pa")
    ap.add_argument("--skin", type=float, default=0.001, help="neighbour skin of both engines, m (the deck's)")
    ap.add_argument("--work", type=Path, default=REPO / "outputs" / "peer_compare")
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "peer_compare.json")
    args = ap.parse_args(argv)
    beds = []
    for item in args.pour:
        m = BED.match(item)
        if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
            ap.error(f"--pour {item}: must be N:STEPS with positive integers, e.g. 3000:24000")
        beds.append((int(m.group(1)), int(m.group(2))))
    args.beds = beds
    if args.ranks not in (1, 2):
        ap.error(f"--ranks {args.ranks}: must be 1 or 2 (the deck's processor grid is ranks x 1)")
    if args.rounds < 1:
        ap.error(f"--rounds {args.rounds}: must be at least 1")
    for need in (args.peers / "gen_lattice.py", args.peers / DECK):
        if not need.is_file():
            ap.error(f"--peers {args.peers}: {need.name} is missing there (the folder must hold "
                     "gen_lattice.py and lammps/in.p1)")
    args.peers = args.peers.resolve()
    args.work = args.work.resolve()
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out = {"command": "bench/peer_compare.py " + " ".join(sys.argv[1:] if argv is None else argv),
           "machine": f"{os.uname().machine}, {os.cpu_count()} cores",
           "lammps_deck": "peers/lammps/in.p1 (mode tput)",
           "beds": [compare_bed(n, s, args) for n, s in args.beds]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(table(out["beds"]))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
