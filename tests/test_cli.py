"""The command line end to end, and every kind of bad input: exit 2, one line, nothing written."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from axial_jax import progress
from axial_jax.cli import main as cli
from axial_jax.data.reference import read_csv
from axial_jax.errors import InputError
from axial_jax.identification.config import RECORDING_PRESLIDING_MM

SMALL = ["--particles", "12", "--repeats", "2", "--iterations", "3", "--quiet"]


@pytest.fixture(scope="module")
def reference_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("ref") / "ref.csv"
    code = cli.main(["simulate", "--depth", "10", "--noise", "0.01", "--deformation-noise", "0.005",
                     "--seed", "4", "--out", str(path)])
    assert code == 0
    return path


def test_simulate_writes_the_documented_columns(reference_csv):
    header = reference_csv.read_text().splitlines()[0].split(",")
    assert header[:4] == ["t_s", "x_mm", "force_N", "deformation_mm"]
    assert {"theta_deg", "target_mm"} <= set(header)
    ref = read_csv(reference_csv)
    assert ref.x_mm[-1] == pytest.approx(30.0, abs=0.01)  # 20 mm gap + 10 mm depth
    assert ref.force_N.max() > 1.0 and ref.deformation_mm[-1] > 0


def test_identify_end_to_end(reference_csv, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["identify", "--reference", str(reference_csv), "--out", str(out), *SMALL]) == 0
    printed = capsys.readouterr()
    # one summary line on stdout; with --quiet, stderr holds the warnings alone (the 3-iteration cap's)
    assert len(printed.out.splitlines()) == 1 and printed.out.endswith(f"-> {out}/result.json\n")
    assert printed.err and all(line.startswith("axial-jax: warning: ") for line in printed.err.splitlines())
    result = json.loads((out / "result.json").read_text())
    for key in ("k_N_per_mm", "c_Ns_per_mm", "k_std_N_per_mm", "c_std_Ns_per_mm", "repeats", "wall_s",
                "rollout_steps", "rollout_steps_per_s", "device", "config", "versions"):
        assert key in result
    assert len(result["repeats"]) == 2
    assert set(result["repeats"][0]) == {"k_N_per_mm", "c_Ns_per_mm", "fitness", "iterations", "converged",
                                         "stop_reason", "fit_target", "reference"}
    assert 1.612 <= result["k_N_per_mm"] <= 3.164 and 0.1 <= result["c_Ns_per_mm"] <= 2.0
    assert result["config"]["pso"]["n_particles"] == 12 and result["versions"]["mujoco"]
    assert result["engine"] == "reduced"  # --engine auto: the bundled scene admits the exact reduced engine
    assert result["config"]["objective"]["kind"] == "itae"  # with a deformation channel: the paper's
    assert result["scene"]["config"]["friction"]["presliding_mm"] is None  # and the twin's own bristles
    assert result["scene"]["timestep_ms"] == 1.0  # 12.3 mm/s: the scene's own step
    history = np.load(out / "history.npz")
    assert history["best_fitness"].shape == (3, 2)
    for fig in ("convergence.png", "trajectories.png", "scatter.png"):
        assert (out / fig).stat().st_size > 1000


@pytest.mark.parametrize("flags, step_ms", [([], 4.0), (["--timestep-ms", "2"], 2.0)])
def test_a_slow_recording_is_simulated_in_coarser_steps_unless_told(reference_csv, tmp_path, capsys, flags, step_ms):
    """The twin's recording played ten times slower (1.23 mm/s): auto steps 4 ms (4.9 µm of travel a step), and
    says so; a given step is kept."""
    lines = reference_csv.read_text().splitlines()
    rows = [",".join([f"{10 * float(line.split(',')[0]):.6g}"] + line.split(",")[1:3]) for line in lines[1:]]
    slow = tmp_path / "slow.csv"
    slow.write_text("t_s,x_mm,force_N\n" + "\n".join(rows) + "\n")
    out = tmp_path / "run"
    quiet = [a for a in SMALL if a != "--quiet"]
    assert cli.main(["identify", "--reference", str(slow), "--fit", "k_N_per_mm", "--out", str(out), *quiet,
                     *flags]) == 0
    said = "simulated every 4 ms, not the scene's 1 ms" in capsys.readouterr().err
    assert said == (not flags)
    result = json.loads((out / "result.json").read_text())
    assert result["scene"]["timestep_ms"] == step_ms


BRISTLES = "[friction]\nbristle_stiffness_N_per_mm2 = 0.5\n"


@pytest.mark.parametrize("flags, toml, kind, presliding", [
    ([], "", "iae", RECORDING_PRESLIDING_MM),
    (["--objective", "itae"], BRISTLES, "itae", None),  # the user's kind and bristles, on a recording too
    ([], "[friction]\npresliding_mm = 0.3\n", "iae", 0.3),  # the user's travel
])
def test_a_recording_of_the_force_alone_is_fitted_by_iae_and_short_bristles_unless_told(
        reference_csv, tmp_path, flags, toml, kind, presliding):
    lines = [",".join(line.split(",")[:3]) for line in reference_csv.read_text().splitlines()]  # t_s, x_mm, force_N
    force_only = tmp_path / "force.csv"
    force_only.write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    given = ["--config", _csv(tmp_path, toml, "config.toml")] if toml else []
    assert cli.main(["identify", "--reference", str(force_only), "--fit", "k_N_per_mm", "--out", str(out),
                     *SMALL, *flags, *given]) == 0
    result = json.loads((out / "result.json").read_text())
    objective, friction = result["config"]["objective"], result["scene"]["config"]["friction"]
    assert objective["kind"] == kind and not objective["use_deformation"]
    assert friction["presliding_mm"] == presliding
    assert friction["bristle_stiffness_N_per_mm2"] == pytest.approx(0.5 if toml == BRISTLES else 0.1)


def _bad(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    code = cli.main([*argv, "--out", str(out)] if argv[0] == "identify" else argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("axial-jax: error:") and message in err
    assert not out.exists()


def _csv(tmp_path, text, name="bad.csv"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


GOOD_ROWS = "t_s,x_mm,force_N,deformation_mm\n0,0,0,0\n0.001,0.01,0,0\n"


@pytest.mark.parametrize("case, message", [
    ("missing", "not found"),
    ("column", "no column 'force_N'"),
    ("nan", "x_mm has a non-finite value at sample 2"),
    ("inf", "non-finite value"),
    ("time", "t_s decreases at sample 3"),
    ("one", "at least two samples"),
    ("text", "is not a number"),
])
def test_bad_reference(tmp_path, capsys, case, message):
    files = {
        "missing": str(tmp_path / "nope.csv"),
        "column": _csv(tmp_path, name="column.csv", text="t_s,x_mm\n0,0\n1,1\n"),
        "nan": _csv(tmp_path, name="nan.csv", text="t_s,x_mm,force_N\n0,0,0\n0.001,nan,0\n"),
        "inf": _csv(tmp_path, name="inf.csv", text="t_s,x_mm,force_N\n0,0,0\n0.001,0,inf\n"),
        "time": _csv(tmp_path, name="time.csv", text="t_s,x_mm,force_N\n0,0,0\n0.002,0,0\n0.001,0,0\n"),
        "one": _csv(tmp_path, name="one.csv", text="t_s,x_mm,force_N\n0,0,0\n"),
        "text": _csv(tmp_path, name="text.csv", text="t_s,x_mm,force_N\n0,0,0\n0.001,abc,0\n"),
    }
    _bad(tmp_path, capsys, ["identify", "--reference", files[case]], message)


@pytest.mark.parametrize("flags, message", [
    (["--particles", "0"], "positive integer"),
    (["--repeats", "-3"], "positive integer"),
    (["--iterations", "x"], "positive integer"),
    (["--levy-beta", "2.5"], "levy_beta"),
    (["--levy-beta", "0"], "levy_beta"),
    (["--scene", "/no/such/scene.xml"], "scene file not found"),
    (["--seed", "-1"], "seed"),
    (["--timestep-ms", "0"], "--timestep-ms: expected auto or a positive number of ms"),
    (["--timestep-ms", "fine"], "--timestep-ms: expected auto or a positive number of ms"),
])
def test_bad_flags(tmp_path, capsys, flags, message):
    _bad(tmp_path, capsys, ["identify", "--reference", _csv(tmp_path, GOOD_ROWS), *flags], message)


@pytest.mark.parametrize("toml, message", [
    ("[bounds]\nk_N_per_mm = [3.0, 2.0]\n", "0 < low < high"),
    ("[bounds]\nc_Ns_per_mm = [0.0, 2.0]\n", "0 < low < high"),
    ("[pso]\nswarm = 3\n", "unknown config key 'swarm'"),
    ("[nonsense]\nx = 1\n", "unknown config section"),
    ("[pso\n", "not valid TOML"),
    ("[[tissue.layers]]\ndepth_mm = 5.0\nforce_N = 1.2\nstiffness = 3.0\n", "may have stiffness_N_per_mm"),
    ("[[tissue.layers]]\ndepth_mm = 5.0\nforce_N = 1.2\nstiffness_N_per_mm = -3.0\n",
     "layer stiffness_N_per_mm must be a positive"),
])
def test_bad_config(tmp_path, capsys, toml, message):
    config = _csv(tmp_path, toml, "config.toml")
    _bad(tmp_path, capsys, ["identify", "--reference", _csv(tmp_path, GOOD_ROWS), "--config", config], message)


def test_toml_values_apply_and_flags_override(tmp_path):
    from argparse import Namespace

    from axial_jax.cli.identify import configure

    toml = {"repeats": 4, "pso": {"n_particles": 20, "levy_beta": 1.5}, "bounds": {"c_Ns_per_mm": [0.2, 1.5]}}
    args = Namespace(particles=8, iterations=None, fit_target=None, levy_beta=None, levy_alpha0=None,
                     objective="iae", repeats=None, seed=None)
    config = configure(args, toml)
    assert config.repeats == 4 and config.pso.n_particles == 8 and config.pso.levy_beta == 1.5
    assert config.bounds["c_Ns_per_mm"] == (0.2, 1.5) and config.objective.kind == "iae"


@pytest.mark.parametrize("toml, flag, rounds", [
    ({}, None, 40),  # a recording's default
    ({"refine": {"rounds": 7, "step": 0.05}}, None, 7),
    ({"refine": {"rounds": 7}}, 3, 3),  # the flag over TOML
    ({}, 0, None),  # off
])
def test_the_least_squares_finish_from_toml_and_flag(toml, flag, rounds):
    from argparse import Namespace

    from axial_jax.cli.identify import configure

    config = configure(Namespace(reference=["a.csv"], refine=flag), toml)
    assert (config.refine.rounds if config.refine else None) == rounds
    if "step" in toml.get("refine", {}):
        assert config.refine.step == 0.05
    assert configure(Namespace(refine=None), {}).refine is None  # the twin's reference: off


@pytest.mark.parametrize("flags, message", [(["--refine", "-1"], "--refine must be >= 0 rounds"),
                                            (["--config", "refine.toml"], "unknown config key 'round' in [refine]")])
def test_a_bad_least_squares_finish_is_refused(tmp_path, capsys, flags, message):
    _csv(tmp_path, "[refine]\nround = 3\n", "refine.toml")
    flags = [str(tmp_path / f) if f.endswith(".toml") else f for f in flags]
    _bad(tmp_path, capsys, ["identify", "--reference", _csv(tmp_path, GOOD_ROWS), *flags], message)


def test_bad_simulate_noise(tmp_path, capsys):
    out = tmp_path / "ref.csv"
    assert cli.main(["simulate", "--noise", "-1", "--out", str(out)]) == 2
    assert "--noise" in capsys.readouterr().err and not out.exists()


def test_no_traceback_from_the_installed_entry_point(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "axial_jax.cli.main", "identify", "--reference",
                           str(tmp_path / "missing.csv"), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("axial-jax: error: reference file not found")
    assert "Traceback" not in proc.stderr


def test_version_and_module_entry_point():
    import axial_jax

    proc = subprocess.run([sys.executable, "-m", "axial_jax", "--version"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == f"axial-jax {axial_jax.__version__}"
    assert axial_jax.__version__ != "0+unknown"


BATCH_COMMANDS = ("identify", "landscape", "compensate", "velocity")


@pytest.mark.parametrize("command", BATCH_COMMANDS)
def test_every_batch_command_takes_quiet_and_devices(command, capsys):
    args = cli.parser().parse_args([command, "--quiet", "--devices", "1"])
    assert args.quiet and args.devices == 1
    with pytest.raises(InputError, match="positive integer"):
        cli.parser().parse_args([command, "--devices", "0"])
    cli.parser().parse_args(["simulate", "--quiet", "--out", "x.csv"])
    help_text = cli.parser().format_help()
    assert "``" not in help_text and "axial-jax" in help_text


def test_progress_goes_to_stderr_as_lines_and_quiet_silences_it(tmp_path, capsys, monkeypatch):
    """Outside a terminal a command writes a start line, its phases and its end state; never a \\r."""
    monkeypatch.setattr(progress, "DELAY_S", 0.0)  # however fast the compile cache makes it
    argv = ["simulate", "--depth", "5", "--no-rotation", "--out", str(tmp_path / "a.csv")]
    assert cli.main(argv) == 0
    printed = capsys.readouterr()
    assert printed.out.startswith("wrote ") and len(printed.out.splitlines()) == 1
    lines = printed.err.splitlines()
    assert lines[0] == "twin: 1 puncture to run" and lines[1].startswith("twin: compiling and simulating 5 mm")
    assert lines[2].startswith("twin: ") and "samples (1/1 puncture, " in lines[2] and "\r" not in printed.err
    assert cli.main([*argv, "--quiet"]) == 0
    printed = capsys.readouterr()
    assert printed.err == "" and len(printed.out.splitlines()) == 1


def test_velocity_data_refuses_devices(tmp_path, capsys):
    data = tmp_path / "v.csv"
    data.write_text("velocity_mm_s,deviation_mm\n10,1\n11,0.9\n12,0.8\n13,0.9\n14,1\n")
    assert cli.main(["velocity", "--data", str(data), "--devices", "1", "--out", str(tmp_path / "o")]) == 2
    assert "--devices" in capsys.readouterr().err


def test_a_python_user_gets_what_the_cli_writes(tmp_path, capsys):
    from axial_jax.output import plots, results
    from axial_jax.velocity import study as velocity

    data = tmp_path / "v.csv"
    v = np.repeat(np.linspace(10, 15, 11), 2)
    data.write_text("velocity_mm_s,deviation_mm\n" + "".join(f"{x},{1.8 + 0.01 * (x - 12.4) ** 2}\n" for x in v))
    assert cli.main(["velocity", "--data", str(data), "--searches", "2", "--out", str(tmp_path / "cli")]) == 0
    line = capsys.readouterr().out
    result = velocity.study_data(data, velocity.Study(searches=2))
    results.write(tmp_path / "py", result.to_dict(), figures=plots.velocity(result))
    assert line.rsplit(", ", 1)[0] == result.summary().rsplit(", ", 1)[0]  # the same line but its time
    written = [json.loads((tmp_path / d / "result.json").read_text()) for d in ("cli", "py")]
    for r in written:
        del r["wall_s"], r["created"]
    assert written[0] == written[1] and written[0]["command"] == "velocity"
    assert sorted(p.name for p in (tmp_path / "py").iterdir()) == ["result.json", "velocity_fine.png"]


REFUSED_AT_ONCE = (["bogus"], ["identify", "--particles", "0"], ["identify", "--reference", "missing.csv"],
                   ["identify", "--tissue", "liver"], ["compensate", "--seed", "-1"], ["velocity", "--data", "no.csv"],
                   ["simulate", "--noise", "-1", "--out", "x.csv"], ["landscape", "--grid-k", "x"],
                   ["identify", "--config", "none.toml"], ["identify", "--out", "."])
"""Bad command lines that are refused before the library is imported: each argument's kind, the inputs' presence
and the output path."""


def test_the_command_line_starts_without_jax_mujoco_or_matplotlib(tmp_path):
    """``--help`` (also each command's), ``--version``, the refusals of :data:`REFUSED_AT_ONCE` and
    ``import axial_jax`` import none of the heavy libraries; a public name loads its module on first use."""
    helps = [["--help"], ["--version"]] + [[name, "--help"] for name in cli.COMMANDS]
    probe = ("import sys\nfrom axial_jax.cli.main import main\n"
             "import axial_jax\n"
             f"for argv in {helps!r}:\n"
             "    try:\n        main(argv)\n    except SystemExit as stop:\n        assert stop.code == 0\n"
             f"for argv in {list(REFUSED_AT_ONCE)!r}:\n"
             "    assert main(argv) == 2, argv\n"
             "print(sorted(m for m in ('jax', 'mujoco', 'matplotlib', 'numpy') if m in sys.modules))\n"
             "axial_jax.Scene\nprint('mujoco' in sys.modules)\n")
    (tmp_path / "notes.txt").write_text("the user's")  # ``--out .``: a directory holding the user's files
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-2:] == ["[]", "True"]
    refusals = proc.stderr.splitlines()
    assert len(refusals) == len(REFUSED_AT_ONCE) and all(r.startswith("axial-jax: error: ") for r in refusals)
    for words, line in zip(("invalid choice: 'bogus'", "--particles", "reference file not found: missing.csv",
                            "invalid choice: 'liver'", "--seed", "data file not found", "--noise", "--grid-k",
                            "config file not found", "--out"), refusals):
        assert words in line


def test_the_process_command_line_tunes_its_collector_and_loads_no_gl_but_a_caller_keeps_its_own():
    probe = ("import gc, os, sys\nfrom axial_jax.cli import main as cli\n"
             "before = gc.get_threshold()\n"
             "assert cli.main(['report', 'absent']) == 2 and gc.get_threshold() == before and gc.get_freeze_count() == 0\n"
             "sys.argv = ['axial-jax', 'report', 'absent']\n"
             "try:\n    cli.console()\nexcept SystemExit as stop:\n    assert stop.code == 2\n"
             "print(gc.get_threshold()[0], gc.get_freeze_count() > 0, os.environ['MUJOCO_GL'])\n")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(cli.GC_YOUNG_THRESHOLD), "True", "disable"]
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120,
                          env={**env, "MUJOCO_GL": "egl"})
    assert proc.stdout.split()[-1] == "egl", proc.stderr


def test_result_save_writes_what_identify_writes_but_the_command(reference_csv, tmp_path, capsys):
    from axial_jax.identification import driver as identification
    from axial_jax.identification.config import IdentifyConfig
    from axial_jax.model.scene import Scene
    from axial_jax.optim import pso

    assert cli.main(["identify", "--reference", str(reference_csv), "--out", str(tmp_path / "cli"), *SMALL]) == 0
    scene = Scene()
    config = IdentifyConfig.recording(
        pso=pso.PSOConfig(n_particles=12, max_iterations=3, fit_target=0.0, stall_iterations=15), repeats=2)
    with pytest.warns(UserWarning, match="iteration cap"):
        result = identification.identify(read_csv(reference_csv), scene, scene.default_config(), config,
                                         progress=False)
    result.save(tmp_path / "py")
    cli_json, py_json = (json.loads((tmp_path / d / "result.json").read_text()) for d in ("cli", "py"))
    assert cli_json.pop("command") == "identify" and cli_json["reference"].pop("file") == str(reference_csv)
    for r in (cli_json, py_json):
        for key in ("created", "wall_s", "compile_s", "diagnostics_s", "compile_ahead_s", "rollout_steps_per_s"):
            del r[key]
        for key in ("wall_s", "compile_s"):
            del r["refine"][key]
    assert cli_json == py_json
