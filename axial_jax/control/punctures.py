"""Batches of servo punctures on the twin: planned commands, each mode's controller settings, the
per-trial metrics of a batch (reduced inside the engine's program) and the twin's recordings.

*Axial deviation* of a puncture (ours, precisely): ``dwell_s`` after its planned
stop, the needle tip's position minus the displaced target's, where the target is
the point of the tissue at the planned depth below the surface's rest position.
The bundled scene is a lumped block, so that point moves one-to-one with the
tissue deformation: ``deviation = (x − gap − depth) − target_displacement``
(negative: the tip falls short of the dragged target).
"""

from dataclasses import dataclass, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import units
from axial_jax.control import compensation
from axial_jax.control import trials as trials_lib
from axial_jax.data.reference import Reference
from axial_jax.data.signals import Signals
from axial_jax.errors import InputError
from axial_jax.model import drive
from axial_jax.model.scene import Config, Scene


def positive_int(name, value):
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise InputError(f"{name} must be a positive integer, got {value!r}")


@dataclass(frozen=True)
class Twin:
    """What every batch punctures on: the servo ``engine``, its ``scene`` and ``scene_config``, and the feed
    ``controller`` (its force noise the trials')."""

    engine: object
    scene: Scene
    scene_config: Config
    controller: compensation.Compensation


class Schedule(NamedTuple):
    """Punctures planned at several depths on one time grid: the deepest one's ``protocol``, the commands
    ``cmd`` (x, theta (depths, T); :func:`commands`) and the ``depths_mm``."""

    protocol: drive.Protocol
    cmd: drive.Command
    depths_mm: tuple


class Rows(NamedTuple):
    """One batch's planned punctures per trial: commands ``cmd`` (x, theta (T,) or (n, T)), planned depths
    ``depths_mm`` (n,) and when each deviation is read, ``read_s`` (n,)."""

    cmd: drive.Command
    depths_mm: np.ndarray
    read_s: np.ndarray


class Mode(NamedTuple):
    """How one mode punctures: whether it compensates and, per trial ((n,) arrays, or None for the
    controller's), its nominal k (N/mm), settle time (s) and correction velocity (mm/s)."""

    compensate: bool
    k_N_per_mm: np.ndarray = None
    settle_s: np.ndarray = None
    correction_velocity_mm_s: np.ndarray = None


DIRECT, NOMINAL = Mode(False), Mode(True)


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


def schedule(scene: Scene, protocol: drive.Protocol, depths_mm) -> Schedule:
    """The :class:`Schedule` of ``protocol`` (the deepest puncture's) at ``depths_mm``."""
    return Schedule(protocol, commands(scene, protocol, depths_mm), tuple(depths_mm))


def check_reach(scene: Scene, depth_mm, margin_mm=20.0):
    """The planned travel plus room for the compensation must fit the feed's limit switch range."""
    reach = scene.gap_mm + depth_mm + margin_mm
    if reach > scene.feed_range_mm[1]:
        raise InputError(f"depth {depth_mm:g} mm needs {reach:g} mm of feed (gap {scene.gap_mm:g} mm + "
                         f"{margin_mm:g} mm for compensation), but the feed's range ends at "
                         f"{scene.feed_range_mm[1]:g} mm")


def take(trials: trials_lib.Trials, index) -> trials_lib.Trials:
    """Some of the trials (copies)."""
    return trials_lib.Trials(*(np.array(a)[index] for a in trials))


def trial_table(trials: trials_lib.Trials) -> dict:
    """Each trial's drawn truth, for the record (the compensated runs never see it)."""
    return {"k_N_per_mm": trials.k_N_per_mm, "c_Ns_per_mm": trials.c_Ns_per_mm,
            "friction_scale": trials.friction_scale, "lead_error": trials.lead_error}


def _summary(out, read):
    """Per rollout: the tip and target (m) at its read step, its peak |force| (N) and its last controller state."""
    x, force, _, target, *_, state = out
    rows = jnp.arange(x.shape[0])
    return x[rows, read], target[rows, read], jnp.abs(force).max(1), jax.tree_util.tree_map(lambda a: a[:, -1], state)


def _batch(twin: Twin, trials: trials_lib.Trials, cmd: drive.Command, modes: dict, params):
    """The batch of every mode's punctures of each trial (mode-major): (params, signals, controller states)."""
    n, m = len(trials.k_N_per_mm), len(modes)
    repeat = lambda a: np.concatenate([np.asarray(a)] * m)
    x = trials_lib.realised_travel(trials, cmd.x)
    zeros = np.zeros_like(cmd.t)
    signals = Signals(cmd.t, repeat(x), repeat(np.broadcast_to(cmd.theta, x.shape)), zeros, zeros)
    per_trial = lambda value, default: np.full(n, default) if value is None else np.asarray(value, float)
    spec = list(modes.values())
    states = compensation.initial_states(
        repeat(trials.noise_key), np.repeat([mode.compensate for mode in spec], n),
        k_N_per_mm=np.concatenate([per_trial(mode.k_N_per_mm, 0.0) for mode in spec]),
        settle_s=np.concatenate([per_trial(mode.settle_s, -1.0) for mode in spec]),
        correction_velocity_mm_s=np.concatenate([per_trial(mode.correction_velocity_mm_s, 0.0) for mode in spec]))
    params = trials_lib.params(trials, twin.scene_config) if params is None else params
    return jax.tree_util.tree_map(repeat, params), signals, states


def runs(twin: Twin, trials: trials_lib.Trials, rows: Rows, modes: dict, params=None) -> dict:
    """Every mode's punctures of each trial, one batch of (modes·n), and their axial deviations (mm).

    ``modes`` maps a mode name to its :class:`Mode`; ``params`` is the physics punctured ((n,) leaves;
    default the trials' truth). Returns per mode a dict of (n,) arrays, reduced from each rollout's steps
    inside the engine's program (:meth:`~axial_jax.engines.rollout.Batched.summaries`: memory of a chunk's
    steps, not the batch's), and ``batch``, the batch itself (what :func:`punctures` traces).
    """
    n, m, scene = len(trials.k_N_per_mm), len(modes), twin.scene
    params, signals, states = _batch(twin, trials, rows.cmd, modes, params)
    repeat = lambda a: np.concatenate([np.asarray(a, float)] * m)
    read = np.minimum(np.round(repeat(rows.read_s) / scene.dt).astype(int), len(rows.cmd.t) - 1)
    x_read, target_read, peak, st = twin.engine.summaries(params, signals, _summary, read,
                                                          controller=twin.controller, controller_state=states)
    planned = scene.gap_mm + repeat(rows.depths_mm)
    deviation = units.m_to_mm(x_read).astype(float) - planned - units.m_to_mm(target_read).astype(float)
    out = {"batch": (params, signals, states)}
    for i, mode in enumerate(modes):
        part = slice(i * n, (i + 1) * n)
        out[mode] = {"deviation_mm": deviation[part], "stopped": st.stopped[part], "reason": st.reason[part],
                     "stop_time_s": st.stop_time[part], "stop_force_N": st.stop_force[part],
                     "corrections": st.corrections[part], "converged": st.done[part], "peak_force_N": peak[part]}
    return out


def punctures(twin: Twin, trials: trials_lib.Trials, rows: Rows) -> dict:
    """Direct and compensated (nominal) punctures of each trial, one batch of 2n (:func:`runs`): each
    quantity as a (direct, compensated) pair, and the batch's every step, ``trace`` (for plots)."""
    out = runs(twin, trials, rows, {"direct": DIRECT, "nominal": NOMINAL})
    pairs = {key: (out["direct"][key], out["nominal"][key]) for key in out["direct"]}
    params, signals, states = out["batch"]
    return dict(pairs, trace=twin.engine.traces(params, signals, controller=twin.controller,
                                                controller_state=states))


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
