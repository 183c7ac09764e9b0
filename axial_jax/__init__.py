"""axial_jax: needle-tissue identification and axial compensation on MuJoCo MJX.

The public API, in the order data flows: scene -> rollout -> fitness ->
optimizer -> results -> reports. Units: mm·s·N at every user-facing surface,
SI inside MJCF/MJX. Identification: ``axial_jax.identify(references, scene, scene_config,
IdentifyConfig(...))`` returns a ``Result`` (the modules :mod:`axial_jax.identification.driver`,
``.config``, ``.result``), with the command line's defaults. Quick start (the README's; ``tests/test_readme.py`` runs it)::

    import dataclasses

    import axial_jax as aj

    scene = aj.Scene()                       # the bundled prostate-puncture scene
    config = scene.default_config()          # its tissue, friction, drive and rig
    truth = dataclasses.replace(config, tissue=dataclasses.replace(config.tissue, k_N_per_mm=2.0, c_Ns_per_mm=0.9))
    reference = aj.simulate(scene, truth, aj.Protocol(depth_mm=10.0), force_noise_N=0.02, deformation_noise_mm=0.01,
                            seed=1)          # a twin's recording; a rig's file: aj.read_csv("puncture.csv")
    result = aj.identify(reference, scene, config, aj.IdentifyConfig())  # the command line's defaults
    print(result.summary())
    k = result.to_dict()["parameters"]["k_N_per_mm"]  # value, std, ci95, identifiable, ...
    print(k["value"], k["ci95"], k["identifiable"])
    result.save("results/python")            # the directory `axial-jax identify` writes
"""

from axial_jax import interrupt

interrupt.install_for_command_line()  # first: SIGINT while the imports below run is one line, exit 130

import importlib  # noqa: E402

from axial_jax.version import __version__  # noqa: F401 (public)

_API = {
    "axial_jax.control.compensation": ("Compensation",),
    "axial_jax.control.experiments": ("Depth", "Positioning"),
    "axial_jax.control.presets": ("TissuePreset",),
    "axial_jax.control.trials": ("TrialConfig",),
    "axial_jax.data.recording": ("Format", "read"),
    "axial_jax.data.reference": ("Reference", "read_csv"),
    "axial_jax.data.signals": ("Measurement", "Signals", "Trace"),
    "axial_jax.engines.native": ("NativeEngine",),
    "axial_jax.engines.reduced": ("ReducedEngine",),
    "axial_jax.engines.rollout": ("Engine", "MjxEngine", "TraceableEngine"),
    "axial_jax.engines.twin": ("simulate",),
    "axial_jax.errors": ("InputError",),
    "axial_jax.identification.config": ("Bounds", "IdentifyConfig"),
    "axial_jax.identification.detected": ("timestep_s",),
    "axial_jax.identification.driver": ("compile_ahead", "identify", "identify_recording"),
    "axial_jax.identification.result": ("Result",),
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
