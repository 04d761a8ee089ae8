"""What one Taichi launch costs on this CPU backend: why the CPU paths step a chunk per launch.

Times 1000 launches each of (a) a parallel loop of one iteration, (b) a serial
kernel of one iteration, and (c) a parallel loop over 27 000 vec2 elements
(a = b + dt c), on `--threads` CPU threads. Prints microseconds per launch.

    .venv/bin/python bench/launch_cost.py [--threads 2]
"""
import argparse
import time

import taichi as ti


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--launches", type=int, default=1000)
    a = ap.parse_args()
    ti.init(arch=ti.cpu, default_fp=ti.f64, cpu_max_num_threads=a.threads, log_level=ti.WARN)
    n = 27000
    vec = ti.types.vector(2, ti.f64)
    x, y, z = ti.field(vec, n), ti.field(vec, n), ti.field(vec, n)

    @ti.kernel
    def parallel_one():
        for i in range(1):
            x[i] = y[i]

    @ti.kernel
    def serial_one():
        ti.loop_config(serialize=True)
        for i in range(1):
            x[i] = y[i]

    @ti.kernel
    def parallel_bed():
        for i in range(n):
            x[i] = y[i] + 1e-5 * z[i]

    for name, kernel in (("parallel loop, 1 iteration", parallel_one), ("serial kernel, 1 iteration", serial_one),
                         (f"parallel loop, {n} elements", parallel_bed)):
        kernel()
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(a.launches):
            kernel()
        ti.sync()
        print(f"{name}: {1e6 * (time.perf_counter() - t0) / a.launches:.1f} us per launch ({a.threads} threads)")


if __name__ == "__main__":
    main()
