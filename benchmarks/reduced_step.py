"""The reduced engine's cost per rollout-step on the host CPU, in one tree or interleaved across several.

The patients' identification workload of ``compensate --mode patient``: one swarm step's fitness of
``--swarms`` rows × ``--particles`` candidates (k, c, friction_scale in the unit cube, each row its
own recording on one grid), the reduced engine's fused scan over ``--steps`` steps of a ramp to
``--depth`` mm at 12.3 mm/s with the sinusoidal rotation. The same call in every tree (the old flat
module layout of 767a205 and the present one), each in its own process, the trees interleaved
(A, B, A, B, ...) for ``--rounds`` rounds; prints each tree's compile s and best-of-``--reps``
call s, ns per rollout-step, and the ratios to the first; ``--unrolls`` runs each tree at each number of
timesteps per scan iteration, ``--device default`` on JAX's default backend (an accelerator).

    python benchmarks/reduced_step.py --trees /tmp/base767,. --rounds 2
    python benchmarks/reduced_step.py --device default --unrolls 1,4,16 --swarms 10 --particles 100
"""

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time


def _child(args):
    import contextlib
    import importlib
    import inspect

    import jax
    import numpy as np

    def mod(new, old):
        try:
            return importlib.import_module(new)
        except ImportError:
            return importlib.import_module(old)

    scene_lib = mod("axial_jax.model.scene", "axial_jax.scene")
    reduced = mod("axial_jax.engines.reduced", "axial_jax.reduced")
    sharding = mod("axial_jax.engines.sharding", "axial_jax.sharding")
    params_lib = mod("axial_jax.model.parameters", "axial_jax.parameters")
    fitness = mod("axial_jax.model.fitness", "axial_jax.fitness")
    signals = mod("axial_jax.data.signals", "axial_jax.signals")
    rollout = mod("axial_jax.engines.rollout", "axial_jax.rollout")

    scene = scene_lib.Scene()
    cfg = scene.default_config()
    accelerator = args.device == "default"
    with contextlib.nullcontext() if accelerator else sharding.on_host():
        devices = None if accelerator else jax.devices("cpu")[:args.devices] or sharding.host_devices()
        # every unroll named, 1 too (a tree's default may unroll on an accelerator); older trees have none
        takes_unroll = "unroll" in inspect.signature(reduced.ReducedEngine).parameters
        if args.unroll > 1 and not takes_unroll:
            raise SystemExit(f"this tree's reduced engine has no unroll (asked for {args.unroll})")
        unrolled = {"unroll": args.unroll} if takes_unroll else {}
        engine = reduced.ReducedEngine(scene, cfg.drive, devices=devices, **unrolled)
        pset = params_lib.choose(cfg, scene.gap_mm, ("k_N_per_mm", "c_Ns_per_mm", "friction_scale"))
        n, dt = args.steps, scene.dt
        t = np.arange(n) * dt
        x = np.minimum(12.3e-3 * t, (scene.gap_mm + args.depth) * 1e-3)  # the recorded feed, contact at gap
        theta = np.sin(2 * np.pi * 0.5 * t)
        rng = np.random.default_rng(0)
        rows = args.swarms
        force = rng.normal(0, 0.05, (rows, n))
        sig = signals.Signals(t, np.stack([x] * rows), np.stack([theta] * rows), force, np.zeros((rows, n)),
                              np.full((rows, n), dt))
        xs = engine.inputs(sig)
        box = pset.box(xs[0].dtype)
        base = params_lib.base_params(cfg, scene.gap_mm)
        one = rollout.CandidateFitness(engine, fitness.Objective(), pset.free, pset.gap_mm)

        def f(c, xs, base, box):
            per = c.reshape(rows, -1, c.shape[-1])
            return jax.vmap(one, in_axes=(0, 0, None, None))(per, xs, base, box).reshape(-1)

        cands = jax.device_put(rng.uniform(0, 1, (rows * args.particles, pset.size)).astype(np.float32))
        start = time.perf_counter()
        compiled = jax.jit(f).lower(cands, xs, base, box).compile()
        compile_s = time.perf_counter() - start
        if args.hlo:
            with open(args.hlo, "w") as out:
                out.write(compiled.as_text())
        times, out = [], None
        for _ in range(args.reps):
            start = time.perf_counter()
            out = np.asarray(compiled(cands, xs, base, box))
            times.append(time.perf_counter() - start)
    best = min(times)
    print(json.dumps({"device": str(jax.devices()[0]) if accelerator else "host cpu", "compile_s": compile_s,
                      "call_s": best, "calls_s": times,
                      "ns_per_rollout_step": best / (rows * args.particles * n) * 1e9,
                      "fitness_head": [float(v) for v in out[:4]], "fitness_sum": float(np.sum(out.astype(np.float64))),
                      "fitness_hash": hashlib.sha1(out.tobytes()).hexdigest()[:12]}))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trees", default=".", help="comma-separated trees (default this one); ratios to the first")
    p.add_argument("--rounds", type=int, default=2, help="interleaved rounds (default 2)")
    p.add_argument("--swarms", type=int, default=10)
    p.add_argument("--particles", type=int, default=40)
    p.add_argument("--steps", type=int, default=12000)
    p.add_argument("--depth", type=float, default=80.0)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--unrolls", default="1", help="timesteps per scan iteration, comma-separated: each tree runs "
                   "each (default 1)")
    p.add_argument("--device", choices=("host", "default"), default="host",
                   help="host: the host CPU's devices, as a patient identification on a CPU runs (default); "
                        "default: JAX's default backend (an accelerator where there is one)")
    p.add_argument("--hlo", default="", help=argparse.SUPPRESS)
    p.add_argument("--unroll", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--devices", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        return _child(args)
    runs = [(os.path.abspath(t), int(u)) for t in args.trees.split(",") for u in args.unrolls.split(",")]
    rows = {run: [] for run in runs}
    for r in range(args.rounds):
        for tree, unroll in runs:
            path = os.pathsep.join(p for p in (tree, os.environ.get("PYTHONPATH")) if p)  # the tree first
            env = dict(os.environ, PYTHONPATH=path, JAX_COMPILATION_CACHE_DIR="", AXIAL_JAX_CACHE="")
            child = [sys.executable, os.path.abspath(__file__), "--child", "--swarms", str(args.swarms),
                     "--particles", str(args.particles), "--steps", str(args.steps), "--depth", str(args.depth),
                     "--reps", str(args.reps), "--unroll", str(unroll), "--device", args.device]
            done = subprocess.run(child, cwd=tree, env=env, capture_output=True, text=True, check=True)
            row = json.loads(done.stdout.strip().splitlines()[-1])
            rows[(tree, unroll)].append(row)
            print(f"round {r} {tree} unroll {unroll} on {row['device']}: compile {row['compile_s']:.2f} s, call "
                  f"{row['call_s']:.3f} s ({', '.join(f'{v:.3f}' for v in row['calls_s'])}), "
                  f"{row['ns_per_rollout_step']:.1f} ns per rollout-step; fitness {row['fitness_hash']} "
                  f"{row['fitness_head']}", flush=True)
    first = runs[0]
    for run in runs[1:]:
        ratios = [b["call_s"] / a["call_s"] for a, b in zip(rows[first], rows[run])]
        print(f"{run[0]} unroll {run[1]} / {first[0]} unroll {first[1]}: call ratio per round "
              f"{', '.join(f'{v:.2f}' for v in ratios)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
