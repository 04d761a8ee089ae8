"""What a 3-D pour's first run compiles, kernel by kernel, and for how long: one command.

Taichi compiles a kernel at its first launch: the Python front end (the AST transform into
Taichi's IR, Kernel.materialize) and then, inside the first launch, the IR passes and LLVM's
code generation (Program.compile_kernel, or a load from the offline cache). This script times,
for each kernel of bench/pour3d.py's fixed-step pour, its front end and its first launch, and,
from its later launches, the least one launch took: the first launch less that least launch is
its compile (a kernel launched once has no later launch: its first launch is reported whole).

It runs on an offline cache of its own (TI_OFFLINE_CACHE_FILE_PATH), empty unless --cache
names a folder kept from an earlier run: a second run with the same --cache shows what a user's
second run loads (its "compiled" column counts the cache's new files).

    .venv/bin/python bench/compile3d.py --grains 1500 --steps 50
    .venv/bin/python bench/compile3d.py --grains 300 --shape prolate --elements 9 --cache /tmp/c3d

Prints the table kernel -> seconds and writes bench/results/compile3d.json (one row a
(grains, shape, elements, threads, slots, --init, cached) case, merged with the file's other
rows). `--passes` adds Taichi's scoped profiler (each compiler pass, all kernels together);
`--init KEY=VALUE` passes a setting to ti.init; cfg_optimization=True or False sets Taichi's
own CFG optimisation for every world (the engine's choice: off in 3-D, fields/compile_speed.py).

Measured (2-core AMD EPYC VM, shared; the load beside each), `--grains 1500 --steps 50`: the
threaded stepping kernel is nearly the whole compile. With Taichi's CFG optimisation it
compiled in 58.7 s (the first launches' CPU time 39.3 s, load 2.6), without it in 6.6 s
(7.3 s CPU, load 2.0); the other kernels 0.1-0.3 s each, the Python front end 2-3 s. The
200-sphere serial kernel: 26.9 s of CPU with it, 7.6 s without (load 4); --passes put 14.0 of
its 16.2 s of offload_to_executable in cfg_optimization (reaching definitions 8.1 s).
"""
import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def cache_files(folder: Path) -> int:
    """The number of files in the offline cache folder `folder` (all its levels)."""
    return sum(len(files) for _, _, files in os.walk(folder))


def install_timers() -> dict:
    """Wrap Taichi's Kernel.materialize and Kernel.launch_kernel to time each kernel's front end,
    first launch and later launches; returns the table they fill: qualified name -> row."""
    from taichi.lang import kernel_impl

    table: dict[str, dict] = {}
    seen: set[int] = set()
    materialize, launch = kernel_impl.Kernel.materialize, kernel_impl.Kernel.launch_kernel

    def row(kernel) -> dict:
        name = kernel.func.__qualname__
        return table.setdefault(name, {"kernel": name, "instances": 0, "frontend_s": 0.0, "first_launch_s": 0.0,
                                       "launches": 0, "least_launch_s": None})

    def timed_materialize(self, key=None, args=None, arg_features=None):
        new = key is None or key not in self.compiled_kernels
        t0 = time.perf_counter()
        out = materialize(self, key, args, arg_features)
        if new:
            r = row(self)
            r["instances"] += 1
            r["frontend_s"] += time.perf_counter() - t0
        return out

    def timed_launch(self, t_kernel, *args):
        t0, c0 = time.perf_counter(), time.process_time()
        out = launch(self, t_kernel, *args)
        took = time.perf_counter() - t0
        r = row(self)
        if id(t_kernel) not in seen:
            seen.add(id(t_kernel))
            r["first_launch_s"] += took
            r["first_launch_cpu_s"] = r.get("first_launch_cpu_s", 0.0) + time.process_time() - c0
        else:
            r["launches"] += 1
            r["least_launch_s"] = took if r["least_launch_s"] is None else min(r["least_launch_s"], took)
        return out

    kernel_impl.Kernel.materialize = timed_materialize
    kernel_impl.Kernel.launch_kernel = timed_launch
    return table


def parse_setting(text: str, ap: argparse.ArgumentParser) -> tuple:
    """KEY=VALUE as a ti.init keyword: VALUE True, False, an int, a float or a string."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        ap.error(f"--init {text!r}: give KEY=VALUE (e.g. cfg_optimization=False)")
    for kind in (int, float):
        try:
            return key, kind(value)
        except ValueError:
            pass
    return key, {"True": True, "False": False}.get(value, value)


def install_init(extra: dict) -> None:
    """ti.init with `extra` added to the keywords bench/pour3d.py passes."""
    import taichi as ti
    init = ti.init

    def init_with(*a, **kw):
        return init(*a, **{**kw, **extra})

    ti.init = init_with


def compile_rows(table: dict) -> list[dict]:
    """The table's rows with compile_s (first launch less the least later launch, each instance)
    and total_s (front end + compile), the costliest first."""
    rows = []
    for r in table.values():
        if not r["instances"]:
            continue
        run = r["least_launch_s"] if r["least_launch_s"] is not None else 0.0
        compile_s = max(r["first_launch_s"] - r["instances"] * run, 0.0)
        rows.append({**r, "compile_s": compile_s, "total_s": r["frontend_s"] + compile_s})
    return sorted(rows, key=lambda r: -r["total_s"])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grains", type=int, default=1500)
    ap.add_argument("--shape", choices=("sphere", "prolate"), default="sphere")
    ap.add_argument("--elements", type=int, default=5, help="prolate: spheres on its axis (5; 9 for the clumps)")
    ap.add_argument("--steps", type=int, default=50, help="fixed steps of --fixed-dt (at least 2 step calls' worth)")
    ap.add_argument("--fixed-dt", type=float, default=2e-5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--slots", type=int, default=None,
                    help="neighbour-list slots an element (default 32 for spheres, 96 for clumps)")
    ap.add_argument("--cache", type=Path, default=None,
                    help="the offline cache folder (default: a new empty one, removed after)")
    ap.add_argument("--init", nargs="*", default=[], metavar="KEY=VALUE",
                    help="extra ti.init settings (Taichi's CompileConfig), e.g. cfg_optimization=False")
    ap.add_argument("--passes", action="store_true",
                    help="also print Taichi's scoped profiler: the time of each compiler pass, all kernels together")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/compile3d.json")
    args = ap.parse_args(argv)
    if args.grains < 1:
        ap.error(f"--grains {args.grains}: must be a positive integer")
    if args.steps < 1:
        ap.error(f"--steps {args.steps}: must be a positive integer")
    if args.threads < 1:
        ap.error(f"--threads {args.threads}: must be at least 1")
    if not args.fixed_dt > 0:
        ap.error(f"--fixed-dt {args.fixed_dt}: must be a positive time step, s")
    scratch = None
    if args.cache is None:
        scratch = tempfile.TemporaryDirectory(prefix="compile3d-")
        cache = Path(scratch.name)
    else:
        cache = args.cache
        cache.mkdir(parents=True, exist_ok=True)
    os.environ["TI_OFFLINE_CACHE_FILE_PATH"] = str(cache)
    before = cache_files(cache)
    table = install_timers()
    import pour3d
    if args.init:
        extra = dict(parse_setting(kv, ap) for kv in args.init)
        if "cfg_optimization" in extra:   # (World sets it by its dimension: the table it reads)
            from fields import compile_speed
            on = bool(extra.pop("cfg_optimization"))
            compile_speed.CFG_OPTIMIZATION = {dim: on for dim in compile_speed.CFG_OPTIMIZATION}
        install_init(extra)
    t0 = time.perf_counter()
    # two step calls at least: the second launches the stepping kernels again, for their least launch
    pour3d.CHUNK = max(1, args.steps // 2)
    row = pour3d.pour(args.grains, 0.0, None, 1, args.shape, 0.0, args.threads, args.elements,
                      args.fixed_dt, args.steps, slots=args.slots)
    wall = time.perf_counter() - t0
    import taichi as ti
    if args.passes:
        ti.profiler.print_scoped_profiler_info()
    ti.reset()   # Taichi writes its offline cache as the program ends
    rows = compile_rows(table)
    result = {"init": dict(parse_setting(kv, ap) for kv in args.init), "grains": args.grains, "shape": args.shape,
              "elements": row["elements"], "threads": args.threads, "slots": row["slots"], "steps": args.steps,
              "cached_files_before": before, "compiled_files": cache_files(cache) - before,
              "wall_s": wall, "prime_s": row["prime_s"], "step_wall_s": row["wall_s"],
              "frontend_s": sum(r["frontend_s"] for r in rows),
              "compile_s": sum(r["compile_s"] for r in rows),
              "first_launch_cpu_s": sum(r.get("first_launch_cpu_s", 0.0) for r in rows),
              "kernels": rows, "load": os.getloadavg()[0]}
    print(f"{'kernel':48s} {'inst':>4s} {'front s':>8s} {'compile s':>9s} {'launch ms':>9s}")
    for r in rows:
        least = "" if r["least_launch_s"] is None else f"{1e3 * r['least_launch_s']:9.2f}"
        print(f"{r['kernel'][:48]:48s} {r['instances']:4d} {r['frontend_s']:8.2f} {r['compile_s']:9.2f} {least:>9s}")
    print(f"{'total':48s} {'':4s} {result['frontend_s']:8.2f} {result['compile_s']:9.2f}   "
          f"(first launches' CPU time {result['first_launch_cpu_s']:.2f} s)")
    print(f"{args.grains} {args.shape} ({row['elements']} elements, {row['slots']} slots), {args.threads} threads: "
          f"run {wall:.1f} s, "
          f"cache files {before} -> {before + result['compiled_files']} ({result['compiled_files']} new), "
          f"load {result['load']:.1f}")
    key = lambda r: (r["grains"], r["shape"], r["elements"], r["threads"], r.get("slots"), str(r.get("init")),
                     r["cached_files_before"] > 0)  # noqa: E731
    old = json.loads(args.out.read_text()) if args.out.exists() else []
    merged = {key(r): r for r in old}
    merged[key(result)] = result
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(sorted(merged.values(), key=key), indent=1) + "\n")
    if scratch is not None:
        scratch.cleanup()


if __name__ == "__main__":
    main()
