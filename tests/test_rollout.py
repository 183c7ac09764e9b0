"""Rollouts: puncture phases, prescribed vs servo drive, float32 vs float64, O(batch) memory."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SHORT

from axial_jax.data.signals import Signals, signals_from_command
from axial_jax.engines import rollout
from axial_jax.engines.rollout import MjxEngine
from axial_jax.model import drive, fitness, interaction


@pytest.fixture(scope="module")
def servo(engine, scene, scene_config):
    params = interaction.make_params(scene_config.tissue, scene_config.friction)
    cmd = drive.command(SHORT, scene.gap_mm, scene.dt)
    return params, cmd, engine.traces(params, signals_from_command(cmd))


def test_puncture_phases(servo, scene, scene_config):
    """Extrusion ramps to the puncture force, rupture drops it, cutting + friction grow with depth."""
    _, cmd, tr = servo
    force, ruptured = tr.force_N[0], tr.ruptured[0]
    contact = np.argmax(tr.x_mm[0] > scene.gap_mm)
    rupture = np.argmax(ruptured)
    assert contact < rupture
    start_transient = 200  # the carriage's acceleration at start-up reads as needle inertia
    assert np.all(np.abs(force[start_transient : contact - 5]) < 1e-3)
    assert force[rupture - 5 : rupture + 1].max() == pytest.approx(scene_config.tissue.puncture_force_N, rel=0.05)
    assert force[rupture + 20] < force[rupture - 1]
    moving = cmd.x < cmd.x[-1]
    stop = np.argmin(moving)
    assert force[stop - 1] > force[rupture + 50] > scene_config.tissue.cutting_force_N
    assert tr.inserted_mm[0, stop] == pytest.approx(SHORT.depth_mm - tr.deformation_mm[0, stop], abs=0.2)
    assert np.all(tr.deformation_mm[0, stop:] > 0)
    np.testing.assert_allclose(tr.target_mm[0], tr.deformation_mm[0], atol=1e-4)  # float32 world x ~ 0.3 m


def test_prescribed_replay_of_a_servo_rollout_matches_it(servo, engine):
    """Driving the twin with a rollout's own recorded motion reproduces its sensors (fitness ~ 0)."""
    params, cmd, tr = servo
    recorded = Signals(cmd.t, tr.x_mm[0] * 1e-3, np.deg2rad(tr.theta_deg[0]), tr.force_N[0],
                       tr.deformation_mm[0] * 1e-3)
    replay = engine.traces(params, recorded, prescribed=True)
    np.testing.assert_allclose(replay.force_N[0], tr.force_N[0], atol=2e-4)
    np.testing.assert_allclose(replay.deformation_mm[0], tr.deformation_mm[0], atol=2e-5)
    batch = interaction.broadcast(params, 3)._replace(k=params.k * jnp.array([1.0, 1.01, 0.99]))
    j = np.asarray(engine.fitness(batch, recorded, fitness.Objective()))
    assert j[0] < 0.01 and j[1] > 10 * j[0] and j[2] > 10 * j[0]


def test_diverged_rollout_gets_infinite_fitness(servo, engine):
    params, cmd, tr = servo
    recorded = Signals(cmd.t, tr.x_mm[0] * 1e-3, np.deg2rad(tr.theta_deg[0]), tr.force_N[0],
                       tr.deformation_mm[0] * 1e-3)
    batch = interaction.broadcast(params, 3)._replace(k=jnp.array([params.k, jnp.nan, params.k]))
    j = np.asarray(engine.fitness(batch, recorded, fitness.Objective()))
    assert np.isfinite(j[0]) and j[1] == np.inf and j[0] == j[2]


def test_float32_rollout_agrees_with_float64(scene, scene_config, servo):
    _, cmd, tr32 = servo
    jax.config.update("jax_enable_x64", True)
    try:
        engine64 = MjxEngine(scene, scene_config.drive)
        assert engine64.d0.qpos.dtype == jnp.float64
        params = interaction.make_params(scene_config.tissue, scene_config.friction, dtype=jnp.float64)
        tr64 = engine64.traces(params, signals_from_command(cmd))
    finally:
        jax.config.update("jax_enable_x64", False)
    scale = np.abs(tr64.force_N).max()
    error = tr32.force_N - tr64.force_N
    # Rounding moves an occasional stepper pulse by a step, a brief force spike of a few mN.
    assert np.sqrt(np.mean(np.square(error))) < 1e-3 * scale
    assert np.abs(error).max() < 5e-3 * scale
    assert np.abs(tr32.deformation_mm - tr64.deformation_mm).max() < 1e-4 * np.abs(tr64.deformation_mm).max()


@pytest.mark.slow
def test_fitness_memory_does_not_grow_with_rollout_length(engine, scene, scene_config):
    """The objective accumulates in the scan: temporary memory is O(batch), not O(batch × steps)."""
    params = interaction.broadcast(interaction.make_params(scene_config.tissue, scene_config.friction), 8)
    sizes = []
    for depth in (2.0, 40.0):
        cmd = drive.command(drive.Protocol(depth_mm=depth, dwell_s=0.0), scene.gap_mm, scene.dt)
        xs = engine.inputs(signals_from_command(cmd))
        fn = jax.jit(lambda p, xs: engine.batch(p, xs, fitness.Objective(), True, False)[0])
        stats = fn.lower(params, xs).compile().memory_analysis()
        if stats is None:
            pytest.skip("no memory analysis on this backend")
        sizes.append((len(cmd.t), stats.temp_size_in_bytes))
    (n1, m1), (n2, m2) = sizes
    assert n2 > 2 * n1
    assert m2 < 1.2 * m1 + 4096


@pytest.fixture(scope="module")
def generic(scene, scene_config):
    return MjxEngine(scene, scene_config.drive, lean=False)


@pytest.fixture(scope="module")
def replay(servo):
    """A servo rollout's recorded motion, and two candidates (its own k and k + 10 %) to replay it."""
    params, cmd, tr = servo
    recorded = Signals(cmd.t, tr.x_mm[0] * 1e-3, np.deg2rad(tr.theta_deg[0]), tr.force_N[0],
                       tr.deformation_mm[0] * 1e-3)
    return recorded, interaction.broadcast(params, 2)._replace(k=params.k * jnp.array([1.0, 1.1]))


@pytest.mark.slow
def test_lean_step_equals_the_generic_mjx_step(servo, replay, engine, generic, scene, scene_config):
    """The lean step (inertia and bias forces kept from the initial state, constant-inverse solves)
    is the generic mjx.forward + mjx.euler step up to float32 rounding, in servo and prescribed mode,
    with and without an unrolled scan. Measured: prescribed fitness within 5e-9 (abs) of the generic
    step's; in servo mode the rounding moves a few stepper pulses by a step (force spikes of 3.3 mN,
    rms 0.4 mN; x within 1e-4 mm, deformation 8e-6 mm, target 3e-5 mm). Tolerances: ~3x those."""
    params, cmd, tr = servo
    assert engine.lean and engine.constant_solves
    other = generic.traces(params, signals_from_command(cmd))
    np.testing.assert_allclose(tr.x_mm, other.x_mm, rtol=0, atol=3e-4)
    np.testing.assert_allclose(tr.deformation_mm, other.deformation_mm, rtol=0, atol=3e-5)
    np.testing.assert_allclose(tr.target_mm, other.target_mm, rtol=0, atol=1e-4)
    error = tr.force_N - other.force_N
    assert np.abs(error).max() < 1e-2 and np.sqrt(np.mean(np.square(error))) < 1.5e-3
    recorded, batch = replay
    j = np.asarray(engine.fitness(batch, recorded, fitness.Objective()))
    j_generic = np.asarray(generic.fitness(batch, recorded, fitness.Objective()))
    np.testing.assert_allclose(j, j_generic, rtol=1e-6, atol=2e-8)
    unrolled = MjxEngine(scene, scene_config.drive, unroll=2)
    np.testing.assert_allclose(np.asarray(unrolled.fitness(batch, recorded, fitness.Objective())), j, rtol=1e-5,
                               atol=1e-7)


def test_constant_solves_equal_mjx_for_one_step(engine, scene):
    """The constant-inverse acceleration and Euler step equal mjx.fwd_acceleration and mjx.euler on
    random forces, velocities and tissue dampings (half from rest: qvel after the step is dt·qacc)."""
    from mujoco import mjx

    solves, tv, n = engine.solves, scene.dof["tissue"], 64
    rng = np.random.default_rng(0)
    shape = (n,) + engine.d0.qpos.shape
    qpos = np.asarray(engine.d0.qpos) + rng.uniform(-1e-2, 1e-2, shape)
    qvel = rng.normal(size=shape) * (np.arange(n) % 2)[:, None]  # every other state from rest
    force = rng.normal(size=shape) * np.array([100.0, 1e-3, 0.1, 1.0])
    xfrc = rng.normal(size=(n,) + engine.d0.xfrc_applied.shape)
    damping = rng.uniform(0.0, 2e3, n)

    def one(qpos, qvel, force, xfrc, damping):
        m = engine.mx.replace(dof_damping=engine.mx.dof_damping.at[tv].set(damping))
        d = engine.d0.replace(qpos=qpos, qvel=qvel, qfrc_passive=force, xfrc_applied=xfrc)
        ours, theirs = solves.acceleration(m, d), mjx.fwd_acceleration(m, d)
        accelerations = (ours.qfrc_smooth, ours.qacc_smooth, theirs.qfrc_smooth, theirs.qacc_smooth)
        d = theirs.replace(qacc=theirs.qacc_smooth)
        return accelerations, solves.euler(m, d), mjx.euler(m, d)

    args = (jnp.asarray(a, engine.dtype) for a in (qpos, qvel, force, xfrc, damping))
    (f, a, f_mjx, a_mjx), ours, theirs = jax.jit(jax.vmap(one))(*args)
    rest = slice(0, None, 2)

    def scaled_error(x, y):  # per dof, relative to the dof's largest value
        return np.max(np.abs(x - y).max(axis=0) / np.abs(y).max(axis=0))

    np.testing.assert_array_equal(f, f_mjx)
    assert scaled_error(a, a_mjx) < 3e-7  # measured 7e-8
    assert scaled_error(ours.qvel[rest], theirs.qvel[rest]) < 3e-7  # dt·qacc; measured 1.1e-7
    assert scaled_error(ours.qvel, theirs.qvel) < 3e-7  # measured 7e-8
    assert scaled_error(ours.qpos, theirs.qpos) < 3e-7  # measured 6e-8
    np.testing.assert_array_equal(ours.time, theirs.time)


@pytest.mark.slow
def test_constant_solves_fall_back_where_a_varying_damping_is_coupled(replay, generic, scene, scene_config,
                                                                      monkeypatch):
    """Where a dof whose damping varies is coupled to another in the inertia (two slides in one
    tree; the tissue dof made to look coupled to the feed), the lean step keeps MJX's solves: then it
    is the generic step to the bit. constant_solves=True is refused there and without the lean step."""
    import mujoco

    from axial_jax.errors import InputError

    chain = mujoco.MjModel.from_xml_string(
        "<mujoco><option><flag constraint='disable'/></option><worldbody><body>"
        "<joint type='slide' axis='1 0 0'/><geom size='0.1' mass='1'/><body>"
        "<joint type='slide' axis='1 0 0'/><geom size='0.1' mass='1'/></body></body></worldbody></mujoco>")
    assert rollout.constant_inertia(chain)
    rollout.ConstantSolves(chain, (), np.float32)
    with pytest.raises(InputError, match="coupled"):
        rollout.ConstantSolves(chain, (1,), np.float32)

    true_inertia = rollout.full_inertia
    feed, tissue = scene.dof["feed"], scene.dof["tissue"]

    def coupled(model, data):
        inertia = true_inertia(model, data)
        inertia[feed, tissue] = inertia[tissue, feed] = 1e-3
        return inertia

    monkeypatch.setattr(rollout, "full_inertia", coupled)
    with pytest.raises(InputError, match="coupled"):
        MjxEngine(scene, scene_config.drive, constant_solves=True)
    fallback = MjxEngine(scene, scene_config.drive)
    assert fallback.lean and not fallback.constant_solves and fallback.solves is None
    recorded, batch = replay
    np.testing.assert_array_equal(np.asarray(fallback.fitness(batch, recorded, fitness.Objective())),
                                  np.asarray(generic.fitness(batch, recorded, fitness.Objective())))
    with pytest.raises(InputError, match="lean"):
        MjxEngine(scene, scene_config.drive, lean=False, constant_solves=True)
    with pytest.raises(InputError, match="constant_solves"):
        MjxEngine(scene, scene_config.drive, constant_solves="yes")


def test_lean_step_is_refused_where_the_inertia_changes_with_the_configuration(scene, scene_config, monkeypatch, capsys):
    """A pendulum's inertia changes with its angle; the bundled chain's does not. Where it changes,
    lean=True is refused, lean=None takes the generic step and auto picks MJX over the reduced engine."""
    import mujoco

    from axial_jax.engines import choice, reduced
    from axial_jax.errors import InputError

    pendulum = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint type='hinge' axis='0 1 0'/><geom type='capsule' fromto='0 0 0 0 0 -0.3' "
        "size='0.02'/><body pos='0 0 -0.3'><joint type='hinge' axis='0 1 0'/><geom type='capsule' "
        "fromto='0 0 0 0 0 -0.3' size='0.02'/></body></body></worldbody></mujoco>")
    assert not rollout.constant_inertia(pendulum)
    assert rollout.constant_inertia(scene.tuned_model(scene_config.drive))
    monkeypatch.setattr(rollout, "constant_inertia", lambda model: False)
    monkeypatch.setattr(reduced, "constant_inertia", lambda model: False)
    with pytest.raises(InputError, match="inertia"):
        MjxEngine(scene, scene_config.drive, lean=True)
    assert not MjxEngine(scene, scene_config.drive).lean
    assert choice.engine("auto", scene, scene_config.drive).name == "mjx"
    assert "engine auto takes mjx: the reduced engine is not exact for this scene: the scene's inertia" in \
        capsys.readouterr().err
    with pytest.raises(InputError, match="unroll"):
        MjxEngine(scene, scene_config.drive, unroll=0)


def test_a_batch_of_one_is_its_row_of_a_batch(servo, engine):
    """A single rollout (the twin's reference, scanned without vmap) is the rollout it is in a batch."""
    params, cmd, one = servo
    pair = interaction.broadcast(params, 2)._replace(k=np.array([params.k, 1.5 * params.k], np.float32))
    both = engine.traces(pair, signals_from_command(cmd))
    for name in ("force_N", "x_mm", "deformation_mm", "target_mm", "theta_deg", "inserted_mm"):
        np.testing.assert_allclose(getattr(both, name)[0], getattr(one, name)[0], atol=1e-5, err_msg=name)
    assert np.array_equal(both.ruptured[0], one.ruptured[0])
    assert np.max(np.abs(both.force_N[1] - both.force_N[0])) > 0.01  # the other row is another tissue


def test_a_quick_compile_gives_the_same_rollout(servo, scene, scene_config):
    """The twin's reference compiled quickly computes the same puncture, up to float32 round-off."""
    params, cmd, one = servo
    assert rollout.quick_compile_options() == rollout.QUICK_COMPILE  # this XLA knows the options
    quick = MjxEngine(scene, scene_config.drive, quick_compile=True).traces(params, signals_from_command(cmd))
    for name in ("force_N", "x_mm", "deformation_mm", "target_mm", "theta_deg"):
        a, b = getattr(quick, name), getattr(one, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-4 * np.abs(b).max(), err_msg=name)
    assert np.array_equal(quick.ruptured, one.ruptured)


def test_host_values_reach_the_device_without_a_compile(engine, scene, scene_config):
    """Scan inputs and parameter boxes are transfers: an eager conversion would compile a program for
    every new shape, each one a device compile on a GPU (shapes chosen to be new in this process)."""
    from axial_jax.model import parameters

    lowered = []

    def listen(event, secs, **kw):
        if event.endswith("jaxpr_to_mlir_module_duration"):
            lowered.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        t = np.arange(37) * scene.dt
        xs = engine.inputs(Signals(t, t, t, t, t, np.ones(37)))
        fit = ("k_N_per_mm", "c_Ns_per_mm", "friction_scale", "contact_mm", "force_bias_N")
        box = parameters.choose(scene_config, scene.gap_mm, fit).box()
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert xs[0].shape == (37,) and box.lower.shape == (5,)
    assert lowered == []
