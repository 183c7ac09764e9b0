"""Real rig recordings: any column layout, unit and force sign, parsed in C into a Reference.

A :class:`Format` says how a file holds the puncture signals; :func:`read` turns such a file
into a :class:`~axial_jax.data.reference.Reference` in mm·s·N, parsing only the needed columns with
``numpy.loadtxt`` (memory about the size of the result, not of the text); :func:`check_plausible`
refuses what is legal but absurd for this rig and these units.
"""

import csv
import itertools
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping, Optional, Union

import numpy as np

from axial_jax import inputs, units
from axial_jax.data.events import noise_std
from axial_jax.data.reference import MAX_BYTES, Reference
from axial_jax.errors import InputError

NAMES = ("t_s", "x_mm", "force_N", "deformation_mm", "theta_deg", "target_mm")
"""Our column names; a header-less file holds the first three (or x_mm, force_N) in this order."""

LENGTH_UNITS = {"mm": 1.0, "m": units.MM_PER_M, "um": units.MM_PER_UM}
"""Millimetres per unit of a length column."""

TIME_UNITS = {"s": 1.0, "ms": units.S_PER_MS}
"""Seconds per unit of the time column."""

FORCE_UNITS = {"N": 1.0, "mN": units.N_PER_MN}
"""Newtons per unit of the force column."""

DELIMITERS = {",": ",", ";": ";", "\t": "\t", "whitespace": None}
"""Field separators (``whitespace``: any run of spaces or tabs); ``auto`` picks one from the first row."""

MAX_SIMULATED_S = 600.0
"""Longest simulated time accepted (the grid runs from the first sample to the last), s."""

MS_SLIP_STEP_S = 0.5
"""A median sample interval this long, s, over a span of MS_SLIP_SPAN_S or more, is milliseconds read as s."""

MS_SLIP_SPAN_S = 60.0
"""Span, s, above which long sample intervals mean a milliseconds-for-seconds slip."""

MIN_RATE_HZ = 50.0
"""Sample rates below this, Hz, resolve the puncture poorly (warning)."""

MAX_RATE_HZ = 1e5
"""Sample rates above this, Hz, are beyond any force sensor on the rig (warning)."""

MAX_FORCE_N = 200.0
"""Largest |force| a needle insertion on this rig can produce, N."""

RISE_NOISE_FACTOR = 5.0
"""The force must rise above its starting level by this many noise standard deviations."""

START_SAMPLES = 10
"""Samples whose median is the force's starting level."""

MIN_SPAN_MM = 0.5
"""Smallest needle displacement span that is a puncture, mm."""


@dataclass(frozen=True)
class Format:
    """How a recording lays out its signals; checked when made, so a bad flag fails before any read.

    ``columns`` maps our names (:data:`NAMES`) to the file's column names, or to 0-based indices;
    names it leaves out are taken from a header column of the same name, or in a header-less file
    from the first columns: t_s, x_mm, force_N (x_mm, force_N with ``velocity_mm_s``).
    ``x_unit`` applies to x_mm and target_mm; ``x_sign`` multiplies the three positions along the feed
    axis, x_mm, target_mm and deformation_mm (-1 for a rig whose positions count down as the needle
    advances); ``force_sign`` multiplies the force (-1 for sensors whose compression reads negative),
    ``force_unit`` gives its unit; ``velocity_mm_s`` gives t = (x - x[0]) / v for a
    force-displacement file of a constant-speed insertion, and ``sort_x`` with it reads the samples in
    order of x (a curve digitised from a figure, its points in any order; points of one x, as a vertical
    drop traced, keep the file's order).
    """

    columns: Mapping[str, Union[str, int]] = field(default_factory=dict)
    header: Union[str, bool] = "auto"
    x_unit: str = "mm"
    deformation_unit: str = "mm"
    time_unit: str = "s"
    force_unit: str = "N"
    x_sign: int = 1
    force_sign: int = 1
    velocity_mm_s: Optional[float] = None
    delimiter: str = ","
    sort_x: bool = False

    def __post_init__(self):
        if not isinstance(self.columns, Mapping):
            raise InputError(f"columns must map names to file columns, got {self.columns!r}")
        columns = {}
        for name, col in self.columns.items():
            if name not in NAMES:
                raise InputError(f"unknown column name {name!r} (known: {', '.join(NAMES)})")
            if isinstance(col, str) and col.strip():
                col = col.strip()
            elif not (isinstance(col, int) and not isinstance(col, bool) and col >= 0):
                raise InputError(f"column {name} must be a file column name or a 0-based index, got {col!r}")
            if col in columns.values():
                raise InputError(f"columns map two names to the file's column {col!r}")
            columns[name] = col
        object.__setattr__(self, "columns", MappingProxyType(columns))
        if not (self.header is True or self.header is False or self.header == "auto"):
            raise InputError(f"header must be 'auto', True or False, got {self.header!r}")
        if self.header is False and any(isinstance(c, str) for c in columns.values()):
            raise InputError("a header-less file's columns must be 0-based indices, not names")
        for name, known in (("x_unit", LENGTH_UNITS), ("deformation_unit", LENGTH_UNITS),
                            ("time_unit", TIME_UNITS), ("force_unit", FORCE_UNITS),
                            ("delimiter", dict(DELIMITERS, auto=None))):
            if getattr(self, name) not in known:
                choices = ", ".join(map(repr, known))
                raise InputError(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        for name in ("x_sign", "force_sign"):
            if getattr(self, name) not in (1, -1) or isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be 1 or -1, got {getattr(self, name)!r}")
        v = self.velocity_mm_s
        if v is not None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"velocity must be a positive number of mm/s, got {v!r}")
            if "t_s" in columns:
                raise InputError("both a time column and a velocity given: ambiguous, give one")
            if self.time_unit != "s":
                raise InputError("a time unit given with a velocity: there is no time column to convert")
        if not isinstance(self.sort_x, bool):
            raise InputError(f"sort_x must be True or False, got {self.sort_x!r}")
        if self.sort_x and v is None:
            raise InputError("sorting by x makes an insertion of a force-displacement curve: give its velocity too")


def read(path, fmt: Format = Format()) -> Reference:
    """The recording at ``path`` in mm·s·N; any problem is a one-line :class:`InputError`."""
    path = Path(path)
    with _open(path) as f:
        try:
            lines = _content(f)
            first_no, first = next(lines, (0, None))
            if first is None:
                raise InputError(f"recording {path} is empty")
            delimiter, header, index = _layout(path, fmt, first)
            skip = first_no if header else first_no - 1
            rows = itertools.filterfalse(str.isspace, f)  # in C; loadtxt drops the comments
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data": checked below
                data = np.loadtxt(rows if header else itertools.chain([first], rows),
                                  delimiter=DELIMITERS[delimiter], usecols=tuple(index.values()),
                                  ndmin=2, comments="#", quotechar='"')
        except UnicodeDecodeError:
            raise _not_utf8(path) from None
        except InputError:
            raise
        except ValueError as e:
            raise _bad_row(path, delimiter, skip, index, e) from None
        except OSError as e:
            raise InputError(f"cannot read recording {path}: {e.strerror or e}") from None
    if len(data) < 2:
        raise InputError(f"recording {path} has {len(data)} data row(s): a reference needs at least two samples")
    columns = {name: data[:, i] for i, name in enumerate(index)}
    where = lambda sample: _line_of(path, delimiter, skip, sample)
    for name, a in columns.items():
        bad = ~np.isfinite(a)
        if bad.any():
            sample = int(np.argmax(bad))
            raise InputError(f"recording {path} line {where(sample)}: {name} has a non-finite value at sample "
                             f"{sample + 1}")
    return Reference(**_converted(path, fmt, columns, where))


def check_plausible(reference: Reference, feed_range_mm=(0.0, 140.0)) -> list[str]:
    """Warnings about an unusual recording; :class:`InputError` for one absurd for this rig in mm·s·N."""
    t, x, force = reference.t_s, reference.x_mm, reference.force_N
    notes = []
    step = reference.sample_interval_s  # between distinct times: a log may repeat its timestamps
    span = t[-1] - t[0]
    if step >= MS_SLIP_STEP_S and span >= MS_SLIP_SPAN_S:
        raise InputError(f"recording samples every {step:.6g} s over {span:.6g} s: "
                         f"times look like milliseconds, give --time-unit ms")
    if span > MAX_SIMULATED_S:
        raise InputError(f"recording spans {span:.6g} s, beyond the {MAX_SIMULATED_S:g} s simulation cap")
    rate = 1.0 / step
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        notes.append(f"recording sampled at {rate:.6g} Hz, outside {MIN_RATE_HZ:g} Hz to {MAX_RATE_HZ:g} Hz")
    peak = float(np.max(np.abs(force)))
    if peak > MAX_FORCE_N:
        hint = ("give --force-unit mN if it is in millinewtons (raw counts need converting to N)"
                if peak * FORCE_UNITS["mN"] <= MAX_FORCE_N else "the force column must be in N or mN, check its unit")
        raise InputError(f"recording force reaches {peak:.6g} N, beyond {MAX_FORCE_N:g} N for this rig: {hint}")
    start, noise = float(np.median(force[:START_SAMPLES])), noise_std(reference)
    floor = RISE_NOISE_FACTOR * noise
    if force.max() <= 0 or force.max() - start <= floor:
        why = ("it is negative throughout" if force.max() <= 0 else
               f"its peak is {force.max() - start:.3g} N above its start, noise {noise:.3g} N")
        hint = ", give --force-sign -1 if compression reads negative" if start - force.min() > floor else ""
        raise InputError(f"recording force never rises: {why}{hint}")
    ahead, back = float(x.max() - x[0]), float(x[0] - x.min())
    if back > ahead and back >= MIN_SPAN_MM:
        raise InputError(f"recording x_mm runs {back:.6g} mm below its start and {ahead:.6g} mm above it: the twin's "
                         f"needle advances toward +x; give --x-sign -1 if the rig's positions count down as it advances")
    lo, hi = feed_range_mm
    feed, moved = hi - lo, float(x.max() - x.min())
    if moved > feed:
        fits = MIN_SPAN_MM <= moved * LENGTH_UNITS["um"] <= feed
        raise InputError(f"recording displacement spans {moved:.6g} mm, more than the {feed:g} mm feed"
                         + (": give --x-unit um if it is in micrometres" if fits else ": check its unit"))
    if moved < MIN_SPAN_MM:
        fits = MIN_SPAN_MM <= moved * LENGTH_UNITS["m"] <= feed
        raise InputError(f"recording displacement spans {moved:.6g} mm, less than {MIN_SPAN_MM:g} mm"
                         + (": give --x-unit m if it is in metres" if fits else ": the needle barely moves"))
    return notes


def _open(path):
    try:
        return inputs.open_file(path, "recording", MAX_BYTES, "r", encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"reference file not found: {path}") from None
    except OSError as e:
        raise InputError(f"cannot read recording {path}: {e.strerror or e}") from None


def _content(f):
    """(line number, line) of the lines that hold data: not blank, not a comment (``#`` first)."""
    for number, line in enumerate(f, 1):
        if not line.isspace() and not line.startswith("#"):
            yield number, line


def _split(line, delimiter):
    """A row's fields as loadtxt sees them: inline comment cut, quotes removed, spaces stripped."""
    line = line.split("#", 1)[0]
    fields = line.split() if delimiter == "whitespace" else next(csv.reader([line], delimiter=delimiter))
    return [s.strip() for s in fields]


def _is_number(text):
    """Whether loadtxt parses ``text`` as a float (Python's float also takes underscores)."""
    try:
        float(text)
    except ValueError:
        return False
    return "_" not in text


def _layout(path, fmt, first):
    """(delimiter, whether the first row is a header, {our name: 0-based column}) of a file."""
    delimiter = fmt.delimiter
    if delimiter == "auto":
        delimiter = next((d for d in ("\t", ";", ",") if d in first), "whitespace")
    fields = _split(first, delimiter)
    header = not all(map(_is_number, fields)) if fmt.header == "auto" else fmt.header
    names = fields if header else None
    shown = f" (header: {','.join(fields)})" if header else f" (header-less, {len(fields)} columns)"
    wanted = dict(fmt.columns)
    if header:
        for name in NAMES:
            if name not in wanted and name in names and name not in wanted.values():
                wanted[name] = name
    else:
        for i, name in enumerate(NAMES[1:3] if fmt.velocity_mm_s else NAMES[:3]):
            if name not in wanted and i not in wanted.values():
                wanted[name] = i
    if fmt.velocity_mm_s is not None and "t_s" in wanted:
        raise InputError(f"recording {path} has a time column and a velocity was given: ambiguous, "
                         f"drop --velocity or map the time column away with --columns")
    if "t_s" not in wanted and fmt.velocity_mm_s is None:
        raise InputError(f"recording {path} has no time column t_s{shown}: map one with --columns t_s=COL, "
                         f"or give --velocity MM_S for a constant-speed force-displacement file")
    for name in ("x_mm", "force_N"):
        if name not in wanted:
            raise InputError(f"recording {path} has no column {name!r}{shown}: "
                             f"map one with --columns {name}=COL")
    index = {}
    for name, col in wanted.items():
        if isinstance(col, int):
            if col >= len(fields):
                raise InputError(f"recording {path} has no column index {col} for {name}{shown}")
        elif not header:
            raise InputError(f"recording {path} has no header{shown}: give column {name} as a 0-based index")
        elif col not in names:
            raise InputError(f"recording {path} has no column {col!r} for {name}{shown}")
        i = col if isinstance(col, int) else names.index(col)
        twin = next((other for other, j in index.items() if j == i), None)
        if twin:
            raise InputError(f"recording {path}: {twin} and {name} both map to field {i + 1}{shown}")
        index[name] = i
    return delimiter, header, index


def _rows(path, delimiter, skip):
    """(line number, fields) of the data rows after the first ``skip`` lines (the slow, exact pass)."""
    with _open(path) as f:
        for number, line in _content(f):
            if number > skip:
                yield number, _split(line, delimiter)


def _line_of(path, delimiter, skip, sample):
    """The file line holding 0-based data sample ``sample``."""
    return next(itertools.islice(_rows(path, delimiter, skip), sample, None))[0]


def _bad_row(path, delimiter, skip, index, error):
    """The first row that is too short for a needed column or holds a non-number there."""
    for number, fields in _rows(path, delimiter, skip):
        for name, i in index.items():
            if i >= len(fields):
                return InputError(f"recording {path} line {number} has {len(fields)} fields, "
                                  f"too few for {name} (field {i + 1}): ragged rows")
            if not _is_number(fields[i]):
                return InputError(f"recording {path} line {number}, field {i + 1} ({name}): "
                                  f"{fields[i]!r} is not a number")
    return InputError(f"recording {path}: {error}")


def _not_utf8(path):
    data = path.read_bytes()
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        return InputError(f"recording {path} is not UTF-8 text: line {line} holds byte {data[e.start]:#04x}")
    return InputError(f"recording {path} is not UTF-8 text")


def _converted(path, fmt, columns, where):
    """Our signals in mm·s·N from the file's columns in its units."""
    scale = lambda a, factor: a if factor == 1 else a * factor
    out = {"x_mm": scale(columns["x_mm"], fmt.x_sign * LENGTH_UNITS[fmt.x_unit]),
           "force_N": scale(columns["force_N"], fmt.force_sign * FORCE_UNITS[fmt.force_unit])}
    for name, factor in (("target_mm", fmt.x_sign * LENGTH_UNITS[fmt.x_unit]), ("theta_deg", 1),
                         ("deformation_mm", fmt.x_sign * LENGTH_UNITS[fmt.deformation_unit])):
        if name in columns:
            out[name] = scale(columns[name], factor)
    if fmt.velocity_mm_s is None:
        t = scale(columns["t_s"], TIME_UNITS[fmt.time_unit])
        back = np.diff(t) < 0
        if back.any():
            sample = int(np.argmax(back)) + 1
            raise InputError(f"recording {path} line {where(sample)}: time t_s decreases at sample {sample + 1}")
    else:
        if fmt.sort_x:
            order = np.argsort(out["x_mm"], kind="stable")
            out = {name: a[order] for name, a in out.items()}
        x = out["x_mm"]
        back = np.diff(x) < 0
        if back.any():
            line = where(int(np.argmax(back)) + 1)
            raise InputError(f"recording {path} line {line}: x decreases, but a constant-speed insertion "
                             f"(velocity given) never moves back (a curve digitised in any order: --sort-x; positions that "
                             f"count down as the needle advances: --x-sign -1)")
        t = (x - x[0]) / fmt.velocity_mm_s
    return dict(out, t_s=t)
