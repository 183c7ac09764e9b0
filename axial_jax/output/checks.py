"""Output paths checked before any computation, so a run that could not write its result fails first.

Each problem is an :class:`InputError` naming the flag: a file where a directory is wanted or
the other way round, a path under a file, a directory that is not a result, a location that
cannot be written (probed by creating and removing a file) or created. A check creates nothing.
"""

import os
import tempfile
from pathlib import Path

from axial_jax.errors import InputError
from axial_jax.output.atomic import KEEP

FILE_OUTPUTS = ("simulate", "report")
"""Commands whose ``--out`` is a file; every other command's is a result directory."""


def check(args):
    """Check the parsed command line's output path (``report``: default ``DIR/report.html``)."""
    out = getattr(args, "out", None)
    if args.command == "report" and out is None:
        if not os.path.isdir(args.dir):
            return  # the report names the missing result directory itself
        out = os.path.join(args.dir, "report.html")
    if out is None:
        return
    (file if args.command in FILE_OUTPUTS else directory)(out, "--out")


def file(path, flag):
    """A file that can be written (created or replaced)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{flag} {path} is a directory; give a file name")
    _writable(path, _existing_parent(path, flag), flag)


def directory(path, flag):
    """A result directory that can be written: new, empty or holding an earlier result."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{flag} {path} is a file; give a directory")
    replaceable(path, flag)
    where = _existing_parent(path, flag)
    if path.is_dir() and (os.path.ismount(path) or _probe(where)):  # the result is then staged inside
        where = path
    _writable(path, where, flag)


def replaceable(path, flag):
    """Refuse a directory a result would wipe: one holding files but no ``result.json`` (``--out ~``)."""
    path = Path(path)
    if path.is_dir() and not os.path.lexists(path / "result.json") and set(os.listdir(path)) - KEEP:
        raise InputError(f"{flag} {path} holds files but no result.json; give a new, empty or result directory")


def _existing_parent(path, flag) -> Path:
    """The nearest existing directory above ``path``."""
    parent = Path(os.path.abspath(path)).parent
    while not os.path.lexists(parent):
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"{flag} {path} is under {parent}, which is not a directory")
    return parent


def _probe(directory):
    """The error creating a file in ``directory`` gives, or None."""
    try:
        fd, name = tempfile.mkstemp(dir=directory, prefix=".axial-jax-probe.")
    except OSError as e:
        return e
    os.close(fd)
    os.unlink(name)
    return None


def _writable(path, where, flag):
    error = _probe(where)
    if error is not None:
        target = Path(os.path.abspath(path))
        what = "written" if where in (target, target.parent) else "created"
        raise InputError(f"{flag} {path} cannot be {what}: {where}: {error.strerror}")
