"""``axial-jax landscape``'s arguments (:mod:`axial_jax.cli.landscape`)."""

from axial_jax.cli.flags import shared
from axial_jax.inputs import non_negative, positive_int, seed

def register(p):
    """The command's arguments on its subparser ``p``."""
    p.description = ("Evaluate the identification fitness at every point of a grid over the "
                     "(k N/mm, c N·s/mm) box as one batch of rollouts, and draw it. Without --reference, "
                     "against a twin reference with the paper's values.")
    p.add_argument("--reference", metavar="FILE.csv", default=None,
                   help="recorded puncture: columns t_s,x_mm,force_N[,deformation_mm,theta_deg]; "
                        "default: a twin reference with the paper's values")
    p.add_argument("--grid-k", type=positive_int, default=41, metavar="N",
                   help="grid points along k (N/mm), >= 2 (default 41)")
    p.add_argument("--grid-c", type=positive_int, default=41, metavar="N",
                   help="grid points along c (N·s/mm), >= 2 (default 41)")
    p.add_argument("--objective", choices=("itae", "iae", "ise"), default=None,
                   help="fitness: ITAE (default), IAE or ISE of the force (N) and deformation (mm) errors")
    p.add_argument("--noise", type=non_negative, default=0.0, metavar="N",
                   help="twin reference only: force-sensor noise standard deviation, N (default 0)")
    p.add_argument("--deformation-noise", type=non_negative, default=0.0, metavar="MM",
                   help="twin reference only: deformation noise standard deviation, mm (default 0)")
    p.add_argument("--seed", type=seed, default=None,
                   help="seed of the twin's sensor noise, 0 to 2**32 - 1 (default 0)")
    shared.add_protocol(p)
    shared.add_scene(p)
    shared.add_engine(p, "the grid's batch", names=("auto", "mjx", "reduced"))
    shared.add_devices(p)
    p.add_argument("--out", metavar="DIR", default="results/landscape",
                   help="result directory (default results/landscape)")
    shared.add_quiet(p)
