"""The paper's compensation experiments on the twin, each one vmapped batch (paper Figs. 14, 16, 17).

*Axial deviation* of a puncture (ours, precisely): ``dwell_s`` after its planned
stop, the needle tip's position minus the displaced target's, where the target is
the point of the tissue at the planned depth below the surface's rest position.
The bundled scene is a lumped block, so that point moves one-to-one with the
tissue deformation: ``deviation = (x − gap − depth) − target_displacement``
(negative: the tip falls short of the dragged target). Its magnitude is what the
experiments report; a puncture *coincides* when it is below the threshold.

Every experiment draws its trials once (:mod:`axial_jax.trials`) and runs the
direct and the compensated puncture of each trial side by side in one batch: the
same tissue, lead error and sensor-noise key. The compensated runs know only the
nominal (identified) k and c in their :class:`~axial_jax.compensation.Compensation`;
the controller reads the force through the trials' sensor noise.
"""

from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import compensation, drive, rollout
from axial_jax import identify as identify_lib
from axial_jax import trials as trials_lib
from axial_jax.errors import InputError
from axial_jax.identify import IdentifyConfig
from axial_jax.reference import Reference
from axial_jax.scene import Config, Scene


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
    if reach > scene.feed_range[1] * 1e3:
        raise InputError(f"depth {depth_mm:g} mm needs {reach:g} mm of feed (gap {scene.gap_mm:g} mm + "
                         f"{margin_mm:g} mm for compensation), but the feed's range ends at "
                         f"{scene.feed_range[1] * 1e3:g} mm")


def _twice(tree):
    """Every leaf repeated: the batch of the direct runs followed by the compensated ones."""
    return jax.tree_util.tree_map(lambda a: np.concatenate([np.asarray(a), np.asarray(a)]), tree)


def punctures(engine, scene: Scene, scene_config: Config, controller: compensation.Compensation,
              trials: trials_lib.Trials, cmd: drive.Command, depths_mm, read_s) -> dict:
    """Direct and compensated punctures of each trial, one batch of 2n, and their axial deviations (mm).

    ``cmd`` holds the planned commands (x, theta (T,) or (n, T)); ``depths_mm`` (n,) the planned
    depths; ``read_s`` (n,) when each deviation is read.
    """
    n = len(trials.k_N_per_mm)
    x = trials_lib.realised_travel(trials, cmd.x)
    theta = np.broadcast_to(cmd.theta, x.shape)
    zeros = np.zeros_like(cmd.t)
    signals = rollout.Signals(cmd.t, _twice(x), _twice(theta), zeros, zeros)
    states = compensation.initial_states(_twice(trials.noise_key), np.repeat([False, True], n))
    tr = engine.traces(_twice(trials_lib.params(trials, scene_config)), signals, controller=controller,
                       controller_state=states)
    planned = scene.gap_mm + _twice(np.asarray(depths_mm, float))
    read = np.minimum(np.round(_twice(np.asarray(read_s, float)) / scene.dt).astype(int), len(cmd.t) - 1)
    rows = np.arange(2 * n)
    deviation = tr.x_mm[rows, read].astype(float) - planned - tr.target_mm[rows, read].astype(float)
    st = tr.controller
    half = lambda a: (np.asarray(a[:n]), np.asarray(a[n:]))
    return {
        "deviation_mm": half(deviation),
        "stopped": half(st.stopped[:, -1]),
        "reason": half(st.reason[:, -1]),
        "stop_time_s": half(st.stop_time[:, -1]),
        "stop_force_N": half(st.stop_force[:, -1]),
        "corrections": half(st.corrections[:, -1]),
        "converged": half(st.done[:, -1]),
        "peak_force_N": half(np.abs(tr.force_N).max(1)),
        "trace": tr,
    }


def positioning(engine, scene, scene_config, controller, experiment: Positioning,
                trial_config: trials_lib.TrialConfig) -> dict:
    """Fig. 16: |deviation| of each puncture with and without compensation, and the coincidence rates."""
    check_reach(scene, experiment.depth_mm)
    controller = replace(controller, force_noise_N=trial_config.force_noise_N)
    protocol = drive.Protocol(experiment.depth_mm, experiment.velocity_mm_s, experiment.rotation,
                              dwell_s=experiment.dwell_s)
    trials = trials_lib.draw(trial_config, experiment.trials)
    cmd = drive.command(protocol, scene.gap_mm, scene.dt)
    depths = np.full(experiment.trials, experiment.depth_mm)
    read = stop_time(scene, protocol, depths) + experiment.dwell_s
    runs = punctures(engine, scene, scene_config, controller, trials, cmd, depths, read)
    direct, compensated = (np.abs(d) for d in runs["deviation_mm"])
    return {
        "depth_mm": experiment.depth_mm,
        "threshold_mm": experiment.threshold_mm,
        "direct_mm": direct,
        "compensated_mm": compensated,
        "direct_signed_mm": runs["deviation_mm"][0],
        "compensated_signed_mm": runs["deviation_mm"][1],
        "direct_coincidence": float(np.mean(direct < experiment.threshold_mm)),
        "compensated_coincidence": float(np.mean(compensated < experiment.threshold_mm)),
        **_safety(runs),
        "trials": _trial_table(trials),
    }


def depth(engine, scene, scene_config, controller, experiment: Depth, trial_config: trials_lib.TrialConfig) -> dict:
    """Fig. 17: mean and spread of |deviation| against depth, with and without compensation."""
    check_reach(scene, max(experiment.depths_mm))
    controller = replace(controller, force_noise_N=trial_config.force_noise_N)
    protocol = drive.Protocol(experiment.depths_mm[-1], experiment.velocity_mm_s, experiment.rotation,
                              dwell_s=experiment.dwell_s)
    per, n_depths = experiment.trials_per_depth, len(experiment.depths_mm)
    depths = np.repeat(experiment.depths_mm, per)
    drawn = trials_lib.draw(trial_config, per)
    trials = jax.tree_util.tree_map(lambda a: np.concatenate([np.asarray(a)] * n_depths), drawn)
    cmd = commands(scene, protocol, experiment.depths_mm)
    cmd = drive.Command(cmd.t, np.repeat(cmd.x, per, axis=0), np.repeat(cmd.theta, per, axis=0))
    read = stop_time(scene, protocol, depths) + experiment.dwell_s
    runs = punctures(engine, scene, scene_config, controller, trials, cmd, depths, read)
    direct, compensated = (np.abs(d).reshape(-1, per) for d in runs["deviation_mm"])
    return {
        "depth_mm": list(experiment.depths_mm),
        "direct_mean_mm": direct.mean(1),
        "compensated_mean_mm": compensated.mean(1),
        "direct_std_mm": direct.std(1),
        "compensated_std_mm": compensated.std(1),
        "direct_mm": direct,
        "compensated_mm": compensated,
        **_safety(runs),
        "trials": _trial_table(drawn),
    }


def _safety(runs) -> dict:
    """How many runs the force threshold stopped, and the compensation loop's work."""
    return {
        "direct_stopped": runs["stopped"][0],
        "compensated_stopped": runs["stopped"][1],
        "direct_stop_reason": [compensation.STOP_REASONS[int(r)] for r in runs["reason"][0]],
        "compensated_stop_reason": [compensation.STOP_REASONS[int(r)] for r in runs["reason"][1]],
        "direct_stop_force_N": np.where(runs["stopped"][0], runs["stop_force_N"][0], np.nan),
        "compensated_stop_force_N": np.where(runs["stopped"][1], runs["stop_force_N"][1], np.nan),
        "direct_peak_force_N": runs["peak_force_N"][0],
        "compensated_peak_force_N": runs["peak_force_N"][1],
        "corrections": runs["corrections"][1],
        "converged": runs["converged"][1],
    }


def _trial_table(trials: trials_lib.Trials) -> dict:
    """Each trial's drawn truth, for the record (the compensated runs never see it)."""
    return {"k_N_per_mm": trials.k_N_per_mm, "c_Ns_per_mm": trials.c_Ns_per_mm,
            "friction_scale": trials.friction_scale, "lead_error": trials.lead_error}


def tissue_references(engine, scene: Scene, scene_config: Config, protocol: drive.Protocol,
                      trials: trials_lib.Trials, trial_config: trials_lib.TrialConfig) -> list:
    """One twin recording per trial (its own tissue, lead error and seeded sensor noise).

    Force and deformation carry Gaussian noise; displacement and rotation are recorded exactly.
    """
    cmd = drive.command(protocol, scene.gap_mm, scene.dt)
    x = trials_lib.realised_travel(trials, cmd.x)
    zeros = np.zeros_like(cmd.t)
    tr = engine.traces(trials_lib.params(trials, scene_config), rollout.Signals(cmd.t, x, cmd.theta, zeros, zeros))
    keys = jax.vmap(jax.random.split)(jnp.asarray(trials.noise_key))
    shape = tr.force_N.shape[1:]
    noise = lambda k: np.asarray(jax.vmap(lambda key: jax.random.normal(key, shape))(k), float)
    force = tr.force_N + trial_config.force_noise_N * noise(keys[:, 0])
    deformation = tr.deformation_mm + trial_config.deformation_noise_mm * noise(keys[:, 1])
    return [Reference(t_s=np.asarray(cmd.t, float), x_mm=tr.x_mm[i].astype(float), force_N=force[i],
                      deformation_mm=deformation[i], theta_deg=tr.theta_deg[i].astype(float))
            for i in range(len(force))]


def identify_tissue(engine, scene: Scene, scene_config: Config, protocol: drive.Protocol,
                    trial_config: trials_lib.TrialConfig, n: int, config: IdentifyConfig, progress=False) -> dict:
    """Fig. 14: n identifications, each against its own trial's reference, as one batch of n swarms.

    Swarm r's particles are rollouts driven by reference r's recorded motion and compared
    with its force and deformation (:func:`axial_jax.identify.identify` with one row per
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
