"""axial_jax: needle-tissue identification and axial compensation on MuJoCo MJX.

The public API, in the order data flows: scene -> rollout -> fitness ->
optimizer -> results -> reports. Units: mm·s·N at every user-facing surface,
SI inside MJCF/MJX. Identification: ``axial_jax.identify(references, scene, scene_config,
IdentifyConfig(...))`` returns a ``Result`` (the module :mod:`axial_jax.identification`).
"""

import contextlib
import io
from importlib import metadata

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints that its optional Warp backend is absent
    from mujoco import mjx  # noqa: F401

try:
    __version__ = metadata.version("axial_jax")
except metadata.PackageNotFoundError:  # a source tree that was not installed
    __version__ = "0+unknown"

from axial_jax.compensation import Compensation
from axial_jax.drive import Drive, Protocol
from axial_jax.errors import InputError
from axial_jax.experiments import Depth, Positioning
from axial_jax.fitness import Objective
from axial_jax.friction import Friction
from axial_jax.identification import Bounds, IdentifyConfig, Result, compile_ahead, identify, identify_recording
from axial_jax.interaction import Params, make_params
from axial_jax.native import NativeEngine
from axial_jax.parameters import ParameterSet
from axial_jax.pso import PSOConfig
from axial_jax.recording import Format, read
from axial_jax.reduced import ReducedEngine
from axial_jax.reference import Reference, read_csv
from axial_jax.rollout import Engine, MjxEngine, TraceableEngine
from axial_jax.scene import Rig, Scene, bundled_path
from axial_jax.signals import Measurement, Signals, Trace
from axial_jax.tissue import Layer, Tissue
from axial_jax.trials import TissuePreset, TrialConfig
from axial_jax.twin import simulate

__all__ = [
    "Bounds", "Compensation", "Depth", "Drive", "Engine", "Format", "Friction", "IdentifyConfig", "InputError",
    "Layer", "Measurement", "MjxEngine", "NativeEngine", "Objective", "ParameterSet", "Params", "PSOConfig",
    "Positioning", "Protocol", "ReducedEngine", "Reference", "Result", "Rig", "Scene", "Signals", "Tissue",
    "TissuePreset", "Trace", "TraceableEngine", "TrialConfig", "__version__", "bundled_path", "compile_ahead",
    "identify", "identify_recording", "make_params", "read", "read_csv", "simulate",
]
