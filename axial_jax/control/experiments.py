"""The paper's compensation experiments on the twin, each one vmapped batch (paper Figs. 14, 16, 17).

*Axial deviation* of a puncture (ours, precisely): ``dwell_s`` after its planned
stop, the needle tip's position minus the displaced target's, where the target is
the point of the tissue at the planned depth below the surface's rest position.
The bundled scene is a lumped block, so that point moves one-to-one with the
tissue deformation: ``deviation = (x − gap − depth) − target_displacement``
(negative: the tip falls short of the dragged target). Its magnitude is what the
experiments report; a puncture *coincides* when it is below the threshold.

Every experiment draws its trials once (:mod:`axial_jax.control.trials`) and runs the
direct and the compensated puncture of each trial side by side in one batch: the
same tissue, lead error and sensor-noise key. The compensated runs know only the
nominal (identified) k and c in their :class:`~axial_jax.control.compensation.Compensation`;
the controller reads the force through the trials' sensor noise.

With a :class:`Cohort` the trials are patients' needles and a third mode joins:
``patient`` compensates each patient's needles with the k (and c, for the settle
time) identified from that patient's first needle(s), recorded on the twin before
(:func:`identify_patients`). All modes run on the same needles in one batch.
"""

import contextlib
import math
import time
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import progress as progress_lib
from axial_jax import units
from axial_jax.control import compensation
from axial_jax.control import trials as trials_lib
from axial_jax.data.reference import Reference
from axial_jax.data.signals import Signals
from axial_jax.engines import rollout, sharding
from axial_jax.engines.reduced import ReducedEngine
from axial_jax.errors import InputError
from axial_jax.identification import driver as identify_lib
from axial_jax.identification.driver import IdentifyConfig
from axial_jax.model import drive
from axial_jax.model import parameters as params_lib
from axial_jax.model.scene import Config, Scene
from axial_jax.optim import pso as pso_lib
from axial_jax.output.report import MODE_NAMES


@dataclass(frozen=True)
class Positioning:
    """The positioning experiment (Fig. 16): direct puncture to one depth, many trials."""

    depth_mm: float = 30.0
    velocity_mm_s: float = 12.3
    rotation: bool = False
    trials: int = 20
    threshold_mm: float = 0.5
    dwell_s: float = 4.0

    def __post_init__(self):
        _positive_int("trials", self.trials)
        drive.Protocol(self.depth_mm, self.velocity_mm_s, self.rotation, dwell_s=self.dwell_s)
        if not 0 < self.threshold_mm < float("inf"):
            raise InputError(f"threshold_mm must be a positive finite number, got {self.threshold_mm}")


@dataclass(frozen=True)
class Depth:
    """The depth experiment (Fig. 17): sinusoidal rotation, the same trials punctured at each depth.

    Reusing the trials at every depth (common random numbers) makes the curve show
    the effect of depth rather than of which tissues were drawn where.
    """

    depths_mm: tuple = (50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0)
    velocity_mm_s: float = 12.3
    rotation: bool = True
    trials_per_depth: int = 5
    dwell_s: float = 4.0

    def __post_init__(self):
        _positive_int("trials_per_depth", self.trials_per_depth)
        object.__setattr__(self, "depths_mm", tuple(float(d) for d in self.depths_mm))
        if not self.depths_mm:
            raise InputError("depths_mm must hold at least one depth")
        for d in self.depths_mm:
            drive.Protocol(d, self.velocity_mm_s, self.rotation, dwell_s=self.dwell_s)


MODES = ("direct", "nominal", "patient")
PREFIX = {mode: prefix for mode, (prefix, _) in MODE_NAMES.items()}
"""Result-key prefix of each mode (the output layer's :data:`~axial_jax.output.report.MODE_NAMES`)."""


@dataclass(frozen=True)
class Cohort:
    """Patients, each punctured by several needles: one tissue per patient, one lead error and noise per needle.

    Attributes:
      patients: number of patients.
      needles: needles per patient, the identification needles included.
      identify_needles: the first M needles of each patient, inserted directly and recorded for the
        identification (force, feed x and, if ``deformation``, the deformation); the others are compensated.
      deformation: the rig measures the tissue deformation (the paper's: vision + laser).
      fit: the free parameters of the identification (:mod:`axial_jax.model.parameters`); k must be one.
      pso: the swarm of each patient's identification (its stall rule on).
      plan_velocities_mm_s: correction velocities tried on each patient's identified twin
        (:func:`plan_patients`); empty: every patient is corrected at the controller's velocity.
      plan_force_fraction: a planned velocity must keep the predicted peak force within this
        fraction of the safety stop's threshold (room for the identification's error and the noise).
      plan_deviation_mm: of the velocities predicted to land within this |deviation|, the plan takes
        the one with the lowest peak force (the most room below the safety stop).
    """

    patients: int = 10
    needles: int = 10
    identify_needles: int = 1
    deformation: bool = True
    fit: tuple = ("k_N_per_mm", "c_Ns_per_mm", "friction_scale")
    pso: pso_lib.PSOConfig = field(default_factory=lambda: pso_lib.PSOConfig(n_particles=40, max_iterations=80,
                                                                             stall_iterations=15))
    plan_velocities_mm_s: tuple = (12.3, 15.0, 17.5, 20.0, 22.5, 25.0, 30.0)
    plan_force_fraction: float = 0.95
    plan_deviation_mm: float = 0.1

    def __post_init__(self):
        for name in ("patients", "needles", "identify_needles"):
            _positive_int(name, getattr(self, name))
        if self.identify_needles >= self.needles:
            raise InputError(f"identify_needles ({self.identify_needles}) must be below needles ({self.needles}): "
                             f"a patient needs at least one needle to compensate")
        if not isinstance(self.deformation, bool):
            raise InputError(f"deformation must be true or false, got {self.deformation!r}")
        object.__setattr__(self, "fit", IdentifyConfig(fit=self.fit).fit)
        if "k_N_per_mm" not in self.fit:
            raise InputError(f"fit must include k_N_per_mm (the compensation uses it), got {', '.join(self.fit)}")
        if not isinstance(self.pso, pso_lib.PSOConfig):
            raise InputError(f"pso must be a PSOConfig, got {self.pso!r}")
        try:
            velocities = tuple(float(v) for v in self.plan_velocities_mm_s)
        except (TypeError, ValueError):
            raise InputError(f"plan_velocities_mm_s must be numbers (mm/s), got {self.plan_velocities_mm_s!r}") \
                from None
        if not all(0 < v < float("inf") for v in velocities) or len(set(velocities)) != len(velocities):
            raise InputError(f"plan_velocities_mm_s must be distinct positive finite velocities (mm/s), got "
                             f"{', '.join(f'{v:g}' for v in velocities)}")
        object.__setattr__(self, "plan_velocities_mm_s", velocities)
        if not 0 < self.plan_force_fraction <= 1:
            raise InputError(f"plan_force_fraction must be in (0, 1], got {self.plan_force_fraction!r}")
        if not 0 < self.plan_deviation_mm < float("inf"):
            raise InputError(f"plan_deviation_mm must be a positive finite number, got {self.plan_deviation_mm!r}")

    @property
    def compensated(self) -> int:
        """Needles compensated per patient."""
        return self.needles - self.identify_needles

    def identify_config(self) -> IdentifyConfig:
        return IdentifyConfig(pso=self.pso, fit=self.fit, repeats=1, diagnostics=True)


def draw_cohort(trial_config: trials_lib.TrialConfig, cohort: Cohort) -> trials_lib.Trials:
    """The cohort's needles, patient-major ((patients·needles,) leaves): each patient's tissue drawn once
    from the preset, each needle's lead error and noise key from a seed derived from (seed, patient)."""
    tissue = trials_lib.draw(trial_config, cohort.patients)
    seed = lambda p: int(np.random.SeedSequence([trial_config.seed, p]).generate_state(1)[0])
    needles = [trials_lib.draw(replace(trial_config, seed=seed(p)), cohort.needles) for p in range(cohort.patients)]
    per = lambda a: np.repeat(np.asarray(a, float), cohort.needles)
    return trials_lib.Trials(k_N_per_mm=per(tissue.k_N_per_mm), c_Ns_per_mm=per(tissue.c_Ns_per_mm),
                             friction_scale=per(tissue.friction_scale),
                             lead_error=np.concatenate([n.lead_error for n in needles]),
                             noise_key=np.concatenate([n.noise_key for n in needles]))


def _take(trials: trials_lib.Trials, index) -> trials_lib.Trials:
    """Some of the trials (copies)."""
    return trials_lib.Trials(*(np.array(a)[index] for a in trials))


def _positive_int(name, value):
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")


def stop_time(scene: Scene, protocol: drive.Protocol, depth_mm) -> float:
    """When the planned feed reaches its preset position, s."""
    return (scene.gap_mm + depth_mm) / protocol.velocity_mm_s


def commands(scene: Scene, protocol: drive.Protocol, depths_mm) -> drive.Command:
    """Planned commands to several depths on one time grid (x, theta (n, T)); shallower ones dwell longer."""
    deepest = max(depths_mm)
    cmds = [drive.command(replace(protocol, depth_mm=d, dwell_s=protocol.dwell_s
                                  + (deepest - d) / protocol.velocity_mm_s), scene.gap_mm, scene.dt)
            for d in depths_mm]
    n = min(len(c.t) for c in cmds)
    return drive.Command(cmds[0].t[:n], np.stack([c.x[:n] for c in cmds]), np.stack([c.theta[:n] for c in cmds]))


def check_reach(scene: Scene, depth_mm, margin_mm=20.0):
    """The planned travel plus room for the compensation must fit the feed's limit switch range."""
    reach = scene.gap_mm + depth_mm + margin_mm
    if reach > scene.feed_range_mm[1]:
        raise InputError(f"depth {depth_mm:g} mm needs {reach:g} mm of feed (gap {scene.gap_mm:g} mm + "
                         f"{margin_mm:g} mm for compensation), but the feed's range ends at "
                         f"{scene.feed_range_mm[1]:g} mm")


class Mode(NamedTuple):
    """How one mode punctures: whether it compensates and, per trial ((n,) arrays, or None for the
    controller's), its nominal k (N/mm), settle time (s) and correction velocity (mm/s)."""

    compensate: bool
    k_N_per_mm: np.ndarray = None
    settle_s: np.ndarray = None
    correction_velocity_mm_s: np.ndarray = None


DIRECT, NOMINAL = Mode(False), Mode(True)


def _summary(out, read):
    """Per rollout: the tip and target (m) at its read step, its peak |force| (N) and its last controller state."""
    x, force, _, target, *_, state = out
    rows = jnp.arange(x.shape[0])
    return x[rows, read], target[rows, read], jnp.abs(force).max(1), jax.tree_util.tree_map(lambda a: a[:, -1], state)


def runs(engine, scene: Scene, scene_config: Config, controller: compensation.Compensation,
         trials: trials_lib.Trials, cmd: drive.Command, depths_mm, read_s, modes: dict, params=None) -> dict:
    """Every mode's punctures of each trial, one batch of (modes·n), and their axial deviations (mm).

    ``modes`` maps a mode name to its :class:`Mode`. ``cmd`` holds the planned commands (x, theta
    (T,) or (n, T)); ``depths_mm`` (n,) the planned depths; ``read_s`` (n,) when each deviation is
    read; ``params`` the physics punctured ((n,) leaves; default the trials' truth). Returns per
    mode a dict of (n,) arrays, reduced from each rollout's steps inside the engine's program
    (:meth:`~axial_jax.engines.rollout.Batched.summaries`), and ``batch``: what :func:`punctures` traces.
    """
    n, m = len(trials.k_N_per_mm), len(modes)
    repeat = lambda a: np.concatenate([np.asarray(a)] * m)
    x = trials_lib.realised_travel(trials, cmd.x)
    theta = np.broadcast_to(cmd.theta, x.shape)
    zeros = np.zeros_like(cmd.t)
    signals = Signals(cmd.t, repeat(x), repeat(theta), zeros, zeros)
    per_trial = lambda value, default: np.full(n, default) if value is None else np.asarray(value, float)
    spec = list(modes.values())
    states = compensation.initial_states(
        repeat(trials.noise_key), np.repeat([mode.compensate for mode in spec], n),
        k_N_per_mm=np.concatenate([per_trial(mode.k_N_per_mm, 0.0) for mode in spec]),
        settle_s=np.concatenate([per_trial(mode.settle_s, -1.0) for mode in spec]),
        correction_velocity_mm_s=np.concatenate([per_trial(mode.correction_velocity_mm_s, 0.0) for mode in spec]))
    params = jax.tree_util.tree_map(repeat, trials_lib.params(trials, scene_config) if params is None else params)
    read = np.minimum(np.round(repeat(np.asarray(read_s, float)) / scene.dt).astype(int), len(cmd.t) - 1)
    x_read, target_read, peak, st = engine.summaries(params, signals, _summary, read, controller=controller,
                                                     controller_state=states)
    planned = scene.gap_mm + repeat(np.asarray(depths_mm, float))
    deviation = units.m_to_mm(x_read).astype(float) - planned - units.m_to_mm(target_read).astype(float)
    out = {"batch": (params, signals, controller, states)}
    for i, mode in enumerate(modes):
        part = slice(i * n, (i + 1) * n)
        out[mode] = {"deviation_mm": deviation[part], "stopped": st.stopped[part], "reason": st.reason[part],
                     "stop_time_s": st.stop_time[part], "stop_force_N": st.stop_force[part],
                     "corrections": st.corrections[part], "converged": st.done[part], "peak_force_N": peak[part]}
    return out


def punctures(engine, scene: Scene, scene_config: Config, controller: compensation.Compensation,
              trials: trials_lib.Trials, cmd: drive.Command, depths_mm, read_s) -> dict:
    """Direct and compensated (nominal) punctures of each trial, one batch of 2n (:func:`runs`):
    each quantity as a (direct, compensated) pair, and the batch's every step, ``trace`` (for plots)."""
    out = runs(engine, scene, scene_config, controller, trials, cmd, depths_mm, read_s,
               {"direct": DIRECT, "nominal": NOMINAL})
    pairs = {key: (out["direct"][key], out["nominal"][key]) for key in out["direct"]}
    params, signals, controller, states = out["batch"]
    return dict(pairs, trace=engine.traces(params, signals, controller=controller, controller_state=states))


def positioning(engine, scene, scene_config, controller, experiment: Positioning,
                trial_config: trials_lib.TrialConfig, modes=("direct", "nominal"), cohort: "Cohort" = None,
                identifier=None) -> dict:
    """Fig. 16: |deviation| of each puncture in each mode, and the coincidence rates.

    Without a cohort, ``experiment.trials`` drawn trials; with one, its compensated needles
    (``identifier``: the identification's engine, default a reduced one).
    """
    check_reach(scene, experiment.depth_mm)
    protocol = drive.Protocol(experiment.depth_mm, experiment.velocity_mm_s, experiment.rotation,
                              dwell_s=experiment.dwell_s)
    r = _compare(engine, scene, scene_config, controller, trial_config, protocol, (experiment.depth_mm,),
                 experiment.trials, modes, cohort, identifier)
    out = {"depth_mm": experiment.depth_mm, "threshold_mm": experiment.threshold_mm}
    for mode in r["modes"]:
        deviation = r["runs"][mode]["deviation_mm"]
        out[ABS_KEY[mode]] = np.abs(deviation)
        out[f"{PREFIX[mode]}_signed_mm"] = deviation
        out[f"{PREFIX[mode]}_coincidence"] = float(np.mean(np.abs(deviation) < experiment.threshold_mm))
    return {**out, **r["report"]}


def depth(engine, scene, scene_config, controller, experiment: Depth, trial_config: trials_lib.TrialConfig,
          modes=("direct", "nominal"), cohort: "Cohort" = None, identifier=None) -> dict:
    """Fig. 17: mean, spread and maximum of |deviation| against depth in each mode.

    Without a cohort, ``experiment.trials_per_depth`` drawn trials; with one, its compensated
    needles, each patient identified afresh at each depth from its first needles' punctures there.
    """
    check_reach(scene, max(experiment.depths_mm))
    protocol = drive.Protocol(experiment.depths_mm[-1], experiment.velocity_mm_s, experiment.rotation,
                              dwell_s=experiment.dwell_s)
    r = _compare(engine, scene, scene_config, controller, trial_config, protocol, experiment.depths_mm,
                 experiment.trials_per_depth, modes, cohort, identifier)
    out = {"depth_mm": list(experiment.depths_mm)}
    for mode in r["modes"]:
        deviation = np.abs(r["runs"][mode]["deviation_mm"]).reshape(len(experiment.depths_mm), -1)
        prefix = PREFIX[mode]
        out.update({f"{prefix}_mean_mm": deviation.mean(1), f"{prefix}_std_mm": deviation.std(1),
                    f"{prefix}_max_mm": deviation.max(1), ABS_KEY[mode]: deviation})
    return {**out, **r["report"]}


ABS_KEY = {mode: key for mode, (_, key) in MODE_NAMES.items()}
"""Result key of each mode's |deviation| per puncture."""


def check_modes(modes) -> tuple:
    """The modes in canonical order."""
    modes = tuple(modes)
    if not modes or len(set(modes)) != len(modes) or any(m not in MODES for m in modes):
        raise InputError(f"modes must be distinct names among {', '.join(MODES)}, got {', '.join(modes) or 'none'}")
    return tuple(m for m in MODES if m in modes)


def _compare(engine, scene, scene_config, controller, trial_config, protocol, depths_mm, n, modes, cohort,
             identifier) -> dict:
    """Every mode's punctures of the same trials at every depth (depth-major), one batch, and the record.

    The trials are n drawn ones, or the cohort's compensated needles (patient-major); the same
    trials are punctured at every depth. ``protocol`` is the deepest puncture's.
    """
    modes = check_modes(modes)
    if "patient" in modes and cohort is None:
        raise InputError("patient mode needs a cohort (patients and their needles)")
    controller = replace(controller, force_noise_N=trial_config.force_noise_N)
    if cohort is None:
        drawn = trials_lib.draw(trial_config, n)
    else:
        needles = draw_cohort(trial_config, cohort)
        needle = np.arange(len(needles.k_N_per_mm)) % cohort.needles
        drawn = _take(needles, needle >= cohort.identify_needles)
    n, n_depths = len(drawn.k_N_per_mm), len(depths_mm)
    trials = jax.tree_util.tree_map(lambda a: np.concatenate([np.asarray(a)] * n_depths), drawn)
    cmd = commands(scene, protocol, depths_mm)
    depths = np.repeat(depths_mm, n)
    read = stop_time(scene, protocol, depths) + protocol.dwell_s
    spec = {"direct": DIRECT, "nominal": NOMINAL}
    report = {}
    if "patient" in modes:
        k, settle, patients, identification = identify_patients(engine, scene, scene_config, trial_config, cohort,
                                                                needles, cmd, depths_mm, controller, identifier)
        velocity, plan = plan_patients(engine, scene, scene_config, controller, cohort, patients, protocol, cmd,
                                       depths_mm)
        per_needle = lambda a: np.repeat(a, cohort.compensated, axis=1).ravel()
        spec["patient"] = Mode(True, per_needle(k), per_needle(settle),
                               None if velocity is None else per_needle(velocity))
        report = {"patients": patients, "identification": identification, "plan": plan,
                  "needle_patient": np.repeat(np.arange(cohort.patients), cohort.compensated)}
    rows = drive.Command(cmd.t, np.repeat(cmd.x, n, axis=0), np.repeat(cmd.theta, n, axis=0))
    out = runs(engine, scene, scene_config, controller, trials, rows, depths, read, {m: spec[m] for m in modes})
    report.update(_safety(out, modes), trials=_trial_table(drawn))
    return {"modes": modes, "runs": out, "report": report}


def identify_patients(engine, scene, scene_config, trial_config, cohort, needles, cmd, depths_mm, controller,
                      identifier=None):
    """Each patient identified at each depth from its first needles' direct punctures there.

    The first ``identify_needles`` needles of each patient are punctured directly on the servo
    twin (``engine``) along ``cmd`` (x, theta (depths, T)) and recorded with their sensor noise
    (:func:`record`); each depth's recordings are one identification (one swarm per recording,
    on ``identifier``, default the exact reduced engine on the host CPU). A patient's parameters pool its
    recordings (:func:`_pooled`). It compensates with its identified k and a settle time of one
    identified time constant c/k; when k is not determined (or not finite) it falls back to the
    controller's nominal k and c, and c alone undetermined falls back to the nominal c.

    Returns k (N/mm) and settle times (s), each (depths, patients), one record per (depth,
    patient) and one per identification batch (``wall_s``: the swarms, their compile and the
    intervals, for all patients of the depth at once; ``swarm_wall_s``: the swarms and compile).
    Nothing here reads a needle's truth but the twin's recording and the record's ``truth``.
    """
    placed = contextlib.nullcontext
    if identifier is None:  # a few small swarms, chains of small steps: on the host CPU
        placed = sharding.on_host
        with placed():
            identifier = ReducedEngine(scene, scene_config.drive, devices=sharding.host_devices())
    p_n, m = cohort.patients, cohort.identify_needles
    first = _take(needles, [p * cohort.needles + j for p in range(p_n) for j in range(m)])
    rows = jax.tree_util.tree_map(lambda a: np.concatenate([a] * len(depths_mm)), first)
    planned = drive.Command(cmd.t, np.repeat(cmd.x, p_n * m, axis=0), np.repeat(cmd.theta, p_n * m, axis=0))
    refs = record(engine, scene_config, trial_config, rows, planned, cohort.deformation)
    k, settle = np.empty((len(depths_mm), p_n)), np.empty((len(depths_mm), p_n))
    records, batches = [], []
    for d, depth_mm in enumerate(depths_mm):
        start = time.perf_counter()
        with placed():
            result = identify_lib.identify(refs[d * p_n * m:(d + 1) * p_n * m], scene, scene_config,
                                           cohort.identify_config(), engine=identifier, progress=False)
        wall_s = time.perf_counter() - start
        batches.append({"depth_mm": float(depth_mm), "swarms": len(result.fitness), "wall_s": wall_s,
                        "swarm_wall_s": result.wall_s, "compile_s": result.compile_s,
                        "iterations": result.iterations, "stop_reasons": result.stop_counts(),
                        "warnings": result.warnings})
        for p in range(p_n):
            tables = [identify_lib.identifiability(result, r) for r in range(p * m, (p + 1) * m)]
            identified = {name: _pooled([t[name] for t in tables]) for name in cohort.fit}
            kk, cc = identified["k_N_per_mm"], identified.get("c_Ns_per_mm", {"identifiable": False})
            fallback = not kk["identifiable"]
            k_used = controller.k_N_per_mm if fallback else kk["value"]
            c_used = cc["value"] if cc["identifiable"] and not fallback else controller.c_Ns_per_mm
            k[d, p], settle[d, p] = k_used, c_used / k_used
            i = p * cohort.needles
            records.append({
                "patient": p, "depth_mm": float(depth_mm), "identified": identified,
                "truth": {"k_N_per_mm": float(needles.k_N_per_mm[i]), "c_Ns_per_mm": float(needles.c_Ns_per_mm[i]),
                          "friction_scale": float(needles.friction_scale[i])},
                "k_N_per_mm": float(k_used), "c_Ns_per_mm": float(c_used), "settle_s": float(settle[d, p]),
                "fallback": fallback,
                "why": f"k not determined ({kk.get('why', 'not identified')}): nominal k and c" if fallback else None,
                "identify_wall_s": wall_s})
    return k, settle, records, batches


def plan_patients(engine, scene, scene_config, controller, cohort, patients, protocol, cmd, depths_mm):
    """Each patient's correction velocity at each depth, chosen on the patient's identified twin.

    A correction move drags a sticky tissue along with the needle, so Δx = Fj/k takes more
    travel and more force than its first reading says, and how much depends on the sliding
    speed (the Stribeck dip of :mod:`axial_jax.model.friction`): at the insertion velocity the
    stickiest tissues reach the safety stop before they converge. Every candidate of
    ``cohort.plan_velocities_mm_s`` is a noise-free compensated puncture of the identified tissue
    (no lead error), all of them one batch on ``engine``. A candidate is safe when it is not
    predicted to stop and its predicted peak force stays within ``plan_force_fraction`` of the
    threshold. The plan is the safe candidate of lowest predicted peak among those predicted
    within ``plan_deviation_mm``; else the safe one of smallest predicted |deviation|; else the
    one of lowest predicted peak. A patient on the nominal fallback keeps the controller's velocity.

    ``patients`` are :func:`identify_patients`' records; each gains its ``plan`` and
    ``correction_velocity_mm_s``. ``protocol`` is the deepest puncture's, ``cmd`` the planned
    commands (x, theta (depths, T)). Returns the velocities (depths, patients), mm/s (None
    without candidates), and the plan's record (its rollouts and wall time).
    """
    candidates = cohort.plan_velocities_mm_s
    velocity = np.full((len(depths_mm), cohort.patients), controller.correction_velocity_mm_s)
    at = {float(d): i for i, d in enumerate(depths_mm)}
    planned = [r for r in patients if not r["fallback"]]
    if not candidates:
        for r in patients:
            r.update(correction_velocity_mm_s=controller.correction_velocity_mm_s, plan=None)
        return None, {"rollouts": 0, "wall_s": 0.0}
    start = time.perf_counter()
    if planned:
        c = len(candidates)
        each = lambda key: np.repeat([r[key] for r in planned], c)
        value = lambda name, default: np.repeat([_finite(r["identified"].get(name, {}).get("value"), default)
                                                 for r in planned], c)
        n = len(planned) * c
        twins = trials_lib.Trials(k_N_per_mm=each("k_N_per_mm"), c_Ns_per_mm=each("c_Ns_per_mm"),
                                  friction_scale=value("friction_scale", 1.0), lead_error=np.zeros(n),
                                  noise_key=np.zeros((n, 2), np.uint32))
        params = trials_lib.params(twins, scene_config)
        other = tuple(name for name in cohort.fit if name not in _TWIN_TISSUE + params_lib.OFFSETS)
        if other:
            defaults = params_lib.values(scene_config, scene.gap_mm)
            theta = np.stack([value(name, defaults[name]) for name in other], 1)
            params = params_lib.apply(other, scene.gap_mm, params, jnp.asarray(theta, jnp.float32))
        row = np.repeat([at[r["depth_mm"]] for r in planned], c)
        depth = np.asarray(depths_mm, float)[row]
        out = runs(engine, scene, scene_config, replace(controller, force_noise_N=0.0), twins,
                   drive.Command(cmd.t, cmd.x[row], cmd.theta[row]), depth,
                   stop_time(scene, protocol, depth) + protocol.dwell_s,
                   {"plan": Mode(True, each("k_N_per_mm"), each("settle_s"), np.tile(candidates, len(planned)))},
                   params)["plan"]
        shape = (len(planned), c)
        deviation = np.abs(out["deviation_mm"]).reshape(shape)
        peak = out["peak_force_N"].astype(float).reshape(shape)
        stopped = np.asarray(out["stopped"], bool).reshape(shape)
        choice, safe, close = choose_velocity(deviation, peak, stopped, controller.force_limit_N,
                                              cohort.plan_force_fraction, cohort.plan_deviation_mm)
        for i, r in enumerate(planned):
            chosen = float(candidates[choice[i]])
            velocity[at[r["depth_mm"]], r["patient"]] = chosen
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


_TWIN_TISSUE = ("k_N_per_mm", "c_Ns_per_mm", "friction_scale")
"""What a patient's planning twin takes from its record (the k and c it compensates with, the friction)."""


def _finite(value, default) -> float:
    return float(value) if value is not None and math.isfinite(value) else float(default)


def _pooled(entries) -> dict:
    """A parameter over one patient's recordings (:func:`axial_jax.identification.driver.identifiability` entries).

    Each recording is an independent measurement of the same tissue, so the estimate is the
    inverse-variance mean of those that determine it (weights 1/half-width² of their 95 %
    intervals) with the correspondingly narrower interval; one recording keeps its own.
    """
    good = [e for e in entries if e["identifiable"] and math.isfinite(e["value"])
            and all(math.isfinite(v) for v in e["ci95"]) and e["ci95"][1] > e["ci95"][0]]
    if not good:
        e = entries[0]
        why = e.get("why") or ("not finite" if not math.isfinite(e["value"]) else "not identified")
        return {"value": e["value"], "ci95": e["ci95"], "identifiable": False, "why": why, "recordings": 0}
    if len(good) == 1:
        return {"value": good[0]["value"], "ci95": good[0]["ci95"], "identifiable": True, "recordings": 1}
    w = np.array([4 / (e["ci95"][1] - e["ci95"][0]) ** 2 for e in good])
    value = float(np.sum(w * np.array([e["value"] for e in good])) / np.sum(w))
    half = float(np.sum(w) ** -0.5)
    return {"value": value, "ci95": [value - half, value + half], "identifiable": True, "recordings": len(good)}


def _safety(runs, modes) -> dict:
    """Per mode how many runs the force threshold stopped, and the compensation loop's work."""
    out = {}
    for mode in modes:
        r, prefix = runs[mode], PREFIX[mode]
        out.update({f"{prefix}_stopped": r["stopped"],
                    f"{prefix}_stop_reason": [compensation.STOP_REASONS[int(x)] for x in r["reason"]],
                    f"{prefix}_stop_force_N": np.where(r["stopped"], r["stop_force_N"], np.nan),
                    f"{prefix}_peak_force_N": r["peak_force_N"]})
        if mode != "direct":
            loop = "" if mode == "nominal" else f"{prefix}_"
            out.update({f"{loop}corrections": r["corrections"], f"{loop}converged": r["converged"]})
    return out


def _trial_table(trials: trials_lib.Trials) -> dict:
    """Each trial's drawn truth, for the record (the compensated runs never see it)."""
    return {"k_N_per_mm": trials.k_N_per_mm, "c_Ns_per_mm": trials.c_Ns_per_mm,
            "friction_scale": trials.friction_scale, "lead_error": trials.lead_error}


def record(engine, scene_config: Config, trial_config: trials_lib.TrialConfig, trials: trials_lib.Trials,
           cmd: drive.Command, deformation=True) -> list:
    """One twin recording per trial of its direct puncture along the planned ``cmd`` (x, theta (T,) or
    (n, T)): its own tissue, lead error and seeded sensor noise; ``deformation``: the rig measures it.

    Force and deformation carry Gaussian noise; displacement and rotation are recorded exactly.
    """
    x = trials_lib.realised_travel(trials, cmd.x)
    zeros = np.zeros_like(cmd.t)
    tr = engine.traces(trials_lib.params(trials, scene_config), Signals(cmd.t, x, cmd.theta, zeros, zeros))
    keys = jax.vmap(jax.random.split)(jnp.asarray(trials.noise_key))
    shape = tr.force_N.shape[1:]
    noise = lambda k: np.asarray(jax.vmap(lambda key: jax.random.normal(key, shape))(k), float)
    force = tr.force_N + trial_config.force_noise_N * noise(keys[:, 0])
    measured = tr.deformation_mm + trial_config.deformation_noise_mm * noise(keys[:, 1])
    return [Reference(t_s=np.asarray(cmd.t, float), x_mm=tr.x_mm[i].astype(float), force_N=force[i],
                      deformation_mm=measured[i] if deformation else None, theta_deg=tr.theta_deg[i].astype(float))
            for i in range(len(force))]


def tissue_references(engine, scene: Scene, scene_config: Config, protocol: drive.Protocol,
                      trials: trials_lib.Trials, trial_config: trials_lib.TrialConfig) -> list:
    """One twin recording per trial of a direct puncture by ``protocol`` (:func:`record`)."""
    return record(engine, scene_config, trial_config, trials, drive.command(protocol, scene.gap_mm, scene.dt))


def identify_tissue(engine, scene: Scene, scene_config: Config, protocol: drive.Protocol,
                    trial_config: trials_lib.TrialConfig, n: int, config: IdentifyConfig, progress=False) -> dict:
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
        "truth": _trial_table(trials),
        "k_error_percent": 100 * (k / trials.k_N_per_mm - 1),
        "c_error_percent": 100 * (c / trials.c_Ns_per_mm - 1),
        "wall_s": result.wall_s,
        "compile_s": result.compile_s,
        "rollout_steps": result.rollout_steps,
        "history_fitness": result.history_fitness,
        "warnings": result.warnings,
    }


def rollouts(setup, modes, cohort: Cohort = None) -> int:
    """Punctures of one experiment's batch: every mode's, at every depth."""
    per_depth = setup.trials if isinstance(setup, Positioning) else setup.trials_per_depth
    if cohort is not None:
        per_depth = cohort.patients * cohort.compensated
    depths = 1 if isinstance(setup, Positioning) else len(setup.depths_mm)
    return len(check_modes(modes)) * depths * per_depth


@dataclass
class Compensated:
    """A compensation study (``axial-jax compensate``): each experiment's record and what it ran with (mm·s·N).

    ``positioning`` and ``depth`` are the records of :func:`positioning` and :func:`depth`
    (None when not run); ``nominal`` the k and c the controller knows and where they came from.
    """

    modes: tuple
    nominal: dict
    controller: compensation.Compensation
    trial_config: trials_lib.TrialConfig
    cohort: Cohort
    positioning: dict
    positioning_config: Positioning
    depth: dict
    depth_config: Depth
    scene: dict
    device: str
    wall_s: float

    @property
    def warnings(self) -> list:
        """Patients whose identification fell back to the nominal k, or whose plan found no velocity
        predicted to stay within the force limit, per experiment."""
        out = []
        for name in ("positioning", "depth"):
            patients = (getattr(self, name) or {}).get("patients", [])
            fallbacks = sum(p["fallback"] for p in patients)
            if fallbacks:
                out.append(f"{name}: {fallbacks} patient identification(s) fell back to the nominal k")
            unsafe = sum(p.get("plan") is not None and not p["plan"]["safe"] for p in patients)
            if unsafe:
                out.append(f"{name}: for {unsafe} patient(s) no correction velocity was predicted to stay within "
                           f"{100 * self.cohort.plan_force_fraction:g} % of the {self.controller.force_limit_N:g} N "
                           f"force limit")
        return out

    def to_dict(self) -> dict:
        """The result as ``result.json`` holds it."""
        out = {"command": "compensate", "modes": list(self.modes), "nominal": self.nominal,
               "controller": self.controller, "trial_config": self.trial_config, "cohort": self.cohort}
        for name in ("positioning", "depth"):
            if getattr(self, name) is not None:
                out[name], out[f"{name}_config"] = getattr(self, name), getattr(self, f"{name}_config")
        return dict(out, wall_s=self.wall_s, device=self.device, scene=self.scene, warnings=self.warnings)

    def save(self, out_dir):
        """The command's result directory: result.json and Figs. 16-17 (by the outputs layer)."""
        from axial_jax.output import plots, results

        results.write(out_dir, self.to_dict(), figures=plots.compensation(self))

    def summary(self) -> str:
        """One line: each experiment's coincidence and mean |deviation| per mode, and the time."""
        parts = []
        if self.positioning is not None:
            r, setup = self.positioning, self.positioning_config
            coincide = " → ".join(f"{m} {100 * r[f'{PREFIX[m]}_coincidence']:.0f} %" for m in self.modes)
            mean = ", ".join(f"{m} {np.mean(r[ABS_KEY[m]]):.3f} mm" for m in self.modes)
            parts.append(f"positioning ({len(r[ABS_KEY[self.modes[0]]])} punctures, {setup.depth_mm:g} mm): "
                         f"coincidence {coincide}; mean |deviation| {mean}")
        if self.depth is not None:
            r, d = self.depth, self.depth_config.depths_mm
            parts.append(f"depth {d[0]:g}-{d[-1]:g} mm: mean |deviation| " + ", ".join(
                f"{m} {np.min(r[f'{PREFIX[m]}_mean_mm']):.3f}-{np.max(r[f'{PREFIX[m]}_mean_mm']):.3f} mm"
                for m in self.modes))
        return "; ".join(parts) + f"; {self.wall_s:.1f} s"


def compensate(engine, scene: Scene, scene_config: Config, controller: compensation.Compensation,
               trial_config: trials_lib.TrialConfig, setups, modes=("direct", "nominal"), cohort: Cohort = None,
               nominal: dict = None, progress=False) -> Compensated:
    """Run each experiment of ``setups`` (a :class:`Positioning`, a :class:`Depth`, or both) in every mode.

    ``nominal`` records where the controller's k and c came from (default: the controller's own);
    ``progress`` shows each batch on stderr (:mod:`axial_jax.progress`).
    """
    modes = check_modes(modes)
    kinds = {Positioning: "positioning", Depth: "depth"}
    chosen = {kinds[type(s)]: s for s in setups if type(s) in kinds}
    if not chosen or len(chosen) != len(tuple(setups)):
        raise InputError("setups must hold one Positioning, one Depth, or one of each")
    per_experiment = 2 if "patient" in modes else 1  # patient mode records its first needles first
    bar = progress_lib.Progress("compensate", per_experiment * len(chosen), "batch", enabled=progress)
    counted = progress_lib.Counting(engine, bar)
    records = {}
    start = time.perf_counter()
    with bar:
        for i, (name, setup) in enumerate(chosen.items()):
            bar.phase(f"{name}: {rollouts(setup, modes, cohort)} punctures" + (", compiling" if i == 0 else ""))
            run = positioning if name == "positioning" else depth
            records[name] = run(counted, scene, scene_config, controller, setup, trial_config, modes, cohort)
        bar.close(f"{len(chosen)} experiment(s) done")
    nominal = nominal or {"k_N_per_mm": controller.k_N_per_mm, "c_Ns_per_mm": controller.c_Ns_per_mm,
                          "source": "controller"}
    return Compensated(modes, nominal, controller, trial_config, cohort, records.get("positioning"),
                       chosen.get("positioning"), records.get("depth"), chosen.get("depth"),
                       {"path": str(scene.path), "config": scene_config}, sharding.device_name(),
                       time.perf_counter() - start)
