"""Least-squares polynomial curves with their R², as the paper fitted f(v) (Eq. 19, Fig. 11b).

Repeated abscissae are allowed: the curve is fitted through the mean of each
group of equal x (the paper's "5 runs per group, the average value is taken"),
and R² is that of the group means (undefined, NaN, when they do not vary). The fit is done on x mapped to [−1, 1]
(well conditioned at any degree); the coefficients are reported in plain x,
highest power first (``numpy.polyval`` order).
"""

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from numpy.polynomial import Polynomial

from axial_jax.errors import InputError


def group_means(x, y):
    """(distinct x ascending, mean y of each, count of each); non-finite y are left out."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    keep = np.isfinite(x) & np.isfinite(y)
    ux, inverse = np.unique(x[keep], return_inverse=True)
    count = np.bincount(inverse, minlength=len(ux))
    mean = np.bincount(inverse, weights=y[keep], minlength=len(ux)) / np.maximum(count, 1)
    return ux, mean, count


class Fit(NamedTuple):
    """A fitted polynomial y = f(x)."""

    degree: int
    coefficients: tuple  # plain x, highest power first
    r2: float  # of the group means
    domain: tuple  # (min x, max x) of the data
    scaled: tuple  # coefficients in s = (x − centre)/half_width, highest first (for evaluation)

    def __call__(self, x):
        return np.polyval(self.scaled, (np.asarray(x, float) - self.centre) / self.half_width)

    @property
    def centre(self) -> float:
        return 0.5 * (self.domain[0] + self.domain[1])

    @property
    def half_width(self) -> float:
        return 0.5 * (self.domain[1] - self.domain[0])

    def curve(self) -> "Curve":
        """The fit as a hashable JAX function (N, 1) -> (N,), for the minimisers."""
        return Curve(tuple(float(c) for c in self.scaled), self.centre, self.half_width)


def fit(x, y, degree: int) -> Fit:
    """The degree-``degree`` least-squares polynomial through the group means of (x, y)."""
    if isinstance(degree, bool) or not isinstance(degree, (int, np.integer)) or degree < 1:
        raise InputError(f"polynomial degree must be a positive integer, got {degree!r}")
    ux, mean, _ = group_means(x, y)
    if len(ux) < degree + 2:
        raise InputError(f"a degree-{degree} fit needs at least {degree + 2} distinct x values with finite data, "
                         f"got {len(ux)}")
    lo, hi = float(ux[0]), float(ux[-1])
    p = Polynomial.fit(ux, mean, degree, domain=[lo, hi], window=[-1, 1])
    residual = mean - p(ux)
    total = np.sum(np.square(mean - mean.mean()))
    r2 = 1.0 - float(np.sum(np.square(residual))) / total if total > 0 else math.nan
    plain = p.convert().coef
    plain = np.pad(plain, (0, degree + 1 - len(plain)))
    return Fit(int(degree), tuple(float(c) for c in plain[::-1]), r2, (lo, hi),
               tuple(float(c) for c in np.pad(p.coef, (0, degree + 1 - len(p.coef)))[::-1]))


@dataclass(frozen=True)
class Curve:
    """A polynomial in the scaled variable, hashable by value (a static argument of jitted minimisers)."""

    scaled: tuple
    centre: float
    half_width: float

    def __call__(self, x):
        return jnp.polyval(jnp.asarray(self.scaled, x.dtype), (x[:, 0] - self.centre) / self.half_width)
