"""Many recordings in one batched job: N synthetic insertions, each identified on its own, as rows of one batch.

Each recording is a twin puncture of its own tissue (k, c, puncture and cutting forces, tip stiffness and
friction drawn uniformly from the --spread around the scene's values) recorded by a rig with its own zero and
tare (x_mm shifted by up to ±--offset-mm, force_N by up to ±--tare-N) and sensor noise. All N are simulated as
one batched MJX servo rollout; then one swarm per recording identifies the 8 free parameters (6 of the tissue,
``contact_mm`` and ``force_bias_N`` of the rig), all N swarms as one batch of N × particles rollouts per
iteration on one device. Prints and saves (result.json + summary.md), per N: the wall time of the simulation
and of the identification (compile included), rollout-steps/s, peak device memory and host RSS, and how close
the estimates came to each recording's truth.

    python benchmarks/recordings.py --recordings 10,100,1000,10000 --out results/recordings   # on a GPU
    python benchmarks/recordings.py --recordings 4 --particles 16 --iterations 10 --depth-mm 10 --out results/rec_cpu
"""

import resource
import sys
import time
import warnings

import numpy as np
from arguments import Parser, cpu_estimate, finish, positive_ints, run_script
from repeat_stats import peak_device_memory_bytes

from axial_jax.data.reference import Reference
from axial_jax.data.signals import signals_from_command
from axial_jax.engines import choice, rollout, sharding
from axial_jax.identification import driver as identify_lib
from axial_jax.identification.config import Bounds, IdentifyConfig
from axial_jax.inputs import positive_int
from axial_jax.model import drive, parameters
from axial_jax.model.scene import Scene
from axial_jax.optim import pso

TISSUE = ("k_N_per_mm", "c_Ns_per_mm", "puncture_force_N", "cutting_force_N", "tip_stiffness_N_per_mm",
          "friction_scale")
"""The tissue's free parameters; with the rig's two, the 8 of every recording."""

RIG = ("contact_mm", "force_bias_N")


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--recordings", type=positive_ints, default=[10, 100, 1000, 10000],
                   help="comma-separated numbers of recordings N, one job each (default 10,100,1000,10000)")
    p.add_argument("--particles", type=positive_int, default=64, help="swarm size per recording (default 64)")
    p.add_argument("--iterations", type=positive_int, default=60, help="iteration cap (default 60)")
    p.add_argument("--stall", type=positive_int, default=10,
                   help="stop a recording's swarm after N iterations below 0.1 %% progress (default 10)")
    p.add_argument("--depth-mm", type=float, default=20.0, help="insertion depth, mm (default 20)")
    p.add_argument("--velocity-mm-s", type=float, default=12.3, help="insertion velocity, mm/s (default 12.3)")
    p.add_argument("--dwell-s", type=float, default=0.5, help="time recorded after the stop, s (default 0.5)")
    p.add_argument("--spread", type=float, default=0.2,
                   help="each tissue value drawn within ±this fraction of the scene's (default 0.2)")
    p.add_argument("--offset-mm", type=float, default=3.0, help="rig zero offsets within ±this, mm (default 3)")
    p.add_argument("--tare-N", type=float, default=0.05, help="force tares within ±this, N (default 0.05)")
    p.add_argument("--noise", type=float, default=0.02, help="force noise std, N (default 0.02)")
    p.add_argument("--deformation-noise", type=float, default=0.01, help="deformation noise std, mm (default 0.01)")
    p.add_argument("--engine", choices=("auto", "mjx", "reduced"), default="auto",
                   help="engine of the swarms' rollouts (default auto: the exact reduced engine); the recordings "
                        "are always simulated by MJX")
    p.add_argument("--seed", type=int, default=0, help="seed of the tissues, offsets, noise and swarms (default 0)")
    p.add_argument("--out", metavar="DIR", default="results/recordings", help="result directory")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def protocol(args) -> drive.Protocol:
    """Every recording's insertion: a direct puncture at --velocity-mm-s to --depth-mm, then --dwell-s."""
    return drive.Protocol(args.depth_mm, args.velocity_mm_s, rotation=False, dwell_s=args.dwell_s)


def draw(n, scene, cfg, args, rng):
    """(truth (n, 8) in the order TISSUE + RIG, the n recordings), simulated as one MJX batch."""
    values = parameters.values(cfg, scene.gap_mm)
    nominal = np.array([values[name] for name in TISSUE])
    tissue = nominal * rng.uniform(1 - args.spread, 1 + args.spread, (n, len(TISSUE)))
    tissue[:, 3] = np.minimum(tissue[:, 3], 0.8 * tissue[:, 2])  # cutting below puncture
    offset = rng.uniform(-args.offset_mm, args.offset_mm, n)
    tare = rng.uniform(-args.tare_N, args.tare_N, n)
    signals = signals_from_command(drive.command(protocol(args), scene.gap_mm, scene.dt))
    base = parameters.base_params(cfg, scene.gap_mm)
    params = parameters.apply(TISSUE, scene.gap_mm, base, tissue.astype(np.float32))
    tr = rollout.MjxEngine(scene, cfg.drive).traces(params, signals)
    force = tr.force_N + tare[:, None] + rng.normal(0.0, args.noise, tr.force_N.shape)
    deformation = tr.deformation_mm + rng.normal(0.0, args.deformation_noise, tr.force_N.shape)
    refs = [Reference(t_s=tr.t_s[i].astype(float), x_mm=tr.x_mm[i].astype(float) - offset[i],
                      force_N=force[i].astype(float), deformation_mm=deformation[i].astype(float),
                      theta_deg=tr.theta_deg[i].astype(float)) for i in range(n)]
    truth = np.column_stack([tissue, scene.gap_mm - offset, tare])
    return truth, refs


def accuracy(result, truth) -> dict:
    """How close each recording's estimate is to its truth: median and 90th percentile of the relative error of
    every tissue parameter (%), of the contact (mm) and the tare (N)."""
    best = np.stack([result.row_best(r) for r in range(truth.shape[0])])
    out = {}
    for i, name in enumerate(TISSUE):
        err = 100 * np.abs(best[:, i] / truth[:, i] - 1)
        out[f"{name}_error_percent"] = {"median": float(np.median(err)), "p90": float(np.percentile(err, 90))}
    for i, (name, unit) in enumerate(zip(RIG, ("mm", "N")), start=len(TISSUE)):
        err = np.abs(best[:, i] - truth[:, i])
        out[f"{name}_error_{unit}"] = {"median": float(np.median(err)), "p90": float(np.percentile(err, 90))}
    return out


def one(n, scene, cfg, engine, args) -> dict:
    """Simulate and identify N recordings; the figures of one job."""
    rng = np.random.default_rng(args.seed)
    started = time.perf_counter()
    truth, refs = draw(n, scene, cfg, args, rng)
    simulate_s = time.perf_counter() - started
    config = IdentifyConfig(
        pso=pso.PSOConfig(n_particles=args.particles, max_iterations=args.iterations, fit_target=0.0,
                          stall_iterations=args.stall),
        fit=TISSUE + RIG, seed=args.seed, diagnostics=False,
        bounds=Bounds(contact_mm=(scene.gap_mm - args.offset_mm - 1.0,
                                               scene.gap_mm + args.offset_mm + 1.0)))
    started = time.perf_counter()
    with warnings.catch_warnings():  # they are the result's, in result.json
        warnings.simplefilter("ignore", UserWarning)
        result = identify_lib.identify(refs, scene, cfg, config, engine=engine, progress=not args.quiet)
    identify_s = time.perf_counter() - started
    stops = {r: result.stop_reason.count(r) for r in dict.fromkeys(result.stop_reason)}
    return {
        "recordings": n,
        "steps_per_recording": len(refs[0].t_s),
        "simulate_s": simulate_s,
        "identify_s": identify_s,
        "compile_s": result.compile_s,
        "iterations_run": int(result.history_fitness.shape[0]),
        "stop_reasons": stops,
        "rollout_steps": result.rollout_steps,
        "rollout_steps_per_s": result.rollout_steps / max(identify_s - result.compile_s, 1e-9),
        "peak_device_memory_bytes": peak_device_memory_bytes(),
        "peak_host_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "accuracy": accuracy(result, truth),
        "warnings": result.warnings,
    }


def summary_table(out) -> str:
    head = ("| N | steps | simulate (s) | identify (s) | compile (s) | iterations | rollout-steps/s | "
            "peak device (GiB) | peak RSS (GiB) | k error median / p90 (%) | contact error median (mm) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|\n")
    rows = []
    for r in out["jobs"]:
        mem = r["peak_device_memory_bytes"]
        k, contact = r["accuracy"]["k_N_per_mm_error_percent"], r["accuracy"]["contact_mm_error_mm"]
        rows.append(f"| {r['recordings']} | {r['steps_per_recording']} | {r['simulate_s']:.2f} | "
                    f"{r['identify_s']:.2f} | {r['compile_s']:.2f} | {r['iterations_run']} | "
                    f"{r['rollout_steps_per_s']:.4g} | {'n/a' if mem is None else f'{mem / 2**30:.2f}'} | "
                    f"{r['peak_host_rss_bytes'] / 2**30:.2f} | {k['median']:.2f} / {k['p90']:.2f} | "
                    f"{contact['median']:.3f} |\n")
    return f"device: {out['device']}, engine: {out['engine']}\n\n" + head + "".join(rows)


def run(args):
    scene = Scene()
    cfg = scene.default_config()
    engine = choice.engine(args.engine, scene, cfg.drive)
    device = sharding.device_name()
    steps = drive.steps(protocol(args), scene.gap_mm, scene.dt) * sum(args.recordings)
    work = {"mjx": steps}  # the recordings' simulation, then at most every swarm's every iteration
    work[engine.name] = work.get(engine.name, 0) + steps * args.particles * args.iterations
    estimate = cpu_estimate("recordings", work,
                            f"N = {', '.join(map(str, args.recordings))} recordings × {args.particles} particles")
    if estimate:
        print(estimate, file=sys.stderr)
    jobs = [one(n, scene, cfg, engine, args) for n in args.recordings]
    out = {"device": device, "engine": engine.name, "jobs": jobs, "config": vars(args), "command": " ".join(sys.argv)}
    return finish(args, out, summary_table(out))


def main(argv=None) -> int:
    return run_script("recordings", parser, run, argv, compile_cache=True)


if __name__ == "__main__":
    sys.exit(main())
