"""The identification objective (paper Eq. 15), accumulated inside the rollout.

``J = ∫ w(t)·( |ΔF(t)|/F_s + |Δε(t)|/ε_s ) dt`` over the force and deformation
deviations from the reference, with ``w(t) = t`` (ITAE, the paper's "absolute
time integral performance index"), ``w = 1`` (IAE), or squared deviations (ISE,
``∫ (ΔF/F_s)² + (Δε/ε_s)² dt``). Accumulating one step at a time keeps memory
O(batch), never O(batch × steps).
"""

from dataclasses import dataclass

import jax.numpy as jnp

from axial_jax import inputs, units
from axial_jax.errors import InputError

KINDS = ("itae", "iae", "ise")


@dataclass(frozen=True)
class Objective:
    """Which deviations count, and how.

    Attributes:
      kind: "itae" (default), "iae" or "ise".
      force_scale_N: F_s, the force deviation that counts as one unit (ours).
      deformation_scale_mm: ε_s, the deformation deviation that counts as one unit (ours).
      use_force: include the force term.
      use_deformation: include the deformation term (needs a measured deformation).
    """

    kind: str = "itae"
    force_scale_N: float = 1.0
    deformation_scale_mm: float = 1.0
    use_force: bool = True
    use_deformation: bool = True

    def __post_init__(self):
        if self.kind not in KINDS:
            raise InputError(f"objective kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        inputs.positive_finite(self, ("force_scale_N", "deformation_scale_mm"))
        if not (self.use_force or self.use_deformation):
            raise InputError("the objective needs at least one of the force and deformation terms")


def increment(objective: Objective, t, force_error_N, deformation_error_m, weight, xp=jnp):
    """One step's contribution to J; ``weight`` is the step's share of the integral (dt, or the
    recorded samples' time it stands for); ``xp`` is the array namespace (jax.numpy or numpy)."""
    ef = force_error_N / objective.force_scale_N
    ed = units.m_to_mm(deformation_error_m) / objective.deformation_scale_mm
    if objective.kind == "ise":
        ef, ed = xp.square(ef), xp.square(ed)
    else:
        ef, ed = xp.abs(ef), xp.abs(ed)
    term = ef * objective.use_force + ed * objective.use_deformation
    return (t if objective.kind == "itae" else 1.0) * term * weight
