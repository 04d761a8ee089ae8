"""g(r) of grain centres (workbench.analysis.radial_distribution) against exact shell counts.

- hexagonal lattices of touching disks: every reference grain has 6 neighbours at d,
  6 at sqrt3 d, 6 at 2 d, 12 at sqrt7 d; g times the lattice's own number density
  2 / (sqrt3 d^2) times each shell's area gives those counts, whatever the lattice's
  size (a density counted from centres in a rectangle jumps by a row);
- the peaks are placed from the pair distances, not the bins: touching disks peak at d
  for any bin width;
- a Poisson set of points has g = 1 within its counting error at every r;
- `workbench analyze --rdf-bin/--rdf-max` set the bins; bad values are one line, exit 2.
"""
import json
import math

import numpy as np
import pytest

from test_analysis import D, EPS, R, box, disk_arrays, hex_lattice
from workbench import analysis as A
from workbench import rundir
from workbench.cli import main

PITCH = D * (1 - EPS)
HEX_DENSITY = 2.0 / (math.sqrt(3.0) * PITCH ** 2)       # disks per m^2 of a hexagonal lattice
HEX_SHELLS = [(1.0, 6), (math.sqrt(3.0), 6), (2.0, 6), (math.sqrt(7.0), 12)]


@pytest.mark.parametrize("n", [13, 20, 30])
def test_hexagonal_lattice_shell_counts_and_density(n):
    p, _ = hex_lattice(n)
    rdf = A.radial_distribution(p, A.analysis_region(p))
    e, g = np.asarray(rdf["edges_m"]), np.asarray(rdf["g"])
    assert rdf["number_density_m2"] == pytest.approx(HEX_DENSITY, rel=4e-3), \
        (f"{n} x {n} hexagonal lattice: number density {rdf['number_density_m2']:.6g} /m^2, "
         f"the lattice's {HEX_DENSITY:.6g} (+- 0.4 %)")
    shell = math.pi * (e[1:] ** 2 - e[:-1] ** 2)
    for r_over, count in HEX_SHELLS:
        r = r_over * PITCH
        if r >= e[-1]:
            continue
        k = int(np.searchsorted(e, r, "right") - 1)
        assert HEX_DENSITY * g[k] * shell[k] == pytest.approx(count, rel=4e-3), \
            f"shell at {r_over:.4f} d: {HEX_DENSITY * g[k] * shell[k]:.4f} neighbours, expected {count} (+- 0.4 %)"
    on_shell = np.zeros(len(g), dtype=bool)
    for r_over, _ in HEX_SHELLS + [(3.0, 6)]:
        on_shell[np.clip(np.searchsorted(e, r_over * PITCH, "right") - 1, 0, len(g) - 1)] = True
    assert np.all(g[~on_shell] == 0.0), "a perfect lattice has no pairs between its shells"


@pytest.mark.parametrize("rdf_bin", [0.05, 0.07, 0.013])
def test_touching_disks_peak_at_d_whatever_the_bins(rdf_bin):
    """A hexagonal lattice at pitch d (1 - 1e-6): peaks at d, sqrt3 d, 2 d from the pair distances."""
    p, _ = hex_lattice(20)
    rdf = A.radial_distribution(p, A.analysis_region(p), dr=rdf_bin * D)
    peaks = rdf["peaks"]
    got = [pk["r_m"] / PITCH for pk in peaks[:3]]
    assert np.allclose(got, [1.0, math.sqrt(3.0), 2.0], rtol=1e-9, atol=0), \
        f"bin {rdf_bin} d: peaks at {got} pitches, expected 1, sqrt3, 2 (the pair distances)"
    assert peaks[0]["neighbours"] == pytest.approx(6.0, abs=1e-12), "the first peak holds the 6 nearest neighbours"


@pytest.mark.parametrize("jitter, tol", [(0.005, 1e-3), (0.04, 5e-3)])
def test_peak_is_the_mean_pair_distance_in_a_jittered_lattice(jitter, tol):
    """Each disk of a hexagonal lattice moved by up to 0.5 % (4 %) of d: one first peak, at the mean
    nearest-neighbour distance of the reference grains (brute force) to 1e-3 d (5e-3 d: the half-
    maximum bins leave the tails out), with 0.05 d bins; the noise on the broad peak makes no other."""
    p0, _ = hex_lattice(20, pitch=D)
    rng = np.random.default_rng(3)
    pos = p0.position + rng.uniform(-jitter * D, jitter * D, p0.position.shape)
    walls = np.asarray(p0.walls)
    p = A.packing_from_arrays(disk_arrays(pos, r=0.5 * D * 0.98, walls=walls))
    d = A.grain_size(p)
    rdf = A.radial_distribution(p, A.analysis_region(p), r_max=2.5 * D, dr=0.05 * D)
    x0, y0, w, h = rdf["reference_rect_m"]
    ref = (pos[:, 0] >= x0) & (pos[:, 0] < x0 + w) & (pos[:, 1] >= y0) & (pos[:, 1] < y0 + h)
    dist = np.hypot(*(pos[ref][:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    near = dist[(dist > 0.5 * D) & (dist < 1.2 * D)]
    assert rdf["peaks"][0]["r_m"] == pytest.approx(float(np.mean(near)), abs=tol * d), \
        f"first peak {rdf['peaks'][0]['r_m'] / D:.5f} D, mean neighbour distance {np.mean(near) / D:.5f} D"
    assert sum(pk["r_m"] < 1.3 * D for pk in rdf["peaks"]) == 1, f"peaks at {[pk['r_m'] / D for pk in rdf['peaks']]} D"


def test_poisson_points_have_g_one():
    """8000 points uniform in a 1 m square (tiny disks, overlaps allowed): g(r) = 1 in every bin within
    4.5 standard errors of its count, and on average within 3 standard errors; no peak."""
    rng = np.random.default_rng(11)
    n, r = 8000, 1e-5
    pos = rng.uniform(0.0, 1.0, (n, 2))
    p = A.packing_from_arrays(disk_arrays(pos, r=r))
    rdf = A.radial_distribution(p, (0.0, 0.0, 1.0, 1.0), r_max=0.05, dr=0.0025)
    g, counts = np.asarray(rdf["g"]), np.asarray(rdf["counts"])
    se = g / np.sqrt(np.maximum(counts, 1)) * math.sqrt(2.0)    # each pair counted from both ends
    assert np.all(np.abs(g - 1.0) < 4.5 * se), f"g of Poisson points: {np.round(g, 3)}"
    mean_se = math.sqrt(2.0 / counts.sum())
    assert abs(np.average(g, weights=counts) - 1.0) < 3.0 * mean_se, \
        f"count-weighted mean g {np.average(g, weights=counts):.4f}, expected 1 +- {3 * mean_se:.4f}"
    assert rdf["peaks"] == [], f"no structure, so no peak 3 standard errors above 1: {rdf['peaks']}"


def test_cli_rdf_flags_and_first_peak_in_the_table(tmp_path, capsys):
    run = tmp_path / "lattice"
    run.mkdir()
    p, _ = hex_lattice(20)
    pos = p.position
    rundir.write_final(run / "final.npz", disk_arrays(pos, walls=np.asarray(p.walls)))
    assert main(["analyze", str(run), "--no-plots", "--rdf-bin", "0.02", "--rdf-max", "2.5"]) == 0
    out = capsys.readouterr().out
    doc = json.loads((run / "analysis.json").read_text())
    e = np.asarray(doc["rdf"]["edges_m"])
    assert np.allclose(np.diff(e), 0.02 * D, rtol=1e-9) and e[-1] <= 2.5 * D * (1 + 1e-9), \
        f"--rdf-bin 0.02 --rdf-max 2.5: bins {np.diff(e)[:3] / D} d up to {e[-1] / D} d"
    assert "first peak" in out and "at r = 1.000 d" in out, out
    for flag, value in (("--rdf-bin", "-0.1"), ("--rdf-max", "0"), ("--rdf-bin", "5")):
        assert main(["analyze", str(run), "--no-plots", flag, value]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and flag in err[0], err


def test_the_rdf_flags_state_the_analysis_defaults():
    """--rdf-bin / --rdf-max default to the analysis's RDF_BIN / RDF_MAX, and their help says so."""
    import re

    from workbench.cli import build_parser
    sub = build_parser()._subparsers._group_actions[0].choices["analyze"]
    helps = {a.dest: a.help for a in sub._actions}
    args = sub.parse_args(["somewhere"])
    assert args.rdf_bin is None and args.rdf_max is None, "None: the analysis applies its own defaults"
    assert float(re.search(r"default ([0-9.]+)", helps["rdf_bin"]).group(1)) == A.RDF_BIN
    assert float(re.search(r"default ([0-9.]+)", helps["rdf_max"]).group(1)) == A.RDF_MAX
