"""Independent runs of an ask/tell optimiser as one batch.

An :class:`Algorithm` is its four pure functions (``init``, ``ask``, ``tell``,
``done``) over a state with the swarm fields ``x, f, pbest_x, pbest_f, gbest_x,
gbest_f, iteration``. R runs are stacked on a leading axis; one step asks every
run, evaluates all R·m candidates in one call, and tells each run its own.
"""

import functools
import numbers
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from axial_jax.errors import InputError


class Algorithm(NamedTuple):
    """An ask/tell optimiser's pure functions (hashable: a static argument)."""

    init: Callable  # (key, lower, upper, config) -> state
    ask: Callable  # (state, config) -> (candidates (m, S), state)
    tell: Callable  # (state, candidates, fitness, config) -> state
    done: Callable  # (state, config) -> bool


def record(state, take, candidates, fitness):
    """Positions and fitness after an evaluation, with the personal and global bests.

    ``fitness`` must already be sanitised (:func:`axial_jax.fitness.sanitize`: non-finite
    is +inf, so it never becomes a best); ``take`` marks the candidates that replace
    their particle's position. Returns ``(x, f, improved, pbest_x, pbest_f, gbest_x, gbest_f)``.
    """
    x = jnp.where(take[:, None], candidates, state.x)
    f = jnp.where(take, fitness, state.f)
    improved = f < state.pbest_f
    pbest_x = jnp.where(improved[:, None], x, state.pbest_x)
    pbest_f = jnp.where(improved, f, state.pbest_f)
    best = jnp.argmin(pbest_f)
    better = pbest_f[best] < state.gbest_f
    gbest_x = jnp.where(better, pbest_x[best], state.gbest_x)
    gbest_f = jnp.where(better, pbest_f[best], state.gbest_f)
    return x, f, improved, pbest_x, pbest_f, gbest_x, gbest_f


def unless_done(algorithm, config, state, told):
    """``told``, or ``state`` frozen (its tell counter still advancing) if the run was done."""
    frozen = state._replace(iteration=state.iteration + 1)
    finished = algorithm.done(state, config)
    return jax.tree.map(lambda old, new: jnp.where(finished, old, new), frozen, told)


def _step(algorithm, fitness_fn, config, states, *args):
    """One ask -> evaluate -> tell over stacked runs; ``args`` go on to ``fitness_fn``."""
    candidates, states = jax.vmap(functools.partial(algorithm.ask, config=config))(states)
    runs, m, dims = candidates.shape
    fitness = fitness_fn(candidates.reshape(runs * m, dims), *args).reshape(runs, m)
    return jax.vmap(functools.partial(algorithm.tell, config=config))(states, candidates, fitness)


_step_jit = jax.jit(_step, static_argnums=(0, 1, 2))


def make_step(algorithm, fitness_fn, config):
    """The jitted step ``(states, *args) -> states`` over stacked runs (leading axis R).

    ``fitness_fn(candidates, *args)`` maps (N, S) -> (N,). Compilations are cached
    per (algorithm, fitness_fn, config, shapes): pass an equal, hashable fitness_fn
    (and data through ``args``) to reuse one.
    """
    return functools.partial(_step_jit, algorithm, fitness_fn, config)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _run(algorithm, fitness_fn, config, keys, lower, upper):
    states = jax.vmap(lambda key: algorithm.init(key, lower, upper, config))(keys)
    return lax.while_loop(lambda s: ~jnp.all(jax.vmap(lambda one: algorithm.done(one, config))(s)),
                          functools.partial(_step, algorithm, fitness_fn, config), states)


def minimize(algorithm, fitness_fn, key, lower, upper, config, n_repeats=1):
    """R = ``n_repeats`` independent runs (keys split from ``key``) in one jitted loop
    until every run is done; returns the stacked final states."""
    if not isinstance(n_repeats, numbers.Integral) or isinstance(n_repeats, bool) or n_repeats < 1:
        raise InputError(f"n_repeats must be a positive integer, got {n_repeats!r}")
    return _run(algorithm, fitness_fn, config, jax.random.split(key, n_repeats), lower, upper)
