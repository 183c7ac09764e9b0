"""``axial-jax simulate``: a reference puncture trace from the twin, as CSV."""

from pathlib import Path

from axial_jax.cli import common
from axial_jax.errors import InputError
from axial_jax.output import atomic


def register(p):
    """The command's arguments on its subparser ``p``."""
    p.description = ("Simulate one puncture of the twin and write what a rig would record.")
    p.add_argument("--k", type=float, default=None, metavar="N_PER_MM",
                   help="tissue elastic coefficient k, N/mm (default: the scene's, 2.165)")
    p.add_argument("--c", type=float, default=None, metavar="NS_PER_MM",
                   help="tissue damping coefficient c, N·s/mm (default: the scene's, 0.754)")
    common.add_protocol(p)
    p.add_argument("--noise", type=float, default=0.0, metavar="N",
                   help="force-sensor noise standard deviation, N (default 0)")
    p.add_argument("--deformation-noise", type=float, default=0.0, metavar="MM",
                   help="deformation-measurement noise standard deviation, mm (default 0)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=None,
                   help="the twin's truth of any named parameter, in its name's units (mm, s, N), e.g. "
                        "friction_scale=1.2, contact_mm=15 (the recording's x where the tip meets the surface), "
                        "force_bias_N=0.05, tip_law=exponential; repeatable or comma-separated")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise, 0 to 2**32 - 1 (default 0)")
    common.add_scene(p)
    p.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV path")
    common.add_quiet(p)
    p.set_defaults(func=run)


def run(args):
    for name in ("noise", "deformation_noise"):
        value = getattr(args, name)
        if not 0 <= value < float("inf"):
            raise InputError(f"--{name.replace('_', '-')} must be a finite number >= 0, got {value}")
    if not 0 <= args.seed < 2**32:
        raise InputError(f"--seed must be in [0, 2**32), got {args.seed}")
    toml = common.load_toml(args.config)
    scene, cfg = common.scene_and_config(args, toml)
    truth = common.overrides(args, {"k": "k_N_per_mm", "c": "c_Ns_per_mm"})
    truth.update(common.pairs(args.set, "--set"))
    cfg = common.with_settings(cfg, truth, "--set")
    prot = common.protocol(args, toml)
    ref = common.twin_puncture(scene, cfg, prot, common.TwinNoise.of(args), quiet=args.quiet)
    with atomic.writing(Path(args.out)) as f:
        f.write(ref.to_csv())
    print(f"wrote {args.out}: {len(ref.t_s)} samples, final deformation {ref.deformation_mm[-1]:.3f} mm, "
          f"peak force {ref.force_N.max():.3f} N")
    return 0
