"""axial_jax: needle-tissue identification and axial compensation on MuJoCo MJX.

The public API, in the order data flows: scene -> rollout -> fitness ->
optimizer -> results -> reports. Units: mm·s·N at every user-facing surface,
SI inside MJCF/MJX. Identification: ``axial_jax.identify(references, scene, scene_config,
IdentifyConfig(...))`` returns a ``Result`` (the module :mod:`axial_jax.identification.driver`).
"""

from axial_jax import interrupt

interrupt.install_for_command_line()  # first: SIGINT while the imports below run is one line, exit 130

import importlib  # noqa: E402

from axial_jax.version import __version__  # noqa: F401 (public)

_API = {
    "axial_jax.control.compensation": ("Compensation",),
    "axial_jax.control.experiments": ("Depth", "Positioning"),
    "axial_jax.control.trials": ("TissuePreset", "TrialConfig"),
    "axial_jax.data.recording": ("Format", "read"),
    "axial_jax.data.reference": ("Reference", "read_csv"),
    "axial_jax.data.signals": ("Measurement", "Signals", "Trace"),
    "axial_jax.engines.native": ("NativeEngine",),
    "axial_jax.engines.reduced": ("ReducedEngine",),
    "axial_jax.engines.rollout": ("Engine", "MjxEngine", "TraceableEngine"),
    "axial_jax.engines.twin": ("simulate",),
    "axial_jax.errors": ("InputError",),
    "axial_jax.identification.driver": ("Bounds", "IdentifyConfig", "Result", "compile_ahead", "identify",
                                        "identify_recording"),
    "axial_jax.model.drive": ("Drive", "Protocol"),
    "axial_jax.model.fitness": ("Objective",),
    "axial_jax.model.friction": ("Friction",),
    "axial_jax.model.interaction": ("Params", "make_params"),
    "axial_jax.model.parameters": ("ParameterSet",),
    "axial_jax.model.scene": ("Rig", "Scene", "bundled_path"),
    "axial_jax.model.tissue": ("Layer", "Tissue"),
    "axial_jax.optim.pso": ("PSOConfig",),
}
"""Where each public name lives: imported on first use, so that ``import axial_jax`` (and the command line's
``--help``, ``--version`` and refusals of bad flags) needs no JAX, MuJoCo or matplotlib."""

_WHERE = {name: module for module, names in _API.items() for name in names}

__all__ = sorted([*_WHERE, "__version__"])


def __getattr__(name):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'axial_jax' has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *__all__})
