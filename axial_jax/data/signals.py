"""What flows between the rig, the engines and the studies (SI in, mm·s·N out).

Per-step signals and the scan inputs every engine makes of them, traces, measurements.
"""

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from axial_jax import units
from axial_jax.model import drive as drive_lib


class Signals(NamedTuple):
    """Per-step inputs shared by a batch (SI), on the simulation's time grid."""

    t: np.ndarray  # (T,) time, s
    x: np.ndarray  # (T,) feed displacement: commanded (servo) or prescribed (recorded), m
    theta: np.ndarray  # (T,) needle rotation angle, commanded or prescribed, rad
    force: np.ndarray  # (T,) reference axial force, N (zeros when there is none)
    deformation: np.ndarray  # (T,) reference tissue deformation, m (zeros when there is none)
    weight: np.ndarray = None  # (T,) objective weight of each step, s (None: dt at every step)


def signals_from_command(cmd: drive_lib.Command) -> Signals:
    """Signals of a commanded puncture with no reference to compare against."""
    zeros = np.zeros_like(cmd.t)
    return Signals(cmd.t, cmd.x, cmd.theta, zeros, zeros)


def stack_signals(signals: list) -> Signals:
    """Several rows' signals as one batch's: one row's as they are ((T,)), several on one grid ((R, T)), the
    shorter rows holding their last sample with zero objective weight."""
    if len(signals) == 1:
        return signals[0]
    n = max(len(s.t) for s in signals)
    dt = signals[0].t[1] - signals[0].t[0]
    pad = lambda a, fill=None: np.pad(a, (0, n - len(a)), mode="edge" if fill is None else "constant")
    return Signals(np.arange(n) * dt, np.stack([pad(s.x) for s in signals]),
                   np.stack([pad(s.theta) for s in signals]), np.stack([pad(s.force) for s in signals]),
                   np.stack([pad(s.deformation) for s in signals]), np.stack([pad(s.weight, 0.0) for s in signals]))


class Trace(NamedTuple):
    """Per-step outputs of a batch of rollouts, (B, T) each, in mm·s·N."""

    t_s: np.ndarray
    x_mm: np.ndarray  # linear displacement sensor (feed)
    force_N: np.ndarray  # six-axis sensor, axial, positive when the tissue resists insertion
    deformation_mm: np.ndarray  # tissue deformation
    target_mm: np.ndarray  # target point displacement
    theta_deg: np.ndarray  # needle rotation angle
    ruptured: np.ndarray  # surface punctured (bool)
    inserted_mm: np.ndarray  # inserted length carrying friction
    controller: object = None  # per-step controller state (leaves (B, T, ...)), if a controller ran


class Measurement(NamedTuple):
    """What the rig's sensors read at the end of the previous step (SI)."""

    x: jnp.ndarray  # linear displacement sensor, m
    force: jnp.ndarray  # six-axis sensor, axial, N (positive when the tissue resists insertion)
    deformation: jnp.ndarray  # tissue deformation, m


def trace_from_si(t, outputs, controller=None) -> Trace:
    """A :class:`Trace` in mm·s·N from an engine's per-step (B, T) ``outputs`` in SI, in the order a recorded
    rollout gives them: x, force, deformation, target, theta, ruptured, inserted."""
    x, force, deformation, target, theta, ruptured, inserted = outputs
    t = np.broadcast_to(np.asarray(t), x.shape)
    return Trace(t, units.m_to_mm(x), force, units.m_to_mm(deformation), units.m_to_mm(target), np.rad2deg(theta),
                 ruptured, units.m_to_mm(inserted), controller)


def step_inputs(signals: Signals, dt: float):
    """The per-step scan inputs of a rollout, shared by every engine: t, x and theta with their
    neighbours, the reference force and deformation, and each step's objective weight; (T,)
    shared or (B, T) per rollout."""
    weight = signals.weight if signals.weight is not None else np.full(np.shape(signals.t), dt)
    return (signals.t, *neighbours(signals.x), *neighbours(signals.theta), signals.force, signals.deformation,
            weight)


def neighbours(a, xp=np):
    """(previous, current, next) samples of a per-step signal, held at both ends.

    A prescribed motion takes its velocity from the backward difference and its
    acceleration from the central second difference: exactly what the
    semi-implicit Euler step of a recorded rollout produced. ``xp``: NumPy, or ``jax.numpy`` inside a program.
    """
    a = xp.asarray(a)
    return (xp.concatenate([a[..., :1], a[..., :-1]], axis=-1), a,
            xp.concatenate([a[..., 1:], a[..., -1:]], axis=-1))
