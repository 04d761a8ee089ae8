"""How responsive the live window is: frames and steps per second of `workbench view` on a large bed.

Writes the reference bed of `workbench bench` (glass disks, r 1.5-2.5 mm, Y = 6.5e6 Pa, 0.3 m
box, 5.5 mm lattice; --elements of them) as a preset, opens `workbench view` on it under Xvfb
(Mesa's software Vulkan here: no GPU), lets it step and draw for --seconds, quits with the q
key (xdotool) and reads the window's own count (viewer_rates.json). Prints and writes
bench/results/live_window.json.

    .venv/bin/python bench/live_window.py [--elements 27000] [--seconds 20] [--size 1600x900]
        [--paused] [--chunk STEPS] [--tree DIR] [--out bench/results/live_window.json]
    .venv/bin/python bench/live_window.py --3d [--elements 3000] [--view perspective|top|cutaway] ...

--3d opens presets/spheres_pour3d.yaml with --elements spheres instead (the orbit camera's window,
workbench.viewer3d; --view: the view the window is switched to, Tab for top, c for the cut-away);
its figures go to bench/results/live_window3d.json unless --out says otherwise.

--tree runs the workbench package of another source tree (PYTHONPATH), for A/B timings of the
window's code: interleave the tries, the machine's load moves.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from workbench.preset import VIEWS_3D  # noqa: E402
from workbench.throughput import reference_tree  # noqa: E402

LAUNCH = ('printf "%s\\n%s\\n" "$DISPLAY" "$XAUTHORITY" > "$1/display"; cd "$1"; shift 1; '
          'exec "$@"')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--elements", type=int, default=None, help="disks in the bed (default 27000; --3d: spheres, "
                                                                "default 3000)")
    ap.add_argument("--3d", dest="three_d", action="store_true", help="a 3-D bed: spheres_pour3d's spheres")
    ap.add_argument("--view", choices=VIEWS_3D, default="perspective", help="--3d: the view shown (default "
                                                                            "%(default)s)")
    ap.add_argument("--seconds", type=float, default=20.0, help="how long the window runs, s (default %(default)s)")
    ap.add_argument("--size", default="1600x900", help="window size (default %(default)s)")
    ap.add_argument("--work", default="outputs/live_window", help="working folder (default %(default)s)")
    ap.add_argument("--paused", action="store_true", help="pause at once: the drawing alone")
    ap.add_argument("--chunk", type=int, default=None, help="engine.chunk_steps (default: the session's choice)")
    ap.add_argument("--tree", default=None, help="a source tree whose workbench package runs the window "
                                                 "(default this one)")
    ap.add_argument("--out", default=None, help="JSON of the figures (default bench/results/live_window.json; "
                                                "--3d: live_window3d.json)")
    a = ap.parse_args(argv)
    a.elements = a.elements or (3000 if a.three_d else 27000)
    a.out = a.out or f"bench/results/live_window{'3d' if a.three_d else ''}.json"
    if not (shutil.which("xvfb-run") and shutil.which("xdotool")):
        sys.exit("live_window: needs xvfb-run and xdotool (make system-test-deps)")
    work = (ROOT / a.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    if a.three_d:
        tree = yaml.safe_load((ROOT / "presets" / "spheres_pour3d.yaml").read_text())
        tree["grains"][0]["count"] = a.elements
    else:
        tree = reference_tree("disk", a.elements, "f64", None)
    tree["name"] = "live_bench"
    tree["stop"] = {"max_time": 100.0}
    preset = work / "live_bench.yaml"
    preset.write_text(yaml.safe_dump(tree, sort_keys=False))
    (work / "display").unlink(missing_ok=True)
    (work / "outputs" / "live_bench" / "live" / "viewer_rates.json").unlink(missing_ok=True)
    view = [sys.executable, "-m", "workbench", "view", str(preset), "--size", a.size,
            "--set", "checkpoint.enabled=false"] + (["--set", f"engine.chunk_steps={a.chunk}"] if a.chunk else [])
    env = {**os.environ, "PYTHONPATH": str(Path(a.tree).resolve())} if a.tree else None
    proc = subprocess.Popen(["xvfb-run", "-a", "-s", "-screen 0 1920x1080x24", "sh", "-c", LAUNCH, "sh", str(work),
                             *view], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True, cwd=ROOT, env=env)
    env = window = None
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None and window is None:
        lines = (work / "display").read_text().split("\n") if (work / "display").is_file() else []
        if len(lines) >= 2 and lines[1]:
            env = {**os.environ, "DISPLAY": lines[0], "XAUTHORITY": lines[1]}
            found = subprocess.run(["xdotool", "search", "--name", "packing workbench"], env=env,
                                   capture_output=True, text=True).stdout.split()
            window = found[0] if found else None
        time.sleep(0.5)
    if window is None:
        out = proc.communicate(timeout=30)[0] if proc.poll() is not None else ""
        sys.exit(f"live_window: the window did not open:\n{out}")
    if a.paused:
        subprocess.run(["xdotool", "key", "--window", window, "space"], env=env)
    if a.three_d and a.view != "perspective":
        subprocess.run(["xdotool", "key", "--window", window, {"top": "Tab", "cutaway": "c"}[a.view]], env=env)
    time.sleep(a.seconds)
    subprocess.run(["xdotool", "key", "--window", window, "q"], env=env)
    output = proc.communicate(timeout=120)[0]
    rates_path = work / "outputs" / "live_bench" / "live" / "viewer_rates.json"
    load = os.getloadavg()
    if not rates_path.is_file():
        sys.exit(f"live_window: no {rates_path}:\n{output}")
    rates = json.loads(rates_path.read_text())
    doc = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}",
           "renderer": "Mesa software Vulkan (lavapipe) under Xvfb", "command": " ".join(["bench/live_window.py",
                                                                                          *(argv or sys.argv[1:])]),
           "elements": a.elements, "view": a.view if a.three_d else None, "seconds": a.seconds, "paused": a.paused,
           "chunk_steps": a.chunk,
           "tree": a.tree, "load_average_1_5_15": list(load), **rates}
    out = ROOT / a.out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    split = (f"; a chunk {1e3 * rates['chunk_s']:.0f} ms, the rest of a frame (drawing) {1e3 * rates['draw_s']:.0f} ms"
             if rates.get("chunk_s") else "")
    what = f"{a.elements} spheres at {a.size} ({a.view})" if a.three_d else f"{a.elements} elements at {a.size}"
    print(f"{what}: {rates['frames_per_s']:.1f} frames/s, "
          f"{rates['steps_per_s']:.0f} steps/s over {rates['wall_s']:.1f} s{split}, load {load[0]:.1f} (written {out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
