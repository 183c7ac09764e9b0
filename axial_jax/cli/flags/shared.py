"""The flags several commands share: scene and configuration, engines, devices, result directory, progress, the
twin's puncture protocol, a recording's layout."""

import argparse

from axial_jax.inputs import positive_int


def add_scene(parser):
    parser.add_argument("--scene", metavar="PATH", default=None,
                        help="MJCF scene file (SI units inside); default: the bundled prostate phantom")
    parser.add_argument("--config", metavar="FILE.toml", default=None,
                        help="TOML configuration; flags override its values")


ENGINE_HELP = {"mjx": "mjx (MuJoCo MJX)", "reduced": "reduced (the exact prescribed-motion engine, verified against MJX)",
               "native": "native (MuJoCo C on CPU threads)"}


def add_engine(parser, what: str, names=("auto", "mjx", "reduced", "native")):
    """``--engine``: the engine of a command's prescribed-motion batches (``what`` says which)."""
    parser.add_argument("--engine", choices=names, default="auto",
                        help=f"rollout engine of {what}: auto (default: reduced where the scene admits it, else "
                             f"mjx, saying why), " + ", ".join(ENGINE_HELP[n] for n in names if n != "auto"))


def add_servo_engine(parser, what: str):
    """``--engine``: the engine of a command's servo rollouts (``what`` says which)."""
    parser.add_argument("--engine", choices=("auto", "mjx"), default="auto",
                        help=f"rollout engine of {what}: auto (default: the exact servo engine, verified against "
                             f"MJX, where the scene admits it, else mjx, saying why), mjx (MuJoCo MJX, the reference)")


def add_devices(parser):
    parser.add_argument("--devices", type=positive_int, default=None, metavar="N",
                        help="lay the rollout batch over the first N devices (default: all visible devices)")


def add_quiet(parser):
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on stderr (the bar on a terminal, its start and end lines elsewhere); "
                             "the summary line and the warnings still print")


def add_result_options(parser, command: str):
    """A study command's scene (:func:`add_scene`), devices, result directory (default results/COMMAND) and
    ``--quiet``."""
    add_scene(parser)
    add_devices(parser)
    parser.add_argument("--out", metavar="DIR", default=f"results/{command}",
                        help=f"result directory (default results/{command})")
    add_quiet(parser)


def add_protocol(p):
    """The puncture protocol flags of the twin reference (simulate, identify, landscape)."""
    p.add_argument("--depth", type=float, default=None, metavar="MM",
                   help="insertion depth past the tissue surface, mm (default 60)")
    p.add_argument("--velocity", type=float, default=None, metavar="MM_S",
                   help="insertion velocity, mm/s (default 12.3)")
    p.add_argument("--rotation", action=argparse.BooleanOptionalAction, default=None,
                   help="sinusoidal rotation puncture (default) or direct puncture (--no-rotation); "
                        "rotation f = 1.32 Hz, peak-to-peak angle 202.88 deg")


DELIMITER_FLAGS = {"comma": ",", "semicolon": ";", "tab": "\t", "whitespace": "whitespace", "auto": "auto"}
"""--delimiter values and the Format delimiter each stands for."""


def add_recording_format(parser):
    """How a rig recording is laid out: its columns, units, signs and separator (:mod:`axial_jax.cli.formats`)."""
    g = parser.add_argument_group("recording format (--reference)")
    g.add_argument("--columns", metavar="NAME=COL,...", default=None,
                   help="map our columns t_s,x_mm,force_N,deformation_mm,theta_deg,target_mm to the file's "
                        "column names or 0-based indices, e.g. t_s=time,x_mm=pos,force_N=fz (units as set by "
                        "--x-unit, --time-unit; theta in degrees); default: columns named like ours, or "
                        "t_s,x_mm,force_N as columns 0,1,2 of a header-less file")
    g.add_argument("--no-header", action="store_true",
                   help="the file has no header row: --columns gives 0-based indices (default: detected, "
                        "a first row of numbers is data)")
    g.add_argument("--x-unit", choices=("mm", "m", "um"), default=None,
                   help="unit of the needle (and target) displacement columns, mm, m or um (default mm)")
    g.add_argument("--time-unit", choices=("s", "ms"), default=None,
                   help="unit of the time column, s or ms (default s)")
    g.add_argument("--x-sign", type=int, choices=(1, -1), default=None,
                   help="multiplies the positions along the feed axis (x, target and deformation, in the units "
                        "above): -1 for a rig whose positions count down as the needle advances (default 1)")
    g.add_argument("--force-unit", choices=("N", "mN"), default=None,
                   help="unit of the force column, N or mN (default N)")
    g.add_argument("--force-sign", type=int, choices=(1, -1), default=None,
                   help="multiplies the force column, in N: -1 for a sensor whose compression reads "
                        "negative (default 1)")
    g.add_argument("--delimiter", choices=tuple(DELIMITER_FLAGS), default=None,
                   help="field separator of the file (no units): comma, semicolon, tab, whitespace (any run "
                        "of spaces or tabs) or auto (picked from the first row) (default comma)")
    g.add_argument("--sort-x", action="store_true",
                   help="with --velocity (mm/s): read a force-displacement curve's samples in order of x (mm), "
                        "as one constant-speed insertion: a curve digitised from a figure, its points in any "
                        "order (points of one x keep the file's order)")
