"""An exact reduced engine for prescribed-motion rollouts: only the tissue joint is integrated.

In a prescribed rollout (:meth:`axial_jax.engines.rollout.MjxEngine._rollout`) the feed and
rotation joints take qpos and qvel from the recording each step and their qacc is
overwritten before the sensor stage, so the only dynamics left is the tissue's
slide joint, alone in its body tree. With the tissue at (q, v), the interaction's
force (axial, torque) on the needle and f_t on the tissue, and its viscous coupling
l·σ2, MJX's step reduces to

    D = c + l·σ2                                           Kelvin damper + coupling, implicit
    a = (−k·(q − q_spring) − D·v + f_t) / (M + dt·D)       qfrc_passive + xfrc, Euler damping
    v ← v + a·dt,  q ← q + v·dt                            semi-implicit Euler

and the sensors, read at the step's state before that update, to

    hub force   = F0 + s_f·a_feed + s_r·a_rot + s_a·axial + s_t·torque   (+ the tare)
    deformation = q,   target = (x_target0 + q) − x_target0

with a_feed, a_rot the prescribed (central-difference) accelerations. The hub force
is the needle body's cfrc_int in its site frame: linear in those four, the needle
being axisymmetric about the feed axis. M (the tissue's joint-space inertia) and
the force model (F0, s_f, s_r, s_a, s_t) are constants of the scene, measured once
with MuJoCo's own mj_fullM, mj_rnePostConstraint and mj_sensorAcc. The interaction
is the MJX engine's code (:func:`axial_jax.engines.rollout.interact`).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from axial_jax.data.signals import Measurement
from axial_jax.engines import sharding
from axial_jax.engines.rollout import Batched, Joints, constant_inertia, interact
from axial_jax.errors import InputError
from axial_jax.model import fitness as fitness_lib
from axial_jax.model import interaction
from axial_jax.model.drive import Drive
from axial_jax.model.finite import sanitize
from axial_jax.model.scene import Scene


def _hub_force_model(model, scene):
    """(F0, slopes) of the axial hub force in the feed and rotation qacc and the needle's axial force
    and torque, by MuJoCo's sensor stage at the initial state."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    adr, needle = scene.sensor["hub_force"], scene.body["outer_needle"]

    def reading():
        mujoco.mj_rnePostConstraint(model, data)
        mujoco.mj_sensorAcc(model, data)
        return float(data.sensordata[adr])

    data.qacc[:] = 0.0
    base, slopes = reading(), []
    for array, index in ((data.qacc, scene.dof["feed"]), (data.qacc, scene.dof["rotation"]),
                         (data.xfrc_applied, (needle, 0)), (data.xfrc_applied, (needle, 3))):
        array[index] = 1.0
        slopes.append(reading() - base)
        array[index] = 0.0
    return base, tuple(slopes)


def _tissue_inertia(model, scene):
    """The tissue joint's joint-space inertia (mass + armature); it must be alone in its body tree."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    row = full[scene.dof["tissue"]]
    if np.count_nonzero(row) != 1:
        raise InputError("the reduced engine needs the tissue joint alone in its body tree")
    return float(row[scene.dof["tissue"]])


def _premises(model, scene):
    """Why the reduced step would not be MJX's for this scene (None when it is): the step above
    assumes Euler with implicit damping, no constraints, the tissue joint a slide along world x
    driven by no actuator, and a hub force linear in the four inputs its model is measured at."""
    flags, bits = int(model.opt.disableflags), mujoco.mjtDisableBit
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    joint = int(model.dof_jntid[scene.dof["tissue"]])
    axis = data.xaxis[joint]
    acted = [int(model.actuator_trnid[i, 0]) for i in range(model.nu)
             if model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT]
    for failed, why in (
            (model.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER,
             f"the integrator is {mujoco.mjtIntegrator(model.opt.integrator).name}, not Euler"),
            (flags & int(bits.mjDSBL_EULERDAMP), "Euler's implicit damping is disabled"),
            (not flags & int(bits.mjDSBL_CONSTRAINT), "constraints are enabled"),
            (model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_SLIDE, "the tissue joint is not a slide"),
            (not np.allclose(axis, (1.0, 0.0, 0.0), atol=1e-12), "the tissue axis is not world x"),
            (joint in acted, "an actuator drives the tissue joint")):
        if failed:
            return why
    return None


def _linear(model, scene, hub) -> bool:
    """Whether the hub force at twice each unit input is the measured model's (it is linear)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    adr, needle = scene.sensor["hub_force"], scene.body["outer_needle"]
    base, slopes = hub
    for (array, index), slope in zip(((data.qacc, scene.dof["feed"]), (data.qacc, scene.dof["rotation"]),
                                      (data.xfrc_applied, (needle, 0)), (data.xfrc_applied, (needle, 3))), slopes):
        data.qacc[:] = 0.0
        array[index] = 2.0
        mujoco.mj_rnePostConstraint(model, data)
        mujoco.mj_sensorAcc(model, data)
        array[index] = 0.0
        if not np.isclose(float(data.sensordata[adr]), base + 2.0 * slope, rtol=1e-9, atol=1e-12):
            return False
    return True


def _prescribed_only(prescribed):
    """Servo runs need the drive's PID and stepper in the loop: MJX's."""
    if not prescribed:
        raise InputError("the reduced engine runs prescribed-motion rollouts only; use the mjx engine")


class ReducedEngine(Batched):
    """Prescribed-motion rollouts of the tissue joint alone in a fused JAX scan, exact to MJX's step."""

    name = "reduced"

    def __init__(self, scene: Scene, drive: Drive = Drive(), devices=None, unroll: int = None):
        """``unroll``: as :class:`~axial_jax.engines.rollout.Batched`."""
        super().__init__(scene, drive, devices, unroll=unroll)
        model = scene.tuned_model(drive)
        why = _premises(model, scene)
        if why is None and not constant_inertia(model):
            why = "the scene's inertia changes with its configuration"
        if why:
            raise InputError(f"the reduced engine is not exact for this scene: {why}")
        self.dtype = jax.dtypes.canonicalize_dtype(np.float64)
        self._mass = _tissue_inertia(model, scene)
        self._hub = _hub_force_model(model, scene)
        if not _linear(model, scene, self._hub):
            raise InputError("the reduced engine is not exact for this scene: its hub force is not linear in "
                             "the needle's accelerations and forces")
        self._q0 = float(model.qpos0[scene.qpos["tissue"]])
        self._spring = float(model.qpos_spring[scene.qpos["tissue"]])

    def _rollout(self, p, xs, objective, record, cst):
        """One puncture; returns the accumulated objective and (if record) per-step outputs as MJX's."""
        s, dt = self.scene, self.scene.dt
        base, (s_feed, s_rot, s_axial, s_torque) = self._hub

        def step(carry, inp):
            ist, q, v, j = carry
            t, x_prev, x, x_next, th_prev, th, th_next, f_ref, e_ref, weight = inp
            x_prev, x, x_next = (u + p.contact_shift for u in (x_prev, x, x_next))
            ist, frc, tissue_force = interact(s, p, ist, Joints(x, (x - x_prev) / dt, (th - th_prev) / dt, q, v))
            damping = p.c + frc.damping
            a = (-p.k * (q - self._spring) - damping * v + tissue_force) / (self._mass + dt * damping)
            a_feed, a_rot = (x_next - 2 * x + x_prev) / dt**2, (th_next - 2 * th + th_prev) / dt**2
            force = base + s_feed * a_feed + s_rot * a_rot + s_axial * frc.axial + s_torque * frc.torque
            meas = Measurement(x, force + p.force_bias, q)
            j = j + fitness_lib.increment(objective, t, meas.force - f_ref, meas.deformation - e_ref, weight)
            out = None
            if record:
                out = (meas.x, meas.force, meas.deformation, (s.target0 + q) - s.target0, th, ist.ruptured,
                       frc.inserted, cst)
            v = v + a * dt
            return (ist, q + v * dt, v, j), out

        zero = jnp.zeros((), self.dtype)
        carry = (interaction.init(self.dtype), zero + self._q0, zero, zero)
        (*_, j), out = jax.lax.scan(step, carry, xs, unroll=self.unroll)
        return sanitize(j), out

    def batch(self, params, xs, objective, prescribed, record, controller=None, controller_state=None):
        """Rollouts of a batch of params (leaves (B,)) over scan inputs xs; traceable; as
        :meth:`axial_jax.engines.rollout.MjxEngine.batch`, prescribed only (a controller's state is carried)."""
        _prescribed_only(prescribed)
        params = interaction.Params(*(jnp.asarray(v, self.dtype) for v in params))
        axes = (0, 0 if xs[0].ndim == 2 else None, None if controller_state is None else 0)
        if controller_state is None:
            zero = jnp.zeros((), self.dtype)
            controller_state = controller.init(self.dtype) if controller is not None else zero
        one = lambda p, xs, cst: self._rollout(p, xs, objective, record, cst)
        args = (params, xs, controller_state)
        return sharding.over_batch(self.mesh, jax.vmap(one, in_axes=axes), args, axes, params.k.shape[0])

    def check_mode(self, prescribed):
        """Servo runs need the drive's dynamics: MJX's."""
        _prescribed_only(prescribed)
