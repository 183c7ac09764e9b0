"""Rollouts: puncture phases, prescribed vs servo drive, float32 vs float64, O(batch) memory."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from axial_jax import drive, fitness, interaction, rollout
from axial_jax.rollout import MjxEngine
from axial_jax.signals import Signals, signals_from_command
from conftest import SHORT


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


def test_lean_step_equals_the_generic_mjx_step(servo, engine, scene, scene_config):
    """The lean step (inertia and bias forces kept from the initial state) is the generic mjx.forward
    step to the bit, in servo and prescribed mode, with and without an unrolled scan."""
    params, cmd, tr = servo
    assert engine.lean
    generic = MjxEngine(scene, scene_config.drive, lean=False)
    other = generic.traces(params, signals_from_command(cmd))
    for a, b in zip((tr.x_mm, tr.force_N, tr.deformation_mm, tr.target_mm), (other.x_mm, other.force_N,
                                                                            other.deformation_mm, other.target_mm)):
        np.testing.assert_array_equal(a, b)
    recorded = Signals(cmd.t, tr.x_mm[0] * 1e-3, np.deg2rad(tr.theta_deg[0]), tr.force_N[0],
                       tr.deformation_mm[0] * 1e-3)
    batch = interaction.broadcast(params, 2)._replace(k=params.k * jnp.array([1.0, 1.1]))
    j = np.asarray(engine.fitness(batch, recorded, fitness.Objective()))
    np.testing.assert_array_equal(j, np.asarray(generic.fitness(batch, recorded, fitness.Objective())))
    unrolled = MjxEngine(scene, scene_config.drive, unroll=2)
    np.testing.assert_allclose(np.asarray(unrolled.fitness(batch, recorded, fitness.Objective())), j, rtol=1e-5,
                               atol=1e-7)


def test_lean_step_is_refused_where_the_inertia_changes_with_the_configuration(scene, scene_config, monkeypatch):
    """A pendulum's inertia changes with its angle; the bundled chain's does not. Where it changes,
    lean=True is refused, lean=None takes the generic step and auto picks MJX over the reduced engine."""
    import mujoco

    from axial_jax import reduced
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
    assert reduced.auto(scene, scene_config.drive).name == "mjx"
    with pytest.raises(InputError, match="unroll"):
        MjxEngine(scene, scene_config.drive, unroll=0)
