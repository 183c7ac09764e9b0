"""Patient cohorts: each patient's tissue drawn once, its needles each with their own lead error and
noise, and each patient identified from its first needles' recordings on the twin.

The patient mode of the experiments (:mod:`axial_jax.control.experiments`) compensates each patient's
other needles with the k (and c, for the settle time) identified here, at a correction velocity
planned on the patient's identified twin (:mod:`axial_jax.control.planning`).
"""

import contextlib
import math
import time
from dataclasses import dataclass, field, replace

import jax
import numpy as np

from axial_jax import inputs
from axial_jax.control import trials as trials_lib
from axial_jax.control.punctures import Schedule, Twin, positive_int, record, take
from axial_jax.engines import sharding
from axial_jax.engines.reduced import ReducedEngine
from axial_jax.errors import InputError
from axial_jax.identification import driver as identify_lib
from axial_jax.identification.config import IdentifyConfig
from axial_jax.identification.diagnostics import identifiability
from axial_jax.model import drive
from axial_jax.optim import pso as pso_lib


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
        (:func:`axial_jax.control.planning.plan_patients`); empty: every patient is corrected at the
        controller's velocity.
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
    plan_velocities_mm_s: tuple = (drive.PAPER_VELOCITY_MM_S, 15.0, 17.5, 20.0, 22.5, 25.0, 30.0)
    plan_force_fraction: float = 0.95
    plan_deviation_mm: float = 0.1

    def __post_init__(self):
        for name in ("patients", "needles", "identify_needles"):
            positive_int(name, getattr(self, name))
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
        object.__setattr__(self, "plan_velocities_mm_s", _velocities(self.plan_velocities_mm_s))
        if not 0 < self.plan_force_fraction <= 1:
            raise InputError(f"plan_force_fraction must be in (0, 1], got {self.plan_force_fraction!r}")
        inputs.positive_finite(self, ("plan_deviation_mm",))

    @property
    def compensated(self) -> int:
        """Needles compensated per patient."""
        return self.needles - self.identify_needles

    def identify_config(self) -> IdentifyConfig:
        return IdentifyConfig(pso=self.pso, fit=self.fit, repeats=1, diagnostics=True)


def _velocities(values) -> tuple:
    """Distinct positive finite velocities (mm/s), or an InputError."""
    try:
        velocities = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InputError(f"plan_velocities_mm_s must be numbers (mm/s), got {values!r}") from None
    if not all(0 < v < float("inf") for v in velocities) or len(set(velocities)) != len(velocities):
        raise InputError(f"plan_velocities_mm_s must be distinct positive finite velocities (mm/s), got "
                         f"{', '.join(f'{v:g}' for v in velocities)}")
    return velocities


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


def _patient(result, p: int, cohort: Cohort, needles: trials_lib.Trials, controller, first: int = 0) -> dict:
    """Patient p's record from its recordings' identification (its rows from ``first`` + p·m on): the pooled
    parameters and the k, c used."""
    m = cohort.identify_needles
    tables = [identifiability(result, r) for r in range(first + p * m, first + (p + 1) * m)]
    identified = {name: _pooled([t[name] for t in tables]) for name in cohort.fit}
    kk, cc = identified["k_N_per_mm"], identified.get("c_Ns_per_mm", {"identifiable": False})
    fallback = not kk["identifiable"]
    k_used = controller.k_N_per_mm if fallback else kk["value"]
    c_used = cc["value"] if cc["identifiable"] and not fallback else controller.c_Ns_per_mm
    i = p * cohort.needles
    return {"patient": p, "identified": identified,
            "truth": {"k_N_per_mm": float(needles.k_N_per_mm[i]), "c_Ns_per_mm": float(needles.c_Ns_per_mm[i]),
                      "friction_scale": float(needles.friction_scale[i])},
            "k_N_per_mm": float(k_used), "c_Ns_per_mm": float(c_used), "settle_s": float(c_used / k_used),
            "fallback": fallback,
            "why": f"k not determined ({kk.get('why', 'not identified')}): nominal k and c" if fallback else None}


def identification_engine(twin: Twin, platform: str = None) -> tuple:
    """The patients' identification engine (the exact reduced one) and the context its work runs in, by the
    default device's ``platform`` (None: this JAX's): on a CPU, every host CPU device
    (:func:`~axial_jax.engines.sharding.host_cores`), each stepping its part of the swarms; on an accelerator, its
    devices, the swarms of every depth one batch and the fits and intervals too
    (:func:`~axial_jax.identification.diagnostics.rows_per_call`)."""
    drive_config = twin.scene_config.drive
    if (platform or jax.default_backend()) != "cpu":
        return ReducedEngine(twin.scene, drive_config), contextlib.nullcontext
    with sharding.on_host():
        return ReducedEngine(twin.scene, drive_config, devices=sharding.host_cores()), sharding.on_host


def identify_patients(twin: Twin, trial_config: trials_lib.TrialConfig, cohort: Cohort, needles: trials_lib.Trials,
                      planned: Schedule, identifier=None):
    """Each patient identified at each depth from its first needles' direct punctures there.

    The first ``identify_needles`` needles of each patient (of the cohort's ``needles``) are punctured
    directly on the servo twin along ``planned.cmd`` and recorded with their sensor noise
    (:func:`~axial_jax.control.punctures.record`); each depth's recordings are one identification (one swarm
    per recording, on ``identifier``, default :func:`identification_engine`'s). A patient's
    parameters pool its recordings (:func:`_pooled`). It compensates with its identified k and a settle
    time of one identified time constant c/k; when k is not determined (or not finite) it falls back to
    the controller's nominal k and c, and c alone undetermined falls back to the nominal c.

    Every depth's identification is one group of a single batch (:func:`~axial_jax.identification.driver.identify`
    ``groups``: one compiled step and one loop for all depths, each depth's swarms searching as they
    would alone).

    Returns k (N/mm) and settle times (s), each (depths, patients), one record per (depth,
    patient) and one of the identification batch (``wall_s``: the swarms, their compile and the
    intervals, for all patients and depths at once; ``swarm_wall_s``: the swarms and compile; per swarm,
    depth-major, its ``iterations``).
    Nothing here reads a needle's truth but the twin's recording and the record's ``truth``.
    """
    placed = contextlib.nullcontext
    if identifier is None:
        identifier, placed = identification_engine(twin)
    p_n, m, depths_mm, cmd = cohort.patients, cohort.identify_needles, planned.depths_mm, planned.cmd
    first = take(needles, [p * cohort.needles + j for p in range(p_n) for j in range(m)])
    rows = jax.tree_util.tree_map(lambda a: np.concatenate([a] * len(depths_mm)), first)
    along = drive.Command(cmd.t, np.repeat(cmd.x, p_n * m, axis=0), np.repeat(cmd.theta, p_n * m, axis=0))
    refs = record(twin.engine, twin.scene_config, trial_config, rows, along, cohort.deformation)
    k, settle = np.empty((len(depths_mm), p_n)), np.empty((len(depths_mm), p_n))
    start = time.perf_counter()
    with placed():
        result = identify_lib.identify(refs, twin.scene, twin.scene_config, cohort.identify_config(),
                                       engine=identifier, progress=False, groups=len(depths_mm))
    wall_s = time.perf_counter() - start
    batches = [{"depths_mm": [float(d) for d in depths_mm], "swarms": len(result.fitness), "wall_s": wall_s,
                "swarm_wall_s": result.wall_s, "compile_s": result.compile_s,
                "diagnostics_s": result.diagnostics_s, "iterations": result.iterations,
                "stop_reasons": result.stop_counts(), "warnings": result.warnings}]
    records = []
    for d, depth_mm in enumerate(depths_mm):
        for p in range(p_n):
            r = _patient(result, p, cohort, needles, twin.controller, d * p_n * m)
            k[d, p], settle[d, p] = r["k_N_per_mm"], r["settle_s"]
            records.append({"patient": p, "depth_mm": float(depth_mm), **r, "identify_wall_s": wall_s})
    return k, settle, records, batches
