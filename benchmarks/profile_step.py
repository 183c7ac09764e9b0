"""Where the time of the identification goes: the MJX step's kernels, their stages, the reference.

On the identification's workload (the prescribed-motion fitness of --batch (k, c)
candidates over the first --steps steps of the paper's puncture), on the default
JAX device:

* per engine variant (the MJX engine's lean step with its constant-inverse solves, the lean
  step with MJX's solves (``constant_solves=False``), the generic ``mjx.forward`` step, scan
  unrolls of the lean step, the reduced engine): compile s, run s (best of --reps),
  rollout-steps/s and the kernels XLA launches per step (the non-trivial
  instructions of the compiled time loop's body over the unroll);
* a profile (``jax.profiler`` trace, --trace-steps steps) of those three MJX steps
  (lean, lean with MJX's solves, generic): device time per stage of the step (the named scopes of
  :mod:`axial_jax.engines.rollout`: interaction, kinematics, ..., sensor_acc, objective,
  euler), the device-busy share of the wall time (the rest is launch gaps and the
  host), per step;
* the single reference rollout (servo mode, recorded, batch 1, the whole
  puncture) on the accelerator, on the host CPU through JAX, and natively.

    python benchmarks/profile_step.py --out results/profile_step
"""

import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

import jax
import numpy as np

from axial_jax.data.signals import Signals, signals_from_command
from axial_jax.engines import rollout, sharding
from axial_jax.engines.native import NativeEngine
from axial_jax.engines.reduced import ReducedEngine
from axial_jax.inputs import positive_int
from axial_jax.model import drive, interaction
from axial_jax.model.fitness import Objective

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from arguments import Parser, finish, positive_ints, run_script  # noqa: E402
from throughput import candidates, time_jax, workload  # noqa: E402

TRIVIAL = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast", "copy-start", "copy-done",
           "after-all", "partition-id", "replica-id"}


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=positive_int, default=15000, help="rollouts per call (default 15000)")
    p.add_argument("--steps", type=positive_int, default=2000, help="timesteps per rollout (default 2000)")
    p.add_argument("--unrolls", type=positive_ints, default=[2, 4, 8],
                   help="scan unrolls of the lean step to time (default 2,4,8)")
    p.add_argument("--trace-steps", type=positive_int, default=200, help="timesteps of the profiled call "
                   "(default 200)")
    p.add_argument("--reps", type=positive_int, default=3, help="timed calls after the compile (default 3)")
    p.add_argument("--no-reference", action="store_true", help="skip the reference-rollout timings")
    p.add_argument("--out", metavar="DIR", default="results/profile_step", help="result directory")
    return p


MJX_STEPS = (("MJX lean step (engine default)", {}),
             ("MJX lean step, MJX's solves (constant_solves=False)", {"constant_solves": False}),
             ("MJX generic step (mjx.forward)", {"lean": False}))
"""The MJX steps timed and profiled: (name, MjxEngine keyword arguments); the first is the baseline
of the fitness differences."""

SCOPES = ("interaction", "kinematics", "com_pos", "transmission", "sensor_pos", "actuator_velocity", "com_vel",
          "passive", "fwd_actuation", "fwd_acceleration", "fwd_position", "fwd_velocity", "solve", "sensor_acc",
          "objective", "euler")


def stage_of(op_name: str) -> str:
    """The deepest step stage named in an HLO op's scope path ("scan and carry" for none)."""
    parts = op_name.split("/")
    for part in reversed(parts):
        if part in SCOPES:
            return part
    return "scan and carry"


def stages_of(hlo: str) -> dict:
    """Each instruction's step stage; a fusion's is the stage most of its fused instructions name."""
    own, calls, bodies = {}, {}, {}
    current = None
    for line in hlo.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if head:
            current = head.group(1)
            bodies[current] = []
            continue
        inst = re.match(r"^\s*(?:ROOT )?%?([\w.\-]+) = ", line)
        if not inst or current is None:
            continue
        name = inst.group(1)
        meta = re.search(r'op_name="([^"]+)"', line)
        own[name] = stage_of(meta.group(1)) if meta else "scan and carry"
        bodies[current].append(name)
        called = re.search(r"calls=%?([\w.\-]+)", line)
        if called:
            calls[name] = called.group(1)
    out = dict(own)
    for name, body in calls.items():
        named = [own[i] for i in bodies.get(body, []) if own[i] != "scan and carry"]
        if named:
            out[name] = collections.Counter(named).most_common(1)[0][0]
    return out


def profile(engine, params, signals, where):
    """Device time per stage of one fitness call, from a ``jax.profiler`` trace, and the busy share."""
    objective = Objective()
    np.asarray(engine.fitness(params, signals, objective))
    compiled = next(iter(engine._compiled.values()))
    n = interaction.batch_size(params)
    hlo = compiled.lower(interaction.broadcast(params, n), engine.inputs(signals), None).compile().as_text()
    stage = stages_of(hlo)
    with jax.profiler.trace(where, create_perfetto_trace=True):
        start = time.perf_counter()
        np.asarray(engine.fitness(params, signals, objective))
        wall = time.perf_counter() - start
    path = max(glob.glob(f"{where}/**/perfetto_trace.json.gz", recursive=True), key=os.path.getmtime)
    with gzip.open(path) as f:
        trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    per_module = collections.defaultdict(collections.Counter)
    for e in events:
        args = e.get("args") or {}
        if "hlo_op" in args and "dur" in e:
            per_module[args.get("hlo_module", "")][args["hlo_op"]] += e["dur"]
    ops = max(per_module.values(), key=lambda c: sum(c.values()))  # the fitness program's kernels
    stages = collections.Counter()
    for op, us in ops.items():
        stages[stage.get(op, "scan and carry")] += us
    steps = len(signals.t)
    busy = sum(stages.values()) * 1e-6
    return {"wall_s": wall, "device_busy_s": busy, "busy_share": busy / wall,
            "us_per_step": {k: v / steps for k, v in stages.most_common()}}


def loop_kernels(hlo: str, unroll: int) -> float:
    """Kernels per timestep: non-trivial instructions of the largest while body in compiled HLO text."""
    bodies = re.findall(r"body=%?([\w.\-]+)", hlo)
    counts = []
    for name in set(bodies):
        match = re.search(r"^%?" + re.escape(name) + r" .*?\{\n(.*?)\n\}", hlo, re.S | re.M)
        if not match:
            continue
        ops = re.findall(r"=\s*[\w\[\]{}:,\s.()/*-]*?\s([a-z][\w-]*)\(", match.group(1))
        counts.append(sum(op not in TRIVIAL for op in ops))
    return max(counts) / unroll if counts else float("nan")


def time_fitness(engine, params, signals, reps, unroll=1):
    """(compile s, best run s, kernels per step, fitness) of one engine's fitness call."""
    first, best, j = time_jax(engine, params, signals, Objective(), reps)
    compiled = next(iter(engine._compiled.values()))
    n = interaction.batch_size(params)
    hlo = compiled.lower(interaction.broadcast(params, n), engine.inputs(signals), None).compile().as_text()
    return first - best, best, loop_kernels(hlo, unroll), j


def variant_rows(scene, cfg, params, signals, args):
    """The lean step (with and without its constant-inverse solves) and the generic MJX step, the
    lean step unrolled, the reduced engine; their fitness differences from the first."""
    steps, rows, fits = len(signals.t), [], {}
    variants = [(name, lambda kw=kw: rollout.MjxEngine(scene, cfg.drive, **kw), 1) for name, kw in MJX_STEPS]
    variants += [(f"MJX lean, unroll {u}", lambda u=u: rollout.MjxEngine(scene, cfg.drive, unroll=u), u)
                 for u in args.unrolls]
    variants += [("reduced engine", lambda: ReducedEngine(scene, cfg.drive), 1)]
    for name, make, unroll in variants:
        compile_s, run_s, kernels, fits[name] = time_fitness(make(), params, signals, args.reps, unroll)
        r = {"variant": name, "compile_s": compile_s, "run_s": run_s, "steps_per_s": args.batch * steps / run_s,
             "us_per_step": 1e6 * run_s / steps, "kernels_per_step": kernels}
        print({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()}, flush=True)
        rows.append(r)
    rel = lambda a, b: float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-12)))
    lean = fits[variants[0][0]]
    return rows, {name: rel(j, lean) for name, j in fits.items() if name != variants[0][0]}


def reference_rows(scene, cfg):
    """Wall time of the single servo reference rollout (the whole puncture), per place it can run."""
    cmd = drive.command(drive.Protocol(), scene.gap_mm, scene.dt)
    signals = signals_from_command(cmd)
    params = interaction.make_params(cfg.tissue, cfg.friction)
    rows = []

    def row(name, make, device=None):
        with jax.default_device(device) if device is not None else _nothing():
            engine = make()
            start = time.perf_counter()
            first = engine.traces(params, signals)
            cold = time.perf_counter() - start
            start = time.perf_counter()
            engine.traces(params, signals)
            warm = time.perf_counter() - start
        r = {"reference": name, "first_call_s": cold, "warm_call_s": warm, "steps": len(signals.t),
             "force_end_N": float(first.force_N[0, -1])}
        print({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items()}, flush=True)
        rows.append(r)

    row(f"MJX lean on {jax.devices()[0].platform}", lambda: rollout.MjxEngine(scene, cfg.drive))
    row(f"MJX generic on {jax.devices()[0].platform}", lambda: rollout.MjxEngine(scene, cfg.drive, lean=False))
    row(f"MJX lean, unroll 4, on {jax.devices()[0].platform}", lambda: rollout.MjxEngine(scene, cfg.drive, unroll=4))
    if jax.devices()[0].platform != "cpu":
        row("MJX lean on the host CPU", lambda: rollout.MjxEngine(scene, cfg.drive), jax.devices("cpu")[0])
    row("native MuJoCo (C)", lambda: NativeEngine(scene, cfg.drive))
    return rows


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def summary_table(out):
    head = (f"{out['device']}; batch {out['batch']} × {out['steps']} steps\n\n"
            "| variant | compile (s) | run (s) | µs per step | rollout-steps/s | kernels per step |\n"
            "|---|---|---|---|---|---|\n")
    body = "".join(f"| {r['variant']} | {r['compile_s']:.1f} | {r['run_s']:.3f} | {r['us_per_step']:.1f} | "
                   f"{r['steps_per_s']:.3g} | {r['kernels_per_step']:.0f} |\n" for r in out["stages"])
    ref = "".join(f"| {r['reference']} | {r['first_call_s']:.2f} | {r['warm_call_s']:.2f} | {r['force_end_N']:.4f} |\n"
                  for r in out["reference"])
    if ref:
        ref = ("\n| reference rollout (8,006 steps, batch 1) | first call (s) | warm call (s) | final force (N) |\n"
               "|---|---|---|---|\n" + ref)
    diffs = ("\nmax rel. fitness difference from the lean step: "
             + "; ".join(f"{k} {v:.2g}" for k, v in out["fitness_diffs"].items()) + "\n")
    prof = ""
    for name, p in out["profile"].items():
        prof += (f"\n{name}, {out['trace_steps']} steps traced: wall {p['wall_s']:.3f} s, device busy "
                 f"{p['device_busy_s']:.3f} s ({100 * p['busy_share']:.0f} %)\n\n| stage | device µs per step |\n"
                 "|---|---|\n" + "".join(f"| {k} | {v:.2f} |\n" for k, v in p["us_per_step"].items()))
    return head + body + diffs + prof + ref


def run(args):
    scene, cfg, signals, base = workload(args.steps)
    params = candidates(base, args.batch, 0)
    variants, diffs = variant_rows(scene, cfg, params, signals, args)
    short = Signals(*(None if a is None else a[:args.trace_steps] for a in signals))
    prof = {}
    with tempfile.TemporaryDirectory() as where:
        for i, (name, kw) in enumerate(MJX_STEPS):
            try:
                prof[name] = profile(rollout.MjxEngine(scene, cfg.drive, **kw), params, short, f"{where}/{i}")
            except Exception as e:  # a profiler that cannot trace here (no CUPTI): say so, keep the timings
                print(f"profile of {name} failed: {type(e).__name__}: {e}", file=sys.stderr)
    out = {"device": sharding.device_name(), "batch": args.batch, "steps": len(signals.t), "stages": variants,
           "fitness_diffs": diffs, "trace_steps": len(short.t), "profile": prof,
           "reference": [] if args.no_reference else reference_rows(scene, cfg), "command": " ".join(sys.argv)}
    return finish(args, out, summary_table(out))


def main(argv=None) -> int:
    return run_script("profile_step", parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
