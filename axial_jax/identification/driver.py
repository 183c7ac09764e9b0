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
factor of the recording's noise floor,
:func:`~axial_jax.identification.diagnostics.noise_floor`, when ``noise_floor_factor``
is set), when its best fitness stalls, or at the iteration cap; each swarm's
``stop_reason`` says which. With ``restart_factor`` a swarm that stalls above that factor of
its noise floor is started afresh (new positions, the remaining iterations; its best so far
kept), so the stall rule never ends a search whose fit is far from the noise. With ``refine`` each reference's
best swarm (a joint fit's best) is then refined by a pattern search on the objective's least squares
(:mod:`axial_jax.optim.pattern`), and the fits and intervals sit at the refined estimate.

The pieces beside it: what is asked (:mod:`~axial_jax.identification.config`), what comes back
(:mod:`~axial_jax.identification.result`), what the data say about it
(:mod:`~axial_jax.identification.diagnostics`), and the gradient polish after the swarm
(:mod:`~axial_jax.identification.polish`).
"""

import concurrent.futures
import copy
import functools
import math
import sys
import time
import warnings
import weakref
from dataclasses import dataclass, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import progress as progress_lib
from axial_jax.data.reference import Reference
from axial_jax.data.signals import Signals, stack_signals
from axial_jax.engines import choice, rollout, sharding
from axial_jax.errors import InputError
from axial_jax.identification import detected
from axial_jax.identification import joint as joint_lib
from axial_jax.identification.config import Bounds, IdentifyConfig
from axial_jax.identification.diagnostics import (
    compile_ahead as diagnostics_ahead,
    contact_notes,
    diagnose,
    early_stop_notes,
    identifiability_notes,
    misfit_notes,
    noise_floor,
)
from axial_jax.identification.result import Result, best_swarm
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import Objective
from axial_jax.model.scene import Config, Scene
from axial_jax.optim import pattern
from axial_jax.optim import pso as pso_lib
from axial_jax.optim.polish import least_squares

FORCE_ONLY_NOTE = ("reference has no deformation: identified from the force alone, which leaves some parameters "
                   "poorly determined; see each parameter's "
                   "'identifiable' and 'why' for what the force determines")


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


def _compiled_step(fitness_fn, config, states, args, make=pso_lib.make_step):
    """The compiled step ``make(fitness_fn, config)`` (the swarm's; the pattern search's rounds) for these shapes
    and devices, and its compile time (0 when cached)."""
    where = frozenset(states.x.devices()) if isinstance(states.x, jax.Array) else None
    key = (make, fitness_fn, config, jax.tree_util.tree_structure(states), states.x.shape,
           tuple(a.shape for a in jax.tree_util.tree_leaves(args)), where)
    if key in _COMPILED:
        return _COMPILED[key], 0.0
    start = time.perf_counter()
    step = jax.jit(make(fitness_fn, config))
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


class _Problem(NamedTuple):
    """What the swarms of one identification search: the rollouts' ``engine`` and ``objective``, the model's
    free parameters ``pset`` and the swarms' ``search`` (a joint fit's vector over its layout ``lay``, else
    ``pset``), the ``rows`` references' ``signals`` on one grid, and the fixed parameters ``base``."""

    engine: object
    objective: Objective
    pset: params_lib.ParameterSet
    search: params_lib.ParameterSet
    lay: joint_lib.Layout | None
    rows: int
    signals: Signals
    base: object


def _traceable_step(problem: _Problem, config, states, xs=None, device=None, make=pso_lib.make_step):
    """The compiled swarm step (``config``: the swarms') over a traceable engine's batch, ``states -> states``, and
    its compile time (``xs``: the scan inputs of ``states``' rows, default every row's; ``device``: where its inputs
    are put; ``make``: the pattern search's rounds instead, ``config`` then its config)."""
    xs = problem.engine.inputs(problem.signals) if xs is None else xs
    fitness_fn, box = _fitness(problem, problem.objective, xs)
    xs, base, box, states = jax.device_put((xs, problem.base, box, states), device)  # once, not at every call
    compiled, compile_s = _compiled_step(fitness_fn, config, states, (xs, base, box), make)
    return (lambda s: compiled(s, xs, base, box)), compile_s


def _fitness(problem: _Problem, objective: Objective, xs) -> tuple:
    """(fitness of a batch of one row's candidates, or each row's block, or a joint fit's; the box) over ``xs``."""
    pset, lay = problem.pset, problem.lay
    rows = problem.rows if xs[0].ndim == 1 else xs[0].shape[0]
    box = joint_lib.row_boxes(problem.search, lay, xs[0].dtype) if lay else pset.box(xs[0].dtype)
    one = rollout.CandidateFitness(problem.engine, objective, pset.free, pset.gap_mm)
    return (joint_lib.JointFitness(one, lay) if lay else one if xs[0].ndim == 1 else RowFitness(one, rows)), box


COMPACT_BELOW = 0.5
"""The swarms still running, as a share of those stepped, at or below which the loop steps only those
(:class:`_Parts`)."""

COMPACT_SMALLEST = 0.25
"""The fewest swarms the loop steps, as a share of a device's part: each smaller size is one more compile."""

_ON_DEVICE = weakref.WeakKeyDictionary()
"""{engine: the engine with its batches on one device} (:func:`_one_device`)."""

_STEP_BY_STEP = weakref.WeakKeyDictionary()
"""{engine: the engine of its few-call programs} (:func:`_step_by_step`)."""


def _variant(made: weakref.WeakKeyDictionary, engine, **fields):
    """``engine`` with ``fields`` replaced and programs of its own, one such per engine in ``made`` (so each of its
    programs traces once)."""
    if engine not in made:
        clone = copy.copy(engine)
        vars(clone).update(fields, _compiled={})
        made[engine] = clone
    return made[engine]


def _one_device(engine):
    """``engine`` with its batches on one device, not laid over several: its programs run on the device
    their inputs are on (one such engine per engine, so each program traces once for all devices)."""
    return _variant(_ON_DEVICE, engine, mesh=sharding.mesh(list(engine.mesh.devices.flat)[:1]))


def _here(fn):
    """``fn`` for another thread, run under this thread's default device (a thread-local setting), so that
    what it compiles is what this thread will call."""
    device = jax.config.jax_default_device

    def run(*args):
        with jax.default_device(device):
            return fn(*args)

    return run


def _diagnostics_engine(engine):
    """The engine of the fits and intervals: one recording at a time, so on one device, as the swarms' parts,
    and a few calls (:func:`_step_by_step`)."""
    return _step_by_step(_one_device(engine) if _devices(engine) else engine)


def _step_by_step(engine):
    """``engine`` with its scan over time not unrolled, for programs that run a few times (the finish's rounds,
    the fits and intervals). An unrolled scan saves an accelerator's launches on each call, but over a few calls
    less than its compile costs: more than a minute for a layered tissue's finish and intervals on an H200 at 16,
    against seconds at 1 (benchmarks/RESULTS.md)."""
    return engine if getattr(engine, "unroll", 1) == 1 else _variant(_STEP_BY_STEP, engine, unroll=1)


def _devices(engine) -> list:
    """The host CPU devices of a batched engine laid over several of them, else [] (its own layout kept)."""
    devices = list(getattr(getattr(engine, "mesh", None), "devices", np.empty(0)).flat)
    return devices if len(devices) > 1 and sharding.cpus(devices) else []


class _Parts:
    """The swarm step of a batch of one swarm per row, in parts, and of only the swarms still running.

    Over several host CPU devices (:func:`_devices`), each device steps its own consecutive part of the
    swarms, its inputs put there, with the engine on one device (:func:`_one_device`): the parts run side by side, one program each,
    where one batch laid over the devices would run one program split between them. In each part, once
    the swarms still running are at most :data:`COMPACT_BELOW` of those stepped, only they are stepped
    (padded with copies of one of them to a size that halves each time, down to :data:`COMPACT_SMALLEST`
    of the part and two rows): gathered with their rows' scan inputs, stepped by the step compiled for
    that size, and put back. A stopped swarm's step leaves it as it is (but for its tell counter, which only the
    stop test of a swarm at the iteration cap reads, and that swarm has passed it), and each swarm's step
    reads only its own state and row, so every swarm searches as in the one batch on one device, bit for
    bit; the stopped swarms' rollouts are no longer computed. On an accelerator every swarm is stepped to the
    end: a smaller batch takes about as long there, and each size is one more compile. ``compile_s``: the
    steps' compiles."""

    def __init__(self, problem: _Problem, pso_config, n: int, devices):
        self.problem, self.pso = problem, pso_config
        self.devices = (devices or [None])[:max(1, n // 2)]  # parts of at least two rows (below)
        self.parts = np.array_split(np.arange(n), len(self.devices))
        self.size = [len(p) for p in self.parts]
        self.smallest = COMPACT_SMALLEST if sharding.cpus(problem.engine.mesh.devices.flat) else 1.0
        self.pick, self.step = [None] * len(self.parts), [None] * len(self.parts)
        self.compile_s = 0.0

    def _inputs(self, rows):
        """The scan inputs of ``rows`` (made from their signals: the batch's own are not kept)."""
        sig = self.problem.signals
        return self.problem.engine.inputs(sig._replace(**{f: getattr(sig, f)[rows] for f in sig._fields
                                                         if np.ndim(getattr(sig, f)) == 2}))

    def __call__(self, states, running):
        host = jax.tree.map(np.asarray, states)
        pending = []
        for i, (rows, device) in enumerate(zip(self.parts, self.devices)):
            live = rows[running[rows]]
            if not len(live):
                continue
            # not one row: its step (the row axis gone) compiles to other roundings
            smallest = min(len(rows), max(2, math.ceil(self.smallest * len(rows))))
            while len(live) <= COMPACT_BELOW * self.size[i] and -(-self.size[i] // 2) >= smallest:
                self.size[i] = -(-self.size[i] // 2)
            if self.size[i] == len(rows):
                pick, put = rows, rows
            else:
                pick, put = np.concatenate([live, np.full(self.size[i] - len(live), live[0])]), live
            part = jax.tree.map(lambda a: a[pick], host)
            if self.pick[i] is None or not np.array_equal(pick, self.pick[i]):
                problem = self.problem
                if device is not None:
                    problem = problem._replace(engine=_one_device(problem.engine))
                self.step[i], compile_s = _traceable_step(problem, self.pso, part, self._inputs(pick), device)
                self.pick[i], self.compile_s = pick, self.compile_s + compile_s
            if device is not None:
                part = jax.device_put(part, device)
            pending.append((put, self.step[i](part)))  # dispatched: the parts run side by side
        for put, stepped in pending:
            stepped = jax.tree.map(np.asarray, stepped)
            host = jax.tree.map(lambda a, b: _put(a, put, b[:len(put)]), host, stepped)
        return host


def _put(a, rows, values):
    """``a`` with ``rows`` set to ``values`` (a copy)."""
    a = a.copy()
    a[rows] = values
    return a


def _objective(config: IdentifyConfig, force_only: bool) -> Objective:
    """The objective of an identification: where the recording has no deformation, without its term and of the
    config's ``force_only_objective`` kind."""
    objective = config.objective
    if force_only:
        if not objective.use_force:
            raise InputError("the objective uses only the deformation, but the reference has none")
        objective = replace(objective, use_deformation=False, kind=config.force_only_objective or objective.kind)
    return objective


def compile_ahead(scene: Scene, scene_config: Config, config: IdentifyConfig, engine, steps: int, *, rows: int = 1,
                  force_only: bool = False) -> float:
    """Compile the swarm step (and stop test) of an identification of ``rows`` recordings ``steps``
    simulation steps long before they exist (e.g. while the twin records one,
    :func:`identify_recording`); :func:`identify` of such recordings with this engine then reuses it.
    ``force_only``: the recordings will have no deformation channel. Returns the compile time (0: compiled
    already, or an engine without a traceable batch). A wrong guess costs only time: identify compiles its own."""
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
    problem = _Problem(engine, _objective(config, force_only), pset, pset, None, rows, signals,
                       params_lib.base_params(scene_config, scene.gap_mm))
    return _traceable_step(problem, config.pso, states)[1]


def identify_recording(record, steps: int, scene: Scene, scene_config: Config, config: IdentifyConfig,
                       engine=None, progress=True) -> Result:
    """:func:`identify` of the reference ``record()`` returns, with the swarm's compile
    (:func:`compile_ahead`, another thread) overlapping the recording: for a twin reference still to be
    simulated, whose length of ``steps`` simulation steps is known before. The result's
    ``compile_ahead_s`` is the overlapped compile; its ``references`` hold the recording."""
    engine = engine or choice.engine("auto", scene, scene_config.drive)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        ahead = pool.submit(_here(compile_ahead), scene, scene_config, config, engine, steps)
        reference = record()
        ahead_s = ahead.result()
    result = identify(reference, scene, scene_config, config, engine=engine, progress=progress)
    result.compile_ahead_s = ahead_s
    return result


def _speeds_seen(refs, scene_config: Config, config: IdentifyConfig, say: bool) -> IdentifyConfig:
    """A joint fit from recordings (``config.detect``) with the friction's velocity dependence freed where their
    speeds show it (:func:`axial_jax.identification.detected.speeds_seen`); said on stderr when ``say``."""
    if not (config.joint and config.detect):
        return config
    added = detected.speeds_seen(refs, scene_config, config.fit, dict(config.bounds.items()), config.held)
    if added and say:
        print(f"axial-jax: the recordings' speeds differ: {', '.join(added)} fitted too (the friction's velocity "
              "dependence)", file=sys.stderr)
    return replace(config, fit=config.fit + added) if added else config


def _detected(refs, scene_config: Config, config: IdentifyConfig, say: bool):
    """The scene and identification configurations the recordings start from (``config.detect``; on recordings of
    the force alone, the friction's presliding travel ``config.force_only_presliding_mm`` where the scene sets
    none), and what was found in them for the result; the layers found are said on stderr when ``say``."""
    held = config.held + (("contact_mm",) if scene_config.rig.contact_mm is not None else ())
    travel = config.force_only_presliding_mm
    if travel is not None and scene_config.friction.presliding_mm is None and not any(r.has_deformation for r in refs):
        scene_config = replace(scene_config, friction=replace(scene_config.friction, presliding_mm=travel))
    setup = detected.from_recordings(refs, scene_config, config.fit, dict(config.bounds.items()), held, config.layers)
    config = replace(config, fit=setup.fit, bounds=Bounds(**setup.bounds))
    found = {"contact_detected_mm": list(setup.contacts_mm) if setup.contacts_mm else setup.contact_mm}
    if setup.own_boxes:
        found["own_boxes"] = setup.own_boxes  # each recording's own, for a joint fit's copies
    if setup.start:
        found["start"] = setup.start  # where the search starts that the configuration does not hold
    if config.layers is not None:
        found["layers_detected"] = [r.to_dict() for r in setup.layers]
        if say:
            drops = ", ".join(f"{r.depth_mm:.2f} mm ({r.force_N:.3g} N, drop {r.drop_N:.3g} N)" for r in setup.layers)
            print(f"axial-jax: contact at x = {setup.contact_mm:.2f} mm; {len(setup.layers)} layer(s) found below "
                  f"the surface: {drops or 'none'}", file=sys.stderr)
    return setup.config, config, found


def _anchored(pset, found: dict, rows: int):
    """On one recording with detected layers and a free contact, the layers' depths (where each starts and
    ruptures) searched in the recording's frame (:func:`axial_jax.model.parameters.anchored`): their boxes are
    read from its x against the detected contact, so a contact the swarm moves no longer moves every layer."""
    depths = [f"layer{i}_{what}" for i in range(1, len(found.get("layers_detected", ())) + 1)
              for what in ("depth_mm", "rupture_mm")]
    if rows != 1 or not depths or "contact_mm" not in pset.free:
        return pset
    return params_lib.anchored(pset, depths, "contact_mm", found["contact_detected_mm"])


def _host_step(problem: _Problem, config, signals_rows):
    """ask -> engine.fitness on the host -> tell: for engines without a traceable batch (native); each row's
    candidates against its own ``signals_rows``."""
    engine, objective, pset, base = problem.engine, problem.objective, problem.pset, problem.base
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
             engine=None, progress=True, groups: int = 1) -> Result:
    """Identify ``config.fit`` from one reference (or a list, one row each), ``config.repeats`` swarms each.

    ``engine``: the rollouts of the swarm and the diagnostics; None for :func:`axial_jax.engines.choice.engine` ``"auto"``
    (the exact reduced engine where the scene admits it, MJX otherwise).

    ``groups``: the references are that many equal consecutive groups, identified in one batch (one
    compiled step, one loop) as if each were identified alone: each group's swarms start as
    ``identify`` of that group alone starts them (from ``config.seed``), so each swarm's search is the
    one it would have had there (the loop runs until the last group's swarms stop; a stopped swarm
    stays as it is). Not with a joint fit or restarts (their swarms are shared or reseeded batch-wide).
    """
    refs, read = _references(references, config, groups), []
    if config.detect:
        refs, read = detected.as_recorded(refs, config.force_only_insertion)
    config = _speeds_seen(refs, scene_config, config, progress)
    found, given = {}, (scene_config, config)
    if config.detect:
        scene_config, config, found = _detected(refs, scene_config, config, progress)
    pset = _anchored(params_lib.choose(scene_config, scene.gap_mm, config.fit, dict(config.bounds.items())), found,
                     len(refs))
    pset = replace(pset, values=tuple(sorted({**dict(pset.values), **found.pop("start", {})}.items())))
    force_only = _force_only(refs, scene, pset)
    objective, notes = _objective(config, force_only), read + ([FORCE_ONLY_NOTE] if force_only else [])
    unsupported, spanned = _too_few_particles(config.pso.n_particles, pset.size)
    notes += spanned
    engine = engine or choice.engine("auto", scene, scene_config.drive)
    lay, search = _joint(pset, config, len(refs), engine, found.pop("own_boxes", {}))
    signals_rows = [r.signals(scene.dt) for r in refs]
    problem = _Problem(engine, objective, pset, search, lay, len(refs),
                       stack_signals(signals_rows),
                       params_lib.base_params(scene_config, scene.gap_mm))
    runs, target = _targets(refs, signals_rows, objective, config, lay is not None)
    repeats = config.repeats
    start = time.perf_counter()
    starts = _alone(refs, scene, *given, engine, lay, progress) if lay and config.detect else []
    # the diagnostics' programs compiled while the swarms search, where that leaves the host's cores to it: not
    # where the swarms' parts already keep every host CPU device busy (the swarms then run slower)
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        if isinstance(engine, rollout.TraceableEngine) and not _devices(engine):
            if config.diagnostics and not lay:
                pool.submit(_here(diagnostics_ahead), _diagnostics_engine(engine), refs, pset, problem.base,
                            objective)
            if config.refine:
                pool.submit(_here(_refine_ahead), problem, config.refine, len(runs))
        states, search_run, stop, compile_s = _swarms(problem, config, np.repeat(target, repeats),
                                                      np.repeat(runs, repeats), signals_rows, progress, groups, starts)
    history = search_run.history
    best_f = np.stack([h[0] for h in history]).astype(float)
    best_x = search.box(float, xp=np).to_physical(np.stack([h[1] for h in history]).astype(float), xp=np)
    notes += _capped(stop, search_run.restarts, config.pso.max_iterations)
    rows_of = np.repeat(np.arange(len(runs)), repeats)
    searched = len(history) * config.pso.n_particles * repeats  # each run's swarms' rollouts
    refined = (_refined(problem, config.refine, history[-1], rows_of, searched, progress,
                        _contact_anchor(problem, config, found, given[1]))
               if config.refine and isinstance(engine, rollout.TraceableEngine) else {})
    refined_x = refined.pop("estimates", None)
    result = Result(
        parameters=search,
        estimates=best_x[-1],
        fitness=best_f[-1],
        iterations=np.asarray(states.iterations),
        stop_reason=stop,
        target=np.repeat(target, repeats),
        row=rows_of,
        history_fitness=best_f,
        history=best_x,
        noise_floor=runs,
        force_only=force_only,
        rollout_steps=int(sum(len(s.t) for s in signals_rows)
                          * (repeats * config.pso.n_particles * len(history) + refined.get("rollouts", 0))),
        wall_s=time.perf_counter() - start,
        compile_s=compile_s + refined.get("compile_s", 0.0),
        refined=refined_x,
        refine=refined or None,
        warnings=notes,
        references=refs,
        layout=lay,
        restarts=search_run.restarts,
        unsupported=unsupported,
        context=_context(replace(config, objective=objective), engine, scene, scene_config, refs, found),
    )
    notes += contact_notes(result)
    if isinstance(engine, rollout.TraceableEngine) and config.diagnostics:
        _diagnosed(result, problem, progress)
    for note in notes:
        warnings.warn(note, stacklevel=2)
    return result


def _references(references, config: IdentifyConfig, groups) -> list:
    """:func:`identify`'s references as a list, refused in one line where there are none or ``groups``
    cannot split them."""
    refs = [references] if isinstance(references, Reference) else list(references)
    if not refs:
        raise InputError("identify needs at least one reference")
    if not isinstance(groups, int) or groups < 1 or len(refs) % groups:
        raise InputError(f"groups must be a positive integer dividing the {len(refs)} reference(s), got {groups!r}")
    if groups > 1 and (config.joint or config.restart_factor is not None):
        raise InputError("groups identify each group's references alone: not with a joint fit or restarts")
    return refs


def _force_only(refs, scene: Scene, pset) -> bool:
    """Whether the references lack the deformation channel, once each is checked (:func:`check_reference`)
    and they all have, or all lack, it."""
    for ref in refs:
        check_reference(ref, scene, pset)
    if any(r.has_deformation != refs[0].has_deformation for r in refs):
        raise InputError("the references of one identification must all have, or all lack, a deformation channel")
    return not refs[0].has_deformation


def _too_few_particles(particles: int, dims: int) -> tuple:
    """(what the data cannot support, the warnings) of a swarm too small to span its free parameters."""
    if particles > dims:
        return [], []
    return ([f"{particles} particle(s) for {dims} free parameters"],
            [(f"a swarm of {particles} particle(s) cannot span {dims} free parameters (it needs at least {dims + 1}): "
              f"its estimate is where its particles happened to go; give --particles {max(10 * dims, 20)} or more")])


def _joint(pset, config: IdentifyConfig, rows: int, engine, own_boxes: dict) -> tuple:
    """(layout, the swarms' parameter set) of a joint fit of ``rows`` recordings (``own_boxes``: {offset: each
    recording's box read from it}), or (None, ``pset``) where the references are fitted one by one."""
    lay = joint_lib.layout(pset, config.per_recording, rows) if config.joint and rows > 1 else None
    if not lay:
        return None, pset
    if not isinstance(engine, rollout.TraceableEngine):
        raise InputError(f"a joint fit of several recordings needs a traceable engine (mjx or reduced), "
                         f"not {engine.name}")
    own = {params_lib.recording_name(name, r): box for name, boxes in own_boxes.items() if name in lay.own
           for r, box in enumerate(boxes)}
    return lay, joint_lib.joint_set(pset, lay, own)


def _targets(refs, signals_rows, objective: Objective, config: IdentifyConfig, joint: bool) -> tuple:
    """(noise floor, fit target) of each run: a reference's, or a joint fit's one (the sum of its recordings'
    floors); the target is the config's, raised to ``noise_floor_factor`` × the floor where that is set."""
    floors = np.array([noise_floor(r, objective, s) for r, s in zip(refs, signals_rows)])
    runs = np.array([floors.sum()]) if joint else floors
    target = np.full(len(runs), config.pso.fit_target)
    if config.noise_floor_factor is not None:
        target = np.maximum(target, config.noise_floor_factor * runs)
    return runs, target


def _started(seed, n, dims, pso_config, target, groups=1):
    """:func:`_start` of ``groups`` equal consecutive groups of the ``n`` swarms, each as if started alone."""
    if groups == 1:
        return _start(seed, n, dims, pso_config, target)
    per = n // groups
    parts = [_start(seed, per, dims, pso_config, target[g * per:(g + 1) * per]) for g in range(groups)]
    return jax.tree.map(lambda *a: jnp.concatenate(a), *parts)


def _swarms(problem: _Problem, config: IdentifyConfig, target, floors, signals_rows, progress, groups=1,
            starts=()) -> tuple:
    """Run one swarm per ``target`` (n,) to its stop, restarting the stalled ones far above their ``floors``:
    (final states, the :class:`_Search` with its history and restarts, each stop reason, the compile time);
    ``groups``: :func:`identify`'s; ``starts``: further joint vectors to start particles at (:func:`_alone`)."""
    n = len(target)
    states = _started(config.seed, n, problem.search.size, config.pso, target.astype(np.float32), groups)
    if config.detect and (problem.rows == 1 or problem.lay is not None):
        states = _seeded(states, problem.search, starts)
    bar = progress_lib.Progress("identify", config.pso.max_iterations, "iteration", enabled=progress)
    bar.phase(f"preparing the step of {n} swarm(s) × {config.pso.n_particles} particles"
              + (f" × {problem.rows} recordings" if problem.lay else ""))
    parts = None
    if not isinstance(problem.engine, rollout.TraceableEngine):
        step, compile_s, note = _host_step(problem, config.pso, signals_rows), 0.0, ""
    elif problem.lay is None and problem.rows == n > 1 and config.repeats == 1 and config.restart_factor is None:
        parts = _Parts(problem, config.pso, n, _devices(problem.engine))  # its steps compile as they come
        step, compile_s, note = None, 0.0, "the step compiles on its first call"
    else:
        step, compile_s = _traceable_step(problem, config.pso, states)
        note = f"compiled in {compile_s:.1f} s" if compile_s else "compiled before"
    bar.running(note)
    search_run = _Search(config, floors, problem.search.size)
    while not (done := np.asarray(_done(states, config.pso))).all():
        states = search_run.restart(parts(states, ~done) if parts else step(states))
        bar.update(1, f"best J {float(search_run.history[-1][0].min()):.4g}")
    compile_s += parts.compile_s if parts else 0.0
    reasons = np.asarray(_stop_reason(states, config.pso))
    stop = [pso_lib.STOP_REASONS[int(r)] for r in reasons]
    bar.close(f"stopped at {len(search_run.history)}/{config.pso.max_iterations}: "
              + ", ".join(f"{stop.count(r)} {r}" for r in pso_lib.STOP_REASONS[1:] if r in stop)
              + (f"; {int(search_run.restarts.sum())} restart(s)" if search_run.restarts.any() else ""))
    return states, search_run, stop, compile_s


_pattern_done = jax.jit(lambda states, config: jax.vmap(lambda s: pattern.done(s, config))(states), static_argnums=1)


def _refine_step(problem: _Problem, config: pattern.PatternConfig, starts, free=None) -> tuple:
    """(the compiled round of the least-squares finish from ``starts`` (runs, S), moving the coordinates ``free``
    (S,) bool (None: all), its first states, compile time)."""
    states = jax.vmap(lambda start: pattern.init(start, config, free))(jnp.asarray(starts, jnp.float32))
    problem = problem._replace(objective=least_squares(problem.objective), engine=_step_by_step(problem.engine))
    return (*_traceable_step(problem, config, states, make=pattern.make_step), states)


def _refine_ahead(problem: _Problem, config: pattern.PatternConfig, runs: int):
    """The least-squares finish's round compiled while the swarms search (:func:`_refine_step`)."""
    _refine_step(problem, config, np.zeros((runs, problem.search.size)))


def _contact_anchor(problem: _Problem, config: IdentifyConfig, found: dict, given: IdentifyConfig):
    """(the search coordinates of a joint fit's contacts, each recording's detected contact) where the finish
    anchors their shared shift (``config.anchor_contacts``: every recording's contact free, detected, and not boxed
    by the caller); None elsewhere."""
    detected = found.get("contact_detected_mm")
    if not (config.anchor_contacts and problem.lay is not None and isinstance(detected, list) and len(detected) > 1
            and "contact_mm" not in dict(given.bounds.items())):
        return None
    names = [params_lib.recording_name("contact_mm", r) for r in range(len(detected))]
    if not all(n in problem.search.free for n in names):
        return None
    return [problem.search.free.index(n) for n in names], np.asarray(detected, float)


def _anchor(problem: _Problem, starts, anchor):
    """(``starts`` (runs, S) with the contacts moved alike until the median of their distances to the detected
    onsets is zero (each kept within its box), that move (runs,) in mm, the coordinates the finish still moves):
    a joint fit places its recordings' contacts against each other sharply, but their shared shift trades against
    what the tissue's law cannot draw, where each recording's onset says where it met the tissue (docs/model.md
    §5.7)."""
    index, detected = anchor
    box = problem.search.box(jnp.float32)
    theta = np.asarray(box.to_physical(jnp.asarray(starts, jnp.float32)), float)
    shift = np.median(detected[None] - theta[:, index], axis=1)
    theta[:, index] += shift[:, None]
    moved = np.asarray(box.to_unit(jnp.asarray(theta, jnp.float32)), float)
    starts = np.array(starts, float)
    starts[:, index] = np.clip(moved[:, index], 0.0, 1.0)
    free = np.ones(starts.shape[-1], bool)
    free[index] = False
    return starts, shift, free


def _refined(problem: _Problem, config: pattern.PatternConfig, last, rows_of, searched, progress,
             anchor=None) -> dict:
    """Each run's best swarm (``last``: the swarms' (fitness, unit-cube position) after the search; ``rows_of``:
    each swarm's run) refined by the pattern search on the objective's least squares, in at most as many rollouts
    as each run's swarms ran (``searched``; at least one round); with ``anchor`` (:func:`_contact_anchor`) a joint
    fit's contacts held at their anchored shift (:func:`_anchor`): the refined ``estimates`` (runs, S), each run's
    ``swarm``, its least squares ``before`` (at the anchored start) and ``after``, the ``rounds``, the ``rollouts``
    (of each recording), ``wall_s``, ``compile_s`` and with ``anchor`` the ``contact_shift_mm``."""
    started = time.perf_counter()
    f, x = np.asarray(last[0], float), np.asarray(last[1])
    best = [best_swarm(f, rows_of, r) for r in range(int(rows_of.max()) + 1)]
    starts, shift, free = _anchor(problem, x[best], anchor) if anchor else (x[best], None, None)
    step, compile_s, states = _refine_step(problem, config, starts, free)
    cap = min(config.rounds, max(1, searched // config.candidates(x.shape[-1])))
    bar = progress_lib.Progress("refine", cap, "round", enabled=progress)
    bar.running("the best swarm" + ("s'" if len(best) > 1 else "'s") + " squared errors by a pattern search")
    while not np.asarray(_pattern_done(states, config)).all() and int(np.max(states.rounds)) < cap:
        states = step(states)
        bar.update(1, f"ise {float(np.min(states.f)):.4g}")
    rounds = int(np.max(states.rounds))
    bar.close(f"{rounds} round(s)")
    estimates = problem.search.box(float, xp=np).to_physical(np.asarray(states.x, float), xp=np)
    return {"estimates": estimates, "swarm": best, "objective": least_squares(problem.objective),
            "before": np.asarray(states.start_f, float), "after": np.asarray(states.f, float),
            "rounds": np.asarray(states.rounds), "config": config,
            "rollouts": rounds * config.candidates(x.shape[-1]),
            "wall_s": time.perf_counter() - started, "compile_s": compile_s,
            **({} if shift is None else {"contact_shift_mm": shift})}


def _seeded(states, pset, starts=()):
    """The first swarm's first particle at the values read from the recording (``pset``'s nominal: the detected
    contact, tare, capsule and layers; in a joint fit each recording's own contact and tare): one swarm starts from
    what the files show, the others explore; each of ``starts`` (physical values) the first particle of the next
    swarm (the second particle of each, and so on, where they outnumber the swarms)."""
    box, n = pset.box(states.x.dtype), states.x.shape[0]
    x = states.x
    for i, values in enumerate([pset.nominal(), *starts]):
        x = x.at[i % n, i // n].set(jnp.clip(box.to_unit(jnp.asarray(values, states.x.dtype)), 0.0, 1.0))
    return states._replace(x=x)


def _alone(refs, scene: Scene, scene_config: Config, config: IdentifyConfig, engine, lay, progress) -> list:
    """A joint fit's further starts: each recording identified alone (its own start read from it, the swarms
    ``config`` gives, no intervals), then one joint vector per recording, its tissue values with every
    recording's own offsets; none where a recording's fit frees other names (its own layers). In 16 dimensions
    a joint swarm from the detected values alone settled in a basin that drew the recordings with R² 0.6-0.9."""
    if progress:
        print(f"identify: each of the {len(refs)} recordings alone first, to start the joint search from",
              file=sys.stderr)
    alone = replace(config, joint=False, per_recording=(), diagnostics=False)
    fits = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the joint fit's own come after
        for ref in refs:
            result = identify(ref, scene, scene_config, alone, engine=engine, progress=False)
            if tuple(result.names) != lay.free:
                return []
            fits.append(dict(zip(result.names, result.row_best(0))))
    own = {params_lib.recording_name(n, r): fit[n] for r, fit in enumerate(fits) for n in lay.own}
    return [np.array([fit[n] if n in lay.shared else own[n] for n in lay.names]) for fit in fits]


def _capped(stop, restarts, iterations: int) -> list:
    """The warning when swarms ran to the iteration cap without a restart, reaching neither target nor stall."""
    capped = sum(1 for r, k in zip(stop, restarts) if r == "max_iterations" and not k)
    if not capped:
        return []
    return [(f"{capped} of {len(stop)} swarm(s) ran to the iteration cap ({iterations}) without "
             f"reaching the fit target or stalling: raise --iterations or check the model")]


def _context(config: IdentifyConfig, engine, scene: Scene, scene_config: Config, refs, found: dict) -> dict:
    """What result.json records of the run: its configurations, device, engine, references and detection."""
    described = [{"samples": len(r.t_s), "columns": list(r.columns)} for r in refs]
    return {"config": config, "device": sharding.device_name(), "engine": engine.name,
            "scene": {"path": str(scene.path), "timestep_ms": scene.dt * 1e3, "config": scene_config},
            "reference": described[0] if len(described) == 1 else described, **found}


def _diagnosed(result: Result, problem: _Problem, progress):
    """The result's fits and intervals (:func:`~axial_jax.identification.diagnostics.diagnose`), and its
    warnings of what the data do not determine or explain."""
    started = time.perf_counter()
    with progress_lib.Progress("intervals", 2, "stage", enabled=progress) as stage:
        stage.phase("compiling the fit and the Gauss–Newton intervals at the best estimate")
        diagnose(result, _diagnostics_engine(problem.engine), problem.pset, problem.base, problem.objective, stage)
        stage.close("done")
    result.warnings.extend(identifiability_notes(result))
    missed = misfit_notes(result, problem.objective)
    result.warnings.extend(missed)
    if missed:
        result.unsupported.append("the fitted twin misses the recording beyond its noise")
    result.warnings.extend(early_stop_notes(result))
    result.diagnostics_s = time.perf_counter() - started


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
