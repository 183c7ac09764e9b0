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

EXPERIMENTS = ("positioning", "depth", "all")


def register(p):
    """The command's arguments on its subparser ``p``."""
    p.description = ("Puncture seeded trials of a tissue preset directly and with axial "
                     "compensation (Δx = Fj/k with the identified nominal k), on the same trials, and "
                     "write the deviations (mm), coincidence rates and figures like the paper's Figs. 16-17.")
    p.add_argument("--experiment", choices=EXPERIMENTS, default="all", help="which experiment (default all)")
    p.add_argument("--mode", default="direct,nominal", metavar="MODE,...",
                   help="comma-separated modes on the same punctures: direct, nominal (Δx = Fj/k with the "
                   "nominal k), patient (each patient's k identified from its first needles; needs the "
                   "cohort: --patients, --needles) (default direct,nominal)")
    p.add_argument("--patients", type=common.positive_int, default=None,
                   help="patient mode: patients, each with its own tissue drawn from --tissue (default 10)")
    p.add_argument("--needles", type=common.positive_int, default=None,
                   help="patient mode: needles per patient, the identification needles included (default 10)")
    p.add_argument("--identify-needles", type=common.positive_int, default=None, metavar="M",
                   help="patient mode: the first M needles of each patient are inserted directly and recorded; "
                   "the patient's parameters pool their identifications (default 1)")
    p.add_argument("--plan-velocities", default=None, metavar="MM_S,...",
                   help="patient mode: correction velocities tried on each patient's identified twin, mm/s; the "
                   "plan takes the one predicted to land within 0.1 mm at the lowest peak force, 'none' corrects "
                   "every patient at 12.3 mm/s (default 12.3,15,17.5,20,22.5,25,30)")
    p.add_argument("--no-deformation", action="store_true",
                   help="patient mode: the rig has no deformation channel; identify from force and feed x alone")
    p.add_argument("--trials", type=common.positive_int, default=None,
                   help="punctures of the positioning experiment without patient mode (default 20)")
    p.add_argument("--depth", type=float, default=30.0, metavar="MM",
                   help="depth of the positioning experiment, mm (default 30)")
    p.add_argument("--trials-per-depth", type=common.positive_int, default=None,
                   help="punctures at each depth of the depth experiment without patient mode (default 10)")
    p.add_argument("--depths", default="50,55,60,65,70,75,80", metavar="MM,MM,...",
                   help="depths of the depth experiment, mm (default 50,55,...,80)")
    nominal = p.add_mutually_exclusive_group()
    nominal.add_argument("--identified", metavar="DIR/result.json", default=None,
                         help="an identify result whose k_N_per_mm and c_Ns_per_mm the compensation uses")
    nominal.add_argument("--k", type=float, default=None, metavar="N_PER_MM",
                         help="nominal elastic coefficient k for Δx = Fj/k, N/mm (default 2.165, the paper's)")
    p.add_argument("--c", type=float, default=None, metavar="NS_PER_MM",
                   help="nominal damping coefficient c, N·s/mm (default 0.754, the paper's)")
    p.add_argument("--dwell", type=float, default=4.0, metavar="S",
                   help="time after the planned stop at which the deviation is read, s (default 4)")
    p.add_argument("--threshold", type=float, default=0.5, metavar="MM",
                   help="coincidence threshold on |axial deviation|, mm (default 0.5)")
    p.add_argument("--force-limit", type=float, default=30.0, metavar="N",
                   help="per-patient axial force threshold of the safety stop, N (default 30)")
    p.add_argument("--tissue", choices=tuple(trials_lib.PRESETS), default="phantom",
                   help="tissue preset the trials are drawn from (default phantom)")
    p.add_argument("--lead-error", type=float, default=None, metavar="FRACTION",
                   help="standard deviation of the feed's fractional lead error (default 0.0015)")
    p.add_argument("--force-noise", type=float, default=None, metavar="N",
                   help="standard deviation of the six-axis sensor's axial force noise, N (default 0.02)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the trials, 0 to 2**32 - 1 (default 0)")
    common.add_servo_engine(p, "the punctures (a patient's identification runs on the reduced engine)")
    common.add_result_options(p, "compensate")
    p.set_defaults(func=run)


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
    if not 0 <= args.seed < 2**32:
        raise InputError(f"--seed must be in [0, 2**32), got {args.seed}")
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
