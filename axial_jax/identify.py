"""Identification of the Kelvin coefficients (k, c) by the adaptive PSO + Levy swarm.

The twin is driven by the reference's recorded needle motion (prescribed feed and
rotation), and each particle's (k, c) is one rollout whose sensor force and tissue
deformation are compared with the reference's inside the scan (paper §4, Eq. 15).
R independent repeats × m particles are one batch of R·m rollouts per iteration;
the swarm state stays on the device, and a host loop around the jitted step
records the best fitness and position per iteration and drives a progress bar.
"""

import time
import warnings
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from axial_jax import interaction, rollout
from axial_jax import pso as pso_lib
from axial_jax.errors import InputError
from axial_jax.fitness import Objective
from axial_jax.reference import Reference
from axial_jax.scene import Config, Scene

FORCE_ONLY_WARNING = (
    "reference has no deformation: identified from the force alone, so k and c are poorly "
    "determined (the needle force hardly depends on them)"
)


@dataclass(frozen=True)
class Bounds:
    """The search box (mm·s·N); defaults from E ∈ [53.73, 105.45] kPa with A/L = 30 mm (ours)."""

    k_N_per_mm: tuple = (1.612, 3.164)
    c_Ns_per_mm: tuple = (0.1, 2.0)

    def __post_init__(self):
        for name in ("k_N_per_mm", "c_Ns_per_mm"):
            value = getattr(self, name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise InputError(f"bounds {name} must be a pair [low, high], got {value!r}") from None
            if not (0 < lo < hi < float("inf")):
                raise InputError(f"bounds {name} must satisfy 0 < low < high, got [{lo}, {hi}]")
            object.__setattr__(self, name, (lo, hi))

    @property
    def lower(self):
        return np.array([self.k_N_per_mm[0], self.c_Ns_per_mm[0]])

    @property
    def upper(self):
        return np.array([self.k_N_per_mm[1], self.c_Ns_per_mm[1]])


@dataclass(frozen=True)
class IdentifyConfig:
    """Everything an identification needs besides the reference and the scene.

    Attributes:
      pso: swarm hyperparameters (paper: m = 100, Iter = 100, Fit = 0.1, ω 1.2 → 0.2, α0 = 0.01, β = 2).
      objective: fitness definition (ITAE over force and deformation by default).
      bounds: search box for k and c.
      repeats: independent identifications run as one batch (paper: 150).
      seed: PRNG seed; the repeats' streams are split from it.
    """

    pso: pso_lib.PSOConfig = field(default_factory=pso_lib.PSOConfig)
    objective: Objective = field(default_factory=Objective)
    bounds: Bounds = field(default_factory=Bounds)
    repeats: int = 1
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.repeats, int) or isinstance(self.repeats, bool) or self.repeats < 1:
            raise InputError(f"repeats must be a positive integer, got {self.repeats!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {self.seed!r}")


@dataclass
class Result:
    """Per-repeat estimates and the run's history and costs (mm·s·N)."""

    k_N_per_mm: np.ndarray  # (R,)
    c_Ns_per_mm: np.ndarray  # (R,)
    fitness: np.ndarray  # (R,)
    iterations: np.ndarray  # (R,) iterations to convergence (or the cap)
    converged: np.ndarray  # (R,)
    history_fitness: np.ndarray  # (I, R) best fitness after each iteration
    history_k: np.ndarray  # (I, R)
    history_c: np.ndarray  # (I, R)
    force_only: bool
    rollout_steps: int
    wall_s: float
    compile_s: float
    warnings: list

    @property
    def k_mean(self):
        return float(np.mean(self.k_N_per_mm))

    @property
    def c_mean(self):
        return float(np.mean(self.c_Ns_per_mm))


def check_reference(reference: Reference, scene: Scene):
    """The recorded motion must be one the scene's feed can make (its limit switch)."""
    lo, hi = scene.feed_range
    x = reference.x_mm * 1e-3
    if x.min() < lo - 1e-9 or x.max() > hi + 1e-9:
        raise InputError(
            f"reference x_mm spans [{x.min() * 1e3:.3f}, {x.max() * 1e3:.3f}] mm, outside the feed's "
            f"limit switch range [{lo * 1e3:.3f}, {hi * 1e3:.3f}] mm"
        )


@dataclass(frozen=True)
class CandidateFitness:
    """(N, 2) candidates (k N/mm, c N·s/mm), scan inputs, base params -> (N,) fitness.

    Hashable by (engine, objective), so every identification on one engine with the
    same shapes reuses one compiled step whatever its reference.
    """

    engine: object
    objective: Objective

    def __call__(self, candidates, xs, base):
        params = rollout.broadcast(base, candidates.shape[0])
        params = params._replace(k=candidates[:, 0] * 1e3, c=candidates[:, 1] * 1e3)
        j, _ = self.engine.batch(params, xs, self.objective, prescribed=True, record=False)
        return j


_COMPILED = {}


def _compiled_step(fitness_fn, pso_config, states, xs, base):
    """The compiled swarm step for these shapes, and its compile time (0 when cached)."""
    key = (fitness_fn, pso_config, jax.tree_util.tree_structure(states), states.x.shape, xs[0].shape)
    if key in _COMPILED:
        return _COMPILED[key], 0.0
    start = time.perf_counter()
    step = jax.jit(pso_lib.make_step(fitness_fn, pso_config))
    _COMPILED[key] = step.lower(states, xs, base).compile()
    return _COMPILED[key], time.perf_counter() - start


def identify(reference: Reference, scene: Scene, scene_config: Config, config: IdentifyConfig,
             engine=None, progress=True) -> Result:
    """Identify (k, c) from a reference, ``config.repeats`` times in one batch."""
    check_reference(reference, scene)
    objective = config.objective
    notes = []
    force_only = not reference.has_deformation
    if force_only:
        if not objective.use_force:
            raise InputError("the objective uses only the deformation, but the reference has none")
        objective = replace(objective, use_deformation=False)
        notes.append(FORCE_ONLY_WARNING)
        warnings.warn(FORCE_ONLY_WARNING, stacklevel=2)
    engine = engine or rollout.MjxEngine(scene, scene_config.drive)
    signals = reference.signals(scene.dt)
    base = interaction.make_params(scene_config.tissue, scene_config.friction)
    xs = engine.inputs(signals)
    keys = jax.random.split(jax.random.PRNGKey(config.seed), config.repeats)
    lower, upper = (jnp.asarray(b, jnp.float32) for b in (config.bounds.lower, config.bounds.upper))
    states = jax.vmap(lambda key: pso_lib.init(key, lower, upper, config.pso))(keys)

    start = time.perf_counter()
    step, compile_s = _compiled_step(CandidateFitness(engine, objective), config.pso, states, xs, base)
    history = []
    bar = tqdm(total=config.pso.max_iterations, desc="identify", unit="it", disable=not progress)
    while not bool(np.all(np.asarray(states.converged) | (np.asarray(states.iteration) >= config.pso.max_iterations))):
        states = step(states, xs, base)
        history.append((np.asarray(states.gbest_f), np.asarray(states.gbest_x)))
        bar.update(1)
        bar.set_postfix(best=f"{float(history[-1][0].min()):.4g}")
    bar.close()
    wall_s = time.perf_counter() - start

    best_f = np.stack([h[0] for h in history])
    best_x = np.stack([h[1] for h in history])
    steps = len(history) * config.repeats * config.pso.n_particles * len(signals.t)
    return Result(
        k_N_per_mm=best_x[-1, :, 0].astype(float),
        c_Ns_per_mm=best_x[-1, :, 1].astype(float),
        fitness=best_f[-1].astype(float),
        iterations=np.asarray(states.iterations),
        converged=np.asarray(states.converged),
        history_fitness=best_f,
        history_k=best_x[:, :, 0],
        history_c=best_x[:, :, 1],
        force_only=force_only,
        rollout_steps=int(steps),
        wall_s=wall_s,
        compile_s=compile_s,
        warnings=notes,
    )
