"""The puncture-velocity study (paper §6, Figs. 10-12): sweeps, fit, optimum, depth–velocity surface.

*Axial deviation* of a direct puncture: the target's displacement at the end of
the dwell (the bundled scene is a lumped block, so it equals the tissue's
deformation then).

A sweep is one vmapped batch of direct punctures at several velocities. Slower
punctures last longer, so every command is padded to the batch's common length
by holding the needle at depth, the rollouts get per-rollout signals of shape
(B, T) (one compile serves every sweep of that shape), and each run's deviation
is read at its *own* end of dwell: the rollout is causal, so the padding changes
nothing.

Each run draws its own trial variability (seeded, :class:`Variability`): the
spread of repeated punctures into one phantom on one rig, small by design, since
the paper's 5 runs per group are repeats of one experiment, not different
tissues (those are :mod:`axial_jax.control.trials`).

The fine sweep's group means are fitted by a polynomial f(v) (:mod:`axial_jax.optim.polyfit`)
and f is minimised over the swept range by CS–PSO (:mod:`axial_jax.optim.cspso`),
repeated; the surface repeats sweep, fit and minimisation at each depth.
Measured data (``velocity_mm_s,deviation_mm`` CSV) go through the same fit and
minimisation.
"""

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import inputs, units
from axial_jax import progress as progress_lib
from axial_jax.data.signals import Signals
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.model import drive, interaction
from axial_jax.model.scene import Config, Scene
from axial_jax.optim import cspso as cspso_lib
from axial_jax.optim import polyfit

COLUMNS = ("velocity_mm_s", "deviation_mm")


def _finite(name, value, low=0.0, strict=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or (value <= low if strict else value < low):
        raise InputError(f"{name} must be a finite number {'>' if strict else '>='} {low}, got {value!r}")


def _count(name, value, low=1):
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise InputError(f"{name} must be an integer >= {low}, got {value!r}")


def _velocities(name, values, positive=True):
    try:
        values = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a list of numbers, got {values!r}") from None
    if not values or not all(math.isfinite(v) and (v > 0 or not positive) for v in values):
        raise InputError(f"{name} must be a non-empty list of finite positive numbers, got {list(values)}")
    return values


@dataclass(frozen=True)
class Variability:
    """Run-to-run spread of repeated direct punctures into one phantom (ours; all seeded)."""

    k_spread: float = 0.001  # relative σ of the tissue's k per run
    c_spread: float = 0.01  # relative σ of the tissue's c per run
    friction_spread: float = 0.001  # relative σ of the friction levels (Fc, Fs, σ2) per run
    lead_error_std: float = 0.0005  # σ of the fractional lead error e: travel is (1 + e) times the plan
    deviation_noise_mm: float = 0.003  # σ of the deviation's measurement (monocular vision + laser ranging)

    def __post_init__(self):
        for name in ("k_spread", "c_spread", "friction_spread", "lead_error_std"):
            value = getattr(self, name)
            _finite(name, value)
            if value >= 0.2:
                raise InputError(f"{name} must be < 0.2 (a relative spread), got {value}")
        _finite("deviation_noise_mm", self.deviation_noise_mm)


@dataclass(frozen=True)
class Study:
    """The velocity study's settings (paper defaults where it gave them).

    Attributes:
      depth_mm: depth of the coarse and fine sweeps (paper: 50 mm).
      coarse_mm_s: the coarse velocities (paper Fig. 10).
      fine_range_mm_s: (low, high) of the fine sweep (paper: 10-15 mm/s).
      groups: fine-sweep velocities, evenly spaced over the range including both ends (paper: 50).
      runs: runs per velocity, each its own trial (paper: 5).
      degree: degree of the fitted f(v); 3 (ours): the dip is asymmetric (a steep Stribeck
        side, a shallow viscous side), which a quadratic cannot follow, and degree 4 adds
        nothing the group means can resolve.
      surface_depths_mm: depths of the depth–velocity surface (paper: 54-60 mm); empty: none.
      searches: independent CS–PSO minimisations of each f(v) (the paper repeated it).
      dwell_s: time after the stop before the deviation is read.
      variability: the run-to-run spread.
      cspso: the minimiser's settings.
      seed: every run's trial and every search derive from it.
    """

    depth_mm: float = 50.0
    coarse_mm_s: tuple = (2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
    fine_range_mm_s: tuple = (10.0, 15.0)
    groups: int = 50
    runs: int = 5
    degree: int = 3
    surface_depths_mm: tuple = (54.0, 55.0, 56.0, 57.0, 58.0, 59.0, 60.0)
    searches: int = 10
    dwell_s: float = 1.5
    variability: Variability = field(default_factory=Variability)
    cspso: cspso_lib.CSPSOConfig = field(default_factory=cspso_lib.CSPSOConfig)
    seed: int = 0

    def __post_init__(self):
        _finite("depth_mm", self.depth_mm, strict=True)
        _finite("dwell_s", self.dwell_s)
        object.__setattr__(self, "coarse_mm_s", _velocities("coarse_mm_s", self.coarse_mm_s))
        lo_hi = _velocities("fine_range_mm_s", self.fine_range_mm_s)
        if len(lo_hi) != 2 or not lo_hi[0] < lo_hi[1]:
            raise InputError(f"fine_range_mm_s must be [low, high] with low < high, got {list(lo_hi)}")
        object.__setattr__(self, "fine_range_mm_s", lo_hi)
        depths = self.surface_depths_mm
        object.__setattr__(self, "surface_depths_mm", _velocities("surface_depths_mm", depths) if depths else ())
        _count("degree", self.degree)
        _count("groups", self.groups, self.degree + 2)
        _count("runs", self.runs)
        _count("searches", self.searches)
        _count("seed", self.seed, 0)
        if not isinstance(self.variability, Variability) or not isinstance(self.cspso, cspso_lib.CSPSOConfig):
            raise InputError("variability and cspso must be Variability and CSPSOConfig")

    @property
    def fine_mm_s(self) -> np.ndarray:
        return np.linspace(*self.fine_range_mm_s, self.groups)


def commands(scene: Scene, velocities_mm_s, depth_mm, dwell_s, n_steps=None, travel_scale=None):
    """Direct-puncture commands padded to one length: (Signals with x of shape (B, T), end index per run).

    ``travel_scale`` (B,) multiplies each run's planned travel (the lead error); ``n_steps``
    pads to at least that many steps (so sweeps of different depths share one shape).
    """
    cmds = [drive.command(drive.Protocol(depth_mm, float(v), rotation=False, dwell_s=dwell_s),
                          scene.gap_mm, scene.dt) for v in velocities_mm_s]
    ends = np.array([len(c.t) - 1 for c in cmds])
    n = max(int(ends.max()) + 1, n_steps or 0)
    x = np.stack([np.pad(c.x, (0, n - len(c.x)), mode="edge") for c in cmds])
    if travel_scale is not None:
        x = x * np.asarray(travel_scale, float)[:, None]
    zeros = np.zeros(n)
    return Signals(np.arange(n) * scene.dt, x, np.zeros_like(x), zeros, zeros), ends


def steps(scene: Scene, velocity_mm_s, depth_mm, dwell_s) -> int:
    """Steps of one direct puncture (its command's length)."""
    return len(drive.command(drive.Protocol(depth_mm, velocity_mm_s, rotation=False, dwell_s=dwell_s),
                             scene.gap_mm, scene.dt).t)


def trial_params(scene_config: Config, variability: Variability, rng, n) -> tuple:
    """n runs' physics (SI Params, leaves (n,)) and their lead errors e (n,), drawn from rng."""
    base = interaction.broadcast(interaction.make_params(scene_config.tissue, scene_config.friction), n)
    draw = lambda spread: jnp.asarray(1.0 + spread * rng.standard_normal(n), jnp.float32)
    fscale = draw(variability.friction_spread)
    params = base._replace(k=base.k * draw(variability.k_spread), c=base.c * draw(variability.c_spread),
                           fc=base.fc * fscale, fs=base.fs * fscale, sigma2=base.sigma2 * fscale)
    return params, variability.lead_error_std * rng.standard_normal(n)


def _end_target(out, end):
    """Each rollout's target displacement (m) at its own end of dwell."""
    target = out[3]
    return target[jnp.arange(target.shape[0]), end]


def sweep(engine, scene: Scene, scene_config: Config, velocities_mm_s, *, depth_mm, variability: Variability,
          rng, dwell_s=1.5, n_steps=None) -> np.ndarray:
    """The measured axial deviation (mm) of one direct puncture per velocity given, as one batch; what
    follows the velocities goes by keyword (a depth, a dwell and a step count are all plain numbers).

    Args:
      engine: a rollout engine (:class:`axial_jax.engines.rollout.MjxEngine`).
      velocities_mm_s: one velocity per run (repeat a velocity for repeated runs).
      rng: a ``numpy.random.Generator``: the runs' trials and measurement noise.
      n_steps: pad to at least this many steps (shared shapes, one compile).
    """
    v = np.asarray(velocities_mm_s, float)
    params, lead = trial_params(scene_config, variability, rng, len(v))
    signals, ends = commands(scene, v, depth_mm, dwell_s, n_steps, 1.0 + lead)
    target = engine.summaries(params, signals, _end_target, ends)
    deviation = units.m_to_mm(target).astype(float)
    return deviation + variability.deviation_noise_mm * rng.standard_normal(len(v))


class Optimum(NamedTuple):
    """Minimum of a fitted f(v) found by repeated CS–PSO searches."""

    velocity_mm_s: float  # mean over the searches
    deviation_mm: float  # f at that velocity
    velocity_std_mm_s: float
    searches_mm_s: np.ndarray  # each search's best velocity
    grid_velocity_mm_s: float  # argmin of f on a 10,001-point grid (a check)


GRID = 10001
"""Points of the grid over the data's range on which a fitted f(v) is checked."""


def optimum(fit: polyfit.Fit, config: cspso_lib.CSPSOConfig, key, searches: int) -> Optimum:
    """The velocity minimising ``fit`` over its data's range, by ``searches`` CS–PSO runs."""
    lo, hi = fit.domain
    states = cspso_lib.minimize(fit.curve(), key, jnp.array([lo]), jnp.array([hi]), config, n_repeats=searches)
    best = np.asarray(states.gbest_x[:, 0], float)
    grid = np.linspace(lo, hi, GRID)
    v = float(best.mean())
    return Optimum(v, float(fit(v)), float(best.std()), best, float(grid[np.argmin(fit(grid))]))


def no_interior_minimum(fit: polyfit.Fit, where: str = "") -> list:
    """Why a fitted f(v) has no minimum inside its data's range, if it has none: flat data (R² undefined) or a
    curve lowest at an edge of the range (falling or rising throughout, or its minimum beyond the data)."""
    lo, hi = fit.domain
    if not math.isfinite(fit.r2):
        return [f"the deviation{where} does not vary over {lo:g}-{hi:g} mm/s: a flat curve has no minimum"]
    grid = np.linspace(lo, hi, GRID)
    i = int(np.argmin(fit(grid)))
    if 0 < i < GRID - 1:
        return []
    return [f"the fitted deviation{where} is lowest at the edge {grid[i]:g} mm/s of the data's {lo:g}-{hi:g} mm/s: "
            "no interior minimum, the optimum lies outside the data (extend the velocities)"]


class Sweep(NamedTuple):
    """A sweep's runs and their group means (mm/s, mm)."""

    velocity_mm_s: np.ndarray  # distinct velocities
    deviation_mm: np.ndarray  # mean per velocity
    std_mm: np.ndarray  # standard deviation over the runs per velocity
    runs_mm: np.ndarray  # (velocities, runs)


def _grouped(velocities, runs, deviation) -> Sweep:
    d = np.asarray(deviation).reshape(len(velocities), runs)
    with np.errstate(invalid="ignore"):
        return Sweep(np.asarray(velocities, float), np.nanmean(np.where(np.isfinite(d), d, np.nan), axis=1),
                     np.nanstd(np.where(np.isfinite(d), d, np.nan), axis=1), d)


class Result(NamedTuple):
    """The whole study (mm·s·N)."""

    coarse: Sweep
    fine: Sweep
    fit: polyfit.Fit
    optimum: Optimum
    surface_depths_mm: np.ndarray  # (D,)
    surface: list  # per depth: (Sweep, Fit, Optimum)


def run(engine, scene: Scene, scene_config: Config, study: Study) -> Result:
    """Coarse sweep, fine sweep, fit and optimum at ``study.depth_mm``, and the surface.

    The fine sweep and every surface sweep are padded to one length, so they share a compile.
    """
    rng = lambda tag: np.random.default_rng([study.seed, tag])
    key = jax.random.key(study.seed)
    runs = study.runs

    def swept(velocities_mm_s, depth_mm, tag, n_steps=None):
        return sweep(engine, scene, scene_config, np.repeat(velocities_mm_s, runs), depth_mm=depth_mm,
                     variability=study.variability, rng=rng(tag), dwell_s=study.dwell_s, n_steps=n_steps)

    coarse = _grouped(study.coarse_mm_s, runs, swept(study.coarse_mm_s, study.depth_mm, 0))
    fine_v = study.fine_mm_s
    deepest = max((study.depth_mm, *study.surface_depths_mm))
    n = steps(scene, float(fine_v.min()), deepest, study.dwell_s)

    def fine_at(depth, tag):
        d = swept(fine_v, depth, tag, n)
        s = _grouped(fine_v, runs, d)
        f = polyfit.fit(s.velocity_mm_s, s.deviation_mm, study.degree)
        return s, f, optimum(f, study.cspso, jax.random.fold_in(key, tag), study.searches)

    fine, fit, best = fine_at(study.depth_mm, 1)
    surface = [fine_at(depth, 2 + i) for i, depth in enumerate(study.surface_depths_mm)]
    return Result(coarse, fine, fit, best, np.asarray(study.surface_depths_mm), surface)


MAX_DATA_BYTES = 64 * inputs.MIB
"""Largest measured-data file read (a million runs)."""


def read_csv(path):
    """Measured ``velocity_mm_s,deviation_mm`` rows (header required, repeated velocities allowed).

    Returns (velocity_mm_s, deviation_mm) arrays; any problem is an :class:`InputError`.
    """
    path = Path(path)
    try:
        with inputs.open_file(path, "data file", MAX_DATA_BYTES, "r", newline="") as f:
            rows = [row for row in csv.reader(f) if any(cell.strip() for cell in row)]
    except FileNotFoundError:
        raise InputError(f"data file not found: {path}") from None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise InputError(f"cannot read data file {path}: {e}") from None
    if not rows:
        raise InputError(f"data file {path} is empty")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise InputError(f"data file {path} needs a header with columns {','.join(COLUMNS)}; "
                         f"missing {', '.join(missing)}")
    at = [header.index(c) for c in COLUMNS]
    values = []
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InputError(f"data file {path} row {number} has {len(row)} fields, the header has {len(header)}")
        try:
            v, d = (float(row[i]) for i in at)
        except ValueError:
            raise InputError(f"data file {path} row {number} is not numeric: {','.join(row)}") from None
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"data file {path} row {number}: velocity_mm_s must be finite and > 0, got {row[at[0]]}")
        if not math.isfinite(d):
            raise InputError(f"data file {path} row {number}: deviation_mm must be finite, got {row[at[1]]}")
        values.append((v, d))
    if not values:
        raise InputError(f"data file {path} has no data rows")
    velocity, deviation = np.array(values).T
    return velocity, deviation


def analyse(velocity_mm_s, deviation_mm, degree, config: cspso_lib.CSPSOConfig, seed=0, searches=10):
    """Measured data's group means, fitted f(v) and optimum: (Sweep, Fit, Optimum); flat data are refused."""
    ux, mean, count = polyfit.group_means(velocity_mm_s, deviation_mm)
    if len(ux) and np.ptp(mean) == 0:
        raise InputError(f"the measured deviation is {mean[0]:g} mm at every velocity: a flat curve has no minimum")
    fit = polyfit.fit(ux, mean, degree)
    v = np.asarray(velocity_mm_s, float)
    d = np.asarray(deviation_mm, float)
    std = np.array([d[v == u].std() for u in ux])
    runs = np.full((len(ux), int(count.max())), np.nan)
    for i, u in enumerate(ux):
        runs[i, : count[i]] = d[v == u]
    return Sweep(ux, mean, std, runs), fit, optimum(fit, config, jax.random.key(seed), searches)


PAPER = {"optimal_velocity_mm_s": [12.2, 12.6], "chosen_velocity_mm_s": 12.3, "r2": 0.9879,
         "coarse": "deviation falls from 2 to 10 mm/s and rises from 10 to 30 mm/s"}
"""The paper's findings, stored beside every velocity result for comparison."""


@dataclass
class StudyResult:
    """A velocity study (``axial-jax velocity``) on the twin or on measured data (mm·s·N).

    ``coarse`` and ``surface`` (the twin's :class:`Result`) are None for measured data.
    """

    study: Study
    source: dict
    coarse: Sweep
    fine: Sweep
    fit: polyfit.Fit
    optimum: Optimum
    surface: Result
    device: str
    wall_s: float

    def to_dict(self) -> dict:
        """The result as ``result.json`` holds it."""
        sweep = lambda s: None if s is None else {"velocity_mm_s": s.velocity_mm_s, "deviation_mm": s.deviation_mm,
                                                  "std_mm": s.std_mm, "runs_mm": s.runs_mm}
        f, o = self.fit, self.optimum
        out = {"command": "velocity", "source": self.source, "coarse": sweep(self.coarse), "fine": sweep(self.fine),
               "fit": {"degree": f.degree, "coefficients": f.coefficients,
                       "coefficients_order": "highest power first; f(v) in mm with v in mm/s",
                       "r2": f.r2, "velocity_range_mm_s": f.domain},
               "optimal_velocity_mm_s": o.velocity_mm_s, "optimal_deviation_mm": o.deviation_mm,
               "optimal_velocity_std_mm_s": o.velocity_std_mm_s, "searches_velocity_mm_s": o.searches_mm_s,
               "grid_optimal_velocity_mm_s": o.grid_velocity_mm_s, "surface": None, "warnings": self.warnings}
        r = self.surface
        if r is not None and r.surface:
            out["surface"] = {"depth_mm": r.surface_depths_mm, "velocity_mm_s": r.surface[0][0].velocity_mm_s,
                              "deviation_mm": np.stack([s.deviation_mm for s, _, _ in r.surface]),
                              "optimal_velocity_mm_s": [o.velocity_mm_s for _, _, o in r.surface],
                              "optimal_deviation_mm": [o.deviation_mm for _, _, o in r.surface],
                              "r2": [f.r2 for _, f, _ in r.surface],
                              "coefficients": [f.coefficients for _, f, _ in r.surface]}
        if self.device is not None:
            out["device"] = self.device
        return dict(out, wall_s=self.wall_s, study=self.study, paper=PAPER)

    def save(self, out_dir):
        """The command's result directory: result.json and Figs. 10-12 (by the outputs layer)."""
        from axial_jax.output import plots, results

        results.write(out_dir, self.to_dict(), figures=plots.velocity(self))

    @property
    def warnings(self) -> list:
        """Fits without an interior minimum (:func:`no_interior_minimum`): the study's, then the surface's."""
        r = self.surface
        fits = [(self.fit, "")] + ([(f, f" at {d:g} mm") for d, (_, f, _) in zip(r.surface_depths_mm, r.surface)]
                                   if r is not None else [])
        return [note for f, where in fits for note in no_interior_minimum(f, where)]

    def summary(self) -> str:
        """One line: the optimal velocity with its spread over the searches, the fit and the time; or, with no
        interior minimum, the edge where the deviation is lowest, marked not supported."""
        o, f = self.optimum, self.fit
        lo, hi = f.domain
        found = (f"optimal velocity {o.velocity_mm_s:.3f} mm/s (std {o.velocity_std_mm_s:.3f} over "
                 f"{len(o.searches_mm_s)} searches)" if not no_interior_minimum(f) else
                 f"no interior minimum: deviation lowest at the edge {o.grid_velocity_mm_s:.3f} mm/s of "
                 f"{lo:g}-{hi:g} mm/s (not supported: the optimum lies outside the data)")
        return f"{found}, deviation {o.deviation_mm:.4f} mm, fit degree {f.degree} R² {f.r2:.4f}, {self.wall_s:.1f} s"


def study_twin(engine, scene: Scene, scene_config: Config, study: Study, progress=False) -> StudyResult:
    """The whole study on the twin (:func:`run`); ``progress`` shows each sweep on stderr."""
    start = time.perf_counter()
    sweeps = 2 + len(study.surface_depths_mm)
    with progress_lib.Progress("velocity", sweeps, "sweep", enabled=progress) as bar:
        bar.phase(f"compiling; a coarse sweep of {len(study.coarse_mm_s) * study.runs} punctures, then "
                  f"{sweeps - 1} fine sweep(s) of {study.groups * study.runs}")
        r = run(progress_lib.Counting(engine, bar), scene, scene_config, study)
        bar.close(f"{sweeps} sweeps done")
    source = {"twin": {"depth_mm": study.depth_mm, "scene": str(scene.path), "config": scene_config}}
    return StudyResult(study, source, r.coarse, r.fine, r.fit, r.optimum, r, sharding.device_name(),
                       time.perf_counter() - start)


def study_data(path, study: Study) -> StudyResult:
    """The fit and the minimum of measured ``velocity_mm_s,deviation_mm`` data (:func:`read_csv`, :func:`analyse`)."""
    start = time.perf_counter()
    v, d = read_csv(path)
    fine, fit, best = analyse(v, d, study.degree, study.cspso, study.seed, study.searches)
    return StudyResult(study, {"file": str(Path(path).resolve()), "rows": len(v)}, None, fine, fit, best, None,
                       None, time.perf_counter() - start)
