"""Size (and shape) distributions of a grain group: what a preset asks for, drawn and checked.

A distribution is asked for by number (the fraction of grains) or by mass (the fraction of
solid mass, as a sieve analysis reports it). A grain of size x has a mass proportional to
x^dim (dim = 2 for disks per unit thickness, 3 for spheres), so the two views convert into
each other: f_number(x) is proportional to f_mass(x) / x^dim. Every distribution is held as
its number CDF on its support; drawing is by inverse transform of that CDF.

Kinds (the preset's mapping, `distribution:` naming the kind):
- uniform {min, max}
- normal {mean, std, min, max}: truncated to [min, max] (default mean +- 3 std, kept > 0)
- lognormal {median, sigma, min, max}: ln x normal with mean ln(median) and std sigma, truncated
  (default median exp(+-3 sigma))
- discrete {sizes, fractions}: each size with its fraction (by number or mass)
- sieve {diameters, passing}: a gradation, the mass fraction passing each sieve (fractions
  rising from 0 at the smallest to 1 at the largest), linear in log d between sieves as a
  gradation curve is drawn; always by mass; the drawn size is the radius d / 2.

`sampling: stratified` (the default of the mapping form) draws u_k = (k + v_k) / n, k in a
random order, v_k uniform: the realised CDF is within 1/n of the asked one at every size
(plain random draws scatter by about 1/sqrt(n)); `random` draws u_k uniform. A discrete
distribution is realised with exact counts (largest remainders), in a random order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

KINDS = ("uniform", "normal", "lognormal", "discrete", "sieve")
_GRID = 4096          # tabulation points of a continuous CDF (per segment for a sieve)


class DistributionError(ValueError):
    """A distribution mapping that cannot be drawn: (key, value, what is allowed)."""

    def __init__(self, key: str, value, allowed: str):
        super().__init__(f"{key} = {value!r}: {allowed}")
        self.key, self.value, self.allowed = key, value, allowed


@dataclass(frozen=True)
class SizeDistribution:
    """A drawable distribution of a positive size: a continuous number CDF (`grid`, `cdf`) or
    discrete sizes with number fractions (`sizes`, `number_fractions`)."""
    kind: str
    by: str                          # "number" or "mass": how the preset gave it
    dim: int
    sampling: str                    # "stratified" or "random"
    asked: dict                      # the mapping as given (for reports)
    grid: np.ndarray | None = None   # continuous: sizes, increasing
    cdf: np.ndarray | None = None    # continuous: the number CDF at grid, 0 -> 1
    sizes: np.ndarray | None = None  # discrete: sizes, increasing
    number_fractions: np.ndarray | None = None
    grid_mass_cdf: np.ndarray | None = None   # continuous: the mass CDF at grid

    @property
    def discrete(self) -> bool:
        return self.sizes is not None

    @property
    def bounds(self) -> tuple[float, float]:
        s = self.sizes if self.discrete else self.grid
        return float(s[0]), float(s[-1])

    # ------------------------------------------------------------- drawing
    def draw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n sizes drawn with `rng` (reproducible from its seed)."""
        if self.discrete:
            counts = _largest_remainders(self.number_fractions, n)
            return rng.permutation(np.repeat(self.sizes, counts))
        if self.sampling == "stratified":
            u = (rng.permutation(n) + rng.random(n)) / n
        else:
            u = rng.random(n)
        return np.interp(u, self.cdf, self.grid)

    # ------------------------------------------------------------- the asked CDFs
    def number_cdf(self, x) -> np.ndarray:
        """The asked fraction of grains of size <= x."""
        x = np.asarray(x, dtype=np.float64)
        if self.discrete:
            return np.concatenate([[0.0], np.cumsum(self.number_fractions)])[
                np.searchsorted(self.sizes, x, side="right")]
        return np.interp(x, self.grid, self.cdf, left=0.0, right=1.0)

    def mass_cdf(self, x) -> np.ndarray:
        """The asked fraction of the solid mass in grains of size <= x."""
        x = np.asarray(x, dtype=np.float64)
        if self.discrete:
            m = self.number_fractions * self.sizes ** self.dim
            return np.concatenate([[0.0], np.cumsum(m / m.sum())])[np.searchsorted(self.sizes, x, side="right")]
        return np.interp(x, self.grid, self.grid_mass_cdf, left=0.0, right=1.0)

    def moments(self) -> tuple[float, float]:
        """The asked number mean and standard deviation of the size."""
        if self.discrete:
            p, s = self.number_fractions, self.sizes
        else:
            s, p = 0.5 * (self.grid[1:] + self.grid[:-1]), np.diff(self.cdf)
        mean = float(np.sum(p * s))
        return mean, float(math.sqrt(max(np.sum(p * s * s) - mean * mean, 0.0)))


def fixed_or_uniform(value) -> SizeDistribution | None:
    """None for a plain number (every grain that size); the [min, max] list form: uniform by
    number, drawn as Generator.uniform(min, max, n) draws (plain random draws)."""
    if isinstance(value, (list, tuple)):
        lo, hi = float(value[0]), float(value[1])
        return _continuous("uniform", "number", 2, "random", {"distribution": "uniform", "min": lo, "max": hi},
                           np.array([lo, hi]), np.array([0.0, 1.0]))
    return None


def from_mapping(tree: dict, key: str, dim: int = 2) -> SizeDistribution:
    """The distribution a preset's mapping asks for; DistributionError naming the key otherwise."""
    tree = dict(tree)
    kind = tree.pop("distribution", None)
    if kind not in KINDS:
        raise DistributionError(f"{key}.distribution", kind, f"must be one of {', '.join(KINDS)}")
    by = tree.pop("by", "mass" if kind == "sieve" else "number")
    if by not in ("number", "mass") or (kind == "sieve" and by != "mass"):
        raise DistributionError(f"{key}.by", by, "must be number or mass (a sieve curve is by mass)")
    sampling = tree.pop("sampling", "stratified")
    if sampling not in ("stratified", "random"):
        raise DistributionError(f"{key}.sampling", sampling, "must be stratified or random")
    asked = {"distribution": kind, "by": by, **tree}
    allowed = {"uniform": ("min", "max"), "normal": ("mean", "std", "min", "max"),
               "lognormal": ("median", "sigma", "min", "max"), "discrete": ("sizes", "fractions"),
               "sieve": ("diameters", "passing")}[kind]
    for k in tree:
        if k not in allowed:
            raise DistributionError(f"{key}.{k}", tree[k], f"is not a key of a {kind} distribution "
                                    f"(keys: distribution, by, sampling, {', '.join(allowed)})")
    num = lambda k, default=None: _positive(tree.get(k, default), f"{key}.{k}")   # noqa: E731
    if kind == "discrete":
        sizes = _positive_list(tree.get("sizes"), f"{key}.sizes")
        fr = _fractions(tree.get("fractions"), f"{key}.fractions", len(sizes))
        order = np.argsort(sizes)
        sizes, fr = sizes[order], fr[order]
        if np.any(np.diff(sizes) <= 0):
            raise DistributionError(f"{key}.sizes", tree["sizes"], "must be distinct")
        if by == "mass":
            fr = fr / sizes ** dim
        return SizeDistribution(kind, by, dim, sampling, asked, sizes=sizes, number_fractions=fr / fr.sum())
    if kind == "sieve":
        d = _positive_list(tree.get("diameters"), f"{key}.diameters")
        passing = np.asarray(_numbers(tree.get("passing"), f"{key}.passing"), dtype=np.float64)
        if len(d) < 2 or len(passing) != len(d) or np.any(np.diff(d) <= 0):
            raise DistributionError(f"{key}.diameters", tree.get("diameters"),
                                    "must be at least two increasing sieve sizes, one for each passing fraction")
        if not (passing[0] == 0.0 and passing[-1] == 1.0 and np.all(np.diff(passing) >= 0)):
            raise DistributionError(f"{key}.passing", tree.get("passing"),
                                    "must rise from 0 at the smallest sieve to 1 at the largest (fractions, not percent)")
        r = 0.5 * d
        grid, number, mass = [np.array([r[0]])], [np.zeros(1)], [np.zeros(1)]
        for k in range(len(r) - 1):
            # F_mass = P_k + s ln(r / r_k) on the segment, so f_number ~ f_mass / r^dim = s r^(-1-dim):
            # N(r) = N_k + s (r_k^-dim - r^-dim) / dim, both exact
            g = np.geomspace(r[k], r[k + 1], _GRID)[1:]
            s = (passing[k + 1] - passing[k]) / math.log(r[k + 1] / r[k])
            grid.append(g)
            number.append(number[-1][-1] + s * (r[k] ** -dim - g ** -dim) / dim)
            mass.append(passing[k] + s * np.log(g / r[k]))
        number = np.concatenate(number)
        return SizeDistribution(kind, by, dim, sampling, asked, grid=np.concatenate(grid), cdf=number / number[-1],
                                grid_mass_cdf=np.concatenate(mass))
    if kind == "uniform":
        lo, hi = num("min"), num("max")
        _ordered(lo, hi, key)
        grid = np.linspace(lo, hi, _GRID)
        return _from_pdf(kind, by, dim, sampling, asked, grid, np.ones_like(grid))
    if kind == "normal":
        mean, std = num("mean"), num("std")
        lo = num("min", max(mean - 3.0 * std, 1e-3 * mean))
        hi = num("max", mean + 3.0 * std)
        _ordered(lo, hi, key)
        grid = np.linspace(lo, hi, _GRID)
        return _from_pdf(kind, by, dim, sampling, asked, grid, np.exp(-0.5 * ((grid - mean) / std) ** 2))
    median, sigma = num("median"), num("sigma")
    lo = num("min", median * math.exp(-3.0 * sigma))
    hi = num("max", median * math.exp(3.0 * sigma))
    _ordered(lo, hi, key)
    grid = np.geomspace(lo, hi, _GRID)
    return _from_pdf(kind, by, dim, sampling, asked, grid,
                     np.exp(-0.5 * (np.log(grid / median) / sigma) ** 2) / grid)


def realised(sizes: np.ndarray, dist: SizeDistribution) -> dict:
    """The drawn sizes against the asked distribution: counts, number mean and std (drawn and
    asked), and the largest gaps between the realised and asked CDFs by number and by mass
    (the Kolmogorov-Smirnov distance)."""
    s = np.sort(np.asarray(sizes, dtype=np.float64))
    n = len(s)
    mean, std = dist.moments()
    points = np.union1d(s, dist.sizes if dist.discrete else dist.grid)
    emp_n = np.searchsorted(s, points, side="right") / n
    w = np.cumsum(s ** dist.dim)
    emp_m = np.concatenate([[0.0], w / w[-1]])[np.searchsorted(s, points, side="right")]
    gap_n = np.abs(emp_n - dist.number_cdf(points))
    gap_m = np.abs(emp_m - dist.mass_cdf(points))
    if not dist.discrete:   # a step CDF against a continuous one: also just below each step
        below = np.searchsorted(s, s, side="left") / n
        gap_n = np.concatenate([gap_n, np.abs(below - dist.number_cdf(s))])
        below_m = np.concatenate([[0.0], w / w[-1]])[np.searchsorted(s, s, side="left")]
        gap_m = np.concatenate([gap_m, np.abs(below_m - dist.mass_cdf(s))])
    return {"asked": dist.asked, "count": n,
            "mean": float(np.mean(s)), "std": float(np.std(s)), "asked_mean": mean, "asked_std": std,
            "min": float(s[0]), "max": float(s[-1]),
            "cdf_gap_number": float(np.max(gap_n)), "cdf_gap_mass": float(np.max(gap_m))}


# ------------------------------------------------------------------ helpers
def _continuous(kind, by, dim, sampling, asked, grid, cdf) -> SizeDistribution:
    """From the number CDF on `grid`; the mass CDF by trapezoids of dF_mass ~ x^dim dF_number."""
    w = grid ** dim
    cm = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(cdf))])
    return SizeDistribution(kind, by, dim, sampling, asked, grid=grid, cdf=cdf, grid_mass_cdf=cm / cm[-1])


def _from_pdf(kind, by, dim, sampling, asked, grid, pdf) -> SizeDistribution:
    """The number CDF on `grid` from a smooth density (by number, or by mass: divided by x^dim)."""
    if by == "mass":
        pdf = pdf / grid ** dim
    seg = 0.5 * (pdf[1:] + pdf[:-1]) * np.diff(grid)
    cdf = np.concatenate([[0.0], np.cumsum(seg)])
    return _continuous(kind, by, dim, sampling, asked, grid, cdf / cdf[-1])


def _largest_remainders(fractions: np.ndarray, n: int) -> np.ndarray:
    """Integer counts summing to n, each within 1 of fraction x n (Hamilton's method)."""
    want = np.asarray(fractions) * n
    counts = np.floor(want).astype(int)
    short = n - int(counts.sum())
    counts[np.argsort(-(want - counts), kind="stable")[:short]] += 1
    return counts


def _positive(v, key):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
        raise DistributionError(key, v, "must be a positive number")
    return float(v)


def _numbers(v, key):
    if not isinstance(v, (list, tuple)) or not v or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v):
        raise DistributionError(key, v, "must be a list of numbers")
    return list(v)


def _positive_list(v, key) -> np.ndarray:
    vals = _numbers(v, key)
    if any(x <= 0 for x in vals):
        raise DistributionError(key, v, "must be positive sizes, m")
    return np.asarray(vals, dtype=np.float64)


def _fractions(v, key, n) -> np.ndarray:
    vals = np.asarray(_numbers(v, key), dtype=np.float64)
    if len(vals) != n or np.any(vals < 0) or not vals.sum() > 0:
        raise DistributionError(key, v, f"must be {n} non-negative fractions (one a size), not all zero")
    return vals / vals.sum()


def _ordered(lo, hi, key):
    if not hi > lo:
        raise DistributionError(f"{key}.max", hi, f"must exceed {key}.min = {lo}")
