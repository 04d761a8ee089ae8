"""The real-glass ICA against the same bed poured, with the packed criterion's window in seconds
and in the bed's own elastic periods (stop.packed.window_periods).

For each protocol (presets/glass_ica.yaml, presets/glass_pour.yaml; --count grains in a box
narrowed to keep the 3000-grain bed's depth, width = 0.3 m x count / 3000) and each criterion
(`seconds`: the presets' stop.packed as they stand; `periods`: window_periods = --periods,
energy, drift and unbalanced force unchanged), one `workbench run`, and the ICA once more with
`periods` and protocol.ica.stiffen_time = --stiffen (`stiffen`) and with stiffen_time and the
`seconds` criterion (`stiffen_seconds`: the stiffened bed relaxed to the presets' criterion); per run: wall and CPU
seconds to packed, steps, phi, coordination, the grain-grain overlaps of the packed bed (mean
and max of (r_i + r_j - l) / min(r_i, r_j), final.npz), and per stage (coated, released, pour)
its simulated time, steps, wall seconds and median time step (from timeseries.csv). The criterion
only decides when a run stops, so the `periods` criterion is also replayed on the `seconds`
run's rows (workbench.measure.SteadyCriterion): where the same trajectory would have stopped,
and how much phi moved after (the bed relaxed without it). --factors 0.25 adds the ICA
`stiffen` run at a quarter of the step (step convergence: phi within 0.005).

    .venv/bin/python bench/glass_finish.py --work /tmp/glass_finish --out bench/results/glass_finish.json
    .venv/bin/python bench/glass_finish.py --count 3000 --work /tmp/glass_finish3000 --out ...
    .venv/bin/python bench/glass_finish.py --set stop.packed.rattlers=exclude --variants periods stiffen ...
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from finish_speed import overlaps  # noqa: E402  (one home for the overlap measure)

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from workbench import preset as presets  # noqa: E402
from workbench.measure import SteadyCriterion, packed_window  # noqa: E402
from workbench.plots import TEXT_COLUMNS  # noqa: E402  (timeseries.csv's columns that are not numbers)

PRESETS = {"ica": "presets/glass_ica.yaml", "pour": "presets/glass_pour.yaml"}
FULL_COUNT, FULL_WIDTH = 3000, 0.3


def rows_of(out: Path) -> list[dict]:
    with open(out / "timeseries.csv") as f:
        return [{k: (v if k in TEXT_COLUMNS else float(v)) for k, v in r.items()} for r in csv.DictReader(f)]


def stages(rows: list[dict]) -> dict:
    """Per stage: simulated seconds, steps, wall seconds and median dt between its first row and the next's."""
    firsts = [i for i, r in enumerate(rows) if i == 0 or r["stage"] != rows[i - 1]["stage"]] + [len(rows) - 1]
    out = {}
    for a, b in zip(firsts, firsts[1:] + [None]):
        if b is None:
            break
        if b == a:
            continue
        name = rows[a]["stage"]
        out[name] = {"sim_s": rows[b]["t"] - rows[a]["t"], "steps": int(rows[b]["steps"] - rows[a]["steps"]),
                     "wall_s": rows[b]["wall_s"] - rows[a]["wall_s"],
                     "dt_median_s": statistics.median(r["dt"] for r in rows[a:b + 1])}
    return out


def replay(rows: list[dict], e_ref: float, packed, window: float, final: set[str]) -> dict | None:
    """The row at which stop.packed (`packed`, its window `window` s) first holds over `rows`."""
    crit = SteadyCriterion(packed.energy_ratio, packed.drift, window, packed.unbalanced)
    for r in rows:
        if r["stage"] in final and crit.feed(r["t"], r["kinetic_energy"] / e_ref, r["packing_fraction"],
                                             r["unbalanced_force"]):
            return {"t": r["t"], "steps": int(r["steps"]), "wall_s": r["wall_s"], "phi": r["packing_fraction"]}
    return None


def run_one(preset_file: str, sets: list[str], out: Path) -> dict:
    cmd = [str(ROOT / ".venv" / "bin" / "workbench"), "run", preset_file, "--no-render", "--out", str(out),
           "--set", "checkpoint.enabled=false"]
    for s in sets:
        cmd += ["--set", s]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return {**read_run(out, sets), "process_s": time.perf_counter() - t0}


def read_run(out: Path, sets: list[str]) -> dict:
    """One run folder's figures (summary.json, final.npz's overlaps, the stages from timeseries.csv)."""
    s = json.loads((out / "summary.json").read_text())
    mean_ov, max_ov = overlaps(out / "final.npz")
    rows = rows_of(out)
    return {"sets": sets, "run_dir": str(out), "packed": s["packed"], "time_to_packed_s": s["time_to_packed_s"],
            "wall_to_packed_s": s["wall_to_packed_s"], "wall_time_s": s["wall_time_s"],
            "cpu_time_s": s["cpu_time_s"], "steps": s["steps"],
            "phi": s["packing_fraction"], "coordination": s["coordination"], "mean_overlap_ratio": mean_ov,
            "max_overlap_ratio": max_ov, "bed_depth_m": s["bed_depth"], "reference_energy_j": s["reference_energy"],
            "stages": stages(rows)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=800, help="grains.0.count (the box narrowed to keep the depth)")
    ap.add_argument("--periods", type=float, default=5.0, help="stop.packed.window_periods of the `periods` runs")
    ap.add_argument("--stiffen", type=float, default=0.05, help="protocol.ica.stiffen_time of the ICA `stiffen` "
                                                                   "runs (with the `periods` criterion), s")
    ap.add_argument("--factors", type=float, nargs="*", default=[], help="extra timestep.factor runs of the ICA "
                                                                         "`stiffen` variant")
    ap.add_argument("--protocols", nargs="+", default=["ica", "pour"], choices=sorted(PRESETS))
    ap.add_argument("--max-time", type=float, default=None, help="stop.max_time (default: the presets')")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="a preset setting for every run (e.g. stop.packed.rattlers=exclude); repeatable")
    ap.add_argument("--variants", nargs="+", default=None, metavar="LABEL",
                    help="only these runs (seconds, periods, stiffen, stiffen_seconds, stiffen_fF); default all")
    ap.add_argument("--work", type=Path, required=True, help="folder for the run folders")
    ap.add_argument("--out", type=Path, default=None, help="JSON results file")
    a = ap.parse_args(argv)
    width = FULL_WIDTH * a.count / FULL_COUNT
    base = [f"grains.0.count={a.count}", f"container.width={width!r}"]
    base += [f"stop.max_time={a.max_time!r}"] if a.max_time is not None else []
    base += a.sets
    periods = ["stop.packed.window=0.1", f"stop.packed.window_periods={a.periods!r}"]   # 0.1: the default
    result = {"count": a.count, "width_m": width, "periods": a.periods, "load": os.getloadavg(),
              "command": "bench/glass_finish.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "runs": {}}
    for proto in a.protocols:
        variants = [("seconds", []), ("periods", periods)]
        if proto == "ica":
            stiffen = periods + [f"protocol.ica.stiffen_time={a.stiffen!r}"]
            variants += [("stiffen", stiffen), ("stiffen_seconds", [f"protocol.ica.stiffen_time={a.stiffen!r}"])]
            variants += [(f"stiffen_f{f:g}", stiffen + [f"timestep.factor={f!r}"]) for f in a.factors]
        for label, extra in variants:
            if a.variants is not None and label not in a.variants:
                continue
            r = run_one(PRESETS[proto], base + extra, a.work / f"{proto}_{label}")
            result["runs"][f"{proto}_{label}"] = r
            print(f"{proto:>4} {label:>12}: packed={r['packed']} t={r['time_to_packed_s']} s "
                  f"wall={r['wall_to_packed_s']} s steps={r['steps']} phi={r['phi']:.4f} "
                  f"Z={r['coordination']:.3f} overlap mean={r['mean_overlap_ratio']:.3g} "
                  f"max={r['max_overlap_ratio']:.3g}", flush=True)
            for name, st in r["stages"].items():
                print(f"{'':>18}{name:>10}: {st['sim_s']:.4f} s simulated, {st['steps']} steps, "
                      f"{st['wall_s']:.1f} s wall, dt {st['dt_median_s']:.3g} s", flush=True)
        # the `periods` criterion on the `seconds` run's own rows: where the same trajectory stops
        if f"{proto}_seconds" not in result["runs"]:
            continue
        p = presets.load(PRESETS[proto], base + periods)
        s = result["runs"][f"{proto}_seconds"]
        window = packed_window(p, s["bed_depth_m"])
        rep = replay(rows_of(Path(s["run_dir"])), s["reference_energy_j"], p.stop.packed, window,
                     {"released", "pour"})
        result["runs"][f"{proto}_seconds"]["replay_periods"] = {"window_s": window, "at": rep}
        if rep is not None:
            print(f"{proto:>4} replayed: window {window:.4g} s -> packed at t={rep['t']:.4g} s, "
                  f"{rep['steps']} steps, wall {rep['wall_s']:.1f} s, phi {rep['phi']:.4f} "
                  f"(then {s['phi'] - rep['phi']:+.5f} to the seconds criterion's bed)", flush=True)
    runs = result["runs"]
    for label, pour in (("seconds", "seconds"), ("periods", "periods"), ("stiffen", "periods")):
        if {f"ica_{label}", f"pour_{pour}"} <= set(runs):
            i, p = runs[f"ica_{label}"], runs[f"pour_{pour}"]
            if i["wall_to_packed_s"] and p["wall_to_packed_s"]:
                print(f"ICA {label:>8} against pour {pour:>8}: pour / ICA wall = "
                      f"{p['wall_to_packed_s'] / i['wall_to_packed_s']:.2f}, steps {p['steps'] / i['steps']:.2f}, "
                      f"CPU {p['cpu_time_s'] / i['cpu_time_s']:.2f}; phi ICA - pour = {i['phi'] - p['phi']:+.4f}")
    print(f"load average {os.getloadavg()}")
    if a.out is not None:
        a.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
