"""The 3-D pour's lean LAMMPS decks (bench/decks/in.pour3d_spheres, in.pour3d_clumps) and the
data file bench/pour3d.py writes for them: the file holds the workbench's bed exactly, LAMMPS
reads it into the workbench's grains (count, masses, rigid bodies' inertia), steps the same dt,
and after 200 steps its kinetic energy is the engine's. LAMMPS tests skip where `lmp` is absent."""
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import pour3d  # noqa: E402
import pour3d_vs_lammps  # noqa: E402

LMP = shutil.which("lmp")
needs_lmp = pytest.mark.skipif(LMP is None, reason="LAMMPS (lmp) is not on PATH")
SEED = 1

PROBE = """include {deck}
compute         rl all rigid/local integ id mol mass x y z vx vy vz inertiax inertiay inertiaz
dump            rb all local 1 bodies.dump c_rl[1] c_rl[2] c_rl[3] c_rl[4] c_rl[5] c_rl[6] c_rl[7] c_rl[8] c_rl[9] c_rl[10] c_rl[11] c_rl[12]
dump_modify     rb format float %.17g
run             0
"""


def _bed(tmp_path: Path, shape: str, grains: int) -> dict:
    bed, width = pour3d.make_bed(grains, shape, SEED, pour3d.PROLATE_ELEMENTS)
    position, velocity = pour3d.initial_state(bed, SEED)
    paths = pour3d.write_data(tmp_path / "bed.data", bed, position, velocity)
    return {"bed": bed, "width": width, "position": position, "velocity": velocity, "paths": paths,
            "state": pour3d.packing_state(bed, position, velocity)}


def _section(text: str, name: str, rows: int) -> np.ndarray:
    lines = text.splitlines()
    head = next(i for i, line in enumerate(lines) if line.split("#")[0].strip() == name)
    return np.loadtxt(lines[head + 2:head + 2 + rows], ndmin=2)


@pytest.mark.parametrize("shape, grains", [("sphere", 50), ("prolate", 20)])
def test_the_data_file_holds_the_bed_exactly(tmp_path, shape, grains):
    b = _bed(tmp_path, shape, grains)
    topo, state = b["bed"].topology, b["state"]
    m = topo.n_elements
    text = b["paths"][0].read_text()
    assert f"\n{m} atoms\n" in text
    atoms = _section(text, "Atoms", m)
    velocities = _section(text, "Velocities", m)
    molecules = _section(text, "Molecules", m)
    np.testing.assert_array_equal(atoms[:, 0], np.arange(1, m + 1))
    np.testing.assert_array_equal(atoms[:, 1], 1 if shape == "sphere" else 2)
    np.testing.assert_array_equal(atoms[:, 2], 2.0 * topo.element_radius)
    np.testing.assert_array_equal(atoms[:, 4:7], state["element_position"])
    np.testing.assert_array_equal(molecules[:, 1].astype(int) - 1, topo.element_cluster)
    # read_data's atom mass is density x 4/3 pi r^3: each grain's atoms sum to its mass
    atom_mass = atoms[:, 3] * 4.0 / 3.0 * math.pi * topo.element_radius ** 3
    np.testing.assert_allclose(np.bincount(topo.element_cluster, weights=atom_mass), topo.cluster_mass, rtol=1e-14)
    # each element moves as a point of its rigid grain: v + omega x arm (omega 0: all at v)
    np.testing.assert_array_equal(velocities[:, 1:4], b["velocity"][topo.element_cluster])
    if shape == "sphere":
        assert len(b["paths"]) == 1
        np.testing.assert_allclose(topo.cluster_mass, pour3d.DENSITY * 4.0 / 3.0 * math.pi * pour3d.RADIUS ** 3,
                                   rtol=1e-14)
        return
    rigid = np.loadtxt(b["paths"][1].read_text().splitlines()[4:], ndmin=2)
    np.testing.assert_array_equal(rigid[:, 0], np.arange(1, grains + 1))
    np.testing.assert_array_equal(rigid[:, 1], topo.cluster_mass)
    np.testing.assert_array_equal(rigid[:, 2:5], b["position"])
    np.testing.assert_array_equal(rigid[:, 11:14], b["velocity"])
    # the world-frame tensor's eigenvalues are the grain's principal moments
    for row, moments in zip(rigid, topo.cluster_inertia):
        ixx, iyy, izz, ixy, ixz, iyz = row[5:11]
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        np.testing.assert_allclose(np.linalg.eigvalsh(tensor), np.sort(moments), rtol=1e-12)


def _lammps(tmp_path: Path, b: dict, shape: str, steps: int, probe: bool = False) -> str:
    """The deck (or the body probe around it) for `steps` steps on one rank: its log."""
    deck = pour3d_vs_lammps.DECKS[shape]
    source = deck
    if probe:
        source = tmp_path / "probe.in"
        source.write_text(PROBE.format(deck=deck))
    r = b["bed"].topology.element_radius
    variables = {"data": str(b["paths"][0]), "W": repr(b["width"]), "nsteps": str(steps),
                 "rmin": repr(float(r.min())), "px": "1", "py": "1", "out": "final",
                 **pour3d_vs_lammps.deck_laws(b["bed"], 0.0)}
    if shape == "prolate":
        variables.update({"rigid": str(b["paths"][1]), "ghost": repr(pour3d.ghost_cutoff(b["bed"]))})
    args = [LMP, "-nocite", "-screen", "none", "-log", "log.lammps", "-in", str(source)]
    for k, v in variables.items():
        args += ["-var", k, v]
    proc = subprocess.run(args, cwd=tmp_path, capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    log = (tmp_path / "log.lammps").read_text()
    assert proc.returncode == 0, log[-2000:] + proc.stderr
    return log


def _thermo(log: str, step: int) -> dict[str, float]:
    rows = [line.split() for line in log.splitlines()]
    names = next(r for r in rows if r[:1] == ["Step"])
    return dict(zip(names, map(float, next(r for r in rows if len(r) == len(names) and r[0] == str(step)))))


@needs_lmp
def test_the_clump_deck_holds_each_grain_as_one_body_of_its_mass_and_inertia(tmp_path):
    b = _bed(tmp_path, "prolate", 20)
    topo = b["bed"].topology
    log = _lammps(tmp_path, b, "prolate", 0, probe=True)
    assert f"20 rigid bodies with {20 * pour3d.PROLATE_ELEMENTS} atoms" in log
    lines = (tmp_path / "bodies.dump").read_text().splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ENTRIES"))
    bodies = np.loadtxt(lines[head + 1:], ndmin=2)
    bodies = bodies[np.argsort(bodies[:, 1])]
    np.testing.assert_array_equal(bodies[:, 1], np.arange(1, 21))
    np.testing.assert_allclose(bodies[:, 2], topo.cluster_mass, rtol=1e-13)
    np.testing.assert_allclose(bodies[:, 3:6], b["position"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(bodies[:, 6:9], b["velocity"], rtol=1e-12, atol=1e-17)
    np.testing.assert_allclose(np.sort(bodies[:, 9:12], axis=1), np.sort(topo.cluster_inertia, axis=1), rtol=1e-10)
    # the spheres of one grain overlap by design and count no contact with each other
    assert _thermo(log, 0)["c_ncont"] == 0


@needs_lmp
@pytest.mark.parametrize("shape, grains", [("sphere", 50), ("prolate", 20)])
def test_lammps_steps_the_workbench_bed_to_the_engines_kinetic_energy(tmp_path, shape, grains):
    """Both engines from one file's state, 200 steps of one dt: LAMMPS starts at the bed's
    1/2 sum m v^2 and its masses, and ends at the engine's kinetic energy within 0.2 % (the
    spheres: 8e-5 apart after some 3000 contact-steps; the 0.2 given to `damping tsuji` uncalibrated
    would be 1.1 % off; the clumps fly free of contact, rigid bodies under gravity)."""
    b = _bed(tmp_path, shape, grains)
    topo = b["bed"].topology
    steps = 200
    log = _lammps(tmp_path, b, shape, steps)
    dt = pour3d.fixed_time_step(b["bed"])
    lammps_dt = float(re.search(r"T_Rayleigh\(r_min\) = ([-+.eE0-9]+) s", log).group(1))
    assert lammps_dt == pytest.approx(dt, rel=1e-13)
    start, end = _thermo(log, 0), _thermo(log, steps)
    assert end["Atoms"] == topo.n_elements
    assert end["v_mtot"] == pytest.approx(float(topo.cluster_mass.sum()), rel=1e-7)
    ke0 = 0.5 * float(np.sum(topo.cluster_mass * np.sum(b["velocity"] ** 2, axis=1)))
    assert start["c_ke"] == pytest.approx(ke0, rel=1e-7)
    final = pour3d_vs_lammps.lammps_final({"bed": b["bed"], "width": b["width"], "shape": shape, "name": shape},
                                          tmp_path / "final")
    assert final["total_mass"] == pytest.approx(float(topo.cluster_mass.sum()), rel=1e-14)
    ke = end["c_ke"] + end["c_rke"]
    if shape == "sphere":
        assert end["c_ncont"] > 0          # contacts at work at the end
    assert math.isfinite(ke) and ke > 0
    dump = np.loadtxt((tmp_path / "final.final.dump").read_text().splitlines()[9:], ndmin=2)
    assert np.all(np.isfinite(dump[:, 4:10]))
    row = pour3d.pour(grains, 0.0, None, SEED, shape, 0.0, 2, pour3d.PROLATE_ELEMENTS, lammps_dt, steps)
    assert row["steps"] == steps and row["total_mass"] == pytest.approx(float(topo.cluster_mass.sum()), rel=1e-14)
    assert (row["contact_steps"] > 0) == (shape == "sphere")
    assert ke == pytest.approx(row["kinetic_energy"], rel=2e-3)


def test_the_comparison_names_a_bad_bed_and_what_is_allowed(capsys):
    with pytest.raises(SystemExit):
        pour3d_vs_lammps.parse_args(["--spheres", "500"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--spheres 500: must be N:STEPS with positive integers" in err
    with pytest.raises(SystemExit):
        pour3d.main(["--fixed-dt", "1e-5"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--fixed-dt and --steps go together" in err
