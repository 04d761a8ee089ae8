"""3-D explicit placement: seconds to parse N spheres given inline, as a preset's `positions` rows,
against the same grains in a table file (NPZ and CSV), and to build the bed from either.

The spheres sit on a cubic grid of pitch 2.2 r (r = 1 mm) in a box just holding them, with
orientations and velocities given too. The YAML text: the preset file as the workbench writes it
(YAML_DUMPER, block style), read the way a preset is (workbench.preset.read_tree: its number lists
by workbench.yamlfast, the rest by yaml's C loader where it has one), `yaml_text_s`; the same
text by plain yaml.load, `yaml_plain_s`; the hand-written flow form (`positions: [[x, y, z],
...]`, a row a line) by read_tree, `yaml_flow_text_s`; the trees checked equal to yaml.load's,
types included. The parse: the preset tree checked (workbench.preset.from_tree), with the table's
rows read (workbench.bed.read_table) for a table; the build: workbench.bed.build_bed from the
checked preset (its shapes, its checks of the container and of overlaps, the topology). Each the
median of `--rounds` (yaml_plain_s: of min(rounds, 3), seconds each at 27 000). The beds are
checked equal. Prints and writes JSON (bench/results/placement3d.json or --out).

    .venv/bin/python bench/placement3d.py [--n 27000] [--rounds 5]
"""
import argparse
import json
import platform
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from workbench import preset
from workbench.bed import build_bed, read_table

R = 0.001


def grains(n: int) -> dict:
    """Centres on a cubic grid (pitch 2.2 r), unit quaternions and velocities, seeded."""
    side = int(np.ceil(n ** (1 / 3)))
    k = np.arange(n)
    pitch = 2.2 * R
    pos = np.column_stack([1.1 * R + pitch * (k % side), 1.1 * R + pitch * ((k // side) % side),
                           1.1 * R + pitch * (k // side ** 2)])
    rng = np.random.default_rng(1)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    return {"positions": pos, "orientations": q, "velocities": rng.normal(0.0, 0.01, (n, 3)), "side": side * pitch}


def tree(n: int, group: dict, side: float) -> dict:
    return {"dimension": 3, "seed": 1, "gravity": 9.81,
            "container": {"shape": "box", "width": side, "depth": side, "height": side + 2 * R},
            "grains": [{"shape": "sphere", "radius": R, "count": n, "placement": "explicit", **group}],
            "protocol": {"kind": "pour"}}


def flow_text(t: dict) -> str:
    """The preset as one writes it by hand: the explicit group's lists in flow style, a row a line
    (floats as YAML 1.1 reads them: a dot before any exponent, as yaml's dumper writes them)."""
    def number(v: float) -> str:
        text = repr(v)
        return text if "." in text or "e" not in text else text.replace("e", ".0e")
    group = dict(t["grains"][0])
    lists = {k: group.pop(k) for k in ("positions", "orientations", "velocities")}
    keys = list(t)
    at = keys.index("grains")

    def dump(part: dict) -> str:
        return yaml.dump(part, Dumper=preset.YAML_DUMPER, sort_keys=False) if part else ""
    rows = "".join(f"  {k}: [" + ",\n    ".join("[" + ", ".join(map(number, r)) + "]" for r in v) + "]\n"
                   for k, v in lists.items())
    return (dump({k: t[k] for k in keys[:at]}) + dump({"grains": [group]}) + rows
            + dump({k: t[k] for k in keys[at + 1:]}))


def timed(make, rounds: int):
    """(median seconds, the last bed) of make() over `rounds` calls."""
    seconds, bed = [], None
    for _ in range(rounds):
        t0 = time.perf_counter()
        bed = make()
        seconds.append(time.perf_counter() - t0)
    return statistics.median(seconds), bed


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=27000, help="spheres (default %(default)s)")
    ap.add_argument("--rounds", type=int, default=5, help="timed rounds, median (default %(default)s)")
    ap.add_argument("--out", default="bench/results/placement3d.json", help="JSON file (default %(default)s)")
    args = ap.parse_args(argv)
    g = grains(args.n)
    inline = {"positions": g["positions"].tolist(), "orientations": g["orientations"].tolist(),
              "velocities": g["velocities"].tolist()}
    text = yaml.dump(tree(args.n, inline, g["side"]), Dumper=preset.YAML_DUMPER, sort_keys=False)
    out = {"n": args.n, "rounds": args.rounds, "machine": platform.processor() or platform.machine()}
    with tempfile.TemporaryDirectory() as tmp:
        cols = {"x": g["positions"][:, 0], "y": g["positions"][:, 1], "z": g["positions"][:, 2],
                **{c: g["orientations"][:, j] for j, c in enumerate(("qw", "qx", "qy", "qz"))},
                **{c: g["velocities"][:, j] for j, c in enumerate(("vx", "vy", "vz"))}}
        npz, csv = Path(tmp) / "grains.npz", Path(tmp) / "grains.csv"
        np.savez(npz, **cols)
        names = list(cols)
        csv.write_text(",".join(names) + "\n" + "\n".join(
            ",".join(repr(v) for v in row) for row in zip(*(cols[c].tolist() for c in names))) + "\n")
        written, flow = Path(tmp) / "inline.yaml", Path(tmp) / "inline_flow.yaml"
        written.write_text(text)
        flow.write_text(flow_text(tree(args.n, inline, g["side"])))
        out["yaml_text_s"], fast = timed(lambda: preset.read_tree(written), args.rounds)
        out["yaml_flow_text_s"], fast_flow = timed(lambda: preset.read_tree(flow), args.rounds)
        out["yaml_plain_s"], plain = timed(lambda: yaml.load(text, Loader=preset.YAML_LOADER), min(args.rounds, 3))
        assert repr(fast) == repr(plain) == repr(fast_flow), "read_tree's tree is not yaml.load's"
        beds = {}
        for way, group in (("inline", inline), ("table_npz", {"table": str(npz)}), ("table_csv", {"table": str(csv)})):
            t = tree(args.n, group, g["side"])

            def parse(t=t):
                p = preset.from_tree(t, "<bench>")
                return p, (read_table(p.grains[0].table, 3) if p.grains[0].table is not None else None)
            out[f"{way}_parse_s"], (p, _) = timed(parse, args.rounds)
            out[f"{way}_build_s"], beds[way] = timed(lambda p=p: build_bed(p), args.rounds)
    ref = beds["inline"]
    for way, bed in beds.items():
        for name in ("position", "orientation", "velocity"):
            assert np.array_equal(getattr(bed, name), getattr(ref, name)), (way, name)
    print(json.dumps(out, indent=1))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
