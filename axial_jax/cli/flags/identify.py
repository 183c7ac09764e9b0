"""``axial-jax identify``'s arguments (:mod:`axial_jax.cli.identify`)."""

from axial_jax.cli.flags import shared
from axial_jax.control.presets import PRESETS
from axial_jax.identification.defaults import RECORDING_SWARMS, REFINE_ROUNDS, RESTART_FACTOR
from axial_jax.inputs import positive_int, positive_or, seed
from axial_jax.model import names

MAX_ITERATIONS = 100_000
"""An iteration cap beyond reason (the paper's is 100)."""


def register(p):
    """The command's arguments on its subparser ``p``."""
    p.description = ("Identify the tissue's Kelvin coefficients k (N/mm) and c (N·s/mm), and any other "
                     "named parameter (--fit), from a recorded puncture. Without --reference, against a twin "
                     "reference made with the paper's values (k = 2.165 N/mm, c = 0.754 N·s/mm).")
    _add_fit_arguments(p)
    _add_swarm_arguments(p)
    shared.add_engine(p, "the swarm and the diagnostics (the twin reference always runs on MJX)")
    shared.add_protocol(p)
    shared.add_recording_format(p)
    p.add_argument("--layers", metavar="auto|N", default=None,
                   help="with --reference: read the internal layers from the recording: auto, one layer per "
                        "force drop after the capsule that stands above the noise; N, the N largest drops (N); "
                        "frees each layer's depth (mm) and rupture force (N) in narrow boxes around the drop and "
                        "its own loading stiffness (N/mm), and narrows puncture_force_N's box (N) around the "
                        "capsule's; TOML [tissue] layers = \"auto\"")
    p.add_argument("--whole-recording", action="store_true",
                   help="with --reference of the force alone: fit the samples where the needle stands or goes "
                        "back too (a stop during the insertion, a hold at its deepest x in mm, a withdrawal), which "
                        "the twin does not draw as a tissue does (default: left out, said in a warning)")
    p.add_argument("--timestep-ms", metavar="auto|MS", default="auto",
                   type=positive_or("auto", "a positive number of ms", "auto"),
                   help="simulation step of the fit, ms: auto (default) is the scene's (1 ms bundled), coarsened "
                        "with --reference up to 4 times where the needle advances slowly (at most 0.008 mm a step: "
                        "4 ms at 2 mm/s or slower, 2 ms at 4 mm/s); MS: that step")
    p.add_argument("--tissue", choices=tuple(PRESETS), default=None,
                   help="identify against N references drawn from this tissue preset (paper Fig. 14) "
                        "instead of one reference")
    p.add_argument("--trials", type=positive_int, default=20,
                   help="with --tissue: identifications, each against its own reference (default 20)")
    p.add_argument("--tissue-friction", action="store_true",
                   help="with --tissue: the references also draw the preset's friction factor, which the "
                        "identification does not know (default: the scene's friction)")
    shared.add_result_options(p, "identify")
    p.add_argument("--polish", action="store_true",
                   help="after the swarm, polish each repeat with optax L-BFGS on the least-squares objective "
                        "and give the 95%% intervals at the polished estimate (default off: the intervals are at "
                        "the swarm's estimate, widened to cover its Gauss–Newton step to the minimum)")
    p.add_argument("--polish-steps", type=positive_int, default=None,
                   help="L-BFGS iterations of --polish (default 10)")


def _add_fit_arguments(p):
    """The recordings and what is fitted to them: references, validations, free, held and boxed parameters."""
    p.add_argument("--reference", metavar="FILE.csv", action="append", default=None,
                   help="recorded puncture: columns t_s,x_mm,force_N[,deformation_mm,theta_deg] (other layouts "
                        "and units: the recording format flags); default: a noise-free twin reference. Repeatable, "
                        "or a glob pattern ('runs/*.csv'): several recordings of one tissue are fitted jointly, "
                        "the tissue shared, contact_mm and force_bias_N (and --per-recording) per recording")
    p.add_argument("--per-recording", metavar="NAME,...", default=None,
                   help="with several --reference: further free parameters (--fit) that each recording has its "
                        "own, in their names' units (the offsets contact_mm, force_bias_N always are)")
    p.add_argument("--validate", metavar="FILE.csv", action="append", default=None,
                   help="predict this recording of the same tissue with the identified tissue (only its "
                        "contact_mm and force_bias_N re-fitted) and report its force R² and RMS (N); repeatable")
    p.add_argument("--fit", metavar="NAME,...", default=None,
                   help="parameters to identify (default k_N_per_mm,c_Ns_per_mm): any of "
                        + ", ".join(names.FIXED_BOXES) + ", contact_mm, "
                        + ", ".join(f"layerI_{what}" for what in names.LAYER_NAMES))
    p.add_argument("--set", metavar="NAME=VALUE", action="append", default=None,
                   help="hold a parameter at VALUE, in the units its name gives (mm, s, N); also tip_law=linear|"
                        "exponential|quadratic; repeatable or comma-separated")
    p.add_argument("--bounds", metavar="NAME=LO:HI", action="append", default=None,
                   help="search box of a free parameter, in its name's units; repeatable or comma-separated")


def _add_swarm_arguments(p):
    """The swarms: how many, their size, stop and restart rules, Levy flight, objective and seed."""
    p.add_argument("--repeats", type=positive_int, default=None,
                   help="independent swarms, run as one batch; the best is reported (default 1 on the twin "
                        f"reference, {RECORDING_SWARMS} with --reference; paper 150)")
    p.add_argument("--particles", type=positive_int, default=None, help="swarm size m (default 100)")
    p.add_argument("--iterations", type=positive_int, default=None,
                   help=f"iteration cap Iter (default 100, at most {MAX_ITERATIONS})")
    p.add_argument("--fit-target", type=float, default=None,
                   help="stop a swarm when its best fitness J <= this (J in s² units of the ITAE with scales "
                        "1 N and 1 mm; default 0: the stall rule decides; the paper's 0.1 is an absolute J of its "
                        "own twin setup and stops short of the minimum)")
    p.add_argument("--stall", type=int, default=None, metavar="N",
                   help="stop a swarm whose best fitness improved by less than 0.1 %% in N iterations "
                        "(default 15; 0: never)")
    p.add_argument("--noise-floor-factor", type=float, default=None, metavar="F",
                   help="also stop a swarm once J <= F × the recording's noise floor (the J its sensor "
                        "noise alone gives at the truth); default off")
    p.add_argument("--restart-factor", type=float, default=None, metavar="F",
                   help="start afresh a swarm that stalls with J > F × the noise floor while iterations are "
                        f"left (default {RESTART_FACTOR:g} with --reference, off on the twin reference; 0: never)")
    p.add_argument("--levy-beta", type=float, default=None, help="Levy stability index β in (0, 2] (default 2)")
    p.add_argument("--levy-alpha0", type=float, default=None, help="Levy step scale α0 (default 0.01)")
    p.add_argument("--objective", choices=("itae", "iae", "ise"), default=None,
                   help="fitness: ITAE, IAE or ISE of the force (N) and deformation (mm) errors (default ITAE, the "
                        "paper's; IAE on a --reference of the force alone, every sample alike)")
    p.add_argument("--seed", type=seed, default=None, help="PRNG seed, 0 to 2**32 - 1 (default 0)")
    p.add_argument("--refine", type=int, default=None, metavar="ROUNDS",
                   help="rounds of the least-squares finish: the best swarm's estimate refined by a pattern search "
                        "on the squared force (N) and deformation (mm) errors, its fit and intervals there "
                        f"(default {REFINE_ROUNDS} with --reference, off on the twin reference; "
                        "0: off; TOML [refine] sets any of its fields)")
