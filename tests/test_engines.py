"""One interface, every engine: the same calls on MJX, the reduced engine and native MuJoCo."""

import typing

import numpy as np
import pytest
from conftest import SHORT

from axial_jax.data.signals import signals_from_command
from axial_jax.engines import rollout, twin
from axial_jax.engines.native import NativeEngine
from axial_jax.errors import InputError
from axial_jax.identification import driver as identification
from axial_jax.identification.config import IdentifyConfig
from axial_jax.model import drive, interaction
from axial_jax.model.fitness import Objective
from axial_jax.optim import pso

ENGINES = ("mjx", "reduced", "native")

AGREEMENT = {"mjx": (0.0, 0.0), "reduced": (2e-6, 5e-5), "native": (5e-4, 1e-3)}
"""(fitness rtol, force atol N) against MJX in float32: about ten times the agreement measured on this recording
(reduced 2.2e-7 and 4.7e-6 N, native 6.5e-5 and 1.0e-4 N)."""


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
    params = interaction.broadcast(interaction.make_params(scene_config.tissue, scene_config.friction), 3)
    params = params._replace(k=params.k * np.array([0.9, 1.0, 1.1], np.float32))
    j = np.asarray(e.fitness(params, signals, Objective()))
    reference = np.asarray(engines["mjx"].fitness(params, signals, Objective()))
    assert j.shape == (3,) and np.all(np.isfinite(j))
    rtol, atol = AGREEMENT[name]
    np.testing.assert_allclose(j, reference, rtol=rtol)
    tr = e.traces(params, signals, prescribed=True)
    ref_tr = engines["mjx"].traces(params, signals, prescribed=True)
    assert tr.force_N.shape == ref_tr.force_N.shape == (3, len(signals.t))
    np.testing.assert_allclose(tr.force_N, ref_tr.force_N, rtol=0, atol=atol)


USED = {"name", "scene", "drive", "traces", "fitness"}
"""What the library and the benchmarks use on any engine."""

USED_TRACEABLE = USED | {"mesh", "inputs", "batch"}
"""And on a traceable one (the swarm step, the polish, the intervals, the landscape)."""


def _members(protocol) -> set:
    """The attributes and methods a Protocol states, its bases' included."""
    out = set()
    for cls in protocol.__mro__:
        if getattr(cls, "_is_protocol", False) and cls is not typing.Protocol:
            out |= set(vars(cls).get("__annotations__", {}))
            out |= {k for k, v in vars(cls).items() if callable(v) and not k.startswith("_")}
    return out


def test_the_protocols_state_what_callers_use():
    assert _members(rollout.Engine) == USED
    assert _members(rollout.TraceableEngine) == USED_TRACEABLE


@pytest.mark.parametrize("name", [pytest.param("mjx", marks=pytest.mark.slow), "reduced", "native"])
def test_every_engine_has_what_its_protocol_states(name, engines, recording, scene, scene_config):
    e = engines[name]
    traceable = name != "native"
    for member in USED_TRACEABLE if traceable else USED:
        assert hasattr(e, member), f"{name} engine lacks {member}"
    assert e.drive is scene_config.drive
    hash(e)  # a static argument of the programs compiled around it
    if not traceable:
        return
    signals = recording.signals(scene.dt)
    params = interaction.broadcast(interaction.make_params(scene_config.tissue, scene_config.friction), 2)
    xs = e.inputs(signals)
    assert len(xs) == 10 and all(a.shape == (len(signals.t),) for a in xs)
    j, out = e.batch(params, xs, Objective(), prescribed=True, record=False)
    np.testing.assert_array_equal(np.asarray(j), np.asarray(e.fitness(params, signals, Objective())))
    assert out is None and e.mesh.devices.size >= 1
    _, recorded = e.batch(params, xs, Objective(), prescribed=True, record=True)
    assert len(recorded) == 8 and recorded[1].shape == (2, len(signals.t))
    one = type(e)(e.scene, e.drive, devices=1)  # as the polish lays its rows out
    assert one.name == name and one.mesh.devices.size == 1
    np.testing.assert_allclose(np.asarray(one.fitness(params, signals, Objective())), np.asarray(j), rtol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("name", ENGINES)
def test_identify_runs_on_every_engine(name, engines, recording, scene, scene_config):
    config = IdentifyConfig(pso=pso.PSOConfig(n_particles=6, max_iterations=2), seed=4)
    result = identification.identify(recording, scene, scene_config, config, engine=engines[name], progress=False)
    assert result.names == ("k_N_per_mm", "c_Ns_per_mm") and result.history_fitness.shape == (2, 1)
    assert np.all(np.isfinite(result.fitness))
    assert (result.fits is not None) == (name != "native")


def test_the_reduced_engine_refuses_servo_runs(engines, scene, scene_config):
    cmd = signals_from_command(drive.command(SHORT, scene.gap_mm, scene.dt))
    with pytest.raises(InputError, match="prescribed-motion"):
        engines["reduced"].traces(interaction.make_params(scene_config.tissue, scene_config.friction), cmd)
