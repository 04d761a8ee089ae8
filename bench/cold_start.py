"""The first run of an unseen bed size against a cached run: whole `workbench run` processes.

The engine's fields are allocated in capacity buckets and its kernels read the live counts at
run time (fields/state.py), so a bed of a new size in the same bucket loads the kernels another
size compiled from Taichi's offline cache. Each try starts a fresh cache directory
(TI_OFFLINE_CACHE_FILE_PATH) and times, one process after another:

  cold      the first size, nothing cached (every kernel compiled)
  cached    the first size again (every kernel from the cache)
  unseen    the second size, never run before (same buckets: its kernels from the cache)
  cached2   the second size again

The tries alternate which size goes first. The ratio unseen / cached is what the bucketing
buys (1.0: a new size starts as fast as a cached one; before the buckets it was cold / cached).

    .venv/bin/python bench/cold_start.py                       # tiny_disks, 60 and 50 disks
    .venv/bin/python bench/cold_start.py --preset glass_pour --counts 3000 2900 \
        --set stop.max_time=0.0005 --tries 2
Writes bench/results/cold_start.json (one entry per preset and counts).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "cold_start.json"


def run_once(preset: str, count: int, sets: list[str], cache: str, out: str) -> tuple[float, int]:
    """One `workbench run` process: (wall seconds, files in the cache directory after it)."""
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=cache)
    cmd = [sys.executable, "-m", "workbench", "run", preset, "--no-render", "--out", out,
           "--set", f"grains.0.count={count}"]
    for s in sets:
        cmd += ["--set", s]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} exited {r.returncode}:\n{r.stderr[-2000:]}")
    files = sum(len(f) for _, _, f in os.walk(cache))
    return wall, files


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="tiny_disks")
    ap.add_argument("--counts", type=int, nargs=2, default=[60, 50], metavar=("N1", "N2"),
                    help="two grain counts in one capacity bucket (fields.options.capacity)")
    ap.add_argument("--set", dest="sets", action="append", default=[], help="extra --set for every run")
    ap.add_argument("--tries", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from fields.options import capacity
    if capacity(args.counts[0]) != capacity(args.counts[1]):
        print(f"note: {args.counts} are in different buckets ({capacity(args.counts[0])}, "
              f"{capacity(args.counts[1])}) for single-element grains", file=sys.stderr)

    tries = []
    for k in range(args.tries):
        first, second = args.counts if k % 2 == 0 else args.counts[::-1]
        with tempfile.TemporaryDirectory() as tmp:
            cache, out = os.path.join(tmp, "ticache"), os.path.join(tmp, "out")
            row = {"first": first, "second": second}
            for name, n in (("cold", first), ("cached", first), ("unseen", second), ("cached2", second)):
                row[name], row[f"{name}_cache_files"] = run_once(args.preset, n, args.sets, cache, out)
                print(f"try {k + 1}: {name:8s} N={n:6d} {row[name]:7.2f} s  ({row[f'{name}_cache_files']} cache files)",
                      flush=True)
            row["unseen_over_cached"] = row["unseen"] / row["cached2"]
            row["cold_over_cached"] = row["cold"] / row["cached"]
            tries.append(row)

    def span(key):
        vals = [t[key] for t in tries]
        return [round(min(vals), 3), round(max(vals), 3)]

    summary = {"preset": args.preset, "counts": args.counts, "sets": args.sets, "tries": tries,
               "cold_s": span("cold"), "cached_s": span("cached"), "unseen_s": span("unseen"),
               "cached2_s": span("cached2"), "unseen_over_cached": span("unseen_over_cached"),
               "cold_over_cached": span("cold_over_cached"),
               "command": " ".join(["bench/cold_start.py"] + sys.argv[1:])}
    print(json.dumps({k: v for k, v in summary.items() if k != "tries"}, indent=1))
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    results[f"{args.preset} {args.counts[0]} {args.counts[1]} {' '.join(args.sets)}".strip()] = summary
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
