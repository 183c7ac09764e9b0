"""Output paths are checked before any computation: exit 2, one line, no traceback, nothing written."""

import errno
import json
import os
import shutil
import subprocess
import tempfile

import pytest

from axial_jax.cli.main import main
from axial_jax.output import atomic
from axial_jax.output import checks as outputs

DIRECTORY_COMMANDS = ("identify", "compensate", "velocity", "landscape")


def _tree(root):
    return sorted((d, tuple(sorted(fs)), tuple(sorted(ds))) for d, ds, fs in os.walk(root))


def _refused(argv, capsys, root, message):
    before = _tree(root)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("axial-jax: error:") and err.count("\n") == 1 and "Traceback" not in err, err
    assert message in err, err
    assert _tree(root) == before  # nothing written, no probe left


@pytest.fixture
def area(tmp_path):
    """A file, a directory of other files, and a result directory to aim outputs at."""
    (tmp_path / "file").write_text("x")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("x")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "result.json").write_text(json.dumps({"command": "identify"}))
    return tmp_path


def _mount(path, *options):
    flags = ["-o", ",".join(options)] if options else []
    return bool(shutil.which("mount")) and subprocess.run(
        ["mount", "-t", "tmpfs", *flags, "tmpfs", str(path)], capture_output=True).returncode == 0


@pytest.fixture
def readonly(tmp_path, monkeypatch):
    """A read-only directory: a read-only tmpfs where mounting works, else a probe that meets EROFS."""
    path = tmp_path / "ro"
    path.mkdir()
    if _mount(path, "ro"):
        yield path
        subprocess.run(["umount", "-l", str(path)], check=True)
        return
    mkstemp = tempfile.mkstemp

    def refused(*args, dir=None, **kwargs):
        if str(dir).startswith(str(path)):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS))
        return mkstemp(*args, dir=dir, **kwargs)
    monkeypatch.setattr(outputs.tempfile, "mkstemp", refused)
    yield path


@pytest.mark.parametrize("command", DIRECTORY_COMMANDS)
@pytest.mark.parametrize("case, message", [
    ("file", "is a file; give a directory"),
    ("file/run", "which is not a directory"),
    ("notes", "holds files but no result.json"),
])
def test_a_result_directory_output_is_checked_first(command, case, message, area, capsys):
    _refused([command, "--out", str(area / case)], capsys, area, message)


@pytest.mark.parametrize("command", DIRECTORY_COMMANDS)
@pytest.mark.parametrize("case, message", [("run", "cannot be written"), ("new/run", "cannot be created")])
def test_a_result_directory_output_in_a_read_only_place_is_refused(command, case, message, readonly, capsys):
    _refused([command, "--out", str(readonly / case)], capsys, readonly.parent, message)


@pytest.mark.parametrize("case, message", [
    ("run", "is a directory; give a file name"),
    ("file/ref.csv", "which is not a directory"),
])
def test_a_simulate_output_is_checked_first(case, message, area, capsys):
    _refused(["simulate", "--out", str(area / case)], capsys, area, message)


@pytest.mark.parametrize("case, message", [("ref.csv", "cannot be written"), ("new/ref.csv", "cannot be created")])
def test_a_simulate_output_in_a_read_only_place_is_refused(case, message, readonly, capsys):
    _refused(["simulate", "--out", str(readonly / case)], capsys, readonly.parent, message)


@pytest.mark.parametrize("case, message", [
    ("notes", "is a directory; give a file name"),
    ("file/report.html", "which is not a directory"),
])
def test_a_report_output_is_checked_first(case, message, area, capsys):
    _refused(["report", str(area / "run"), "--out", str(area / case)], capsys, area, message)


def test_a_report_into_a_read_only_result_directory_is_refused(readonly, area, capsys):
    _refused(["report", str(area / "run"), "--out", str(readonly / "report.html")], capsys, area.parent,
             "cannot be written")


def test_a_result_directory_named_png_inside_a_result_does_not_stop_the_report(area, capsys):
    (area / "run" / "odd.png").mkdir()
    assert main(["report", str(area / "run")]) == 0
    assert (area / "run" / "report.html").is_file() and "odd.png" not in (area / "run" / "report.html").read_text()


def test_distributed_without_a_cluster_is_one_line(area, capsys):
    _refused(["--distributed", "simulate", "--out", str(area / "ref.csv")], capsys, area, "--distributed")


def test_a_failed_result_write_is_one_line(area, capsys, monkeypatch):
    def full(*args):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(args[1]))
    monkeypatch.setattr(atomic.os, "replace", full)
    _refused(["report", str(area / "run")], capsys, area, "No space left on device")
