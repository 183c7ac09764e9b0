"""``axial-jax identify``: any set of tissue and rig parameters from a recorded (or twin) puncture.

With ``--tissue NAME --trials N``, identification on tissues (paper Fig. 14): each of N
identifications runs against its own twin reference, drawn from the tissue preset
(:mod:`axial_jax.control.trials`), and all N swarms are one batched job.
"""

import dataclasses
import sys
from pathlib import Path

from axial_jax import progress
from axial_jax.cli import common, formats
from axial_jax.control import experiments
from axial_jax.control import trials as trials_lib
from axial_jax.data import recording
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.identification import detected
from axial_jax.identification import driver as identify_lib
from axial_jax.model import drive
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import Objective
from axial_jax.optim import polish, pso
from axial_jax.output import plots, results

PSO_FLAGS = {"particles": "n_particles", "iterations": "max_iterations", "fit_target": "fit_target",
             "levy_beta": "levy_beta", "levy_alpha0": "levy_alpha0", "stall": "stall_iterations"}

MAX_ITERATIONS = 100_000
"""An iteration cap beyond reason (the paper's is 100)."""


def register(sub):
    p = sub.add_parser("identify", help="identify tissue and rig parameters with the adaptive PSO + Levy swarm",
                       description="Identify the tissue's Kelvin coefficients k (N/mm) and c (N·s/mm), and any other "
                       "named parameter (--fit), from a recorded puncture. Without --reference, against a twin "
                       "reference made with the paper's values (k = 2.165 N/mm, c = 0.754 N·s/mm).")
    p.add_argument("--reference", metavar="FILE.csv", default=None,
                   help="recorded puncture: columns t_s,x_mm,force_N[,deformation_mm,theta_deg] (other layouts "
                        "and units: the recording format flags); default: a noise-free twin reference")
    p.add_argument("--fit", metavar="NAME,...", default=None,
                   help="parameters to identify (default k_N_per_mm,c_Ns_per_mm): any of "
                        + ", ".join(params_lib.FIXED_BOXES) + ", contact_mm, layerI_depth_mm, layerI_force_N")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=None,
                   help="hold a parameter at VALUE, in the units its name gives (mm, s, N); also tip_law=linear|"
                        "exponential; repeatable or comma-separated")
    p.add_argument("--bounds", metavar="NAME=LO:HI", action="append", default=None,
                   help="search box of a free parameter, in its name's units; repeatable or comma-separated")
    p.add_argument("--repeats", type=common.positive_int, default=None,
                   help="independent identifications, run as one batch (default 1; paper 150)")
    p.add_argument("--particles", type=common.positive_int, default=None, help="swarm size m (default 100)")
    p.add_argument("--iterations", type=common.positive_int, default=None,
                   help=f"iteration cap Iter (default 100, at most {MAX_ITERATIONS})")
    p.add_argument("--fit-target", type=float, default=None,
                   help="stop a swarm when its best fitness J <= this (J in s² units of the ITAE with scales "
                        "1 N and 1 mm; default 0.1, the paper's, on the twin reference; with --reference 0: "
                        "an absolute J means nothing across recordings, so the stall rule decides)")
    p.add_argument("--stall", type=int, default=None, metavar="N",
                   help="stop a swarm whose best fitness improved by less than 0.1 %% in N iterations "
                        "(default 15; 0: never)")
    p.add_argument("--noise-floor-factor", type=float, default=None, metavar="F",
                   help="also stop a swarm once J <= F × the recording's noise floor (the J its sensor "
                        "noise alone gives at the truth); default off")
    p.add_argument("--levy-beta", type=float, default=None, help="Levy stability index β in (0, 2] (default 2)")
    p.add_argument("--levy-alpha0", type=float, default=None, help="Levy step scale α0 (default 0.01)")
    p.add_argument("--objective", choices=("itae", "iae", "ise"), default=None,
                   help="fitness: ITAE (default), IAE or ISE of the force (N) and deformation (mm) errors")
    p.add_argument("--seed", type=int, default=None, help="PRNG seed, 0 to 2**32 - 1 (default 0)")
    p.add_argument("--engine", choices=("auto", "mjx", "reduced", "native"), default="auto",
                   help="rollout engine of the swarm and the diagnostics: auto (default: reduced where the "
                        "scene admits it, else mjx), mjx (MuJoCo MJX), reduced (the exact prescribed-motion "
                        "engine, verified against MJX), native (MuJoCo C on CPU threads); the twin reference "
                        "always runs on MJX")
    common.add_protocol(p)
    formats.add_arguments(p)
    p.add_argument("--layers", metavar="auto|N", default=None,
                   help="with --reference: read the internal layers from the recording: auto, one layer per "
                        "force drop after the capsule that stands above the noise; N, the N largest drops (N); "
                        "frees each layer's depth (mm) and rupture force (N) in narrow boxes around the drop and "
                        "narrows puncture_force_N's box (N) around the capsule's; TOML [tissue] layers = \"auto\"")
    p.add_argument("--tissue", choices=tuple(trials_lib.PRESETS), default=None,
                   help="identify against N references drawn from this tissue preset (paper Fig. 14) "
                        "instead of one reference")
    p.add_argument("--trials", type=common.positive_int, default=20,
                   help="with --tissue: identifications, each against its own reference (default 20)")
    p.add_argument("--tissue-friction", action="store_true",
                   help="with --tissue: the references also draw the preset's friction factor, which the "
                        "identification does not know (default: the scene's friction)")
    common.add_scene(p)
    common.add_devices(p)
    p.add_argument("--out", metavar="DIR", default="results/identify",
                   help="result directory (default results/identify)")
    common.add_quiet(p)
    p.add_argument("--polish", action="store_true",
                   help="after the swarm, polish each repeat with optax L-BFGS on the least-squares objective "
                        "and report 95%% intervals of every free parameter (default off)")
    p.add_argument("--polish-steps", type=common.positive_int, default=None,
                   help="L-BFGS iterations of --polish (default 10)")
    p.set_defaults(func=run)


def _box(name, text):
    lo, sep, hi = text.partition(":")
    if not sep:
        raise InputError(f"--bounds {name} expects LO:HI, got {text!r}")
    return (common.number("--bounds", name, lo), common.number("--bounds", name, hi))


def settings(args, toml):
    """(fit names, {name: value} to hold (tip_law among them), {name: box}) from TOML, then flags."""
    fit_section = toml.get("fit", {})
    fit = fit_section.get("names") if isinstance(fit_section, dict) else fit_section
    if getattr(args, "fit", None) is not None:
        fit = [n.strip() for n in args.fit.split(",") if n.strip()]
    held = dict(toml.get("set", {}))
    held.update(common.pairs(getattr(args, "set", None), "--set"))
    boxes = dict(toml.get("bounds", {}))
    boxes.update(common.pairs(getattr(args, "bounds", None), "--bounds", _box))
    return tuple(fit) if fit is not None else params_lib.DEFAULT_FIT, held, boxes


def configure(args, toml) -> identify_lib.IdentifyConfig:
    """The identification configuration from TOML, then flags."""
    base = identify_lib.IdentifyConfig()
    pso_cfg = common.build(pso.PSOConfig, base.pso, toml.get("pso", {}), "pso")
    flags = common.overrides(args, PSO_FLAGS)
    if getattr(args, "reference", None) is not None and "fit_target" not in flags and \
            "fit_target" not in toml.get("pso", {}):
        flags["fit_target"] = 0.0
    if "stall_iterations" in flags:
        if flags["stall_iterations"] < 0:
            raise InputError(f"--stall must be >= 0, got {flags['stall_iterations']}")
        flags["stall_iterations"] = flags["stall_iterations"] or None
    if flags.get("max_iterations", 0) > MAX_ITERATIONS:
        raise InputError(f"--iterations {flags['max_iterations']} is beyond reason (at most {MAX_ITERATIONS})")
    pso_cfg = common.build(pso.PSOConfig, pso_cfg, flags, "pso")
    objective = common.build(Objective, base.objective, toml.get("objective", {}), "objective")
    objective = common.build(Objective, objective, common.overrides(args, {"objective": "kind"}), "objective")
    fit, _, boxes = settings(args, toml)
    top = {k: v for k, v in toml.items() if not isinstance(v, dict) and k != "fit"}
    top.update(common.overrides(args, {"repeats": "repeats", "seed": "seed",
                                       "noise_floor_factor": "noise_floor_factor"}))
    return common.build(identify_lib.IdentifyConfig, dataclasses.replace(
        base, pso=pso_cfg, objective=objective, fit=fit, bounds=identify_lib.Bounds(**boxes)), top, "top level")


def _reference(args, toml, scene, scene_cfg):
    """The recording (``--reference`` in its format) or a twin reference, its source, the truth and warnings."""
    if args.reference is None:
        if formats.given(args):
            raise InputError("the recording format flags (--columns, --x-unit, ...) need --reference")
        ref, source, truth = common.reference(args, toml, scene, scene_cfg)
        return ref, source, truth, []
    for flag in ("depth", "rotation"):
        if getattr(args, flag) is not None:
            raise InputError(f"--{flag} describes the twin's puncture; with --reference the recording gives it")
    if "protocol" in toml or "truth" in toml:
        raise InputError("[protocol] and [truth] describe the twin reference; with --reference the recording "
                         "gives them")
    ref = recording.read(args.reference, formats.from_args(args))
    notes = recording.check_plausible(ref, scene.feed_range_mm)
    return ref, {"file": str(Path(args.reference).resolve())}, None, notes


def _layers(args, toml):
    """``--layers`` (or TOML [tissue] layers = "auto" or N, taken out of the tissue table): "auto", N or None."""
    tissue = toml.get("tissue")
    given = tissue.get("layers") if isinstance(tissue, dict) else None
    if isinstance(given, (str, int)) and not isinstance(given, bool):
        toml["tissue"] = {k: v for k, v in tissue.items() if k != "layers"}
        layers = detected.layers_request(given, "[tissue] layers")
    else:
        layers = None
    if args.layers is not None:
        layers = detected.layers_request(args.layers, "--layers")
    if layers is not None and args.reference is None:
        raise InputError("--layers reads the layers from a recording (--reference); the twin reference's layers "
                         "are those its [tissue] lists ([[tissue.layers]])")
    return layers


def _start(reference, scene_cfg, config, held, layers):
    """The scene configuration and identification configuration a recording starts from, its detected
    events printed (stderr) and returned for result.json."""
    setup = detected.from_recording(reference, scene_cfg, config.fit, dict(config.bounds.items()), held, layers)
    config = dataclasses.replace(config, fit=setup.fit, bounds=identify_lib.Bounds(**setup.bounds))
    found = {"contact_detected_mm": setup.contact_mm}
    if layers is not None:
        found["layers_detected"] = [r.to_dict() for r in setup.layers]
        drops = ", ".join(f"{r.depth_mm:.2f} mm ({r.force_N:.3g} N, drop {r.drop_N:.3g} N)" for r in setup.layers)
        print(f"axial-jax: contact at x = {setup.contact_mm:.2f} mm; {len(setup.layers)} layer(s) found below "
              f"the surface: {drops or 'none'}", file=sys.stderr)
    return setup.config, config, found


def run(args):
    toml = common.load_toml(args.config)
    common.check_sections(toml, common.SECTIONS | {"fit", "set"})
    layers = _layers(args, toml)
    config = configure(args, toml)
    scene, scene_base = common.scene_and_config(args, toml)
    rows = args.trials if args.tissue is not None else 1
    sharding.check_batch(rows * config.repeats * config.pso.n_particles, sharding.rollout_bytes(scene.model))
    fit, held, boxes = settings(args, toml)
    scene_cfg = common.with_settings(scene_base, held, "--set")
    params_lib.choose(scene_cfg, scene.gap_mm, fit, boxes, held)  # names, boxes and values, before any work
    engine = common.engine(args, scene, scene_cfg)
    if args.tissue is not None:
        return _run_tissue(args, toml, config, scene, scene_cfg, engine)
    found = []

    def record():
        found.append(_reference(args, toml, scene, scene_base))
        return found[0][0]

    if args.reference is None:  # a twin reference: the swarm compiles while it is simulated
        prot = common.protocol(args, toml)
        drive.check_reach(prot, scene.gap_mm, scene.feed_range_mm)  # refused before the compile starts
        steps = drive.steps(prot, scene.gap_mm, scene.dt)
        result = identify_lib.identify_recording(record, steps, scene, scene_cfg, config, engine=engine,
                                                 progress=not args.quiet)
        found_events = {}
    else:
        scene_cfg, config, found_events = _start(record(), scene_cfg, config, held, layers)
        result = identify_lib.identify(found[0][0], scene, scene_cfg, config, engine=engine, progress=not args.quiet)
    reference, source, truth, notes = found[0]
    result.warnings[:0] = notes
    context = {
        "command": "identify",
        "device": sharding.device_name(),
        "engine": engine.name,
        "reference": dict(source, samples=len(reference.t_s), columns=list(reference.columns)),
        "scene": {"path": str(scene.path), "config": scene_cfg},
        "config": config,
        **found_events,
    }
    polished = ""
    if args.polish:
        polish_cfg = polish.PolishConfig(**({"steps": args.polish_steps} if args.polish_steps else {}))
        with progress.Progress("polish", 1, "batch", enabled=not args.quiet) as bar:
            bar.phase(f"compiling, then up to {polish_cfg.steps} L-BFGS steps of {config.repeats} repeat(s) "
                      "and the intervals")
            section, result = identify_lib.polish_after_swarm(
                result, engine=engine, reference=reference, scene_config=scene_cfg, objective=config.objective,
                polish_config=polish_cfg, truth=truth)
            done = section["polish"]
            bar.update(1)
            bar.close(f"{done['gradient_passes']} L-BFGS steps, " + ("converged" if done["converged"] else "at the cap"))
        context.update(section)
        result.warnings.extend(n for n in [section.get("uncertainty_warning")] if n)
        polished = f" + polish {done['wall_s']:.1f} s"
    result.save(args.out, context, truth)
    print(f"{result.summary()}{polished} -> {args.out}/result.json")
    common.warn(result.warnings)
    return 0


def _run_tissue(args, toml, config, scene, scene_cfg, engine):
    """``--tissue``: the tissue's N identifications, per-trial (k, c) with their truth, mean, min and max."""
    if args.reference is not None:
        raise InputError("--tissue draws its own references; it cannot be combined with --reference")
    trial_config = trials_lib.TrialConfig(tissue=args.tissue, vary_friction=args.tissue_friction, seed=config.seed)
    prot = common.protocol(args, toml)
    out = experiments.identify_tissue(engine, scene, scene_cfg, prot, trial_config, args.trials, config,
                                      progress=not args.quiet)
    out = {"command": "identify --tissue", **out, "protocol": prot, "trial_config": trial_config, "config": config,
           "device": sharding.device_name(), "scene": {"path": str(scene.path), "config": scene_cfg}}
    results.write(args.out, out, figures={"tissue.png": plots.tissue(out)})
    k, c = out["k_summary_N_per_mm"], out["c_summary_Ns_per_mm"]
    stops = ", ".join(f"{out['stop_reason'].count(r)} {r}" for r in dict.fromkeys(out["stop_reason"]))
    print(f"{args.tissue}: {args.trials} identifications, k = {k['mean']:.3f} N/mm [{k['min']:.3f}, {k['max']:.3f}], "
          f"c = {c['mean']:.3f} N·s/mm [{c['min']:.3f}, {c['max']:.3f}] (range over the trials); stops: {stops}; "
          f"{out['wall_s']:.1f} s -> {args.out}/result.json")
    common.warn(out["warnings"])
    return 0
