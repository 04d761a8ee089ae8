"""The GPU code path on Mesa's software Vulkan driver (lavapipe): the same kernels a GPU runs.

Two checks, in float32. The same pour stepped on Vulkan (the launches) and on the CPU
keeps the same trajectory to rounding for 5000 steps, through contacts and rebuilds: the
backends differ in the last bits (operation order, fused multiply-adds), and the
difference grows about twofold every 500 steps (measured on tiny_disks: 2e-10 m at 1250
steps, 3e-6 m at 5000, 3e-4 m at 10 000), so a wrong force is seen long before chaos hides
it. Then the ICA and SAA presets pack through `workbench run --arch vulkan`. Its packed phi is
one realisation of a random bed and is compared with the CPU's loosely: on the CPU alone,
tiny_disks packed to phi 0.737-0.828 over seeds 1-6 (sd 0.033), so two realisations that
agree within 0.01 is luck, not a property the engine can be tested for with one run each.
Skipped, with the reason, where no Vulkan compute device starts. f64 on Vulkan is refused
up front.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
WORKBENCH = [sys.executable, "-m", "workbench"]

_PROBE = ("import taichi as ti; ti.init(arch=ti.vulkan, log_level=ti.ERROR); "
          "import sys; sys.exit(0 if ti.lang.impl.current_cfg().arch == ti.vulkan else 3)")


def _vulkan_compute() -> bool:
    try:
        return subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


needs_vulkan = pytest.mark.skipif(not _vulkan_compute(), reason="no Vulkan compute device (apt-get install "
                                  "libvulkan1 mesa-vulkan-drivers)")


TRAJECTORY_STEPS = 5000
_TRAJECTORY = """
import sys, numpy as np
from workbench import preset
from workbench.session import start_taichi
from workbench.run import Run
arch, name, out = sys.argv[1:4]
start_taichi(arch, "f32", None)
run = Run(preset.load(f"presets/{name}.yaml", ["precision=f32"]), None, arch=arch)
run.start()
for _ in range(10):   # in chunks, as a run steps: each chunk ends with the count fold
    run.world.step(%d // 10)
np.savez(out, position=run.world.state()["element_position"], contacts=len(run.world.contacts()),
         rebuilds=run.world.rebuilds, contact_steps=run.world.contact_steps, gravity=run.world.gravity.to_numpy(), radius=run.bed.topology.element_radius, stepping=run.world.stepping)
""" % TRAJECTORY_STEPS


def _stepped(preset: str, arch: str, out: Path) -> dict:
    r = subprocess.run([sys.executable, "-c", _TRAJECTORY, arch, preset, str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"{preset} on {arch}: {r.stderr[-2000:]}"
    return dict(np.load(out))


@needs_vulkan
@pytest.mark.parametrize("preset", ["tiny_disks", "tiny_ica"])
def test_vulkan_steps_as_the_cpu_does(tmp_path, preset):
    vk = _stepped(preset, "vulkan", tmp_path / "vk.npz")
    cpu = _stepped(preset, "cpu", tmp_path / "cpu.npz")
    assert str(vk["stepping"]) == "launches"
    assert int(cpu["contacts"]) >= 20 and int(cpu["rebuilds"]) >= 10, \
        f"the check needs contacts and rebuilds: {int(cpu['contacts'])}, {int(cpu['rebuilds'])}"
    worst = float(np.max(np.abs(vk["position"] - cpu["position"])))
    tol = 0.05 * float(np.min(cpu["radius"]))
    assert worst < tol, (f"{preset}: after {TRAJECTORY_STEPS} steps an element is {worst:.3g} m from where "
                         f"the CPU put it (rounding alone: ~3e-6 m; allowed {tol:.3g} m)")
    # The same contacts along the same trajectory, so the same count of contact-steps to a
    # few contacts, and gravity untouched. A 64-bit counter on Vulkan once shared its words
    # with the f32 gravity beside it (fields/state.py): it counted from 3.2e9, and each
    # chunk's fold added the contact-steps to gravity's bits (-9.81 to -9.854 m/s^2 in
    # 5000 steps of tiny_disks).
    vk_n, cpu_n = int(vk["contact_steps"]), int(cpu["contact_steps"])
    assert abs(vk_n - cpu_n) <= 0.01 * cpu_n, f"{preset}: {vk_n} contact-steps on Vulkan against {cpu_n} on the CPU"
    assert np.array_equal(vk["gravity"], cpu["gravity"]), \
        f"{preset}: gravity {vk['gravity']} on Vulkan after the run, {cpu['gravity']} on the CPU"


def _packed_phi(preset: str, arch: str, out: Path) -> float:
    r = subprocess.run(WORKBENCH + ["run", f"presets/{preset}.yaml", "--no-render", "--arch", arch,
                                    "--set", "precision=f32", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"{preset} on {arch}: {r.stderr[-2000:]}"
    s = json.loads((out / "summary.json").read_text())
    assert s["packed"], f"{preset} on {arch} did not pack by t = {s['sim_time_s']:.3g} s"
    assert s["guarded_contact_steps"] == 0 or s["guarded_contact_steps"] < 1e-3 * s["contact_steps"]
    return float(s["packing_fraction"])


@needs_vulkan
@pytest.mark.parametrize("preset", ["tiny_ica", "tiny_saa"])   # tiny_disks: its trajectory is checked above
def test_vulkan_packs_as_the_cpu_does(tmp_path, preset):
    """Packs, guard-free, to a phi within the seed-to-seed scatter of the CPU's (3 sd of tiny_disks)."""
    phi_vk = _packed_phi(preset, "vulkan", tmp_path / "vk")
    phi_cpu = _packed_phi(preset, "cpu", tmp_path / "cpu")
    assert abs(phi_vk - phi_cpu) < 0.1, f"{preset}: phi {phi_vk:.4f} on Vulkan against {phi_cpu:.4f} on the CPU"


def test_f64_on_vulkan_is_refused_before_taichi_starts(tmp_path):
    r = subprocess.run(WORKBENCH + ["run", "presets/tiny_disks.yaml", "--no-render", "--arch", "vulkan",
                                    "--out", str(tmp_path / "x")], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    assert "precision = f64" in r.stderr and "precision=f32" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x" / "summary.json").exists()
