"""Atomic file writes: a result is complete on disk or not there at all."""

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def writing(path, mode="w"):
    """Open a temporary file beside ``path``; on success rename it over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as f:
            yield f
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it owner-only
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


@contextmanager
def directory(path):
    """A staging directory that replaces ``path`` (created or refilled) only on success.

    Files already in ``path`` that the new result does not write are kept.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    try:
        yield stage
        path.mkdir(exist_ok=True)
        for item in stage.iterdir():
            os.replace(item, path / item.name)
        stage.rmdir()
    except BaseException:
        for item in stage.iterdir():
            item.unlink()
        stage.rmdir()
        raise
