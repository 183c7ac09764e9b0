"""``axial-jax simulate``: a reference puncture trace from the twin, as CSV."""

import argparse
from pathlib import Path

from axial_jax import drive, progress, twin
from axial_jax.commands import common
from axial_jax.errors import InputError
from axial_jax.reference import read_csv


def add_protocol(p):
    """The puncture protocol flags, shared with identify."""
    p.add_argument("--depth", type=float, default=None, metavar="MM",
                   help="insertion depth past the tissue surface, mm (default 60)")
    p.add_argument("--velocity", type=float, default=None, metavar="MM_S",
                   help="insertion velocity, mm/s (default 12.3)")
    p.add_argument("--rotation", action=argparse.BooleanOptionalAction, default=None,
                   help="sinusoidal rotation puncture (default) or direct puncture (--no-rotation); "
                        "rotation f = 1.32 Hz, peak-to-peak angle 202.88 deg")


PROTOCOL_FLAGS = {"depth": "depth_mm", "velocity": "velocity_mm_s", "rotation": "rotation"}


def protocol(args, toml):
    base = common.build(drive.Protocol, drive.Protocol(), toml.get("protocol", {}), "protocol")
    return common.build(drive.Protocol, base, common.overrides(args, PROTOCOL_FLAGS), "protocol")


def twin_puncture(scene, cfg, prot, force_noise_N, deformation_noise_mm, seed, engine=None, quiet=False):
    """One twin puncture, with its compile and run shown on stderr unless ``quiet``."""
    with progress.Progress("twin", 1, "puncture", enabled=not quiet) as bar:
        bar.phase(f"compiling and simulating {prot.depth_mm:g} mm at {prot.velocity_mm_s:g} mm/s")
        ref = twin.simulate(scene, cfg, prot, force_noise_N, deformation_noise_mm, seed, engine=engine)
        bar.update(1)
        bar.close(f"{len(ref.t_s)} samples")
    return ref


def reference(args, toml, scene, scene_cfg, engine=None, force_noise_N=0.0, deformation_noise_mm=0.0, seed=0):
    """``--reference FILE.csv``, or a twin reference with the [truth] tissue (default: the paper's).

    Returns (reference, its source for result.json, the truth or None).
    """
    if args.reference is not None:
        return read_csv(args.reference), {"file": str(Path(args.reference).resolve())}, None
    truth = dict(common.PAPER_TRUTH, **toml.get("truth", {}))
    truth_cfg = common.with_settings(scene_cfg, truth, "truth")
    prot = protocol(args, toml)
    ref = twin_puncture(scene, truth_cfg, prot, force_noise_N, deformation_noise_mm, seed, engine, args.quiet)
    source = {"twin": {"protocol": prot, "truth": truth, "force_noise_N": force_noise_N,
                       "deformation_noise_mm": deformation_noise_mm, "seed": seed}}
    return ref, source, truth


def register(sub):
    p = sub.add_parser("simulate", help="simulate a reference puncture (CSV: t_s,x_mm,force_N,deformation_mm,...)",
                       description="Simulate one puncture of the twin and write what a rig would record.")
    p.add_argument("--k", type=float, default=None, metavar="N_PER_MM",
                   help="tissue elastic coefficient k, N/mm (default: the scene's, 2.165)")
    p.add_argument("--c", type=float, default=None, metavar="NS_PER_MM",
                   help="tissue damping coefficient c, N·s/mm (default: the scene's, 0.754)")
    add_protocol(p)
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
    prot = protocol(args, toml)
    ref = twin_puncture(scene, cfg, prot, args.noise, args.deformation_noise, args.seed, quiet=args.quiet)
    ref.write_csv(Path(args.out))
    print(f"wrote {args.out}: {len(ref.t_s)} samples, final deformation {ref.deformation_mm[-1]:.3f} mm, "
          f"peak force {ref.force_N.max():.3f} N")
    return 0
