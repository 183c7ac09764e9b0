"""Rollout-steps per second against batch size: the MJX, reduced and native-MuJoCo engines.

The engines evaluate the identification's workload, the fitness of a batch of
(k, c) candidates over the first --steps steps of the paper's puncture (60 mm at
12.3 mm/s, sinusoidal rotation, prescribed motion), on the same scene in one run:
MJX and the reduced engine (:mod:`axial_jax.engines.reduced`) on the default JAX device
(compile timed apart, then --reps timed calls), the native engine on --threads CPU
threads, in a child process run first: on the CPU backend, XLA after mujoco.batch
in one process was seen to hang (see RESULTS.md). Prints and saves (result.json +
summary.md) steps/s per engine and batch, their ratios and the engines' fitness
differences.

    python benchmarks/throughput.py --batches 100,1500,15000,60000 --out results/throughput
"""

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import jax
import numpy as np
from arguments import Parser, cpu_estimate, finish, positive_ints, run_script

from axial_jax import progress, units
from axial_jax.data.signals import Signals, signals_from_command
from axial_jax.engines import rollout, sharding
from axial_jax.engines.native import NativeEngine
from axial_jax.engines.reduced import ReducedEngine
from axial_jax.errors import InputError
from axial_jax.inputs import positive_int
from axial_jax.model import drive, interaction
from axial_jax.model.fitness import Objective
from axial_jax.model.parameters import FIXED_BOXES
from axial_jax.model.scene import Scene

ENGINES = ("mjx", "reduced", "native")
JAX_ENGINES = {"mjx": rollout.MjxEngine, "reduced": ReducedEngine}


def _engines(text):
    names = text.split(",")
    for name in names:
        if name not in ENGINES:
            raise InputError(f"--engines must be a comma-separated subset of {','.join(ENGINES)}, got {name!r}")
    return names


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=positive_ints, default=[100, 1500, 15000, 60000],
                   help="batch sizes (rollouts per call), comma-separated (default 100,1500,15000,60000)")
    p.add_argument("--steps", type=positive_int, default=2000, help="timesteps per rollout (default 2000 = 2 s)")
    p.add_argument("--engines", type=_engines, default=list(ENGINES), help="mjx,reduced,native (default all three)")
    p.add_argument("--threads", type=int, default=0, help="native engine CPU threads (default 0: all)")
    p.add_argument("--reps", type=positive_int, default=2, help="timed calls per JAX-engine batch after the compile "
                   "(default 2; the best is kept)")
    p.add_argument("--seed", type=int, default=0, help="seed of the candidates (default 0)")
    p.add_argument("--out", metavar="DIR", default="results/throughput", help="result directory")
    return p


def workload(steps):
    """The scene, its configuration, the first ``steps`` steps of the paper's puncture and the base params."""
    scene = Scene()
    cfg = scene.default_config()
    cmd = drive.command(drive.Protocol(), scene.gap_mm, scene.dt)
    signals = Signals(*(None if a is None else a[:steps] for a in signals_from_command(cmd)))
    return scene, cfg, signals, interaction.make_params(cfg.tissue, cfg.friction)


def candidates(base, n, seed):
    """n (k, c) candidates uniform in the identification's box, as Params in SI."""
    rng = np.random.default_rng(seed)
    k = units.per_mm_to_per_m(rng.uniform(*FIXED_BOXES["k_N_per_mm"], n))
    c = units.per_mm_to_per_m(rng.uniform(*FIXED_BOXES["c_Ns_per_mm"], n))
    return interaction.broadcast(base, n)._replace(k=k, c=c)


def _cpu_only():
    """The child process leaves the accelerator to the parent's MJX (no device memory grab)."""
    jax.config.update("jax_platforms", "cpu")


def time_native(batches, steps, threads, seed):
    """(threads used, [(wall s, fitness) per batch]) of the native engine; run in a child process."""
    scene, cfg, signals, base = workload(steps)
    engine = NativeEngine(scene, cfg.drive, nthread=threads)
    out = []
    for n in batches:
        params = candidates(base, n, seed)
        start = time.perf_counter()
        j = engine.fitness(params, signals, Objective())
        out.append((time.perf_counter() - start, j))
    return engine.nthread, out


def time_jax(engine, params, signals, objective, reps):
    """(compile + first call s, best timed call s, fitness) of a JAX engine (MJX or reduced)."""
    start = time.perf_counter()
    j = np.asarray(engine.fitness(params, signals, objective))
    first = time.perf_counter() - start
    best = float("inf")
    for _ in range(reps):
        start = time.perf_counter()
        j = np.asarray(engine.fitness(params, signals, objective))
        best = min(best, time.perf_counter() - start)
    return first, best, j


def peak_device_memory_bytes():
    return (jax.devices()[0].memory_stats() or {}).get("peak_bytes_in_use")


def max_rel_diff(a, b):
    """The largest relative difference of fitness a from fitness b."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-12)))


def summary_table(out):
    rows = []
    for r in out["rows"]:
        fmt = lambda v, spec: "—" if v is None else format(v, spec)
        rows.append(f"| {r['batch']} | {fmt(r.get('mjx_steps_per_s'), '.3g')} | {fmt(r.get('mjx_compile_s'), '.1f')} | "
                    f"{fmt(r.get('reduced_steps_per_s'), '.3g')} | {fmt(r.get('reduced_compile_s'), '.1f')} | "
                    f"{fmt(r.get('native_steps_per_s'), '.3g')} | {fmt(r.get('ratio_mjx_over_native'), '.2f')} | "
                    f"{fmt(r.get('ratio_reduced_over_mjx'), '.3g')} | {fmt(r.get('max_rel_fitness_diff'), '.2g')} | "
                    f"{fmt(r.get('reduced_max_rel_fitness_diff'), '.2g')} | {r.get('note', '')} |\n")
    head = (f"{out['device']}; native on {out['native_threads']} CPU threads; {out['steps']} steps per rollout\n\n"
            "| batch | MJX steps/s | MJX compile (s) | reduced steps/s | reduced compile (s) | native steps/s | "
            "MJX / native | reduced / MJX | max rel. fitness diff MJX–native | max rel. fitness diff reduced–MJX "
            "| note |\n|---|---|---|---|---|---|---|---|---|---|---|\n")
    return head + "".join(rows)


def run(args):
    if args.threads < 0:
        raise InputError(f"--threads must be >= 0, got {args.threads}")
    scene, cfg, signals, base = workload(args.steps)
    steps = len(signals.t)
    per_engine = {e: sum(args.batches) * steps * (1 if e == "native" else 1 + args.reps) for e in args.engines}
    estimate = cpu_estimate("throughput", per_engine, f"batches {', '.join(map(str, args.batches))} of {steps} steps")
    if estimate:
        print(estimate, file=sys.stderr, flush=True)
    bar = progress.Progress("throughput", len(args.batches) * len(args.engines), "measurement")
    native, threads = {}, None
    if "native" in args.engines:
        bar.phase(f"native engine, batches {', '.join(map(str, args.batches))}")
        with ProcessPoolExecutor(1, multiprocessing.get_context("spawn"), _cpu_only) as pool:
            threads, timed = pool.submit(time_native, args.batches, args.steps, args.threads, args.seed).result()
        native = dict(zip(args.batches, timed))
        bar.update(len(args.batches))
    bar.running()
    engines = {name: JAX_ENGINES[name](scene, cfg.drive) for name in JAX_ENGINES if name in args.engines}
    rows = []
    for n in args.batches:
        params = candidates(base, n, args.seed)
        row, fit, notes = {"batch": n}, {}, []
        for name, engine in engines.items():
            bar.phase(f"{name}, batch {n}: compile and {args.reps} timed call(s)")
            try:
                first, best, fit[name] = time_jax(engine, params, signals, Objective(), args.reps)
                row.update({f"{name}_compile_s": first - best, f"{name}_run_s": best,
                            f"{name}_steps_per_s": n * steps / best,
                            f"{name}_peak_device_memory_bytes": peak_device_memory_bytes()})
            except jax.errors.JaxRuntimeError as e:  # out of device memory: record and go on
                notes.append(f"{name} failed: {type(e).__name__}: {str(e).splitlines()[0][:120]}")
            bar.update(1, f"{name} batch {n} done")
        if notes:
            row["note"] = "; ".join(notes)
        if n in native:
            wall, fit["native"] = native[n]
            row.update(native_run_s=wall, native_steps_per_s=n * steps / wall)
        if "mjx" in fit and "native" in fit:
            row["ratio_mjx_over_native"] = row["mjx_steps_per_s"] / row["native_steps_per_s"]
            row["max_rel_fitness_diff"] = max_rel_diff(fit["mjx"], fit["native"])
        if "mjx" in fit and "reduced" in fit:
            row["ratio_reduced_over_mjx"] = row["reduced_steps_per_s"] / row["mjx_steps_per_s"]
            row["reduced_max_rel_fitness_diff"] = max_rel_diff(fit["reduced"], fit["mjx"])
        rows.append(row)
        print({key: (f"{v:.4g}" if isinstance(v, float) else v) for key, v in row.items()}, flush=True)
    out = {
        "device": sharding.device_name(),
        "cpu_count": os.cpu_count(),
        "native_threads": threads,
        "steps": steps,
        "rows": rows,
        "command": " ".join(sys.argv),
    }
    bar.close("done")
    return finish(args, out, summary_table(out))


def main(argv=None) -> int:
    return run_script("throughput", parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
