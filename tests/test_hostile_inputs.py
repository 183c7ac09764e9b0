"""Hostile inputs against the command line (issue 12): 51 cases over every class of its "Why" list.

- mixed results (1 case here: an older run's extra file is gone after a new run; killing the writer at
  every step and concurrent writers: tests/test_atomic.py),
- output paths (5; the full matrix, read-only places included: tests/test_outputs.py),
- implausible input accepted (24),
- tracebacks on bad input (15),
- misleading messages (6; memory of a large CSV: tests/test_recording.py).

Every refusal asserts exit status 2, exactly one stderr line ``axial-jax: error: ...`` naming the problem,
no traceback, and nothing written (the test's directory is unchanged). Each is refused by a check that
runs before any rollout, so the whole file takes seconds, not minutes.
"""

import json
import os
import resource
import subprocess
import sys

import numpy as np
import pytest

from axial_jax.cli.main import main

SEED_2_63 = str(2**63)
HUGE = str(2**31 - 1)  # the largest count positive_int accepts


def _tree(root):
    return sorted((d, tuple(sorted(fs)), tuple(sorted(ds))) for d, ds, fs in os.walk(root))


def _one_line(err, message):
    assert err.startswith("axial-jax: error:") and err.count("\n") == 1, err
    assert "Traceback" not in err and message in err, err


def _refused(argv, root, capsys, message):
    before = _tree(root)
    assert main(argv) == 2
    _one_line(capsys.readouterr().err, message)
    assert _tree(root) == before  # nothing written at --out, nor anywhere else


def recording(t=None, force=None, x=None, rate_hz=1000.0, span_s=4.0):
    """A plausible puncture (t_s, x_mm, force_N, deformation_mm): x ramps to 30 mm at 12.3 mm/s and holds."""
    t = np.arange(0.0, span_s, 1.0 / rate_hz) if t is None else t
    x = np.minimum(t * 12.3, 30.0) if x is None else x
    force = np.clip(1.5 * np.minimum(t / 1.6, 1.0) + 0.5 * np.sin(3.0 * t) * (t > 1.6), 0.0, None) \
        if force is None else force
    return np.column_stack([t, x, force, np.minimum(t / 2.4, 1.0)])


def write_csv(path, rows, bom=False, newline="\n", trailing="", header="t_s,x_mm,force_N,deformation_mm"):
    lines = [header] + [",".join(f"{v:.6g}" for v in row) for row in rows]
    path.write_bytes(((("\ufeff" if bom else "") + newline.join(lines) + newline + trailing)).encode())
    return str(path)


@pytest.fixture
def area(tmp_path):
    """Inputs to aim at, made before the snapshot: a plausible recording, a file, a result directory."""
    write_csv(tmp_path / "good.csv", recording())
    (tmp_path / "file").write_text("x")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "result.json").write_text(json.dumps({"command": "identify"}))
    (tmp_path / "notes").mkdir()
    return tmp_path


# --- mixed results -----------------------------------------------------------------------------------

def test_an_older_runs_extra_file_is_gone_after_a_new_run(area, capsys):
    out = area / "run"
    (out / "tissue.png").write_bytes(b"old run")
    argv = ["identify", "--reference", str(area / "good.csv"), "--engine", "reduced", "--particles", "4",
            "--repeats", "1", "--iterations", "1", "--quiet", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    assert "Traceback" not in capsys.readouterr().err
    assert not (out / "tissue.png").exists() and json.loads((out / "result.json").read_text())["k_N_per_mm"] > 0
    assert not [n for n in os.listdir(area) if n.startswith(".")]  # no staging left beside it


# --- output paths ------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["identify", "--out", "{area}/file"], "is a file; give a directory"),
    (["landscape", "--out", "{area}/file/run"], "which is not a directory"),
    (["simulate", "--out", "{area}/run"], "is a directory; give a file name"),
    (["report", "{area}/run", "--out", "{area}/notes"], "is a directory; give a file name"),
    (["report", "{area}/notes"], "has no result.json"),
])
def test_output_paths(argv, message, area, capsys):
    _refused([a.format(area=area) for a in argv], area, capsys, message)


# --- implausible input -------------------------------------------------------------------------------

RECORDINGS = {
    "huge_force": (lambda: recording(force=np.full(4000, 1e300)), "recording force reaches 1e+300 N"),
    "milliseconds": (lambda: recording(t=np.arange(0.0, 4000.0, 1.0), x=np.minimum(np.arange(4000) * 0.0123, 30)),
                     "times look like milliseconds"),
    "negative_force": (lambda: recording(force=-recording()[:, 2] - 0.1), "force-sign"),
    "flat_force": (lambda: recording(force=np.full(4000, 0.3)), "force never rises"),
}


@pytest.mark.parametrize("case", RECORDINGS)
def test_an_implausible_recording_is_refused(case, area, capsys):
    rows, message = RECORDINGS[case]
    path = write_csv(area / f"{case}.csv", rows())
    _refused(["identify", "--reference", path, "--out", str(area / "out")], area, capsys, message)


@pytest.mark.parametrize("argv, message", [
    (["identify", "--reference", "{good}", "--bounds", "k_N_per_mm=1e6:1e9"], "k_N_per_mm"),
    (["identify", "--velocity", "1e9"], "--velocity"),
    (["simulate", "--velocity", "1e9"], "--velocity"),
    (["simulate", "--velocity", "1e-9"], "--velocity"),
    (["simulate", "--depth", "500"], "--depth 500 mm needs"),
    (["landscape", "--depth", "500"], "--depth 500 mm needs"),
    (["velocity", "--depth", "500"], "--depth 500 mm needs"),
    (["identify", "--seed", "4294967296"], "--seed: expected an integer in [0, 2**32)"),
    (["simulate", "--seed", "4294967296"], "--seed: expected an integer in [0, 2**32)"),
    (["compensate", "--seed", "4294967296"], "--seed: expected an integer in [0, 2**32)"),
    (["velocity", "--seed", "4294967296"], "--seed: expected an integer in [0, 2**32)"),
    (["landscape", "--seed", "4294967296"], "--seed: expected an integer in [0, 2**32)"),
    (["identify", "--reference", "{good}", "--depth", "40"], "--depth"),
    (["landscape", "--reference", "{good}", "--depth", "40"], "--depth"),
    (["identify", "--reference", "{good}", "--velocity", "3"], "a time column and a velocity"),
])
def test_an_implausible_flag_is_refused(argv, message, area, capsys):
    argv = [a.format(good=area / "good.csv") for a in argv]
    out = ["--out", str(area / ("out.csv" if argv[0] == "simulate" else "out"))]
    _refused(argv + out, area, capsys, message)


@pytest.mark.parametrize("toml, message", [
    ("[drive]\nmicrosteps = true\n", "[drive] microsteps must be an integer, got true"),
    ("[drive]\npitch_mm = true\n", "[drive] pitch_mm must be a number, got true"),
    ("[protocol]\nvelocity_mm_s = true\n", "[protocol] velocity_mm_s must be a number, got true"),
    ("[protocol]\nrotation = 1\n", "rotation must be true or false"),
])
def test_a_bool_for_a_number_and_back_is_refused(toml, message, area, capsys):
    (area / "c.toml").write_text(toml)
    _refused(["identify", "--config", str(area / "c.toml"), "--out", str(area / "out")], area, capsys, message)


# --- tracebacks on bad input -------------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["identify", "--seed", SEED_2_63], "--seed: expected an integer in [0, 2**32)"),
    (["simulate", "--seed", SEED_2_63], "--seed: expected an integer in [0, 2**32)"),
    (["compensate", "--seed", SEED_2_63], "--seed: expected an integer in [0, 2**32)"),
    (["velocity", "--seed", SEED_2_63], "--seed: expected an integer in [0, 2**32)"),
    (["landscape", "--seed", SEED_2_63], "--seed: expected an integer in [0, 2**32)"),
    (["identify", "--iterations", "99999999999"], "--iterations"),
    (["identify", "--depth", "1e12"], "--depth 1e+12 mm needs"),
    (["compensate", "--trials", HUGE], "rollouts needs at least"),
    (["compensate", "--dwell", "1e12"], "rollouts needs at least"),
    (["velocity", "--runs", HUGE], "rollouts needs at least"),
    (["landscape", "--grid-k", HUGE, "--grid-c", HUGE], "rollouts needs at least"),
    (["--distributed", "identify"], "--distributed"),
])
def test_what_used_to_be_a_traceback_is_one_line(argv, message, area, capsys):
    out = ["--out", str(area / ("out.csv" if "simulate" in argv else "out"))]
    _refused(argv + out, area, capsys, message)


def test_a_huge_identify_batch_is_one_line_before_allocating(area):
    """--repeats × --particles far past any memory: refused with the numbers. In a child process whose
    address space is capped, so that a missing check fails fast here instead of exhausting the machine."""
    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (32 * 2**30, 32 * 2**30))
    before = _tree(area)
    proc = subprocess.run([sys.executable, "-m", "axial_jax.cli.main", "identify", "--reference", str(area / "good.csv"),
                           "--repeats", "100000", "--particles", "100000", "--iterations", "1", "--engine",
                           "reduced", "--quiet", "--out", str(area / "out")],
                          capture_output=True, text=True, timeout=120, preexec_fn=cap)
    assert proc.returncode == 2, proc.stderr[-2000:]
    _one_line(proc.stderr, "rollouts needs at least")
    assert _tree(area) == before


def test_a_toml_that_is_not_utf8_is_one_line(area, capsys):
    (area / "c.toml").write_bytes("[pso]\n# r\xe9glage\nn_particles = 8\n".encode("latin-1"))
    _refused(["identify", "--config", str(area / "c.toml"), "--out", str(area / "out")], area, capsys,
             "is not UTF-8 text")


def test_a_directory_named_png_inside_a_result_does_not_stop_the_report(area, capsys):
    (area / "run" / "x.png").mkdir()
    assert main(["report", str(area / "run")]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert "x.png" not in (area / "run" / "report.html").read_text()


# --- misleading messages -----------------------------------------------------------------------------

def test_a_bom_crlf_and_trailing_blank_lines_are_read_so_the_real_problem_is_named(area, capsys):
    rows = recording()
    rows[:, 2] = -rows[:, 2] - 0.1
    path = write_csv(area / "bom.csv", rows, bom=True, newline="\r\n", trailing="\r\n\r\n")
    before = _tree(area)
    assert main(["identify", "--reference", path, "--out", str(area / "out")]) == 2
    err = capsys.readouterr().err
    _one_line(err, "force-sign")
    assert "no column" not in err and "not a number" not in err
    assert _tree(area) == before


@pytest.mark.parametrize("argv, message", [
    (["identify", "--depth", "1000"], "--depth 1000 mm needs"),
    (["simulate", "--k", "1e30"], "k_N_per_mm"),
    (["simulate", "--set", "c_Ns_per_mm=1e30"], "c_Ns_per_mm"),
    (["identify", "--reference", "{good}", "--bounds", "c_Ns_per_mm=1e5:1e8"], "c_Ns_per_mm"),
])
def test_the_message_names_the_culprit(argv, message, area, capsys):
    argv = [a.format(good=area / "good.csv") for a in argv]
    out = ["--out", str(area / ("out.csv" if argv[0] == "simulate" else "out"))]
    before = _tree(area)
    assert main(argv + out) == 2
    err = capsys.readouterr().err
    _one_line(err, message)
    assert "x_mm" not in err and "[0, 140]" not in err
    assert _tree(area) == before


def test_a_trailing_blank_line_is_no_number_problem(area, capsys):
    path = write_csv(area / "blank.csv", recording(force=np.full(4000, 0.3)), trailing="\n\n")
    before = _tree(area)
    assert main(["identify", "--reference", path, "--out", str(area / "out")]) == 2
    err = capsys.readouterr().err
    _one_line(err, "force never rises")
    assert "not a number" not in err
    assert _tree(area) == before
