"""The one place an engine is chosen by name, for every command and library entry."""

import sys

from axial_jax.engines import native, reduced, rollout, servo
from axial_jax.errors import InputError

NAMES = ("auto", "mjx", "reduced", "native")
"""``auto``: the exact reduced engine where the scene admits it, else MJX (and it says why, once)."""

SERVO_NAMES = ("auto", "mjx")
"""Engines of servo rollouts; ``auto``: the exact servo engine where the scene admits it, else MJX (saying why)."""

_SAID = set()


def engine(name: str, scene, drive, devices=None):
    """The rollout engine ``name`` for ``scene`` and ``drive`` over ``devices`` (None: all)."""
    if name not in NAMES:
        raise InputError(f"unknown engine {name!r} (known: {', '.join(NAMES)})")
    if name == "native":
        if devices is not None:
            raise InputError("--devices lays out an MJX or reduced batch; the native engine uses CPU threads")
        return native.NativeEngine(scene, drive)
    if name == "auto":
        return _exact_or_mjx(reduced.ReducedEngine, scene, drive, devices)
    cls = {"reduced": reduced.ReducedEngine, "mjx": rollout.MjxEngine}[name]
    return cls(scene, drive, devices=devices)


def servo_engine(name: str, scene, drive, devices=None):
    """The engine of servo rollouts ``name`` (:data:`SERVO_NAMES`) for ``scene`` and ``drive`` over ``devices``."""
    if name not in SERVO_NAMES:
        raise InputError(f"unknown servo engine {name!r} (known: {', '.join(SERVO_NAMES)})")
    if name == "auto":
        return _exact_or_mjx(servo.ServoEngine, scene, drive, devices)
    return rollout.MjxEngine(scene, drive, devices=devices)


def _exact_or_mjx(cls, scene, drive, devices):
    """``cls`` where it is exact for the scene, else MJX, saying why (once)."""
    try:
        return cls(scene, drive, devices)
    except InputError as e:
        if str(e) not in _SAID:
            _SAID.add(str(e))
            print(f"axial-jax: engine auto takes mjx: {e}", file=sys.stderr)
        return rollout.MjxEngine(scene, drive, devices)
