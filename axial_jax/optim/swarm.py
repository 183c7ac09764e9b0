"""The swarm core that the PSO (:mod:`axial_jax.optim.pso`) and CS–PSO (:mod:`axial_jax.optim.cspso`) share.

A swarm is m particles in an S-dimensional box, an immutable :class:`SwarmState`
whose ``extra`` holds what one algorithm adds. An algorithm is four pure functions
``init, ask, tell, done`` (an :class:`Algorithm`) in the ask/tell style of
optax/evosax; this module holds what they have in common: the start, the PSO move
(Eqs. 9-10 with the adaptive inertia of Eq. 14), the keep-in-box, the NaN guard
and the personal/global best bookkeeping of a tell, the freeze of a finished run,
the checks of their configs, and the driver of R independent runs as one batch:
stacked on a leading axis, one step asks every run, evaluates all R·m candidates
in one call, and tells each run its own.
"""

import functools
import math
import numbers
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from axial_jax.errors import InputError
from axial_jax.model.finite import sanitize


class SwarmState(NamedTuple):
    """One run: m particles in an S-dimensional box, and the algorithm's own fields."""

    x: jax.Array  # (m, S) current positions
    v: jax.Array  # (m, S) current velocities
    f: jax.Array  # (m,) fitness at x
    pbest_x: jax.Array  # (m, S)
    pbest_f: jax.Array  # (m,)
    gbest_x: jax.Array  # (S,)
    gbest_f: jax.Array  # ()
    proposal_v: jax.Array  # (m, S) velocities of the pending candidates
    key: jax.Array  # PRNG key
    iteration: jax.Array  # () int32 tells so far
    converged: jax.Array  # () bool: reached the fit target
    iterations: jax.Array  # () int32 tells until done (== iteration until then)
    lower: jax.Array  # (S,)
    upper: jax.Array  # (S,)
    extra: object = ()  # the algorithm's own fields (a pytree; CS–PSO has none)


class Algorithm(NamedTuple):
    """An ask/tell optimiser's pure functions (hashable: a static argument)."""

    init: Callable  # (key, lower, upper, config) -> state
    ask: Callable  # (state, config) -> (candidates (m, S), state)
    tell: Callable  # (state, candidates, fitness, config) -> state
    done: Callable  # (state, config) -> bool


def positive_integers(config, names):
    """Raise InputError unless each named field of ``config`` is an integer >= 1."""
    for name in names:
        value = getattr(config, name)
        if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1:
            raise InputError(f"{name} must be a positive integer, got {value!r}")


def finite_numbers(config, names, nonnegative=()):
    """Raise InputError unless each named field is a finite real, and those in ``nonnegative`` >= 0."""
    for name in names:
        value = getattr(config, name)
        if not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(value):
            raise InputError(f"{name} must be a finite number, got {value!r}")
    for name in nonnegative:
        if getattr(config, name) < 0:
            raise InputError(f"{name} must be >= 0, got {getattr(config, name)}")


def check_shared(config):
    """Raise InputError unless the fields both swarms' configs share agree: w_min <= w_max,
    v_max_fraction > 0, levy_beta in (0, 2], bounds "clip" or "reflect"."""
    if config.w_min > config.w_max:
        raise InputError(f"w_min must be <= w_max, got w_min={config.w_min} > w_max={config.w_max}")
    if config.v_max_fraction <= 0:
        raise InputError(f"v_max_fraction must be > 0, got {config.v_max_fraction}")
    if not 0 < config.levy_beta <= 2:
        raise InputError(f"levy_beta must be in (0, 2], got {config.levy_beta}")
    if config.bounds not in ("clip", "reflect"):
        raise InputError(f"bounds must be 'clip' or 'reflect', got {config.bounds!r}")


def box(lower, upper):
    """The box as two 1-D float arrays of one dtype; values are checked when concrete."""
    lower, upper = jnp.asarray(lower), jnp.asarray(upper)
    dtype = jnp.result_type(lower, upper, float)
    lower, upper = lower.astype(dtype), upper.astype(dtype)
    if lower.ndim != 1 or lower.shape != upper.shape:
        raise InputError(
            f"lower and upper must be 1-D of one shape, got {lower.shape} and {upper.shape}")
    concrete = not isinstance(lower, jax.core.Tracer) and not isinstance(upper, jax.core.Tracer)
    if concrete and not np.all(np.asarray(lower) < np.asarray(upper)):
        raise InputError(f"the box needs lower < upper, got lower={lower} upper={upper}")
    return lower, upper


def init(key, lower, upper, config, extra=()) -> SwarmState:
    """A fresh swarm: x ~ U(box), v ~ U(±v_max), every fitness +inf; ``config`` needs
    ``n_particles`` and ``v_max_fraction``, ``extra`` is the algorithm's own fields."""
    lower, upper = box(lower, upper)
    shape = (config.n_particles, lower.shape[0])
    v_max = config.v_max_fraction * (upper - lower)
    key, key_x, key_v = jax.random.split(key, 3)
    x = jax.random.uniform(key_x, shape, lower.dtype, lower, upper)
    v = jax.random.uniform(key_v, shape, lower.dtype, -v_max, v_max)
    inf = jnp.full(config.n_particles, jnp.inf, lower.dtype)
    zero = jnp.zeros((), jnp.int32)
    return SwarmState(x=x, v=v, f=inf, pbest_x=x, pbest_f=inf, gbest_x=x[0], gbest_f=inf[0], proposal_v=v,
                      key=key, iteration=zero, converged=jnp.zeros((), bool), iterations=zero, lower=lower,
                      upper=upper, extra=extra)


def inertia(f, config):
    """Eq. 14: ω_min at the best current fitness, rising linearly to ω_max at the
    average, ω_max above it; statistics over finite fitness only."""
    finite = jnp.isfinite(f)
    n = jnp.maximum(jnp.sum(finite), 1)
    f_min = jnp.min(jnp.where(finite, f, jnp.inf))
    f_avg = jnp.sum(jnp.where(finite, f, 0) / n)  # divide first: no overflow
    span = f_avg - f_min
    ratio = jnp.where(span > 0, (f - f_min) / jnp.where(span > 0, span, 1), 0)
    w = config.w_min + (config.w_max - config.w_min) * jnp.clip(ratio, 0, 1)
    return jnp.where(finite & (f <= f_avg), w, config.w_max)


def keep_in_box(x, v, lower, upper, config):
    """Put positions back into the box by clipping (velocity zeroed) or by
    mirroring (velocity flipped, then clipped for steps wider than the box)."""
    below, above = x < lower, x > upper
    out = below | above
    if config.bounds == "reflect":
        x = jnp.where(below, 2 * lower - x, jnp.where(above, 2 * upper - x, x))
        v = jnp.where(out, -v, v)
    else:
        v = jnp.where(out, 0, v)
    return jnp.clip(x, lower, upper), v


def move(state: SwarmState, key_r1, key_r2, config):
    """Every particle's PSO move (Eqs. 9-10): positions and velocities, the velocity clamped to
    ``v_max`` and both kept in the box; ``key_r1``, ``key_r2`` draw the cognitive and social weights."""
    x, lower, upper = state.x, state.lower, state.upper
    v_max = config.v_max_fraction * (upper - lower)
    w = inertia(state.f, config)[:, None]
    r1 = jax.random.uniform(key_r1, x.shape, x.dtype)
    r2 = jax.random.uniform(key_r2, x.shape, x.dtype)
    v = w * state.v + config.c1 * r1 * (state.pbest_x - x) + config.c2 * r2 * (state.gbest_x - x)
    v = jnp.clip(v, -v_max, v_max)
    return keep_in_box(x + v, v, lower, upper, config)


def record(state: SwarmState, candidates, fitness, greedy, target):
    """The swarm told the fitness of its candidates: positions, the personal and global bests, the
    tell counter, and ``converged`` (gbest fitness <= ``target``; never when it is None).

    Non-finite fitness counts as +inf (:func:`axial_jax.model.finite.sanitize`), so it never becomes a
    best. A candidate replaces its particle's position, or where ``greedy`` (per particle, or one
    for all) only if strictly better; velocities become the pending ``proposal_v``. Returns the
    state and which particles' pbest improved.
    """
    candidates = jnp.asarray(candidates, state.x.dtype)
    fitness = sanitize(jnp.asarray(fitness, state.f.dtype))
    take = ~greedy | (fitness < state.f)
    x = jnp.where(take[:, None], candidates, state.x)
    f = jnp.where(take, fitness, state.f)
    improved = f < state.pbest_f
    pbest_x = jnp.where(improved[:, None], x, state.pbest_x)
    pbest_f = jnp.where(improved, f, state.pbest_f)
    best = jnp.argmin(pbest_f)
    better = pbest_f[best] < state.gbest_f
    gbest_x = jnp.where(better, pbest_x[best], state.gbest_x)
    gbest_f = jnp.where(better, pbest_f[best], state.gbest_f)
    iteration = state.iteration + 1
    converged = (gbest_f <= target) if target is not None else jnp.zeros((), bool)
    told = state._replace(x=x, v=state.proposal_v, f=f, pbest_x=pbest_x, pbest_f=pbest_f, gbest_x=gbest_x,
                          gbest_f=gbest_f, iteration=iteration, converged=converged, iterations=iteration)
    return told, improved


def _hold(finished, old, new):
    return jax.tree.map(lambda a, b: jnp.where(finished, a, b), old, new)


def asked_unless_done(finished, state, candidates, asked):
    """``(candidates, asked)``, or a finished run's current positions and its state as it is."""
    return jnp.where(finished, state.x, candidates), _hold(finished, state, asked)


def told_unless_done(finished, state, told):
    """``told``, or a finished run's state as it is but for its tell counter ``iteration``, which advances."""
    return _hold(finished, state._replace(iteration=state.iteration + 1), told)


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


def run(algorithm, fitness_fn, keys, lower, upper, config):
    """One independent run per key of ``keys`` (R,), in one jitted loop until every run is done;
    returns the stacked final states (leading axis R)."""
    lower, upper = box(lower, upper)
    return _run(algorithm, fitness_fn, config, keys, lower, upper)


def minimize(algorithm, fitness_fn, key, lower, upper, config, n_repeats=1):
    """:func:`run` with ``n_repeats`` keys split from ``key``."""
    lower, upper = box(lower, upper)
    if not isinstance(n_repeats, numbers.Integral) or isinstance(n_repeats, bool) or n_repeats < 1:
        raise InputError(f"n_repeats must be a positive integer, got {n_repeats!r}")
    return run(algorithm, fitness_fn, jax.random.split(key, n_repeats), lower, upper, config)
