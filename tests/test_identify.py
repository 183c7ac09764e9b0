"""Identification against a twin with known truth, noise-free and noisy."""

import dataclasses

import numpy as np
import pytest
from conftest import SHORT

from axial_jax.data.reference import Reference
from axial_jax.engines import twin
from axial_jax.errors import InputError
from axial_jax.identification import driver as identification
from axial_jax.model import drive
from axial_jax.optim import pso

TRUTH = dict(k_N_per_mm=2.165, c_Ns_per_mm=0.754)
# One configuration for every identification here, so the swarm step compiles once.
CONFIG = identification.IdentifyConfig(
    pso=pso.PSOConfig(n_particles=30, max_iterations=15, fit_target=1e-3), repeats=2, seed=3)


def _reference(scene, scene_config, engine, noise_N=0.0, noise_mm=0.0, seed=0):
    cfg = dataclasses.replace(scene_config, tissue=dataclasses.replace(scene_config.tissue, **TRUTH))
    return twin.simulate(scene, cfg, SHORT, noise_N, noise_mm, seed, engine=engine)


def _errors(result):
    return (abs(result.k_mean / TRUTH["k_N_per_mm"] - 1), abs(result.c_mean / TRUTH["c_Ns_per_mm"] - 1))


def test_noise_free_twin_recovers_the_truth(scene, scene_config, engine):
    ref = _reference(scene, scene_config, engine)
    result = identification.identify(ref, scene, scene_config, CONFIG, engine=engine, progress=False)
    k_err, c_err = _errors(result)
    assert k_err < 0.01 and c_err < 0.02
    assert result.converged.all() and (result.iterations <= CONFIG.pso.max_iterations).all()
    assert result.history_fitness.shape == (result.iterations.max(), CONFIG.repeats)
    assert np.all(np.diff(result.history_fitness, axis=0) <= 0)
    assert not result.force_only and result.rollout_steps > 0
    assert any(w.startswith("the best swarm stopped at its fit target") for w in result.warnings)


def test_noisy_twin_recovers_the_truth_within_5_percent(scene, scene_config, engine):
    ref = _reference(scene, scene_config, engine, noise_N=0.02, noise_mm=0.01, seed=1)
    result = identification.identify(ref, scene, scene_config, CONFIG, engine=engine, progress=False)
    k_err, c_err = _errors(result)
    assert k_err < 0.05 and c_err < 0.05
    assert result.compile_s == 0.0  # the step compiled for the noise-free test is reused


def test_identify_recording_compiles_the_swarm_while_the_reference_is_recorded(scene, scene_config, engine, reduced):
    config = dataclasses.replace(CONFIG, repeats=3)  # shapes of its own, so a compile of its own
    steps = drive.steps(SHORT, scene.gap_mm, scene.dt)
    result = identification.identify_recording(lambda: _reference(scene, scene_config, engine), steps, scene,
                                               scene_config, config, engine=reduced, progress=False)
    assert result.compile_ahead_s > 0 and result.compile_s == 0.0
    alone = identification.identify(result.references[0], scene, scene_config, config, engine=reduced, progress=False)
    np.testing.assert_array_equal(result.estimates, alone.estimates)
    assert identification.compile_ahead(scene, scene_config, config, reduced, steps) == 0.0  # already compiled


def test_force_only_reference_falls_back_and_says_so(scene, scene_config, engine):
    ref = _reference(scene, scene_config, engine)
    force_only = Reference(ref.t_s, ref.x_mm, ref.force_N, theta_deg=ref.theta_deg)
    config = dataclasses.replace(CONFIG, pso=dataclasses.replace(CONFIG.pso, max_iterations=2))
    with pytest.warns(UserWarning, match="poorly determined"):
        result = identification.identify(force_only, scene, scene_config, config, engine=engine, progress=False)
    assert result.force_only and "poorly determined" in result.warnings[0]


def test_reference_beyond_the_limit_switch_is_rejected(scene, scene_config, engine):
    ref = _reference(scene, scene_config, engine)
    far = Reference(ref.t_s, ref.x_mm + 500.0, ref.force_N, ref.deformation_mm)
    with pytest.raises(InputError, match="limit switch"):
        identification.identify(far, scene, scene_config, CONFIG, engine=engine, progress=False)


@pytest.mark.parametrize("bounds, message", [
    (dict(k_N_per_mm=(3.0, 2.0)), "0 < low < high"),
    (dict(c_Ns_per_mm=(-1.0, 2.0)), "0 < low < high"),
    (dict(k_N_per_mm=(1.0,)), "pair"),
])
def test_bad_bounds(bounds, message):
    with pytest.raises(InputError, match=message):
        identification.Bounds(**bounds)
