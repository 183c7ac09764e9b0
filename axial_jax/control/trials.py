"""Seeded trial variability: each puncture draws its own tissue, lead error and sensor noise.

A trial's tissue is drawn from a preset (:mod:`axial_jax.control.presets`).

The lead error of the position control is the part the feed's PID cannot see:
its displacement reference is the lead screw's nominal pitch, so a fractional pitch
error ``e`` makes the needle travel ``(1 + e)`` times the plan (``e ~ N(0, σ)``).
The six-axis sensor's force noise and the deformation measurement's noise are
Gaussian, seeded per trial. Everything derives from one seed, so the direct and
the compensated runs of an experiment use the same trials.
"""

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import inputs, units
from axial_jax.control.presets import PRESETS, TissuePreset
from axial_jax.errors import InputError
from axial_jax.model import interaction
from axial_jax.model.scene import Config


@dataclass(frozen=True)
class TrialConfig:
    """The sources of trial-to-trial spread, each with a default.

    Attributes:
      tissue: a preset name (``phantom`` or ``pig_kidney``).
      lead_error_std: σ of the fractional lead error e (ours: 0.15 %).
      force_noise_N: σ of the six-axis sensor's axial-force noise (ours: 0.02 N).
      deformation_noise_mm: σ of the deformation measurement's noise (ours: 0.01 mm).
      vary_friction: draw the friction factor (True) or hold it at 1 (the scene's friction).
      seed: the PRNG seed every trial's draws derive from.
    """

    tissue: str = "phantom"
    lead_error_std: float = 0.0015
    force_noise_N: float = 0.02
    deformation_noise_mm: float = 0.01
    vary_friction: bool = True
    seed: int = 0

    def __post_init__(self):
        if self.tissue not in PRESETS:
            raise InputError(f"tissue must be one of {', '.join(PRESETS)}, got {self.tissue!r}")
        inputs.positive_finite(self, ("lead_error_std", "force_noise_N", "deformation_noise_mm"),
                               or_zero=True)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {self.seed!r}")

    @property
    def preset(self) -> TissuePreset:
        return PRESETS[self.tissue]


class Trials(NamedTuple):
    """n drawn trials (leaves (n,), mm·s·N); ``noise_key`` seeds each trial's sensor noise."""

    k_N_per_mm: np.ndarray
    c_Ns_per_mm: np.ndarray
    friction_scale: np.ndarray
    lead_error: np.ndarray
    noise_key: np.ndarray  # (n, 2) PRNG keys


def draw(config: TrialConfig, n: int) -> Trials:
    """n trials from the config's seed: the same seed and n give the same trials."""
    if not isinstance(n, int) or n < 1:
        raise InputError(f"the number of trials must be a positive integer, got {n!r}")
    p = config.preset
    kk, kc, kf, ke, kn = jax.random.split(jax.random.PRNGKey(config.seed), 5)
    uniform = lambda key, r: np.asarray(jax.random.uniform(key, (n,), minval=r[0], maxval=r[1]), float)
    return Trials(
        k_N_per_mm=uniform(kk, p.k_N_per_mm),
        c_Ns_per_mm=uniform(kc, p.c_Ns_per_mm),
        friction_scale=np.exp(uniform(kf, np.log(p.friction_scale))) if config.vary_friction else np.ones(n),
        lead_error=config.lead_error_std * np.asarray(jax.random.normal(ke, (n,)), float),
        noise_key=np.asarray(jax.random.split(kn, n)),
    )


def params(trials: Trials, scene_config: Config) -> interaction.Params:
    """The trials' true physics (SI, leaves (n,)): their tissue on the scene's other defaults.

    Their lead error acts outside the PID (see :func:`realised_travel`), so ``lead_error`` here is 0.
    """
    base = interaction.make_params(scene_config.tissue, scene_config.friction)
    n = len(trials.k_N_per_mm)
    scale = jnp.asarray(trials.friction_scale, jnp.float32)
    p = interaction.broadcast(base, n)
    return p._replace(k=jnp.asarray(units.per_mm_to_per_m(trials.k_N_per_mm), jnp.float32),
                      c=jnp.asarray(units.per_mm_to_per_m(trials.c_Ns_per_mm), jnp.float32),
                      fc=p.fc * scale, fs=p.fs * scale, sigma2=p.sigma2 * scale)


def realised_travel(trials: Trials, x):
    """The feed's realised travel for planned x(t) (m, (T,) or (n, T)), per trial: ``(1 + e)·x``, (n, T)."""
    return (1 + np.asarray(trials.lead_error)[:, None]) * np.asarray(x)
