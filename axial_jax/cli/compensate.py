"""``axial-jax compensate``: the positioning and depth experiments, direct against compensated
with the nominal k and, per patient, with the k identified from the patient's first needles."""

import math
from pathlib import Path

from axial_jax.cli import common
from axial_jax.control import compensated, compensation, experiments, punctures
from axial_jax.control import patients as patients_lib
from axial_jax.control import trials as trials_lib
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.model import drive, parameters
from axial_jax.output import report

def nominal(args) -> dict:
    """The compensation's nominal (k, c): from an identify result, from flags, or the paper's."""
    if args.identified is None:
        values = dict(parameters.PAPER_TRUTH, source="paper" if args.k is None and args.c is None else "flags")
        if args.k is not None:
            values["k_N_per_mm"] = args.k
        if args.c is not None:
            values["c_Ns_per_mm"] = args.c
        return values
    if args.c is not None:
        raise InputError("--c cannot be combined with --identified (the result file gives c)")
    path = Path(args.identified)
    data = report.read_json(path, f"identified result not found: {path}", "identified result")
    if not isinstance(data, dict):
        raise InputError(f"identified result {path} must hold a JSON object, not {type(data).__name__}")
    values = {}
    for key in ("k_N_per_mm", "c_Ns_per_mm"):
        value = data.get(key)
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise InputError(f"identified result {path} has no number {key!r}")
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"identified result {path}: {key} must be a positive number, got {value!r}")
        values[key] = float(value)
    return dict(values, source=str(path.resolve()))


def _floats(text, flag, what) -> tuple:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"{flag} must be comma-separated {what}, got {text!r}") from None


def depths(text) -> tuple:
    return _floats(text, "--depths", "numbers (mm)")


def velocities(text):
    """--plan-velocities: comma-separated mm/s, 'none' for no plan, None when not given."""
    if text is None:
        return None
    if text.strip().lower() == "none":
        return ()
    return _floats(text, "--plan-velocities", "velocities (mm/s) or 'none'")


def modes(text) -> tuple:
    """--mode: comma-separated mode names, in canonical order."""
    return compensated.check_modes(tuple(m.strip() for m in text.split(",") if m.strip()))


def cohort(args, selected) -> patients_lib.Cohort:
    """The patient cohort of patient mode (None without it); its flags mean nothing elsewhere."""
    flags = {"patients": args.patients, "needles": args.needles, "identify_needles": args.identify_needles,
             "plan_velocities_mm_s": velocities(args.plan_velocities)}
    given = {k: v for k, v in flags.items() if v is not None}
    if "patient" not in selected:
        if given or args.no_deformation:
            raise InputError("--patients, --needles, --identify-needles, --plan-velocities and --no-deformation "
                             "need --mode patient")
        return None
    if args.trials is not None or args.trials_per_depth is not None:
        raise InputError("--trials and --trials-per-depth size the experiments without patient mode; with "
                         "--mode patient the cohort does (--patients, --needles)")
    return patients_lib.Cohort(**given, deformation=not args.no_deformation)


def check_batch(scene, experiment, depth_mm, rollouts):
    """Refuse, before any work, a batch of punctures too large for the devices."""
    protocol = drive.Protocol(depth_mm, experiment.velocity_mm_s, experiment.rotation, dwell_s=experiment.dwell_s)
    per_rollout = sharding.rollout_bytes(scene.model, drive.steps(protocol, scene.gap_mm, scene.dt))
    sharding.check_batch(rollouts, per_rollout)


def run(args):
    sharding.use_host_cores()  # before JAX starts: the patients' swarms and the punctures on every core
    toml = common.load_toml(args.config)
    for key, value in toml.items():
        if isinstance(value, dict) and key not in {"tissue", "friction", "drive"}:
            raise InputError(f"unknown config section [{key}] (known: drive, friction, tissue)")
    selected = modes(args.mode)
    patients = cohort(args, selected)
    known = nominal(args)
    controller = compensation.Compensation(known["k_N_per_mm"], known["c_Ns_per_mm"],
                                           force_limit_N=args.force_limit)
    trial_config = trials_lib.TrialConfig(
        tissue=args.tissue, seed=args.seed,
        **common.overrides(args, {"lead_error": "lead_error_std", "force_noise": "force_noise_N"}))
    setups = []
    if args.experiment in ("positioning", "all"):
        setups.append(experiments.Positioning(depth_mm=args.depth, trials=args.trials or 20,
                                              threshold_mm=args.threshold, dwell_s=args.dwell))
    if args.experiment in ("depth", "all"):
        setups.append(experiments.Depth(depths_mm=depths(args.depths), trials_per_depth=args.trials_per_depth or 10,
                                        dwell_s=args.dwell))
    scene, scene_cfg = common.scene_and_config(args, toml)
    for setup in setups:
        deepest = setup.depth_mm if isinstance(setup, experiments.Positioning) else max(setup.depths_mm)
        punctures.check_reach(scene, deepest)
        check_batch(scene, setup, deepest, experiments.rollouts(setup, selected, patients))
    engine = common.servo_engine(args, scene, scene_cfg)
    result = experiments.compensate(engine, scene, scene_cfg, controller, trial_config, setups, modes=selected,
                                    cohort=patients, nominal=known, progress=not args.quiet)
    result.save(args.out)
    print(f"{result.summary()} -> {args.out}/result.json")
    common.warn(result.warnings)
    return 0
