"""Each patient's correction velocity, chosen on the patient's identified twin.

A correction move drags a sticky tissue along with the needle, so Δx = Fj/k takes more
travel and more force than its first reading says, and how much depends on the sliding
speed (the Stribeck dip of :mod:`axial_jax.model.friction`): at the insertion velocity the
stickiest tissues reach the safety stop before they converge.
"""

import math
import time
from dataclasses import replace

import jax.numpy as jnp
import numpy as np

from axial_jax.control import trials as trials_lib
from axial_jax.control.patients import Cohort
from axial_jax.control.punctures import Mode, Rows, Schedule, Twin, runs, stop_time
from axial_jax.model import drive
from axial_jax.model import parameters as params_lib

_TWIN_TISSUE = ("k_N_per_mm", "c_Ns_per_mm", "friction_scale")
"""What a patient's planning twin takes from its record (the k and c it compensates with, the friction)."""


def _finite(value, default) -> float:
    return float(value) if value is not None and math.isfinite(value) else float(default)


def choose_velocity(deviation_mm, peak_force_N, stopped, force_limit_N, force_fraction, within_mm):
    """The plan's pick per row of (rows, candidates) predictions (:func:`plan_patients`): the index
    chosen, whether the row had a safe candidate and whether one was safe and within ``within_mm``.

    Safe: not stopped, finite, and a peak within ``force_fraction·force_limit_N``. The pick is the
    lowest peak among the safe ones within ``within_mm``, else the safe one of least |deviation|,
    else the lowest finite peak.
    """
    deviation, peak = np.abs(np.asarray(deviation_mm, float)), np.asarray(peak_force_N, float)
    bad = np.asarray(stopped, bool) | ~np.isfinite(deviation) | ~np.isfinite(peak)
    safe = ~bad & (peak <= force_fraction * force_limit_N)
    close = safe & (deviation <= within_mm)
    lowest = lambda ok: np.argmin(np.where(ok & np.isfinite(peak), peak, np.inf), 1)
    choice = np.where(close.any(1), lowest(close),
                      np.where(safe.any(1), np.argmin(np.where(safe, deviation, np.inf), 1), lowest(True)))
    return choice, safe.any(1), close.any(1)


def _predictions(twin: Twin, cohort: Cohort, planned: list, schedule: Schedule) -> dict:
    """Every candidate velocity's noise-free compensated puncture of each planned patient's identified
    twin (no lead error), one batch: the :func:`~axial_jax.control.punctures.runs` record, (patients·candidates,)."""
    candidates, scene, scene_config = cohort.plan_velocities_mm_s, twin.scene, twin.scene_config
    c, n = len(candidates), len(planned) * len(candidates)
    each = lambda key: np.repeat([r[key] for r in planned], c)
    value = lambda name, default: np.repeat([_finite(r["identified"].get(name, {}).get("value"), default)
                                             for r in planned], c)
    twins = trials_lib.Trials(k_N_per_mm=each("k_N_per_mm"), c_Ns_per_mm=each("c_Ns_per_mm"),
                              friction_scale=value("friction_scale", 1.0), lead_error=np.zeros(n),
                              noise_key=np.zeros((n, 2), np.uint32))
    params = trials_lib.params(twins, scene_config)
    other = tuple(name for name in cohort.fit if name not in _TWIN_TISSUE + params_lib.OFFSETS)
    if other:
        defaults = params_lib.values(scene_config, scene.gap_mm)
        theta = np.stack([value(name, defaults[name]) for name in other], 1)
        params = params_lib.apply(other, scene.gap_mm, params, jnp.asarray(theta, jnp.float32))
    at = {float(d): i for i, d in enumerate(schedule.depths_mm)}
    row = np.repeat([at[r["depth_mm"]] for r in planned], c)
    depth = np.asarray(schedule.depths_mm, float)[row]
    cmd, protocol = schedule.cmd, schedule.protocol
    rows = Rows(drive.Command(cmd.t, cmd.x[row], cmd.theta[row]), depth,
                stop_time(scene, protocol, depth) + protocol.dwell_s)
    mode = Mode(True, each("k_N_per_mm"), each("settle_s"), np.tile(candidates, len(planned)))
    quiet = replace(twin, controller=replace(twin.controller, force_noise_N=0.0))
    return runs(quiet, twins, rows, {"plan": mode}, params)["plan"]


def plan_patients(twin: Twin, cohort: Cohort, patients: list, schedule: Schedule):
    """Each patient's correction velocity at each depth of ``schedule``, chosen on the patient's identified twin.

    Every candidate of ``cohort.plan_velocities_mm_s`` is a noise-free compensated puncture of the
    identified tissue (no lead error), all of them one batch on the twin's engine. A candidate is safe
    when it is not predicted to stop and its predicted peak force stays within ``plan_force_fraction`` of
    the threshold. The plan is the safe candidate of lowest predicted peak among those predicted
    within ``plan_deviation_mm``; else the safe one of smallest predicted |deviation|; else the
    one of lowest predicted peak. A patient on the nominal fallback keeps the controller's velocity.

    ``patients`` are :func:`axial_jax.control.patients.identify_patients`' records; each gains its ``plan``
    and ``correction_velocity_mm_s``. Returns the velocities (depths, patients), mm/s (None without
    candidates), and the plan's record (its rollouts and wall time).
    """
    candidates, controller = cohort.plan_velocities_mm_s, twin.controller
    velocity = np.full((len(schedule.depths_mm), cohort.patients), controller.correction_velocity_mm_s)
    at = {float(d): i for i, d in enumerate(schedule.depths_mm)}
    planned = [r for r in patients if not r["fallback"]]
    if not candidates:
        for r in patients:
            r.update(correction_velocity_mm_s=controller.correction_velocity_mm_s, plan=None)
        return None, {"rollouts": 0, "wall_s": 0.0}
    start = time.perf_counter()
    if planned:
        out = _predictions(twin, cohort, planned, schedule)
        shape = (len(planned), len(candidates))
        deviation = np.abs(out["deviation_mm"]).reshape(shape)
        peak = out["peak_force_N"].astype(float).reshape(shape)
        stopped = np.asarray(out["stopped"], bool).reshape(shape)
        choice, safe, close = choose_velocity(deviation, peak, stopped, controller.force_limit_N,
                                              cohort.plan_force_fraction, cohort.plan_deviation_mm)
        for i, r in enumerate(planned):
            velocity[at[r["depth_mm"]], r["patient"]] = float(candidates[choice[i]])
            why = None
            if not safe[i]:
                why = (f"no candidate keeps the predicted peak force within {100 * cohort.plan_force_fraction:g} % of "
                       f"{controller.force_limit_N:g} N: the one of lowest predicted peak")
            elif not close[i]:
                why = f"no safe candidate is predicted within {cohort.plan_deviation_mm:g} mm: the closest"
            r["plan"] = {"candidates_mm_s": list(candidates), "predicted_deviation_mm": deviation[i].tolist(),
                         "predicted_peak_force_N": peak[i].tolist(), "predicted_stop": stopped[i].tolist(),
                         "safe": bool(safe[i]), "why": why}
    for r in patients:
        if r["fallback"]:
            r["plan"] = None
        r["correction_velocity_mm_s"] = float(velocity[at[r["depth_mm"]], r["patient"]])
    return velocity, {"rollouts": len(planned) * len(candidates), "wall_s": time.perf_counter() - start}
