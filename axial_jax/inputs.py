"""What a user hands in, checked: input files opened safely (regular files only, opened without blocking, within
a size bound), the counts, seeds and levels of a command line (:func:`positive_int`, :func:`seed`,
:func:`non_negative`), and the positive finite fields of a config (:func:`positive_finite`).

A FIFO with no writer would block ``open`` forever and ``/dev/zero`` never ends, so a path that
is not a regular file is refused in one line (:class:`~axial_jax.errors.InputError`), as is a
file larger than the bound its reader sets. Other ``OSError`` (not found, no permission) pass
through to the reader, which names them in its own words.
"""

import argparse
import glob
import math
import os
import stat

from axial_jax.errors import InputError

MIB = 1 << 20

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


FILES = {"reference": "reference file", "validate": "reference file", "config": "config file",
         "scene": "scene file", "data": "data file", "identified": "identified result"}
"""The parsed arguments that name input files (a list where the flag repeats), and the words their readers use."""


def named_files(args):
    """(argument name, its reader's words, path) of each input file the parsed arguments name (:data:`FILES`)."""
    for name, what in FILES.items():
        given = getattr(args, name, None)
        for path in given if isinstance(given, list) else [given]:
            if path is not None:
                yield name, what, path


def present(args):
    """Refuse an input file that does not exist, in its reader's words, before any library is imported (a glob
    pattern is its command's to expand)."""
    for _, what, path in named_files(args):
        if not glob.has_magic(path) and not os.path.lexists(path):
            raise InputError(f"{what} not found: {path}")


def kind(mode: int) -> str:
    """What a ``st_mode`` is, in words: 'a directory', 'a FIFO', ..., 'a regular file'."""
    return next((name for test, name in _KINDS if test(mode)), "a regular file" if stat.S_ISREG(mode) else
                "not a regular file")


def open_file(path, what: str, limit_bytes: int, mode: str = "rb", **kwargs):
    """``path`` opened for reading when it is a regular file of at most ``limit_bytes``; ``what`` names it in
    the error ('config file', 'recording'). ``kwargs`` go to :func:`open` (encoding, newline)."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # a FIFO opens at once, writer or not
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputError(f"{what} {path} is {kind(info.st_mode)}, not a regular file")
        if info.st_size > limit_bytes:
            raise InputError(f"{what} {path} holds {info.st_size / MIB:.1f} MiB, more than the "
                             f"{limit_bytes / MIB:g} MiB a {what} may hold")
        os.set_blocking(fd, True)
        return os.fdopen(fd, mode, **kwargs)
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path, what: str, limit_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``limit_bytes`` (also when it grows while read)."""
    with open_file(path, what, limit_bytes) as f:
        data = f.read(limit_bytes + 1)
    if len(data) > limit_bytes:
        raise InputError(f"{what} {path} holds more than the {limit_bytes / MIB:g} MiB a {what} may hold")
    return data


def _argument(convert, fits, expected: str):
    """argparse type: ``convert(text)`` where the value ``fits``, else an error saying what was ``expected``."""

    def parse(text):
        try:
            value = convert(text)
        except ValueError:
            value = None
        if value is None or not fits(value):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}")
        return value

    return parse


positive_int = _argument(int, lambda v: 1 <= v < 2**31, "a positive integer")
"""argparse type: an integer >= 1 (and below 2**31: batch sizes and caps, not seeds)."""

seed = _argument(int, lambda v: 0 <= v < 2**32, "an integer in [0, 2**32)")
"""argparse type: a PRNG seed."""

non_negative = _argument(float, lambda v: 0 <= v < math.inf, "a finite number >= 0")
"""argparse type: a finite number >= 0 (a noise level, N or mm)."""


def positive_or(word: str, what: str, means=None):
    """argparse type: ``word`` (read as ``means``) or a positive finite number, ``what`` naming it in the error."""
    number = _argument(float, lambda v: 0 < v < math.inf, f"{word} or {what}")
    return lambda text: means if text == word else number(text)


def positive_finite(config, names, or_zero=False):
    """Raise InputError unless each named field of ``config`` is finite and > 0 (>= 0 ``or_zero``): the
    one check the configs' scales, levels and tolerances share."""
    for name in names:
        value = getattr(config, name)
        if not (0 <= value if or_zero else 0 < value) or not value < float("inf"):
            what = "a finite number >= 0" if or_zero else "a positive finite number"
            raise InputError(f"{name} must be {what}, got {value}")
