"""``axial-jax simulate``: a reference puncture trace from the twin, as CSV."""

from pathlib import Path

from axial_jax.cli import common
from axial_jax.output import atomic


def run(args):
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
