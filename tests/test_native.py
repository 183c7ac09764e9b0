"""The native-MuJoCo engine against the MJX engine: same scene, same interaction, same traces."""

import numpy as np
import pytest
from conftest import SHORT

from axial_jax.data.signals import Signals, signals_from_command
from axial_jax.engines.native import NativeEngine
from axial_jax.errors import InputError
from axial_jax.model import drive, interaction
from axial_jax.model.fitness import Objective

K_N_PER_M = np.array([1700.0, 2900.0])
C_NS_PER_M = np.array([300.0, 1800.0])


@pytest.fixture(scope="module")
def native(scene, scene_config):
    return NativeEngine(scene, scene_config.drive, nthread=2)


@pytest.fixture(scope="module")
def setup(scene, scene_config):
    base = interaction.make_params(scene_config.tissue, scene_config.friction)
    params = interaction.broadcast(base, 2)._replace(k=K_N_PER_M, c=C_NS_PER_M)
    signals = signals_from_command(drive.command(SHORT, scene.gap_mm, scene.dt))
    return base, params, signals


@pytest.mark.parametrize("prescribed", [pytest.param(False, marks=pytest.mark.slow), True])
def test_traces_match_mjx_within_float32(engine, native, setup, prescribed):
    _, params, signals = setup
    a = engine.traces(params, signals, prescribed=prescribed)
    b = native.traces(params, signals, prescribed=prescribed)
    assert b.force_N.shape == a.force_N.shape == (2, len(signals.t))
    assert np.array_equal(a.ruptured, b.ruptured)
    # MJX runs in float32, the native engine in float64: the servo's feed integrates
    # float32 round-off over thousands of steps (measured: 1.8 mN, 0.1 µm).
    tol = {"force_N": 5e-3, "x_mm": 1e-3, "deformation_mm": 1e-4, "target_mm": 1e-4, "theta_deg": 1e-3,
           "inserted_mm": 1e-3}
    for name, atol in tol.items():
        diff = np.max(np.abs(getattr(a, name) - getattr(b, name)))
        assert diff < atol, (name, diff)
    assert np.max(b.force_N) > 1.0  # the traces hold a puncture, not zeros


def test_fitness_matches_mjx(engine, native, setup):
    base, params, signals = setup
    tr = native.traces(base, signals)
    reference = Signals(signals.t, tr.x_mm[0] * 1e-3, np.deg2rad(tr.theta_deg[0]), tr.force_N[0],
                        tr.deformation_mm[0] * 1e-3)
    a = np.asarray(engine.fitness(params, reference, Objective()))
    b = native.fitness(params, reference, Objective())
    assert b.shape == (2,) and np.all(b > 0)
    np.testing.assert_allclose(a, b, rtol=1e-3)
    truth = native.fitness(base, reference, Objective())
    # the reference's own parameters reproduce it, up to replaying a servo recording as prescribed motion
    assert truth[0] < 1e-3 * b.min()


def test_diverged_rollout_never_wins(native, setup):
    _, params, signals = setup
    bad = params._replace(k=np.array([np.nan, 2165.0]))
    j = native.fitness(bad, signals, Objective())
    assert j[0] == np.inf and np.isfinite(j[1])


class _Offset:
    """A controller that adds a fixed offset to the planned command."""

    def init(self, dtype):
        return np.zeros((), dtype)

    def command(self, state, t, x_command, measured):
        return state + 1.0, x_command + 1e-3


def test_controller_in_the_loop(native, setup):
    base, _, signals = setup
    with_controller = native.traces(base, signals, controller=_Offset())
    shifted = signals._replace(x=signals.x + 1e-3)
    plain = native.traces(base, shifted)
    # the controller runs in JAX (float32), so its command carries float32 round-off
    np.testing.assert_allclose(with_controller.force_N, plain.force_N, atol=5e-3)
    np.testing.assert_allclose(with_controller.x_mm, plain.x_mm, atol=1e-3)
    assert with_controller.controller.shape == plain.force_N.shape
    assert with_controller.controller[0, -1] == len(signals.t)


def test_bad_thread_count(scene):
    with pytest.raises(InputError):
        NativeEngine(scene, nthread=-1)
