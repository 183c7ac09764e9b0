"""axial_jax: needle-tissue identification and axial compensation on MuJoCo MJX.

The public API, in the order data flows: scene -> rollout -> fitness ->
optimizer -> results -> reports. Units: mm·s·N at every user-facing surface,
SI inside MJCF/MJX. Identification: ``axial_jax.identify.identify``.
"""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints that its optional Warp backend is absent
    from mujoco import mjx  # noqa: F401

from axial_jax.compensation import Compensation
from axial_jax.drive import Drive, Protocol
from axial_jax.errors import InputError
from axial_jax.experiments import Depth, Positioning
from axial_jax.fitness import Objective
from axial_jax.friction import Friction
from axial_jax.identify import Bounds, IdentifyConfig
from axial_jax.interaction import Params, make_params
from axial_jax.pso import PSOConfig
from axial_jax.reference import Reference, read_csv
from axial_jax.rollout import Measurement, MjxEngine, Signals, Trace
from axial_jax.scene import Scene, bundled_path
from axial_jax.tissue import Tissue
from axial_jax.trials import TissuePreset, TrialConfig
from axial_jax.twin import simulate

__all__ = [
    "Bounds", "Compensation", "Depth", "Drive", "Friction", "IdentifyConfig", "InputError", "Measurement",
    "MjxEngine", "Objective", "Params", "PSOConfig", "Positioning", "Protocol", "Reference", "Scene",
    "Signals", "Tissue", "TissuePreset", "Trace", "TrialConfig", "bundled_path", "make_params",
    "read_csv", "simulate",
]
