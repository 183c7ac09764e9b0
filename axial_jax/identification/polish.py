"""The gradient polish after an identification's swarm: every repeat refined to the least-squares minimum
(:mod:`axial_jax.optim.polish`), then the intervals and identifiability at the polished estimate."""

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax.engines import rollout
from axial_jax.errors import InputError
from axial_jax.identification.diagnostics import (fit_quality, identifiability, identifiability_notes, information,
                                                  recorded_noise)
from axial_jax.identification.result import Result
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import Objective
from axial_jax.optim import polish as polish_lib
from axial_jax.optim import uncertainty


def polish_after_swarm(swarm: Result, *, engine, reference, scene_config, objective: Objective,
                       polish_config: polish_lib.PolishConfig = None, truth: dict = None):
    """Polish each repeat of a one-reference identification, then its fit and uncertainty at the polished best.

    ``swarm`` is the identification's result against ``reference`` on ``engine`` (traceable) with
    ``scene_config`` and ``objective``; ``truth`` (a twin's, by parameter name) adds the errors.

    Returns the ``result.json`` entries: ``parameters`` (every free parameter's polished value,
    std, 95 % interval and identifiability), the legacy ``k_N_per_mm``/``c_Ns_per_mm`` with
    ``k_ci95_N_per_mm``, ``c_ci95_Ns_per_mm``, ``kc_correlation`` where they were identified,
    ``condition_number``, ``noise_std``, and a ``polish`` section with the before/after values,
    least-squares (ISE) and paper (ITAE-kind) fitness, and costs; and the polished swarm result.
    """
    polish_config = polish_config or polish_lib.PolishConfig()
    if not isinstance(engine, rollout.TraceableEngine):
        raise InputError(f"the gradient polish needs a traceable engine (mjx or reduced), not {engine.name}")
    if engine.mesh.devices.size > 1:  # each row's objective is a batch of one: keep it on one device
        engine = type(engine)(engine.scene, engine.drive, devices=1)
    if swarm.force_only:
        objective = replace(objective, use_deformation=False)
    pset = swarm.parameters
    xs = engine.inputs(reference.signals(engine.scene.dt))
    base = params_lib.base_params(scene_config, engine.scene.gap_mm)
    starts = swarm.estimates.copy()
    if swarm.refined is not None:  # the best swarm's polish starts where the least-squares finish left it
        starts[swarm.best_swarm(0)] = swarm.refined[0]
    res = polish_lib.polish(engine, xs, starts, pset, objective, base, polish_config)
    box = pset.box(xs[0].dtype)
    fitness = jax.jit(rollout.CandidateFitness(engine, objective, pset.free, pset.gap_mm))
    at = lambda theta: np.asarray(fitness(box.to_unit(jnp.asarray(theta, xs[0].dtype)), xs, base, box))
    fitness_before, fitness_after = (at(starts) if swarm.refined is not None else swarm.fitness), at(res.estimates)
    polished = replace(swarm, estimates=res.estimates, fitness=fitness_after, refined=None)
    polished.fits = fit_quality(engine, [reference], pset, base, objective, [polished.row_best(0)])
    polished.fits[0].update(information([reference], polished.fits, objective, pset.size))
    polished.uncertainty = [uncertainty.at(engine, reference, pset, base, objective, polished.row_best(0))]
    unc = polished.uncertainty[0]
    table = identifiability(polished)
    section = _section(swarm, starts, res, (fitness_before, fitness_after), objective, polish_config)
    out = {"parameters": table, "condition_number": unc["condition_number"], "noise_std": recorded_noise(reference),
           **_legacy(table, unc, pset.free), "polish": section}
    notes = [uncertainty.warning(unc["uncertainty"], weak=unc["weak"])] + identifiability_notes(polished)
    if not res.converged:
        notes.append(f"polish stopped at its cap of {polish_config.steps} steps before converging: its 95 % "
                     "intervals are widened to cover the Gauss–Newton step still left to the least-squares "
                     "minimum ('to_minimum'); --polish-steps goes further")
    if any(notes):
        out["uncertainty_warning"] = "; ".join(n for n in notes if n)
    if truth:
        out.update(_errors(table, pset.free, truth))
    return out, polished


def _legacy(table: dict, unc: dict, free: tuple) -> dict:
    """The paper's k and c entries of result.json (value, 95 % interval, their correlation) where identified."""
    out = {}
    for name, legacy in (("k_N_per_mm", "k_ci95_N_per_mm"), ("c_Ns_per_mm", "c_ci95_Ns_per_mm")):
        if name in free:
            out[name] = table[name]["value"]
            out[legacy] = table[name]["ci95"]
    if {"k_N_per_mm", "c_Ns_per_mm"} <= set(free):
        out["kc_correlation"] = float(unc["correlation"][free.index("k_N_per_mm"), free.index("c_Ns_per_mm")])
    return out


def _section(swarm: Result, starts, res: polish_lib.Result, fitness, objective: Objective,
             polish_config: polish_lib.PolishConfig) -> dict:
    """result.json's ``polish`` section: the values it started from (``starts``), least-squares and paper ``fitness``
    (before, after), and costs."""
    free = swarm.parameters.free
    return {
        "config": polish_config,
        "objective": polish_lib.least_squares(objective),
        "before": {**{n: starts[:, i] for i, n in enumerate(free)}, "ise": res.ise_before, "fitness": fitness[0]},
        "after": {**{n: res.estimates[:, i] for i, n in enumerate(free)}, "ise": res.ise_after, "fitness": fitness[1]},
        "gradient_passes": res.gradient_passes,
        "converged": res.converged,
        "linesearch_rollouts": res.linesearch_rollouts,
        "wall_s": res.wall_s,
        "compile_s": res.compile_s,
    }


def _errors(table: dict, free: tuple, truth: dict) -> dict:
    """The polished values' errors against a twin's ``truth``, in percent."""
    out = {}
    for name in free:
        if name in truth and truth[name]:
            out.setdefault("errors_percent", {})[name] = 100 * (table[name]["value"] / truth[name] - 1)
    for name in ("k_N_per_mm", "c_Ns_per_mm"):
        if name in free and name in truth:
            out[name.split("_")[0] + "_error_percent"] = 100 * (table[name]["value"] / truth[name] - 1)
    return out
