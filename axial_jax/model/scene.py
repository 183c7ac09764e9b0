"""The needle-tissue scene: MJCF loading, validation and the scene's defaults.

A scene is an MJCF file with the named parts of the paper's Fig. 4 (see
``scenes/prostate_puncture.xml``): joints ``feed``, ``rotation``, ``tissue``;
bodies ``outer_needle`` and ``tissue``; sites ``tip`` and ``surface``; sensors
``displacement``, ``hub_force``, ``deformation``, ``target``; actuators
``feed_motor`` and ``rotation_motor``. Its ``<custom>`` numerics hold the
tissue's interaction defaults (SI).
"""

import copy
import math
import os
from dataclasses import dataclass, replace
from math import pi
from pathlib import Path

import mujoco
import numpy as np

from axial_jax import inputs, units
from axial_jax.errors import InputError
from axial_jax.model.drive import Drive
from axial_jax.model.friction import Friction
from axial_jax.model.tissue import Tissue

BUNDLED = "prostate_puncture"

_JOINTS = ("feed", "rotation", "tissue")
_BODIES = ("outer_needle", "tissue")
_SITES = ("tip", "surface", "target")
_SENSORS = ("displacement", "hub_force", "deformation", "target")
_ACTUATORS = ("feed_motor", "rotation_motor")


def bundled_path(name: str = BUNDLED) -> Path:
    """Path of a scene shipped with the package (installed) or in the source tree."""
    here = Path(__file__).resolve().parent
    for folder in (here.parent / "scenes", here.parents[1] / "scenes"):
        path = folder / f"{name}.xml"
        if path.is_file():
            return path
    raise InputError(f"bundled scene {name!r} not found")


def _id(model, kind, name):
    i = mujoco.mj_name2id(model, kind, name)
    if i < 0:
        raise InputError(f"scene has no {kind.name[6:].lower()} named {name!r}")
    return i


@dataclass(frozen=True)
class Rig:
    """How a recording relates to the scene (mm·N): where its x origin sits and its force sensor's tare.

    Attributes:
      contact_mm: the recorded needle displacement at which the tip meets the tissue surface;
        None: the scene's gap (the recording's x = 0 is the scene's start).
      force_bias_N: tare of the force sensor: added to every simulated force reading.
    """

    contact_mm: float = None
    force_bias_N: float = 0.0

    def __post_init__(self):
        for name in ("contact_mm", "force_bias_N"):
            value = getattr(self, name)
            if value is None and name == "contact_mm":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise InputError(f"{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))


@dataclass(frozen=True)
class Config:
    """A scene's physical defaults, in mm·s·N."""

    tissue: Tissue
    friction: Friction
    drive: Drive
    rig: Rig = Rig()


class Scene:
    """A loaded scene: the MuJoCo model, the indices the rollout needs, and geometry."""

    def __init__(self, path=None):
        self.path = Path(path) if path is not None else bundled_path()
        if not self.path.exists():
            raise InputError(f"scene file not found: {self.path}")
        if not self.path.is_file():  # MuJoCo would block on a FIFO, read /dev/zero without end
            raise InputError(f"scene file {self.path} is {inputs.kind(self.path.stat().st_mode)}, not a regular file")
        try:
            self.model = mujoco.MjModel.from_xml_path(os.fspath(self.path))
        except ValueError as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else "parse error"
            raise InputError(f"cannot load scene {self.path}: {first}") from None
        m = self.model
        J, B, S, SE, A = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_SITE,
                          mujoco.mjtObj.mjOBJ_SENSOR, mujoco.mjtObj.mjOBJ_ACTUATOR)
        joints = {n: _id(m, J, n) for n in _JOINTS}
        for name, j in joints.items():
            want = mujoco.mjtJoint.mjJNT_HINGE if name == "rotation" else mujoco.mjtJoint.mjJNT_SLIDE
            if m.jnt_type[j] != want:
                raise InputError(f"scene joint {name!r} must be a {want.name[6:].lower()} joint")
        self.joint = joints
        self.qpos = {n: int(m.jnt_qposadr[j]) for n, j in joints.items()}
        self.dof = {n: int(m.jnt_dofadr[j]) for n, j in joints.items()}
        self.body = {n: _id(m, B, n) for n in _BODIES}
        self.site = {n: _id(m, S, n) for n in _SITES}
        self.sensor = {n: int(m.sensor_adr[_id(m, SE, n)]) for n in _SENSORS}
        self.actuator = {n: _id(m, A, n) for n in _ACTUATORS}
        if m.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
            raise InputError("scene must use the Euler integrator (its damping is implicit)")

        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        self.tip0 = float(data.site_xpos[self.site["tip"], 0])
        self.surface0 = float(data.site_xpos[self.site["surface"], 0])
        self.target0 = float(data.site_xpos[self.site["target"], 0])
        if self.tip0 >= self.surface0:
            raise InputError("scene's needle tip must start outside the tissue (tip x < surface x)")
        geom = int(np.flatnonzero(m.geom_bodyid == self.body["outer_needle"])[0])
        self.needle_radius = float(m.geom_size[geom, 0])
        self.feed_range = tuple(float(v) for v in m.jnt_range[joints["feed"]])
        self.dt = float(m.opt.timestep)
        self._mass = self._feed_mass(data)

    def _feed_mass(self, data):
        """Effective mass on the feed and inertia on the rotation joints (joint-space inertia)."""
        full = np.zeros((self.model.nv, self.model.nv))
        try:
            mujoco.mj_fullM(self.model, data, full)  # MuJoCo >= 4
        except TypeError:
            mujoco.mj_fullM(self.model, full, data.qM)
        return {n: float(full[self.dof[n], self.dof[n]]) for n in ("feed", "rotation")}

    @property
    def step_addresses(self) -> tuple:
        """(fq, fv, rq, rv, tq, tv, needle, tissue): the feed's, rotation's and tissue's qpos and dof
        addresses and the needle's and tissue's body ids, what every engine's step reads and writes."""
        q, v = self.qpos, self.dof
        return (q["feed"], v["feed"], q["rotation"], v["rotation"], q["tissue"], v["tissue"],
                self.body["outer_needle"], self.body["tissue"])

    @property
    def gap_mm(self) -> float:
        """Initial distance from the needle tip to the tissue surface."""
        return units.m_to_mm(self.surface0 - self.tip0)

    @property
    def target_depth_mm(self) -> float:
        """Depth of the target site below the tissue surface."""
        return units.m_to_mm(self.target0 - self.surface0)

    @property
    def feed_range_mm(self) -> tuple:
        """The feed joint's limit switch range (low, high)."""
        return tuple(units.m_to_mm(v) for v in self.feed_range)

    def default_config(self) -> Config:
        """The scene's tissue (Kelvin joint and <custom> numerics), default friction and drive."""
        m = self.model

        def numeric(name, default):
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, name)
            return float(m.numeric_data[m.numeric_adr[i]]) if i >= 0 else default

        def per_mm(name, default):
            """A numeric per m (N/m, ...) in its per-mm unit; ``default`` is per mm."""
            return units.per_m_to_per_mm(numeric(name, units.per_mm_to_per_m(default)))

        def per_mm2(name, default):
            """A numeric per m² in its per-mm² unit; ``default`` is per mm²."""
            return units.per_m2_to_per_mm2(numeric(name, units.per_mm2_to_per_m2(default)))

        j, dof = self.joint["tissue"], self.dof["tissue"]
        t, f = Tissue(), Friction()
        tissue = Tissue(
            k_N_per_mm=units.per_m_to_per_mm(float(m.jnt_stiffness[j])),
            c_Ns_per_mm=units.per_m_to_per_mm(float(m.dof_damping[dof])),
            puncture_force_N=numeric("puncture_force", t.puncture_force_N),
            cutting_force_N=numeric("cutting_force", t.cutting_force_N),
            tip_stiffness_N_per_mm=per_mm("tip_stiffness", t.tip_stiffness_N_per_mm),
        )
        fric = replace(
            f,
            coulomb_N_per_mm=per_mm("friction_coulomb", f.coulomb_N_per_mm),
            static_N_per_mm=per_mm("friction_static", f.static_N_per_mm),
            stribeck_mm_s=units.m_to_mm(numeric("stribeck_velocity", units.mm_to_m(f.stribeck_mm_s))),
            bristle_stiffness_N_per_mm2=per_mm2("bristle_stiffness", f.bristle_stiffness_N_per_mm2),
            bristle_damping_Ns_per_mm2=per_mm2("bristle_damping", f.bristle_damping_Ns_per_mm2),
            viscous_Ns_per_mm2=per_mm2("viscous_friction", f.viscous_Ns_per_mm2),
        )
        return Config(tissue, fric, Drive(), Rig())

    def with_timestep(self, dt: float) -> "Scene":
        """This scene stepped every ``dt`` s instead of its file's timestep: a slow recording's fit needs fewer
        steps for the same travel per step (:func:`axial_jax.identification.detected.timestep_s`); at its own
        timestep, this scene itself."""
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0 < dt < math.inf:
            raise InputError(f"the timestep must be a positive number of seconds, got {dt!r}")
        if dt == self.dt:
            return self
        scene = copy.copy(self)
        scene.model = copy.deepcopy(self.model)
        scene.model.opt.timestep = scene.dt = float(dt)
        return scene

    def contact_mm(self, rig: Rig) -> float:
        """The recorded x at which the tip meets the surface: the rig's, or the scene's gap."""
        return self.gap_mm if rig.contact_mm is None else rig.contact_mm

    def tuned_model(self, drive: Drive) -> mujoco.MjModel:
        """A copy of the model whose feed and rotation servos realise the drive's lags."""
        m = mujoco.MjModel.from_xml_path(os.fspath(self.path))
        m.opt.timestep = self.dt
        for name, hz, zeta in (("feed", drive.natural_frequency_hz, drive.damping_ratio),
                               ("rotation", drive.rotation_bandwidth_hz, drive.damping_ratio)):
            a, wn = self.actuator[f"{name}_motor"], 2 * pi * hz
            kp, kv = self._mass[name] * wn**2, 2 * zeta * wn * self._mass[name]
            m.actuator_gainprm[a, 0] = kp
            m.actuator_biasprm[a, :3] = (0.0, -kp, -kv)
        return m
