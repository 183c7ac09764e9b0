"""axial_jax: needle-tissue identification and axial compensation on MuJoCo MJX.

The public API, in the order data flows: scene -> rollout -> fitness ->
optimizer -> results -> reports. Units: mm·s·N at every user-facing surface,
SI inside MJCF/MJX. Identification: ``axial_jax.identify(references, scene, scene_config,
IdentifyConfig(...))`` returns a ``Result`` (the module :mod:`axial_jax.identification.driver`).
"""

from axial_jax import interrupt

interrupt.install_for_command_line()  # first: SIGINT while the imports below run is one line, exit 130

import contextlib  # noqa: E402
import io  # noqa: E402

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
