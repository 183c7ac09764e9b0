"""A result directory is one whole run: under faults, SIGKILL at every step, concurrency, mount points."""

import errno
import os
import shutil
import signal
import subprocess
import time

import pytest

from axial_jax.errors import InputError
from axial_jax.output import atomic

OLD = {"result.json": "old", "history.npz": "old", "convergence.png": "old", "tissue.png": "old"}
NEW = {"result.json": "new", "history.npz": "new", "scatter.png": "new"}
STEPS = ("rename", "replace", "symlink", "unlink", "rmdir", "mkdir")
"""The ``os`` calls a directory write makes, besides the exchange itself."""


def _write(out, files):
    with atomic.directory(out) as stage:
        for name, text in files.items():
            (stage / name).write_text(text)


def _seen(out):
    """What a user finds in ``out``: {name: text} of the entries that read as files (dot-files aside)."""
    if not out.exists():
        return {}
    return {n: (out / n).read_text() for n in os.listdir(out) if not n.startswith(".") and (out / n).is_file()}


def _leftovers(out):
    """Staging left beside ``out`` or inside it, and links that lead nowhere."""
    beside = [p.name for p in out.parent.iterdir() if p != out]
    inside = sorted(os.listdir(out / atomic.RUNS))[1:] if (out / atomic.RUNS).is_dir() else []
    dangling = [n for n in os.listdir(out) if not (out / n).exists()] if out.is_dir() else []
    return beside + inside + dangling


@pytest.fixture(params=["plain", "linked"])
def layout(request, monkeypatch):
    """Both layouts; the linked one as on a mount point."""
    if request.param == "linked":
        monkeypatch.setattr(atomic.os.path, "ismount", lambda path: True)
    return request.param


@pytest.fixture
def out(tmp_path):
    return tmp_path / "area" / "run"


def _counted(action=None, at=0):
    """Patches counting every step of a directory write; ``action()`` comes before step number ``at``."""
    calls = [0]

    def wrap(fn):
        def step(*args, **kwargs):
            calls[0] += 1
            if calls[0] == at:
                action()
            return fn(*args, **kwargs)
        return step
    patches = [(os, name, wrap(getattr(os, name))) for name in STEPS]
    return patches + [(atomic, "_exchange", wrap(atomic._exchange))], calls


def _fresh(out):
    """The old run alone in a fresh area."""
    if out.parent.exists():
        shutil.rmtree(out.parent)
    _write(out, OLD)


def _steps(out, monkeypatch):
    """How many steps writing the new run over the old takes."""
    _fresh(out)
    patches, calls = _counted()
    with monkeypatch.context() as m:
        for target, name, fn in patches:
            m.setattr(target, name, fn)
        _write(out, NEW)
    return calls[0]


def _raise():
    raise OSError(errno.EIO, "injected fault")


def _kill():
    os.kill(os.getpid(), signal.SIGKILL)


def _then_cleaned_up(out, step):
    _write(out, {"result.json": "next"})
    assert _seen(out) == {"result.json": "next"} and not _leftovers(out), f"after step {step}"


def test_writing_replaces_a_file_and_refuses_a_directory(tmp_path):
    target = tmp_path / "a.txt"
    for text in ("one", "two"):
        with atomic.writing(target) as f:
            f.write(text)
    assert target.read_text() == "two" and os.listdir(tmp_path) == ["a.txt"]
    with pytest.raises(InputError, match="is a directory"):
        with atomic.writing(tmp_path):
            pass


def test_a_new_run_replaces_the_old_whole_readable_by_all(layout, out):
    mask = os.umask(0o022)
    try:
        _write(out, OLD)
        _write(out, NEW)
    finally:
        os.umask(mask)
    assert _seen(out) == NEW and not _leftovers(out)  # tissue.png and convergence.png are gone
    assert (out.stat().st_mode & 0o777) == 0o755 and ((out / "result.json").stat().st_mode & 0o777) == 0o644
    assert ((out / "result.json").resolve().parent.stat().st_mode & 0o777) == 0o755
    with pytest.raises(InputError, match="not a directory"):
        _write(out / "result.json", NEW)


def test_a_failed_step_leaves_one_whole_run(layout, out, monkeypatch):
    """Each step of the write raises in turn: the user finds the old run or the new, whole."""
    steps, found = _steps(out, monkeypatch), set()
    for step in range(1, steps + 1):
        _fresh(out)
        patches, _ = _counted(_raise, step)
        with monkeypatch.context() as m:
            for target, name, fn in patches:
                m.setattr(target, name, fn)
            try:
                _write(out, NEW)
            except OSError:
                pass
        seen = _seen(out)
        assert seen in (OLD, NEW), f"step {step} of {steps} failed: {seen}"
        found.add(seen["result.json"])
        _then_cleaned_up(out, step)
    assert steps > 5 and found == {"old", "new"}


def test_sigkill_at_every_step_leaves_one_whole_run(layout, out, monkeypatch):
    """A child process writing the new run is SIGKILLed before each step in turn; the next write cleans up."""
    steps, found = _steps(out, monkeypatch), set()
    for step in range(1, steps + 1):
        _fresh(out)
        pid = os.fork()
        if pid == 0:  # the child: its own os and atomic, patched to die
            try:
                for target, name, fn in _counted(_kill, step)[0]:
                    setattr(target, name, fn)
                _write(out, NEW)
            finally:
                os._exit(0)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, f"step {step}"
        seen = _seen(out)
        assert seen in (OLD, NEW), f"killed before step {step} of {steps}: {seen}"
        found.add(seen["result.json"])
        _then_cleaned_up(out, step)
    assert steps > 5 and found == {"old", "new"}


def _snapshot(out):
    """One run's files as a careful reader gets them (through one open directory), or None if it was
    replaced while being read."""
    base = out / atomic.CURRENT if (out / atomic.CURRENT).exists() else out
    fd = os.open(base, os.O_RDONLY | os.O_DIRECTORY)
    try:
        texts = {}
        for name in os.listdir(fd):
            if not name.startswith("."):
                f = os.open(name, os.O_RDONLY, dir_fd=fd)
                texts[name] = os.read(f, 100).decode()
                os.close(f)
        return texts if os.path.samestat(os.fstat(fd), os.stat(base)) else None
    except FileNotFoundError:
        return None
    finally:
        os.close(fd)


def _run(tag, i):
    return {"result.json": f"{tag}{i}", f"{tag}.png": f"{tag}{i}", f"{i % 3}.png": f"{tag}{i}"}


def test_concurrent_writers_each_write_a_whole_run_and_the_last_wins(layout, out):
    """Two processes write slowed runs into one directory: result.json is never absent, each run whole."""
    _write(out, _run("a", 0))
    slow = lambda fn: lambda *a, **k: (time.sleep(0.002), fn(*a, **k))[1]
    pids = []
    for tag in ("a", "b"):
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                os.replace, atomic._exchange = slow(os.replace), slow(atomic._exchange)
                for i in range(15):
                    _write(out, _run(tag, i))
                code = 0
            finally:
                os._exit(code)
        pids.append(pid)
    statuses, views = {}, 0
    while len(statuses) < len(pids):
        assert (out / "result.json").is_file()  # never absent
        view = _snapshot(out)
        if view is not None:
            tag = view["result.json"]
            assert view == _run(tag[0], int(tag[1:])), view  # one run, whole
            views += 1
        for pid in set(pids) - set(statuses):
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                statuses[pid] = status
    assert list(statuses.values()) == [0, 0] and views > 10
    tag = _seen(out)["result.json"]
    assert _seen(out) == _run(tag[0], 14) and not _leftovers(out)


def _mount(path, *options):
    """Mount a tmpfs at ``path``; False where this process may not mount."""
    path.mkdir(parents=True, exist_ok=True)
    flags = ["-o", ",".join(options)] if options else []
    return bool(shutil.which("mount")) and subprocess.run(
        ["mount", "-t", "tmpfs", *flags, "tmpfs", str(path)], capture_output=True).returncode == 0


@pytest.fixture
def volume(tmp_path):
    """A real mount point (tmpfs) in a read-only parent, as a container volume; skipped where mounting fails."""
    parent, path = tmp_path / "root", tmp_path / "root" / "volume"
    if not _mount(parent):
        pytest.skip("cannot mount a tmpfs here")
    path.mkdir()
    _mount(path)
    subprocess.run(["mount", "-o", "remount,ro", str(parent)], check=True)
    yield path
    for p in (path, parent):
        subprocess.run(["umount", "-l", str(p)], check=True)


def test_a_mount_point_in_a_read_only_parent_is_replaced_whole_through_links(volume):
    _write(volume, OLD)
    _write(volume, NEW)
    assert _seen(volume) == NEW and not _leftovers(volume)
    assert os.readlink(volume / "result.json") == f"{atomic.CURRENT}/result.json"
    assert sorted(os.listdir(volume)) == [atomic.CURRENT, atomic.RUNS, *sorted(NEW)]
