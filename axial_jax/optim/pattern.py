"""A batched pattern search: the local finish after a swarm, where the objective has steps a gradient cannot see.

Each round asks, of one point in the unit cube, every coordinate moved by ± its step at several scales, and the
move that joins each coordinate's best of the round before (a pattern move, Hooke–Jeeves): one batch of
``2·len(scales)·S + 1`` candidates, evaluated together. :func:`tell` keeps the best candidate where it improves,
and halves the step of every coordinate none of whose moves improved. A layer's rupture on a recording is such
a step: the force drops within one sample, and moving the drop by a sample changes the fit in jumps a derivative
does not see, while a move along a coordinate does.

Pure functions over :class:`State` (``init``, ``ask``, ``tell``, ``done``), for ``jax.jit`` and ``jax.vmap``
over independent points; :func:`make_step` runs rounds of a batch of them as the swarm's step runs swarms. Non-finite
fitness counts as +inf, so it never becomes the point.
"""

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from axial_jax.errors import InputError
from axial_jax.model.finite import sanitize
from axial_jax.optim import swarm


@dataclass(frozen=True)
class PatternConfig:
    """The search's hyperparameters (static, validated at construction).

    Attributes:
      rounds: batches evaluated at the most.
      step: each coordinate's first step, a share of its box (the unit cube's side).
      scales: the moves asked per coordinate and sign, as multiples of its step.
      smallest: the search stops once every step is below this.
      tolerance: … or once a round improves the fitness by less than this share of it, ``patience`` rounds running.
      patience: see ``tolerance``.
    """

    rounds: int = 40
    step: float = 0.02
    scales: tuple = (1.0, 0.5, 0.25, 0.125)
    smallest: float = 1e-4
    tolerance: float = 1e-4
    patience: int = 5

    def __post_init__(self):
        for name in ("rounds", "patience"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"pattern search {name} must be a positive integer, got {value!r}")
        object.__setattr__(self, "scales", tuple(float(s) for s in self.scales))
        if not self.scales or not all(0 < s <= 1 for s in self.scales):
            raise InputError(f"pattern search scales must be in (0, 1], got {self.scales!r}")
        if not 0 < self.step <= 1:
            raise InputError(f"pattern search step must be in (0, 1], got {self.step!r}")
        if not 0 < self.smallest < self.step:
            raise InputError(f"pattern search smallest must be in (0, step), got {self.smallest!r}")
        if not 0 <= self.tolerance < 1:
            raise InputError(f"pattern search tolerance must be in [0, 1), got {self.tolerance!r}")

    def candidates(self, dims: int) -> int:
        """Candidates per round in ``dims`` dimensions."""
        return 2 * len(self.scales) * dims + 1


class State(NamedTuple):
    """One point's search: where it is, its fitness, each coordinate's step and the pattern move to try next."""

    x: jnp.ndarray  # (S,) in the unit cube
    f: jnp.ndarray  # ()
    step: jnp.ndarray  # (S,)
    lead: jnp.ndarray  # (S,) each coordinate's best move of the last round (0 where none improved)
    rounds: jnp.ndarray  # () int32 rounds told
    quiet: jnp.ndarray  # () int32 rounds running that improved by less than the tolerance
    start_f: jnp.ndarray  # () the start's fitness (+inf until the first round has told it)


def init(x, config: PatternConfig, free=None) -> State:
    """The search from ``x`` (S,), its fitness not yet known: the first round's pattern move is ``x`` itself.
    ``free`` (S,) bool: the coordinates it moves (None: all); the others keep a step of zero, so stay where they
    start."""
    x = jnp.asarray(x)
    inf = jnp.asarray(jnp.inf, x.dtype)
    step = jnp.full(x.shape, config.step, x.dtype)
    step = step if free is None else jnp.where(jnp.asarray(free, bool), step, 0.0)
    return State(x, inf, step, jnp.zeros_like(x), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), inf)


def _moves(state: State, config: PatternConfig):
    """(2·len(scales)·S, S) coordinate moves, coordinate-major: each coordinate's + and − at every scale."""
    dims = state.x.shape[-1]
    signed = jnp.asarray([s * sign for s in config.scales for sign in (1.0, -1.0)], state.x.dtype)
    per = signed[None, :] * state.step[:, None]  # (S, 2·scales)
    eye = jnp.eye(dims, dtype=state.x.dtype)
    return (per[:, :, None] * eye[:, None, :]).reshape(-1, dims)


def ask(state: State, config: PatternConfig):
    """(m, S) candidates of the next round (the coordinate moves, then the pattern move; all in the unit cube), and
    the state."""
    moves = jnp.concatenate([_moves(state, config), state.lead[None]], axis=0)
    return jnp.clip(state.x[None] + moves, 0.0, 1.0), state


def tell(state: State, candidates, f, config: PatternConfig) -> State:
    """The state after a round whose ``candidates`` (m, S) had fitness ``f`` (m,); a finished search's as it is."""
    f = sanitize(jnp.asarray(f, state.f.dtype))
    dims, per = state.x.shape[-1], 2 * len(config.scales)
    blocks = f[:-1].reshape(dims, per)
    first = state.rounds == 0  # the first round's pattern move is the start
    now = jnp.where(first, f[-1], state.f)
    improved = blocks.min(axis=1) < now
    best_move = candidates[:-1].reshape(dims, per, dims)[jnp.arange(dims), blocks.argmin(axis=1), jnp.arange(dims)]
    lead = jnp.where(improved, best_move - state.x, 0.0)
    i = jnp.argmin(f)
    better = f[i] < state.f
    gain = jnp.where(jnp.isfinite(state.f), (state.f - f[i]) / jnp.maximum(jnp.abs(state.f), 1e-300), jnp.inf)
    quiet = jnp.where(better & (gain >= config.tolerance), 0, state.quiet + 1)
    told = State(x=jnp.where(better, candidates[i], state.x), f=jnp.where(better, f[i], state.f),
                 step=jnp.where(improved, state.step, 0.5 * state.step), lead=lead, rounds=state.rounds + 1,
                 quiet=quiet.astype(jnp.int32), start_f=jnp.where(first, f[-1], state.start_f))
    finished = done(state, config)  # a finished search (one of a batch still running) stays as it is
    return jax.tree.map(lambda a, b: jnp.where(finished, a, b), state, told)


def done(state: State, config: PatternConfig):
    """Whether the search has finished: out of rounds, every step below the smallest, or no longer improving."""
    return ((state.rounds >= config.rounds) | (state.step.max() < config.smallest)
            | (state.quiet >= config.patience))


ALGORITHM = swarm.Algorithm(init, ask, tell, done)
"""The search as the swarm core's ask/tell algorithm, for :func:`make_step` (its ``init`` takes a start, not a key
and a box, so it is not one for :func:`axial_jax.optim.swarm.run`)."""


def make_step(fitness_fn, config: PatternConfig):
    """The jitted round ``(states, *args) -> states`` over stacked searches (leading axis R), ``fitness_fn(candidates,
    *args)`` mapping (N, S) -> (N,) once per round on all R·m candidates (as :func:`axial_jax.optim.pso.make_step`)."""
    return swarm.make_step(ALGORITHM, fitness_fn, config)
