"""Gradient polish: forward-mode gradients against central differences (float64), and the polish."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SHORT

from axial_jax.engines import rollout, twin
from axial_jax.errors import InputError
from axial_jax.identification import driver
from axial_jax.identification.config import IdentifyConfig
from axial_jax.identification.polish import polish_after_swarm
from axial_jax.model import interaction, parameters
from axial_jax.model.fitness import Objective
from axial_jax.optim import polish, pso, uncertainty

TRUTH = np.array([2.165, 0.754])
# before rupture the tissue is pushed, after it cut and dragged, then the needle stops (SHORT covers all)
POINTS = np.array([[1.8, 0.3], [2.165 * 1.03, 0.754 * 0.97], [2.9, 1.7]])


@pytest.fixture(scope="module")
def data(scene, scene_config):
    """A float64 engine and a noisy SHORT reference from it (x64 on only while they are made)."""
    jax.config.update("jax_enable_x64", True)
    try:
        engine = rollout.MjxEngine(scene, scene_config.drive)
        reference = twin.simulate(scene, scene_config, SHORT, 0.02, 0.01, seed=3, engine=engine)
    finally:
        jax.config.update("jax_enable_x64", False)
    return engine, reference.signals(scene.dt)


@pytest.fixture
def x64(data, scene_config):
    """The float64 engine, signals and params, with x64 enabled for one test and restored after."""
    jax.config.update("jax_enable_x64", True)
    try:
        base = interaction.make_params(scene_config.tissue, scene_config.friction, dtype=jnp.float64)
        yield (*data, base)
    finally:
        jax.config.update("jax_enable_x64", False)


@pytest.mark.slow
def test_gradients_match_central_differences_in_float64(x64):
    """Per-step residual Jacobian (uncertainty) and objective gradient (polish) against differences."""
    engine, signals, base = x64
    assert engine.d0.qpos.dtype == jnp.float64
    r, jac, groups = uncertainty.residuals(engine, signals, POINTS, Objective(), base)
    steps = len(signals.t)
    assert jac.shape == (3, 2 * steps, 2) and np.array_equal(groups, np.repeat([0, 1], steps))
    for i in range(2):
        h = np.zeros_like(POINTS)
        h[:, i] = POINTS[:, i] * 1e-6
        rp, _, _ = uncertainty.residuals(engine, signals, POINTS + h, Objective(), base)
        rm, _, _ = uncertainty.residuals(engine, signals, POINTS - h, Objective(), base)
        fd = (rp - rm) / (2 * h[:, i:i + 1])
        scale = np.abs(jac[:, :, i]).max(axis=1, keepdims=True)
        assert np.all(np.abs(jac[:, :, i] - fd) <= 1e-5 * scale)
    # the polish's forward-mode gradient of the ISE is 2·Σ r·J·dt of the same residuals
    pset = parameters.choose(scene_config_of(engine), engine.scene.gap_mm)
    box = pset.box(jnp.float64)
    fitness = rollout.CandidateFitness(engine, polish.least_squares(Objective()), pset.free, pset.gap_mm)
    row = lambda x, xs: fitness(box.to_unit(x)[None], xs, base, box)[0]
    value_and_grad = jax.vmap(polish.forward_value_and_grad(row), in_axes=(0, None))
    value, grad = jax.jit(value_and_grad)(jnp.asarray(POINTS), engine.inputs(signals))
    dt = signals.t[1] - signals.t[0]
    np.testing.assert_allclose(np.asarray(value), np.sum(r**2, axis=1) * dt, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(grad), 2 * np.einsum("rn,rni->ri", r, jac) * dt, rtol=1e-7)


@pytest.fixture(scope="module")
def noisy(data, scene_config):
    return data[1], interaction.make_params(scene_config.tissue, scene_config.friction)


def scene_config_of(engine):
    return engine.scene.default_config()


@pytest.mark.slow
def test_polish_converges_from_scattered_starts_and_stays_in_the_box(engine, noisy):
    signals, base = noisy
    starts = np.array([[2.3, 0.68], [2.0, 0.85], [3.164, 0.1]])  # the last on the box's corner
    pset = parameters.choose(scene_config_of(engine), engine.scene.gap_mm)
    res = polish.polish(engine, engine.inputs(signals), starts, pset, Objective(), base,
                        polish.PolishConfig(steps=8))
    est = res.estimates
    assert np.all(res.ise_after <= res.ise_before)
    assert np.all(est >= np.array(pset.lower)) and np.all(est <= np.array(pset.upper))
    # the first two converge to one least-squares optimum, within 1 % of the truth
    np.testing.assert_allclose(est[0], est[1], rtol=1e-3)
    np.testing.assert_allclose(est[0], TRUTH, rtol=1e-2)
    assert 1 <= res.gradient_passes <= 8 and res.history_ise.shape[1] == 3
    assert res.converged or res.gradient_passes == 8


@pytest.mark.slow
def test_the_polished_result_reports_the_fit_at_the_polished_estimate(scene, scene_config, engine):
    """result.json's fit and fit.csv describe the estimate the polish returns, not the swarm's."""
    reference = twin.simulate(scene, scene_config, SHORT, 0.02, 0.01, seed=3, engine=engine)
    short = IdentifyConfig(pso=pso.PSOConfig(n_particles=6, max_iterations=2, fit_target=0.0), repeats=1, seed=5)
    swarm = driver.identify(reference, scene, scene_config, short, engine=engine, progress=False)
    _, polished = polish_after_swarm(swarm, engine=engine, reference=reference, scene_config=scene_config,
                                     objective=short.objective, polish_config=polish.PolishConfig(steps=8))
    assert polished.fits[0]["force_rms_N"] < 0.7 * swarm.fits[0]["force_rms_N"]  # measured 0.020 against 0.034 N
    assert polished.fits[0]["aic"] < swarm.fits[0]["aic"]
    np.testing.assert_allclose(polished.fits[0]["force_rms_N"], 0.02, rtol=0.05)  # the twin's noise


def test_polish_config_is_validated():
    with pytest.raises(InputError, match="steps"):
        polish.PolishConfig(steps=0)
    with pytest.raises(InputError, match="tol"):
        polish.PolishConfig(tol=-1.0)


@pytest.mark.slow
def test_a_polish_after_the_least_squares_finish_starts_from_it(scene, scene_config, engine, reduced):
    """--polish on a recording: the best swarm's polish starts at the refined estimate, and the result saves."""
    from axial_jax.optim import pattern

    reference = twin.simulate(scene, scene_config, SHORT, 0.02, 0.01, seed=3, engine=engine)
    short = IdentifyConfig(pso=pso.PSOConfig(n_particles=12, max_iterations=4, fit_target=0.0), repeats=2, seed=5,
                           refine=pattern.PatternConfig(rounds=3))
    swarm = driver.identify(reference, scene, scene_config, short, engine=reduced, progress=False)
    section, polished = polish_after_swarm(swarm, engine=reduced, reference=reference, scene_config=scene_config,
                                           objective=short.objective, polish_config=polish.PolishConfig(steps=2))
    best = swarm.best_swarm(0)
    before = section["polish"]["before"]
    assert [before[n][best] for n in swarm.names] == pytest.approx(list(swarm.refined[0]))
    assert polished.refined is None and polished.refine == swarm.refine
    saved = polished.to_dict()
    assert saved["refine"]["estimates"] == [] and saved["refine"]["after"] == swarm.refine["after"]
