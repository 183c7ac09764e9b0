"""One interface, every engine: the same calls on MJX, the reduced engine and native MuJoCo."""

import numpy as np
import pytest
from conftest import SHORT

from axial_jax import drive, identification, interaction, pso, rollout, twin
from axial_jax.errors import InputError
from axial_jax.fitness import Objective
from axial_jax.native import NativeEngine

ENGINES = ("mjx", "reduced", "native")


@pytest.fixture(scope="module")
def engines(engine, reduced, scene, scene_config):
    return {"mjx": engine, "reduced": reduced, "native": NativeEngine(scene, scene_config.drive)}


@pytest.fixture(scope="module")
def recording(scene, scene_config, engine):
    return twin.simulate(scene, scene_config, SHORT, 0.02, 0.01, seed=2, engine=engine)


@pytest.mark.parametrize("name", ENGINES)
def test_every_engine_states_the_interface_and_agrees_on_fitness_and_traces(name, engines, recording,
                                                                             scene_config, scene):
    e = engines[name]
    assert isinstance(e, rollout.Engine) and e.name == name and e.scene is scene
    assert isinstance(e, rollout.TraceableEngine) == (name != "native")
    signals = recording.signals(scene.dt)
    params = rollout.broadcast(interaction.make_params(scene_config.tissue, scene_config.friction), 3)
    params = params._replace(k=params.k * np.array([0.9, 1.0, 1.1], np.float32))
    j = np.asarray(e.fitness(params, signals, Objective()))
    reference = np.asarray(engines["mjx"].fitness(params, signals, Objective()))
    assert j.shape == (3,) and np.all(np.isfinite(j))
    np.testing.assert_allclose(j, reference, rtol=2e-2)
    tr = e.traces(params, signals, prescribed=True)
    ref_tr = engines["mjx"].traces(params, signals, prescribed=True)
    assert tr.force_N.shape == ref_tr.force_N.shape == (3, len(signals.t))
    np.testing.assert_allclose(tr.force_N, ref_tr.force_N, atol=5e-3)


@pytest.mark.parametrize("name", ENGINES)
def test_identify_runs_on_every_engine(name, engines, recording, scene, scene_config):
    config = identification.IdentifyConfig(pso=pso.PSOConfig(n_particles=6, max_iterations=2), seed=4)
    result = identification.identify(recording, scene, scene_config, config, engine=engines[name], progress=False)
    assert result.names == ("k_N_per_mm", "c_Ns_per_mm") and result.history_fitness.shape == (2, 1)
    assert np.all(np.isfinite(result.fitness))
    assert (result.fits is not None) == (name != "native")


def test_the_reduced_engine_refuses_servo_runs(engines, scene, scene_config):
    cmd = rollout.signals_from_command(drive.command(SHORT, scene.gap_mm, scene.dt))
    with pytest.raises(InputError, match="prescribed-motion"):
        engines["reduced"].traces(interaction.make_params(scene_config.tissue, scene_config.friction), cmd)
