"""The `workbench` command: parses the command line and dispatches (lazy imports: --help costs nothing).

What each subcommand does lives in workbench.session (runs, the live window),
workbench.compare, workbench.throughput and workbench.exports. Bad input exits 2
with a one-paragraph message on stderr and no traceback.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _preset(path: str, overrides):
    from . import preset
    return preset.load(path, overrides)


def _out_dir(p, out: str | None) -> Path:
    return Path(out) if out else Path("outputs") / p.name


def cmd_run(a) -> int:
    p = _preset(a.preset, a.set)
    out = _out_dir(p, a.out)
    from .session import run_one
    s = run_one(p, out, a.arch, render=not a.no_render, resume=a.resume)
    print(f"{p.name}: {'packed' if s['packed'] else 'not packed'} at t = "
          f"{s['time_to_packed_s'] if s['packed'] else s['sim_time_s']:.4g} s (simulated), "
          f"wall {s['wall_time_s']:.1f} s, phi = {s['packing_fraction']:.4f} "
          f"(paper's rule {s['packing_fraction_paper']:.4f}), max overlap {s['max_overlap_ratio']:.2e} r; "
          f"outputs in {out}")
    return 0


def cmd_validate(a) -> int:
    from . import preset
    if a.keys:
        print("\n".join(preset.docs()))
        return 0
    p = _preset(a.preset, a.set)
    from .bed import build_bed
    bed = build_bed(p)
    print(f"{a.preset}: valid ({p.protocol.kind}, {bed.n_clusters} grains, {bed.n_elements} elements)")
    return 0


def cmd_bench(a) -> int:
    from .throughput import run_bench
    run_bench(elements=a.elements, steps=a.steps, out=Path(a.out), arch=a.arch,
              precisions=a.precision, shapes=a.shape, threads=a.threads, stepping=a.stepping)
    return 0


def cmd_export(a) -> int:
    from .exports import export_run
    for path in export_run(Path(a.run_dir), a.format):
        print(path)
    return 0


def cmd_analyze(a) -> int:
    from .analyze import analyze_all, analyze_run
    kw = dict(margin=a.margin, bin_size=a.bin_size, plots=not a.no_plots, rdf_bin=a.rdf_bin, rdf_max=a.rdf_max,
              window=a.window)
    if a.all:
        res = analyze_all(Path(a.run_dir), **kw)
        print(res["table"])
        for line in res["failed"]:
            print(f"workbench analyze: {line}", file=sys.stderr)
        if res["failed"]:
            print(f"workbench analyze: {len(res['runs'])} of {len(res['runs']) + len(res['failed'])} runs analysed",
                  file=sys.stderr)
            return 2
    else:
        result = analyze_run(Path(a.run_dir), **kw)
        print(result["table"])
        print("written: " + ", ".join(str(Path(f).name) for f in result["files"]))
    return 0


def cmd_movie(a) -> int:
    from .errors import WorkbenchError
    from .movie import write_movie
    d = Path(a.run_dir)
    try:
        print(write_movie(d / "frames", d / "movie.mp4", fps=a.fps))
    except ValueError as exc:       # no frames, or frames of two sizes
        raise WorkbenchError(f"{exc} (a run writes frames with --set render.enabled=true)") from None
    return 0


def cmd_compare(a) -> int:
    from .compare import compare
    compare(a.presets, Path(a.out), a.arch, a.set, render=not a.no_render, reuse=not a.rerun)
    return 0


def cmd_batch(a) -> int:
    from .compare import batch
    batch(a.presets, Path(a.out), a.arch, a.set, a.sweep)
    return 0


def cmd_target(a) -> int:
    from .target import TargetMissed, target
    try:
        target(a.preset, a.phi, Path(a.out) if a.out else None, a.arch, a.set, key=a.key,
               tol=a.tol, seeds=a.seeds, value_range=a.range, max_runs=a.max_runs)
    except TargetMissed as exc:
        print(f"workbench target: {exc}", file=sys.stderr)
        return 1
    return 0


def _range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--range {text!r}: give LO,HI, e.g. 0,1") from None
    if not lo < hi:
        raise argparse.ArgumentTypeError(f"--range {text!r}: LO must be below HI")
    return lo, hi


def cmd_view(a) -> int:
    from .session import view
    for path in view(a.preset, a.set, a.arch, size=a.size, out=Path(a.out) if a.out else None):
        print(path)
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size {text!r}: give WIDTHxHEIGHT in pixels, e.g. 1600x900") from None
    if not (320 <= w <= 8192 and 240 <= h <= 8192):
        raise argparse.ArgumentTypeError(f"--size {text!r}: between 320x240 and 8192x8192")
    return w, h


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version("packing-workbench")
    except PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


class _VersionAction(argparse.Action):
    """--version: the installed package's version, read only when asked (the metadata's import and
    search are a start-up cost every command would pay)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{parser.prog} {_version()}")
        parser.exit()


class _Parser(argparse.ArgumentParser):
    """argparse with the workbench's convention for bad input: one line on stderr, exit 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message}; {self.prog} --help lists the arguments\n")


PRESET_HELP = "preset YAML file, or a shipped preset by name, e.g. demo (an unknown name lists them)"


def build_parser() -> argparse.ArgumentParser:
    from .analysis import DEFAULT_MARGIN, RDF_BIN, RDF_MAX
    from .exports import FORMATS
    ap = _Parser(prog="workbench", description="Dense granular packings by ICA and SAA on a Taichi DEM.")
    ap.add_argument("--version", action=_VersionAction, help="show the version and exit")
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p, arch=True):
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a preset value, e.g. --set material.restitution=0.3 (repeatable; "
                            "keys: workbench validate --keys)")
        if arch:
            p.add_argument("--arch", choices=["cpu", "cuda", "vulkan"], default="cpu",
                           help="Taichi backend (default cpu; vulkan needs precision=f32)")

    r = sub.add_parser("run", help="run a preset")
    r.add_argument("preset", help=PRESET_HELP)
    r.add_argument("--out", help="run directory (default outputs/NAME)")
    r.add_argument("--no-render", action="store_true", help="no frames, movie or plots")
    r.add_argument("--resume", action="store_true", help="continue from the run directory's checkpoint")
    common(r)
    r.set_defaults(fn=cmd_run)

    c = sub.add_parser("compare", help="run several presets on the same bed and compare (paper Fig. 6)")
    c.add_argument("presets", nargs="+", help="preset YAML files or shipped preset names, with different names")
    c.add_argument("--out", default="outputs/compare", help="folder of the runs and the comparison (default %(default)s)")
    c.add_argument("--no-render", action="store_true", help="no frames, movies or per-run plots")
    c.add_argument("--rerun", action="store_true", help="rerun presets that already finished")
    common(c)
    c.set_defaults(fn=cmd_compare)

    b = sub.add_parser("batch", help="run presets over a sweep grid, write batch.csv")
    b.add_argument("presets", nargs="+", help="preset YAML files or shipped preset names")
    b.add_argument("--out", default="outputs/batch", help="folder of the runs and batch.csv (default %(default)s)")
    b.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a preset key and its values (repeatable: the grid is every combination)")
    common(b)
    b.set_defaults(fn=cmd_batch)

    t = sub.add_parser("target", help="find the value of one preset key that packs the bed to an asked phi")
    t.add_argument("preset", help="preset YAML file, or a shipped preset by name (e.g. target_phi)")
    t.add_argument("--phi", type=float, required=True, help="the bulk packing fraction asked for (summary.json's "
                   "packing_fraction)")
    t.add_argument("--tol", type=float, default=0.005, help="hit when the phi is this close (default %(default)s)")
    t.add_argument("--key", default=None, metavar="DOTTED.KEY",
                   help="the key searched (default: protocol.ica.friction for ICA, material.friction for pour and "
                        "SAA; also protocol.ica.coat_factor, protocol.ica.restitution, material.restitution, or "
                        "any numeric key with --range)")
    t.add_argument("--range", type=_range, default=None, metavar="LO,HI",
                   help="the values searched (default: friction 0,1; coat_factor 0.3,6; ica restitution 0.02,0.9; "
                        "material restitution 0.05,0.9; a negative LO: --range=-1,1)")
    t.add_argument("--seeds", type=int, default=1, help="runs per value, seeds seed, seed+1, ...; phi is their "
                   "mean (default %(default)s)")
    t.add_argument("--max-runs", type=int, default=12, help="values tried at most, the range's ends included "
                   "(default %(default)s)")
    t.add_argument("--out", default=None, help="folder of the runs, runs.csv, target.json, target.png and the "
                   "found target.yaml (default outputs/target/NAME)")
    common(t)
    t.set_defaults(fn=cmd_target)

    v = sub.add_parser("view", help="steer a packing live in a window (needs a display; a 3-D bed with an orbit "
                                    "camera); save it as a preset")
    v.add_argument("preset", help=PRESET_HELP)
    v.add_argument("--size", type=_size, default=None, metavar="WxH",
                   help="window size in pixels (default 1600x900)")
    v.add_argument("--out", default=None, metavar="DIR",
                   help="folder of the saved sessions, frames, recordings and exports (default outputs/NAME/live)")
    common(v)
    v.set_defaults(fn=cmd_view)

    va = sub.add_parser("validate", help="check a preset, run nothing")
    va.add_argument("preset", nargs="?", help=PRESET_HELP)
    va.add_argument("--keys", action="store_true", help="list every preset key with its default")
    common(va, arch=False)
    va.set_defaults(fn=cmd_validate)

    be = sub.add_parser("bench", help="engine throughput (element-steps per second)")
    be.add_argument("--elements", type=int, default=27000, help="elements of the reference bed (default %(default)s)")
    be.add_argument("--steps", type=int, default=2000, help="steps timed after the warm-up (default %(default)s)")
    be.add_argument("--precision", nargs="+", default=["f64", "f32"], choices=["f64", "f32"],
                    help="float types to time")
    be.add_argument("--shape", nargs="+", default=["disk", "ellipse"], choices=["disk", "ellipse"],
                    help="grain shapes to time (ellipses: 9 elements each)")
    be.add_argument("--threads", type=int, default=None, help="CPU threads (default: all)")
    be.add_argument("--stepping", nargs="+", default=["serial", "threads"], choices=["serial", "threads", "launches"],
                    help="stepping paths to time (engine.stepping); GPUs time launches")
    be.add_argument("--out", default="outputs/bench/bench.json", help="JSON file of the figures (default %(default)s)")
    be.add_argument("--arch", choices=["cpu", "cuda", "vulkan"], default="cpu", help="Taichi backend (default cpu)")
    be.set_defaults(fn=cmd_bench)

    e = sub.add_parser("export", help="export a finished run for other simulators")
    e.add_argument("run_dir", help="a run directory (holding final.npz and config.resolved.yaml)")
    e.add_argument("--format", required=True, choices=list(FORMATS),
                   help="; ".join(f"{name}: {doc}" for name, doc in FORMATS.items()))
    e.set_defaults(fn=cmd_export)

    an = sub.add_parser("analyze", help="the structure of a finished bed: profiles, orientation, contact network")
    an.add_argument("run_dir", help="a run folder (final.npz, or else checkpoint.npz); with --all, a folder of runs")
    an.add_argument("--all", action="store_true", help="every run folder under RUN_DIR (a compare or batch folder)")
    an.add_argument("--margin", type=float, default=DEFAULT_MARGIN,
                    help=f"the window's clearance from walls and free surface, grain sizes "
                         f"(default {DEFAULT_MARGIN:g})")
    an.add_argument("--bin-size", type=float, default=None, help="height-profile bins, m (default one grain size)")
    an.add_argument("--window", type=float, nargs="+", default=None, metavar="X",
                    help="the window to measure, m: x0 y0 w h (2-D) or x0 y0 z0 w d h (3-D) (default: the run's "
                         "measure.window, else the box --margin grain sizes clear of walls and free surface)")
    an.add_argument("--no-plots", action="store_true", help="write analysis.json and profiles.csv only (no PNGs)")
    an.add_argument("--rdf-bin", type=float, default=None, metavar="DR",
                    help=f"g(r) bin width, grain sizes (default {RDF_BIN:g})")
    an.add_argument("--rdf-max", type=float, default=None, metavar="RMAX",
                    help=f"g(r) range, grain sizes (default {RDF_MAX:g}; shrinks to fit the bed)")
    an.set_defaults(fn=cmd_analyze)

    m = sub.add_parser("movie", help="rebuild movie.mp4 from a run's frames")
    m.add_argument("run_dir", help="a run directory holding frames/")
    m.add_argument("--fps", type=int, default=30, help="frames per second (default %(default)s)")
    m.set_defaults(fn=cmd_movie)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "validate" and not args.keys and not args.preset:
        print("workbench validate: give a PRESET (or --keys)", file=sys.stderr)
        return 2
    from .errors import WorkbenchError
    try:
        return args.fn(args)
    except WorkbenchError as exc:
        print(f"workbench {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"workbench {args.command}: interrupted; partial outputs were kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
