"""`workbench analyze` on unreadable run files: one line per bad run, the others analysed, exit 2.

Each corruption a file can suffer on a full disk, an interrupted copy or a bad sector:
an empty final.npz, one cut short, one with a byte flipped inside an array (the zip's
CRC no longer matches), one whose zip directory names an unknown compression method,
and a checkpoint.npz cut short. Through the CLI's own entry
point (`workbench.cli.main`), so a traceback fails the test.
"""
import numpy as np
import pytest

from helpers import explicit_tree
from test_analysis import box, disk_arrays
from workbench import preset, rundir
from workbench.cli import main

R = 1.0e-3


def _write_run(folder, tree=None):
    """A small settled-looking bed of touching disks (a square lattice in a box), as final.npz."""
    folder.mkdir(parents=True)
    i, j = np.meshgrid(np.arange(12), np.arange(8), indexing="ij")
    pitch = 2 * R * (1 - 1e-6)
    pos = np.stack([R + i.ravel() * pitch, R + j.ravel() * pitch], axis=1)
    arrays = disk_arrays(pos, walls=box(0.0, float(pos[:, 0].max()) + R, 0.0, 0.05))
    rundir.write_final(folder / "final.npz", arrays)
    if tree is not None:
        rundir.write_config(folder / "config.resolved.yaml", preset.from_tree(tree, "<test>"))
    return folder / "final.npz"


def _empty(path):
    path.write_bytes(b"")


def _truncated(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _bit_flipped(path):
    """One bit flipped in cluster_position's data (the zip member's CRC-32 then fails)."""
    data = bytearray(path.read_bytes())
    with np.load(path) as f:
        pos = f["cluster_position"]
    at = bytes(data).find(pos.tobytes()[:64])
    assert at > 0, "the array's bytes must be stored uncompressed in the zip"
    data[at + 11] ^= 0x10
    path.write_bytes(bytes(data))


def _compression_flipped(path):
    """The first member's compression method in the zip's central directory turned to an unknown one."""
    data = bytearray(path.read_bytes())
    at = bytes(data).find(b"PK\x01\x02")
    assert at > 0
    data[at + 10] = 99
    path.write_bytes(bytes(data))


CORRUPTIONS = {"empty": _empty, "truncated": _truncated, "bit-flipped": _bit_flipped,
               "compression-flipped": _compression_flipped}


@pytest.mark.parametrize("kind", list(CORRUPTIONS))
def test_a_corrupt_final_npz_is_one_line_and_exit_2(kind, tmp_path, capsys):
    final = _write_run(tmp_path / "run")
    CORRUPTIONS[kind](final)
    rc = main(["analyze", str(tmp_path / "run"), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2, f"{kind} final.npz: exit {rc}, expected 2"
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(final) in lines[0] and "Traceback" not in err, \
        f"{kind} final.npz: expected one line naming {final}, got {err!r}"
    assert "cannot be read" in lines[0], lines[0]


def test_all_reports_each_bad_run_and_tabulates_the_others(tmp_path, capsys):
    """Three good runs and one of each corruption: the table has the three, stderr one line per bad
    run, in folder order; the good runs' analysis.json are written; exit 2."""
    good = [_write_run(tmp_path / f"good{k}") for k in range(3)]
    bad = {}
    for kind, corrupt in CORRUPTIONS.items():
        bad[kind] = _write_run(tmp_path / f"bad_{kind}")
        corrupt(bad[kind])
    rc = main(["analyze", str(tmp_path), "--all", "--no-plots"])
    out, err = capsys.readouterr()
    assert rc == 2, f"--all with unreadable runs: exit {rc}, expected 2"
    rows = [line.split()[0] for line in out.strip().splitlines()[1:]]
    assert rows == ["good0", "good1", "good2"], f"the table's runs: {rows}"
    for f in good:
        assert (f.parent / "analysis.json").exists()
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == len(bad) + 1, f"one line per bad run and a count: {err!r}"
    for line, (kind, path) in zip(lines, sorted(bad.items(), key=lambda kv: str(kv[1]))):
        assert str(path) in line and "cannot be read" in line, f"{kind}: {line}"
    assert f"3 of {3 + len(bad)} runs analysed" in lines[-1], lines[-1]
    assert "Traceback" not in err


def test_all_with_every_run_good_exits_0(tmp_path, capsys):
    for k in range(2):
        _write_run(tmp_path / f"r{k}")
    assert main(["analyze", str(tmp_path), "--all", "--no-plots"]) == 0
    out, err = capsys.readouterr()
    assert len(out.strip().splitlines()) == 3 and err == ""


def test_a_truncated_checkpoint_is_one_line_and_exit_2(tmp_path, capsys):
    """No final.npz, a checkpoint.npz cut short (beside its config): one line naming it."""
    run = tmp_path / "run"
    tree = explicit_tree([[0.01, 0.01], [0.02, 0.01]], gravity=(0.0, -9.81), walls=["left", "right", "floor"],
                         width=0.05, height=0.05)
    final = _write_run(run, tree)
    buf = final.read_bytes()
    final.unlink()
    ckpt = run / "checkpoint.npz"
    ckpt.write_bytes(buf[: len(buf) // 3])
    rc = main(["analyze", str(run), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(ckpt) in lines[0] and "cannot be read" in lines[0] and "Traceback" not in err, err
    # and an empty one
    ckpt.write_bytes(b"")
    assert main(["analyze", str(run), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and str(ckpt) in err and "cannot be read" in err, err


@pytest.mark.parametrize("flag, value", [("--margin", "-1"), ("--margin", "nan"), ("--bin-size", "0"),
                                         ("--bin-size", "-0.01"), ("--rdf-bin", "inf")])
def test_bad_options_are_one_line_naming_the_flag(flag, value, tmp_path, capsys):
    _write_run(tmp_path / "run")
    for args in (["analyze", str(tmp_path / "run")], ["analyze", str(tmp_path), "--all"]):
        assert main(args + ["--no-plots", flag, value]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"workbench analyze: {flag} {value}"), err
