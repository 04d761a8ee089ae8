"""Measurements on a bed's state: packing fraction two ways, coordination, reference energy.

The paper (Sec. 5) calls alpha = sum A_e,i / A_s the "void fraction"; it is
the *solid* (packing) fraction phi. We report phi (and 1 - phi), computed
- the paper's way: the whole area of every grain whose centre lies in the window;
- exactly: every grain's area clipped to the window (polygon outlines scaled to
  the exact area, clipped by Sutherland-Hodgman).
"""
from __future__ import annotations

import numpy as np

from .bed import Bed


def _clip_polygon_area(poly: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> float:
    """Area of a polygon (k, 2) clipped to the rectangle [x0, x1] x [y0, y1] (Sutherland-Hodgman)."""
    for axis, bound, sign in ((0, x0, 1.0), (0, x1, -1.0), (1, y0, 1.0), (1, y1, -1.0)):
        if len(poly) == 0:
            return 0.0
        v = sign * (poly[:, axis] - bound)
        nxt, vn = np.roll(poly, -1, axis=0), np.roll(v, -1)
        inside, inside_n = v >= 0.0, vn >= 0.0
        cross = inside != inside_n
        t = np.where(cross, v / np.where(cross, v - vn, 1.0), 0.0)
        inter = poly + t[:, None] * (nxt - poly)
        pts = np.stack([poly, inter], axis=1).reshape(-1, 2)
        poly = pts[np.stack([inside, cross], axis=1).reshape(-1)]
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return abs(0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def packing_fraction(bed: Bed, position: np.ndarray, angle: np.ndarray,
                     window: tuple[float, float, float, float]) -> tuple[float, float]:
    """(exact, paper) packing fraction in the window, 1."""
    x0, y0, w, h = window
    x1, y1 = x0 + w, y0 + h
    area = bed.cluster_area
    cx, cy = position[:, 0], position[:, 1]
    centre_in = (cx >= x0) & (cx < x1) & (cy >= y0) & (cy < y1)
    paper = float(np.sum(area[centre_in])) / (w * h)
    rb = bed.cluster_semi_axes[:, 0]
    inside = (cx - rb >= x0) & (cx + rb <= x1) & (cy - rb >= y0) & (cy + rb <= y1)
    outside = (cx + rb <= x0) | (cx - rb >= x1) | (cy + rb <= y0) | (cy - rb >= y1)
    total = float(np.sum(area[inside]))
    for c in np.nonzero(~inside & ~outside)[0]:
        ca, sa = np.cos(angle[c]), np.sin(angle[c])
        local = bed.grain_outline(c)
        poly = np.stack([ca * local[:, 0] - sa * local[:, 1] + cx[c],
                         sa * local[:, 0] + ca * local[:, 1] + cy[c]], axis=1)
        total += _clip_polygon_area(poly, x0, y0, x1, y1)
    return total / (w * h), paper


def coordination(contacts: np.ndarray, element_cluster: np.ndarray, n_clusters: int) -> float:
    """Mean number of distinct grains touching a grain (walls excluded), 1.

    Two ellipses touching through several element pairs count once.
    """
    pp = contacts[contacts[:, 1] >= 0]
    if len(pp) == 0 or n_clusters == 0:
        return 0.0
    a, b = element_cluster[pp[:, 0]], element_cluster[pp[:, 1]]
    pairs = np.unique(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1), axis=0)
    return 2.0 * len(pairs) / n_clusters


def contacts_per_cluster(contacts: np.ndarray, element_cluster: np.ndarray, n_clusters: int) -> np.ndarray:
    """Element contacts (with grains and walls) per cluster, for colouring."""
    out = np.bincount(element_cluster[contacts[:, 0]], minlength=n_clusters)
    pp = contacts[contacts[:, 1] >= 0]
    return out + np.bincount(element_cluster[pp[:, 1]], minlength=n_clusters)


def reference_energy(bed: Bed, g: float) -> float:
    """E_ref = sum m g d (d the equivalent diameter), J: the packed criterion's yardstick."""
    return float(np.sum(bed.topology.cluster_mass * g * bed.equivalent_diameter()))


class SteadyCriterion:
    """E_k / E_ref below a threshold and phi's range below a tolerance, both over a time window.

    Fed one measurement at a time; `reached` becomes the time at which the
    criterion first held over a full window (the window's end), else None.
    """

    def __init__(self, energy_ratio: float, drift: float, window: float):
        self.energy_ratio, self.drift, self.window = energy_ratio, drift, window
        self.samples: list[tuple[float, float, float]] = []
        self.reached: float | None = None

    def feed(self, t: float, energy_ratio: float, phi: float) -> bool:
        if self.reached is not None:
            return True
        if not energy_ratio < self.energy_ratio:
            self.samples.clear()
            return False
        self.samples.append((t, energy_ratio, phi))
        # keep the newest sample at or before the window's start, and all after it
        while len(self.samples) > 1 and self.samples[1][0] <= t - self.window + 1e-12:
            self.samples.pop(0)
        phis = [s[2] for s in self.samples]
        if self.samples[0][0] <= t - self.window + 1e-12 and max(phis) - min(phis) < self.drift:
            self.reached = t
            return True
        return False
