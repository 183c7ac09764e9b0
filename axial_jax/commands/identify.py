"""``axial-jax identify``: (k, c) of the Kelvin tissue from a reference puncture."""

import dataclasses

import numpy as np

from axial_jax import identify as identify_lib
from axial_jax import plots, polish, pso, results, rollout
from axial_jax.commands import common
from axial_jax.commands import tissue as tissue_identify
from axial_jax.commands import simulate
from axial_jax.commands.simulate import add_protocol
from axial_jax.fitness import Objective

PSO_FLAGS = {"particles": "n_particles", "iterations": "max_iterations", "fit_target": "fit_target",
             "levy_beta": "levy_beta", "levy_alpha0": "levy_alpha0"}


def register(sub):
    p = sub.add_parser("identify", help="identify k and c with the adaptive PSO + Levy swarm",
                       description="Identify the tissue's Kelvin coefficients k (N/mm) and c (N·s/mm). "
                       "Without --reference, against a twin reference made with the paper's values "
                       "(k = 2.165 N/mm, c = 0.754 N·s/mm) under the paper's settings.")
    p.add_argument("--reference", metavar="FILE.csv", default=None,
                   help="recorded puncture: columns t_s,x_mm,force_N[,deformation_mm,theta_deg]; "
                        "default: a noise-free twin reference with the paper's values")
    p.add_argument("--repeats", type=common.positive_int, default=None,
                   help="independent identifications, run as one batch (default 1; paper 150)")
    p.add_argument("--particles", type=common.positive_int, default=None, help="swarm size m (default 100)")
    p.add_argument("--iterations", type=common.positive_int, default=None,
                   help="iteration cap Iter (default 100)")
    p.add_argument("--fit-target", type=float, default=None,
                   help="stop a repeat when its best fitness J <= this (default 0.1; J in s² units of "
                        "the ITAE with scales 1 N and 1 mm)")
    p.add_argument("--levy-beta", type=float, default=None, help="Levy stability index β in (0, 2] (default 2)")
    p.add_argument("--levy-alpha0", type=float, default=None, help="Levy step scale α0 (default 0.01)")
    p.add_argument("--objective", choices=("itae", "iae", "ise"), default=None,
                   help="fitness: ITAE (default), IAE or ISE of the force (N) and deformation (mm) errors")
    p.add_argument("--seed", type=int, default=None, help="PRNG seed (default 0)")
    add_protocol(p)
    tissue_identify.add_arguments(p)
    common.add_scene(p)
    common.add_devices(p)
    p.add_argument("--out", metavar="DIR", default="results/identify",
                   help="result directory (default results/identify)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--polish", action="store_true",
                   help="after the swarm, polish each repeat with optax L-BFGS on the least-squares objective "
                        "and report 95%% intervals of k (N/mm) and c (N·s/mm) (default off)")
    p.add_argument("--polish-steps", type=common.positive_int, default=None,
                   help="L-BFGS iterations of --polish (default 10)")
    p.set_defaults(func=run)


def configure(args, toml) -> identify_lib.IdentifyConfig:
    """The identification configuration from TOML, then flags."""
    base = identify_lib.IdentifyConfig()
    pso_cfg = common.build(pso.PSOConfig, base.pso, toml.get("pso", {}), "pso")
    pso_cfg = common.build(pso.PSOConfig, pso_cfg, common.overrides(args, PSO_FLAGS), "pso")
    objective = common.build(Objective, base.objective, toml.get("objective", {}), "objective")
    objective = common.build(Objective, objective, common.overrides(args, {"objective": "kind"}), "objective")
    bounds = common.build(identify_lib.Bounds, base.bounds, toml.get("bounds", {}), "bounds")
    top = {k: v for k, v in toml.items() if not isinstance(v, dict)}
    top.update(common.overrides(args, {"repeats": "repeats", "seed": "seed"}))
    return common.build(identify_lib.IdentifyConfig, dataclasses.replace(
        base, pso=pso_cfg, objective=objective, bounds=bounds), top, "top level")


def run(args):
    toml = common.load_toml(args.config)
    common.check_sections(toml)
    config = configure(args, toml)
    scene, scene_cfg = common.scene_and_config(args, toml)
    engine = rollout.MjxEngine(scene, scene_cfg.drive, devices=args.devices)
    if args.tissue is not None:
        return tissue_identify.run(args, toml, config, scene, scene_cfg, engine)
    reference, source, truth = simulate.reference(args, toml, scene, scene_cfg, engine=engine)

    result = identify_lib.identify(reference, scene, scene_cfg, config, engine=engine, progress=not args.quiet)
    per_repeat = [
        {"k_N_per_mm": k, "c_Ns_per_mm": c, "fitness": f, "iterations": i, "converged": v}
        for k, c, f, i, v in zip(result.k_N_per_mm, result.c_Ns_per_mm, result.fitness, result.iterations,
                                 result.converged)
    ]
    out = {
        "k_N_per_mm": result.k_mean,
        "c_Ns_per_mm": result.c_mean,
        "k_std_N_per_mm": float(np.std(result.k_N_per_mm)),
        "c_std_Ns_per_mm": float(np.std(result.c_Ns_per_mm)),
        "fitness_mean": float(np.mean(result.fitness)),
        "converged_fraction": float(np.mean(result.converged)),
        "repeats": per_repeat,
        "force_only": result.force_only,
        "warnings": result.warnings,
        "wall_s": result.wall_s,
        "compile_s": result.compile_s,
        "rollout_steps": result.rollout_steps,
        "rollout_steps_per_s": result.rollout_steps / max(result.wall_s - result.compile_s, 1e-9),
        "device": results.device(),
        "reference": dict(source, samples=len(reference.t_s), columns=list(reference.columns)),
        "scene": {"path": str(scene.path), "config": scene_cfg},
        "config": config,
    }
    if truth:
        out["k_error_percent"] = 100 * (result.k_mean / truth["k_N_per_mm"] - 1)
        out["c_error_percent"] = 100 * (result.c_mean / truth["c_Ns_per_mm"] - 1)
    if args.polish:
        polish_cfg = polish.PolishConfig(**({"steps": args.polish_steps} if args.polish_steps else {}))
        out.update(polish.after_swarm(engine, reference, scene_cfg, config, result, polish_cfg, truth))
    figures = {
        "convergence.png": plots.convergence(result.history_fitness),
        "trajectories.png": plots.trajectories(result.history_k, result.history_c, truth),
        "scatter.png": plots.scatter(result.k_N_per_mm, result.c_Ns_per_mm, truth),
    }
    history = {"history.npz": {"best_fitness": result.history_fitness, "best_k_N_per_mm": result.history_k,
                               "best_c_Ns_per_mm": result.history_c}}
    results.write(args.out, out, history, figures)
    plots.close(figures)
    print(f"k = {result.k_mean:.4f} N/mm (std {out['k_std_N_per_mm']:.4f}), c = {result.c_mean:.4f} N·s/mm "
          f"(std {out['c_std_Ns_per_mm']:.4f}), {len(per_repeat)} repeat(s), {result.wall_s:.1f} s -> "
          f"{args.out}/result.json")
    for note in result.warnings:
        print(f"warning: {note}")
    return 0
