"""The `workbench` command: one console script, subcommands, lazy imports (so --help costs nothing).

Bad input exits 2 with a one-paragraph message on stderr and no traceback.
This is the only place (with the test fixtures) that starts Taichi.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def start_taichi(arch: str = "cpu", precision: str = "f64", threads: int | None = None) -> None:
    """ti.init at the edge: backend, default float type, thread count, quiet logs."""
    import taichi as ti
    from .errors import WorkbenchError
    archs = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan}
    if arch == "vulkan" and precision == "f64":
        raise WorkbenchError("precision = f64 cannot run on --arch vulkan: Vulkan drivers have no 64-bit "
                             "cos, sin or sqrt; use --set precision=f32 (or --arch cpu / cuda for f64)")
    kwargs = dict(arch=archs[arch], default_fp=ti.f64 if precision == "f64" else ti.f32,
                  log_level=ti.WARN, random_seed=0,
                  fast_math=False)   # no reassociation: every path and thread count sums the same way
    if threads:
        kwargs["cpu_max_num_threads"] = threads
    ti.reset()
    ti.init(**kwargs)
    got = ti.lang.impl.current_cfg().arch
    if arch != "cpu" and got != archs[arch]:
        raise WorkbenchError(f"--arch {arch}: Taichi could not start that backend on this machine "
                             f"(it fell back to {got.name}); use --arch cpu")


def _preset(path: str, overrides):
    from . import preset
    return preset.load(path, overrides)


def _out_dir(p, out: str | None) -> Path:
    return Path(out) if out else Path("outputs") / p.name


def _check_writable(out: Path) -> None:
    from .errors import WorkbenchError
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise WorkbenchError(f"--out {out}: the output directory cannot be written ({exc.strerror})") from None


def make_renderer(p, enabled: bool):
    """A headless renderer when rendering is on and possible, else None (with a clear error if impossible)."""
    if not enabled:
        return None
    from .render import VULKAN_HELP, Renderer, vulkan_available
    from .errors import WorkbenchError
    if not vulkan_available():
        raise WorkbenchError(VULKAN_HELP)
    return Renderer(size=tuple(p.render.size), color_mode=p.render.color, show_coats=p.render.coats)


def run_one(p, out: Path, arch: str, render: bool, resume: bool = False) -> dict:
    from .run import Run, stderr_progress
    _check_writable(out)
    start_taichi(arch, p.precision, p.threads)
    renderer = make_renderer(p, render and p.render.enabled)
    run = Run(p, out, renderer=renderer, progress=stderr_progress, arch=arch)
    summary = run.run(resume=resume)
    if renderer is not None:
        from .movie import write_movie, write_gif
        write_movie(out / "frames", out / "movie.mp4", fps=p.render.fps)
        if p.render.gif:
            write_gif(out / "frames", out / "movie.gif")
        renderer.close()
    if render or p.render.enabled:
        from .plots import plot_run
        plot_run(out / "timeseries.csv", out)
    if p.output.exports:
        from .export import export_run
        for fmt in p.output.exports:
            export_run(out, fmt)
    return summary


def cmd_run(a) -> int:
    p = _preset(a.preset, a.set)
    out = _out_dir(p, a.out)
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
    from .bench import run_bench
    run_bench(elements=a.elements, steps=a.steps, out=Path(a.out), arch=a.arch,
              precisions=a.precision, shapes=a.shape, threads=a.threads, stepping=a.stepping)
    return 0


def cmd_export(a) -> int:
    from .export import export_run
    for path in export_run(Path(a.run_dir), a.format):
        print(path)
    return 0


def cmd_movie(a) -> int:
    from .movie import write_movie
    d = Path(a.run_dir)
    print(write_movie(d / "frames", d / "movie.mp4", fps=a.fps))
    return 0


def cmd_compare(a) -> int:
    from .compare import compare
    compare(a.presets, Path(a.out), a.arch, a.set, render=not a.no_render, reuse=not a.rerun)
    return 0


def cmd_batch(a) -> int:
    from .compare import batch
    batch(a.presets, Path(a.out), a.arch, a.set, a.sweep)
    return 0


def cmd_view(a) -> int:
    from .view import view
    view(a.preset, a.set, a.arch)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="workbench", description="Dense granular packings by ICA and SAA on a Taichi DEM.")
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p, arch=True):
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a preset value, e.g. --set material.restitution=0.3")
        if arch:
            p.add_argument("--arch", choices=["cpu", "cuda", "vulkan"], default="cpu", help="Taichi backend")

    r = sub.add_parser("run", help="run a preset")
    r.add_argument("preset")
    r.add_argument("--out", help="run directory (default outputs/NAME)")
    r.add_argument("--no-render", action="store_true", help="no frames, movie or plots")
    r.add_argument("--resume", action="store_true", help="continue from the run directory's checkpoint")
    common(r)
    r.set_defaults(fn=cmd_run)

    c = sub.add_parser("compare", help="run several presets on the same bed and compare (paper Fig. 6)")
    c.add_argument("presets", nargs="+")
    c.add_argument("--out", default="outputs/compare")
    c.add_argument("--no-render", action="store_true")
    c.add_argument("--rerun", action="store_true", help="rerun presets that already finished")
    common(c)
    c.set_defaults(fn=cmd_compare)

    b = sub.add_parser("batch", help="run presets over a sweep grid, write batch.csv")
    b.add_argument("presets", nargs="+")
    b.add_argument("--out", default="outputs/batch")
    b.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...")
    common(b)
    b.set_defaults(fn=cmd_batch)

    v = sub.add_parser("view", help="interactive window (needs a display)")
    v.add_argument("preset")
    common(v)
    v.set_defaults(fn=cmd_view)

    va = sub.add_parser("validate", help="check a preset, run nothing")
    va.add_argument("preset", nargs="?")
    va.add_argument("--keys", action="store_true", help="list every preset key with its default")
    common(va, arch=False)
    va.set_defaults(fn=cmd_validate)

    be = sub.add_parser("bench", help="engine throughput (element-steps per second)")
    be.add_argument("--elements", type=int, default=27000)
    be.add_argument("--steps", type=int, default=2000)
    be.add_argument("--precision", nargs="+", default=["f64", "f32"], choices=["f64", "f32"])
    be.add_argument("--shape", nargs="+", default=["disk", "ellipse"], choices=["disk", "ellipse"])
    be.add_argument("--threads", type=int, default=None)
    be.add_argument("--stepping", nargs="+", default=["serial", "threads"], choices=["serial", "threads", "launches"],
                    help="stepping paths to time (engine.stepping); GPUs time launches")
    be.add_argument("--out", default="outputs/bench/bench.json")
    be.add_argument("--arch", choices=["cpu", "cuda", "vulkan"], default="cpu")
    be.set_defaults(fn=cmd_bench)

    e = sub.add_parser("export", help="export a finished run for other simulators")
    e.add_argument("run_dir")
    e.add_argument("--format", required=True, choices=["lammps", "vtk", "csv", "lammps-deck"])
    e.set_defaults(fn=cmd_export)

    m = sub.add_parser("movie", help="rebuild movie.mp4 from a run's frames")
    m.add_argument("run_dir")
    m.add_argument("--fps", type=int, default=30)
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
