"""Axial compensation control (paper §5, Fig. 9): a force closed loop around the feed.

The compensation judgement ``M(x)`` is 0 while the feed has not reached its preset
position; once the linear displacement sensor reads ``x1 = x0`` (within
``arrival_tolerance_mm``) and the reading has settled for ``settle_s``, the six-axis
sensor's axial force ``Fj`` gives the target's displacement ``Δx = Fj/k`` with the
*identified* nominal ``k`` (Eq. 7), and the feed's setpoint becomes ``x0 + Δx``:
forward for positive Δx, backward for negative. The judgement repeats at each new
setpoint — a force closed loop around the position loop — until the correction
changes by less than ``tolerance_mm`` or ``max_corrections`` have been made.

A per-patient force threshold stops the needle whenever the axial force reading
exceeds it, in every mode: the feed is frozen where it is, and the controller's
state records that it stopped, when, and at what force. The mode is per rollout
(``compensate`` in the state; False is the direct puncture), so the direct and
compensated runs of the same trials are one batch.

The controller reads the force through the sensor's noise (``force_noise_N``,
seeded per rollout by the key in its state). It knows only the nominal ``k`` and
its readings, never the trial's true tissue. A rollout may carry its own nominal ``k``,
settle time and correction velocity in its state (a patient's identified tissue and the
velocity planned on it, :mod:`axial_jax.control.experiments`), so rollouts compensating different
patients share one batch and one compiled controller.
"""

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from axial_jax import inputs, units
from axial_jax.data.signals import Measurement
from axial_jax.errors import InputError
from axial_jax.model import drive, tissue

NOT_STOPPED, FORCE_LIMIT = 0, 1
STOP_REASONS = {NOT_STOPPED: None, FORCE_LIMIT: "force_limit"}


class State(NamedTuple):
    """Controller state carried through the rollout (SI); recorded per step."""

    key: jnp.ndarray  # PRNG key of the force sensor's noise
    compensate: jnp.ndarray  # apply M(x) (True) or puncture directly (False)
    previous: jnp.ndarray  # planned command x0 at the previous step, m
    offset: jnp.ndarray  # the compensation M(x) last judged, m
    applied: jnp.ndarray  # the part of it applied so far (moved at correction_velocity_mm_s), m
    time: jnp.ndarray  # time of the previous step, s
    corrections: jnp.ndarray  # number of compensation judgements applied
    arrived_s: jnp.ndarray  # when the feed arrived at its current setpoint, s (-1 while not there)
    done: jnp.ndarray  # the force loop has converged or used its corrections
    stopped: jnp.ndarray  # the safety stop fired (latched)
    reason: jnp.ndarray  # why it stopped: NOT_STOPPED or FORCE_LIMIT
    stop_time: jnp.ndarray  # when it stopped, s (-1 if not)
    stop_force: jnp.ndarray  # the force reading that stopped it, N
    hold: jnp.ndarray  # where the feed is frozen after a stop, m
    force: jnp.ndarray  # the force reading this step (with noise), N
    k: jnp.ndarray  # this rollout's nominal k for Δx = Fj/k, N/m (0: the controller's)
    settle_s: jnp.ndarray  # this rollout's settle time, s (negative: the controller's)
    velocity: jnp.ndarray  # this rollout's correction velocity, m/s (0: the controller's)


def initial_state(key, compensate=True, dtype=jnp.float32, k_N_per_mm=None, settle_s=None,
                  correction_velocity_mm_s=None) -> State:
    """The state before the puncture of one rollout: its sensor-noise key, its mode and, optionally,
    its own nominal k (N/mm), settle time (s) and correction velocity (mm/s); None uses the controller's."""
    zero, never = jnp.zeros((), dtype), -jnp.ones((), dtype)
    false, none = jnp.zeros((), bool), jnp.zeros((), jnp.int32)
    k = zero if k_N_per_mm is None else units.per_mm_to_per_m(jnp.asarray(k_N_per_mm, dtype))
    settle = never if settle_s is None else jnp.asarray(settle_s, dtype)
    velocity = zero if correction_velocity_mm_s is None else units.mm_to_m(jnp.asarray(correction_velocity_mm_s,
                                                                                        dtype))
    return State(key=jnp.asarray(key), compensate=jnp.asarray(compensate, bool), previous=zero, offset=zero,
                 applied=zero, time=zero, corrections=none, arrived_s=never, done=false, stopped=false,
                 reason=none, stop_time=never, stop_force=zero, hold=zero, force=zero, k=k, settle_s=settle,
                 velocity=velocity)


def initial_states(keys, compensate, dtype=jnp.float32, k_N_per_mm=None, settle_s=None,
                   correction_velocity_mm_s=None) -> State:
    """Per-rollout initial states (leaves (n, ...)) from (n, 2) keys, (n,) modes and, optionally, (n,)
    nominal k (N/mm), settle times (s) and correction velocities (mm/s), where 0, a negative time and
    0 stand for the controller's."""
    n = len(keys)
    k = jnp.zeros(n) if k_N_per_mm is None else jnp.asarray(k_N_per_mm)
    settle = -jnp.ones(n) if settle_s is None else jnp.asarray(settle_s)
    velocity = jnp.zeros(n) if correction_velocity_mm_s is None else jnp.asarray(correction_velocity_mm_s)
    return jax.vmap(lambda key, m, kk, ss, v: initial_state(key, m, dtype, kk, ss, v))(
        jnp.asarray(keys), jnp.asarray(compensate, bool), k, settle, velocity)


@dataclass(frozen=True)
class Compensation:
    """The feed controller of a puncture (a :class:`~axial_jax.engines.rollout.Controller`).

    Attributes:
      k_N_per_mm: the identified nominal elastic coefficient k used for Δx = Fj/k.
      c_Ns_per_mm: the identified nominal damping coefficient c: it sets the default settle time.
      force_limit_N: the per-patient force threshold of the safety stop (ours: 30 N; the phantom
        preset's stickiest trials reach 26 N while compensating at 80 mm).
      tolerance_mm: the force loop stops when a correction changes M by less than this.
      max_corrections: the most compensation judgements per puncture.
      arrival_tolerance_mm: the feed is at its setpoint when |x1 − setpoint| is within this.
      settle_s: time the feed stays at its setpoint before Fj is read; default (None) one
        Kelvin time constant c/k of the nominal tissue (ours), by which the creep is 63 % done.
      correction_velocity_mm_s: speed at which a correction moves the setpoint (ours: the
        insertion velocity; slower feeds meet more stiction and drag the tissue along).
      force_noise_N: standard deviation of the six-axis sensor's axial-force noise.
    """

    k_N_per_mm: float = tissue.PAPER_K_N_PER_MM
    c_Ns_per_mm: float = tissue.PAPER_C_NS_PER_MM
    force_limit_N: float = 30.0
    tolerance_mm: float = 0.02
    max_corrections: int = 6
    arrival_tolerance_mm: float = 0.005
    settle_s: float = None
    correction_velocity_mm_s: float = drive.PAPER_VELOCITY_MM_S
    force_noise_N: float = 0.0

    def __post_init__(self):
        if self.settle_s is None:
            object.__setattr__(self, "settle_s", self.c_Ns_per_mm / self.k_N_per_mm if self.k_N_per_mm > 0 else 0.0)
        inputs.positive_finite(self, ("k_N_per_mm", "c_Ns_per_mm", "force_limit_N", "tolerance_mm",
                                      "arrival_tolerance_mm", "correction_velocity_mm_s"))
        inputs.positive_finite(self, ("settle_s", "force_noise_N"), or_zero=True)
        if not isinstance(self.max_corrections, int) or isinstance(self.max_corrections, bool) \
                or self.max_corrections < 1:
            raise InputError(f"max_corrections must be a positive integer, got {self.max_corrections!r}")

    def init(self, dtype):
        return initial_state(jax.random.PRNGKey(0), True, dtype)

    def command(self, s: State, t, x_command, measured: Measurement):
        """(new state, feed command) from the planned command x0(t) and the sensor readings."""
        dtype = x_command.dtype
        key, sub = jax.random.split(s.key)
        force = measured.force + self.force_noise_N * jax.random.normal(sub, (), dtype)

        over = (jnp.abs(force) > self.force_limit_N) & ~s.stopped
        stopped = s.stopped | over
        reason = jnp.where(over, FORCE_LIMIT, s.reason)
        stop_time = jnp.where(over, t, s.stop_time)
        stop_force = jnp.where(over, force, s.stop_force)
        hold = jnp.where(over, measured.x, s.hold)

        # the setpoint moves towards x0 + M at the correction velocity
        velocity = jnp.where(s.velocity > 0, s.velocity, units.mm_to_m(self.correction_velocity_mm_s))
        step = velocity * (t - s.time)
        applied = s.applied + jnp.clip(s.offset - s.applied, -step, step)
        # M(x): judged only once the plan holds at its preset and x1 has reached the setpoint
        preset = (x_command == s.previous) & (x_command > 0) & (applied == s.offset)
        at_setpoint = preset & (jnp.abs(measured.x - (x_command + applied)) <= units.mm_to_m(self.arrival_tolerance_mm))
        arrived = jnp.where(at_setpoint, jnp.where(s.arrived_s < 0, t, s.arrived_s), -1.0)
        settle = jnp.where(s.settle_s < 0, self.settle_s, s.settle_s)
        judge = s.compensate & at_setpoint & (t - arrived >= settle) & ~s.done & ~stopped
        dx = force / jnp.where(s.k > 0, s.k, units.per_mm_to_per_m(self.k_N_per_mm))  # Eq. 7
        change = jnp.abs(dx - s.offset) >= units.mm_to_m(self.tolerance_mm)
        apply = judge & change
        offset = jnp.where(apply, dx, s.offset)
        corrections = s.corrections + apply
        arrived = jnp.where(apply, -1.0, arrived).astype(dtype)
        done = s.done | (judge & (~change | (corrections >= self.max_corrections)))
        state = State(key, s.compensate, x_command, offset, applied, t, corrections, arrived, done, stopped,
                      reason, stop_time, stop_force, hold, force, s.k, s.settle_s, s.velocity)
        return state, jnp.where(stopped, hold, x_command + applied).astype(dtype)
