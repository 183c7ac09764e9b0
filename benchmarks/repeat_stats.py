"""The paper's identification as one batched job: repeat statistics of (k, c) (paper §4, Fig. 7).

R repeats × m particles of the adaptive PSO + Levy swarm (paper: 150 × 100, Iter 100,
Fit 0.1) identify (k, c) against a noise-free twin reference made with the paper's
values (k = 2.165 N/mm, c = 0.754 N·s/mm; 60 mm at 12.3 mm/s, sinusoidal rotation).
Prints and saves (result.json + summary.md) the mean, std, min and max of k and c
over the repeats, the iterations to convergence and the fraction converged, the
reference, compile and run times, rollout-steps per second and the peak device
memory; figures: best fitness vs iteration for every repeat (Fig. 7a) and the
repeats' (k, c) around their mean (Fig. 7c). The swarm's step compiles while the reference
runs (another thread). Smaller --repeats/--particles/--depth run it on a CPU.

    python benchmarks/repeat_stats.py --out results/repeat_stats
"""

import dataclasses
import resource
import sys
import time

import numpy as np
from arguments import Parser, cpu_estimate, finish, run_script

from axial_jax.engines import reduced, rollout, sharding, twin
from axial_jax.errors import InputError
from axial_jax.identification import driver as identify_lib
from axial_jax.identification.config import IdentifyConfig
from axial_jax.inputs import positive_int
from axial_jax.model import drive, parameters
from axial_jax.model.scene import Scene
from axial_jax.optim import pso
from axial_jax.output import plots


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=positive_int, default=150, help="independent identifications (default 150)")
    p.add_argument("--particles", type=positive_int, default=100, help="swarm size m (default 100)")
    p.add_argument("--iterations", type=positive_int, default=100, help="iteration cap Iter (default 100)")
    p.add_argument("--fit-target", type=float, default=0.1, help="stop a repeat at best fitness J <= this "
                   "(default 0.1; ITAE with scales 1 N and 1 mm)")
    p.add_argument("--depth-mm", type=float, default=60.0, help="insertion depth, mm (default 60)")
    p.add_argument("--velocity-mm-s", type=float, default=12.3, help="insertion velocity, mm/s (default 12.3)")
    p.add_argument("--dwell-s", type=float, default=drive.Protocol().dwell_s,
                   help=f"time simulated after the stop, s (default {drive.Protocol().dwell_s})")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    p.add_argument("--engine", choices=("mjx", "reduced"), default="mjx",
                   help="engine of the swarm's rollouts (the twin reference is always MJX; default mjx)")
    p.add_argument("--noise", type=float, default=0.0, help="force noise of the reference, N (default 0)")
    p.add_argument("--deformation-noise", type=float, default=0.0,
                   help="deformation noise of the reference, mm (default 0)")
    p.add_argument("--stall", type=int, default=0,
                   help="stall rule: stop a repeat after N iterations below 0.1 %% progress (default 0: off, "
                        "the paper's rule only)")
    p.add_argument("--fit", default="k_N_per_mm,c_Ns_per_mm",
                   help="free parameters (default k_N_per_mm,c_Ns_per_mm); the reference's truth of the others "
                        "is the scene's")
    p.add_argument("--out", metavar="DIR", default="results/repeat_stats", help="result directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def peak_device_memory_bytes():
    """Peak bytes in use on the default JAX device, or None where the backend does not say (CPU)."""
    import jax

    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")


def stats(values):
    values = np.asarray(values, float)
    return {"mean": float(values.mean()), "std": float(values.std()), "min": float(values.min()),
            "max": float(values.max())}


def summary_table(out):
    """The headline numbers as a Markdown table."""
    k, c = out["k_N_per_mm"], out["c_Ns_per_mm"]
    it = out["iterations"]
    mem = out["peak_device_memory_bytes"]
    rows = [
        ("device", out["device"]),
        ("engine", out["engine"]),
        ("stop reasons", ", ".join(f"{k} {v}" for k, v in out["stop_reasons"].items())),
        ("repeats × particles", f"{out['repeats']} × {out['particles']}"),
        ("k mean ± std (N/mm)", f"{k['mean']:.4f} ± {k['std']:.4f} (error {out['k_error_percent']:+.3f} %)"),
        ("k min / max (N/mm)", f"{k['min']:.4f} / {k['max']:.4f}"),
        ("c mean ± std (N·s/mm)", f"{c['mean']:.4f} ± {c['std']:.4f} (error {out['c_error_percent']:+.3f} %)"),
        ("c min / max (N·s/mm)", f"{c['min']:.4f} / {c['max']:.4f}"),
        ("converged fraction", f"{out['converged_fraction']:.3f}"),
        ("iterations min / median / max", f"{it['min']} / {it['median']:g} / {it['max']}"),
        ("iterations run (batch)", f"{out['iterations_run']}"),
        ("reference time (s)", f"{out['reference_s']:.2f}"),
        ("compile time (s)", f"{out['compile_s']:.2f}"),
        ("compile time while the reference ran (s)", f"{out['compile_ahead_s']:.2f}"),
        ("run time (s)", f"{out['run_s']:.2f}"),
        ("total wall (s)", f"{out['total_s']:.2f}"),
        ("rollout-steps", f"{out['rollout_steps']:.4g}"),
        ("rollout-steps/s (run)", f"{out['rollout_steps_per_s']:.4g}"),
        ("peak device memory (GiB)", "n/a" if mem is None else f"{mem / 2**30:.3f}"),
        ("peak host RSS (GiB)", f"{out['peak_host_rss_bytes'] / 2**30:.3f}"),
    ]
    return "| quantity | value |\n|---|---|\n" + "".join(f"| {a} | {b} |\n" for a, b in rows)


def run(args):
    if not 0 < args.fit_target < float("inf"):
        raise InputError(f"--fit-target must be a positive finite number, got {args.fit_target}")
    protocol = drive.Protocol(depth_mm=args.depth_mm, velocity_mm_s=args.velocity_mm_s, rotation=True,
                              dwell_s=args.dwell_s)
    config = IdentifyConfig(
        pso=pso.PSOConfig(n_particles=args.particles, max_iterations=args.iterations, fit_target=args.fit_target,
                          stall_iterations=args.stall or None),
        fit=args.fit, repeats=args.repeats, seed=args.seed, diagnostics=False)
    start = time.perf_counter()
    scene = Scene()
    scene_cfg = scene.default_config()
    truth_cfg = dataclasses.replace(scene_cfg, tissue=dataclasses.replace(scene_cfg.tissue, **parameters.PAPER_TRUTH))
    engine = (reduced.ReducedEngine if args.engine == "reduced" else rollout.MjxEngine)(scene, scene_cfg.drive)
    reference_s = []

    def record():
        started = time.perf_counter()
        ref = twin.simulate(scene, truth_cfg, protocol, args.noise, args.deformation_noise, args.seed)
        reference_s.append(time.perf_counter() - started)
        return ref

    steps = drive.steps(protocol, scene.gap_mm, scene.dt)
    estimate = cpu_estimate("repeat_stats", {args.engine: args.repeats * args.particles * steps * args.iterations},
                            f"{args.repeats} × {args.particles} rollouts of {steps} steps on {args.engine}, up to "
                            f"{args.iterations} iterations; --engine reduced or --repeats 5 --particles 20 "
                            "--depth-mm 20 size it for a CPU")
    if estimate:
        print(estimate, file=sys.stderr, flush=True)
    result = identify_lib.identify_recording(record, steps, scene, scene_cfg, config, engine=engine,
                                             progress=not args.quiet)
    total_s = time.perf_counter() - start

    iterations = np.asarray(result.iterations)
    values, counts = np.unique(iterations, return_counts=True)
    out = {
        "device": sharding.device_name(),
        "engine": args.engine,
        "fit": list(result.names),
        "noise": {"force_N": args.noise, "deformation_mm": args.deformation_noise},
        "stop_reasons": result.stop_counts(),
        "repeats": args.repeats,
        "particles": args.particles,
        "protocol": protocol,
        "truth": parameters.PAPER_TRUTH,
        "k_N_per_mm": stats(result.k_N_per_mm),
        "c_Ns_per_mm": stats(result.c_Ns_per_mm),
        "k_error_percent": 100 * (result.k_mean / parameters.PAPER_TRUTH["k_N_per_mm"] - 1),
        "c_error_percent": 100 * (result.c_mean / parameters.PAPER_TRUTH["c_Ns_per_mm"] - 1),
        "converged_fraction": float(np.mean(result.converged)),
        "iterations": {"min": int(iterations.min()), "median": float(np.median(iterations)),
                       "max": int(iterations.max()), "histogram": dict(zip(values.tolist(), counts.tolist()))},
        "iterations_run": int(result.history_fitness.shape[0]),
        "reference_s": reference_s[0],
        "compile_s": result.compile_s,
        "compile_ahead_s": result.compile_ahead_s,
        "run_s": result.wall_s - result.compile_s,
        "total_s": total_s,
        "rollout_steps": result.rollout_steps,
        "rollout_steps_per_s": result.rollout_steps / max(result.wall_s - result.compile_s, 1e-9),
        "peak_device_memory_bytes": peak_device_memory_bytes(),
        "peak_host_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "per_repeat": {"k_N_per_mm": result.k_N_per_mm, "c_Ns_per_mm": result.c_Ns_per_mm,
                       "fitness": result.fitness, "iterations": iterations, "converged": result.converged},
        "warnings": result.warnings,
        "config": config,
        "command": " ".join(sys.argv),
    }
    table = summary_table(out)
    figures = {"convergence.png": plots.convergence(result.history_fitness, result.target),
               "scatter.png": plots.scatter(result.k_N_per_mm, result.c_Ns_per_mm, parameters.PAPER_TRUTH)}
    history = {"history.npz": {"best_fitness": result.history_fitness, "best_k_N_per_mm": result.history_k,
                               "best_c_Ns_per_mm": result.history_c}}
    return finish(args, out, table, history, figures)


def main(argv=None) -> int:
    return run_script("repeat_stats", parser, run, argv, compile_cache=True)


if __name__ == "__main__":
    sys.exit(main())
