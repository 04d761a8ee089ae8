"""Isostatic counting on a frictionless jammed bed without gravity (workbench.analysis.contact_network).

A jammed packing of frictionless disks is rigid with the fewest constraints it can have:
its N_c contacts among the N non-rattlers (walls counted) number d N + 1 at the jamming
point with fixed walls (Maxwell's count plus the one self-stress of a jammed state;
Goodrich, Liu & Nagel, PRL 109, 095704 (2012)), slightly more just above it (O'Hern et
al., PRE 68, 011306 (2003): z - z_iso ~ (phi - phi_J)^(1/2)). So the mechanical
coordination with wall contacts counted, 2 N_c / N (z_maxwell_bed), is 4 + O(1 / N) there.

The bed: 100 bidisperse disks (radius ratio 1.4) in a walled square, harmonic overlaps
minimised by FIRE (Bitzek et al., PRL 97, 170201 (2006)) and the radii shrunk step by
step until the mean overlap is below 1e-4 of the contact distance (O'Hern's protocol
from above).
"""
import math

import numpy as np
import pytest

from test_analysis import disk_arrays
from workbench import analysis as A


def _pairs(x, r, skin):
    d = x[:, None, :] - x[None, :, :]
    dist = np.sqrt((d ** 2).sum(-1))
    return np.nonzero(np.triu(dist < (r[:, None] + r[None, :]) * (1 + skin), 1))


def _forces(x, r, side, i, j):
    """Harmonic repulsion, U = (1/2) sum (delta / s)^2 s, from the disks in contact and the walls."""
    d = x[i] - x[j]
    dist = np.sqrt((d ** 2).sum(1))
    s = r[i] + r[j]
    fij = (np.maximum(s - dist, 0.0) / s / dist)[:, None] * d
    f = np.zeros_like(x)
    np.add.at(f, i, fij)
    np.add.at(f, j, -fij)
    f += (np.maximum(r[:, None] - x, 0.0) - np.maximum(x + r[:, None] - side, 0.0)) / (2 * r[:, None])
    return f


def _fire(x, r, side, ftol, skin=0.05, max_steps=100_000):
    """FIRE minimisation to the largest force component below ftol (Bitzek et al.'s parameters)."""
    dt, alpha, n_pos = 0.05, 0.1, 0
    v = np.zeros_like(x)
    i, j = _pairs(x, r, skin)
    listed = x.copy()
    for _ in range(max_steps):
        if np.max(np.abs(x - listed)) > 0.25 * skin * r.min():
            i, j = _pairs(x, r, skin)
            listed = x.copy()
        f = _forces(x, r, side, i, j)
        if np.max(np.abs(f)) < ftol:
            return x
        if np.sum(f * v) > 0:
            v = (1 - alpha) * v + alpha * f / np.linalg.norm(f) * np.linalg.norm(v)
            n_pos += 1
            if n_pos > 5:
                dt, alpha = min(1.1 * dt, 0.5), 0.99 * alpha
        else:
            v[:], dt, alpha, n_pos = 0.0, 0.5 * dt, 0.1, 0
        v += f * dt
        x = x + v * dt
    raise AssertionError("FIRE did not converge")


def jammed_bed(n=100, seed=1, phi0=0.86, target=1e-4):
    """Disk centres, radii and box side (units of the small radius) of a bed jammed just above phi_J."""
    rng = np.random.default_rng(seed)
    r = np.where(np.arange(n) < n // 2, 1.0, 1.4)
    side = math.sqrt(np.sum(math.pi * r ** 2) / phi0)
    x = _fire(rng.uniform(0.0, side, (n, 2)), r, side, 1e-9)
    while True:
        i, j = _pairs(x, r, 0.0)
        overlap = float(np.mean(1.0 - np.sqrt(((x[i] - x[j]) ** 2).sum(1)) / (r[i] + r[j])))
        if overlap < target:
            return x, r, side
        r = r * (1.0 - 0.5 * overlap)
        x = _fire(x, r, side, 1e-6 * overlap)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_a_jammed_frictionless_bed_is_isostatic(seed):
    x, r, side = jammed_bed(seed=seed)
    scale = 1e-3
    x, r, side = x * scale, r * scale, side * scale
    walls = [[[0, 0], [0, side]], [[side, 0], [side, side]], [[0, 0], [side, 0]], [[0, side], [side, side]]]
    p = A.packing_from_arrays(disk_arrays(x, r=r, walls=walls))
    c = A.find_contacts(p)
    net = A.contact_network(p, c, A.default_window(p)["window"], friction=0.0)
    assert not net["gravity_loaded"] and net["rattler_contacts"] == 3
    held = int(p.n_grains - net["rattlers_bed"])
    n_c = net["z_maxwell_bed"] * held / 2
    assert n_c == pytest.approx(round(n_c), abs=1e-9)
    assert 2 * held + 1 <= round(n_c) <= 2 * held + 3, \
        f"{round(n_c)} contacts among {held} non-rattlers (walls counted): expected 2 N + 1 to 2 N + 3"
    assert 4.0 < net["z_maxwell_bed"] <= 4.0 + 6.0 / held
    # gravity holds more grains, never fewer (a grain held by the count is held under gravity too)
    with_g = A.contact_network(p, c, A.default_window(p)["window"], friction=0.0, gravity=(0.0, -9.81))
    assert not np.any(with_g["rattler_mask"] & ~net["rattler_mask"])
