"""Output paths checked before any computation, so a run that could not write its result fails first.

Each problem is an :class:`InputError` naming the flag: a file where a directory is wanted or
the other way round, a device, FIFO or socket, a path under a file, a directory that is not a
result or holds files no result writes, an input of the same run, a file of a result, a location
that cannot be written (probed by creating and removing a file) or created. A check creates nothing.
"""

import fnmatch
import os
import tempfile
from pathlib import Path

from axial_jax.errors import InputError
from axial_jax.inputs import kind, named_files
from axial_jax.output.atomic import KEEP

FILE_OUTPUTS = ("simulate", "report")
"""Commands whose ``--out`` is a file; every other command's is a result directory."""

OWN = ("result.json", "report.html", "fit.csv", "summary.md", "*.png", "*.npz")
"""Names of the files a result directory holds (its report, a benchmark's summary.md among them); any other file there is the user's,
and a new run, which replaces the directory whole, would delete it: refused."""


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
    _not_an_input(out, args, args.command not in FILE_OUTPUTS)


def _not_an_input(out, args, whole_directory):
    """Refuse an output that would replace (or, a result directory, hold) an input of the same run (``report``'s
    result directory is guarded by the rule on a result's own files)."""
    target = os.path.realpath(out)
    for name, _, path in named_files(args):
        if os.path.exists(path):
            source = os.path.realpath(path)
            if source == target or (whole_directory and source.startswith(target.rstrip(os.sep) + os.sep)):
                raise InputError(f"--out {out} would replace --{name} {path}, an input of this run; "
                                 "give another --out")


def file(path, flag):
    """A file that can be written (created or replaced)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{flag} {path} is a directory; give a file name")
    if path.exists() and not path.is_file():
        raise InputError(f"{flag} {path} is {kind(path.stat().st_mode)}, not a regular file; give a file name")
    if os.path.lexists(path.parent / "result.json") and path.name != "report.html" and _own(path.name):
        raise InputError(f"{flag} {path} is a file of the result in {path.parent}; give another name")
    _writable(path, _existing_parent(path, flag), flag)


def directory(path, flag):
    """A result directory that can be written: new, empty or holding an earlier result."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        what = "a file" if path.is_file() else f"{kind(path.stat().st_mode)}, not a directory"
        raise InputError(f"{flag} {path} is {what}; give a directory")
    replaceable(path, flag)
    where = _existing_parent(path, flag)
    if path.is_dir() and (os.path.ismount(path) or _probe(where)):  # the result is then staged inside
        where = path
    _writable(path, where, flag)


def replaceable(path, flag):
    """Refuse a directory a result would wipe: one holding files but no ``result.json`` (``--out ~``), or a
    result holding files no result writes (a recording, a configuration: :data:`OWN`)."""
    path = Path(path)
    if not path.is_dir():
        return
    names = set(os.listdir(path)) - KEEP
    if not os.path.lexists(path / "result.json"):
        if names:
            raise InputError(f"{flag} {path} holds files but no result.json; give a new, empty or result directory")
        return
    foreign = sorted(n for n in names if not _own(n))
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise InputError(f"{flag} {path} holds files no result writes ({shown}), which a new run would delete; "
                         "move them or give another directory")


def _own(name) -> bool:
    return any(fnmatch.fnmatchcase(name, pattern) for pattern in OWN)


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
