"""Puncture rollouts on native MuJoCo (C, CPU threads): the MJX engine's twin without a GPU.

The same scene, interaction and drive as :class:`axial_jax.engines.rollout.MjxEngine`, step
for step: the batch's simulations are ``mujoco.batch.Batch`` rows stepped by
``mj_step`` on all CPU threads, and the in-loop needle-tissue interaction, PID and
objective are computed with NumPy over all simulations at once (float64). Per step:
set the prescribed motion or the servo command, advance the interaction from the
state, write ``xfrc_applied``, ``ctrl`` and the tissue's damping (Kelvin ``c`` plus the
viscous coupling), then ``mj_step`` (``mj_forward`` with the sensors, then the Euler
step with implicit damping); the sensors are those of ``mj_forward`` at the step's
state, as in the MJX rollout.

Prescribed mode. MJX overwrites the prescribed dofs' qacc before its sensor stage;
C ``mj_forward`` reads the sensors at the natural qacc. The axial hub force is
linear in qacc and, the needle being axisymmetric about the feed axis, its slope
on each dof is a constant of the scene: it is measured once with MuJoCo's own
``mj_rnePostConstraint`` + ``mj_sensorAcc`` and the reading is corrected by
``slope · (qacc_prescribed − qacc)``, which is what those two calls would give
with the overwritten qacc (the Euler step recomputes qacc from the forces, so
the integration is unaffected, in both engines).

A simulation whose MuJoCo warnings rise (a diverged state that MuJoCo resets)
gets fitness +inf, as a NaN rollout does in MJX.
"""

import os

import jax
import mujoco
import numpy as np
from mujoco import batch as mj_batch

from axial_jax.data.signals import Measurement, Trace, step_inputs, trace_from_si
from axial_jax.errors import InputError
from axial_jax.model import drive as drive_lib
from axial_jax.model import fitness as fitness_lib
from axial_jax.model import interaction
from axial_jax.model.drive import Drive
from axial_jax.model.finite import sanitize
from axial_jax.model.scene import Scene


def _axial_force_slopes(model, scene):
    """d(axial hub force)/d(qacc) of the feed and rotation dofs, by MuJoCo's sensor stage."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    adr, slopes = scene.sensor["hub_force"], []
    base = float(data.sensordata[adr])
    for dof in (scene.dof["feed"], scene.dof["rotation"]):
        data.qacc[dof] += 1.0
        mujoco.mj_rnePostConstraint(model, data)
        mujoco.mj_sensorAcc(model, data)
        slopes.append(float(data.sensordata[adr]) - base)
        data.qacc[dof] -= 1.0
    return tuple(slopes)


class NativeEngine:
    """Rollouts on native MuJoCo, ``nthread`` CPU threads (0: all), NumPy interaction in the loop."""

    name = "native"

    def __init__(self, scene: Scene, drive: Drive = Drive(), nthread: int = 0):
        if not isinstance(nthread, int) or isinstance(nthread, bool) or nthread < 0:
            raise InputError(f"nthread must be a non-negative integer, got {nthread!r}")
        self.scene = scene
        self.drive = drive
        self.model = scene.tuned_model(drive)
        self.nthread = nthread or os.cpu_count() or 1
        self._slopes = _axial_force_slopes(self.model, scene)
        self._batches = {}
        self._controllers = {}

    def _batch(self, n):
        """A batch of n simulations reset to the model's initial state (kept per size)."""
        if n not in self._batches:
            self._batches[n] = mj_batch.Batch(self.model, n, self.nthread)
        b = self._batches[n]
        b.reset()
        return b

    def _controller(self, controller):
        """The controller's command, vmapped over the batch and jitted (it is written in JAX)."""
        if controller not in self._controllers:
            self._controllers[controller] = jax.jit(jax.vmap(controller.command))
        return self._controllers[controller]

    def run(self, params, signals, objective, prescribed, record, controller=None, controller_state=None):
        """Rollouts of a batch; returns the objective (B,) and, if record, the per-step outputs.

        ``controller_state``, if given, is the controller's initial state per rollout
        (leaves with a leading batch axis), as in :meth:`MjxEngine.batch`.
        """
        s, dt = self.scene, self.scene.dt
        fq, fv, rq, rv, tq, tv, needle, tissue = s.step_addresses
        feed_act, rot_act = s.actuator["feed_motor"], s.actuator["rotation_motor"]
        lo, hi = s.feed_range
        sens = s.sensor

        n, p, xs = _batch_inputs(params, signals, dt)

        b = self._batch(n)
        qpos, qvel, ctrl, xfrc = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl"), b.bind("xfrc_applied")
        sensordata, qacc = b.bind("sensordata"), b.bind("qacc")
        b.expand("jnt_stiffness")[:, s.joint["tissue"]] = p.k
        damping = b.expand("dof_damping")
        warnings0 = b.warning.copy()

        ist, pid, meas, cst = _initial(n, controller, controller_state)
        command = self._controller(controller) if controller is not None else None
        j = np.zeros(n)
        outs = []
        for i in range(xs[0].shape[-1]):
            t, x_prev, x, x_next, th_prev, th, th_next, f_ref, e_ref, weight = (a[:, i] for a in xs)
            if prescribed:
                x_prev, x, x_next = (v + p.contact_shift for v in (x_prev, x, x_next))
                qpos[:, fq], qpos[:, rq] = x, th
                qvel[:, fv], qvel[:, rv] = (x - x_prev) / dt, (th - th_prev) / dt
                target = x
            else:
                if controller is not None:
                    cst, x = command(cst, t, x, meas)
                    x = np.asarray(x, np.float64)
                pid = drive_lib.pid_step(self.drive, pid, x - qpos[:, fq])
                target = drive_lib.motor_target(self.drive, np.clip(x + pid.u, lo, hi), p.lead_error, np)
            depth = s.tip0 + qpos[:, fq] - s.surface0 - qpos[:, tq]
            ist, frc = interaction.step(p, ist, depth, qvel[:, fv] - qvel[:, tv], qvel[:, rv],
                                        s.needle_radius, dt, np)
            xfrc[:, needle, 0], xfrc[:, needle, 3] = frc.axial, frc.torque
            xfrc[:, tissue, 0] = interaction.tissue_force(frc, qvel[:, tv])
            ctrl[:, feed_act], ctrl[:, rot_act] = target, th
            damping[:, tv] = p.c + frc.damping
            theta = qpos[:, rq].copy()
            b.step()
            force = sensordata[:, sens["hub_force"]] + p.force_bias
            if prescribed:
                force += self._slopes[0] * ((x_next - 2 * x + x_prev) / dt**2 - qacc[:, fv])
                force += self._slopes[1] * ((th_next - 2 * th + th_prev) / dt**2 - qacc[:, rv])
            meas = Measurement(sensordata[:, sens["displacement"]].copy(), force,
                               sensordata[:, sens["deformation"]].copy())
            j += fitness_lib.increment(objective, t, meas.force - f_ref, meas.deformation - e_ref, weight, np)
            if record:
                outs.append((meas.x, meas.force, meas.deformation, sensordata[:, sens["target"]] - s.target0,
                             theta, ist.ruptured, frc.inserted, cst))
        j = np.where(np.any(b.warning != warnings0, axis=(1, 2)), np.inf, sanitize(j, np))
        return j, outs

    def fitness(self, params, signals, objective, prescribed=True):
        """The objective of each rollout of the batch, (B,)."""
        j, _ = self.run(params, signals, objective, prescribed, record=False)
        return j

    def traces(self, params, signals, prescribed=False, controller=None, controller_state=None) -> Trace:
        """Per-step sensor outputs of each rollout of the batch (optionally per-rollout controller states)."""
        _, outs = self.run(params, signals, fitness_lib.Objective(), prescribed, True, controller,
                           controller_state)
        *arrays, cst = zip(*outs)
        if controller is not None:
            cst = jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(v) for v in a], axis=1), *cst)
        else:
            cst = None
        return trace_from_si(signals.t, [np.stack(a, axis=1) for a in arrays], cst)


def _batch_inputs(params, signals, dt):
    """(batch size, float64 parameters per rollout, per-step inputs (n, T) each) of a host batch: the
    parameters and the signals broadcast against each other."""
    arrays = step_inputs(signals, dt)
    shape = np.broadcast_shapes(*(np.shape(a) for a in arrays))
    n = max(interaction.batch_size(params), shape[0] if len(shape) == 2 else 1)
    xs = [np.broadcast_to(np.asarray(a, np.float64), (n, shape[-1])) for a in arrays]
    p = interaction.broadcast(interaction.Params(*(np.asarray(v, np.float64) for v in params)), n, np)
    return n, interaction.Params(*(v.copy() for v in p)), xs


def _initial(n, controller, controller_state):
    """The interaction, PID, sensor and controller states of ``n`` rollouts before the first step (the
    controller's: ``controller_state``, else its own initial state for every rollout; None without one)."""
    zero = np.zeros(n)
    ist = interaction.State(np.zeros(n, bool), zero, np.zeros((n, 2)), zero, np.zeros(n, np.int32), zero, zero)
    cst = None
    if controller is not None:
        cst = controller_state if controller_state is not None else jax.tree_util.tree_map(
            lambda a: np.broadcast_to(a, (n, *np.shape(a))), controller.init(np.float32))
    return ist, drive_lib.PID(zero, zero, zero), Measurement(zero, zero, zero), cst
