"""Batched puncture rollouts: MJX steps with the needle-tissue interaction in the loop.

One puncture is a ``lax.scan`` over timesteps. Each step reads the needle's and
tissue's state, advances the interaction (:mod:`axial_jax.model.interaction`), sets the
feed command (PID + stepper, :mod:`axial_jax.model.drive`) or prescribes the recorded
needle motion, applies the interaction forces to the needle and tissue bodies,
runs MuJoCo's forward dynamics with the force sensor, and integrates. A batch of
rollouts is a ``vmap`` over per-rollout :class:`~axial_jax.model.interaction.Params`
and an ``mjx.Model`` whose Kelvin fields (tissue joint stiffness and damping)
carry the batch axis, given by explicit ``in_axes``.

Every engine (:class:`Engine`: this one, :class:`axial_jax.engines.reduced.ReducedEngine`,
:class:`axial_jax.engines.native.NativeEngine`) has :meth:`traces` (full per-step signals,
O(batch × steps) memory, for references and plots) and :meth:`fitness` (the
objective accumulated inside the scan, O(batch) memory); the JAX engines
(:class:`TraceableEngine`) also have a traceable ``batch`` over device ``inputs``,
which the swarm step, the polish and the intervals compile around.
"""

import functools
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from axial_jax.data.signals import Measurement, Signals, Trace, neighbours, step_inputs, trace_from_si
from axial_jax.engines import load_mjx, sharding
from axial_jax.errors import InputError
from axial_jax.model import drive as drive_lib
from axial_jax.model import fitness as fitness_lib
from axial_jax.model import interaction
from axial_jax.model import parameters as params_lib
from axial_jax.model.drive import Drive
from axial_jax.model.finite import sanitize
from axial_jax.model.scene import Scene


class Controller(Protocol):
    """A feed controller in the loop of a servo rollout (e.g. axial compensation).

    Hashable (it is a static argument of the compiled rollout); its state is a
    pytree carried through the scan and recorded per step in ``Trace.controller``.
    """

    def init(self, dtype):
        """The initial state, shared by the batch unless ``traces``/``batch`` get per-rollout states."""

    def command(self, state, t, x_command, measured: Measurement):
        """(new state, feed command in m) from the planned command x0(t) and the sensors."""


@runtime_checkable
class Engine(Protocol):
    """What every rollout engine offers (MJX, reduced, native): whole batches from host arrays.

    ``name`` says which engine; ``scene`` and ``drive`` are what it simulates. ``traces`` returns
    per-step signals (O(batch × steps) memory), ``fitness`` the objective accumulated in the loop
    (O(batch)). An engine that cannot run a mode (the reduced engine: servo runs) raises InputError.
    """

    name: str
    scene: Scene
    drive: Drive

    def traces(self, params: interaction.Params, signals: Signals, prescribed: bool = False,
               controller: Controller = None, controller_state=None) -> Trace: ...

    def fitness(self, params: interaction.Params, signals: Signals, objective: fitness_lib.Objective,
                prescribed: bool = True) -> jnp.ndarray: ...


@runtime_checkable
class TraceableEngine(Engine, Protocol):
    """An engine whose batch is a JAX function (MJX, reduced): it can run inside ``jit``, ``vmap``
    and ``jvp``, so the swarm step, the gradient polish and the intervals compile around it.

    ``inputs`` puts signals on the device as scan inputs; ``batch`` runs a batch of params over
    them (traceable), returning the objective and, if ``record``, the per-step outputs
    ``(x, force, deformation, target, theta, ruptured, inserted, controller_state)``; ``mesh`` is
    the device mesh the batch is laid out over. Such an engine is hashable (the programs compiled
    around it take it as a static argument), and ``type(engine)(engine.scene, engine.drive,
    devices=...)`` is the same engine over other devices (the polish keeps each row on one).
    """

    mesh: object

    def inputs(self, signals: Signals) -> tuple: ...

    def batch(self, params, xs, objective, prescribed, record, controller=None, controller_state=None): ...


@dataclass(frozen=True)
class CandidateFitness:
    """(N, S) unit-cube candidates, scan inputs, base params, box -> (N,) fitness on a traceable engine:
    what the swarm and the polish minimise.

    Hashable by (engine, objective, free names, gap), so every identification on one
    engine with the same shapes reuses one compiled step whatever its reference, values or box.
    """

    engine: TraceableEngine
    objective: fitness_lib.Objective
    free: tuple
    gap_mm: float

    def params(self, candidates, base, box):
        return params_lib.apply(self.free, self.gap_mm, base, box.to_physical(candidates))

    def __call__(self, candidates, xs, base, box):
        j, _ = self.engine.batch(self.params(candidates, base, box), xs, self.objective, prescribed=True,
                                 record=False)
        return j


class Joints(NamedTuple):
    """The feed, rotation and tissue joints' state an interaction step reads (m, m/s, rad/s)."""

    feed: jnp.ndarray
    feed_velocity: jnp.ndarray
    omega: jnp.ndarray
    tissue: jnp.ndarray
    tissue_velocity: jnp.ndarray


def interact(scene: Scene, p: interaction.Params, state: interaction.State, joints: Joints):
    """One interaction step from the joints' state, shared by the JAX engines: (new state,
    :class:`~axial_jax.model.interaction.Force` on the needle, force on the tissue)."""
    depth = scene.tip0 + joints.feed - scene.surface0 - joints.tissue
    state, frc = interaction.step(p, state, depth, joints.feed_velocity - joints.tissue_velocity, joints.omega,
                                  scene.needle_radius, scene.dt)
    return state, frc, interaction.tissue_force(frc, joints.tissue_velocity)


def full_inertia(model, data) -> np.ndarray:
    """The joint-space inertia M (nv, nv) of ``data``'s configuration, as ``mj_fullM`` expands it."""
    inertia = np.zeros((model.nv, model.nv))
    try:
        mujoco.mj_fullM(model, data, inertia)  # MuJoCo >= 4
    except TypeError:
        mujoco.mj_fullM(model, inertia, data.qM)
    return inertia


def constant_inertia(model, samples: int = 8, seed: int = 0) -> bool:
    """Whether the model's joint-space inertia is the same in every configuration and its bias forces
    vanish (a contact-free chain of slides and hinges about axes through the bodies'
    centres of mass, as the bundled scene): then the step need not recompute them."""
    d = mujoco.MjData(model)
    rng = np.random.default_rng(seed)

    def state():
        mujoco.mj_forward(model, d)
        return full_inertia(model, d), np.abs(d.qfrc_bias).max(initial=0.0)

    inertia0, _ = state()
    scale = max(float(np.abs(inertia0).max()), 1e-300)
    for _ in range(samples):
        d.qpos[:] = model.qpos0 + rng.uniform(-0.1, 0.1, model.nq)
        d.qvel[:] = rng.normal(size=model.nv)
        inertia, bias = state()
        if np.abs(inertia - inertia0).max() > 1e-12 * scale or bias > 1e-12:
            return False
    return True


def _matvec(a: np.ndarray, x):
    """``a @ x`` for a small constant matrix, as products and a sum, which XLA fuses with their
    neighbours (a dot can be a kernel, on a GPU a library call, of its own)."""
    return jnp.sum(a * x[..., None, :], axis=-1)


class ConstantSolves:
    """The lean step's two solves with the joint-space inertia M0 as constant inverses, where MJX
    factorises a matrix each step (a batched dense Cholesky: library calls, costly on a GPU).

    :meth:`acceleration` is ``mjx.fwd_acceleration`` with qacc_smooth = M0⁻¹ · qfrc_smooth;
    :meth:`euler` is ``mjx.euler``, whose implicit damping solves (M0 + dt·diag(damping)) qacc =
    qfrc_smooth + qfrc_constraint. Only the damping of the ``varying`` dofs may change (per rollout,
    per step); each must be decoupled in M0 (zero off-diagonal row and column), so that solve is a
    constant inverse over the other dofs and a division for each varying one. Both equal MJX's up
    to float rounding. The premises are checked here (:class:`InputError` names the first that
    fails); that M0 is constant (:func:`constant_inertia`) is the caller's.
    """

    def __init__(self, model, varying, dtype):
        """``model``: the host MjModel; ``varying``: the dofs whose damping the rollout changes;
        ``dtype``: the float type of the step."""
        flags, bits = int(model.opt.disableflags), mujoco.mjtDisableBit
        slide_hinge = (int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        inertia = full_inertia(model, data)
        varying = tuple(int(i) for i in varying)
        off = inertia - np.diag(np.diag(inertia))
        for failed, why in (
                (model.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER, "the integrator is not Euler"),
                (flags & int(bits.mjDSBL_EULERDAMP), "Euler's implicit damping is disabled"),
                (not flags & int(bits.mjDSBL_CONSTRAINT), "constraints are enabled"),
                (model.na, "actuators have activation states"),
                (any(int(t) not in slide_hinge for t in model.jnt_type), "a joint is not a slide or hinge"),
                (np.any(off[varying, :]) or np.any(off[:, varying]),
                 "a dof whose damping varies is coupled to another in the inertia")):
            if failed:
                raise InputError(f"constant-inverse solves: {why}")
        dt, fixed = model.opt.timestep, [i for i in range(model.nv) if i not in varying]
        implicit = np.zeros_like(inertia)
        block = np.ix_(fixed, fixed)
        implicit[block] = np.linalg.inv((inertia + dt * np.diag(model.dof_damping))[block])
        self.varying = np.asarray(varying, dtype=int)
        self.inverse = np.linalg.inv(inertia).astype(dtype)
        self.implicit = implicit.astype(dtype)
        self.diagonal = np.diag(inertia)[self.varying].astype(dtype)

    def acceleration(self, m, d):
        """``mjx.fwd_acceleration`` with the solve by M0 as a product with its constant inverse."""
        qfrc_applied = d.qfrc_applied + load_mjx().xfrc_accumulate(m, d)
        qfrc_smooth = d.qfrc_passive - d.qfrc_bias + d.qfrc_actuator + qfrc_applied
        return d.replace(qfrc_smooth=qfrc_smooth, qacc_smooth=_matvec(self.inverse, qfrc_smooth))

    def euler(self, m, d):
        """``mjx.euler`` (implicit damping, then semi-implicit velocity and position updates of slides
        and hinges) with (M0 + dt·diag(damping))⁻¹ as a constant inverse and, for each varying dof,
        a division by its diagonal (M0 + dt·damping)."""
        dt = m.opt.timestep
        qfrc = d.qfrc_smooth + d.qfrc_constraint
        v = self.varying
        qacc = _matvec(self.implicit, qfrc).at[v].set(qfrc[v] / (self.diagonal + dt * m.dof_damping[v]))
        qvel = d.qvel + qacc * dt
        return d.replace(qvel=qvel, qpos=d.qpos + dt * qvel, time=d.time + dt, qacc_warmstart=d.qacc)


def _actuator_velocity(m, d):
    return d.tree_replace({"_impl.actuator_velocity": d._impl.actuator_moment @ d.qvel})


def lean_forward_stages() -> tuple:
    """The stages of :func:`lean_forward` before the acceleration, each under its own name in profiles."""
    mjx = load_mjx()
    return (("kinematics", mjx.kinematics), ("com_pos", mjx.com_pos), ("transmission", mjx.transmission),
            ("sensor_pos", mjx.sensor_pos), ("actuator_velocity", _actuator_velocity), ("com_vel", mjx.com_vel),
            ("passive", mjx.passive), ("fwd_actuation", mjx.fwd_actuation))


def lean_forward(m, d, acceleration=None):
    """``mjx.forward`` less what :func:`constant_inertia` makes constant: the inertia and its factor
    and the (vanishing) bias forces stay as the initial data computed them. ``acceleration``: the
    last stage (MJX's solve, the default, or :meth:`ConstantSolves.acceleration`)."""
    acceleration = acceleration or load_mjx().fwd_acceleration
    for name, stage in lean_forward_stages() + (("fwd_acceleration", acceleration),):
        with jax.named_scope(name):
            d = stage(m, d)
    return d.replace(qacc=d.qacc_smooth)


QUICK_COMPILE = {"xla_cpu_use_fusion_emitters": False}
"""XLA options for a program that runs once and briefly (a twin's reference, an estimate's fit and
intervals): the CPU's loop emitters in place of its fusion emitters (other backends ignore them). On a
2-core CPU they compiled the reference in about 60 % of the time, to the same numbers up to float32
round-off; their code ran the swarm's step 2.4x slower, so every program that runs long keeps the
default."""


@functools.cache
def quick_compile_options():
    """:data:`QUICK_COMPILE` where this XLA knows its options, else None (the default compile)."""
    try:
        jax.jit(lambda x: x + 1, compiler_options=QUICK_COMPILE).lower(np.float32(0)).compile()
    except RuntimeError:
        return None
    return QUICK_COMPILE


SUMMARY_CHUNK = 32
"""The fewest rollouts a chunk of :meth:`Batched.summaries` holds (unless the batch is smaller)."""

CPU_SUMMARY_BYTES = 2 ** 27
"""The recorded steps a chunk of :meth:`Batched.summaries` may hold at once on a CPU, 128 MiB: a chunk of
a few rollouts per device spends its time in the scan's per-step overhead (the pig kidney's depth batch,
1,890 rollouts of 12,132 steps on 2 cores, ran about 2.5x faster in chunks of 128 than of 32, bit for
bit), …"""

ACCELERATOR_SUMMARY_BYTES = 2 ** 31
"""… and 2 GiB on an accelerator, where a chunk of 32 would leave the device idle between thousands of
small sequential scans."""


def summary_chunk(devices, n: int, steps: int) -> int:
    """Rollouts per chunk of :meth:`Batched.summaries`: the ``n`` split into the fewest equal chunks that the
    platform's budget of recorded steps allows (:data:`CPU_SUMMARY_BYTES`, :data:`ACCELERATOR_SUMMARY_BYTES`; at
    least :data:`SUMMARY_CHUNK` rollouts each): the padding to whole chunks is less than one row per chunk."""
    budget = CPU_SUMMARY_BYTES if sharding.cpus(devices) else ACCELERATOR_SUMMARY_BYTES
    fit = max(SUMMARY_CHUNK, budget // max(steps * sharding.TRACE_STEP_BYTES, 1))
    return -(-n // -(-n // fit))


def _chunked(tree, chunk: int):
    """Leaves (B, ...) padded (by their first row) to whole chunks and split, (B / chunk, chunk, ...)."""
    def split(a):
        a = np.asarray(a)
        pad = -a.shape[0] % chunk
        a = np.concatenate([a, np.repeat(a[:1], pad, axis=0)]) if pad else a
        return a.reshape((a.shape[0] // chunk, chunk) + a.shape[1:])

    return jax.tree_util.tree_map(split, tree)


ACCELERATOR_UNROLL = 16
"""Timesteps per scan iteration on an accelerator, by default: a swarm's batch of 12,000-step rollouts took 0.46 of
its time at 1 on one H200 (benchmarks/RESULTS.md), with the same fitness to the last bit; compiles take longer."""


class Batched:
    """``inputs``, ``fitness`` and ``traces`` of an engine whose ``batch`` is a JAX function: one jitted
    program per kind of call (objective, mode, recording, controller), reused across calls of the same
    shapes. A subclass sets ``name`` and ``dtype`` (its scan's float type) and defines ``batch``."""

    def __init__(self, scene: Scene, drive: Drive, devices=None, quick_compile: bool = False,
                 unroll: int = None):
        """``devices``: where the batch is laid out (:func:`axial_jax.engines.sharding.mesh`: None for all);
        ``quick_compile``: compile with :data:`QUICK_COMPILE`, for a program that runs once and briefly
        (a twin's reference), where the compile is most of its time; ``unroll``: timesteps per iteration of
        the compiled scan over time: fewer, larger loop iterations, which an accelerator launches fewer
        kernels for; the same arithmetic, which the compiler may fuse and so round otherwise (float32
        round-off); None: :data:`ACCELERATOR_UNROLL` on an accelerator, 1 on CPUs (every CPU result as it was)."""
        self.mesh = sharding.mesh(devices)
        if unroll is None:
            unroll = 1 if sharding.cpus(self.mesh.devices.flat) else ACCELERATOR_UNROLL
        if not (isinstance(unroll, int) and not isinstance(unroll, bool) and unroll >= 1):
            raise InputError(f"unroll must be a positive integer, got {unroll!r}")
        self.unroll = unroll
        self.scene = scene
        self.drive = drive
        self._compiler_options = quick_compile_options() if quick_compile else None
        self._compiled = {}

    def check_mode(self, prescribed: bool):
        """Refuse a mode the engine cannot run (every mode by default)."""

    def _run(self, params, signals, objective, prescribed, record, controller=None, controller_state=None):
        self.check_mode(prescribed)
        key = (objective, prescribed, record, controller, controller_state is None)
        if key not in self._compiled:
            self._compiled[key] = jax.jit(
                lambda p, xs, cst: self.batch(p, xs, objective, prescribed, record, controller, cst),
                compiler_options=self._compiler_options)
        xs = self.inputs(signals)
        n = max(interaction.batch_size(params), xs[0].shape[0] if xs[0].ndim == 2 else 1)
        return self._compiled[key](interaction.broadcast(params, n, xp=np), xs, controller_state)

    def inputs(self, signals: Signals):
        """The scan inputs: signals on the device with their neighbours, (T,) shared or (B, T) per rollout."""
        arrays = step_inputs(signals, self.scene.dt)
        shape = np.broadcast_shapes(*(np.shape(a) for a in arrays))
        return jax.device_put(tuple(np.asarray(np.broadcast_to(a, shape), self.dtype) for a in arrays))

    def fitness(self, params, signals, objective, prescribed=True):
        """The objective of each rollout of the batch, (B,)."""
        j, _ = self._run(params, signals, objective, prescribed, record=False)
        return j

    def summaries(self, params, signals, summary, index, controller=None, controller_state=None):
        """``summary(outputs, index)`` of each servo rollout of the batch, one program over chunks of
        rollouts (:func:`summary_chunk`): the per-step outputs (``batch``'s, SI, (chunk, T)) of one chunk at a
        time, reduced to per-rollout values with each rollout's ``index`` (B,) (O(chunk × steps) memory where
        :meth:`traces` holds the whole batch's). The scan inputs are made on the
        device, a chunk at a time, from the signals (:meth:`inputs`' values). ``summary`` is hashable (a module's function)."""
        self.check_mode(False)
        weight = signals.weight if signals.weight is not None else np.full(np.shape(signals.t), self.scene.dt)
        arrays = [np.asarray(a, self.dtype) for a in (signals.t, signals.x, signals.theta, signals.force,
                                                      signals.deformation, weight)]
        n = max([interaction.batch_size(params)] + [a.shape[0] for a in arrays if a.ndim == 2])
        rows = tuple(i for i, a in enumerate(arrays) if a.ndim == 2)  # per rollout; the others shared
        key = ("summaries", summary, rows, controller, controller_state is None)
        if key not in self._compiled:
            def one(shared, args):
                p, per_row, cst, index = args
                t, x, theta, force, deformation, weight = (per_row[rows.index(i)] if i in rows else a
                                                           for i, a in enumerate(shared))
                xs = (t, *neighbours(x, jnp), *neighbours(theta, jnp), force, deformation, weight)
                xs = tuple(jnp.broadcast_to(a, (index.shape[0], t.shape[-1])) for a in xs)
                _, out = self.batch(p, xs, fitness_lib.Objective(), False, True, controller, cst)
                return summary(out, index)

            self._compiled[key] = jax.jit(lambda shared, args: jax.tree_util.tree_map(
                lambda a: a.reshape((a.shape[0] * a.shape[1],) + a.shape[2:]),
                jax.lax.map(lambda chunked: one(shared, chunked), args)))
        shared = [None if i in rows else a for i, a in enumerate(arrays)]
        per_row = tuple(arrays[i] for i in rows)
        args = (interaction.broadcast(params, n, xp=np), per_row, controller_state, np.asarray(index))
        chunk = summary_chunk(self.mesh.devices.flat, n, arrays[0].shape[-1])
        out = self._compiled[key](shared, _chunked(args, chunk))
        return jax.tree_util.tree_map(lambda a: np.asarray(a[:n]), out)

    def traces(self, params, signals, prescribed=False, controller=None, controller_state=None) -> Trace:
        """Per-step sensor outputs of each rollout of the batch (optionally per-rollout controller states)."""
        _, out = self._run(params, signals, fitness_lib.Objective(), prescribed, True, controller,
                           controller_state)
        *arrays, cst = out
        return trace_from_si(signals.t, [np.asarray(a) for a in arrays],
                             jax.tree_util.tree_map(np.asarray, cst) if controller is not None else None)


class MjxEngine(Batched):
    """Rollouts on MuJoCo MJX, jitted and vmapped over the batch."""

    name = "mjx"

    def __init__(self, scene: Scene, drive: Drive = Drive(), devices=None, lean: bool = None, unroll: int = 1,
                 constant_solves: bool = None, quick_compile: bool = False):
        """``lean``: the step skips what this scene's chain makes constant (None: wherever
        :func:`constant_inertia` holds); ``unroll``: as :class:`Batched` (1 by default everywhere: MJX's step is
        large, and an unrolled one compiles long);
        ``constant_solves``: the lean step's acceleration and Euler solves by constant inverses
        (:class:`ConstantSolves`, kept as ``self.solves``) instead of MJX's factorisations (None:
        wherever its premises hold; True: required; False: MJX's, e.g. to compare); ``quick_compile``: as
        :class:`Batched`."""
        super().__init__(scene, drive, devices, quick_compile, unroll)
        mjx = load_mjx()
        model = scene.tuned_model(drive)
        if lean is None:
            lean = constant_inertia(model)
        elif lean and not constant_inertia(model):
            raise InputError("lean MJX step: this scene's inertia or bias forces depend on the configuration")
        if constant_solves not in (None, True, False):
            raise InputError(f"constant_solves must be None, True or False, got {constant_solves!r}")
        if constant_solves and not lean:
            raise InputError("constant-inverse solves need the lean MJX step")
        self.lean = lean
        self.mx = mjx.put_model(model)
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        self.d0 = mjx.put_data(model, data)
        self.dtype = self.d0.qpos.dtype
        self.solves = None
        if lean and constant_solves is not False:
            try:
                self.solves = ConstantSolves(model, (scene.dof["tissue"],), self.dtype)
            except InputError:
                if constant_solves:
                    raise

    @property
    def constant_solves(self) -> bool:
        """Whether the step solves by constant inverses (:class:`ConstantSolves`)."""
        return self.solves is not None

    def _model(self, k, c):
        """The batched model (Kelvin fields per rollout) and its in_axes."""
        s = self.scene
        stiffness = jnp.broadcast_to(self.mx.jnt_stiffness, (k.shape[0], self.mx.njnt))
        damping = jnp.broadcast_to(self.mx.dof_damping, (k.shape[0], self.mx.nv))
        stiffness = stiffness.at[:, s.joint["tissue"]].set(k.astype(stiffness.dtype))
        damping = damping.at[:, s.dof["tissue"]].set(c.astype(damping.dtype))
        model = self.mx.tree_replace({"jnt_stiffness": stiffness, "dof_damping": damping})
        in_axes = jax.tree_util.tree_map(lambda _: None, self.mx)
        in_axes = in_axes.tree_replace({"jnt_stiffness": 0, "dof_damping": 0})
        return model, in_axes

    def _step(self, objective, prescribed, record, controller):
        """One timestep of one puncture, ``(carry, inp, m, p) -> (carry, outputs if record)``."""
        mjx = load_mjx()
        s, dt = self.scene, self.scene.dt
        fq, fv, rq, rv, tq, tv, needle, tissue = s.step_addresses
        lo, hi = s.feed_range
        sens = s.sensor
        dtype = self.dtype
        acceleration, euler = ((self.solves.acceleration, self.solves.euler) if self.solves
                               else (mjx.fwd_acceleration, mjx.euler))

        def step(carry, inp, m, p):
            (qpos, qvel), ist, pid, cst, meas, j = carry
            d = self.d0.replace(qpos=qpos, qvel=qvel)
            t, x_prev, x, x_next, th_prev, th, th_next, f_ref, e_ref, weight = inp
            if prescribed:
                x_prev, x, x_next = (v + p.contact_shift for v in (x_prev, x, x_next))
                d = d.replace(
                    qpos=d.qpos.at[fq].set(x).at[rq].set(th),
                    qvel=d.qvel.at[fv].set((x - x_prev) / dt).at[rv].set((th - th_prev) / dt),
                )
                target = x
            else:
                if controller is not None:
                    cst, x = controller.command(cst, t, x, meas)
                pid = drive_lib.pid_step(self.drive, pid, x - d.qpos[fq])
                target = drive_lib.motor_target(self.drive, jnp.clip(x + pid.u, lo, hi), p.lead_error)
            with jax.named_scope("interaction"):
                ist, frc, tissue_force = interact(s, p, ist, Joints(d.qpos[fq], d.qvel[fv], d.qvel[rv], d.qpos[tq],
                                                                    d.qvel[tv]))
            xfrc = jnp.zeros_like(d.xfrc_applied)
            xfrc = xfrc.at[needle, 0].set(frc.axial).at[needle, 3].set(frc.torque)
            xfrc = xfrc.at[tissue, 0].set(tissue_force)
            ctrl = d.ctrl.at[s.actuator["feed_motor"]].set(target).at[s.actuator["rotation_motor"]].set(th)
            d = d.replace(ctrl=ctrl.astype(dtype), xfrc_applied=xfrc.astype(dtype))
            m_step = m.replace(dof_damping=m.dof_damping.at[tv].add(frc.damping.astype(dtype)))
            with jax.named_scope("dynamics"):
                d = lean_forward(m_step, d, acceleration) if self.lean else mjx.forward(m_step, d)
                if prescribed:
                    d = d.replace(qacc=d.qacc.at[fv].set((x_next - 2 * x + x_prev) / dt**2)
                                  .at[rv].set((th_next - 2 * th + th_prev) / dt**2))
                with jax.named_scope("sensor_acc"):
                    d = mjx.sensor_acc(m_step, d)
            meas = Measurement(d.sensordata[sens["displacement"]], d.sensordata[sens["hub_force"]] + p.force_bias,
                               d.sensordata[sens["deformation"]])
            with jax.named_scope("objective"):
                j = j + fitness_lib.increment(objective, t, meas.force - f_ref, meas.deformation - e_ref, weight)
            out = None
            if record:
                out = (meas.x, meas.force, meas.deformation, d.sensordata[sens["target"]] - s.target0,
                       d.qpos[rq], ist.ruptured, frc.inserted, cst)
            with jax.named_scope("euler"):
                d = euler(m_step, d)
            return ((d.qpos, d.qvel), ist, pid, cst, meas, j), out

        return step

    def _rollouts(self, pieces, axes, objective, prescribed, record, controller):
        """A batch of punctures as one scan over time of the batched step (tracing the step once,
        where a vmap of per-rollout scans batches its traced body again until its carry settles);
        returns each rollout's objective and (if record) its per-step outputs, batch-major. A batch
        of one (a twin's reference) scans the step itself: no batching to trace, the same numbers.
        ``pieces``: (model, params, scan inputs, controller states), batched along ``axes``."""
        m, p, xs, cst = pieces
        m_axes, _, xs_axis, cst_axis = axes
        dtype, n = self.dtype, p.k.shape[0]
        zero = jnp.zeros((), dtype)

        def initial(cst):
            if cst is None:
                cst = controller.init(dtype) if controller is not None else zero
            return ((self.d0.qpos, self.d0.qvel), interaction.init(dtype), drive_lib.pid_init(dtype), cst,
                    Measurement(zero, zero, zero), zero)

        step = self._step(objective, prescribed, record, controller)
        if n == 1:
            first = lambda tree, axis: tree if axis is None else jax.tree_util.tree_map(lambda a: a[0], tree)
            m = jax.tree_util.tree_map(first, m, m_axes)
            p, xs = first(p, 0), first(xs, xs_axis)
            (*_, j), out = jax.lax.scan(lambda c, inp: step(c, inp, m, p), initial(first(cst, cst_axis)), xs,
                                        unroll=self.unroll)
            return sanitize(j[None]), jax.tree_util.tree_map(lambda a: a[None], out)
        carry = jax.vmap(initial, in_axes=(cst_axis,), axis_size=n)(cst)
        step = jax.vmap(step, in_axes=(0, xs_axis, m_axes, 0))
        time_major = xs if xs_axis is None else tuple(jnp.swapaxes(a, 0, 1) for a in xs)
        (*_, j), out = jax.lax.scan(lambda c, inp: step(c, inp, m, p), carry, time_major, unroll=self.unroll)
        return sanitize(j), jax.tree_util.tree_map(lambda a: jnp.swapaxes(a, 0, 1), out)

    def batch(self, params, xs, objective, prescribed, record, controller=None, controller_state=None):
        """Rollouts of a batch of params (leaves (B,)) over scan inputs xs; traceable.

        ``controller_state``, if given, is the controller's initial state per rollout
        (leaves with a leading batch axis, e.g. each rollout's sensor-noise key).
        """
        dtype = self.dtype
        params = interaction.Params(*(jnp.asarray(v, dtype) for v in params))
        model, in_axes = self._model(params.k, params.c)
        xs_axis = 0 if xs[0].ndim == 2 else None
        cst_axis = None if controller_state is None else 0
        axes = (in_axes, 0, xs_axis, cst_axis)
        run = lambda *pieces: self._rollouts(pieces, axes, objective, prescribed, record, controller)
        return sharding.over_batch(self.mesh, run, (model, params, xs, controller_state), axes, params.k.shape[0])
