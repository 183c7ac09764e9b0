"""The reduced engine against MJX on prescribed-motion rollouts: traces, fitness and derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SHORT, edited_scene

from axial_jax.data.signals import Signals, signals_from_command
from axial_jax.engines.reduced import ReducedEngine
from axial_jax.engines import rollout, sharding
from axial_jax.engines.rollout import MjxEngine
from axial_jax.engines.servo import ServoEngine
from axial_jax.errors import InputError
from axial_jax.model import drive, fitness, interaction
from axial_jax.model.tissue import Layer, Tissue

K = (1612.0, 3164.0, 1612.0, 3164.0, 2165.0)  # N/m: the identification box's corners and the scene's k
C = (100.0, 100.0, 2000.0, 2000.0, 754.0)  # N·s/m
CHANNELS = ("force_N", "deformation_mm", "target_mm", "inserted_mm")


@pytest.fixture(scope="module")
def recorded(engine, scene, scene_config):
    """A servo rollout's own motion and sensors as a recording to replay."""
    params = interaction.make_params(scene_config.tissue, scene_config.friction)
    cmd = drive.command(SHORT, scene.gap_mm, scene.dt)
    tr = engine.traces(params, signals_from_command(cmd))
    return Signals(cmd.t, tr.x_mm[0] * 1e-3, np.deg2rad(tr.theta_deg[0]), tr.force_N[0],
                   tr.deformation_mm[0] * 1e-3)


def case(name, scene_config, recorded, dtype=jnp.float32):
    """(params at the (k, c) corners, signals): "plain" (the scene's tissue, rotating needle), "layered"
    (an internal layer, exponential tip law, contact shift and force tare, no rotation, uneven weights),
    "own law" (the same with the layer on a tip law of its own), "quadratic" (that on the quadratic law) or
    "rupture depth" (a layer given by the depth it ruptures at, its stiffness derived)."""
    if name == "plain":
        base = interaction.make_params(scene_config.tissue, scene_config.friction, dtype=dtype)
        signals = recorded
    else:
        layer = {"layered": Layer(5.0, 1.2), "rupture depth": Layer(5.0, 1.6, stiffening_per_mm=0.6, rupture_mm=5.7)
                 }.get(name, Layer(5.0, 1.6, 1.5, 0.6))
        law = "quadratic" if name == "quadratic" else "exponential"
        tissue = Tissue(cutting_force_N=0.25, layers=(layer,), tip_law=law)
        base = interaction.make_params(tissue, scene_config.friction, dtype=dtype, contact_shift_mm=0.1,
                                       force_bias_N=0.02)
        weight = np.random.default_rng(0).uniform(0.5e-3, 1.5e-3, len(recorded.t))
        signals = recorded._replace(theta=np.zeros_like(recorded.theta), weight=weight)
    return interaction.broadcast(base, len(K))._replace(k=jnp.array(K, dtype), c=jnp.array(C, dtype)), signals


def phases(tr, gap_mm, i):
    """Step ranges of rollout i's phases: before contact, extrusion, rupture, cutting, stop and dwell."""
    contact = int(np.argmax(tr.x_mm[i] - gap_mm - tr.deformation_mm[i] > 0))
    rupture = int(np.argmax(tr.ruptured[i]))
    stop = int(np.argmax(tr.x_mm[i] >= tr.x_mm[i].max()))
    bounds = (0, contact, rupture, rupture + 20, stop, tr.x_mm.shape[1])
    assert all(a < b for a, b in zip(bounds, bounds[1:]))
    return dict(zip(("before contact", "extrusion", "rupture", "cutting", "dwell"),
                    (slice(a, b) for a, b in zip(bounds, bounds[1:]))))


@pytest.mark.parametrize("name", ["plain", "layered", "own law", "quadratic", "rupture depth"])
def test_traces_and_fitness_match_mjx_on_every_phase(name, engine, reduced, scene, scene_config, recorded):
    params, signals = case(name, scene_config, recorded)
    want = engine.traces(params, signals, prescribed=True)
    got = reduced.traces(params, signals, prescribed=True)
    np.testing.assert_array_equal(got.x_mm, want.x_mm)
    np.testing.assert_array_equal(got.theta_deg, want.theta_deg)
    np.testing.assert_array_equal(got.ruptured, want.ruptured)
    atol = {"force_N": 5e-5, "deformation_mm": 5e-6, "target_mm": 1e-4, "inserted_mm": 1e-5}  # float32
    for i in range(len(K)):
        for phase, steps in phases(want, scene.gap_mm, i).items():
            for channel in CHANNELS:
                a, b = getattr(got, channel)[i, steps], getattr(want, channel)[i, steps]
                np.testing.assert_allclose(a, b, rtol=0, atol=atol[channel], err_msg=f"{channel} {phase} {i}")
    objective = fitness.Objective()
    # rtol on the candidates' fitness; the truth's is a float32 residual (~1e-4) whose rounding both share
    np.testing.assert_allclose(reduced.fitness(params, signals, objective),
                               engine.fitness(params, signals, objective), rtol=1e-4, atol=1e-7)


def test_an_unrolled_scan_gives_the_same_rollouts_to_float32_round_off(reduced, scene, scene_config, recorded):
    params, signals = case("layered", scene_config, recorded)
    unrolled = ReducedEngine(scene, scene_config.drive, unroll=8)
    want, got = (e.traces(params, signals, prescribed=True) for e in (reduced, unrolled))
    np.testing.assert_array_equal(got.ruptured, want.ruptured)
    np.testing.assert_allclose(got.force_N, want.force_N, rtol=0, atol=1e-5)
    objective = fitness.Objective()
    np.testing.assert_allclose(unrolled.fitness(params, signals, objective), reduced.fitness(params, signals, objective),
                               rtol=1e-5)
    with pytest.raises(InputError, match="unroll must be a positive integer"):
        ReducedEngine(scene, scene_config.drive, unroll=0)


def test_the_scan_is_unrolled_by_default_on_an_accelerator_alone(reduced, scene, scene_config, monkeypatch):
    assert reduced.unroll == 1  # a CPU: every result as it was
    monkeypatch.setattr(sharding, "cpus", lambda devices: False)
    assert ReducedEngine(scene, scene_config.drive).unroll == rollout.ACCELERATOR_UNROLL
    assert ServoEngine(scene, scene_config.drive).unroll == 1  # unrolled, a GPU's depth punctures failed


@pytest.mark.slow
def test_float64_agrees_with_mjx_to_round_off(scene, scene_config, recorded):
    with jax.enable_x64():
        mjx64, reduced64 = MjxEngine(scene, scene_config.drive), ReducedEngine(scene, scene_config.drive)
        params, signals = case("layered", scene_config, recorded, jnp.float64)
        want = mjx64.traces(params, signals, prescribed=True)
        got = reduced64.traces(params, signals, prescribed=True)
        assert got.force_N.dtype == np.float64
        for channel in CHANNELS:
            a, b = getattr(got, channel), getattr(want, channel)
            assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), channel  # measured <= 4e-14
        objective = fitness.Objective()
        np.testing.assert_allclose(reduced64.fitness(params, signals, objective),
                                   mjx64.fitness(params, signals, objective), rtol=1e-12)  # measured 3e-14


@pytest.mark.slow
def test_forward_derivative_in_k_matches_mjx(engine, reduced, scene_config, recorded):
    base = interaction.make_params(scene_config.tissue, scene_config.friction)
    params = interaction.broadcast(base, 2)._replace(k=jnp.array([1800.0, 2600.0]), c=jnp.array([600.0, 1200.0]))

    def derivative(e):
        xs = e.inputs(recorded)
        f = jax.jit(lambda k: e.batch(params._replace(k=k), xs, fitness.Objective(), True, False)[0])
        return jax.jvp(f, (params.k,), (jnp.ones_like(params.k),))[1]

    want = np.asarray(derivative(engine))
    assert np.all(np.abs(want) > 0)
    np.testing.assert_allclose(derivative(reduced), want, rtol=1e-3)


def test_nan_parameter_gives_infinite_fitness(reduced, scene_config, recorded):
    params, signals = case("plain", scene_config, recorded)
    params = params._replace(k=params.k.at[1].set(jnp.nan))
    j = np.asarray(reduced.fitness(params, signals, fitness.Objective()))
    assert j[1] == np.inf and np.all(np.isfinite(np.delete(j, 1)))


def test_servo_runs_are_refused(reduced, scene_config, recorded):
    params, signals = case("plain", scene_config, recorded)
    with pytest.raises(InputError, match="prescribed-motion rollouts only; use the mjx engine"):
        reduced.traces(params, signals, prescribed=False)
    with pytest.raises(InputError, match="prescribed-motion"):
        reduced.fitness(params, signals, fitness.Objective(), prescribed=False)
    with pytest.raises(InputError, match="prescribed-motion"):
        reduced.batch(params, reduced.inputs(signals), fitness.Objective(), False, False)


@pytest.mark.parametrize("edit, premise", [
    (('name="tissue" type="slide" axis="1 0 0"', 'name="tissue" type="slide" axis="0.8 0.6 0"'),
     "the tissue axis is not world x"),
    (('constraint="disable"', 'constraint="enable"'), "constraints are enabled"),
    (('<flag contact="disable"', '<flag eulerdamp="disable" contact="disable"'), "Euler's implicit damping is disabled"),
])
def test_the_reduced_engine_refuses_a_scene_it_is_not_exact_for(tmp_path, scene_config, capsys, edit, premise):
    """Each premise of the reduced step, broken in a copy of the bundled scene, is refused in one line naming it;
    auto then takes MJX and says why. (A scene that is not Euler is refused by Scene itself.)"""
    from axial_jax.engines import choice

    other = edited_scene(tmp_path, edit)
    with pytest.raises(InputError, match=f"not exact for this scene: {premise}"):
        ReducedEngine(other, scene_config.drive)
    assert choice.engine("auto", other, scene_config.drive).name == "mjx"
    assert premise in capsys.readouterr().err
