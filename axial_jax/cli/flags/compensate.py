"""``axial-jax compensate``'s arguments (:mod:`axial_jax.cli.compensate`)."""

from axial_jax.cli.flags import shared
from axial_jax.control.presets import PRESETS
from axial_jax.inputs import positive_int, seed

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
    p.add_argument("--patients", type=positive_int, default=None,
                   help="patient mode: patients, each with its own tissue drawn from --tissue (default 10)")
    p.add_argument("--needles", type=positive_int, default=None,
                   help="patient mode: needles per patient, the identification needles included (default 10)")
    p.add_argument("--identify-needles", type=positive_int, default=None, metavar="M",
                   help="patient mode: the first M needles of each patient are inserted directly and recorded; "
                   "the patient's parameters pool their identifications (default 1)")
    p.add_argument("--plan-velocities", default=None, metavar="MM_S,...",
                   help="patient mode: correction velocities tried on each patient's identified twin, mm/s; the "
                   "plan takes the one predicted to land within 0.1 mm at the lowest peak force, 'none' corrects "
                   "every patient at 12.3 mm/s (default 12.3,15,17.5,20,22.5,25,30)")
    p.add_argument("--no-deformation", action="store_true",
                   help="patient mode: the rig has no deformation channel; identify from force and feed x alone")
    p.add_argument("--trials", type=positive_int, default=None,
                   help="punctures of the positioning experiment without patient mode (default 20)")
    p.add_argument("--depth", type=float, default=30.0, metavar="MM",
                   help="depth of the positioning experiment, mm (default 30)")
    p.add_argument("--trials-per-depth", type=positive_int, default=None,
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
    p.add_argument("--tissue", choices=tuple(PRESETS), default="phantom",
                   help="tissue preset the trials are drawn from (default phantom)")
    p.add_argument("--lead-error", type=float, default=None, metavar="FRACTION",
                   help="standard deviation of the feed's fractional lead error (default 0.0015)")
    p.add_argument("--force-noise", type=float, default=None, metavar="N",
                   help="standard deviation of the six-axis sensor's axial force noise, N (default 0.02)")
    p.add_argument("--seed", type=seed, default=0, help="PRNG seed of the trials, 0 to 2**32 - 1 (default 0)")
    shared.add_servo_engine(p, "the punctures (a patient's identification runs on the reduced engine)")
    shared.add_result_options(p, "compensate")
