"""LAMMPS's own view of an export's rigid bodies, for the periodic export tests (2-D and 3-D):
a check deck run by ``lmp`` after the export's in.packing.lammps, and its dumps read back."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

LMP = shutil.which("lmp")
needs_lmp = pytest.mark.skipif(LMP is None, reason="LAMMPS (lmp) is not on PATH")


def run_check(cwd: Path, check: str) -> str:
    """`check` (a deck that includes in.packing.lammps) run by ``lmp`` (serial) in ``cwd``, 0 steps:
    its screen output; fails on an error (a body torn across the box stops fix rigid/small: its
    extent exceeds the ghost cutoff)."""
    (cwd / "in.check").write_text(check)
    done = subprocess.run([LMP, "-in", "in.check", "-log", "none", "-echo", "none", "-var", "nsteps", "0"],
                          cwd=cwd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "ERROR" not in done.stdout, done.stdout[-2000:] + done.stderr
    return done.stdout


def dump_rows(path: Path) -> np.ndarray:
    """The rows after the last 'ITEM: ...' header of a LAMMPS text dump."""
    text = path.read_text().splitlines()
    start = max(i for i, line in enumerate(text) if line.startswith(("ITEM: ATOMS", "ITEM: ENTRIES")))
    return np.array([line.split() for line in text[start + 1:]], dtype=float).reshape(-1, len(text[start].split()) - 2)


def chunk_centres(path: Path, dim: int) -> np.ndarray:
    """(n, dim) the last block of fix ave/time's com.txt, in molecule order: each molecule's
    centre of mass (unwrapped)."""
    rows = [line.split() for line in path.read_text().splitlines() if line and not line.startswith("#")]
    last = max(i for i, row in enumerate(rows) if len(row) == 2)    # "step rows"
    block = np.array(rows[last + 1:], dtype=float)
    return block[np.argsort(block[:, 0]), 1:1 + dim]
