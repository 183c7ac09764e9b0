"""``axial-jax landscape``: the identification fitness over a (k, c) grid, as one batch."""

import dataclasses
from pathlib import Path

from axial_jax import progress
from axial_jax.cli import common
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.identification import landscape as landscape_lib
from axial_jax.identification.config import Bounds
from axial_jax.identification.driver import check_reference
from axial_jax.model import interaction
from axial_jax.model.fitness import Objective
from axial_jax.output import plots, results


def check_twin_only(args, toml):
    """With --reference the recording gives the puncture: the twin's flags and sections are refused, not ignored."""
    for flag in ("depth", "velocity", "rotation", "seed"):
        if getattr(args, flag) is not None:
            raise InputError(f"--{flag} describes the twin reference; with --reference the recording gives it")
    for flag in ("noise", "deformation_noise"):
        if getattr(args, flag):
            raise InputError(f"--{flag.replace('_', '-')} is the twin's sensor noise; with --reference the "
                             "recording has its own")
    if "protocol" in toml or "truth" in toml:
        raise InputError("[protocol] and [truth] describe the twin reference; with --reference the recording "
                         "gives them")


def run(args):
    for flag in ("grid_k", "grid_c"):
        if getattr(args, flag) < 2:
            raise InputError(f"--{flag.replace('_', '-')} must be >= 2, got {getattr(args, flag)}")
    toml = common.load_toml(args.config)
    common.check_sections(toml)
    objective = common.build(Objective, Objective(), toml.get("objective", {}), "objective")
    objective = common.build(Objective, objective, common.overrides(args, {"objective": "kind"}), "objective")
    boxes = common.toml_bounds(toml)
    if set(boxes) - {"k_N_per_mm", "c_Ns_per_mm"}:
        raise InputError("config [bounds] of landscape takes k_N_per_mm and c_Ns_per_mm only")
    bounds = Bounds(**boxes)
    if args.reference is not None:
        check_twin_only(args, toml)
    scene, scene_cfg = common.scene_and_config(args, toml)
    sharding.check_batch(args.grid_k * args.grid_c, sharding.rollout_bytes(scene.model))
    reference, source, truth = common.reference(args, toml, scene, scene_cfg, noise=common.TwinNoise.of(args))
    check_reference(reference, scene)
    if not reference.has_deformation:
        objective = dataclasses.replace(objective, use_deformation=False)
    engine = common.engine(args, scene, scene_cfg)
    xs = engine.inputs(reference.signals(scene.dt))
    base = interaction.make_params(scene_cfg.tissue, scene_cfg.friction)
    rollouts = args.grid_k * args.grid_c
    with progress.Progress("landscape", rollouts, "rollout", enabled=not args.quiet) as bar:
        bar.phase("compiling and evaluating the grid as one batch")
        land = landscape_lib.grid(engine, xs, base, objective, bounds, args.grid_k, args.grid_c)
        bar.update(rollouts)
        bar.close("grid evaluated")
    k, c, j = land.minimum
    out = {
        "command": "landscape",
        "min_k_N_per_mm": k,
        "min_c_Ns_per_mm": c,
        "min_fitness": j,
        "grid_k": args.grid_k,
        "grid_c": args.grid_c,
        "rollouts": args.grid_k * args.grid_c,
        "objective": objective,
        "bounds": bounds,
        "device": sharding.device_name(),
        "reference": dict(source, samples=len(reference.t_s), columns=list(reference.columns)),
        "scene": {"path": str(scene.path), "config": scene_cfg},
    }
    where = "twin reference" if truth else Path(source["file"]).name
    figures = {"landscape.png": plots.landscape(
        land, truth, title=f"Fitness {objective.kind.upper()} over {args.grid_k}×{args.grid_c} grid: {where}")}
    arrays = {"landscape.npz": {"k_N_per_mm": land.k_N_per_mm, "c_Ns_per_mm": land.c_Ns_per_mm,
                                "fitness": land.fitness}}
    results.write(args.out, out, arrays, figures)
    print(f"grid minimum k = {k:.4f} N/mm, c = {c:.4f} N·s/mm, J = {j:.4g} "
          f"over {args.grid_k}x{args.grid_c} -> {args.out}/result.json")
    return 0
