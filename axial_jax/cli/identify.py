"""``axial-jax identify``: any set of tissue and rig parameters from a recorded (or twin) puncture.

With ``--tissue NAME --trials N``, identification on tissues (paper Fig. 14): each of N
identifications runs against its own twin reference, drawn from the tissue preset
(:mod:`axial_jax.control.trials`), and all N swarms are one batched job.
"""

import dataclasses
import glob
import json
import sys
from pathlib import Path

from axial_jax import progress
from axial_jax.cli import common, formats
from axial_jax.cli.flags.identify import MAX_ITERATIONS
from axial_jax.control import tissue_study
from axial_jax.control import trials as trials_lib
from axial_jax.data import events, recording
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.identification import detected, validation
from axial_jax.identification import driver as identify_lib
from axial_jax.identification.config import Bounds, IdentifyConfig
from axial_jax.identification.polish import polish_after_swarm
from axial_jax.model import drive
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import Objective
from axial_jax.optim import pattern, polish, pso
from axial_jax.output import plots, results

PSO_FLAGS = {"particles": "n_particles", "iterations": "max_iterations", "fit_target": "fit_target",
             "levy_beta": "levy_beta", "levy_alpha0": "levy_alpha0", "stall": "stall_iterations"}

def _stepped(args, scene, refs):
    """The scene at ``--timestep-ms``'s step (auto: :func:`~axial_jax.identification.detected.timestep_s` of the
    recordings ``refs``, the scene's own for a twin reference), said on stderr where it is not the scene's."""
    if args.timestep_ms == "auto":
        dt = detected.timestep_s(refs, scene.dt) if refs else scene.dt
    else:
        dt = args.timestep_ms * 1e-3
    if dt == scene.dt:
        return scene
    if args.timestep_ms == "auto" and not args.quiet:
        speed = max(events.speed_mm_s(r) for r in refs)
        print(f"axial-jax: a slow insertion ({speed:.3g} mm/s): simulated every {dt * 1e3:g} ms, not the scene's "
              f"{scene.dt * 1e3:g} ms (--timestep-ms)", file=sys.stderr)
    return scene.with_timestep(dt)


def _box(name, text):
    lo, sep, hi = text.partition(":")
    if not sep:
        raise InputError(f"--bounds {name} expects LO:HI, got {text!r}")
    return (common.number("--bounds", name, lo), common.number("--bounds", name, hi))


def settings(args, toml):
    """(fit names, {name: value} to hold (tip_law among them), {name: box}) from TOML, then flags.

    A name both held and fitted is refused: the hold would be dropped in silence."""
    fit_section = toml.get("fit", {})
    fit = fit_section.get("names") if isinstance(fit_section, dict) else fit_section
    if fit is not None and not (isinstance(fit, list) and all(isinstance(n, str) for n in fit)):
        raise InputError(f"config [fit] names must be a list of parameter names, got {json.dumps(fit, default=str)}")
    if getattr(args, "fit", None) is not None:
        fit = [n.strip() for n in args.fit.split(",") if n.strip()]
    fit = tuple(fit) if fit is not None else params_lib.DEFAULT_FIT
    held = common.settings_table(toml, "set")
    held.update(common.pairs(getattr(args, "set", None), "--set"))
    boxes = common.toml_bounds(toml)
    boxes.update(common.pairs(getattr(args, "bounds", None), "--bounds", _box))
    both = [name for name in fit if name in held]
    if both:
        raise InputError(f"{both[0]} is both held (--set or [set]) and fitted (--fit or [fit]): "
                         "give it to one of them")
    return fit, held, boxes


def configure(args, toml) -> IdentifyConfig:
    """The identification configuration from TOML, then flags."""
    recorded = getattr(args, "reference", None) is not None
    base = IdentifyConfig.recording() if recorded else IdentifyConfig()
    pso_cfg = common.build(pso.PSOConfig, base.pso, toml.get("pso", {}), "pso")
    flags = common.overrides(args, PSO_FLAGS)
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
    top.update(common.overrides(args, {"repeats": "repeats", "seed": "seed", "noise_floor_factor": "noise_floor_factor",
                                       "restart_factor": "restart_factor"}))
    if getattr(args, "per_recording", None) is not None:
        top["per_recording"] = [n.strip() for n in args.per_recording.split(",") if n.strip()]
    if getattr(args, "whole_recording", False):
        top["force_only_insertion"] = False
    if top.get("restart_factor") == 0:
        top["restart_factor"] = None
    if "kind" in toml.get("objective", {}) or getattr(args, "objective", None) is not None:
        top["force_only_objective"] = None  # the user's kind, on a recording of the force alone too
    if "bristle_stiffness_N_per_mm2" in toml.get("friction", {}):
        top["force_only_presliding_mm"] = None  # the user's bristles, on a recording too
    if recorded and len(reference_files(args.reference)) > 1:
        top["joint"] = True
    elif top.get("per_recording"):
        raise InputError("--per-recording needs several recordings (--reference given more than once, or a glob)")
    return common.build(IdentifyConfig, dataclasses.replace(
        base, pso=pso_cfg, objective=objective, fit=fit, bounds=Bounds(**boxes), refine=_refine(args, toml, base)),
        top, "top level")


def _refine(args, toml, base: IdentifyConfig):
    """The least-squares finish's configuration from TOML's [refine], then ``--refine ROUNDS`` (0: none)."""
    refine = base.refine
    if "refine" in toml:
        refine = common.build(pattern.PatternConfig, refine or pattern.PatternConfig(), toml["refine"], "refine")
    rounds = getattr(args, "refine", None)
    if rounds is None:
        return refine
    if rounds < 0:
        raise InputError(f"--refine must be >= 0 rounds, got {rounds}")
    return dataclasses.replace(refine or pattern.PatternConfig(), rounds=rounds) if rounds else None


def reference_files(items) -> list:
    """The recordings ``--reference`` names, each glob pattern expanded (sorted); one that matches nothing is an
    error."""
    files = []
    for item in items:
        if glob.has_magic(item):
            found = sorted(glob.glob(item))
            if not found:
                raise InputError(f"--reference {item!r} matches no file")
            files.extend(found)
        else:
            files.append(item)
    if len(set(files)) != len(files):
        raise InputError("--reference names a recording twice")
    return files


def _recording(path, args, scene):
    """One recording in the format flags' layout, its source and the plausibility warnings."""
    ref = recording.read(path, formats.from_args(args))
    return ref, {"file": str(Path(path).resolve())}, recording.check_plausible(ref, scene.feed_range_mm)


def _references(args, toml, scene, scene_cfg):
    """The recordings (``--reference``, each in its format) or a twin reference: their [(reference, source)],
    the truth and the warnings."""
    if args.reference is None:
        if formats.given(args):
            raise InputError("the recording format flags (--columns, --x-unit, ...) need --reference")
        ref, source, truth = common.reference(args, toml, scene, scene_cfg)
        return [(ref, source)], truth, []
    for flag in ("depth", "rotation"):
        if getattr(args, flag) is not None:
            raise InputError(f"--{flag} describes the twin's puncture; with --reference the recording gives it")
    if "protocol" in toml or "truth" in toml:
        raise InputError("[protocol] and [truth] describe the twin reference; with --reference the recording "
                         "gives them")
    found, notes = [], []
    for path in reference_files(args.reference):
        ref, source, more = _recording(path, args, scene)
        found.append((ref, source))
        notes.extend(f"{Path(path).name}: {n}" if len(args.reference) > 1 or glob.has_magic(args.reference[0])
                     else n for n in more)
    return found, None, notes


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


def run(args):
    toml = common.load_toml(args.config)
    common.check_sections(toml, common.SECTIONS | {"fit", "set", "refine"})
    common.settings_table(toml, "truth")  # checked now: the twin reference is simulated while the swarm compiles
    layers = _layers(args, toml)
    config = configure(args, toml)
    scene, scene_base = common.scene_and_config(args, toml)
    rows = args.trials if args.tissue is not None else 1
    sharding.check_batch(rows * config.repeats * config.pso.n_particles, sharding.rollout_bytes(scene.model))
    fit, held, boxes = settings(args, toml)
    scene_cfg = common.with_settings(scene_base, held, "--set")
    params_lib.choose(scene_cfg, scene.gap_mm, fit, boxes, held)  # names, boxes and values, before any work
    if args.tissue is not None and args.reference is not None:
        raise InputError("--tissue draws its own references; it cannot be combined with --reference")
    if args.polish and args.reference is not None and len(reference_files(args.reference)) > 1:
        raise InputError("--polish refines one recording's swarms; a joint fit of several recordings has none yet")
    validations = [_recording(path, args, scene) for path in args.validate or []]  # read before any work
    found = [] if args.reference is None else [_references(args, toml, scene, scene_base)]  # their step is theirs
    scene = _stepped(args, scene, [ref for ref, _ in found[0][0]] if found else [])
    engine = common.engine(args, scene, scene_cfg)
    if args.tissue is not None:
        return _run_tissue(args, toml, config, scene, scene_cfg, engine)

    def record():
        if not found:
            found.append(_references(args, toml, scene, scene_base))
        refs = [ref for ref, _ in found[0][0]]
        return refs[0] if len(refs) == 1 else refs

    if args.reference is None:  # a twin reference: the swarm compiles while it is simulated
        prot = common.protocol(args, toml)
        drive.check_reach(prot, scene.gap_mm, scene.feed_range_mm)  # refused before the compile starts
        steps = drive.steps(prot, scene.gap_mm, scene.dt)
        result = identify_lib.identify_recording(record, steps, scene, scene_cfg, config, engine=engine,
                                                 progress=not args.quiet)
    else:
        config = dataclasses.replace(config, layers=layers, held=tuple(held))
        result = identify_lib.identify(record(), scene, scene_cfg, config, engine=engine, progress=not args.quiet)
        scene_cfg, config = result.context["scene"]["config"], result.context["config"]  # as read from the recording
    sources, truth, notes = found[0]
    result.warnings[:0] = notes
    if len(sources) > 1:
        result.recording_files = [source["file"] for _, source in sources]
    context = {"command": "identify", "reference": _described(sources, result.context["reference"])}
    polished = ""
    if args.polish:
        section, result = _polish(args, result, engine, sources[0][0], scene_cfg, config, truth)
        context.update(section)
        polished = f" + polish {section['polish']['wall_s']:.1f} s"
    predicted = _validate(args, result, validations, scene, scene_cfg, config, engine)
    if predicted:
        context["validation"] = predicted
    result.save(args.out, context, truth)
    said = "".join(f"; predicts {Path(v['file']).stem}: force R² {v['force_r2']:.4f}, RMS {v['force_rms_N']:.3g} N"
                   for v in predicted)
    print(f"{result.summary()}{polished}{said} -> {args.out}/result.json")
    common.warn(result.warnings)
    return 0


def _described(sources, seen):
    """result.json's ``reference``: each recording's source beside what the identification saw of it."""
    if len(sources) == 1:
        return dict(sources[0][1], **seen)
    return [dict(source, **one) for (_, source), one in zip(sources, seen)]


def _polish(args, result, engine, reference, scene_cfg, config, truth):
    """``--polish``: the swarm's repeats refined by L-BFGS, with its progress on stderr; (result.json's
    entries, the polished result, its warnings added)."""
    polish_cfg = polish.PolishConfig(**({"steps": args.polish_steps} if args.polish_steps else {}))
    with progress.Progress("polish", 1, "batch", enabled=not args.quiet) as bar:
        bar.phase(f"compiling, then up to {polish_cfg.steps} L-BFGS steps of {config.repeats} repeat(s) "
                  "and the intervals")
        section, result = polish_after_swarm(
            result, engine=engine, reference=reference, scene_config=scene_cfg, objective=config.objective,
            polish_config=polish_cfg, truth=truth)
        done = section["polish"]
        bar.update(1)
        bar.close(f"{done['gradient_passes']} L-BFGS steps, " + ("converged" if done["converged"] else "at the cap"))
    result.warnings.extend(n for n in [section.get("uncertainty_warning")] if n)
    return section, result


def _validate(args, result, validations, scene, scene_cfg, config, engine) -> list:
    """``--validate``: each recording predicted by the identified tissue, its offsets re-fitted."""
    if not validations:
        return []
    out = []
    with progress.Progress("validate", len(validations), "recording", enabled=not args.quiet) as bar:
        for ref, source, notes in validations:
            bar.phase(f"fitting the offsets of {Path(source['file']).name} with the identified tissue")
            entry = validation.validate(result, ref, scene, scene_cfg, config, engine, source["file"])
            entry["warnings"] = notes + entry["warnings"]
            out.append(entry)
            bar.update(1)
    return out


def _run_tissue(args, toml, config, scene, scene_cfg, engine):
    """``--tissue``: the tissue's N identifications, per-trial (k, c) with their truth, mean, min and max."""
    trial_config = trials_lib.TrialConfig(tissue=args.tissue, vary_friction=args.tissue_friction, seed=config.seed)
    prot = common.protocol(args, toml)
    out = tissue_study.identify_tissue(engine, scene, scene_cfg, prot, trial_config, args.trials, config,
                                       progress=not args.quiet)
    out = {"command": "identify --tissue", **out, "protocol": prot, "trial_config": trial_config, "config": config,
           "device": sharding.device_name(),
           "scene": {"path": str(scene.path), "timestep_ms": scene.dt * 1e3, "config": scene_cfg}}
    results.write(args.out, out, figures={"tissue.png": plots.tissue(out)})
    k, c = out["k_summary_N_per_mm"], out["c_summary_Ns_per_mm"]
    stops = ", ".join(f"{out['stop_reason'].count(r)} {r}" for r in dict.fromkeys(out["stop_reason"]))
    print(f"{args.tissue}: {args.trials} identifications, k = {k['mean']:.3f} N/mm [{k['min']:.3f}, {k['max']:.3f}], "
          f"c = {c['mean']:.3f} N·s/mm [{c['min']:.3f}, {c['max']:.3f}] (range over the trials); stops: {stops}; "
          f"{out['wall_s']:.1f} s -> {args.out}/result.json")
    common.warn(out["warnings"])
    return 0
