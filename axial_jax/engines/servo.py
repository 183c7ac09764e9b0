"""An exact reduced engine for servo rollouts of a linear needle chain (the bundled scene's).

A servo rollout (:meth:`axial_jax.engines.rollout.MjxEngine._step`, not prescribed) drives the
needle's joints (feed, rotation, inner) by their position actuators under the interaction's axial
force and torque. Where that chain has constant inertia and no bias forces, and its actuators,
springs and dampers are affine (no activation, no control or force limits, no coupling to the
tissue), MJX's step on those dofs is, with z = (q − q0, v, u, axial, torque, 1),

    f = P·z                                  qfrc_smooth: passive, actuator and applied forces
    a_s = M⁻¹·f                              the sensors' qacc (the lean step's)
    a = (M + dt·D)⁻¹·f                       Euler's implicit damping
    v ← v + a·dt,  q ← q + dt·v              semi-implicit Euler

where u are the actuators' controls (the feed: the stepper's target from the drive's PID, the
rotation: the planned angle). The tissue joint, decoupled in M, is the reduced engine's
(:mod:`axial_jax.engines.reduced`), as are the hub-force and sensor models. P is measured once by
MuJoCo's mj_forward at unit inputs and checked at random states; M⁻¹ and (M + dt·D)⁻¹ are
:class:`~axial_jax.engines.rollout.ConstantSolves`'. The interaction, the PID, the stepper and the
controller are MJX's code. Float32 rounding differs from MJX's (another order of the same sums).
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from axial_jax.data.signals import Measurement
from axial_jax.engines import sharding
from axial_jax.engines.reduced import ReducedEngine
from axial_jax.engines.rollout import ConstantSolves, Joints, _matvec, interact
from axial_jax.errors import InputError
from axial_jax.model import drive as drive_lib
from axial_jax.model import fitness as fitness_lib
from axial_jax.model import interaction
from axial_jax.model.drive import Drive
from axial_jax.model.finite import sanitize
from axial_jax.model.scene import Scene

PROBES = 16
"""Random states at which the measured affine step is checked against MuJoCo's."""


def _smooth_force(model, scene, z, fixed):
    """MuJoCo's qfrc_smooth on the needle's dofs at z = (q − q0, v, u, axial, torque) (tissue at rest)."""
    data = mujoco.MjData(model)
    nu = model.nu
    data.qpos[:] = model.qpos0
    data.qpos[fixed] += z[:len(fixed)]
    data.qvel[fixed] = z[len(fixed):2 * len(fixed)]
    data.ctrl[:] = z[2 * len(fixed):2 * len(fixed) + nu]
    needle = scene.body["outer_needle"]
    data.xfrc_applied[needle, 0], data.xfrc_applied[needle, 3] = z[-2:]
    mujoco.mj_forward(model, data)
    return np.array(data.qfrc_smooth[fixed])


def _affine_step(model, scene, fixed):
    """P (len(fixed), 2·len(fixed) + nu + 3): qfrc_smooth of the needle's dofs, affine in z (and 1)."""
    width = 2 * len(fixed) + model.nu + 2
    base = _smooth_force(model, scene, np.zeros(width), fixed)
    columns = [_smooth_force(model, scene, np.eye(width)[i], fixed) - base for i in range(width)]
    return np.column_stack(columns + [base])


def _premises(model, scene, fixed, affine):
    """Why the affine step would not be MJX's for this scene (None when it is)."""
    for sensor, joint in (("displacement", "feed"), ("deformation", "tissue")):
        if model.sensor(sensor).type[0] != mujoco.mjtSensor.mjSENS_JOINTPOS or \
                model.sensor(sensor).objid[0] != model.joint(joint).id:
            return f"sensor {sensor} is not the {joint} joint's position"
    rng = np.random.default_rng(0)
    width = affine.shape[1] - 1
    scale = np.concatenate([np.full(2 * len(fixed), 0.1), np.full(model.nu, 0.2), (50.0, 0.05)])
    data = mujoco.MjData(model)
    for _ in range(PROBES):
        z = scale * rng.uniform(-1, 1, width)
        want = _smooth_force(model, scene, z, fixed)
        # the tissue's own state must not reach the needle's forces
        data.qpos[:] = model.qpos0
        data.qpos[scene.qpos["tissue"]] += rng.uniform(-0.05, 0.05)
        data.qvel[scene.dof["tissue"]] = rng.normal()
        mujoco.mj_forward(model, data)
        tissue = np.array(data.qfrc_smooth[fixed])
        got = affine @ np.append(z, 1.0)
        tol = 1e-9 * max(np.abs(want).max(), 1.0)
        if np.abs(got - want).max() > tol or np.abs(tissue - affine[:, -1]).max() > tol:
            return "the needle's forces are not affine in its state, controls and loads, or depend on the tissue"
    return None


class ServoEngine(ReducedEngine):
    """Servo and prescribed-motion rollouts in a fused JAX scan, the needle chain by constant matrices:
    MJX's step to float32 rounding where the scene's chain is linear (refused elsewhere)."""

    name = "servo"

    def __init__(self, scene: Scene, drive: Drive = Drive(), devices=None, unroll: int = 1):
        """``unroll``: as :class:`~axial_jax.engines.rollout.Batched`, but 1 by default everywhere: unrolled 16 steps,
        the compensate job's depth punctures (chunks of 50-80 mm servo rollouts) failed on an H200 with an illegal
        memory access inside the compiled program (benchmarks/RESULTS.md), where the reduced engine's swarms run
        unrolled."""
        try:
            super().__init__(scene, drive, devices, unroll)
        except InputError as e:
            raise InputError(str(e).replace("the reduced engine", "the servo engine", 1)) from None
        model = scene.tuned_model(drive)
        tissue = scene.dof["tissue"]
        self._fixed = np.array([i for i in range(model.nv) if i != tissue])
        try:  # its premises make every joint a slide or hinge: qpos and dof indices agree
            solves = ConstantSolves(model, (tissue,), self.dtype)
        except InputError as e:
            raise InputError(f"the servo engine is not exact for this scene: {e}") from None
        affine = _affine_step(model, scene, self._fixed)
        why = _premises(model, scene, self._fixed, affine)
        if why:
            raise InputError(f"the servo engine is not exact for this scene: {why}")
        self._affine = affine.astype(self.dtype)
        block = np.ix_(self._fixed, self._fixed)
        self._inverse = solves.inverse[block]
        self._implicit = solves.implicit[block]
        self._qpos0 = model.qpos0[self._fixed].astype(self.dtype)
        at = {i: k for k, i in enumerate(self._fixed)}
        self._feed, self._rot = at[scene.dof["feed"]], at[scene.dof["rotation"]]
        self._ctrl = np.zeros(model.nu, self.dtype)

    def check_mode(self, prescribed):
        """Both modes run."""

    def _servo_rollout(self, p, xs, objective, record, controller, cst):
        """One servo puncture; returns the accumulated objective and (if record) per-step outputs as MJX's."""
        s, dt, d = self.scene, self.scene.dt, self.drive
        base, (s_feed, s_rot, s_axial, s_torque) = self._hub
        lo, hi = s.feed_range
        feed, rot = self._feed, self._rot
        feed_motor, rotation_motor = s.actuator["feed_motor"], s.actuator["rotation_motor"]

        def step(carry, inp):
            q, v, ist, qt, vt, pid, cst, meas, j = carry
            t, _, x, _, _, th, _, f_ref, e_ref, weight = inp
            if controller is not None:
                cst, x = controller.command(cst, t, x, meas)
            pid = drive_lib.pid_step(d, pid, x - q[feed])
            target = drive_lib.motor_target(d, jnp.clip(x + pid.u, lo, hi), p.lead_error)
            ist, frc, tissue_force = interact(s, p, ist, Joints(q[feed], v[feed], v[rot], qt, vt))
            u = jnp.asarray(self._ctrl).at[feed_motor].set(target).at[rotation_motor].set(th)
            z = jnp.concatenate([q - self._qpos0, v, u, jnp.stack([frc.axial, frc.torque]).astype(self.dtype),
                                 jnp.ones(1, self.dtype)])
            f = _matvec(self._affine, z)
            a_sensor = _matvec(self._inverse, f)
            force = (base + s_feed * a_sensor[feed] + s_rot * a_sensor[rot] + s_axial * frc.axial
                     + s_torque * frc.torque)
            meas = Measurement(q[feed], force + p.force_bias, qt)
            j = j + fitness_lib.increment(objective, t, meas.force - f_ref, meas.deformation - e_ref, weight)
            out = None
            if record:
                out = (meas.x, meas.force, meas.deformation, (s.target0 + qt) - s.target0, q[rot], ist.ruptured,
                       frc.inserted, cst)
            damping = p.c + frc.damping
            at = (-p.k * (qt - self._spring) - damping * vt + tissue_force) / (self._mass + dt * damping)
            v = v + _matvec(self._implicit, f) * dt
            vt = vt + at * dt
            return (q + dt * v, v, ist, qt + vt * dt, vt, pid, cst, meas, j), out

        zero = jnp.zeros((), self.dtype)
        carry = (jnp.asarray(self._qpos0), jnp.zeros(len(self._fixed), self.dtype), interaction.init(self.dtype),
                 zero + self._q0, zero, drive_lib.pid_init(self.dtype), cst, Measurement(zero, zero, zero), zero)
        (*_, j), out = jax.lax.scan(step, carry, xs, unroll=self.unroll)
        return sanitize(j), out

    def batch(self, params, xs, objective, prescribed, record, controller=None, controller_state=None):
        """Rollouts of a batch of params (leaves (B,)) over scan inputs xs; traceable; as
        :meth:`axial_jax.engines.rollout.MjxEngine.batch`."""
        if prescribed:
            return super().batch(params, xs, objective, prescribed, record, controller, controller_state)
        params = interaction.Params(*(jnp.asarray(v, self.dtype) for v in params))
        axes = (0, 0 if xs[0].ndim == 2 else None, None if controller_state is None else 0)
        if controller_state is None:
            zero = jnp.zeros((), self.dtype)
            controller_state = controller.init(self.dtype) if controller is not None else zero
        one = lambda p, xs, cst: self._servo_rollout(p, xs, objective, record, controller, cst)
        args = (params, xs, controller_state)
        return sharding.over_batch(self.mesh, jax.vmap(one, in_axes=axes), args, axes, params.k.shape[0])
