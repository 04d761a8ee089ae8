#!/bin/sh
# The CUDA check, as one short command on a machine with an NVIDIA GPU.
#
# Here, once (downloads Taichi's wheel for that machine's Python 3.12, and dill, the one
# Taichi needs that its image lacks, into .whl/, which git ignores; about 54 MiB):
#     sh bench/gpu_check.sh --fetch
# Then on the GPU machine (the `device` tool: carry [".whl"], timeout_s 500):
#     sh bench/gpu_check.sh
# Anywhere else it runs the same steps on what it finds (CUDA's tests then skip, and the
# pours stop at the first cuda run with "Taichi could not start that backend").
#
# Steps, each under its own time limit so that what finished comes back (7.5 min at most):
#   1. the machine: GPU, driver, Python, Taichi;
#   2. tests/test_backends.py on CUDA, f32 and f64: 5000 steps of tiny_disks and tiny_ica
#      against the CPU's trajectory, and tiny_ica / tiny_saa packed through workbench run;
#   3. workbench bench --arch cuda (element-steps per second, disks and ellipses, f64 and
#      f32), and f64 on every CPU core (the threads' path);
#   4. the 27 000-disk whole pour of bench/lammps_compare.py --pour, cuda f64 / f32
#      against every CPU core (bench/gpu_pours.py).
# Writes under $OUT (the device tool's) or outputs/gpu_check: check.log and the JSON files.
set -u
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ "${1:-}" = "--fetch" ]; then
    $PY -m pip download --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
        --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
        -d .whl taichi==1.7.4 dill==0.3.9 && ls -l .whl
    exit
fi
OUT=${OUT:-outputs/gpu_check}
mkdir -p "$OUT"
LOG="$OUT/check.log"
say() { echo "== $*" | tee -a "$LOG"; }
step() {   # step SECONDS COMMAND...: run it under a time limit, its output to the log
    limit=$1; shift
    say "$* (limit ${limit} s)"
    start=$(date +%s)
    timeout "$limit" "$@" >>"$LOG" 2>&1
    rc=$?
    say "exit $rc after $(( $(date +%s) - start )) s"
}
if ls .whl/*.whl >/dev/null 2>&1; then
    $PY -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site .whl/*.whl \
        || { echo "gpu_check: installing .whl/ failed" >&2; exit 1; }
    export PYTHONPATH=/tmp/site:$PWD
else
    export PYTHONPATH=$PWD
fi
export PYTHONUNBUFFERED=1
: >"$LOG"
say "1. the machine"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv >>"$LOG" 2>&1 || say "no nvidia-smi"
step 30 $PY -c "import sys, taichi as ti, numpy; print(sys.version); print('taichi', ti.__version__, 'numpy', numpy.__version__); ti.init(arch=ti.cuda); print('arch', ti.lang.impl.current_cfg().arch)"
say "2. the tests on CUDA"
step 180 $PY -m pytest -q -rs -p no:cacheprovider tests/test_backends.py -k cuda
say "3. throughput"
step 75 $PY -m workbench bench --arch cuda --precision f64 f32 --shape disk ellipse --out "$OUT/bench_cuda.json"
step 45 $PY -m workbench bench --arch cpu --precision f64 --shape disk ellipse --stepping threads --out "$OUT/bench_cpu.json"
say "4. whole pours"
step 120 $PY bench/gpu_pours.py --pour 27000:15000 --runs cuda:f64 cuda:f32 cpu:f64 --repeats 1 \
    --work /tmp/gpu_pours --out "$OUT/gpu_pours.json"
say "done"
