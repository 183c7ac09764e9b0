"""Reliability, round 3 (issue 29): never destroy what the user gave, never report what the data cannot
support, never hang.

Each refusal asserts exit status 2, exactly one stderr line ``axial-jax: error: ...`` naming the problem, no
traceback, and nothing written. All are refused before any rollout; the trust checks run tiny swarms.
"""

import copy
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from axial_jax import interrupt
from axial_jax.cli.main import main
from axial_jax.output import report

ROOT = Path(__file__).resolve().parents[1]


def _tree(root):
    """Every entry under ``root`` with its kind, and a file's size and modification time."""
    out = []
    for d, ds, fs in os.walk(root):
        for name in ds + fs:
            info = os.lstat(os.path.join(d, name))
            kind = stat.S_IFMT(info.st_mode)
            out.append((os.path.join(d, name), kind) + (() if kind == stat.S_IFDIR else (info.st_size, info.st_mtime_ns)))
    return sorted(out)


def _refused(argv, root, capsys, message):
    before = _tree(root)
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("axial-jax: error:") and err.count("\n") == 1 and "Traceback" not in err, err
    assert message in err, err
    assert _tree(root) == before


def _recording(path):
    t = np.arange(0.0, 4.0, 0.001)
    rows = np.column_stack([t, np.minimum(t * 12.3, 30.0), 1.5 * np.minimum(t / 1.6, 1.0), np.minimum(t / 2.4, 1.0)])
    path.write_text("t_s,x_mm,force_N,deformation_mm\n" + "\n".join(",".join(f"{v:.6g}" for v in r) for r in rows))
    return path


@pytest.fixture
def area(tmp_path):
    """A result directory (RES), a recording and a config beside it."""
    res = tmp_path / "res"
    res.mkdir()
    (res / "result.json").write_text(json.dumps({"command": "identify", "k_N_per_mm": 2.0, "c_Ns_per_mm": 0.7}))
    (res / "history.npz").write_bytes(b"arrays")
    _recording(tmp_path / "rec.csv")
    (tmp_path / "c.toml").write_text("[pso]\nn_particles = 4\n")
    return tmp_path


# --- outputs never destroy an input, a result's own file, a device -----------------------------------

@pytest.mark.parametrize("argv, message", [
    (["identify", "--reference", "{res}/fit.csv", "--out", "{res}"], "would replace --reference {res}/fit.csv"),
    (["identify", "--config", "{res}/result.json", "--out", "{res}"], "would replace --config"),
    (["simulate", "--config", "{tmp}/c.toml", "--out", "{tmp}/c.toml"], "would replace --config"),
    (["compensate", "--identified", "{res}/result.json", "--out", "{res}"], "would replace --identified"),
    (["report", "{res}", "--out", "{res}/result.json"], "is a file of the result in"),
    (["report", "{res}", "--out", "{res}/history.npz"], "is a file of the result in"),
    (["simulate", "--out", "{res}/fit.csv"], "is a file of the result in"),
])
def test_an_output_never_replaces_an_input_or_a_file_of_a_result(argv, message, area, capsys):
    (area / "res" / "fit.csv").write_text((area / "rec.csv").read_text())
    fill = lambda a: a.format(res=area / "res", tmp=area)
    _refused([fill(a) for a in argv], area, capsys, fill(message))


@pytest.mark.parametrize("command, flag, name", [
    ("identify", "--reference", "rec.csv"), ("identify", "--config", "c.toml"), ("velocity", "--data", "d.csv"),
    ("landscape", "--config", "c.toml"),
])
def test_a_result_directory_holding_the_users_files_is_refused_and_they_stay(command, flag, name, area, capsys):
    """The decision: a result directory is replaced whole, so one holding files no result writes is refused."""
    (area / "res" / name).write_bytes((area / "rec.csv").read_bytes())
    _refused([command, flag, area / "res" / name, "--out", area / "res"], area, capsys,
             f"holds files no result writes ({name})")


def test_an_older_results_own_files_and_a_report_are_no_users_files(area, capsys):
    for name in ("report.html", "fit.png", "landscape.npz", "fit.csv"):
        (area / "res" / name).write_text("old")
    argv = ["identify", "--reference", area / "rec.csv", "--engine", "reduced", "--particles", "2",
            "--iterations", "2", "--quiet", "--out", area / "res"]  # the swarm of the particles test below
    assert main([str(a) for a in argv]) == 0, capsys.readouterr().err
    assert not (area / "res" / "report.html").exists() and (area / "res" / "fit.png").stat().st_size > 100


@pytest.mark.parametrize("command", ["simulate", "report", "identify"])
def test_an_output_that_is_a_fifo_or_a_device_is_refused_and_stays(command, area, capsys):
    special = [area / "fifo"]
    os.mkfifo(special[0])
    if os.geteuid() == 0:  # a copy of /dev/null, as the issue made it
        os.mknod(area / "null", 0o666 | stat.S_IFCHR, os.stat("/dev/null").st_rdev)
        special.append(area / "null")
    for path in special:
        head = {"simulate": ["simulate"], "report": ["report", area / "res"], "identify": ["identify"]}[command]
        what = "a FIFO" if path.name == "fifo" else "a character device"
        _refused(head + ["--out", path], area, capsys, f"is {what}, not a")
        assert not path.is_file()


def test_dev_null_as_a_result_directory_is_refused(capsys, tmp_path):
    _refused(["identify", "--out", "/dev/null"], tmp_path, capsys, "is a character device, not a directory")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


# --- inputs: regular files only, opened without blocking, size bounded ---------------------------------

def _rescue(fifo):
    """Open the FIFO's writing end after 10 s, so a reader blocked in open() returns and the test fails."""
    def write():
        time.sleep(10)
        with open(fifo, "w"):
            pass
    threading.Thread(target=write, daemon=True).start()


@pytest.mark.parametrize("argv, what", [
    (["identify", "--reference", "{input}"], "recording {input} is a FIFO"),
    (["landscape", "--reference", "{input}"], "reference {input} is a FIFO"),
    (["identify", "--config", "{input}"], "config file {input} is a FIFO"),
    (["velocity", "--data", "{input}"], "data file {input} is a FIFO"),
    (["compensate", "--identified", "{input}"], "identified result {input} is a FIFO"),
    (["simulate", "--scene", "{input}"], "scene file {input} is a FIFO"),
])
def test_a_fifo_with_no_writer_as_an_input_is_refused_at_once(argv, what, area, capsys):
    fifo = area / "in.fifo"
    os.mkfifo(fifo)
    _rescue(fifo)
    start = time.monotonic()
    _refused([a.format(input=fifo) for a in argv] + ["--out", area / "out"], area, capsys,
             what.format(input=fifo))
    assert time.monotonic() - start < 5


def test_a_fifo_as_the_result_json_of_report_is_refused_at_once(area, capsys):
    (area / "res" / "result.json").unlink()
    os.mkfifo(area / "res" / "result.json")
    _rescue(area / "res" / "result.json")
    _refused(["report", area / "res", "--out", area / "r.html"], area, capsys, "is a FIFO, not a regular file")


@pytest.mark.parametrize("flag", ["--reference", "--config"])
def test_dev_zero_as_an_input_is_refused_at_once(flag, area, capsys):
    _refused(["identify", flag, "/dev/zero", "--out", area / "out"], area, capsys,
             "/dev/zero is a character device, not a regular file")


@pytest.mark.parametrize("argv, name, size, message", [
    (["identify", "--reference", "{file}"], "big.csv", 1025 << 20, "more than the 1024 MiB a recording may hold"),
    (["identify", "--config", "{file}"], "big.toml", 2 << 20, "more than the 1 MiB a config file may hold"),
    (["compensate", "--identified", "{file}"], "result.json", 257 << 20, "more than the 256 MiB"),
    (["velocity", "--data", "{file}"], "big.csv", 65 << 20, "more than the 64 MiB a data file may hold"),
])
def test_an_oversized_input_is_refused_before_it_is_read(argv, name, size, message, area, capsys):
    path = area / name
    with open(path, "wb") as f:  # sparse: no disk, no read
        f.truncate(size)
    _refused([a.format(file=path) for a in argv] + ["--out", area / "out"], area, capsys, message)


# --- every TOML value type-checked, one rule for every table; no contradictory flags -------------------

@pytest.mark.parametrize("command, toml, message", [
    ("identify", '[objective]\nuse_deformation = "false"\n', '[objective] use_deformation must be true or false, got "false"'),
    ("identify", '[fit]\nnames = "k_N_per_mm"\n', '[fit] names must be a list of parameter names, got "k_N_per_mm"'),
    ("identify", '[fit]\nnames = ["k_N_per_mm", 3]\n', "[fit] names must be a list of parameter names"),
    ("identify", '[bounds]\nk_N_per_mm = ["1", "3"]\n', "[bounds] k_N_per_mm must be a list [low, high] of two numbers"),
    ("identify", '[bounds]\nk_N_per_mm = "1:3"\n', "[bounds] k_N_per_mm must be a list [low, high]"),
    ("landscape", '[bounds]\nk_N_per_mm = ["1", "3"]\n', "[bounds] k_N_per_mm must be a list [low, high]"),
    ("identify", '[set]\nc_Ns_per_mm = "0.7"\n', '[set] c_Ns_per_mm must be a number, got "0.7"'),
    ("identify", "[set]\ntip_law = 1\n", "[set] tip_law must be text, got 1"),
    ("identify", '[truth]\nk_N_per_mm = "2"\n', '[truth] k_N_per_mm must be a number, got "2"'),
    ("identify", "[pso]\nn_particles = 4.5\n", "[pso] n_particles must be an integer, got 4.5"),
    ("identify", '[pso]\nfit_target = "0.1"\n', '[pso] fit_target must be a number, got "0.1"'),
    ("identify", '[protocol]\ndepth_mm = "30"\n', '[protocol] depth_mm must be a number, got "30"'),
    ("identify", 'seed = "1"\n', '[top level] seed must be an integer, got "1"'),
    ("simulate", '[tissue]\ntip_law = 2\n', "[tissue] tip_law must be text, got 2"),
    ("velocity", "[study]\ncoarse_mm_s = 5\n", "[study] coarse_mm_s must be a list, got 5"),
    ("velocity", "[study]\nsurface_depths_mm = [true]\n", "[study] surface_depths_mm must be a list of numbers"),
    ("velocity", '[study]\nfine_range_mm_s = [10, "15"]\n', "[study] fine_range_mm_s must be a list of numbers"),
    ("compensate", '[friction]\ncoulomb_N_per_mm = "0.1"\n', '[friction] coulomb_N_per_mm must be a number'),
])
def test_a_toml_value_of_the_wrong_type_is_one_line(command, toml, message, area, capsys):
    (area / "bad.toml").write_text(toml)
    out = area / ("out.csv" if command == "simulate" else "out")
    _refused([command, "--config", area / "bad.toml", "--out", out], area, capsys, message)


@pytest.mark.parametrize("argv, toml", [
    (["--set", "k_N_per_mm=2.0", "--fit", "k_N_per_mm,c_Ns_per_mm"], None),
    (["--set", "c_Ns_per_mm=0.5"], None),  # the default fit frees c
    (["--fit", "k_N_per_mm"], "[set]\nk_N_per_mm = 2.0\n"),
    ([], '[set]\nk_N_per_mm = 2.0\n[fit]\nnames = ["k_N_per_mm"]\n'),
])
def test_a_parameter_both_held_and_fitted_is_refused(argv, toml, area, capsys):
    if toml:
        (area / "both.toml").write_text(toml)
        argv = argv + ["--config", area / "both.toml"]
    _refused(["identify", *argv, "--out", area / "out"], area, capsys, "is both held (--set or [set]) and fitted")


# --- readers of result files validate structure, types, depth and size ---------------------------------

def _nested(depth):
    return "[" * depth + "]" * depth


@pytest.mark.parametrize("text, message", [
    ('{"command": "identify", "parameters": 1}', "parameters must be an object, not 1"),
    ('{"command": "identify", "fit": [1]}', "fit must be an object"),
    ('{"command": "compensate", "modes": 5}', "modes must be a list"),
    ('{"command": "compensate", "positioning": {"direct_coincidence": "x"}}', "direct_coincidence must be a number"),
    ('{"command": "velocity", "surface": {"optimal_velocity_mm_s": 3}}', "surface.optimal_velocity_mm_s must be a list"),
    ('{"command": "identify", "warnings": [1]}', "warnings.0 must be text"),
    ('{"command": 3}', "command must be text"),
    ('{"command": "identify", "a": ' + _nested(100_000) + "}", "nested more than 64 deep"),
    ('{"command": "identify", "a": ' + _nested(500) + "}", "nested more than 64 deep"),
])
def test_report_refuses_a_result_of_the_wrong_structure_in_one_line(text, message, area, capsys):
    (area / "res" / "result.json").write_text(text)
    _refused(["report", area / "res", "--out", area / "r.html"], area, capsys, message)


@pytest.mark.parametrize("text, message", [
    ('{"k_N_per_mm": "2", "c_Ns_per_mm": 0.7}', "has no number 'k_N_per_mm'"),
    ('{"k_N_per_mm": -2, "c_Ns_per_mm": 0.7}', "k_N_per_mm must be a positive number"),
    ("[2.0, 0.7]", "must hold a JSON object, not list"),
    ('{"k_N_per_mm": ' + _nested(100_000) + "}", "nested more than 64 deep"),
])
def test_compensate_refuses_an_identified_result_of_the_wrong_structure(text, message, area, capsys):
    (area / "res" / "result.json").write_text(text)
    _refused(["compensate", "--identified", area / "res" / "result.json", "--out", area / "out"], area, capsys,
             message)


RESULTS = {
    "identify": {"command": "identify", "parameters": {"k_N_per_mm": {"free": True, "value": 2.0, "ci95": [1.9, 2.1],
                                                                      "identifiable": True}},
                 "fit": {"force_r2": 0.9}, "errors_percent": {"k_N_per_mm": 1.0}, "stop_reasons": {"stall": 1},
                 "polish": {"wall_s": 1.0}, "repeats": [{"k_N_per_mm": 2.0}], "warnings": ["w"], "wall_s": 1.0},
    "identify --tissue": {"command": "identify --tissue", "tissue": "liver", "k_summary_N_per_mm": {"mean": 1, "min": 0},
                          "k_error_percent": [1, 2], "stop_reason": ["stall"], "wall_s": 2},
    "compensate": {"command": "compensate", "modes": ["direct", "nominal"],
                   "positioning": {"depth_mm": 50, "direct_coincidence": 0.1, "compensated_coincidence": None,
                                   "direct_mm": [1, 2], "patients": [{"correction_velocity_mm_s": 5, "plan": {}}]},
                   "depth": {"depth_mm": [10, 20], "direct_mean_mm": [1, 2], "patients": []}},
    "velocity": {"command": "velocity", "paper": {"r2": 0.98}, "fit": {"degree": 3}, "searches_velocity_mm_s": [1],
                 "optimal_velocity_std_mm_s": 0.1, "surface": {"optimal_velocity_mm_s": [12, None], "depth_mm": [54]}},
}
WRONG = [1, "x", True, None, [], [1, "x"], [[1]], {}, {"a": "b"}, [{"a": 1}]]


def _paths(obj, prefix=()):
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for key, value in items:
        yield prefix + (key,)
        yield from _paths(value, prefix + (key,))


@pytest.mark.parametrize("command", RESULTS)
def test_report_of_any_field_of_any_type_is_a_page_or_one_line(command, tmp_path):
    """Variants not listed above: every field of each command's result replaced by values of every JSON type."""
    (tmp_path / "result.json").write_text(json.dumps(RESULTS[command]))
    assert report.render(tmp_path).startswith("<!DOCTYPE html>")
    for path in _paths(RESULTS[command]):
        for value in WRONG:
            result = copy.deepcopy(RESULTS[command])
            parent = result
            for key in path[:-1]:
                parent = parent[key]
            parent[path[-1]] = value
            (tmp_path / "result.json").write_text(json.dumps(result))
            try:
                report.render(tmp_path)
            except report.InputError:
                pass


# --- SIGINT: exit 130, one line, never swallowed, the old result intact --------------------------------

def test_sigint_at_any_moment_is_one_line_130_and_the_old_result_stays(area):
    """Delays from inside the imports (under a second) to the swarm's compile and search, which never stops by
    itself (no stall rule, the largest iteration cap), however fast the machine; a console script and -m."""
    old = (area / "res" / "result.json").read_bytes()
    script = Path(sys.executable).with_name("axial-jax")
    heads = [[sys.executable, "-m", "axial_jax"]] + ([[str(script)]] if script.is_file() else [])
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for delay, head in zip((0.3, 1.5, 4.0), heads * 3):
        proc = subprocess.Popen(head + ["identify", "--reference", str(area / "rec.csv"), "--engine", "reduced",
                                        "--particles", "8", "--iterations", "100000", "--stall", "0", "--quiet",
                                        "--out", str(area / "res")],
                                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert (proc.returncode, err) == (130, "axial-jax: interrupted\n"), (delay, head, err[-2000:])
        assert (area / "res" / "result.json").read_bytes() == old
        assert sorted(p.name for p in area.iterdir()) == ["c.toml", "rec.csv", "res"]  # no staging left


def test_an_interrupt_an_exception_handler_dropped_still_stops_the_run(area, capsys, monkeypatch):
    """Python drops an exception raised in a __del__ or a callback; the run must not go on to write."""
    render = report.render

    def dropped(*args):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs here
        except KeyboardInterrupt:
            pass
        return render(*args)
    monkeypatch.setattr(report, "render", dropped)
    before = _tree(area)
    assert main(["report", str(area / "res")]) == 130
    assert capsys.readouterr().err == "axial-jax: interrupted\n"
    assert _tree(area) == before and not interrupt._state["running"]


def _swallowed_sigint():
    """What a library that wraps every exception of its imports does (trimesh, which MJX imports in a run)."""
    try:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1)  # the handler runs here
    except BaseException:
        pass


def test_an_interrupt_a_library_swallowed_stops_the_search_at_its_next_step(area, capsys, monkeypatch):
    """The search must not run on to its iteration cap (forever, with no stall rule) after such an interrupt."""
    from axial_jax import progress
    from axial_jax.identification import driver

    started, steps, update = driver._started, [], progress.Progress.update

    def swallowing(*args, **kwargs):
        _swallowed_sigint()
        return started(*args, **kwargs)

    def counted(self, *args, **kwargs):
        steps.append(self.desc)
        return update(self, *args, **kwargs)
    monkeypatch.setattr(driver, "_started", swallowing)
    monkeypatch.setattr(progress.Progress, "update", counted)
    before = _tree(area)
    assert main(["identify", "--reference", str(area / "rec.csv"), "--engine", "reduced", "--particles", "4",
                 "--iterations", "30", "--stall", "0", "--quiet", "--out", str(area / "res")]) == 130
    assert capsys.readouterr().err == "axial-jax: interrupted\n"
    assert steps == ["identify"]  # the first step's report is where it stopped
    assert _tree(area) == before and not interrupt._state["running"]


def test_an_interrupt_a_library_turned_into_another_error_is_the_interrupt(area, capsys, monkeypatch):
    """An import broken off by the SIGINT and swallowed fails later with another error: still one line, 130."""
    def broken(*args):
        _swallowed_sigint()
        raise ImportError("cannot import name 'ndimage' from partially initialized module 'scipy'")
    monkeypatch.setattr(report, "render", broken)
    before = _tree(area)
    assert main(["report", str(area / "res")]) == 130
    assert capsys.readouterr().err == "axial-jax: interrupted\n"
    assert _tree(area) == before and not interrupt._state["running"]


def test_an_interrupt_a_garbage_collection_callback_dropped_prints_no_traceback(area, capsys, monkeypatch):
    """SIGINT while a gc callback runs (as JAX's does) is dropped by Python with an "Exception ignored" report;
    the run still stops with the one line, and nothing else reaches stderr."""
    import gc

    render = report.render

    def during_collection(phase, info):
        if phase == "start":
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)  # the handler runs here, inside the callback

    def collected(*args):
        gc.callbacks.append(during_collection)
        try:
            gc.collect()
        finally:
            gc.callbacks.remove(during_collection)
        return render(*args)
    monkeypatch.setattr(report, "render", collected)
    reported = []  # what would be printed as "Exception ignored in ..."
    monkeypatch.setattr(sys, "unraisablehook", reported.append)
    before = _tree(area)
    assert main(["report", str(area / "res")]) == 130
    assert capsys.readouterr().err == "axial-jax: interrupted\n"
    assert reported == [] and sys.unraisablehook == reported.append  # kept off, then the hook before restored
    assert _tree(area) == before


# --- the velocity fit says when its curve has no interior minimum ---------------------------------------

def _velocity_data(path, deviation):
    v = np.repeat(np.linspace(10.0, 15.0, 11), 3)
    path.write_text("velocity_mm_s,deviation_mm\n" + "".join(f"{a:.2f},{b:.6f}\n" for a, b in zip(v, deviation(v))))
    return path


def test_flat_velocity_data_have_no_minimum_and_no_r2_of_one(area, capsys):
    from axial_jax.optim import polyfit

    assert np.isnan(polyfit.fit([10, 11, 12, 13, 14], [1.5] * 5, 3).r2)  # undefined, not 1
    path = _velocity_data(area / "flat.csv", lambda v: np.full_like(v, 1.5))
    _refused(["velocity", "--data", path, "--out", area / "out"], area, capsys, "a flat curve has no minimum")


def test_a_curve_lowest_at_an_edge_or_beyond_has_no_interior_minimum():
    from axial_jax.optim import polyfit
    from axial_jax.velocity.study import no_interior_minimum

    v = np.linspace(10.0, 15.0, 11)
    for curve, edge in ((3.0 - 0.1 * v, "15"), (0.02 * (v - 8.0) ** 2, "10"), (0.02 * (v - 16.0) ** 2, "15")):
        assert f"lowest at the edge {edge} mm/s" in no_interior_minimum(polyfit.fit(v, curve, 3))[0]
    assert no_interior_minimum(polyfit.fit(v, 0.02 * (v - 12.4) ** 2, 3)) == []


def test_a_falling_velocity_curve_gives_no_optimal_velocity(area, capsys):
    out = area / "out"
    assert main(["velocity", "--data", str(_velocity_data(area / "falling.csv", lambda v: 3.0 - 0.1 * v)),
                 "--searches", "2", "--out", str(out)]) == 0
    printed, err = capsys.readouterr()
    assert "optimal velocity" not in printed and "at the edge 15.000 mm/s" in printed, printed
    assert "(not supported: the optimum lies outside the data)" in printed
    assert err.count("axial-jax: warning:") == 1 and "no interior minimum" in err, err
    assert "no interior minimum" in json.loads((out / "result.json").read_text())["warnings"][0]


# --- trust: every channel the fit used, and the swarm's own evidence --------------------------------------

def _fitted(deformation_offset_mm):
    """A recording with known noise (force 0.01 N, deformation 0.002 mm) and a fit that reproduces the force
    and misses the deformation by a known offset."""
    from types import SimpleNamespace

    from axial_jax.data.reference import Reference

    rng = np.random.default_rng(0)
    t = np.arange(0.0, 4.0, 0.001)
    force, deformation = 1.5 * np.minimum(t / 1.6, 1.0), np.minimum(t / 2.4, 1.0)
    ref = Reference(t, np.minimum(t * 12.3, 30.0), force + rng.normal(0, 0.01, t.size),
                    deformation + rng.normal(0, 0.002, t.size))
    rms = lambda a, b: float(np.sqrt(np.mean(np.square(a - b))))
    fit = {"force_rms_N": rms(ref.force_N, force),
           "deformation_rms_mm": rms(ref.deformation_mm, deformation + deformation_offset_mm)}
    return SimpleNamespace(references=[ref], fits=[fit], names=("k_N_per_mm", "c_Ns_per_mm"),
                           parameters=SimpleNamespace(values=()))


def test_a_deformation_the_twin_misses_is_a_misfit_when_the_fit_used_it():
    from axial_jax.identification.diagnostics import misfit_notes
    from axial_jax.model.fitness import Objective

    assert misfit_notes(_fitted(0.0)) == []  # both channels within their noise
    missed = misfit_notes(_fitted(0.1), Objective())
    assert len(missed) == 1 and "its deformation misses by 0.1 mm RMS where the sensor noise is 0.002" in missed[0]
    assert "its force" not in missed[0]
    assert misfit_notes(_fitted(0.1), Objective(use_deformation=False)) == []  # a channel the fit did not use


def test_too_few_particles_for_the_free_parameters_is_not_supported(area, capsys):
    out = area / "out"
    assert main(["identify", "--reference", str(area / "rec.csv"), "--engine", "reduced", "--particles", "2",
                 "--iterations", "2", "--quiet", "--out", str(out)]) == 0
    printed, err = capsys.readouterr()
    assert "(not supported: 2 particle(s) for 2 free parameters" in printed, printed
    assert "a swarm of 2 particle(s) cannot span 2 free parameters (it needs at least 3)" in err, err
    assert "2 particle(s) for 2 free parameters" in json.loads((out / "result.json").read_text())["unsupported"]
