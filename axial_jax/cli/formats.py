"""The :class:`~axial_jax.data.recording.Format` the recording format flags give
(:func:`~axial_jax.cli.flags.shared.add_recording_format`)."""

from axial_jax.cli.flags.shared import DELIMITER_FLAGS
from axial_jax.data.recording import NAMES, Format
from axial_jax.errors import InputError

FIELDS = ("x_unit", "x_sign", "time_unit", "force_unit", "force_sign")
"""The Format fields a flag of the same name sets as it is given."""


def given(args) -> bool:
    """Whether any recording format flag was given."""
    return bool(args.columns or args.no_header or getattr(args, "sort_x", False)) or any(
        getattr(args, n) is not None for n in FIELDS + ("delimiter",))


def from_args(args) -> Format:
    """The Format the flags describe; with ``args.velocity`` (mm/s, when the command has it) for time."""
    given = {n: getattr(args, n) for n in FIELDS}
    given.update(delimiter=DELIMITER_FLAGS.get(args.delimiter), velocity_mm_s=getattr(args, "velocity", None))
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
