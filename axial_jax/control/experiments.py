"""The paper's compensation experiments on the twin, each one vmapped batch (paper Figs. 16, 17).

The *axial deviation* of a puncture is :mod:`axial_jax.control.punctures`'; its magnitude is what the
experiments report, and a puncture *coincides* when it is below the threshold.

Every experiment draws its trials once (:mod:`axial_jax.control.trials`) and runs the
direct and the compensated puncture of each trial side by side in one batch: the
same tissue, lead error and sensor-noise key. The compensated runs know only the
nominal (identified) k and c in their :class:`~axial_jax.control.compensation.Compensation`;
the controller reads the force through the trials' sensor noise.

With a :class:`~axial_jax.control.patients.Cohort` the trials are patients' needles and a third mode
joins: ``patient`` compensates each patient's needles with the k (and c, for the settle time)
identified from that patient's first needle(s), recorded on the twin before
(:func:`~axial_jax.control.patients.identify_patients`), at a velocity planned on its identified twin
(:func:`~axial_jax.control.planning.plan_patients`). All modes run on the same needles in one batch.
"""

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import jax
import numpy as np

from axial_jax import inputs
from axial_jax import progress as progress_lib
from axial_jax.control import compensation
from axial_jax.control import trials as trials_lib
from axial_jax.control.compensated import ABS_KEY, PREFIX, Compensated, check_modes
from axial_jax.control.patients import Cohort, draw_cohort, identify_patients
from axial_jax.control.planning import plan_patients
from axial_jax.control.punctures import (
    DIRECT,
    NOMINAL,
    Mode,
    Rows,
    Twin,
    check_reach,
    positive_int,
    runs,
    schedule,
    stop_time,
    take,
    trial_table,
)
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.model import drive


@dataclass(frozen=True)
class Positioning:
    """The positioning experiment (Fig. 16): direct puncture to one depth, many trials."""

    depth_mm: float = 30.0
    velocity_mm_s: float = drive.PAPER_VELOCITY_MM_S
    rotation: bool = False
    trials: int = 20
    threshold_mm: float = 0.5
    dwell_s: float = 4.0

    def __post_init__(self):
        positive_int("trials", self.trials)
        drive.Protocol(self.depth_mm, self.velocity_mm_s, self.rotation, dwell_s=self.dwell_s)
        inputs.positive_finite(self, ("threshold_mm",))


@dataclass(frozen=True)
class Depth:
    """The depth experiment (Fig. 17): sinusoidal rotation, the same trials punctured at each depth.

    Reusing the trials at every depth (common random numbers) makes the curve show
    the effect of depth rather than of which tissues were drawn where.
    """

    depths_mm: tuple = (50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0)
    velocity_mm_s: float = drive.PAPER_VELOCITY_MM_S
    rotation: bool = True
    trials_per_depth: int = 5
    dwell_s: float = 4.0

    def __post_init__(self):
        positive_int("trials_per_depth", self.trials_per_depth)
        object.__setattr__(self, "depths_mm", tuple(float(d) for d in self.depths_mm))
        if not self.depths_mm:
            raise InputError("depths_mm must hold at least one depth")
        for d in self.depths_mm:
            drive.Protocol(d, self.velocity_mm_s, self.rotation, dwell_s=self.dwell_s)


@dataclass(frozen=True)
class Arms:
    """Who an experiment punctures and how: its ``modes``, and n drawn trials or, with a ``cohort``, the
    cohort's compensated needles (``identifier``: the patients' identification engine, default a reduced one)."""

    modes: tuple
    n: int
    cohort: Cohort = None
    identifier: object = None


def positioning(twin: Twin, experiment: Positioning, trial_config: trials_lib.TrialConfig,
                modes=("direct", "nominal"), cohort: Cohort = None, identifier=None) -> dict:
    """Fig. 16: |deviation| of each puncture in each mode, and the coincidence rates.

    Without a cohort, ``experiment.trials`` drawn trials; with one, its compensated needles
    (``identifier``: the identification's engine, default a reduced one).
    """
    check_reach(twin.scene, experiment.depth_mm)
    protocol = drive.Protocol(experiment.depth_mm, experiment.velocity_mm_s, experiment.rotation,
                              dwell_s=experiment.dwell_s)
    r = _compare(twin, trial_config, schedule(twin.scene, protocol, (experiment.depth_mm,)),
                 Arms(modes, experiment.trials, cohort, identifier))
    out = {"depth_mm": experiment.depth_mm, "threshold_mm": experiment.threshold_mm}
    for mode in r["modes"]:
        deviation = r["runs"][mode]["deviation_mm"]
        out[ABS_KEY[mode]] = np.abs(deviation)
        out[f"{PREFIX[mode]}_signed_mm"] = deviation
        out[f"{PREFIX[mode]}_coincidence"] = float(np.mean(np.abs(deviation) < experiment.threshold_mm))
    return {**out, **r["report"]}


def depth(twin: Twin, experiment: Depth, trial_config: trials_lib.TrialConfig, modes=("direct", "nominal"),
          cohort: Cohort = None, identifier=None) -> dict:
    """Fig. 17: mean, spread and maximum of |deviation| against depth in each mode.

    Without a cohort, ``experiment.trials_per_depth`` drawn trials; with one, its compensated
    needles, each patient identified afresh at each depth from its first needles' punctures there.
    """
    check_reach(twin.scene, max(experiment.depths_mm))
    protocol = drive.Protocol(experiment.depths_mm[-1], experiment.velocity_mm_s, experiment.rotation,
                              dwell_s=experiment.dwell_s)
    r = _compare(twin, trial_config, schedule(twin.scene, protocol, experiment.depths_mm),
                 Arms(modes, experiment.trials_per_depth, cohort, identifier))
    out = {"depth_mm": list(experiment.depths_mm)}
    for mode in r["modes"]:
        deviation = np.abs(r["runs"][mode]["deviation_mm"]).reshape(len(experiment.depths_mm), -1)
        prefix = PREFIX[mode]
        out.update({f"{prefix}_mean_mm": deviation.mean(1), f"{prefix}_std_mm": deviation.std(1),
                    f"{prefix}_max_mm": deviation.max(1), ABS_KEY[mode]: deviation})
    return {**out, **r["report"]}


def _patient_mode(twin: Twin, trial_config, cohort: Cohort, needles, planned, identifier):
    """The patient mode's :class:`~axial_jax.control.punctures.Mode` (per compensated needle, depth-major)
    and its record: each patient identified and its correction velocity planned at each depth."""
    k, settle, patients, identification = identify_patients(twin, trial_config, cohort, needles, planned,
                                                            identifier)
    velocity, plan = plan_patients(twin, cohort, patients, planned)
    per_needle = lambda a: np.repeat(a, cohort.compensated, axis=1).ravel()
    mode = Mode(True, per_needle(k), per_needle(settle), None if velocity is None else per_needle(velocity))
    return mode, {"patients": patients, "identification": identification, "plan": plan,
                  "needle_patient": np.repeat(np.arange(cohort.patients), cohort.compensated)}


def _compare(twin: Twin, trial_config: trials_lib.TrialConfig, planned, arms: Arms) -> dict:
    """Every mode's punctures of the same trials at every depth of ``planned`` (depth-major), one batch, and
    the record. The trials are ``arms.n`` drawn ones, or the cohort's compensated needles (patient-major);
    the same trials are punctured at every depth."""
    modes, cohort = check_modes(arms.modes), arms.cohort
    if "patient" in modes and cohort is None:
        raise InputError("patient mode needs a cohort (patients and their needles)")
    twin = replace(twin, controller=replace(twin.controller, force_noise_N=trial_config.force_noise_N))
    if cohort is None:
        drawn = trials_lib.draw(trial_config, arms.n)
    else:
        needles = draw_cohort(trial_config, cohort)
        needle = np.arange(len(needles.k_N_per_mm)) % cohort.needles
        drawn = take(needles, needle >= cohort.identify_needles)
    n, protocol, cmd = len(drawn.k_N_per_mm), planned.protocol, planned.cmd
    trials = jax.tree_util.tree_map(lambda a: np.concatenate([np.asarray(a)] * len(planned.depths_mm)), drawn)
    depths = np.repeat(planned.depths_mm, n)
    spec, report = {"direct": DIRECT, "nominal": NOMINAL}, {}
    if "patient" in modes:
        spec["patient"], report = _patient_mode(twin, trial_config, cohort, needles, planned, arms.identifier)
    rows = Rows(drive.Command(cmd.t, np.repeat(cmd.x, n, axis=0), np.repeat(cmd.theta, n, axis=0)), depths,
                stop_time(twin.scene, protocol, depths) + protocol.dwell_s)
    out = runs(twin, trials, rows, {m: spec[m] for m in modes})
    report.update(_safety(out, modes), trials=trial_table(drawn))
    return {"modes": modes, "runs": out, "report": report}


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


def rollouts(setup, modes, cohort: Cohort = None) -> int:
    """Punctures of one experiment's batch: every mode's, at every depth."""
    per_depth = setup.trials if isinstance(setup, Positioning) else setup.trials_per_depth
    if cohort is not None:
        per_depth = cohort.patients * cohort.compensated
    depths = 1 if isinstance(setup, Positioning) else len(setup.depths_mm)
    return len(check_modes(modes)) * depths * per_depth


def compensate(engine, scene, scene_config, controller: compensation.Compensation,
               trial_config: trials_lib.TrialConfig, setups, *, modes=("direct", "nominal"), cohort: Cohort = None,
               nominal: dict = None, progress=False, side_by_side: bool = None) -> Compensated:
    """Run each experiment of ``setups`` (a :class:`Positioning`, a :class:`Depth`, or both) in every mode
    on the servo ``engine``.

    ``nominal`` records where the controller's k and c came from (default: the controller's own);
    ``progress`` shows each batch on stderr (:mod:`axial_jax.progress`); ``side_by_side``: both experiments
    at once, one thread each (None: where the engine is on an accelerator, whose long scans of small steps
    leave it waiting on the host between them; a CPU's cores already run each batch). The experiments share
    nothing, so each gives what it gives alone.
    """
    modes = check_modes(modes)
    kinds = {Positioning: "positioning", Depth: "depth"}
    chosen = {kinds[type(s)]: s for s in setups if type(s) in kinds}
    if not chosen or len(chosen) != len(tuple(setups)):
        raise InputError("setups must hold one Positioning, one Depth, or one of each")
    per_experiment = 2 if "patient" in modes else 1  # patient mode records its first needles first
    bar = progress_lib.Progress("compensate", per_experiment * len(chosen), "batch", enabled=progress)
    twin = Twin(progress_lib.Counting(engine, bar), scene, scene_config, controller)
    records = {}
    start = time.perf_counter()
    experiment = {name: (positioning if name == "positioning" else depth) for name in chosen}
    if side_by_side is None:
        side_by_side = not sharding.cpus(engine.mesh.devices.flat)
    with bar:
        if side_by_side and len(chosen) > 1:
            bar.phase(" and ".join(f"{name}: {rollouts(setup, modes, cohort)} punctures"
                                   for name, setup in chosen.items()) + ", side by side")
            pool = ThreadPoolExecutor(len(chosen), thread_name_prefix="experiment")
            try:
                started = {name: pool.submit(experiment[name], twin, setup, trial_config, modes, cohort)
                           for name, setup in chosen.items()}
                records = {name: future.result() for name, future in started.items()}
            finally:
                pool.shutdown(wait=False, cancel_futures=True)  # an interrupt or a failure does not wait
        else:
            for i, (name, setup) in enumerate(chosen.items()):
                bar.phase(f"{name}: {rollouts(setup, modes, cohort)} punctures" + (", compiling" if i == 0 else ""))
                records[name] = experiment[name](twin, setup, trial_config, modes, cohort)
        bar.close(f"{len(chosen)} experiment(s) done")
    nominal = nominal or {"k_N_per_mm": controller.k_N_per_mm, "c_Ns_per_mm": controller.c_Ns_per_mm,
                          "source": "controller"}
    return Compensated(modes, nominal, controller, trial_config, cohort, records.get("positioning"),
                       chosen.get("positioning"), records.get("depth"), chosen.get("depth"),
                       {"path": str(scene.path), "config": scene_config}, sharding.device_name(),
                       time.perf_counter() - start)
