"""Capacity buckets: the fields are allocated in buckets (fields/options.py, capacity) and every
kernel reads the live counts at run time, so a bed's results do not depend on its bucket's spare
capacity, the spare tail is never read, and two beds in one bucket run the same compiled kernels
(Taichi's offline cache holds no more files after the second)."""
import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
import taichi as ti

import workbench.engine as engine_module
import yaml

from fields.options import CAPACITY_LEAST, capacity
from tests.conftest import init_taichi
from tests.helpers import explicit_tree, make_run


def _ladder(least):
    """The bucket sizes, by brute force: 2^k and 3 * 2^(k-1) from `least` up."""
    sizes, k = set(), least
    while k < 1 << 22:
        sizes.update((k, 3 * k // 2))
        k *= 2
    return sorted(sizes)


@pytest.mark.parametrize("least", [CAPACITY_LEAST, 8])
def test_capacity_is_the_smallest_bucket_that_holds_the_count(least):
    ladder = _ladder(least)
    for count in list(range(0, 2000)) + [3000, 3072, 3073, 27000, 100_000]:
        want = next(s for s in ladder if s >= max(count, 1))
        assert capacity(count, least) == want, count


def _pour_tree(count, friction=0.5, tangential="mindlin", stepping="serial"):
    """`count` disks in overlapping rows of a 6 cm box, the first on its floor, all thrown down."""
    cols = 10
    r = 1.5e-3
    pos = [(0.004 + (i % cols) * 3.2 * r + (0.05 * r if (i // cols) % 2 else 0.0),
            1.01 * r + (i // cols) * 1.99 * r) for i in range(count)]
    vel = [(0.02 * ((i * 7) % 5 - 2), -0.3 - 0.01 * (i % 3)) for i in range(count)]
    return explicit_tree(pos, vel, radius=r, gravity=(0.0, -9.81), width=0.06, height=0.12, friction=friction,
                         walls=["floor", "left", "right"],
                         contact={"tangential": tangential}, engine={"stepping": stepping}, max_time=0.05)


def _poison_tails(world):
    """Every field's spare tail set to values that would change any result it entered: NaN for
    reals, 3 (an index of a live element) for integers."""
    for name, field in vars(world).items():
        if not hasattr(field, "to_numpy") or id(field) not in world._live_axes:
            continue
        full = field.to_numpy()
        live = world._live_part(field)
        mask = np.ones(full.shape[:len(live)], dtype=bool)
        mask[live] = False
        if not mask.any():
            continue
        full[mask] = np.nan if np.issubdtype(full.dtype, np.floating) else 3
        field.from_numpy(full)


def _stepped(count, room, stepping, poison=False):
    """The pour of `count` disks in a world whose buckets hold `room` more of everything:
    state, checkpoint, contacts, counters after 16 000 steps in four chunks (the bed settles in contact)."""
    init_taichi("f64", threads=2)
    original = engine_module.Engine.options
    engine_module.Engine.options = lambda self, coats: dataclasses.replace(original(self, coats), room=room)
    try:
        run = make_run(_pour_tree(count, stepping=stepping))
    finally:
        engine_module.Engine.options = original
    run.start()
    w = run.world
    if poison:
        _poison_tails(w)
    for _ in range(4):
        w.step(4000)
    out = dict(state=w.state(), checkpoint=w.checkpoint(), contacts=w.contacts(), forces=w.contact_forces()[1],
               steps=w.contact_steps, rebuilds=w.rebuilds, stepping=w.stepping, observed=w.observe(),
               caps=(w.cap_n, w.cap_m, w.cap_w, w.cap_cells), lists=w.neighbour_lists())
    ti.reset()
    return out


def _same_bits(a, b, where):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _same_bits(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), where
    else:
        assert a == b, where


@pytest.mark.parametrize("stepping", ["serial", "threads", "launches"])
def test_results_do_not_depend_on_the_spare_capacity(stepping):
    """The same bed in its own buckets and in buckets with 3000 spare places (clusters, elements,
    cells), its
    spare tail poisoned with NaN and live-looking indices: the same bits on every path (state,
    checkpoint, contacts and their forces, counters), and no read-out longer than the bed."""
    tight = _stepped(70, 0, stepping)
    roomy = _stepped(70, 3000, stepping, poison=True)
    assert tight["stepping"] == roomy["stepping"] == stepping
    assert roomy["caps"][0] >= 3070 and roomy["caps"][1] >= 3070 and tight["caps"][:2] == (96, 96), \
        (tight["caps"], roomy["caps"])
    assert tight["steps"] > 0 and len(tight["contacts"]) > 40, "the check needs contacts"
    for k in ("caps",):
        tight.pop(k), roomy.pop(k)
    _same_bits(tight, roomy, "world")
    st = roomy["state"]
    assert st["cluster_position"].shape == (70, 2) and st["element_position"].shape == (70, 2)
    assert roomy["checkpoint"]["world_x"].shape == (70, 2)
    assert roomy["checkpoint"]["world_nbr"].shape == (70 * 32,)
    assert np.all(np.isfinite(st["cluster_position"]))


def _cache_files(path):
    return {os.path.join(d, f) for d, _, files in os.walk(path) for f in files if not f.endswith(".lock")}


def test_two_sizes_in_one_bucket_compile_once(tmp_path):
    """A bed of 70 disks, then one of 90 (both in the 96 bucket, the grid's cells in one bucket):
    the second adds nothing to a fresh offline cache, so every kernel it ran was one the first
    compiled; a bed of 130 (the 192 bucket) adds kernels of its own (the count sees compilation)."""
    cache = str(tmp_path / "ticache")

    def run_bed(count):
        ti.reset()
        ti.init(arch=ti.cpu, default_fp=ti.f64, log_level=ti.WARN, random_seed=0, fast_math=False,
                offline_cache=True, offline_cache_file_path=cache, cpu_max_num_threads=2)
        run = make_run(_pour_tree(count, stepping="serial"))
        run.start()
        run.world.step(200)
        run.world.contact_forces()
        run.world.checkpoint()
        caps = (run.world.cap_n, run.world.cap_m, run.world.cap_w, run.world.cap_cells)
        ti.reset()   # (the offline cache is written out here)
        return caps, _cache_files(cache)

    caps70, after70 = run_bed(70)
    caps90, after90 = run_bed(90)
    caps130, after130 = run_bed(130)
    assert caps70 == caps90 != caps130
    assert after70, "the offline cache was written"
    assert after90 == after70, f"the second size compiled {len(after90 - after70)} new cache files"
    assert after130 - after90, "a bed in another bucket compiles kernels of its own"


def test_a_scheduled_pour_finds_room_in_the_buckets(tmp_path):
    """A preset whose schedule pours its group 0 again: the first world's buckets hold the poured
    grains too, so the world built anew for the larger bed has the same capacities (its kernels
    the ones the first compiled) and the live counts of the larger bed."""
    tree = yaml.safe_load((Path(__file__).resolve().parents[1] / "presets" / "tiny_disks.yaml").read_text())
    tree["grains"][0]["count"] = 40
    tree["schedule"] = [{"t": 0.5, "action": "pour", "value": 0}]
    init_taichi("f64")
    run = make_run(tree)
    run.start()
    w0 = run.world
    caps = (w0.cap_n, w0.cap_m, w0.cap_cells)
    assert w0.m == 40 and w0.cap_m == capacity(40 + 40) == 96
    run.world.step(100)
    run.pour(0)
    w1 = run.world
    assert w1 is not w0 and (w1.n, w1.m) == (80, 80)
    assert (w1.cap_n, w1.cap_m, w1.cap_cells) == caps
    assert w1.state()["cluster_position"].shape == (80, 2)
    w1.step(100)
    assert np.all(np.isfinite(w1.state()["cluster_position"]))
    ti.reset()
