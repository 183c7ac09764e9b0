"""Cuckoo-search / particle-swarm hybrid minimiser (CS–PSO), ask/tell.

The paper minimises its fitted deviation curve f(v) with an "improved adaptive
Cuckoo–PSO" (§6, Fig. 12). Ours, on the swarm core (:mod:`axial_jax.optim.swarm`) like
:mod:`axial_jax.optim.pso`: a pure :class:`~axial_jax.optim.swarm.SwarmState` with no extra
fields, :func:`ask` proposes one batch, the caller evaluates it, :func:`tell` takes
the fitness back; everything works under ``jax.jit`` and ``jax.vmap`` (independent
runs, each with its own key).

The iterations alternate two phases, one batched evaluation each (ours):

* **PSO** (odd iterations): Eqs. 9-10 with the adaptive inertia of Eq. 14, the
  velocity clamped to ``v_max``, positions kept in the box; every move is taken.
* **Cuckoo** (even iterations, Yang & Deb 2009): each nest lays an egg by a Levy
  flight ``x + α·(x − gbest)·L(β)``, drawn by :func:`axial_jax.optim.levy.stable`
  (CMS, right on all of (0, 2]); a fraction ``p_a`` of the nests is discovered
  and proposes a biased random walk ``x + r·(x_j − x_k)`` between two other
  nests instead. Greedy: a candidate replaces its nest only if strictly better.

Non-finite fitness is +inf, so a diverged evaluation never becomes a best.
"""

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from axial_jax.errors import InputError
from axial_jax.optim import levy, swarm


@dataclass(frozen=True)
class CSPSOConfig:
    """CS–PSO hyperparameters; static (hashable) and validated at construction.

    Attributes:
      n_particles: nests = particles.
      max_iterations: evaluations per run (the first evaluates the initial nests).
      fit_target: stop a run when its best fitness <= this; None runs all iterations.
      c1, c2, w_max, w_min, v_max_fraction, bounds: the PSO phase, as in :class:`axial_jax.optim.pso.PSOConfig`.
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
        swarm.positive_integers(self, ("n_particles", "max_iterations"))
        if self.n_particles < 3:
            raise InputError(f"n_particles must be >= 3 (the random walk needs two other nests), "
                             f"got {self.n_particles}")
        swarm.finite_numbers(self, ("c1", "c2", "w_max", "w_min", "v_max_fraction", "levy_alpha", "levy_beta",
                                    "discovery") + (("fit_target",) if self.fit_target is not None else ()),
                             nonnegative=("c1", "c2", "w_min", "levy_alpha"))
        swarm.check_shared(self)
        if not 0 <= self.discovery <= 1:
            raise InputError(f"discovery must be in [0, 1], got {self.discovery}")


def init(key, lower, upper, config):
    """A fresh run: x ~ U(box), v ~ U(±v_max), every fitness +inf."""
    return swarm.init(key, lower, upper, config)


def done(state, config):
    """Whether this run has finished: converged or out of iterations."""
    return state.converged | (state.iteration >= config.max_iterations)


def _cuckoo_phase(iteration):
    """Iteration 0 evaluates the initial nests; then PSO (odd) and cuckoo (even) alternate."""
    return (iteration > 0) & (iteration % 2 == 0)


def ask(state, config):
    """Candidates (m, S) to evaluate next, and the state that remembers them."""
    key, key_r1, key_r2, key_levy, key_walk, key_pick, key_found = jax.random.split(state.key, 7)
    x = state.x
    m = x.shape[0]
    x_pso, v_pso = swarm.move(state, key_r1, key_r2, config)

    egg = levy.flight(key_levy, x, state.gbest_x, config.levy_alpha, config.levy_beta)
    # two other nests j != k, both != i: offsets from i in 1..m-1, the second skipping the first
    key_j, key_k = jax.random.split(key_pick)
    o1 = jax.random.randint(key_j, (m,), 1, m)
    o2 = jax.random.randint(key_k, (m,), 1, m - 1)
    o2 = jnp.where(o2 >= o1, o2 + 1, o2)
    j, k = (jnp.arange(m) + o1) % m, (jnp.arange(m) + o2) % m
    walk = x + jax.random.uniform(key_walk, (m, 1), x.dtype) * (x[j] - x[k])
    found = jax.random.uniform(key_found, (m, 1)) < config.discovery
    x_cuckoo = jnp.clip(jnp.where(found, walk, egg), state.lower, state.upper)

    cuckoo = _cuckoo_phase(state.iteration)
    first = state.iteration == 0
    candidates = jnp.where(first, x, jnp.where(cuckoo, x_cuckoo, x_pso))
    asked = state._replace(proposal_v=jnp.where(first | cuckoo, state.v, v_pso), key=key)
    return swarm.asked_unless_done(done(state, config), state, candidates, asked)


def tell(state, candidates, fitness, config):
    """Take the fitness (m,) of the asked candidates back into the run."""
    told, _ = swarm.record(state, candidates, fitness, greedy=_cuckoo_phase(state.iteration),
                           target=config.fit_target)
    return swarm.told_unless_done(done(state, config), state, told)


ALGORITHM = swarm.Algorithm(init, ask, tell, done)


def make_step(fitness_fn, config):
    """The jitted step ``(states, *args) -> states`` over stacked runs (leading axis R).

    ``fitness_fn(candidates, *args)`` maps (N, S) -> (N,) and is called once per step on all R*m candidates.
    """
    return swarm.make_step(ALGORITHM, fitness_fn, config)


def minimize(fitness_fn, key, lower, upper, config, n_repeats=1):
    """Minimise ``fitness_fn`` over the box with ``n_repeats`` independent runs in one jitted loop.

    ``fitness_fn`` maps (N, S) -> (N,) and must be hashable (a module-level function or a
    ``functools.partial`` of one over hashable arguments): it is a static argument.
    Returns the stacked final states (leading axis n_repeats).
    """
    return swarm.minimize(ALGORITHM, fitness_fn, key, lower, upper, config, n_repeats)
