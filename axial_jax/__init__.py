"""axial_jax: needle-tissue identification and axial compensation on MuJoCo MJX.

The public API, in the order data flows: scene -> rollout -> fitness ->
optimizer -> results -> reports. Units: mm·s·N at every user-facing surface,
SI inside MJCF/MJX. Identification: ``axial_jax.identify(references, scene, scene_config,
IdentifyConfig(...))`` returns a ``Result`` (the module :mod:`axial_jax.identification.driver`),
with the command line's defaults. Quick start (the README's; ``tests/test_readme.py`` runs it)::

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

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints that its optional Warp backend is absent
    from mujoco import mjx  # noqa: F401

from axial_jax.control.compensation import Compensation
from axial_jax.control.experiments import Depth, Positioning
from axial_jax.control.trials import TissuePreset, TrialConfig
from axial_jax.data.recording import Format, read
from axial_jax.data.reference import Reference, read_csv
from axial_jax.data.signals import Measurement, Signals, Trace
from axial_jax.engines.native import NativeEngine
from axial_jax.engines.reduced import ReducedEngine
from axial_jax.engines.rollout import Engine, MjxEngine, TraceableEngine
from axial_jax.engines.twin import simulate
from axial_jax.errors import InputError
from axial_jax.identification.driver import (
    Bounds,
    IdentifyConfig,
    Result,
    compile_ahead,
    identify,
    identify_recording,
)
from axial_jax.model.drive import Drive, Protocol
from axial_jax.model.fitness import Objective
from axial_jax.model.friction import Friction
from axial_jax.model.interaction import Params, make_params
from axial_jax.model.parameters import ParameterSet
from axial_jax.model.scene import Rig, Scene, bundled_path
from axial_jax.model.tissue import Layer, Tissue
from axial_jax.optim.pso import PSOConfig
from axial_jax.version import __version__

__all__ = [
    "Bounds", "Compensation", "Depth", "Drive", "Engine", "Format", "Friction", "IdentifyConfig", "InputError",
    "Layer", "Measurement", "MjxEngine", "NativeEngine", "Objective", "ParameterSet", "Params", "PSOConfig",
    "Positioning", "Protocol", "ReducedEngine", "Reference", "Result", "Rig", "Scene", "Signals", "Tissue",
    "TissuePreset", "Trace", "TraceableEngine", "TrialConfig", "__version__", "bundled_path", "compile_ahead",
    "identify", "identify_recording", "make_params", "read", "read_csv", "simulate",
]
