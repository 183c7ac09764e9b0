"""Needle-tissue interaction along the puncture axis (paper Figs. 1-3, Eqs. 3-5).

Computed in the simulation loop each step from the needle's and tissue's state:

1. extrusion: the tip presses the surface through a local tip stiffness; the
   tissue (Kelvin joint) is pushed. The surface ruptures when the tip force
   reaches the puncture force.
2. puncture: the tip force is capped at the cutting force (the tissue ahead of
   the tip yields, elasto-plastically), and LuGre friction acts along the
   inserted length.
3. stop: with no relative motion the same elements hold statically: the tip
   force stays below the cutting force and the bristles carry up to about
   ``Fs·l``; the tissue relaxes only as far as they let it.

The tip element is ``F_tip = k_tip·u`` with compression u clipped to
``[0, F_yield/k_tip]`` (F_yield = puncture force before rupture, cutting force
after): one mechanism for the extrusion force ramp, the force drop at rupture,
steady cutting and the static hold at the stop.
"""

from typing import NamedTuple

import jax.numpy as jnp

from axial_jax import friction


class Params(NamedTuple):
    """Per-rollout physical parameters in SI (each leaf a scalar or a batch vector)."""

    k: jnp.ndarray  # Kelvin stiffness, N/m
    c: jnp.ndarray  # Kelvin damping, N·s/m
    puncture_force: jnp.ndarray  # N
    cutting_force: jnp.ndarray  # N
    tip_stiffness: jnp.ndarray  # N/m
    fc: jnp.ndarray  # Coulomb level, N/m of needle
    fs: jnp.ndarray  # stiction level, N/m
    vs: jnp.ndarray  # Stribeck velocity, m/s
    sigma0: jnp.ndarray  # bristle stiffness, N/m²
    sigma1: jnp.ndarray  # bristle damping, N·s/m²
    sigma2: jnp.ndarray  # viscous friction, N·s/m²
    lead_error: jnp.ndarray  # fractional lead-screw pitch error of the feed, 1


def make_params(tissue, fric, lead_error=0.0, dtype=jnp.float32) -> Params:
    """Params from a :class:`~axial_jax.tissue.Tissue` and a :class:`~axial_jax.friction.Friction`."""
    fc, fs, vs, s0, s1, s2 = fric.si()
    values = (
        tissue.k_N_per_mm * 1e3,
        tissue.c_Ns_per_mm * 1e3,
        tissue.puncture_force_N,
        tissue.cutting_force_N,
        tissue.tip_stiffness_N_per_mm * 1e3,
        fc,
        fs,
        vs,
        s0,
        s1,
        s2,
        lead_error,
    )
    return Params(*(jnp.asarray(v, dtype) for v in values))


class State(NamedTuple):
    """Interaction state carried through the rollout."""

    ruptured: jnp.ndarray  # () bool: the surface has been punctured
    compression: jnp.ndarray  # () tip compression u of the tissue ahead of the tip, m
    bristle: jnp.ndarray  # (2,) LuGre bristle deflection (axial, tangential), m
    depth: jnp.ndarray  # () tip depth below the moving surface at the last step, m


def init(dtype=jnp.float32) -> State:
    """Needle outside the tissue, nothing ruptured."""
    zero = jnp.zeros((), dtype)
    return State(jnp.zeros((), bool), zero, jnp.zeros((2,), dtype), zero)


class Force(NamedTuple):
    """What the tissue does to the needle this step (SI)."""

    axial: jnp.ndarray  # axial force the tissue exerts on the needle (negative resists insertion), N
    torque: jnp.ndarray  # torque about the needle axis on the needle, N·m
    inserted: jnp.ndarray  # inserted length carrying friction, m
    damping: jnp.ndarray  # viscous coupling l·σ2 between needle and tissue, N·s/m


def tissue_force(frc: Force, tissue_velocity):
    """The explicit part of the force on the tissue when ``frc.damping`` joins its implicit damping.

    The viscous term ``l·σ2·(v_needle − v_tissue)`` is stiff for soft, lightly damped
    tissue; its ``−l·σ2·v_tissue`` part is integrated implicitly with the Kelvin damper.
    """
    return -frc.axial + frc.damping * tissue_velocity


def step(p: Params, s: State, depth, rel_velocity, omega, radius, dt, xp=jnp):
    """Advance the interaction by one step.

    Args:
      p: physical parameters.
      s: state after the previous step.
      depth: tip position minus surface position now, m (negative before contact).
      rel_velocity: needle velocity minus tissue velocity along the axis, m/s.
      omega: needle angular velocity about its axis, rad/s.
      radius: needle outer radius D/2, m.
      dt: timestep, s.
      xp: array namespace, jax.numpy (default) or numpy (the native engine's batch arrays).

    Returns:
      (new state, :class:`Force` on the needle).
    """
    yield_force = xp.where(s.ruptured, p.cutting_force, p.puncture_force)
    u_max = xp.minimum(yield_force / p.tip_stiffness, xp.maximum(depth, 0.0))
    u = xp.clip(s.compression + (depth - s.depth), 0.0, u_max)
    tip_force = p.tip_stiffness * u
    ruptured = s.ruptured | (tip_force >= p.puncture_force * (1 - 1e-6))

    inserted = xp.where(ruptured, xp.maximum(depth, 0.0), 0.0)
    vel = xp.stack([rel_velocity, omega * radius], axis=-1)
    z, zdot = friction.bristle_step(s.bristle, vel, dt, p.fc, p.fs, p.vs, p.sigma0, xp)
    z = xp.where((inserted > 0)[..., None], z, 0.0)
    col = lambda v: xp.asarray(v)[..., None]  # a per-rollout value against the (axial, tangential) axis
    f = friction.force_per_length(z, zdot, vel, col(p.sigma0), col(p.sigma1), col(p.sigma2)) * col(inserted)
    state = State(ruptured, u, z, depth)
    return state, Force(-(tip_force + f[..., 0]), -f[..., 1] * radius, inserted, inserted * p.sigma2)
