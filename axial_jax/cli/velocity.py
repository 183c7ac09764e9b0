"""``axial-jax velocity``: the puncture-velocity study (paper Figs. 10-12), on the twin or on measured data."""

from axial_jax.cli import common
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.model import drive
from axial_jax.optim import cspso
from axial_jax.velocity import study as velocity_lib

FLAGS = {"depth": "depth_mm", "degree": "degree", "seed": "seed", "groups": "groups", "runs": "runs",
         "searches": "searches"}

SECTIONS = {"study", "variability", "cspso", "tissue", "friction", "drive"}


def configure(args, toml) -> velocity_lib.Study:
    """The study from TOML ([study], [variability], [cspso]), then flags."""
    for key, value in toml.items():
        if not isinstance(value, dict):
            raise InputError(f"unexpected top-level config key {key!r} (known sections: {', '.join(sorted(SECTIONS))})")
        if key not in SECTIONS:
            raise InputError(f"unknown config section [{key}] (known: {', '.join(sorted(SECTIONS))})")
    base = velocity_lib.Study()
    variability = common.build(velocity_lib.Variability, base.variability, toml.get("variability", {}),
                               "variability")
    search = common.build(cspso.CSPSOConfig, base.cspso, toml.get("cspso", {}), "cspso")
    study = common.build(velocity_lib.Study, base, toml.get("study", {}), "study")
    values = common.overrides(args, FLAGS)
    if not args.surface:
        values["surface_depths_mm"] = ()
    study = common.build(velocity_lib.Study, study, dict(values, variability=variability, cspso=search), "study")
    if not 0 <= study.seed < 2**32:
        raise InputError(f"--seed must be in [0, 2**32), got {study.seed}")
    return study


def check_study(scene, study):
    """Refuse, before any work, sweeps beyond the feed's reach or the rig's velocity, or too large a batch."""
    deepest = max((study.depth_mm, *study.surface_depths_mm))
    for depth_mm, velocities, n in ((study.depth_mm, study.coarse_mm_s, len(study.coarse_mm_s)),
                                    (deepest, study.fine_range_mm_s, study.groups)):
        protocols = [drive.Protocol(depth_mm, v, rotation=False, dwell_s=study.dwell_s) for v in velocities]
        drive.check_reach(protocols[0], scene.gap_mm, scene.feed_range_mm)
        steps = max(drive.steps(p, scene.gap_mm, scene.dt) for p in protocols)
        sharding.check_batch(n * study.runs, sharding.rollout_bytes(scene.model, steps))


def run(args):
    toml = common.load_toml(args.config)
    study = configure(args, toml)
    if args.data is not None:
        if args.devices is not None:
            raise InputError("--devices lays out the twin's sweeps; --data runs none")
        result = velocity_lib.study_data(args.data, study)
    else:
        scene, scene_cfg = common.scene_and_config(args, toml)
        check_study(scene, study)
        result = velocity_lib.study_twin(common.servo_engine(args, scene, scene_cfg), scene, scene_cfg, study,
                                         progress=not args.quiet)
    result.save(args.out)
    print(f"{result.summary()} -> {args.out}/result.json")
    common.warn(result.warnings)
    return 0
