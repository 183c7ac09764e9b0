"""Identification on tissues (paper Fig. 14): n trials of a preset, each identified against its own recording."""

from dataclasses import replace

import numpy as np

from axial_jax.control import trials as trials_lib
from axial_jax.control.punctures import record, trial_table
from axial_jax.engines import rollout
from axial_jax.identification import driver as identify_lib
from axial_jax.identification.config import IdentifyConfig
from axial_jax.model import drive
from axial_jax.model.scene import Config, Scene


def tissue_references(engine, scene: Scene, scene_config: Config, protocol: drive.Protocol,
                      trials: trials_lib.Trials, trial_config: trials_lib.TrialConfig) -> list:
    """One twin recording per trial of a direct puncture by ``protocol`` (:func:`~axial_jax.control.punctures.record`)."""
    return record(engine, scene_config, trial_config, trials, drive.command(protocol, scene.gap_mm, scene.dt))


def identify_tissue(engine, scene: Scene, scene_config: Config, protocol: drive.Protocol,
                    trial_config: trials_lib.TrialConfig, n: int, config: IdentifyConfig, *, progress=False) -> dict:
    """Fig. 14: n identifications, each against its own trial's reference, as one batch of n swarms.

    Swarm r's particles are rollouts driven by reference r's recorded motion and compared
    with its force and deformation (:func:`axial_jax.identify` with one row per
    trial). The identification knows the scene's nominal friction and puncture forces,
    never the trial's: the spread it reports includes that mismatch.
    """
    trials = trials_lib.draw(trial_config, n)
    servo = engine if getattr(engine, "name", "") == "mjx" else rollout.MjxEngine(scene, scene_config.drive)
    refs = tissue_references(servo, scene, scene_config, protocol, trials, trial_config)
    result = identify_lib.identify(refs, scene, scene_config, replace(config, repeats=1, diagnostics=False),
                                   engine=engine, progress=progress)
    k, c = result.k_N_per_mm, result.c_Ns_per_mm
    summary = lambda a: {"mean": float(np.mean(a)), "min": float(np.min(a)), "max": float(np.max(a)),
                         "std": float(np.std(a))}
    return {
        "tissue": trial_config.tissue,
        "trials": n,
        "k_N_per_mm": k,
        "c_Ns_per_mm": c,
        "k_summary_N_per_mm": summary(k),
        "c_summary_Ns_per_mm": summary(c),
        "fitness": result.fitness,
        "converged": result.converged,
        "stop_reason": result.stop_reason,
        "iterations": result.iterations,
        "truth": trial_table(trials),
        "k_error_percent": 100 * (k / trials.k_N_per_mm - 1),
        "c_error_percent": 100 * (c / trials.c_Ns_per_mm - 1),
        "wall_s": result.wall_s,
        "compile_s": result.compile_s,
        "rollout_steps": result.rollout_steps,
        "history_fitness": result.history_fitness,
        "warnings": result.warnings,
    }
