"""The swarm core under both algorithms (PSO and CS–PSO): known minima, the NaN guard, and batched
runs equal to the same runs one at a time; the adaptive inertia (Eq. 14) they share."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from minima import CENTRE, rosenbrock, shifted_quadratic, sphere

from axial_jax.optim import cspso, pso, swarm

ALGORITHMS = {
    "pso": (pso, pso.PSOConfig(n_particles=30, max_iterations=400, fit_target=1e-6)),
    "cspso": (cspso, cspso.CSPSOConfig(n_particles=30, max_iterations=400, fit_target=1e-6)),
}
REPEATS = 3


def non_finite_left(x):
    """The shifted bowl, but NaN (above) and -inf (below x1 = -1.3) for x0 < 1: the best finite point is
    (1, -1.3), f = 0.09."""
    hole = x[:, 0] < 1
    return jnp.where(hole & (x[:, 1] >= CENTRE[1]), jnp.nan, jnp.where(hole, -jnp.inf, shifted_quadratic(x)))


@pytest.mark.parametrize("name", ALGORITHMS)
@pytest.mark.parametrize("fn, optimum, tol", [
    # f <= 1e-6 means |x| <= 1e-3.
    (sphere, (0.0, 0.0), 2e-3),
    # f <= 1e-6 bounds |x - 1| <= 1e-3 and |y - x^2| <= 1e-4, so |y - 1| <= ~2e-3.
    (rosenbrock, (1.0, 1.0), 5e-3),
    # f <= 1e-6 means |x0 - 0.7| <= 1e-3 and |x1 + 1.3| <= 5e-4.
    (shifted_quadratic, tuple(CENTRE.tolist()), 2e-3),
], ids=["sphere", "rosenbrock", "shifted"])
def test_finds_the_known_minimum(name, fn, optimum, tol):
    module, config = ALGORITHMS[name]
    states = module.minimize(fn, jax.random.key(0), [-2.0, -2.0], [2.0, 2.0], config, REPEATS)
    assert np.all(states.converged) and np.all(states.gbest_f <= config.fit_target)
    assert np.all(states.iterations < config.max_iterations)
    np.testing.assert_allclose(states.gbest_x, np.broadcast_to(optimum, (REPEATS, 2)), atol=tol)


@pytest.mark.parametrize("name", ALGORITHMS)
def test_non_finite_regions_never_become_a_best(name):
    module, config = ALGORITHMS[name]
    config = type(config)(n_particles=20, max_iterations=120, fit_target=0.0)  # out of reach: all iterations
    keys = jax.random.split(jax.random.key(1), REPEATS)
    states = jax.vmap(lambda key: module.init(key, jnp.full(2, -2.0), jnp.full(2, 2.0), config))(keys)
    step = module.make_step(non_finite_left, config)
    for _ in range(config.max_iterations):
        states = step(states)
        assert np.all(np.isfinite(states.gbest_f)) and np.all(states.gbest_x[:, 0] >= 1)
        assert np.all(np.isfinite(states.pbest_f) | (states.pbest_f == np.inf))
        assert np.all(states.pbest_x[np.isfinite(states.pbest_f)][:, 0] >= 1)
    np.testing.assert_allclose(states.gbest_f, 0.09, atol=1e-3)
    np.testing.assert_allclose(states.gbest_x, np.broadcast_to((1.0, -1.3), (REPEATS, 2)), atol=2e-2)


@pytest.mark.parametrize("name", ALGORITHMS)
def test_runs_in_one_batch_equal_the_same_runs_one_at_a_time(name):
    module, config = ALGORITHMS[name]
    config = type(config)(n_particles=10, max_iterations=80, fit_target=1e-3)
    keys = jax.random.split(jax.random.key(2), REPEATS)
    lower, upper = jnp.full(2, -2.0), jnp.full(2, 2.0)
    batch = swarm.run(module.ALGORITHM, shifted_quadratic, keys, lower, upper, config)
    assert len(set(np.asarray(batch.iterations).tolist())) > 1, "pick a seed whose runs stop apart"
    for r in range(REPEATS):
        alone = swarm.run(module.ALGORITHM, shifted_quadratic, keys[r:r + 1], lower, upper, config)
        # the batch's tell counter runs on until its last run is done; every other field is the run's own
        for a, b in zip(jax.tree.leaves(plain(batch)._replace(iteration=())),
                        jax.tree.leaves(plain(alone)._replace(iteration=()))):
            np.testing.assert_array_equal(a[r], b[0])


def plain(state):
    """The state as plain arrays (typed PRNG keys as their data), for comparisons."""
    return state._replace(key=jax.random.key_data(state.key))


def test_adaptive_inertia_eq_14():
    config = pso.PSOConfig()
    # Finite f: min 0, mean 1.5. Linear from w_min at 0 to w_max at 1.5, w_max above / NaN.
    w = swarm.inertia(jnp.array([0.0, 1.0, 2.0, 3.0, jnp.nan]), config)
    np.testing.assert_allclose(w, [0.2, 0.2 + 1.0 / 1.5, 1.2, 1.2, 1.2], rtol=1e-6)
    # f_avg == f_min: w_min, not 0/0.
    w = swarm.inertia(jnp.array([1.0, 1.0, jnp.inf]), config)
    np.testing.assert_allclose(w, [0.2, 0.2, 1.2])
