"""What a user hands in, checked: input files opened safely (regular files only, opened without blocking, within
a size bound), the counts of a command line (:func:`positive_int`), and the positive finite fields of a
config (:func:`positive_finite`).

A FIFO with no writer would block ``open`` forever and ``/dev/zero`` never ends, so a path that
is not a regular file is refused in one line (:class:`~axial_jax.errors.InputError`), as is a
file larger than the bound its reader sets. Other ``OSError`` (not found, no permission) pass
through to the reader, which names them in its own words.
"""

import argparse
import os
import stat

from axial_jax.errors import InputError

MIB = 1 << 20

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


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


def positive_int(text):
    """argparse type: an integer >= 1 (and below 2**31: batch sizes and caps, not seeds)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value < 2**31:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def positive_or(word: str, what: str, means=None):
    """argparse type: ``word`` (read as ``means``) or a positive finite number, ``what`` naming it in the error."""

    def parse(text):
        if text == word:
            return means
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not 0 < value < float("inf"):
            raise argparse.ArgumentTypeError(f"expected {word} or {what}, got {text!r}")
        return value

    return parse


def positive_finite(config, names, or_zero=False):
    """Raise InputError unless each named field of ``config`` is finite and > 0 (>= 0 ``or_zero``): the
    one check the configs' scales, levels and tolerances share."""
    for name in names:
        value = getattr(config, name)
        if not (0 <= value if or_zero else 0 < value) or not value < float("inf"):
            what = "a finite number >= 0" if or_zero else "a positive finite number"
            raise InputError(f"{name} must be {what}, got {value}")
