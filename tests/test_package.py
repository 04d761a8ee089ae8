"""The package as users get it: every subpackage and the presets in the wheel, a shipped preset run
by name, and the wheel installed into a fresh virtual environment run from outside the checkout."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest
import yaml

from workbench import cli, preset, rundir

ROOT = Path(__file__).resolve().parents[1]


def test_the_package_list_is_every_package_setuptools_finds():
    """pyproject.toml lists its packages (a flat layout of two top-level packages): the list must be
    every package setuptools discovers under workbench/ and fields/, plus the presets' mapping."""
    tomllib = pytest.importorskip("tomllib")
    from setuptools import find_packages
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = find_packages(str(ROOT), include=["workbench", "workbench.*", "fields", "fields.*"])
    assert sorted(cfg["packages"]) == sorted(found + ["workbench.presets"])
    assert cfg["package-dir"] == {"workbench.presets": "presets"}
    assert all((ROOT / "workbench" / name).is_file() for name in cfg["package-data"]["workbench"])


def test_a_shipped_preset_loads_by_name_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ("tiny_disks", "tiny_disks.yaml"):
        p = preset.load(name, ["seed=5"])
        assert p.source == str(ROOT / "presets" / "tiny_disks.yaml")
        assert rundir.resolved_text(p) == rundir.resolved_text(preset.load(ROOT / "presets" / "tiny_disks.yaml",
                                                                            ["seed=5"]))
    assert sorted(preset.shipped()) == sorted(f.stem for f in (ROOT / "presets").glob("*.yaml"))


def test_a_file_in_the_working_directory_comes_before_a_shipped_preset(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tree = preset.read_tree(ROOT / "presets" / "tiny_disks.yaml")
    tree["name"] = "mine"
    (tmp_path / "tiny_disks.yaml").write_text(yaml.safe_dump(tree))
    assert preset.load("tiny_disks.yaml").name == "mine"
    assert preset.load("tiny_disks").name == "tiny_disks"      # no such file here: the shipped one


def test_an_unknown_preset_name_lists_the_shipped_ones(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["validate", "no_such_preset"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("workbench validate: no_such_preset: (file) = 'no_such_preset': no such preset file, "
                          "nor a shipped preset of that name; shipped presets (in ")
    assert ", ".join(sorted(f.stem for f in (ROOT / "presets").glob("*.yaml"))) in err
    assert cli.main(["validate", "sub/no_such.yaml"]) == 2       # a path, not a name: no shipped list
    assert "no such preset file" in (err := capsys.readouterr().err) and "shipped" not in err


# ------------------------------------------------------------------ the wheel, installed
def _sh(args, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=600, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, args))} exited {r.returncode}:\n{r.stdout}\n{r.stderr}"
    return r


def _install_wheel(tmp_path: Path) -> Path:
    """The wheel built (offline) from the sdist of a copy of the sources, installed with its own pip into a fresh
    venv that sees this environment's dependencies (a .pth naming its site-packages) but not the
    checkout. Returns the venv."""
    src, dist, venv = tmp_path / "src", tmp_path / "dist", tmp_path / "venv"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("workbench", "fields", "presets"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    # as `python -m build` does: the sdist first, the wheel from the unpacked sdist
    _sh([sys.executable, "-c", f"from setuptools import build_meta; build_meta.build_sdist({str(dist)!r})"], cwd=src)
    (sdist,) = dist.glob("packing_workbench-*.tar.gz")
    shutil.unpack_archive(sdist, tmp_path / "unpacked")
    (unpacked,) = (tmp_path / "unpacked").iterdir()
    _sh([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation", "--no-index",
         "-w", dist, unpacked])
    (wheel,) = dist.glob("packing_workbench-*.whl")
    _sh([sys.executable, "-m", "venv", venv])
    vpy = venv / "bin" / "python"
    site = Path(_sh([vpy, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    assert ROOT not in map(Path, deps), "the checkout itself must not be on the venv's path"
    (site / "project_dependencies.pth").write_text("".join(d + "\n" for d in sorted(deps)))
    _sh([vpy, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", wheel])
    return venv


@pytest.mark.slow
def test_the_installed_wheel_runs_shipped_and_own_presets_outside_the_checkout(tmp_path):
    venv = _install_wheel(tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    where = _sh([venv / "bin" / "python", "-c", "import workbench, fields, workbench.exports, workbench.protocols;"
                 "print(workbench.__file__); print(fields.__file__)"], cwd=elsewhere, env=env).stdout.split()
    assert all(Path(f).is_relative_to(venv) for f in where), f"imported {where}, not the venv's install"
    shipped = Path(where[0]).parent / "presets"
    assert sorted(f.name for f in shipped.glob("*.yaml")) == sorted(f.name for f in (ROOT / "presets").glob("*.yaml"))
    assert (Path(where[0]).parent / "py.typed").is_file()

    wb = venv / "bin" / "workbench"
    sets = ["--set", "stop.max_time=0.02", "--set", "checkpoint.enabled=false"]
    _sh([wb, "run", "tiny_disks", "--no-render", "--out", "by_name"] + sets, cwd=elsewhere, env=env)
    summary = json.loads((elsewhere / "by_name" / "summary.json").read_text())
    assert summary["preset"] == "tiny_disks" and summary["n_clusters"] == 60
    assert 0.02 <= summary["sim_time_s"] < 0.03, "ran to stop.max_time"
    assert summary["preset_file"] == str(shipped / "tiny_disks.yaml")

    # a preset of the user's, with a grain table beside it, run from another directory
    bed = tmp_path / "bed"
    bed.mkdir()
    (bed / "grains.csv").write_text("x,y,radius\n0.01,0.003,0.002\n0.03,0.003,0.0025\n0.02,0.02,0.003\n")
    tree = {"name": "mine", "container": {"width": 0.04, "height": 0.05},
            "material": {"young": 6.5e6},
            "grains": [{"shape": "disk", "count": 3, "placement": "explicit", "table": "grains.csv"}]}
    (bed / "p.yaml").write_text(yaml.safe_dump(tree))
    _sh([wb, "run", "../bed/p.yaml", "--no-render", "--out", "mine"] + sets, cwd=elsewhere, env=env)
    with np.load(elsewhere / "mine" / "final.npz") as f:
        assert np.array_equal(f["element_radius"], [0.002, 0.0025, 0.003])
    resolved = yaml.safe_load((elsewhere / "mine" / "config.resolved.yaml").read_text())
    assert resolved["grains"][0]["table"] == str(bed / "grains.csv")

    r = subprocess.run([wb, "run", "nosuch"], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    names = ", ".join(sorted(f.stem for f in (ROOT / "presets").glob("*.yaml")))
    assert f"nor a shipped preset of that name; shipped presets (in {shipped}): {names}" in r.stderr
