"""The GPU code path on Mesa's software Vulkan driver (lavapipe): the same kernels a GPU runs.

Each small preset is packed in float32 through `workbench run --arch vulkan` and on the CPU
backend; the packed phi must agree within 0.01 (random beds diverge chaotically between
backends at the last bit, so the beds differ grain by grain but not in phi). Skipped, with the
reason, where no Vulkan compute device starts. f64 on Vulkan is refused up front.
"""
import json
import subprocess
import sys
from pathlib import Path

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
@pytest.mark.parametrize("preset", ["tiny_disks", "tiny_ica", "tiny_saa"])
def test_vulkan_packs_as_the_cpu_does(tmp_path, preset):
    phi_vk = _packed_phi(preset, "vulkan", tmp_path / "vk")
    phi_cpu = _packed_phi(preset, "cpu", tmp_path / "cpu")
    assert abs(phi_vk - phi_cpu) < 0.01, f"{preset}: phi {phi_vk:.4f} on Vulkan against {phi_cpu:.4f} on the CPU"


def test_f64_on_vulkan_is_refused_before_taichi_starts(tmp_path):
    r = subprocess.run(WORKBENCH + ["run", "presets/tiny_disks.yaml", "--no-render", "--arch", "vulkan",
                                    "--out", str(tmp_path / "x")], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2
    assert "precision = f64" in r.stderr and "precision=f32" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x" / "summary.json").exists()
