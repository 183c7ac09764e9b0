"""The identifiability map: the fitness over a (k, c) grid, evaluated as one batch.

Every grid point is one rollout of the twin driven by the reference's motion, and
the whole grid is one vmapped batch. Where the valley of low fitness is long, the
data fix only the combination of k and c along it. The figure is :func:`axial_jax.output.plots.landscape`.
"""

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from axial_jax.errors import InputError
from axial_jax.identification.config import Bounds
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import Objective


class Landscape(NamedTuple):
    """Fitness on a grid (mm·s·N)."""

    k_N_per_mm: np.ndarray  # (n_k,)
    c_Ns_per_mm: np.ndarray  # (n_c,)
    fitness: np.ndarray  # (n_c, n_k); +inf where a rollout diverged

    @property
    def minimum(self):
        """(k N/mm, c N·s/mm, fitness) of the grid's lowest point."""
        i, j = np.unravel_index(np.argmin(self.fitness), self.fitness.shape)
        return float(self.k_N_per_mm[j]), float(self.c_Ns_per_mm[i]), float(self.fitness[i, j])


def grid(engine, xs, base, objective: Objective, bounds: Bounds = None, n_k: int = 41, n_c: int = 41):
    """The objective at every point of an n_k × n_c grid over the (k, c) box (default: the search box), one batch."""
    bounds = bounds or Bounds()
    for name, n in (("n_k", n_k), ("n_c", n_c)):
        if not isinstance(n, int) or isinstance(n, bool) or n < 2:
            raise InputError(f"landscape {name} must be an integer >= 2, got {n!r}")
    box = lambda name: bounds[name] if name in bounds else params_lib.FIXED_BOXES[name]
    k = np.linspace(*box("k_N_per_mm"), n_k)
    c = np.linspace(*box("c_Ns_per_mm"), n_c)
    kk, cc = np.meshgrid(k, c)
    theta = jnp.asarray(np.stack([kk.ravel(), cc.ravel()], axis=1), xs[0].dtype)
    free = params_lib.DEFAULT_FIT
    params = params_lib.apply(free, engine.scene.gap_mm, base, theta)
    j, _ = engine.batch(params, xs, objective, prescribed=True, record=False)
    return Landscape(k, c, np.asarray(j, float).reshape(n_c, n_k))
