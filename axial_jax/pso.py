"""Adaptive particle swarm optimisation with a Levy-flight neighbourhood search.

A generic box-constrained minimiser in the ask/tell style of optax/evosax: the
swarm is an immutable :class:`SwarmState`, :func:`ask` proposes one batch of
candidates, the caller evaluates them, :func:`tell` takes the fitness back. All
functions are pure and work under ``jax.jit`` and ``jax.vmap`` (independent
repeats, each with its own key and its own convergence).

Per particle the paper moves by Eqs. 9-10 (velocity and position, velocity
clamped to ``v_max``), with the fitness-based adaptive inertia of Eq. 14, and a
particle stuck in a local optimum searches its neighbourhood by a Levy flight
(Eqs. 11-13) with greedy acceptance.

Our choice for the Levy flight: to keep exactly ONE batched evaluation per
iteration, a particle whose pbest has not improved for ``levy_patience``
consecutive evaluations proposes its Levy candidate *instead of* a PSO move that
iteration. The candidate replaces the particle's position only if its fitness is
strictly lower than the particle's current fitness (the velocity is kept); either
way the particle's stall counter resets, so it returns to PSO moves.

Non-finite fitness (NaN, ±inf) is treated as +inf, so it never becomes a pbest
or the gbest.
"""

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import levy, runs
from axial_jax.errors import InputError
from axial_jax.fitness import sanitize


@dataclass(frozen=True)
class PSOConfig:
    """Swarm hyperparameters; static (hashable) and validated at construction."""

    n_particles: int = 100
    max_iterations: int = 100
    fit_target: float = 0.1  # stop when gbest fitness <= this
    c1: float = 2.0
    c2: float = 2.0
    w_max: float = 1.2
    w_min: float = 0.2
    v_max_fraction: float = 0.2  # v_max per dimension as a fraction of the box width (ours)
    levy_alpha0: float = 0.01  # α0, Levy step scale
    levy_beta: float = 2.0  # β, stability index in (0, 2]
    levy_patience: int = 3  # evaluations without pbest improvement before 'stuck' (ours)
    bounds: str = "clip"  # "clip" or "reflect"
    stall_iterations: int | None = None  # stop a swarm whose gbest improved by < stall_tolerance for this
    # many tells (None: never; the identification's default turns it on)
    stall_tolerance: float = 1e-3  # relative improvement of the gbest fitness that counts as progress

    def __post_init__(self):
        for name in ("n_particles", "max_iterations", "levy_patience", "stall_iterations"):
            value = getattr(self, name)
            if name == "stall_iterations" and value is None:
                continue
            if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1:
                raise InputError(f"{name} must be a positive integer, got {value!r}")
        for name in ("fit_target", "c1", "c2", "w_max", "w_min", "v_max_fraction",
                     "levy_alpha0", "levy_beta", "stall_tolerance"):
            value = getattr(self, name)
            if (not isinstance(value, numbers.Real) or isinstance(value, bool)
                    or not math.isfinite(value)):
                raise InputError(f"{name} must be a finite number, got {value!r}")
        for name in ("c1", "c2", "levy_alpha0"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.w_min < 0:
            raise InputError(f"w_min must be >= 0, got {self.w_min}")
        if self.w_min > self.w_max:
            raise InputError(f"w_min must be <= w_max, got w_min={self.w_min} > w_max={self.w_max}")
        if self.v_max_fraction <= 0:
            raise InputError(f"v_max_fraction must be > 0, got {self.v_max_fraction}")
        if not 0 < self.levy_beta <= 2:
            raise InputError(f"levy_beta must be in (0, 2], got {self.levy_beta}")
        if self.bounds not in ("clip", "reflect"):
            raise InputError(f"bounds must be 'clip' or 'reflect', got {self.bounds!r}")
        if not 0 <= self.stall_tolerance < 1:
            raise InputError(f"stall_tolerance must be in [0, 1), got {self.stall_tolerance}")


STOP_REASONS = ("running", "fit_target", "stall", "max_iterations")
"""Why a swarm stopped, by the code :func:`stop_reason` returns."""


class SwarmState(NamedTuple):
    """One swarm: m particles in an S-dimensional box."""

    x: jax.Array  # (m, S) current positions
    v: jax.Array  # (m, S) current velocities
    f: jax.Array  # (m,) current fitness
    pbest_x: jax.Array  # (m, S)
    pbest_f: jax.Array  # (m,)
    gbest_x: jax.Array  # (S,)
    gbest_f: jax.Array  # ()
    stall: jax.Array  # (m,) int32 evaluations since pbest improved
    levy: jax.Array  # (m,) bool: the candidates last asked were Levy candidates
    proposal_v: jax.Array  # (m, S) velocities of the pending PSO candidates
    key: jax.Array  # PRNG key
    iteration: jax.Array  # () int32 number of tells so far
    converged: jax.Array  # () bool
    iterations: jax.Array  # () int32 tells until done (== iteration until then)
    lower: jax.Array  # (S,)
    upper: jax.Array  # (S,)
    target: jax.Array  # () fit target of this swarm (the config's, or one set per run, e.g. a noise floor)
    mark: jax.Array  # () gbest fitness at the last improvement by more than stall_tolerance
    since: jax.Array  # () int32 tells since then
    stalled: jax.Array  # () bool: stopped by the stall rule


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


def fresh(key, lower, upper, config) -> dict:
    """The fields every swarm starts with: x ~ U(box), v ~ U(±v_max), every fitness +inf.

    ``config`` needs ``n_particles`` and ``v_max_fraction``; CS–PSO starts the same way.
    """
    lower, upper = box(lower, upper)
    shape = (config.n_particles, lower.shape[0])
    v_max = config.v_max_fraction * (upper - lower)
    key, key_x, key_v = jax.random.split(key, 3)
    x = jax.random.uniform(key_x, shape, lower.dtype, lower, upper)
    v = jax.random.uniform(key_v, shape, lower.dtype, -v_max, v_max)
    inf = jnp.full(config.n_particles, jnp.inf, lower.dtype)
    zero = jnp.zeros((), jnp.int32)
    return dict(x=x, v=v, f=inf, pbest_x=x, pbest_f=inf, gbest_x=x[0], gbest_f=inf[0], proposal_v=v, key=key,
                iteration=zero, converged=jnp.zeros((), bool), iterations=zero, lower=lower, upper=upper)


def init(key, lower, upper, config):
    """A fresh swarm: x ~ U(box), v ~ U(±v_max), every fitness +inf."""
    start = fresh(key, lower, upper, config)
    dtype = start["f"].dtype
    return SwarmState(**start, stall=jnp.zeros(config.n_particles, jnp.int32),
                      levy=jnp.zeros(config.n_particles, bool), target=jnp.asarray(config.fit_target, dtype),
                      mark=jnp.asarray(jnp.inf, dtype), since=jnp.zeros((), jnp.int32),
                      stalled=jnp.zeros((), bool))


def done(state, config):
    """Whether this swarm has finished: converged, stalled or out of iterations."""
    return state.converged | state.stalled | (state.iteration >= config.max_iterations)


def stop_reason(state, config):
    """Index into :data:`STOP_REASONS` of why each swarm stopped (0 while it runs)."""
    capped = state.iteration >= config.max_iterations
    return jnp.where(state.converged, 1, jnp.where(state.stalled, 2, jnp.where(capped, 3, 0)))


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


def ask(state, config):
    """Candidates (m, S) to evaluate next, and the state that remembers them.

    On iteration 0 the candidates are the initial positions; afterwards each
    particle proposes a PSO move (Eqs. 9-10), or a Levy candidate (Eqs. 11-13) if
    it is stuck. A finished swarm proposes its current positions and stays as is.
    """
    key, key_r1, key_r2, key_levy = jax.random.split(state.key, 4)
    x, v, lower, upper = state.x, state.v, state.lower, state.upper
    v_max = config.v_max_fraction * (upper - lower)

    w = inertia(state.f, config)[:, None]
    r1 = jax.random.uniform(key_r1, x.shape, x.dtype)
    r2 = jax.random.uniform(key_r2, x.shape, x.dtype)
    v_pso = (w * v + config.c1 * r1 * (state.pbest_x - x)
             + config.c2 * r2 * (state.gbest_x - x))
    v_pso = jnp.clip(v_pso, -v_max, v_max)
    x_pso, v_pso = keep_in_box(x + v_pso, v_pso, lower, upper, config)

    step = levy.stable(key_levy, config.levy_beta, x.shape, x.dtype)
    x_levy = jnp.clip(x + config.levy_alpha0 * (x - state.gbest_x) * step, lower, upper)

    first = state.iteration == 0  # stall is 0 then, so no particle is stuck
    stuck = state.stall >= config.levy_patience
    moving = ~stuck[:, None] & ~first
    candidates = jnp.where(stuck[:, None], x_levy, jnp.where(moving, x_pso, x))
    asked = state._replace(
        levy=stuck, proposal_v=jnp.where(moving, v_pso, v), key=key)
    finished = done(state, config)
    return (jnp.where(finished, x, candidates),
            jax.tree.map(lambda old, new: jnp.where(finished, old, new), state, asked))


def tell(state, candidates, fitness, config):
    """Take the fitness (m,) of the asked candidates back into the swarm.

    PSO candidates become the new positions; a Levy candidate only if it is
    strictly better than its particle's current position. A finished swarm is
    left unchanged except for the tell counter ``iteration``.
    """
    candidates = jnp.asarray(candidates, state.x.dtype)
    fitness = sanitize(jnp.asarray(fitness, state.f.dtype))
    take = ~state.levy | (fitness < state.f)
    x, f, improved, pbest_x, pbest_f, gbest_x, gbest_f = runs.record(state, take, candidates, fitness)
    iteration = state.iteration + 1
    progress = gbest_f < state.mark * (1 - config.stall_tolerance)
    since = jnp.where(progress, 0, state.since + 1)
    told = state._replace(
        x=x, v=state.proposal_v, f=f, pbest_x=pbest_x, pbest_f=pbest_f,
        gbest_x=gbest_x, gbest_f=gbest_f,
        stall=jnp.where(improved | state.levy, 0, state.stall + 1),
        iteration=iteration, converged=gbest_f <= state.target,
        iterations=iteration, mark=jnp.where(progress, gbest_f, state.mark), since=since,
        stalled=(since >= config.stall_iterations) if config.stall_iterations else state.stalled)
    return runs.unless_done(ALGORITHM, config, state, told)


ALGORITHM = runs.Algorithm(init, ask, tell, done)


def make_step(fitness_fn, config):
    """The jitted step ``(states, *args) -> states`` over stacked swarms (leading
    axis R), for a caller running its own host loop (progress bar, history).

    ``fitness_fn(candidates, *args)`` maps (N, S) -> (N,) and is called once per
    step on all R*m candidates. Compilations are cached per (fitness_fn, config,
    shapes), so pass an equal (hashable) fitness_fn to reuse one.
    """
    return runs.make_step(ALGORITHM, fitness_fn, config)


def minimize(fitness_fn, key, lower, upper, config, n_repeats=1):
    """Minimise ``fitness_fn`` over the box [lower, upper] with ``n_repeats``
    independent swarms (keys split from ``key``), all in one jitted while loop.

    ``fitness_fn`` maps (N, S) -> (N,); it is called once per iteration on the
    flattened (n_repeats*m, S) batch. Returns the stacked final states (leading
    axis n_repeats).
    """
    lower, upper = box(lower, upper)
    return runs.minimize(ALGORITHM, fitness_fn, key, lower, upper, config, n_repeats)
