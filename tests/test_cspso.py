"""CS–PSO: known minima (1-D polynomial, 2-D Rosenbrock and Rastrigin), bounds, NaN, determinism, config."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from minima import outside_corner, rastrigin, rosenbrock

from axial_jax.errors import InputError
from axial_jax.optim import cspso

CONFIG = cspso.CSPSOConfig(n_particles=30, max_iterations=300)
REPEATS = 4


def tilted_double_well(x):
    """(x² − 1)² + 0.3·x: a local minimum near +0.96 and the global one near −1.04."""
    return jnp.polyval(jnp.array([1.0, 0.0, -2.0, 0.3, 1.0]), x[:, 0])


def nan_left(x):
    """NaN for x0 < 0.5, else (x0 − 0.2)²: the best finite point is x0 = 0.5."""
    return jnp.where(x[:, 0] < 0.5, jnp.nan, (x[:, 0] - 0.2) ** 2)


def test_global_minimum_of_a_1d_polynomial():
    grid = np.linspace(-2, 2, 400001)
    truth = grid[np.argmin(np.polyval([1.0, 0.0, -2.0, 0.3, 1.0], grid))]
    s = cspso.minimize(tilted_double_well, jax.random.key(0), jnp.array([-2.0]), jnp.array([2.0]), CONFIG,
                       n_repeats=REPEATS)
    np.testing.assert_allclose(np.asarray(s.gbest_x[:, 0]), truth, atol=1e-3)
    assert np.all(np.asarray(s.iterations) == CONFIG.max_iterations)


@pytest.mark.parametrize("fn, box, best, tol", [
    (rosenbrock, 2.0, (1.0, 1.0), 2e-2),
    (rastrigin, 5.12, (0.0, 0.0), 1e-2),
])
def test_minimum_of_2d_test_functions(fn, box, best, tol):
    lower, upper = jnp.full(2, -box), jnp.full(2, box)
    s = cspso.minimize(fn, jax.random.key(1), lower, upper, CONFIG, n_repeats=REPEATS)
    np.testing.assert_allclose(np.asarray(s.gbest_x), np.broadcast_to(best, (REPEATS, 2)), atol=tol)
    assert np.all(np.asarray(s.gbest_f) < 1e-3)


def test_stays_in_the_box_and_finds_the_corner():
    s = cspso.minimize(outside_corner, jax.random.key(2), jnp.full(2, -1.0), jnp.full(2, 1.0),
                       cspso.CSPSOConfig(n_particles=10, max_iterations=40), n_repeats=2)
    assert np.all(np.abs(np.asarray(s.x)) <= 1.0) and np.all(np.abs(np.asarray(s.pbest_x)) <= 1.0)
    np.testing.assert_allclose(np.asarray(s.gbest_x), 1.0, atol=1e-6)


def test_nan_never_wins():
    s = cspso.minimize(nan_left, jax.random.key(3), jnp.array([0.0]), jnp.array([1.0]),
                       cspso.CSPSOConfig(n_particles=10, max_iterations=40), n_repeats=2)
    assert np.all(np.isfinite(np.asarray(s.gbest_f)))
    np.testing.assert_allclose(np.asarray(s.gbest_x[:, 0]), 0.5, atol=1e-3)


def test_seeded_runs_reproduce_and_differ():
    run = lambda seed: cspso.minimize(tilted_double_well, jax.random.key(seed), jnp.array([-2.0]),
                                      jnp.array([2.0]), cspso.CSPSOConfig(n_particles=10, max_iterations=5))
    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(np.asarray(a.x), np.asarray(b.x))
    assert not np.array_equal(np.asarray(a.x), np.asarray(c.x))


def test_fit_target_stops_early():
    config = cspso.CSPSOConfig(n_particles=20, max_iterations=200, fit_target=1e-2)
    s = cspso.minimize(rosenbrock, jax.random.key(4), jnp.full(2, -2.0), jnp.full(2, 2.0), config, n_repeats=2)
    assert np.all(np.asarray(s.converged)) and np.all(np.asarray(s.iterations) < 200)
    assert np.all(np.asarray(s.gbest_f) <= 1e-2)


@pytest.mark.parametrize("kwargs", [
    {"n_particles": 2}, {"max_iterations": 0}, {"levy_beta": 0.0}, {"levy_beta": 2.5}, {"discovery": 1.5},
    {"w_min": 2.0}, {"v_max_fraction": 0.0}, {"bounds": "wrap"}, {"fit_target": float("nan")}, {"c1": -1.0},
])
def test_bad_config_is_an_input_error(kwargs):
    with pytest.raises(InputError):
        cspso.CSPSOConfig(**kwargs)
