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
import numpy as np

from axial_jax import inputs, units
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
      presliding_mm: the presliding travel Fs/σ0: where given, σ0 follows the stiction level
        (σ0 = Fs/presliding_mm, whatever scales Fs), so the bristles yield over this travel at any
        friction level, and ``bristle_stiffness_N_per_mm2`` is not used; None: σ0 as given.

    Defaults: the bundled phantom's, calibrated so the twin reproduces the paper's
    velocity study (direct puncture, 50 mm: deviation falls 2 → 10 and rises 15 → 30
    mm/s, optimum 12.2-12.6 mm/s over 54-60 mm; see :mod:`axial_jax.velocity.study`):

    * Fs = μ·p_n·π·D = 0.23 N/mm, the low-speed Coulomb level of Eq. 17: μ = 0.34,
      the top of the 0.12-0.34 measured for needle-tissue pairs (ASME MSEC 2021),
      on p_n = 170 kPa ≈ 1.6·E (the radial pressure of the cavity the needle opens is
      of the order of the modulus; ours), D = 1.27 mm.
    * Fc = 0.03 N/mm (ours): the lubricated level at speed; with σ2 it puts the
      deviation at 50 mm, 12.3 mm/s near 1.8 mm (the positioning experiments' range).
    * vs = 6.2 mm/s: the optimum sits at v/vs ≈ 2, on the Stribeck curve's tail,
      where its curvature is large against the friction level: the optimum then
      drifts only ~0.2 mm/s from 50 to 60 mm depth (with vs = 7.5 it drifted 0.32
      and left the paper's band).
    * σ2 = 0.006 N·s/mm²: the deviation is about ``[F_cut + h(v)·(l − τ·v)]/k``
      with h = g(v) + σ2·v, the tissue lagging the growing friction by τ ≈ (c + l·σ2)/k;
      its minimum is where ``h'(v)·(l − τ·v) = τ·h``, so σ2 = −g'(v*) + τ·h/(l − τ·v*),
      above the σ2 that zeroes h' at v* (h's own minimum is at 10.6 mm/s). Tuned
      on the twin (batched direct punctures at 50 and 60 mm) to v* ≈ 12.5 mm/s at 50 mm.
    * σ0 = 0.1 N/mm², σ1 = 1e-4 N·s/mm² (ours): the bristle terms are explicit at
      dt = 1 ms, so at 80 mm in the softest tissue searched (c = 0.1 N·s/mm)
      ``l·σ0·dt/c = l·σ1/c = 0.08``; the presliding displacement is Fs/σ0 = 2.3 mm.
      With ``presliding_mm`` the explicit bristle term stays stable while ``l·Fs·dt/(presliding_mm·c) < 2``
      (docs/model.md §3.5).
    """

    model: str = "lugre"
    coulomb_N_per_mm: float = 0.03
    static_N_per_mm: float = 0.23
    stribeck_mm_s: float = 6.2
    bristle_stiffness_N_per_mm2: float = 0.1
    bristle_damping_Ns_per_mm2: float = 0.0001
    viscous_Ns_per_mm2: float = 0.006
    presliding_mm: float | None = None

    def __post_init__(self):
        if self.model not in MODELS:
            raise InputError(f"friction model must be one of {', '.join(MODELS)}, got {self.model!r}")
        inputs.positive_finite(self, ("coulomb_N_per_mm", "stribeck_mm_s", "bristle_stiffness_N_per_mm2"))
        inputs.positive_finite(self, ("bristle_damping_Ns_per_mm2", "viscous_Ns_per_mm2"), or_zero=True)
        if self.presliding_mm is not None:
            inputs.positive_finite(self, ("presliding_mm",))
        if not self.coulomb_N_per_mm <= self.static_N_per_mm < float("inf"):
            raise InputError(
                f"static_N_per_mm must be >= coulomb_N_per_mm={self.coulomb_N_per_mm}, "
                f"got {self.static_N_per_mm}"
            )

    def per_length_N_per_mm(self, speed_mm_s: float) -> float:
        """Steady sliding friction per mm of inserted needle at a speed, N/mm: ``g(v) + σ2·v`` (Coulomb: Fc)."""
        if self.model == "coulomb":
            return self.coulomb_N_per_mm
        g = float(stribeck(speed_mm_s, self.coulomb_N_per_mm, self.static_N_per_mm, self.stribeck_mm_s, np))
        return g + self.viscous_Ns_per_mm2 * speed_mm_s

    def si(self):
        """(Fc, Fs, vs, σ0, σ1, σ2) in SI, per metre of needle; Coulomb folds Fs and the damping."""
        fc = units.per_mm_to_per_m(self.coulomb_N_per_mm)
        fs = fc if self.model == "coulomb" else units.per_mm_to_per_m(self.static_N_per_mm)
        vs = units.mm_to_m(self.stribeck_mm_s)
        sigma0 = (units.per_mm2_to_per_m2(self.bristle_stiffness_N_per_mm2) if self.presliding_mm is None
                  else fs / units.mm_to_m(self.presliding_mm))
        if self.model == "coulomb":
            return fc, fc, vs, sigma0, 0.0, 0.0
        return (
            fc,
            fs,
            vs,
            sigma0,
            units.per_mm2_to_per_m2(self.bristle_damping_Ns_per_mm2),
            units.per_mm2_to_per_m2(self.viscous_Ns_per_mm2),
        )


def coulomb_level(mu, normal_pressure_kPa, diameter_mm):
    """Coulomb friction per mm of needle, ``μ·p_n·π·D``, in N/mm."""
    return units.kPa_to_N_per_mm2(mu * normal_pressure_kPa) * pi * diameter_mm


def stribeck(speed, fc, fs, vs, xp=jnp):
    """Stribeck curve g(v) = Fc + (Fs − Fc)·exp(−(v/vs)²); ``xp`` is the array namespace (jax.numpy or numpy)."""
    return fc + (fs - fc) * xp.exp(-xp.square(speed / vs))


def steady_state(v, fc, fs, vs, sigma2):
    """Steady-state LuGre friction ``g(v)·sign(v) + σ2·v`` for straight sliding."""
    return stribeck(jnp.abs(v), fc, fs, vs) * jnp.sign(v) + sigma2 * v


def bristle_stiffness(sigma0, fs, presliding, xp=jnp):
    """σ0 of a rollout: the stiction level over the presliding travel where one is given (> 0), else ``sigma0``
    (so σ0 follows whatever scales Fs: a friction factor, an identified level)."""
    given = presliding > 0
    return xp.where(given, fs / xp.where(given, presliding, 1.0), sigma0)


def _safe_norm(vel, xp=jnp):
    """|vel| with a finite gradient at zero."""
    sq = xp.sum(xp.square(vel), axis=-1)
    nonzero = sq > 0
    return xp.where(nonzero, xp.sqrt(xp.where(nonzero, sq, 1.0)), 0.0)


def bristle_step(z, vel, dt, fc, fs, vs, sigma0, xp=jnp):
    """Advance the bristle state exactly over dt at constant velocity (an inner-loop kernel: the state, the
    velocity, the step and the Stribeck levels as plain arrays).

    With ``a = σ0·|v|/g(|v|)``: ``z ← z·e^(−a·dt) + v·(1 − e^(−a·dt))/a``.
    Returns the new state and its mean rate over the step.
    """
    speed = _safe_norm(vel, xp)
    a = sigma0 * speed / stribeck(speed, fc, fs, vs, xp)
    adt = a * dt
    small = adt < 1e-6
    phi = xp.where(small, dt * (1 - 0.5 * adt), -xp.expm1(-adt) / xp.where(small, 1.0, a))
    z_new = z * xp.exp(-adt)[..., None] + vel * phi[..., None]
    return z_new, (z_new - z) / dt


def force_per_length(z, zdot, vel, sigma0, sigma1, sigma2):
    """LuGre force per unit length ``σ0·z + σ1·dz/dt + σ2·v`` (vector, opposing the motion)."""
    return sigma0 * z + sigma1 * zdot + sigma2 * vel
