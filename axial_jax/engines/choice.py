"""The one place an engine is chosen by name, for every command and library entry."""

import sys

from axial_jax.engines import native, reduced, rollout
from axial_jax.errors import InputError

NAMES = ("auto", "mjx", "reduced", "native")
"""``auto``: the exact reduced engine where the scene admits it, else MJX (and it says why, once)."""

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
        try:
            return reduced.ReducedEngine(scene, drive, devices)
        except InputError as e:
            if str(e) not in _SAID:
                _SAID.add(str(e))
                print(f"axial-jax: engine auto takes mjx: {e}", file=sys.stderr)
            return rollout.MjxEngine(scene, drive, devices)
    cls = {"reduced": reduced.ReducedEngine, "mjx": rollout.MjxEngine}[name]
    return cls(scene, drive, devices=devices)
