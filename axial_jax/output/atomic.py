"""Atomic writes: a file or a result directory on disk is one whole version, never a mix.

A file (:func:`writing`) is written to ``.NAME.*.tmp`` beside it and renamed over it.

A result directory ``OUT`` (:func:`directory`) has one of two layouts:

* **plain** (the usual case): ``OUT/`` is an ordinary directory of the run's files. The new run
  is written whole into ``PARENT/.OUT.*.tmp/`` and exchanged with ``OUT`` in one
  ``renameat2(RENAME_EXCHANGE)`` (one rename when ``OUT`` is new); the old run, now at the
  staging path, is then removed.
* **linked**, where the plain one cannot work: ``OUT`` is a mount point (a container volume
  cannot be renamed), its parent is not writable, or its filesystem refuses the exchange (NFS)::

      OUT/.runs/ID/result.json ...   each run, written whole
      OUT/.current -> .runs/ID       the run in place, replaced by one rename
      OUT/result.json -> .current/result.json   one link per file name of the run

  Links for the new run's names are added before ``.current`` is switched (until then they
  lead nowhere, as if absent); entries the new run lacks are removed right after.

Either way ``OUT/result.json``, ``OUT/history.npz``, ``OUT/*.png`` read as files of one run:
the old one until the new one takes its place whole; nothing of an earlier run stays. Each
writer stages its own run, so of concurrent writers the last to swap wins. Writers hold a
shared ``flock`` on the staging area (``PARENT``, or ``OUT`` when linked) while they write; one
that gets it exclusively knows no other is active and first removes what killed writers left
(``PARENT/.OUT.*.tmp``, runs in ``OUT/.runs`` other than the current one).
"""

import ctypes
import errno
import fcntl
import glob
import os
import shutil
import tempfile
from contextlib import contextmanager, suppress
from pathlib import Path

from axial_jax import interrupt
from axial_jax.errors import InputError

RUNS, CURRENT = ".runs", ".current"
KEEP = {RUNS, CURRENT, "lost+found"}
"""Entries of a linked ``OUT`` that are not files of a run (``lost+found``: a volume's own)."""

_REFUSED = {errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EXDEV, errno.EBUSY}
"""Errors by which a filesystem refuses RENAME_EXCHANGE."""


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def writing(path, mode="w"):
    """Open a temporary file beside ``path``; on success rename it over ``path``."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path} is a directory; give a file name")
    if path.exists() and not path.is_file():  # a rename would replace the device, FIFO or socket itself
        raise InputError(f"{path} is not a regular file; give a file name")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it owner-only
        interrupt.check()  # an interrupted run replaces nothing
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


@contextmanager
def directory(path):
    """A staging directory that, on success, replaces the directory ``path`` whole in one step."""
    path = Path(os.path.realpath(path))
    if path.exists() and not path.is_dir():
        raise InputError(f"{path} exists and is not a directory")
    path.parent.mkdir(parents=True, exist_ok=True)
    plain = not os.path.ismount(path) and _exchanges(path)
    with (_plain if plain else _linked)(path) as stage:
        yield stage


def _exchange(a, b):
    """Swap the entries ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``)."""
    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if renameat2 is None:
        raise OSError(errno.ENOSYS, "renameat2 is not available", str(a))
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange):
        code = ctypes.get_errno()
        raise OSError(code, os.strerror(code), str(a), None, str(b))


def _exchanges(path) -> bool:
    """Whether a run can be staged beside ``path`` and exchanged with it (tried on two probes)."""
    try:
        a = tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError:
        return False
    b = a[:-len(".tmp")] + "-probe.tmp"
    try:
        os.mkdir(b)
        _exchange(a, b)
        return True
    except OSError as e:
        return e.errno not in _REFUSED
    finally:
        for p in (a, b):
            with suppress(OSError):
                os.rmdir(p)


@contextmanager
def _active(area, clean):
    """Hold a shared lock on the directory ``area``; first ``clean()`` it if no other writer holds one."""
    fd = os.open(area, os.O_RDONLY | os.O_DIRECTORY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # another writer is active (or locks are unsupported): leave leftovers be
            pass
        else:
            clean()
        fcntl.flock(fd, fcntl.LOCK_SH)
        yield
    finally:
        os.close(fd)


def _remove(path):
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with suppress(FileNotFoundError):
            os.unlink(path)


@contextmanager
def _plain(path):
    prefix = f".{path.name}."
    leftovers = lambda: [_remove(p) for p in path.parent.glob(f"{glob.escape(prefix)}*.tmp")]
    with _active(path.parent, leftovers):
        stage = Path(tempfile.mkdtemp(dir=path.parent, prefix=prefix, suffix=".tmp"))
        try:
            yield stage
            os.chmod(stage, 0o777 & ~_umask())  # mkdtemp makes it owner-only
            interrupt.check()
            _swap(stage, path)
        finally:
            shutil.rmtree(stage, ignore_errors=True)  # the old run, or the failed new one


def _swap(stage, path):
    """Put ``stage`` at ``path`` in one step; what was at ``path`` ends up at ``stage``."""
    while True:
        try:
            return _exchange(stage, path)
        except FileNotFoundError:  # no old run
            try:
                return os.rename(stage, path)
            except OSError as e:  # another writer's run got there first
                if e.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                    raise


@contextmanager
def _linked(path):
    path.mkdir(exist_ok=True)
    runs = path / RUNS
    with _active(path, lambda: _tidy(path)):
        runs.mkdir(exist_ok=True)
        stage = Path(tempfile.mkdtemp(dir=runs))
        try:
            yield stage
            os.chmod(stage, 0o777 & ~_umask())
            interrupt.check()
            old = _switch(path, stage)
        except BaseException:
            if _current(path) != stage:  # failed before the switch
                shutil.rmtree(stage, ignore_errors=True)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _current(out):
    """The run ``out/.current`` leads to, or None."""
    try:
        return out / os.readlink(out / CURRENT)
    except OSError:
        return None


def _tidy(out):
    """Remove runs (and a link being made) that killed writers left in ``out/.runs``."""
    runs, current = out / RUNS, _current(out)
    for name in os.listdir(runs) if runs.is_dir() else ():
        if runs / name != current:
            _remove(runs / name)


def _link(out, name, target):
    """Make ``out/name`` a link to ``target``, replacing whatever is there in one rename."""
    with suppress(OSError):
        if os.readlink(out / name) == target:
            return
    tmp = out / RUNS / ".link"
    with suppress(FileNotFoundError):
        os.unlink(tmp)
    os.symlink(target, tmp)
    os.replace(tmp, out / name)


def _switch(out, run):
    """Make ``run`` the current run of ``out``; return the run it displaced (or None)."""
    fd = os.open(out / RUNS, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # one switch at a time
        names = set(os.listdir(run))
        for name in names:
            _link(out, name, f"{CURRENT}/{name}")
        old = _current(out)
        _link(out, CURRENT, f"{RUNS}/{run.name}")
        for entry in set(os.listdir(out)) - names - KEEP:
            _remove(out / entry)
        return old
    finally:
        os.close(fd)
