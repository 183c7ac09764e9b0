"""The Kelvin tissue: a spring k in parallel with a damper c (paper Eqs. 1-2, 6-7).

The tissue's axial deformation ε obeys ``c·dε/dt = F(t) − k·ε``. In the scene the
element is the tissue's slide joint (stiffness k, damping c, damping integrated
implicitly), so its time constant c/k (~0.35 s) is resolved at any stable step.
"""

from dataclasses import dataclass

import jax.numpy as jnp

from axial_jax.errors import InputError


def _positive(name, value):
    if not (value > 0 and value < float("inf")):
        raise InputError(f"{name} must be a positive finite number, got {value}")


@dataclass(frozen=True)
class Tissue:
    """A tissue's Kelvin coefficients and puncture forces (mm·s·N).

    Attributes:
      k_N_per_mm: elastic coefficient k of the Kelvin element.
      c_Ns_per_mm: damping coefficient c of the Kelvin element.
      puncture_force_N: tip force at which the surface ruptures (end of extrusion).
      cutting_force_N: tip force while the needle cuts through the tissue.
      tip_stiffness_N_per_mm: local stiffness of the tissue just ahead of the tip
        (ours): the tip force builds up over force/stiffness of travel.
    """

    k_N_per_mm: float = 2.165
    c_Ns_per_mm: float = 0.754
    puncture_force_N: float = 1.5
    cutting_force_N: float = 0.5
    tip_stiffness_N_per_mm: float = 5.0

    def __post_init__(self):
        for name in ("k_N_per_mm", "c_Ns_per_mm", "puncture_force_N", "tip_stiffness_N_per_mm"):
            _positive(name, getattr(self, name))
        if not 0 <= self.cutting_force_N <= self.puncture_force_N:
            raise InputError(
                f"cutting_force_N must be in [0, puncture_force_N={self.puncture_force_N}], "
                f"got {self.cutting_force_N}"
            )

    @property
    def time_constant_s(self) -> float:
        """Creep time constant c/k."""
        return self.c_Ns_per_mm / self.k_N_per_mm


def creep(t, force, k, c):
    """Deformation under a force step applied at t = 0 (analytic Kelvin creep).

    ``ε(t) = F/k·(1 − exp(−k·t/c))`` in the units of ``force/k``.
    """
    return force / k * -jnp.expm1(-k * t / c)


def equilibrium_deformation(force, k):
    """Steady-state deformation under a constant force (Eq. 7): Δx = F/k."""
    return force / k
