"""Identification of any set of named tissue and rig parameters by the adaptive PSO + Levy swarm.

The one identification driver: the CLI, the tissue experiments, the benchmarks and the
notebooks all call :func:`identify`. The twin is driven by each reference's recorded
needle motion (prescribed feed and rotation), and each particle is one rollout whose
sensor force and tissue deformation are compared with the reference's inside the scan
(paper §4, Eq. 15). The free parameters (:mod:`axial_jax.model.parameters`; by default the
paper's k and c) are searched in the unit cube of their boxes.

``references`` is one recording or a list (one row each, e.g. a tissue's trials); every
row gets ``repeats`` independent swarms, and all rows × repeats × particles are one batch
of rollouts per iteration. With ``joint`` the list is several recordings of one tissue,
fitted together (:mod:`axial_jax.identification.joint`): the tissue's parameters shared, the
free offsets and ``per_recording`` names each recording's own. A swarm stops at its fit target (the config's; raised to a
factor of the recording's noise floor, :func:`noise_floor`, when ``noise_floor_factor``
is set), when its best fitness stalls, or at the iteration cap; each swarm's
``stop_reason`` says which. With ``restart_factor`` a swarm that stalls above that factor of
its noise floor is started afresh (new positions, the remaining iterations; its best so far
kept), so the stall rule never ends a search whose fit is far from the noise.
:func:`polish_after_swarm` refines every repeat by gradients
(:mod:`axial_jax.optim.polish`) and gives the intervals at the polished estimate.
"""

import concurrent.futures
import functools
import math
import sys
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import progress as progress_lib
from axial_jax import units
from axial_jax.data import events
from axial_jax.data.reference import Reference
from axial_jax.data.signals import Signals
from axial_jax.engines import choice, rollout, sharding
from axial_jax.errors import InputError
from axial_jax.identification import detected
from axial_jax.identification import joint as joint_lib
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import Objective
from axial_jax.model.scene import Config, Scene
from axial_jax.optim import polish as polish_lib
from axial_jax.optim import pso as pso_lib
from axial_jax.optim import uncertainty

FORCE_ONLY_NOTE = ("reference has no deformation: identified from the force alone, which leaves some parameters "
                   "poorly determined; see each parameter's "
                   "'identifiable' and 'why' for what the force determines")

IDENTIFIABLE_RELATIVE = 0.1
"""A magnitude is identifiable when its 95 % interval's half-width is below this fraction of its value."""

IDENTIFIABLE_BOX = 0.05
"""An offset (contact, tare) is identifiable when its 95 % half-width is below this fraction of its box."""

REMEDIES = ("friction_scale", "contact_mm", "force_bias_N", "cutting_force_N", "puncture_force_N")
"""The nuisance parameters a misfit warning suggests freeing (those not free already)."""

CORRELATED = 0.95
"""|correlation| above which two parameters are reported as traded against each other."""

AGREE = 0.05
"""A swarm agrees with its row's best when its fitness is within this fraction of the best's."""

MISFIT = 2.0
"""A fitted force deviating by more than this many times the recording's own noise (RMS against σ, and
above 1 % of the force's range) means the twin does not explain the recording."""


class Bounds:
    """Search boxes by parameter name, (low, high) in the name's units; unnamed ones keep their default."""

    def __init__(self, **boxes):
        self._boxes = tuple(sorted((name, params_lib.box_pair(name, box)) for name, box in boxes.items()))

    def __iter__(self):
        return iter(dict(self._boxes))

    def __getitem__(self, name):
        return dict(self._boxes)[name]

    def __len__(self):
        return len(self._boxes)

    def items(self):
        return self._boxes

    def __eq__(self, other):
        return isinstance(other, Bounds) and self._boxes == other._boxes

    def __hash__(self):
        return hash(self._boxes)

    def __repr__(self):
        return f"Bounds({', '.join(f'{n}={b}' for n, b in self._boxes)})"

    def to_dict(self):
        return {n: list(b) for n, b in self._boxes}


RECORDING_SWARMS = 4
"""Independent swarms of an identification from recordings, by default: the best is reported, and how many agree."""

RESTART_FACTOR = 3.0
"""On recordings, a swarm that stalls above this factor of its noise floor starts afresh (by default)."""


@dataclass(frozen=True)
class IdentifyConfig:
    """Everything an identification needs besides the references and the scene.

    Attributes:
      pso: swarm hyperparameters (paper: m = 100, Iter = 100, Fit = 0.1, ω 1.2 → 0.2, α0 = 0.01,
        β = 2), with the fit target 0 and the stall rule on (15 iterations below 0.1 % relative
        progress): the paper's J <= 0.1 is an absolute number of its own twin setup and stops short of
        the minimum, so the stall rule decides (the command line's defaults are these).
      objective: fitness definition (ITAE over force and deformation by default).
      fit: names of the free parameters (:mod:`axial_jax.model.parameters`); default the paper's (k, c).
      bounds: boxes that replace the free parameters' default boxes.
      repeats: independent identifications per reference, run as one batch (paper: 150).
      seed: PRNG seed; every swarm's stream is split from it.
      noise_floor_factor: a swarm also stops once its fitness is within this factor of the
        expected fitness at the truth given the recording's own noise (:func:`noise_floor`);
        None: the config's fit target only.
      diagnostics: each reference's fit (R², RMS, the fitted signals) and the Gauss–Newton intervals of
        every free parameter at its estimate (one recorded rollout with a tangent per parameter).
      joint: the references are recordings of one tissue, fitted together by ``repeats`` swarms: the
        free parameters shared but for the offsets (contact_mm, force_bias_N) and ``per_recording``,
        which each recording has its own.
      per_recording: further free parameters each recording of a joint fit has its own.
      restart_factor: a swarm stopped by the stall rule with its fitness above this factor of its
        noise floor starts afresh while at least the stall window of iterations is left; None: never.
      detect: read the start from the recordings themselves before the search
        (:func:`axial_jax.identification.detected.from_recordings`): ``contact_mm``'s value and box (unless the
        scene's rig sets it), the capsule's puncture force and tip stiffness boxes, and with ``layers`` one
        internal layer per rupture after the capsule; what was found goes into the result
        (``contact_detected_mm``, ``layers_detected``).
      layers: with ``detect``: "auto" (every rupture after the capsule), N (the N largest) or None.
      held: with ``detect``: names whose configured values detection keeps (the command line's ``--set``).
    """

    pso: pso_lib.PSOConfig = field(default_factory=lambda: pso_lib.PSOConfig(fit_target=0.0, stall_iterations=15))
    objective: Objective = field(default_factory=Objective)
    fit: tuple = params_lib.DEFAULT_FIT
    bounds: Bounds = field(default_factory=Bounds)
    repeats: int = 1
    seed: int = 0
    noise_floor_factor: float | None = None
    diagnostics: bool = True
    joint: bool = False
    per_recording: tuple = ()
    restart_factor: float | None = None
    detect: bool = False
    layers: str | int | None = None
    held: tuple = ()

    @classmethod
    def recording(cls, **fields) -> "IdentifyConfig":
        """The defaults of an identification from recordings (the command line's with ``--reference``): the
        start read from the recordings (``detect``), :data:`RECORDING_SWARMS` swarms whose stalled members
        restart above :data:`RESTART_FACTOR` × the noise floor; ``fields`` as the constructor's."""
        return cls(**{"repeats": RECORDING_SWARMS, "restart_factor": RESTART_FACTOR, "detect": True, **fields})

    def __post_init__(self):
        if not isinstance(self.repeats, int) or isinstance(self.repeats, bool) or self.repeats < 1:
            raise InputError(f"repeats must be a positive integer, got {self.repeats!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or not 0 <= self.seed < 2**32:
            raise InputError(f"seed must be an integer in [0, 2**32), got {self.seed!r}")
        if isinstance(self.fit, str):
            object.__setattr__(self, "fit", tuple(n.strip() for n in self.fit.split(",") if n.strip()))
        object.__setattr__(self, "fit", tuple(self.fit))
        if isinstance(self.bounds, dict):
            object.__setattr__(self, "bounds", Bounds(**self.bounds))
        if isinstance(self.per_recording, str):
            object.__setattr__(self, "per_recording",
                               tuple(n.strip() for n in self.per_recording.split(",") if n.strip()))
        object.__setattr__(self, "per_recording", tuple(self.per_recording))
        if self.per_recording and not self.joint:
            raise InputError("per_recording names parameters of a joint fit: set joint=True (several recordings)")
        object.__setattr__(self, "layers", detected.layers_request(self.layers, "layers"))
        if self.layers is not None and not self.detect:
            raise InputError("layers are read from the recordings: set detect=True")
        object.__setattr__(self, "held", tuple(self.held))
        for name in ("noise_floor_factor", "restart_factor"):
            f = getattr(self, name)
            if f is not None and (isinstance(f, bool) or not isinstance(f, (int, float)) or not 1 <= f < math.inf):
                raise InputError(f"{name} must be a number >= 1 (or none), got {f!r}")


@dataclass
class Result:
    """Every swarm's estimate, the run's history and costs, and each reference's fit (mm·s·N).

    Swarm s identifies reference ``row[s]``; with one reference the swarms are its repeats.
    """

    parameters: params_lib.ParameterSet
    estimates: np.ndarray  # (n, S) best position of each swarm
    fitness: np.ndarray  # (n,)
    iterations: np.ndarray  # (n,) iterations until the swarm stopped
    stop_reason: list  # (n,) "fit_target", "stall" or "max_iterations"
    target: np.ndarray  # (n,) the fit target each swarm had
    row: np.ndarray  # (n,) the reference each swarm identified
    history_fitness: np.ndarray  # (I, n) best fitness after each iteration
    history: np.ndarray  # (I, n, S) best position after each iteration
    noise_floor: np.ndarray  # (rows,) expected fitness at the truth given each recording's noise
    force_only: bool
    rollout_steps: int
    wall_s: float
    compile_s: float
    warnings: list
    diagnostics_s: float = 0.0  # the fit and intervals after the swarm (not in wall_s)
    compile_ahead_s: float = 0.0  # the step's compile overlapping the recording (identify_recording; not in wall_s)
    uncertainty: list = None  # per row: {"std", "ci95", "correlation", "condition_number", "noise_std"}
    fits: list = None  # per row: {"force_r2", ...} and the fitted signals on the recording's samples
    references: list = None  # the recordings, one per row
    layout: joint_lib.Layout = None  # a joint fit's: which parameters each recording has its own
    restarts: np.ndarray = None  # (n,) how often each swarm was started afresh
    recording_files: list = None  # each recording's file, where it came from one (the CLI's)
    information: dict = None  # a joint fit's n_free, n_samples, AIC and BIC over every recording
    unsupported: list = field(default_factory=list)  # why the data cannot support the estimate (the summary says)
    context: dict = None  # what result.json records of the run: config, device, engine, scene, reference

    @property
    def names(self) -> tuple:
        return self.parameters.free

    def _column(self, array, name) -> np.ndarray:
        """A parameter's slice of ``array`` (…, S), or its fixed value where it was not identified."""
        if name in self.names:
            return array[..., self.names.index(name)].astype(float)
        return np.full(array.shape[:-1], self.parameters.value(name))

    def values(self, name) -> np.ndarray:
        """(n,) each swarm's value of a parameter (its fixed value if it was not identified)."""
        return self._column(self.estimates, name)

    @property
    def k_N_per_mm(self):
        return self.values("k_N_per_mm")

    @property
    def c_Ns_per_mm(self):
        return self.values("c_Ns_per_mm")

    @property
    def k_mean(self):
        return float(np.mean(self.k_N_per_mm))

    @property
    def c_mean(self):
        return float(np.mean(self.c_Ns_per_mm))

    @property
    def converged(self) -> np.ndarray:
        return np.array([r == "fit_target" for r in self.stop_reason])

    @property
    def history_k(self):
        return self._column(self.history, "k_N_per_mm")

    @property
    def history_c(self):
        return self._column(self.history, "c_Ns_per_mm")

    def row_best(self, row=0) -> np.ndarray:
        """(S,) the estimate of a reference's best swarm (lowest fitness): robust to a repeat stuck elsewhere."""
        return self.estimates[_best(self, row)]

    def agreement(self, row=0) -> dict:
        """How many of a reference's swarms found the best's fitness, within :data:`AGREE` of it."""
        f = self.fitness[self.row == row]
        best = float(np.min(f))
        agreed = int(np.sum(f <= best + AGREE * abs(best)))
        return {"swarms": len(f), "agreed": agreed, "fitness_tolerance": AGREE}

    def stop_counts(self) -> dict:
        return {r: self.stop_reason.count(r) for r in pso_lib.STOP_REASONS[1:] if r in self.stop_reason}

    def __repr__(self):
        est = ", ".join(f"{n}={v:.4g}" for n, v in zip(self.names, self.estimates.mean(axis=0)))
        return f"identification.Result({len(self.fitness)} swarms: {est}; stops {self.stop_counts()})"

    def to_dict(self, truth: dict = None) -> dict:
        """The result as ``result.json`` holds it (mm·s·N keys); ``truth`` adds errors against a twin's truth."""
        names = self.parameters.free
        out = {}
        for name in ("k_N_per_mm", "c_Ns_per_mm"):
            v = self.values(name)
            out[name] = float(np.mean(v))
            out[name.replace("_N", "_std_N")] = float(np.std(v))
        rows = int(self.row.max()) + 1
        if rows == 1:
            table = identifiability(self, 0)
            for i, name in enumerate(names):
                table[name]["repeat_std"] = float(np.std(self.estimates[:, i]))
            own = self.layout.own if self.layout else ()  # a joint fit's are in its recordings
            out["parameters"] = {n: e for n, e in table.items() if n == params_lib.base_name(n) and n not in own}
            if self.fits and not self.layout:
                out["fit"] = _fit_entries(self.fits[0])
            if self.layout:
                out["fit"], out["recordings"] = dict(self.information or {}), self._recordings(table)
            if self.uncertainty:
                unc = self.uncertainty[0]
                out.update(condition_number=unc["condition_number"], noise_std=recorded_noise(self.references[0]))
            out["agreement"] = self.agreement(0)
        out.update(
            fitness_mean=float(np.mean(self.fitness)),
            restarts=[int(k) for k in self.restarts] if self.restarts is not None else None,
            converged_fraction=float(np.mean(self.converged)),
            stop_reasons=self.stop_counts(),
            noise_floor=self.noise_floor[0] if rows == 1 else self.noise_floor,
            fitness_over_noise_floor=float(np.min(self.fitness) / self.noise_floor[0])
            if rows == 1 and self.noise_floor[0] > 0 else None,
            repeats=[{**{n: float(v) for n, v in zip(names, x)}, "fitness": float(f), "iterations": int(i),
                      "converged": r == "fit_target", "stop_reason": r, "fit_target": float(t), "reference": int(w)}
                     for x, f, i, r, t, w in zip(self.estimates, self.fitness, self.iterations, self.stop_reason,
                                                 self.target, self.row)],
            force_only=self.force_only, unsupported=self.unsupported, warnings=self.warnings, wall_s=self.wall_s,
            compile_s=self.compile_s,
            diagnostics_s=self.diagnostics_s, compile_ahead_s=self.compile_ahead_s,
            rollout_steps=self.rollout_steps,
            rollout_steps_per_s=self.rollout_steps / max(self.wall_s - self.compile_s, 1e-9),
            parameter_set=self.parameters,
        )
        if truth:
            errors = {n: 100 * (float(np.mean(self.values(n))) / truth[n] - 1) for n in names
                      if truth.get(n) not in (None, 0)}
            out["errors_percent"] = errors
            for name in ("k_N_per_mm", "c_Ns_per_mm"):
                if name in errors:
                    out[name.split("_")[0] + "_error_percent"] = errors[name]
        return out

    def names_of_recordings(self) -> list:
        """A name per recording: its file's stem, else its number from 1."""
        if self.recording_files:
            return [Path(f).stem for f in self.recording_files]
        return [str(r + 1) for r in range(len(self.references))]

    def _recordings(self, table) -> list:
        """A joint fit's per-recording entries: name, own parameters (value, interval) and fit."""
        files = self.recording_files or [None] * len(self.fits)
        return [{"recording": name, "file": file, "parameters": {n: table[params_lib.recording_name(n, r)] for n in self.layout.own},
                 "fit": _fit_entries(fit)}
                for r, (name, file, fit) in enumerate(zip(self.names_of_recordings(), files, self.fits))]

    def fit_csv(self, row: int = 0) -> str:
        """The best swarm's fitted signals beside the recorded ones, on the recording's samples; a joint fit's
        every recording, each row led by its name (column ``recording``)."""
        rows = range(len(self.references)) if self.layout else [row]
        lines = []
        for r in rows:
            ref, fit = self.references[r], self.fits[r]
            columns = {"t_s": ref.t_s, "x_mm": ref.x_mm, "force_N": ref.force_N, "force_fit_N": fit["force_fit_N"]}
            if ref.has_deformation:
                columns.update(deformation_mm=ref.deformation_mm, deformation_fit_mm=fit["deformation_fit_mm"])
            lead = [self.names_of_recordings()[r]] if self.layout else []
            lines = lines or [",".join((["recording"] if self.layout else []) + list(columns))]
            lines += [",".join(lead + [f"{v:.9g}" for v in values]) for values in zip(*columns.values())]
        return "\n".join(lines) + "\n"

    def save(self, out_dir, context: dict = None, truth: dict = None):
        """The result directory (:func:`axial_jax.output.results.save_identification`): result.json with the
        run's own ``context`` (configuration, device, engine, scene, reference) and ``context`` (the command
        line adds ``command``), history.npz, fit.csv and the figures."""
        from axial_jax.output import results

        results.save_identification(self, out_dir, {**(self.context or {}), **(context or {})}, truth)

    def summary(self) -> str:
        """One line: the estimates with their intervals, how the swarms stopped, the time."""
        table = identifiability(self, 0)
        parts = []
        for name in self.names:
            e = table[name]
            digits = _digits(*e["ci95"]) if e.get("ci95") else 4
            ci = f" [{e['ci95'][0]:.{digits}g}, {e['ci95'][1]:.{digits}g}]" if e.get("ci95") else ""
            parts.append(f"{name} = {e['value']:.{digits}g}{ci}")
        stops = ", ".join(f"{k} {v}" for k, v in self.stop_counts().items())
        agree = self.agreement(0)
        restarts = int(self.restarts.sum()) if self.restarts is not None else 0
        swarms = (f"{len(self.fitness)} swarm(s): {stops}" + (f", {restarts} restart(s)" if restarts else "")
                  + (f"; {agree['agreed']} of {agree['swarms']} agree with the best (J within "
                     f"{100 * AGREE:.0f} %)" if agree["swarms"] > 1 else ""))
        fits = ""
        if self.layout and self.fits:
            fits = "; force R² " + ", ".join(f"{n} {f['force_r2']:.4f}" for n, f in
                                              zip(self.names_of_recordings(), self.fits))
        trust = f" (not supported: {'; '.join(self.unsupported)})" if self.unsupported else ""
        return f"{'; '.join(parts)} (95 % intervals){trust}{fits}; {swarms}; {self.wall_s:.1f} s"


def _fit_entries(fit: dict) -> dict:
    """A fit's numbers for result.json (its R², RMS, information criteria), not its fitted signals."""
    return {k: v for k, v in fit.items() if not k.endswith(("fit_N", "fit_mm"))}


def _digits(lo, hi, least=4, most=8) -> int:
    """Significant digits that tell an interval's ends apart (at least ``least``, at most ``most``)."""
    digits = least
    while digits < most and f"{lo:.{digits}g}" == f"{hi:.{digits}g}":
        digits += 1
    return digits


def noise_floor(reference: Reference, objective: Objective, signals: Signals) -> float:
    """The expected fitness at the truth: what the recording's own sensor noise alone contributes.

    Each channel's per-sample noise σ is the recording's own (:func:`axial_jax.data.events.noise_std`);
    a step averaging n samples then
    deviates by σ/√n, with E|·| = σ·√(2/π)/√n (ITAE, IAE) or E(·)² = σ²/n (ISE). ``signals``
    is the recording on the simulation grid (:meth:`Reference.signals`), whose step weights are
    n × the sample interval.
    """
    n = np.rint(signals.weight / reference.sample_interval_s)
    has = n > 0
    floor = np.zeros_like(n)
    channels = ((objective.use_force, "force_N", objective.force_scale_N),
                (objective.use_deformation and reference.has_deformation, "deformation_mm",
                 objective.deformation_scale_mm))
    for on, channel, scale in channels:
        if not on:
            continue
        sigma = events.noise_std(reference, channel) / scale
        if objective.kind == "ise":
            floor[has] += sigma**2 / n[has]
        else:
            floor[has] += sigma * math.sqrt(2 / math.pi) / np.sqrt(n[has])
    time_weight = signals.t if objective.kind == "itae" else 1.0
    return float(np.sum(time_weight * floor * signals.weight))


def recorded_noise(reference: Reference) -> dict:
    """The recording's own per-sample noise of each channel it has (``noise_std`` in result.json)."""
    channels = ("force_N", "deformation_mm") if reference.has_deformation else ("force_N",)
    return {channel: events.noise_std(reference, channel) for channel in channels}


def check_reference(reference: Reference, scene: Scene, pset: params_lib.ParameterSet = None):
    """The contact point must lie within the recording, and the recorded motion, placed in the
    scene by it, must stay within the feed's limit switch (prescribed runs may start behind it)."""
    lo, hi = scene.feed_range_mm
    x = reference.x_mm
    contact = [scene.gap_mm]
    if pset is not None:
        contact = [pset.value("contact_mm")]
        if "contact_mm" in pset.free:
            i = pset.free.index("contact_mm")
            contact = [pset.lower[i], pset.upper[i]]
    if x.max() + scene.gap_mm - min(contact) > hi + 1e-6 or (pset is None and x.min() < lo - 1e-6):
        raise InputError(
            f"reference x_mm spans [{x.min():.3f}, {x.max():.3f}] mm, which puts the needle outside the feed's "
            f"limit switch range [{lo:.3f}, {hi:.3f}] mm"
        )
    for c in contact if pset is not None else ():
        if not x.min() <= c <= x.max():
            raise InputError(f"contact_mm {c:g} lies outside the recording's x_mm [{x.min():.3f}, "
                             f"{x.max():.3f}] mm: the tip must meet the surface during the recording")


@dataclass(frozen=True)
class RowFitness:
    """Candidates of ``rows`` references ((rows·k, S), reference r's block r), per-row scan inputs."""

    one: rollout.CandidateFitness
    rows: int

    def __call__(self, candidates, xs, base, box):
        per = candidates.reshape(self.rows, -1, candidates.shape[-1])
        return jax.vmap(self.one, in_axes=(0, 0, None, None))(per, xs, base, box).reshape(-1)


_COMPILED = {}


def _compiled_step(fitness_fn, pso_config, states, args):
    """The compiled swarm step for these shapes, and its compile time (0 when cached)."""
    key = (fitness_fn, pso_config, jax.tree_util.tree_structure(states), states.x.shape,
           tuple(a.shape for a in jax.tree_util.tree_leaves(args)))
    if key in _COMPILED:
        return _COMPILED[key], 0.0
    start = time.perf_counter()
    step = jax.jit(pso_lib.make_step(fitness_fn, pso_config))
    _COMPILED[key] = step.lower(states, *args).compile()
    return _COMPILED[key], time.perf_counter() - start


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _start(seed, n, dims, pso_config, target):
    """``n`` fresh swarms over the unit cube of ``dims`` parameters (keys split from ``seed``), each with
    its fit target (n,): one program, where eager ops would each compile one."""
    zeros, ones = jnp.zeros(dims, jnp.float32), jnp.ones(dims, jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    states = jax.vmap(lambda key: pso_lib.init(key, zeros, ones, pso_config))(keys)
    return states._replace(extra=states.extra._replace(target=target.astype(states.extra.target.dtype)))


_done = jax.jit(lambda states, config: jax.vmap(lambda s: pso_lib.done(s, config))(states), static_argnums=1)
_stop_reason = jax.jit(lambda states, config: jax.vmap(lambda s: pso_lib.stop_reason(s, config))(states),
                       static_argnums=1)


def _traceable_step(engine, objective, pset, pso_config, rows, signals, states, base, lay=None, search=None):
    """The compiled swarm step over a traceable engine's batch, ``states -> states``, and its compile time;
    ``lay``: a joint fit's layout (the swarms search ``search``, the joint vector)."""
    xs = engine.inputs(signals)
    box = joint_lib.row_boxes(search, lay, xs[0].dtype) if lay else pset.box(xs[0].dtype)
    one = rollout.CandidateFitness(engine, objective, pset.free, pset.gap_mm)
    fitness_fn = joint_lib.JointFitness(one, lay) if lay else one if rows == 1 else RowFitness(one, rows)
    compiled, compile_s = _compiled_step(fitness_fn, pso_config, states, (xs, base, box))
    return (lambda s: compiled(s, xs, base, box)), compile_s


def _objective(objective: Objective, force_only: bool) -> Objective:
    """The objective of an identification: without the deformation term where the recording has none."""
    if force_only:
        if not objective.use_force:
            raise InputError("the objective uses only the deformation, but the reference has none")
        objective = replace(objective, use_deformation=False)
    return objective


def compile_ahead(scene: Scene, scene_config: Config, config: IdentifyConfig, engine, steps: int, rows: int = 1,
                  force_only: bool = False) -> float:
    """Compile the swarm step (and stop test) of an identification of ``rows`` recordings ``steps``
    simulation steps long before they exist (e.g. while the twin records one,
    :func:`identify_recording`); :func:`identify` of such recordings with this engine then reuses it.
    Returns the compile time (0: compiled already, or an engine without a traceable batch). A wrong
    guess costs only time: identify compiles its own."""
    pset = params_lib.choose(scene_config, scene.gap_mm, config.fit, dict(config.bounds.items()))
    n = rows * config.repeats
    states = _start(config.seed, n, pset.size, config.pso, np.zeros(n, np.float32))
    for program in (_done, _stop_reason):  # the loop's stop test and its decoding: ahead too
        program(states, config.pso)
    if not isinstance(engine, rollout.TraceableEngine):
        return 0.0
    t = np.arange(steps) * scene.dt
    zeros = np.zeros((rows, steps) if rows > 1 else steps)
    signals = Signals(t, zeros, zeros, zeros, zeros, zeros)
    _, compile_s = _traceable_step(engine, _objective(config.objective, force_only), pset, config.pso, rows, signals,
                                   states, params_lib.base_params(scene_config, scene.gap_mm))
    return compile_s


def identify_recording(record, steps: int, scene: Scene, scene_config: Config, config: IdentifyConfig,
                       engine=None, progress=True) -> Result:
    """:func:`identify` of the reference ``record()`` returns, with the swarm's compile
    (:func:`compile_ahead`, another thread) overlapping the recording: for a twin reference still to be
    simulated, whose length of ``steps`` simulation steps is known before. The result's
    ``compile_ahead_s`` is the overlapped compile; its ``references`` hold the recording."""
    engine = engine or choice.engine("auto", scene, scene_config.drive)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        ahead = pool.submit(compile_ahead, scene, scene_config, config, engine, steps)
        reference = record()
        ahead_s = ahead.result()
    result = identify(reference, scene, scene_config, config, engine=engine, progress=progress)
    result.compile_ahead_s = ahead_s
    return result


def _detected(refs, scene_config: Config, config: IdentifyConfig, say: bool):
    """The scene and identification configurations the recordings start from (``config.detect``), and what was
    found in them for the result; the layers found are said on stderr when ``say``."""
    held = config.held + (("contact_mm",) if scene_config.rig.contact_mm is not None else ())
    setup = detected.from_recordings(refs, scene_config, config.fit, dict(config.bounds.items()), held, config.layers)
    config = replace(config, fit=setup.fit, bounds=Bounds(**setup.bounds))
    found = {"contact_detected_mm": list(setup.contacts_mm) if setup.contacts_mm else setup.contact_mm}
    if setup.contact_boxes:
        found["contact_boxes"] = setup.contact_boxes  # each recording's own, for a joint fit's copies
    if config.layers is not None:
        found["layers_detected"] = [r.to_dict() for r in setup.layers]
        if say:
            drops = ", ".join(f"{r.depth_mm:.2f} mm ({r.force_N:.3g} N, drop {r.drop_N:.3g} N)" for r in setup.layers)
            print(f"axial-jax: contact at x = {setup.contact_mm:.2f} mm; {len(setup.layers)} layer(s) found below "
                  f"the surface: {drops or 'none'}", file=sys.stderr)
    return setup.config, config, found


def stack_signals(signals: list) -> Signals:
    """Per-row signals on one grid: shorter rows hold their last sample, with zero objective weight."""
    n = max(len(s.t) for s in signals)
    dt = signals[0].t[1] - signals[0].t[0]
    pad = lambda a, fill=None: np.pad(a, (0, n - len(a)), mode="edge" if fill is None else "constant")
    return Signals(np.arange(n) * dt, np.stack([pad(s.x) for s in signals]),
                   np.stack([pad(s.theta) for s in signals]), np.stack([pad(s.force) for s in signals]),
                   np.stack([pad(s.deformation) for s in signals]), np.stack([pad(s.weight, 0.0) for s in signals]))


def _host_step(engine, objective, pset, config, base, signals_rows):
    """ask -> engine.fitness on the host -> tell: for engines without a traceable batch (native)."""
    ask = jax.jit(jax.vmap(lambda s: pso_lib.ask(s, config)))
    tell = jax.jit(jax.vmap(lambda s, c, f: pso_lib.tell(s, c, f, config)))
    box = pset.box(jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)
    per_row = config.n_particles

    def step(states):
        candidates, states = ask(states)
        runs = candidates.shape[0]
        flat = np.asarray(candidates).reshape(len(signals_rows), -1, pset.size)
        f = [engine.fitness(params_lib.apply(pset.free, pset.gap_mm, base, box.to_physical(jnp.asarray(c))),
                            sig, objective) for c, sig in zip(flat, signals_rows)]
        return tell(states, candidates, jnp.asarray(np.concatenate(f).reshape(runs, per_row), states.f.dtype))

    return step


def identify(references, scene: Scene, scene_config: Config, config: IdentifyConfig,
             engine=None, progress=True) -> Result:
    """Identify ``config.fit`` from one reference (or a list, one row each), ``config.repeats`` swarms each.

    ``engine``: the rollouts of the swarm and the diagnostics; None for :func:`axial_jax.engines.choice.engine` ``"auto"``
    (the exact reduced engine where the scene admits it, MJX otherwise).
    """
    refs = [references] if isinstance(references, Reference) else list(references)
    if not refs:
        raise InputError("identify needs at least one reference")
    found = {}
    if config.detect:
        scene_config, config, found = _detected(refs, scene_config, config, progress)
    pset = params_lib.choose(scene_config, scene.gap_mm, config.fit, dict(config.bounds.items()))
    for ref in refs:
        check_reference(ref, scene, pset)
    force_only = not refs[0].has_deformation
    if any(r.has_deformation != refs[0].has_deformation for r in refs):
        raise InputError("the references of one identification must all have, or all lack, a deformation channel")
    objective, notes = _objective(config.objective, force_only), [FORCE_ONLY_NOTE] if force_only else []
    unsupported = []
    if config.pso.n_particles <= pset.size:
        unsupported.append(f"{config.pso.n_particles} particle(s) for {pset.size} free parameters")
        notes.append(f"a swarm of {config.pso.n_particles} particle(s) cannot span {pset.size} free parameters (it "
                     f"needs at least {pset.size + 1}): its estimate is where its particles happened to go; give "
                     f"--particles {max(10 * pset.size, 20)} or more")
    engine = engine or choice.engine("auto", scene, scene_config.drive)
    dt = scene.dt
    rows, repeats = len(refs), config.repeats
    lay = joint_lib.layout(pset, config.per_recording, rows) if config.joint and rows > 1 else None
    if lay and not isinstance(engine, rollout.TraceableEngine):
        raise InputError(f"a joint fit of several recordings needs a traceable engine (mjx or reduced), "
                         f"not {engine.name}")
    own = {params_lib.recording_name("contact_mm", r): box for r, box in enumerate(found.pop("contact_boxes", ()))}
    search = joint_lib.joint_set(pset, lay, own if lay and "contact_mm" in lay.own else None) if lay else pset
    signals_rows = [r.signals(dt) for r in refs]
    signals = signals_rows[0] if rows == 1 else stack_signals(signals_rows)
    base = params_lib.base_params(scene_config, scene.gap_mm)
    floors = np.array([noise_floor(r, objective, s) for r, s in zip(refs, signals_rows)])
    runs = np.array([floors.sum()]) if lay else floors  # a joint fit's fitness is the sum of its recordings'
    target = np.full(len(runs), config.pso.fit_target)
    if config.noise_floor_factor is not None:
        target = np.maximum(target, config.noise_floor_factor * runs)
    n = len(runs) * repeats
    states = _start(config.seed, n, search.size, config.pso, np.repeat(target, repeats).astype(np.float32))

    bar = progress_lib.Progress("identify", config.pso.max_iterations, "iteration", enabled=progress)
    bar.phase(f"preparing the step of {n} swarm(s) × {config.pso.n_particles} particles"
              + (f" × {rows} recordings" if lay else ""))
    start = time.perf_counter()
    if isinstance(engine, rollout.TraceableEngine):
        step, compile_s = _traceable_step(engine, objective, pset, config.pso, rows, signals, states, base, lay,
                                          search)
        note = f"compiled in {compile_s:.1f} s" if compile_s else "compiled before"
    else:
        step, compile_s, note = _host_step(engine, objective, pset, config.pso, base, signals_rows), 0.0, ""
    bar.running(note)
    search_run = _Search(config, np.repeat(runs, repeats), search.size)
    while not np.asarray(_done(states, config.pso)).all():
        states = search_run.restart(step(states))
        bar.update(1, f"best J {float(search_run.history[-1][0].min()):.4g}")
    reasons = np.asarray(_stop_reason(states, config.pso))
    stop = [pso_lib.STOP_REASONS[int(r)] for r in reasons]
    bar.close(f"stopped at {len(search_run.history)}/{config.pso.max_iterations}: "
              + ", ".join(f"{stop.count(r)} {r}" for r in pso_lib.STOP_REASONS[1:] if r in stop)
              + (f"; {int(search_run.restarts.sum())} restart(s)" if search_run.restarts.any() else ""))

    history = search_run.history
    best_f = np.stack([h[0] for h in history]).astype(float)
    best_x = search.box(float, xp=np).to_physical(np.stack([h[1] for h in history]).astype(float), xp=np)
    capped = sum(1 for r, k in zip(stop, search_run.restarts) if r == "max_iterations" and not k)
    if capped:
        notes.append(f"{capped} of {n} swarm(s) ran to the iteration cap ({config.pso.max_iterations}) without "
                     f"reaching the fit target or stalling: raise --iterations or check the model")
    described = [{"samples": len(r.t_s), "columns": list(r.columns)} for r in refs]
    result = Result(
        parameters=search,
        estimates=best_x[-1],
        fitness=best_f[-1],
        iterations=np.asarray(states.iterations),
        stop_reason=stop,
        target=np.repeat(target, repeats),
        row=np.repeat(np.arange(len(runs)), repeats),
        history_fitness=best_f,
        history=best_x,
        noise_floor=runs,
        force_only=force_only,
        rollout_steps=int(sum(len(s.t) for s in signals_rows) * repeats * config.pso.n_particles * len(history)),
        wall_s=time.perf_counter() - start,
        compile_s=compile_s,
        warnings=notes,
        references=refs,
        layout=lay,
        restarts=search_run.restarts,
        unsupported=unsupported,
        context={"config": config, "device": sharding.device_name(), "engine": engine.name,
                 "scene": {"path": str(scene.path), "config": scene_config},
                 "reference": described[0] if len(described) == 1 else described, **found},
    )
    if isinstance(engine, rollout.TraceableEngine) and config.diagnostics:
        started = time.perf_counter()
        with progress_lib.Progress("intervals", 2, "stage", enabled=progress) as stage:
            stage.phase("compiling the fit and the Gauss–Newton intervals at the best estimate")
            _diagnose(result, engine, pset, base, objective, stage)
            stage.close("done")
        notes.extend(identifiability_notes(result))
        missed = misfit_notes(result, objective)
        notes.extend(missed)
        if missed:
            unsupported.append("the fitted twin misses the recording beyond its noise")
        notes.extend(early_stop_notes(result))
        result.diagnostics_s = time.perf_counter() - started
    for note in notes:
        warnings.warn(note, stacklevel=2)
    return result


def _diagnose(result: Result, engine, pset, base, objective, stage):
    """Each recording's fit, its information criteria, and the Gauss–Newton intervals at the best estimate
    (a joint fit's over every recording at once)."""
    refs, lay = result.references, result.layout
    if lay:
        theta = result.row_best(0)
        per = lay.split(theta)
        result.fits = [fit_quality(engine, ref, pset, base, objective, per[r]) for r, ref in enumerate(refs)]
        result.information = information(refs, result.fits, objective, result.parameters.size)
        stage.update(1, "fit done")
        result.uncertainty = [joint_lib.intervals(engine, refs, pset, lay, base, objective, theta)]
    else:
        result.fits = [fit_quality(engine, ref, pset, base, objective, result.row_best(r))
                       for r, ref in enumerate(refs)]
        for ref, fit in zip(refs, result.fits):
            fit.update(information([ref], [fit], objective, pset.size))
        stage.update(1, "fit done")
        result.uncertainty = [uncertainty.at(engine, ref, pset, base, objective, result.row_best(r))
                              for r, ref in enumerate(refs)]
    stage.update(1)


class _Search:
    """The host side of the swarm loop: each iteration's best (a restarted swarm's best so far kept) and the
    restarts of swarms that stalled far above their noise floor (``config.restart_factor``)."""

    def __init__(self, config: IdentifyConfig, floors, dims):
        self.config, self.floors = config, np.asarray(floors, float)
        self.kept_f = np.full(len(self.floors), np.inf)
        self.kept_x = np.zeros((len(self.floors), dims))
        self.restarts = np.zeros(len(self.floors), int)
        self.history = []

    def restart(self, states):
        """Record ``states``' bests, then start afresh the swarms the restart rule picks."""
        f, x = np.asarray(states.gbest_f, float), np.asarray(states.gbest_x, float)
        better = self.kept_f < f
        self.history.append((np.where(better, self.kept_f, f), np.where(better[:, None], self.kept_x, x)))
        pso, factor = self.config.pso, self.config.restart_factor
        if factor is None or not pso.stall_iterations:
            return states
        left = pso.max_iterations - np.asarray(states.iteration)
        pick = np.asarray(states.extra.stalled) & (f > factor * self.floors) & (left >= pso.stall_iterations)
        if not pick.any():
            return states
        self.kept_f, self.kept_x = self.history[-1][0].copy(), self.history[-1][1].copy()
        self.restarts += pick
        return _reseed(states, jnp.asarray(pick), self.config.seed, int(self.restarts.sum()), pso)


@functools.partial(jax.jit, static_argnums=4)
def _reseed(states, pick, seed, count, pso_config):
    """``states`` with the swarms ``pick`` (n,) fresh over the unit cube (keys from ``seed`` and the restart
    ``count``), each keeping its tell counter and fit target: one shape, so the step is not recompiled."""
    n, dims = states.x.shape[0], states.x.shape[-1]
    keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(seed), count), n)
    zeros, ones = jnp.zeros(dims, states.x.dtype), jnp.ones(dims, states.x.dtype)
    fresh = jax.vmap(lambda key: pso_lib.init(key, zeros, ones, pso_config))(keys)
    fresh = fresh._replace(iteration=states.iteration, iterations=states.iteration,
                           extra=fresh.extra._replace(target=states.extra.target))
    return jax.tree.map(lambda a, b: jnp.where(pick.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), fresh, states)


def _best(result: Result, row: int) -> int:
    """The swarm of a reference with the lowest fitness."""
    idx = np.flatnonzero(result.row == row)
    return int(idx[np.argmin(result.fitness[idx])])


def _r2(recorded, fitted):
    total = float(np.sum(np.square(recorded - recorded.mean())))
    return 1.0 - float(np.sum(np.square(recorded - fitted))) / total if total > 0 else float("nan")


@functools.lru_cache(maxsize=32)
def _recorded(engine, objective):
    """The jitted recorded rollout of a batch (one compile per engine and objective, reused across rows), compiled
    quickly: it runs once per estimate."""
    return jax.jit(lambda p, xs: engine.batch(p, xs, objective, prescribed=True, record=True),
                   compiler_options=rollout.quick_compile_options())


def fit_quality(engine, reference: Reference, pset, base, objective, theta) -> dict:
    """How well the fitted twin reproduces a recording: R² and RMS per channel, and the fitted
    signals on the recording's own samples (``force_fit_N``, ``deformation_fit_mm``)."""
    signals = reference.signals(engine.scene.dt)
    xs = engine.inputs(signals)
    params = params_lib.apply(pset.free, pset.gap_mm, base, jnp.asarray(theta, xs[0].dtype)[None])
    _, out = _recorded(engine, objective)(params, xs)
    force = reference.resample(np.asarray(out[1][0], float), engine.scene.dt)
    fit = {"force_r2": _r2(reference.force_N, force),
           "force_rms_N": float(np.sqrt(np.mean(np.square(reference.force_N - force)))),
           "force_fit_N": force}
    if reference.has_deformation:
        deformation = reference.resample(units.m_to_mm(np.asarray(out[2][0], float)), engine.scene.dt)
        fit.update(deformation_r2=_r2(reference.deformation_mm, deformation),
                   deformation_rms_mm=float(np.sqrt(np.mean(np.square(reference.deformation_mm - deformation)))),
                   deformation_fit_mm=deformation)
    return fit


def information(references, fits, objective: Objective, n_free: int) -> dict:
    """Akaike's and Schwarz's criteria of a fit to ``references`` (their ``fits``) with ``n_free`` parameters.

    Each channel the objective uses is Gaussian with the recording's own noise σ
    (:func:`axial_jax.data.events.noise_std`): ``−2 ln L = Σ [ln(2πσ²) + e²/σ²]`` over the n
    samples used, AIC = 2p − 2 ln L, BIC = p ln n − 2 ln L (lower is better; None when a σ is 0).
    """
    n, minus_two_log_l = 0, 0.0
    for ref, fit in zip(references, fits):
        channels = [("force_N", fit["force_fit_N"])] if objective.use_force else []
        if objective.use_deformation and ref.has_deformation:
            channels.append(("deformation_mm", fit["deformation_fit_mm"]))
        for channel, fitted in channels:
            recorded, sigma = getattr(ref, channel), events.noise_std(ref, channel)
            n += len(recorded)
            minus_two_log_l += (len(recorded) * math.log(2 * math.pi * sigma**2)
                                + float(np.sum(np.square(recorded - fitted))) / sigma**2) if sigma > 0 else math.nan
    ok = math.isfinite(minus_two_log_l)
    return {"n_free": int(n_free), "n_samples": n,
            "aic": 2 * n_free + minus_two_log_l if ok else None,
            "bic": n_free * math.log(n) + minus_two_log_l if ok else None}


def identifiability(result: Result, row: int = 0) -> dict:
    """Per parameter: its value (the best swarm's estimate, for a free one), std, 95 % interval (widened to
    cover ``to_minimum``, the Gauss–Newton step to the least-squares minimum), and whether the recording
    determines it (and why not: a wide interval, a correlation, or a share of an ill-conditioned
    combination)."""
    pset, unc = result.parameters, (result.uncertainty or [None] * (row + 1))[row]
    estimate = result.row_best(row)
    out = {}
    for i, name in enumerate(pset.free):
        entry = {"value": float(estimate[i]), "free": True}
        if unc is None:
            out[name] = dict(entry, std=None, ci95=None, identifiable=None)
            continue
        std, (lo, hi) = float(unc["std"][i]), unc["ci95"][i]
        if not math.isfinite(std):
            out[name] = dict(entry, std=None, ci95=None, identifiable=False,
                             why="the recording does not depend on it (zero sensitivity)")
            continue
        half = (hi - lo) / 2
        if params_lib.base_name(name) in params_lib.OFFSETS:
            ok, width = half <= IDENTIFIABLE_BOX * (pset.upper[i] - pset.lower[i]), \
                f"±{half:.3g} ({100 * half / (pset.upper[i] - pset.lower[i]):.0f} % of its box)"
        else:
            ratio = hi / lo if lo > 0 else math.inf
            ok = half <= IDENTIFIABLE_RELATIVE * abs(estimate[i])
            width = (f"±{100 * half / max(abs(estimate[i]), 1e-300):.1f} % of its value" if ratio <= 10 else
                     f"spanning a factor {ratio:.3g}")
        why = []
        if not ok:
            why.append(f"95 % interval {width}")
        corr = unc["correlation"]
        for j, other in enumerate(pset.free):
            if j != i and abs(corr[i][j]) > CORRELATED:
                why.append(f"correlated {corr[i][j]:+.3f} with {other}")
        weak = unc.get("weak", ())
        if name in weak:
            ok = False
            others = ", ".join(n for n in weak if n != name)
            why.append(f"condition number {unc['condition_number']:.3g}: the data fix only "
                       + (f"its combination with {others}" if others else "it relative to the others, poorly"))
        entry.update(std=std, ci95=[float(lo), float(hi)], identifiable=bool(ok))
        if "to_minimum" in unc and math.isfinite(unc["to_minimum"][i]):
            entry["to_minimum"] = float(unc["to_minimum"][i])
        if why:
            entry["why"] = "; ".join(why)
        out[name] = entry
    for name, value in pset.values:
        if name not in out:
            out[name] = {"value": value, "free": False, "std": None, "ci95": None, "identifiable": None}
    return out


CHANNELS = (("force", "force_N", "force_rms_N", "N"), ("deformation", "deformation_mm", "deformation_rms_mm", "mm"))
"""(channel, recording column, fit RMS key, unit) of the signals a fit can use."""


def misfit_notes(result: Result, objective: Objective = None) -> list:
    """One line when the fitted twin misses a recording, on a channel the fit used (``objective``; None: every
    recorded one), by more than its noise explains."""
    used = {"force": objective is None or objective.use_force,
            "deformation": objective is None or objective.use_deformation}
    missed = []
    for ref, fit in zip(result.references, result.fits):
        misses = []
        for channel, column, key, unit in CHANNELS:
            if not used[channel] or fit.get(key) is None:
                continue
            recorded = getattr(ref, column)
            sigma, rms = events.noise_std(ref, column), fit[key]
            if rms > MISFIT * sigma and rms > 0.01 * float(np.ptp(recorded)):
                misses.append(f"its {channel} misses by {rms:.3g} {unit} RMS where the sensor noise is "
                              f"{sigma:.3g} {unit}")
        if misses:
            missed.append(misses)
    if not missed:
        return []
    free = {params_lib.base_name(n) for n in result.names}
    untried = [n for n in REMEDIES if n not in free]
    layers = [n for n, _ in result.parameters.values if n.startswith("layer")]
    if not layers:
        untried.append("internal layers (--layers auto, or [[tissue.layers]])")
    elif not set(layers) & free:
        untried.append("layerI_depth_mm, layerI_force_N, layerI_stiffness_N_per_mm")
    remedy = f"free more parameters ({', '.join(untried)}) or check the model" if untried else "check the model"
    return [f"the twin does not explain {len(missed)} of {len(result.fits)} recording(s): {'; '.join(missed[0])}; "
            f"{remedy}"]


def identifiability_notes(result: Result) -> list:
    """One line per undetermined parameter of the first reference."""
    table = identifiability(result, 0)
    return [f"{name} is not determined by this recording: {entry['why']}" for name, entry in table.items()
            if entry.get("identifiable") is False]


def early_stop_notes(result: Result) -> list:
    """A line when the first reference's best swarm stopped at its fit target, above the fitness minimum:
    its intervals are widened to cover the estimate's distance from the minimum."""
    best = _best(result, 0)
    if result.stop_reason[best] != "fit_target":
        return []
    j, target = result.fitness[best], result.target[best]
    return [f"the best swarm stopped at its fit target (J = {j:.3g} <= {target:.3g}) before the fitness minimum: "
            "its 95 % intervals are widened to cover the Gauss–Newton step to the minimum ('to_minimum'); "
            "--polish goes on to the minimum"]


def polish_after_swarm(swarm: Result, *, engine, reference, scene_config, objective: Objective,
                       polish_config: polish_lib.PolishConfig = None, truth: dict = None):
    """Polish each repeat of a one-reference identification, then the uncertainty at the polished mean.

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
    res = polish_lib.polish(engine, xs, swarm.estimates, pset, objective, base, polish_config)
    box = pset.box(xs[0].dtype)
    fitness = jax.jit(rollout.CandidateFitness(engine, objective, pset.free, pset.gap_mm))
    fitness_after = np.asarray(fitness(box.to_unit(jnp.asarray(res.estimates, xs[0].dtype)), xs, base, box))
    polished = replace(swarm, estimates=res.estimates, fitness=fitness_after)
    polished.uncertainty = [uncertainty.at(engine, reference, pset, base, objective, polished.row_best(0))]
    unc = polished.uncertainty[0]
    table = identifiability(polished)
    out = {"parameters": table, "condition_number": unc["condition_number"], "noise_std": recorded_noise(reference)}
    for name, legacy in (("k_N_per_mm", "k_ci95_N_per_mm"), ("c_Ns_per_mm", "c_ci95_Ns_per_mm")):
        if name in pset.free:
            out[name] = table[name]["value"]
            out[legacy] = table[name]["ci95"]
    if {"k_N_per_mm", "c_Ns_per_mm"} <= set(pset.free):
        out["kc_correlation"] = float(unc["correlation"][pset.free.index("k_N_per_mm"),
                                                         pset.free.index("c_Ns_per_mm")])
    out["polish"] = {
        "config": polish_config,
        "objective": polish_lib.least_squares(objective),
        "before": {**{n: swarm.estimates[:, i] for i, n in enumerate(pset.free)}, "ise": res.ise_before,
                   "fitness": swarm.fitness},
        "after": {**{n: res.estimates[:, i] for i, n in enumerate(pset.free)}, "ise": res.ise_after,
                  "fitness": fitness_after},
        "gradient_passes": res.gradient_passes,
        "converged": res.converged,
        "linesearch_rollouts": res.linesearch_rollouts,
        "wall_s": res.wall_s,
        "compile_s": res.compile_s,
    }
    notes = [uncertainty.warning(unc["uncertainty"], weak=unc["weak"])] + identifiability_notes(polished)
    if not res.converged:
        notes.append(f"polish stopped at its cap of {polish_config.steps} steps before converging: its 95 % "
                     "intervals are widened to cover the Gauss–Newton step still left to the least-squares "
                     "minimum ('to_minimum'); --polish-steps goes further")
    if any(notes):
        out["uncertainty_warning"] = "; ".join(n for n in notes if n)
    if truth:
        for name in pset.free:
            if name in truth and truth[name]:
                out.setdefault("errors_percent", {})[name] = 100 * (table[name]["value"] / truth[name] - 1)
        for name in ("k_N_per_mm", "c_Ns_per_mm"):
            if name in pset.free and name in truth:
                out[name.split("_")[0] + "_error_percent"] = 100 * (table[name]["value"] / truth[name] - 1)
    return out, polished
