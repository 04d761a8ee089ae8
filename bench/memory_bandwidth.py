"""How much memory bandwidth the CPU backend gets from one thread and from all of them.

A streaming kernel (b[i] = 1.0001 a[i] + 1, float64) over arrays of 0.5 MB to 256 MB,
on 1 thread and on every thread, in GB/s counting the bytes read and written.
The DEM step streams through its fields (about 1.7 kB per disk element:
`field_bytes_per_element` in bench/scaling.py's output), so where the second
core adds no bandwidth it can add little speed either.

Usage (from the repository root):

    .venv/bin/python bench/memory_bandwidth.py [--sizes-mb 0.5 1 4 16 64 256]
        [--out bench/results/memory_bandwidth.json]

Each thread count runs in its own process (Taichi's thread count is fixed at ti.init).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def measure(threads: int, sizes_mb: list[float]) -> list[dict]:
    """GB/s of the streaming kernel at each size on `threads` threads (in this process)."""
    import taichi as ti
    ti.init(arch=ti.cpu, cpu_max_num_threads=threads, log_level=ti.WARN)
    rows = []
    for mb in sizes_mb:
        n = int(mb * 2**20 / 8)
        a, b = ti.field(ti.f64, n), ti.field(ti.f64, n)

        @ti.kernel
        def stream():
            for i in range(n):
                b[i] = a[i] * 1.0001 + 1.0

        stream()
        ti.sync()
        reps = max(3, int(200 / mb))
        t0 = time.perf_counter()
        for _ in range(reps):
            stream()
        ti.sync()
        t = (time.perf_counter() - t0) / reps
        rows.append({"array_mb": mb, "threads": threads, "ms": t * 1e3, "gb_per_s": 2 * mb / 1024 / t})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes-mb", type=float, nargs="+", default=[0.5, 1, 4, 16, 64, 256],
                    help="array sizes, MB (each of the two arrays)")
    ap.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)   # the child process
    ap.add_argument("--out", type=Path, default=REPO / "bench" / "results" / "memory_bandwidth.json")
    a = ap.parse_args(argv)
    if a.threads is not None:
        print(json.dumps(measure(a.threads, a.sizes_mb)))
        return 0
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    rows = []
    for threads in sorted({1, cores}):
        out = subprocess.run([sys.executable, __file__, "--threads", str(threads), "--sizes-mb",
                              *map(str, a.sizes_mb)], capture_output=True, text=True, check=True).stdout
        rows += json.loads(out.strip().splitlines()[-1])
    for r in rows:
        print(f"{r['threads']} thread(s), {r['array_mb']:g} MB: {r['gb_per_s']:.1f} GB/s ({r['ms']:.3f} ms)")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"cores": cores, "rows": rows}, indent=2) + "\n")
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
