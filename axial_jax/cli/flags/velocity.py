"""``axial-jax velocity``'s arguments (:mod:`axial_jax.cli.velocity`)."""

import argparse

from axial_jax.cli.flags import shared
from axial_jax.inputs import positive_int, seed

def register(p):
    """The command's arguments on its subparser ``p``."""
    p.description = ("The puncture-velocity study: direct punctures at the coarse velocities "
                     "(2-30 mm/s) and the fine sweep (10-15 mm/s, groups x runs), a polynomial fit f(v) of "
                     "the axial deviation (mm) against velocity (mm/s) with its R², its minimum by CS-PSO, "
                     "and the depth-velocity surface over 54-60 mm. With --data, the fit and the minimum "
                     "of measured data instead.")
    p.add_argument("--depth", type=float, default=None, metavar="MM",
                   help="depth of the coarse and fine sweeps, mm (default 50)")
    p.add_argument("--data", metavar="FILE.csv", default=None,
                   help="measured data: header velocity_mm_s,deviation_mm, one row per run "
                        "(repeated velocities allowed); skips the twin")
    p.add_argument("--degree", type=positive_int, default=None,
                   help="degree of the fitted polynomial f(v) (default 3)")
    p.add_argument("--groups", type=positive_int, default=None,
                   help="fine-sweep velocities over 10-15 mm/s (default 50)")
    p.add_argument("--runs", type=positive_int, default=None,
                   help="runs per velocity, each its own seeded trial (default 5)")
    p.add_argument("--searches", type=positive_int, default=None,
                   help="independent CS-PSO minimisations of each f(v) (default 10)")
    p.add_argument("--surface", action=argparse.BooleanOptionalAction, default=True,
                   help="the depth-velocity surface over 54-60 mm (default on; --no-surface skips it)")
    p.add_argument("--seed", type=seed, default=None,
                   help="seed of the trials and the searches, 0 to 2**32 - 1 (default 0)")
    shared.add_servo_engine(p, "the sweeps")
    shared.add_result_options(p, "velocity")
