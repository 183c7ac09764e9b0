"""Adaptive particle swarm optimisation with a Levy-flight neighbourhood search.

A generic box-constrained minimiser in the ask/tell style of optax/evosax, on the
swarm core (:mod:`axial_jax.optim.swarm`): the swarm is an immutable
:class:`~axial_jax.optim.swarm.SwarmState` whose ``extra`` is a :class:`PSOExtra`,
:func:`ask` proposes one batch of candidates, the caller evaluates them, :func:`tell`
takes the fitness back. All functions are pure and work under ``jax.jit`` and
``jax.vmap`` (independent repeats, each with its own key and its own convergence).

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

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from axial_jax.errors import InputError
from axial_jax.optim import levy, swarm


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
        swarm.positive_integers(self, ("n_particles", "max_iterations", "levy_patience")
                                + (("stall_iterations",) if self.stall_iterations is not None else ()))
        swarm.finite_numbers(self, ("fit_target", "c1", "c2", "w_max", "w_min", "v_max_fraction",
                                    "levy_alpha0", "levy_beta", "stall_tolerance"),
                             nonnegative=("c1", "c2", "levy_alpha0", "w_min"))
        swarm.check_shared(self)
        if not 0 <= self.stall_tolerance < 1:
            raise InputError(f"stall_tolerance must be in [0, 1), got {self.stall_tolerance}")


STOP_REASONS = ("running", "fit_target", "stall", "max_iterations")
"""Why a swarm stopped, by the code :func:`stop_reason` returns."""


class PSOExtra(NamedTuple):
    """The PSO's own fields of a swarm: its Levy-flight trigger and its stop rules."""

    stall: jax.Array  # (m,) int32 evaluations since pbest improved
    levy: jax.Array  # (m,) bool: the candidates last asked were Levy candidates
    target: jax.Array  # () fit target of this swarm (the config's, or one set per run, e.g. a noise floor)
    mark: jax.Array  # () gbest fitness at the last improvement by more than stall_tolerance
    since: jax.Array  # () int32 tells since then
    stalled: jax.Array  # () bool: stopped by the stall rule


def init(key, lower, upper, config):
    """A fresh swarm: x ~ U(box), v ~ U(±v_max), every fitness +inf."""
    start = swarm.init(key, lower, upper, config)
    dtype = start.f.dtype
    return start._replace(extra=PSOExtra(
        stall=jnp.zeros(config.n_particles, jnp.int32), levy=jnp.zeros(config.n_particles, bool),
        target=jnp.asarray(config.fit_target, dtype), mark=jnp.asarray(jnp.inf, dtype),
        since=jnp.zeros((), jnp.int32), stalled=jnp.zeros((), bool)))


def done(state, config):
    """Whether this swarm has finished: converged, stalled or out of iterations."""
    return state.converged | state.extra.stalled | (state.iteration >= config.max_iterations)


def stop_reason(state, config):
    """Index into :data:`STOP_REASONS` of why each swarm stopped (0 while it runs)."""
    capped = state.iteration >= config.max_iterations
    return jnp.where(state.converged, 1, jnp.where(state.extra.stalled, 2, jnp.where(capped, 3, 0)))


def ask(state, config):
    """Candidates (m, S) to evaluate next, and the state that remembers them.

    On iteration 0 the candidates are the initial positions; afterwards each
    particle proposes a PSO move (Eqs. 9-10), or a Levy candidate (Eqs. 11-13) if
    it is stuck. A finished swarm proposes its current positions and stays as is.
    """
    key, key_r1, key_r2, key_levy = jax.random.split(state.key, 4)
    x_pso, v_pso = swarm.move(state, key_r1, key_r2, config)
    x_levy = jnp.clip(levy.flight(key_levy, state.x, state.gbest_x, config.levy_alpha0, config.levy_beta),
                      state.lower, state.upper)

    first = state.iteration == 0  # stall is 0 then, so no particle is stuck
    stuck = state.extra.stall >= config.levy_patience
    moving = ~stuck[:, None] & ~first
    candidates = jnp.where(stuck[:, None], x_levy, jnp.where(moving, x_pso, state.x))
    asked = state._replace(proposal_v=jnp.where(moving, v_pso, state.v), key=key,
                           extra=state.extra._replace(levy=stuck))
    return swarm.asked_unless_done(done(state, config), state, candidates, asked)


def tell(state, candidates, fitness, config):
    """Take the fitness (m,) of the asked candidates back into the swarm.

    PSO candidates become the new positions; a Levy candidate only if it is
    strictly better than its particle's current position. A finished swarm is
    left unchanged except for the tell counter ``iteration``.
    """
    extra = state.extra
    told, improved = swarm.record(state, candidates, fitness, greedy=extra.levy, target=extra.target)
    progress = told.gbest_f < extra.mark * (1 - config.stall_tolerance)
    since = jnp.where(progress, 0, extra.since + 1)
    told = told._replace(extra=extra._replace(
        stall=jnp.where(improved | extra.levy, 0, extra.stall + 1),
        mark=jnp.where(progress, told.gbest_f, extra.mark), since=since,
        stalled=(since >= config.stall_iterations) if config.stall_iterations else extra.stalled))
    return swarm.told_unless_done(done(state, config), state, told)


ALGORITHM = swarm.Algorithm(init, ask, tell, done)


def make_step(fitness_fn, config):
    """The jitted step ``(states, *args) -> states`` over stacked swarms (leading
    axis R), for a caller running its own host loop (progress bar, history).

    ``fitness_fn(candidates, *args)`` maps (N, S) -> (N,) and is called once per
    step on all R*m candidates. Compilations are cached per (fitness_fn, config,
    shapes), so pass an equal (hashable) fitness_fn to reuse one.
    """
    return swarm.make_step(ALGORITHM, fitness_fn, config)


def minimize(fitness_fn, key, lower, upper, config, n_repeats=1):
    """Minimise ``fitness_fn`` over the box [lower, upper] with ``n_repeats``
    independent swarms (keys split from ``key``), all in one jitted while loop.

    ``fitness_fn`` maps (N, S) -> (N,); it is called once per iteration on the
    flattened (n_repeats*m, S) batch. Returns the stacked final states (leading
    axis n_repeats).
    """
    return swarm.minimize(ALGORITHM, fitness_fn, key, lower, upper, config, n_repeats)
