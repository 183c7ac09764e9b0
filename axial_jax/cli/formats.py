"""Flags for how a rig recording is laid out, and the :class:`~axial_jax.data.recording.Format` they give."""

from axial_jax.data.recording import NAMES, Format
from axial_jax.errors import InputError

DELIMITER_FLAGS = {"comma": ",", "semicolon": ";", "tab": "\t", "whitespace": "whitespace", "auto": "auto"}
"""--delimiter values and the Format delimiter each stands for."""


def add_arguments(parser):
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


def given(args) -> bool:
    """Whether any recording format flag was given."""
    return bool(args.columns or args.no_header or getattr(args, "sort_x", False)) or any(
        getattr(args, n) is not None for n in ("x_unit", "x_sign", "time_unit", "force_unit", "force_sign",
                                              "delimiter"))


def from_args(args) -> Format:
    """The Format the flags describe; with ``args.velocity`` (mm/s, when the command has it) for time."""
    given = {"x_unit": args.x_unit, "x_sign": args.x_sign, "time_unit": args.time_unit,
             "force_unit": args.force_unit, "force_sign": args.force_sign,
             "delimiter": DELIMITER_FLAGS.get(args.delimiter),
             "velocity_mm_s": getattr(args, "velocity", None)}
    return Format(columns=parse_columns(args.columns), header=False if args.no_header else "auto",
                  sort_x=bool(getattr(args, "sort_x", False)), **{k: v for k, v in given.items() if v is not None})


def parse_columns(text) -> dict:
    """``NAME=COL,...`` as {our name: file column name, or index when all digits}."""
    columns = {}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        name, eq, col = (s.strip() for s in item.partition("="))
        if name not in NAMES:
            raise InputError(f"--columns: unknown name {name!r} (known: {', '.join(NAMES)})")
        if not eq or not col:
            raise InputError(f"--columns: {name} has no file column (give {name}=COLUMN)")
        if name in columns:
            raise InputError(f"--columns: {name} is given twice")
        columns[name] = int(col) if col.isascii() and col.isdigit() else col
    return columns
