"""``axial-jax identify --tissue NAME --trials N``: identification on tissues (paper Fig. 14).

Each of N identifications runs against its own twin reference, drawn from the tissue
preset (:mod:`axial_jax.trials`), and all N swarms are one batched job.
"""

from axial_jax import experiments, plots, results
from axial_jax import trials as trials_lib
from axial_jax.commands import common
from axial_jax.commands.simulate import protocol
from axial_jax.errors import InputError


def add_arguments(p):
    p.add_argument("--tissue", choices=tuple(trials_lib.PRESETS), default=None,
                   help="identify against N references drawn from this tissue preset (paper Fig. 14) "
                        "instead of one reference")
    p.add_argument("--trials", type=common.positive_int, default=20,
                   help="with --tissue: identifications, each against its own reference (default 20)")
    p.add_argument("--tissue-friction", action="store_true",
                   help="with --tissue: the references also draw the preset's friction factor, which the "
                        "identification does not know (default: the scene's friction)")


def run(args, toml, config, scene, scene_cfg, engine):
    """The tissue's N identifications: per-trial (k, c) with their truth, mean, min and max."""
    if args.reference is not None:
        raise InputError("--tissue draws its own references; it cannot be combined with --reference")
    trial_config = trials_lib.TrialConfig(tissue=args.tissue, vary_friction=args.tissue_friction, seed=config.seed)
    prot = protocol(args, toml)
    out = experiments.identify_tissue(engine, scene, scene_cfg, prot, trial_config, args.trials, config,
                                      progress=not args.quiet)
    out = {"command": "identify --tissue", **out, "protocol": prot, "trial_config": trial_config, "config": config,
           "device": results.device(), "scene": {"path": str(scene.path), "config": scene_cfg}}
    figures = {"tissue.png": plots.tissue(out)}
    try:
        results.write(args.out, out, figures=figures)
    finally:
        plots.close(figures)
    k, c = out["k_summary_N_per_mm"], out["c_summary_Ns_per_mm"]
    stops = ", ".join(f"{out['stop_reason'].count(r)} {r}" for r in dict.fromkeys(out["stop_reason"]))
    print(f"{args.tissue}: {args.trials} identifications, k = {k['mean']:.3f} N/mm [{k['min']:.3f}, {k['max']:.3f}], "
          f"c = {c['mean']:.3f} N·s/mm [{c['min']:.3f}, {c['max']:.3f}] (range over the trials); stops: {stops}; "
          f"{out['wall_s']:.1f} s -> {args.out}/result.json")
    common.warn(out["warnings"])
    return 0
