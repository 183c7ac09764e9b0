"""Cuckoo-search / particle-swarm hybrid minimiser (CS–PSO), ask/tell.

The paper minimises its fitted deviation curve f(v) with an "improved adaptive
Cuckoo–PSO" (§6, Fig. 12). Ours, in the style of :mod:`axial_jax.pso`: a pure
:class:`CSPSOState`, :func:`ask` proposes one batch, the caller evaluates it,
:func:`tell` takes the fitness back; everything works under ``jax.jit`` and
``jax.vmap`` (independent runs, each with its own key).

The iterations alternate two phases, one batched evaluation each (ours):

* **PSO** (odd iterations): Eqs. 9-10 with the adaptive inertia of Eq. 14, the
  velocity clamped to ``v_max``, positions kept in the box; every move is taken.
* **Cuckoo** (even iterations, Yang & Deb 2009): each nest lays an egg by a Levy
  flight ``x + α·(x − gbest)·L(β)``, drawn by :func:`axial_jax.levy.stable`
  (CMS, right on all of (0, 2]); a fraction ``p_a`` of the nests is discovered
  and proposes a biased random walk ``x + r·(x_j − x_k)`` between two other
  nests instead. Greedy: a candidate replaces its nest only if strictly better.

Non-finite fitness is +inf, so a diverged evaluation never becomes a best.
"""

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from axial_jax import levy, runs
from axial_jax.errors import InputError
from axial_jax.fitness import sanitize
from axial_jax.pso import box, fresh, inertia, keep_in_box


@dataclass(frozen=True)
class CSPSOConfig:
    """CS–PSO hyperparameters; static (hashable) and validated at construction.

    Attributes:
      n_particles: nests = particles.
      max_iterations: evaluations per run (the first evaluates the initial nests).
      fit_target: stop a run when its best fitness <= this; None runs all iterations.
      c1, c2, w_max, w_min, v_max_fraction, bounds: the PSO phase, as in :class:`axial_jax.pso.PSOConfig`.
      levy_alpha: α, Levy step scale relative to the distance to gbest (Yang & Deb: 0.01).
      levy_beta: β, stability index in (0, 2] (Yang & Deb: 1.5).
      discovery: p_a, fraction of nests discovered each cuckoo phase (Yang & Deb: 0.25).
    """

    n_particles: int = 30
    max_iterations: int = 60
    fit_target: float | None = None
    c1: float = 2.0
    c2: float = 2.0
    w_max: float = 1.2
    w_min: float = 0.2
    v_max_fraction: float = 0.2
    levy_alpha: float = 0.01
    levy_beta: float = 1.5
    discovery: float = 0.25
    bounds: str = "clip"

    def __post_init__(self):
        for name in ("n_particles", "max_iterations"):
            value = getattr(self, name)
            if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1:
                raise InputError(f"{name} must be a positive integer, got {value!r}")
        if self.n_particles < 3:
            raise InputError(f"n_particles must be >= 3 (the random walk needs two other nests), "
                             f"got {self.n_particles}")
        names = ("c1", "c2", "w_max", "w_min", "v_max_fraction", "levy_alpha", "levy_beta", "discovery")
        if self.fit_target is not None:
            names += ("fit_target",)
        for name in names:
            value = getattr(self, name)
            if not isinstance(value, numbers.Real) or isinstance(value, bool) or not math.isfinite(value):
                raise InputError(f"{name} must be a finite number, got {value!r}")
        for name in ("c1", "c2", "w_min", "levy_alpha"):
            if getattr(self, name) < 0:
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.w_min > self.w_max:
            raise InputError(f"w_min must be <= w_max, got w_min={self.w_min} > w_max={self.w_max}")
        if self.v_max_fraction <= 0:
            raise InputError(f"v_max_fraction must be > 0, got {self.v_max_fraction}")
        if not 0 < self.levy_beta <= 2:
            raise InputError(f"levy_beta must be in (0, 2], got {self.levy_beta}")
        if not 0 <= self.discovery <= 1:
            raise InputError(f"discovery must be in [0, 1], got {self.discovery}")
        if self.bounds not in ("clip", "reflect"):
            raise InputError(f"bounds must be 'clip' or 'reflect', got {self.bounds!r}")


class CSPSOState(NamedTuple):
    """One run: m nests (particles) in an S-dimensional box."""

    x: jax.Array  # (m, S) positions
    v: jax.Array  # (m, S) velocities
    f: jax.Array  # (m,) fitness at x
    pbest_x: jax.Array  # (m, S)
    pbest_f: jax.Array  # (m,)
    gbest_x: jax.Array  # (S,)
    gbest_f: jax.Array  # ()
    proposal_v: jax.Array  # (m, S) velocities of the pending PSO candidates
    key: jax.Array  # PRNG key
    iteration: jax.Array  # () int32 tells so far
    converged: jax.Array  # () bool
    iterations: jax.Array  # () int32 tells until done
    lower: jax.Array  # (S,)
    upper: jax.Array  # (S,)


def init(key, lower, upper, config):
    """A fresh run: x ~ U(box), v ~ U(±v_max), every fitness +inf."""
    return CSPSOState(**fresh(key, lower, upper, config))


def done(state, config):
    """Whether this run has finished: converged or out of iterations."""
    return state.converged | (state.iteration >= config.max_iterations)


def _cuckoo_phase(iteration):
    """Iteration 0 evaluates the initial nests; then PSO (odd) and cuckoo (even) alternate."""
    return (iteration > 0) & (iteration % 2 == 0)


def ask(state, config):
    """Candidates (m, S) to evaluate next, and the state that remembers them."""
    key, key_r1, key_r2, key_levy, key_walk, key_pick, key_found = jax.random.split(state.key, 7)
    x, lower, upper = state.x, state.lower, state.upper
    m = x.shape[0]
    v_max = config.v_max_fraction * (upper - lower)

    w = inertia(state.f, config)[:, None]
    r1 = jax.random.uniform(key_r1, x.shape, x.dtype)
    r2 = jax.random.uniform(key_r2, x.shape, x.dtype)
    v_pso = w * state.v + config.c1 * r1 * (state.pbest_x - x) + config.c2 * r2 * (state.gbest_x - x)
    v_pso = jnp.clip(v_pso, -v_max, v_max)
    x_pso, v_pso = keep_in_box(x + v_pso, v_pso, lower, upper, config)

    step = levy.stable(key_levy, config.levy_beta, x.shape, x.dtype)
    egg = x + config.levy_alpha * (x - state.gbest_x) * step
    # two other nests j != k, both != i: offsets from i in 1..m-1, the second skipping the first
    key_j, key_k = jax.random.split(key_pick)
    o1 = jax.random.randint(key_j, (m,), 1, m)
    o2 = jax.random.randint(key_k, (m,), 1, m - 1)
    o2 = jnp.where(o2 >= o1, o2 + 1, o2)
    j, k = (jnp.arange(m) + o1) % m, (jnp.arange(m) + o2) % m
    walk = x + jax.random.uniform(key_walk, (m, 1), x.dtype) * (x[j] - x[k])
    found = jax.random.uniform(key_found, (m, 1)) < config.discovery
    x_cuckoo = jnp.clip(jnp.where(found, walk, egg), lower, upper)

    cuckoo = _cuckoo_phase(state.iteration)
    first = state.iteration == 0
    candidates = jnp.where(first, x, jnp.where(cuckoo, x_cuckoo, x_pso))
    asked = state._replace(proposal_v=jnp.where(first | cuckoo, state.v, v_pso), key=key)
    finished = done(state, config)
    return (jnp.where(finished, x, candidates),
            jax.tree.map(lambda old, new: jnp.where(finished, old, new), state, asked))


def tell(state, candidates, fitness, config):
    """Take the fitness (m,) of the asked candidates back into the run."""
    candidates = jnp.asarray(candidates, state.x.dtype)
    fitness = sanitize(jnp.asarray(fitness, state.f.dtype))
    take = ~_cuckoo_phase(state.iteration) | (fitness < state.f)
    x, f, _, pbest_x, pbest_f, gbest_x, gbest_f = runs.record(state, take, candidates, fitness)
    iteration = state.iteration + 1
    converged = (gbest_f <= config.fit_target) if config.fit_target is not None else jnp.zeros((), bool)
    told = state._replace(x=x, v=state.proposal_v, f=f, pbest_x=pbest_x, pbest_f=pbest_f, gbest_x=gbest_x,
                          gbest_f=gbest_f, iteration=iteration, converged=converged, iterations=iteration)
    return runs.unless_done(ALGORITHM, config, state, told)


ALGORITHM = runs.Algorithm(init, ask, tell, done)


def make_step(fitness_fn, config):
    """The jitted step ``(states, *args) -> states`` over stacked runs (leading axis R).

    ``fitness_fn(candidates, *args)`` maps (N, S) -> (N,) and is called once per step on all R*m candidates.
    """
    return runs.make_step(ALGORITHM, fitness_fn, config)


def minimize(fitness_fn, key, lower, upper, config, n_repeats=1):
    """Minimise ``fitness_fn`` over the box with ``n_repeats`` independent runs in one jitted loop.

    ``fitness_fn`` maps (N, S) -> (N,) and must be hashable (a module-level function or a
    ``functools.partial`` of one over hashable arguments): it is a static argument.
    Returns the stacked final states (leading axis n_repeats).
    """
    lower, upper = box(lower, upper)
    return runs.minimize(ALGORITHM, fitness_fn, key, lower, upper, config, n_repeats)
