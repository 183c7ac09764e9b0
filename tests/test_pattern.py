"""The pattern search of the least-squares finish: known minima in the unit cube, a staircase a gradient cannot
descend, non-finite fitness, frozen finished searches, float64, config."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from axial_jax.errors import InputError
from axial_jax.optim import pattern

CENTRE = jnp.array([0.31, 0.62, 0.83])


def bowl(x):
    """An anisotropic, rotated quadratic with its minimum 0 at CENTRE (a valley oblique to the coordinates)."""
    d = x - CENTRE
    return 3 * (d[:, 0] + d[:, 1]) ** 2 + 0.3 * (d[:, 0] - d[:, 1]) ** 2 + d[:, 2] ** 2


def staircase(x):
    """Constant on steps of 1/200 in x1 (no gradient anywhere), lowest on the step holding 0.55, plus |x0 − 0.37|."""
    return jnp.abs(x[:, 0] - 0.37) + (jnp.floor(x[:, 1] * 200) / 200 - 0.55) ** 2


def holed(x):
    """The bowl, but NaN where it is lowest (x0 < 0.4): the best finite point lies on x0 = 0.4."""
    return jnp.where(x[:, 0] < 0.4, jnp.nan, bowl(x))


def run(fitness, starts, config=pattern.PatternConfig(rounds=200), free=None):
    """Every start searched to its stop (one batch a round), moving the coordinates ``free`` (None: all); the final
    states and each round's fitness (R,)."""
    states = jax.vmap(lambda x: pattern.init(x, config, free))(jnp.asarray(starts))
    step = jax.jit(pattern.make_step(fitness, config))
    done = jax.jit(jax.vmap(lambda s: pattern.done(s, config)))
    history = []
    while not np.asarray(done(states)).all():
        states = step(states)
        history.append(np.asarray(states.f))
    return states, np.array(history)


def test_finds_an_oblique_valleys_minimum_and_never_worsens():
    starts = np.array([[0.5, 0.5, 0.5], [0.05, 0.95, 0.2]], np.float32)
    states, history = run(bowl, starts)
    np.testing.assert_allclose(np.asarray(states.x), np.tile(CENTRE, (2, 1)), atol=2e-3)
    assert (np.diff(history, axis=0) <= 0).all()
    np.testing.assert_allclose(np.asarray(states.start_f), np.asarray(bowl(jnp.asarray(starts))), rtol=1e-6)


def test_held_coordinates_stay_where_they_start_and_the_others_find_their_minimum_there():
    """The bowl with x0 held at 0.5: its minimum over x1, x2 there is x1 = 0.62 − (5.4 / 6.6)·0.19, x2 = 0.83."""
    starts = np.array([[0.5, 0.1, 0.1], [0.5, 0.9, 0.6]], np.float32)
    states, history = run(bowl, starts, free=np.array([False, True, True]))
    x = np.asarray(states.x)
    assert (x[:, 0] == 0.5).all()
    np.testing.assert_allclose(x[:, 1:], np.tile([0.62 - 5.4 / 6.6 * 0.19, 0.83], (2, 1)), atol=2e-3)
    assert (np.diff(history, axis=0) <= 0).all()


def test_descends_a_staircase_a_gradient_cannot():
    assert float(jnp.abs(jax.grad(lambda x: staircase(x[None])[0])(jnp.array([0.2, 0.3]))[1])) == 0.0
    states, _ = run(staircase, np.array([[0.2, 0.3]], np.float32))
    x = np.asarray(states.x)[0]
    assert abs(x[0] - 0.37) < 1e-3
    assert np.floor(x[1] * 200) / 200 == pytest.approx(0.55)


def test_a_start_at_the_minimum_stays_there():
    states, _ = run(bowl, np.asarray(CENTRE)[None])
    np.testing.assert_array_equal(np.asarray(states.x)[0], np.asarray(CENTRE))
    assert float(states.f[0]) == 0.0


def test_non_finite_fitness_never_becomes_the_point():
    states, history = run(holed, np.array([[0.6, 0.5, 0.5]], np.float32))
    assert np.isfinite(history).all()
    x = np.asarray(states.x)[0]
    assert x[0] >= 0.4 and abs(x[0] - 0.4) < 5e-3


def test_a_finished_search_is_frozen_while_another_runs():
    config = pattern.PatternConfig(rounds=200)
    states, _ = run(bowl, np.array([np.asarray(CENTRE), [0.9, 0.1, 0.1]], np.float32), config)
    rounds = np.asarray(states.rounds)
    assert rounds[0] < rounds[1]  # the start at the minimum stopped first: no round after its first improved
    assert rounds[0] == config.patience + 1


def test_stays_in_the_unit_cube():
    states, _ = run(lambda x: jnp.sum((x - 3.0) ** 2, axis=-1), np.full((1, 2), 0.5, np.float32))
    np.testing.assert_allclose(np.asarray(states.x), 1.0)


def test_float64():
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        states, _ = run(bowl, np.array([[0.5, 0.5, 0.5]], np.float64),
                        pattern.PatternConfig(rounds=400, smallest=1e-9, tolerance=0.0, patience=400))
        assert states.x.dtype == jnp.float64
        np.testing.assert_allclose(np.asarray(states.x)[0], np.asarray(CENTRE, np.float64), atol=1e-6)
    finally:
        jax.config.update("jax_enable_x64", previous)


@pytest.mark.parametrize("kwargs, field", [({"rounds": 0}, "rounds"), ({"patience": True}, "patience"),
                                           ({"scales": ()}, "scales"), ({"scales": (2.0,)}, "scales"),
                                           ({"step": 0.0}, "step"), ({"smallest": 0.5}, "smallest"),
                                           ({"tolerance": 1.0}, "tolerance")])
def test_config_validation(kwargs, field):
    with pytest.raises(InputError, match=field):
        pattern.PatternConfig(**kwargs)
