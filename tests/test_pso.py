"""Adaptive PSO + Levy flight: benchmarks, robustness, bounds, determinism, config (the core both
swarms share: tests/test_swarm.py).

Benchmarks run 2-D, 4 repeats batched, 40 particles, at most 500 iterations.
On 1000 seeds each, that swarm reached the targets below every time (Rosenbrock
in at most ~260 iterations, Rastrigin in at most ~190), so the limits leave room.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from minima import outside_corner, rastrigin, rosenbrock, sphere

from axial_jax.errors import InputError
from axial_jax.optim import pso

REPEATS = 4
BENCH = pso.PSOConfig(n_particles=40, max_iterations=500, fit_target=1e-6)


def nan_where_best(x):
    """Sphere, but NaN / -inf on x0 < 1: the best finite point is (1, 0), f = 1."""
    f = sphere(x)
    hole = x[:, 0] < 1
    return jnp.where(hole & (x[:, 1] >= 0), jnp.nan, jnp.where(hole, -jnp.inf, f))


@functools.partial(jax.jit, static_argnums=(3,))
def init_many(keys, lower, upper, config):
    return jax.vmap(lambda key: pso.init(key, lower, upper, config))(keys)


def keys(seed):
    return jax.random.split(jax.random.key(seed), REPEATS)


def plain(state):
    """The state as plain arrays (typed PRNG keys as their data), for comparisons."""
    return state._replace(key=jax.random.key_data(state.key))


@pytest.mark.parametrize(
    "fn, box, optimum, target, tol",
    [
        # f <= 1e-6 means |x| <= 1e-3.
        (sphere, 5.0, (0.0, 0.0), 1e-6, 2e-3),
        # f <= 1e-6 bounds |x - 1| <= 1e-3 and |y - x^2| <= 1e-4, so |y - 1| <= ~2e-3.
        (rosenbrock, 2.0, (1.0, 1.0), 1e-6, 5e-3),
        # Near 0, f ~ 198 |x|^2, so f <= 1e-4 means |x| <= 7e-4; local minima have f >= 1.
        (rastrigin, 5.12, (0.0, 0.0), 1e-4, 2e-3),
    ],
    ids=["sphere", "rosenbrock", "rastrigin"],
)
def test_finds_known_minimum(fn, box, optimum, target, tol):
    config = pso.PSOConfig(n_particles=40, max_iterations=500, fit_target=target)
    states = pso.minimize(fn, jax.random.key(0), [-box] * 2, [box] * 2, config, REPEATS)
    assert states.gbest_x.shape == (REPEATS, 2)
    assert np.all(states.converged)
    assert np.all(states.gbest_f <= target)
    assert np.all(states.iterations < config.max_iterations)
    np.testing.assert_allclose(states.gbest_x, np.broadcast_to(optimum, (REPEATS, 2)), atol=tol)


def test_non_finite_fitness_never_becomes_best():
    config = pso.PSOConfig(n_particles=40, max_iterations=150, fit_target=0.0)
    states = pso.minimize(nan_where_best, jax.random.key(1), [-3, -3], [3, 3], config, REPEATS)
    # fit_target 0 is out of reach: every repeat runs to max_iterations.
    assert not np.any(states.converged)
    assert np.all(states.iteration == 150) and np.all(states.iterations == 150)
    assert np.all(np.isfinite(states.gbest_f))
    assert np.all(states.gbest_x[:, 0] >= 1)
    np.testing.assert_allclose(states.gbest_f, 1.0, atol=1e-3)
    # No particle's pbest or current fitness is NaN or -inf.
    assert not np.any(np.isnan(states.pbest_f)) and np.all(states.pbest_f > -np.inf)
    assert not np.any(np.isnan(states.f)) and np.all(states.f > -np.inf)


@pytest.mark.parametrize("bounds", ["clip", "reflect"])
def test_particles_stay_in_box_and_velocity_is_clamped(bounds):
    config = pso.PSOConfig(n_particles=20, max_iterations=40, fit_target=0.0, bounds=bounds)
    lower, upper = jnp.array([-1.0, -1.0]), jnp.array([1.0, 1.0])
    v_max = config.v_max_fraction * 2.0
    step = pso.make_step(outside_corner, config)
    states = init_many(keys(2), lower, upper, config)
    fastest, levy_used = 0.0, False
    for _ in range(config.max_iterations):
        states = step(states)
        for x in (states.x, states.pbest_x, states.gbest_x):
            assert np.all((x >= -1) & (x <= 1))
        for v in (states.v, states.proposal_v):
            assert np.all(np.abs(v) <= v_max * (1 + 1e-6))
        fastest = max(fastest, float(np.max(np.abs(states.v))))
        levy_used |= bool(np.any(states.extra.levy))
    assert fastest == pytest.approx(v_max)  # the clamp was hit, not just respected
    assert levy_used
    np.testing.assert_allclose(states.gbest_x, 1.0, atol=1e-3)  # the corner nearest (10, 10)


def test_same_seed_same_result_and_repeats_differ():
    first = pso.minimize(sphere, jax.random.key(3), [-5, -5], [5, 5], BENCH, REPEATS)
    again = pso.minimize(sphere, jax.random.key(3), [-5, -5], [5, 5], BENCH, REPEATS)
    other = pso.minimize(sphere, jax.random.key(4), [-5, -5], [5, 5], BENCH, REPEATS)
    for a, b in zip(jax.tree.leaves(plain(first)), jax.tree.leaves(plain(again))):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first.gbest_x, other.gbest_x)
    # Each repeat has its own PRNG stream: no two repeats share a trajectory.
    assert len({tuple(np.asarray(g)) for g in first.gbest_x}) == REPEATS
    assert len({tuple(np.asarray(x[0])) for x in first.x}) == REPEATS


def test_converged_repeat_is_frozen_while_others_continue():
    step = pso.make_step(sphere, BENCH)
    states = init_many(keys(5), jnp.array([-5.0, -5.0]), jnp.array([5.0, 5.0]), BENCH)
    history = [states]
    while not np.all(pso.done(states, BENCH)):
        states = step(states)
        history.append(states)
    first_done = np.asarray(states.iterations)
    assert len(set(first_done)) > 1, "pick a seed whose repeats converge at different tells"
    early = int(np.argmin(first_done))
    at = first_done[early]
    for t in range(len(history)):
        assert history[t].iteration[early] == t
        assert bool(history[t].converged[early]) == (t >= at)
    # Everything but the tell counter stays as it was at convergence.
    frozen = [plain(s)._replace(iteration=s.iteration * 0) for s in history[at:]]
    for later in frozen[1:]:
        for a, b in zip(jax.tree.leaves(frozen[0]), jax.tree.leaves(later)):
            np.testing.assert_array_equal(a[early], b[early])
    # Meanwhile a slower repeat kept moving.
    slow = int(np.argmax(first_done))
    assert not np.array_equal(history[at].x[slow], history[-1].x[slow])


def test_levy_candidate_accepted_only_if_strictly_better():
    config = pso.PSOConfig(n_particles=2, max_iterations=10)
    state = pso.init(jax.random.key(6), jnp.array([-1.0]), jnp.array([1.0]), config)
    state = state._replace(
        x=jnp.array([[0.5], [0.5]]), f=jnp.array([1.0, 1.0]), iteration=jnp.array(4, jnp.int32),
        extra=state.extra._replace(levy=jnp.array([True, True]), stall=jnp.array([3, 3], jnp.int32)))
    candidates = jnp.array([[0.1], [0.2]])
    told = jax.jit(pso.tell, static_argnums=3)(state, candidates, jnp.array([0.5, 1.0]), config)
    np.testing.assert_array_equal(told.x, [candidates[0], state.x[1]])  # equal f is rejected
    np.testing.assert_array_equal(told.f, [0.5, 1.0])
    np.testing.assert_array_equal(told.v, state.v)
    np.testing.assert_array_equal(told.extra.stall, [0, 0])


def test_float64():
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        lower = np.array([-5.0, -5.0], np.float64)
        config = pso.PSOConfig(n_particles=40, max_iterations=500, fit_target=1e-14)
        states = pso.minimize(sphere, jax.random.key(7), lower, -lower, config, 2)
        assert states.x.dtype == np.float64 and states.gbest_f.dtype == np.float64
        assert np.all(states.converged)
        np.testing.assert_allclose(states.gbest_x, 0.0, atol=1e-7)
    finally:
        jax.config.update("jax_enable_x64", previous)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"levy_beta": 0.0}, "levy_beta"),
        ({"levy_beta": 2.5}, "levy_beta"),
        ({"w_min": 1.5, "w_max": 1.2}, "w_min"),
        ({"n_particles": 0}, "n_particles"),
        ({"max_iterations": 2.5}, "max_iterations"),
        ({"bounds": "wrap"}, "bounds"),
        ({"c1": -1.0}, "c1"),
        ({"v_max_fraction": 0.0}, "v_max_fraction"),
        ({"fit_target": float("nan")}, "fit_target"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(InputError, match=field):
        pso.PSOConfig(**kwargs)


def test_box_validation():
    with pytest.raises(InputError, match="lower < upper"):
        pso.minimize(sphere, jax.random.key(0), [1.0, 0.0], [0.0, 1.0], BENCH)
