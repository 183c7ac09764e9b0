"""``axial-jax simulate``'s arguments (:mod:`axial_jax.cli.simulate`)."""

from axial_jax.cli.flags import shared
from axial_jax.inputs import non_negative, seed

def register(p):
    """The command's arguments on its subparser ``p``."""
    p.description = ("Simulate one puncture of the twin and write what a rig would record.")
    p.add_argument("--k", type=float, default=None, metavar="N_PER_MM",
                   help="tissue elastic coefficient k, N/mm (default: the scene's, 2.165)")
    p.add_argument("--c", type=float, default=None, metavar="NS_PER_MM",
                   help="tissue damping coefficient c, N·s/mm (default: the scene's, 0.754)")
    shared.add_protocol(p)
    p.add_argument("--noise", type=non_negative, default=0.0, metavar="N",
                   help="force-sensor noise standard deviation, N (default 0)")
    p.add_argument("--deformation-noise", type=non_negative, default=0.0, metavar="MM",
                   help="deformation-measurement noise standard deviation, mm (default 0)")
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=None,
                   help="the twin's truth of any named parameter, in its name's units (mm, s, N), e.g. "
                        "friction_scale=1.2, contact_mm=15 (the recording's x where the tip meets the surface), "
                        "force_bias_N=0.05, tip_law=exponential; repeatable or comma-separated")
    p.add_argument("--seed", type=seed, default=0, help="seed of the sensor noise, 0 to 2**32 - 1 (default 0)")
    shared.add_scene(p)
    p.add_argument("--out", required=True, metavar="FILE.csv", help="output CSV path")
    shared.add_quiet(p)
