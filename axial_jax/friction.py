"""Needle-tissue friction per unit inserted length (paper Eqs. 17-18).

LuGre: ``f = σ0·z + σ1·dz/dt + σ2·v`` with bristle state ``dz/dt = v − σ0·|v|·z/g(v)``
and Stribeck curve ``g(v) = Fc + (Fs − Fc)·exp(−(v/vs)²)``. Its steady state
``g(v) + σ2·v`` falls then rises with speed: that dip is why an optimal insertion
velocity exists. At low speed it tends to the Coulomb/stiction level, and with
``Fs = Fc`` and no damping terms it is a bristle-regularised Coulomb law
(``model="coulomb"``), whose level for a needle is ``μ·p_n·π·D``.

The bristle state is a 2-vector (axial, tangential): with the needle rotating, the
sliding speed is ``sqrt(v² + (ω·D/2)²)`` and only the axial part of the force acts
axially. The bristle ODE is linear in z for a given velocity and is integrated
exactly over a step, so it is stable at any step.
"""

from dataclasses import dataclass
from math import pi

import jax.numpy as jnp

from axial_jax.errors import InputError

MODELS = ("lugre", "coulomb")


@dataclass(frozen=True)
class Friction:
    """Friction parameters per unit inserted needle length (mm·s·N).

    Attributes:
      model: "lugre" (default) or "coulomb" (stiction = Coulomb level, no damping terms).
      coulomb_N_per_mm: Coulomb level Fc.
      static_N_per_mm: stiction level Fs (>= Fc), the low-speed limit of the Stribeck curve.
      stribeck_mm_s: Stribeck velocity vs.
      bristle_stiffness_N_per_mm2: σ0, stiffness of the bristles per mm of needle.
      bristle_damping_Ns_per_mm2: σ1, bristle damping per mm of needle.
      viscous_Ns_per_mm2: σ2, viscous friction per mm of needle.
    """

    model: str = "lugre"
    coulomb_N_per_mm: float = 0.045
    static_N_per_mm: float = 0.075
    stribeck_mm_s: float = 10.0
    bristle_stiffness_N_per_mm2: float = 0.5
    bristle_damping_Ns_per_mm2: float = 0.0002
    viscous_Ns_per_mm2: float = 0.00163

    def __post_init__(self):
        if self.model not in MODELS:
            raise InputError(f"friction model must be one of {', '.join(MODELS)}, got {self.model!r}")
        for name in ("coulomb_N_per_mm", "stribeck_mm_s", "bristle_stiffness_N_per_mm2"):
            value = getattr(self, name)
            if not 0 < value < float("inf"):
                raise InputError(f"{name} must be a positive finite number, got {value}")
        for name in ("bristle_damping_Ns_per_mm2", "viscous_Ns_per_mm2"):
            value = getattr(self, name)
            if not 0 <= value < float("inf"):
                raise InputError(f"{name} must be a non-negative finite number, got {value}")
        if not self.coulomb_N_per_mm <= self.static_N_per_mm < float("inf"):
            raise InputError(
                f"static_N_per_mm must be >= coulomb_N_per_mm={self.coulomb_N_per_mm}, "
                f"got {self.static_N_per_mm}"
            )

    def si(self):
        """(Fc, Fs, vs, σ0, σ1, σ2) in SI, per metre of needle; Coulomb folds Fs and the damping."""
        fc = self.coulomb_N_per_mm * 1e3
        if self.model == "coulomb":
            return fc, fc, self.stribeck_mm_s * 1e-3, self.bristle_stiffness_N_per_mm2 * 1e6, 0.0, 0.0
        return (
            fc,
            self.static_N_per_mm * 1e3,
            self.stribeck_mm_s * 1e-3,
            self.bristle_stiffness_N_per_mm2 * 1e6,
            self.bristle_damping_Ns_per_mm2 * 1e6,
            self.viscous_Ns_per_mm2 * 1e6,
        )


def coulomb_level(mu, normal_pressure_kPa, diameter_mm):
    """Coulomb friction per mm of needle, ``μ·p_n·π·D``, in N/mm."""
    return mu * normal_pressure_kPa * 1e-3 * pi * diameter_mm


def stribeck(speed, fc, fs, vs):
    """Stribeck curve g(v) = Fc + (Fs − Fc)·exp(−(v/vs)²)."""
    return fc + (fs - fc) * jnp.exp(-jnp.square(speed / vs))


def steady_state(v, fc, fs, vs, sigma2):
    """Steady-state LuGre friction ``g(v)·sign(v) + σ2·v`` for straight sliding."""
    return stribeck(jnp.abs(v), fc, fs, vs) * jnp.sign(v) + sigma2 * v


def _safe_norm(vel):
    """|vel| with a finite gradient at zero."""
    sq = jnp.sum(jnp.square(vel), axis=-1)
    nonzero = sq > 0
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, sq, 1.0)), 0.0)


def bristle_step(z, vel, dt, fc, fs, vs, sigma0):
    """Advance the bristle state exactly over dt at constant velocity.

    With ``a = σ0·|v|/g(|v|)``: ``z ← z·e^(−a·dt) + v·(1 − e^(−a·dt))/a``.
    Returns the new state and its mean rate over the step.
    """
    speed = _safe_norm(vel)
    a = sigma0 * speed / stribeck(speed, fc, fs, vs)
    adt = a * dt
    small = adt < 1e-6
    phi = jnp.where(small, dt * (1 - 0.5 * adt), -jnp.expm1(-adt) / jnp.where(small, 1.0, a))
    z_new = z * jnp.exp(-adt)[..., None] + vel * phi[..., None]
    return z_new, (z_new - z) / dt


def force_per_length(z, zdot, vel, sigma0, sigma1, sigma2):
    """LuGre force per unit length ``σ0·z + σ1·dz/dt + σ2·v`` (vector, opposing the motion)."""
    return sigma0 * z + sigma1 * zdot + sigma2 * vel
