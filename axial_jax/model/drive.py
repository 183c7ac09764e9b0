"""The feed drive and the insertion protocol (paper Eq. 8, Fig. 5).

The outer needle is fed by a two-phase stepper on a lead screw. A commanded
displacement becomes a pulse train of ``p·φ/(360·β)`` mm a pulse; the rotor
follows the commanded angle through ``G(s) = ωn²/(s² + 2ζωn·s + ωn²)`` and the
nut moves ``p·θm/2π``. In the scene that lag is the feed's position actuator
(gains ``M·ωn²`` and ``2ζωn·M`` on the carriage's effective mass M), so the
load of the tissue on the needle acts on it as a disturbance. An incremental PID
on the linear displacement sensor corrects the feedforward command:

    Δu(k) = Kp[e(k) − e(k−1)] + Ki·e(k) + Kd[e(k) − 2e(k−1) + e(k−2)]
    command(k) = x0(k) + u(k)

A fractional lead error scales the nut's travel per commanded pulse.
"""

import numbers
from dataclasses import dataclass
from math import ceil, pi
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from axial_jax import units
from axial_jax.errors import InputError


def _number(value) -> bool:
    """A real number and not a bool (TOML's ``true`` is no number)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _check(config, names, strict=True):
    """Raise InputError unless each named field of ``config`` is a finite number > 0 (>= 0 not ``strict``)."""
    for name in names:
        value = getattr(config, name)
        if not _number(value):
            raise InputError(f"{name} must be a number, got {value!r}")
        if not (value > 0.0 if strict else value >= 0.0) or not value < float("inf"):
            bound = ">" if strict else ">="
            raise InputError(f"{name} must be a finite number {bound} 0.0, got {value}")


@dataclass(frozen=True)
class Drive:
    """Stepper motor, lead screw and feed PID (the lag, the gains and the rotation servo are ours)."""

    pitch_mm: float = 2.0  # lead-screw pitch p, mm per revolution
    step_angle_deg: float = 1.8  # full-step angle φ
    microsteps: int = 16  # microstep subdivision β
    natural_frequency_hz: float = 50.0  # ωn/2π of the rotor's second-order lag
    damping_ratio: float = 0.7  # ζ of that lag
    pid_kp: float = 0.3  # the incremental PID's gains on the displacement error
    pid_ki: float = 0.05
    pid_kd: float = 0.0
    rotation_bandwidth_hz: float = 30.0  # natural frequency of the needle-rotation servo

    def __post_init__(self):
        _check(self, ("pitch_mm", "step_angle_deg", "natural_frequency_hz", "damping_ratio",
                      "rotation_bandwidth_hz"))
        if not (isinstance(self.microsteps, numbers.Integral) and _number(self.microsteps) and self.microsteps > 0):
            raise InputError(f"microsteps must be a positive integer, got {self.microsteps!r}")
        _check(self, ("pid_kp", "pid_ki", "pid_kd"), strict=False)

    @property
    def pulse_mm(self) -> float:
        """Feed travel per pulse, p·φ/(360·β)."""
        return self.pitch_mm * self.step_angle_deg / (360.0 * self.microsteps)


MIN_VELOCITY_MM_S, MAX_VELOCITY_MM_S = 0.1, 100.0
"""The rig's insertion velocities, mm/s (ours: around the paper's 2-30 mm/s; 140 mm at 0.1 mm/s is 1.4 M steps)."""

PAPER_VELOCITY_MM_S = 12.3
"""The insertion velocity the paper chose by its velocity study (§6): every puncture's default, mm/s."""


@dataclass(frozen=True)
class Protocol:
    """One puncture: feed to a depth at a constant velocity, optionally rotating, then stop.

    Attributes:
      depth_mm: insertion depth of the tip past the tissue surface's rest position.
      velocity_mm_s: insertion velocity.
      rotation: sinusoidal rotation puncture (True) or direct puncture (False).
      rotation_frequency_hz: f of the rotation θ(t) = (A/2)·sin(2πft).
      rotation_angle_deg: A, read as the peak-to-peak angle (ours).
      dwell_s: time simulated after the stop, for the tissue to relax (ours).
    """

    depth_mm: float = 60.0
    velocity_mm_s: float = PAPER_VELOCITY_MM_S
    rotation: bool = True
    rotation_frequency_hz: float = 1.32
    rotation_angle_deg: float = 202.88
    dwell_s: float = 1.5

    def __post_init__(self):
        _check(self, ("depth_mm", "velocity_mm_s"))
        if not MIN_VELOCITY_MM_S <= self.velocity_mm_s <= MAX_VELOCITY_MM_S:
            raise InputError(f"insertion velocity {self.velocity_mm_s:g} mm/s (--velocity, velocity_mm_s) is "
                             f"outside the rig's {MIN_VELOCITY_MM_S:g} to {MAX_VELOCITY_MM_S:g} mm/s")
        if not isinstance(self.rotation, (bool, np.bool_)):
            raise InputError(f"rotation must be true or false, got {self.rotation!r}")
        _check(self, ("rotation_frequency_hz",))
        _check(self, ("rotation_angle_deg", "dwell_s"), strict=False)


class Command(NamedTuple):
    """Per-step commanded needle motion, SI."""

    t: np.ndarray  # (T,) time, s
    x: np.ndarray  # (T,) feed displacement x0(t), m
    theta: np.ndarray  # (T,) needle rotation angle, rad


def check_reach(protocol: Protocol, gap_mm: float, feed_range_mm):
    """The travel, gap + depth from the feed's zero, must fit the feed's range (lo, hi) in mm: never clipped."""
    travel = gap_mm + protocol.depth_mm
    if travel > feed_range_mm[1]:
        raise InputError(f"--depth {protocol.depth_mm:g} mm needs {travel:g} mm of feed (gap {gap_mm:g} mm + "
                         f"depth), beyond the feed's range, which ends at {feed_range_mm[1]:g} mm")


def _ramp(protocol: Protocol, gap_mm: float):
    """The commanded ramp: its travel, gap + depth (m), and when it ends at the velocity (s)."""
    travel = units.mm_to_m(gap_mm + protocol.depth_mm)
    return travel, travel / units.mm_to_m(protocol.velocity_mm_s)


def steps(protocol: Protocol, gap_mm: float, dt: float) -> int:
    """Time steps of the commanded motion: the travel at the velocity, then the dwell."""
    _, t_stop = _ramp(protocol, gap_mm)
    return int(ceil((t_stop + protocol.dwell_s) / dt)) + 1


def command(protocol: Protocol, gap_mm: float, dt: float) -> Command:
    """The commanded motion: ramp over gap + depth at the velocity, hold, rotate while moving."""
    travel, t_stop = _ramp(protocol, gap_mm)
    n = steps(protocol, gap_mm, dt)
    t = np.arange(n) * dt
    x = np.minimum(units.mm_to_m(t * protocol.velocity_mm_s), travel)
    if protocol.rotation:
        amplitude = 0.5 * np.deg2rad(protocol.rotation_angle_deg)
        theta = amplitude * np.sin(2 * pi * protocol.rotation_frequency_hz * np.minimum(t, t_stop))
    else:
        theta = np.zeros(n)
    return Command(t, x, theta)


class PID(NamedTuple):
    """Incremental PID state: output u and the last two errors."""

    u: jnp.ndarray
    e1: jnp.ndarray
    e2: jnp.ndarray


def pid_init(dtype=jnp.float32) -> PID:
    zero = jnp.zeros((), dtype)
    return PID(zero, zero, zero)


def pid_step(drive: Drive, s: PID, e) -> PID:
    """One incremental PID update on the error e."""
    du = drive.pid_kp * (e - s.e1) + drive.pid_ki * e + drive.pid_kd * (e - 2 * s.e1 + s.e2)
    return PID(s.u + du, e, s.e1)


def motor_target(drive: Drive, command_m, lead_error, xp=jnp):
    """Where the nut goes for a commanded position: whole pulses, scaled by the lead error."""
    pulse = units.mm_to_m(drive.pulse_mm)
    return xp.round(command_m / pulse) * pulse * (1 + lead_error)
