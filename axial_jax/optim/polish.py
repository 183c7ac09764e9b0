"""Gradient polish of the free parameters: optax L-BFGS through the batched, differentiable rollout.

The swarm finds the basin; the polish takes the last digits from gradients. Every
row (a repeat, or a trial with its own reference) is polished independently and all
rows run as one batch on the device.

* Objective: the least-squares form (ISE) ``∫ (ΔF/F_s)² + (Δε/ε_s)² dt`` of the
  identification's objective. It is smooth where the paper's ITAE ``∫ t·|·| dt``
  has a kink at every zero crossing of the deviation, and for Gaussian sensor noise
  it is the maximum-likelihood objective whose Gauss–Newton covariance
  :mod:`axial_jax.optim.uncertainty` reports.
* Box: ``θ = box(sigmoid(u))``, the box's unit-cube map (linear, or log for a box
  spanning decades, :class:`axial_jax.model.parameters.Box`); the optimiser moves u, so no
  step leaves the bounds.
* Gradient: forward mode, one ``jax.jvp`` tangent pass per free parameter, vmapped
  over the directions, accumulated inside the rollout's scan: nothing is stored per
  step, memory stays O(batch) like the fitness (reverse mode would keep the whole
  trajectory).
* Optimiser: ``optax.lbfgs`` with a backtracking line search (values only, so no
  reverse pass). The objective's valley in (k, c) is long and tilted; L-BFGS learns
  that curvature in a few steps where Adam zig-zags (ours: measured 7 vs > 60 steps).
* The best finite point seen is returned: a NaN or diverged rollout never wins.
"""

import time
from dataclasses import dataclass, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from axial_jax.engines import rollout
from axial_jax.errors import InputError
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import Objective


@dataclass(frozen=True)
class PolishConfig:
    """Polish hyperparameters.

    Attributes:
      steps: most L-BFGS iterations (each: one value + two tangent passes, then line-search values).
      memory_size: L-BFGS history length.
      max_backtracking: line-search halvings per iteration.
      tol: stop early once no row's k or c moves by more than this fraction in an iteration.
      edge: starts are pulled this fraction of the box width inside the bounds (the
        sigmoid's inverse is infinite on them).
    """

    steps: int = 10
    memory_size: int = 5
    max_backtracking: int = 12
    tol: float = 1e-5
    edge: float = 1e-4

    def __post_init__(self):
        for name in ("steps", "memory_size", "max_backtracking"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise InputError(f"polish {name} must be a positive integer, got {value!r}")
        if not 0 <= self.tol < 1:
            raise InputError(f"polish tol must be in [0, 1), got {self.tol}")
        if not 0 < self.edge < 0.5:
            raise InputError(f"polish edge must be in (0, 0.5), got {self.edge}")


def least_squares(objective: Objective) -> Objective:
    """The smooth objective the polish minimises: the ISE with the same scales and terms."""
    return replace(objective, kind="ise")


def to_u(box: params_lib.Box, theta, edge=0.0):
    """Unconstrained coordinates of parameter values, pulled ``edge`` inside the box."""
    return jax.scipy.special.logit(jnp.clip(box.to_unit(theta), edge, 1 - edge))


def to_theta(box: params_lib.Box, u):
    return box.to_physical(jax.nn.sigmoid(u))


class PolishState(NamedTuple):
    """One row's optimiser state (leaves get a leading row axis when batched)."""

    u: jnp.ndarray  # (S,) current point, unconstrained
    opt: object  # optax state
    best_u: jnp.ndarray  # (S,) best point seen
    best_f: jnp.ndarray  # () its objective
    evaluations: jnp.ndarray  # () line-search rollouts so far


class Result(NamedTuple):
    """Polished estimates per row (mm·s·N) and what they cost."""

    estimates: np.ndarray  # (R, S) values of the free parameters
    ise_before: np.ndarray  # (R,) least-squares objective at the start
    ise_after: np.ndarray  # (R,)
    history_ise: np.ndarray  # (iterations, R) objective at each iteration's point
    gradient_passes: int  # iterations run: one value + two-tangent pass per row each
    converged: bool  # stopped by ``tol`` before the step cap
    linesearch_rollouts: int  # extra value-only rollouts per row (batch maximum per iteration)
    wall_s: float
    compile_s: float


def _optimizer(config: PolishConfig):
    search = optax.scale_by_backtracking_linesearch(max_backtracking_steps=config.max_backtracking,
                                                    decrease_factor=0.5)
    return optax.lbfgs(memory_size=config.memory_size, linesearch=search)


def forward_value_and_grad(objective_fn):
    """``(u, xs) -> (value, grad)`` of a row objective by forward mode: one tangent pass per parameter."""

    def value_and_grad(u, xs):
        f = lambda v: objective_fn(v, xs)
        directions = jnp.eye(u.shape[-1], dtype=u.dtype)
        return jax.vmap(lambda e: jax.jvp(f, (u,), (e,)), out_axes=(None, 0))(directions)

    return value_and_grad


def make_step(objective_fn, config: PolishConfig):
    """(init, step) over one row: ``objective_fn(u, xs) -> ()``; vmap and jit them over rows."""
    opt = _optimizer(config)
    value_and_grad = forward_value_and_grad(objective_fn)

    def init(u):
        return PolishState(u, opt.init(u), u, jnp.asarray(jnp.inf, u.dtype), jnp.zeros((), jnp.int32))

    def step(s: PolishState, xs):
        value, grad = value_and_grad(s.u, xs)
        better = jnp.isfinite(value) & (value < s.best_f)
        best_u = jnp.where(better, s.u, s.best_u)
        best_f = jnp.where(better, value, s.best_f)
        grad = jnp.where(jnp.isfinite(grad), grad, 0.0)
        updates, opt_state = opt.update(grad, s.opt, s.u, value=value, grad=grad,
                                        value_fn=lambda v: objective_fn(v, xs))
        u = optax.apply_updates(s.u, updates)
        ls = optax.tree_utils.tree_get(opt_state, "num_linesearch_steps")
        return PolishState(u, opt_state, best_u, best_f, s.evaluations + ls), value

    return init, step


def row_objective(engine, objective: Objective, base, pset: params_lib.ParameterSet, box: params_lib.Box):
    """u (S,), scan inputs of one row -> its least-squares objective (a batch of one rollout)."""
    fitness = rollout.CandidateFitness(engine, least_squares(objective), pset.free, pset.gap_mm)
    return lambda u, xs: fitness(jax.nn.sigmoid(u)[None], xs, base, box)[0]


def polish(engine, xs, start, pset: params_lib.ParameterSet, objective: Objective, base,
           config: PolishConfig = None) -> Result:
    """Polish each row of ``start`` ((R, S) values of ``pset.free``) against scan inputs ``xs``.

    ``xs`` is ``engine.inputs(signals)``: shared by all rows ((T,) leaves) or one
    reference per row ((R, T) leaves).
    """
    config = config or PolishConfig()
    dtype = xs[0].dtype
    box = pset.box(dtype)
    init, step = make_step(row_objective(engine, objective, base, pset, box), config)
    xs_axis = 0 if xs[0].ndim == 2 else None
    u0 = to_u(box, jnp.asarray(start, dtype), config.edge)
    states = jax.vmap(init)(u0)
    t0 = time.perf_counter()
    compiled = jax.jit(jax.vmap(step, in_axes=(0, xs_axis))).lower(states, xs).compile()
    compile_s = time.perf_counter() - t0
    history, linesearch, converged = [], 0, False
    for _ in range(config.steps):
        before, x_before = np.asarray(states.evaluations), np.asarray(to_theta(box, states.u))
        states, value = compiled(states, xs)
        history.append(np.asarray(value))
        linesearch += int(np.max(np.asarray(states.evaluations) - before))
        x_after = np.asarray(to_theta(box, states.u))
        moved = np.abs(x_after - x_before) / np.maximum(np.abs(x_before), np.asarray(box.upper - box.lower) * 1e-3)
        converged = bool(np.max(moved) <= config.tol)
        if converged:
            break
    final = np.asarray(optax.tree_utils.tree_get(states.opt, "value"))  # at states.u, from the line search
    best_f = np.asarray(states.best_f)
    take = np.isfinite(final) & (final < best_f)
    best = np.where(take[:, None], np.asarray(to_theta(box, states.u)), np.asarray(to_theta(box, states.best_u)))
    wall_s = time.perf_counter() - t0
    return Result(
        estimates=best.astype(float),
        ise_before=history[0].astype(float),
        ise_after=np.where(take, final, best_f).astype(float),
        history_ise=np.stack(history),
        gradient_passes=len(history),
        converged=converged,
        linesearch_rollouts=linesearch,
        wall_s=wall_s,
        compile_s=compile_s,
    )
