"""The HTML run report: content, units, self-containment, CLI errors, and a real browser."""

import base64
import html
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from axial_jax.cli.main import main
from axial_jax.output import plots, report, results

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


class _Tags(HTMLParser):
    """Start tags with their attributes, and the text, of an HTML document."""

    def __init__(self):
        super().__init__()
        self.tags, self.text = [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data):
        self.text.append(data)


def _parse(text):
    p = _Tags()
    p.feed(text)
    return p


def _flat(text):
    """The page's text, tags and runs of white space as single spaces."""
    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", " ", text)))


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    """A small result directory in the shape the commands write (records, nested config, figures)."""
    out = tmp_path_factory.mktemp("run") / "compensate"
    history = np.geomspace(1.0, 0.05, 8)[:, None] * np.array([1.0, 1.3])
    figures = {"convergence.png": plots.convergence(history),
               "scatter.png": plots.scatter(np.array([2.1, 2.2]), np.array([0.7, 0.8]))}
    result = {
        "command": "compensate",
        "modes": ["direct"],
        "k_N_per_mm": 2.165,
        "deviation_mm": 0.54,
        "coincidence_percent": 80.0,
        "velocity_mm_s": 12.3,
        "wall_s": 3.5,
        "converged": True,
        "velocities_mm_s": [2.0, 5.0, 10.0, 15.0],
        "direct_mm": [0.1 * i for i in range(20)],
        "compensated_mm": [0.01 * i for i in range(20)],
        **{f"extra{i}_N": [float(i)] * 20 for i in range(6)},  # 8 columns of 20: two tables
        "warnings": ["a <b>bold</b> note"],
        "punctures": [{"depth_mm": 30.0, "deviation_mm": 0.12, "compensated": True},
                      {"depth_mm": 30.0, "deviation_mm": 0.61, "compensated": False}],
        "depth": {"depth_mm": [50.0, 60.0, 70.0], "direct_mean_mm": [1.58, 1.9, 2.15],
                  "direct_runs_mm": [[1.5, 1.6], [1.8, 2.0], [2.1, 2.2]], "trials": 5},
        "config": {"protocol": {"depth_mm": 30.0, "rotation": False}, "threshold_mm": 0.5,
                   "bounds": {"k_N_per_mm": [1.612, 3.164]},
                   "coarse_mm_s": [2.0, 5.0, 10.0], "surface_depths_mm": [54.0, 55.0, 56.0]},
    }
    results.write(out, result, {"history.npz": {"best_fitness": history}}, figures)
    plots.close(figures)
    return out


def test_units_from_key_suffixes():
    assert report.unit("k_N_per_mm") == "N/mm"
    assert report.unit("c_std_Ns_per_mm") == "N·s/mm"
    assert report.unit("bristle_stiffness_N_per_mm2") == "N/mm²"
    assert report.unit("velocity_mm_s") == "mm/s"
    assert report.unit("deviation_mm") == "mm"
    assert report.unit("force_N") == "N"
    assert report.unit("wall_s") == "s"
    assert report.unit("k_error_percent") == "%"
    assert report.unit("rotation_frequency_hz") == "Hz"
    assert report.unit("iterations") == ""
    assert report.unit("rollout_steps") == ""


def test_report_holds_results_config_versions_and_embedded_figures(result_dir):
    text = report.render(result_dir)
    doc = _parse(text)
    images = [attrs["src"] for tag, attrs in doc.tags if tag == "img"]
    assert len(images) == 2
    for src, name in zip(images, ("convergence.png", "scatter.png")):
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) == (result_dir / name).read_bytes()
    # self-contained: nothing fetched from elsewhere
    assert not any(tag in ("link", "script", "iframe") for tag, _ in doc.tags)
    assert not any(attrs.get("src", "data:").split(":", 1)[0] != "data" for _, attrs in doc.tags)

    flat = _flat(text)
    # readable names, the JSON key beside them, the unit from the key's suffix
    assert "deviation deviation_mm 0.54 mm" in flat
    assert "coincidence coincidence_percent 80 %" in flat
    assert "velocity velocity_mm_s 12.3 mm/s" in flat
    assert "converged yes" in flat
    assert "velocities velocities_mm_s [2, 5, 10, 15] mm/s" in flat
    assert "wall time wall_s 3.5 s" in flat
    # equal-length lists are columns of one table: per puncture (long), per depth (a nested section)
    assert ("# direct (mm) direct_mm compensated (mm) compensated_mm extra0 (N) extra0_N extra1 (N) extra1_N "
            "extra2 (N) extra2_N extra3 (N) extra3_N 0 0 0 0 1 2 3 1 0.1 0.01 0 1 2 3") in flat
    assert "19 1.9 0.19 0 1 2 3" in flat
    assert ("Results: Depth quantity value unit trials 5 # depth (mm) depth_mm direct mean (mm) direct_mean_mm "
            "direct runs (mm) direct_runs_mm 0 50 1.58 [1.5, 1.6] 1 60 1.9 [1.8, 2] 2 70 2.15 [2.1, 2.2]") in flat
    assert "# extra4 (N) extra4_N extra5 (N) extra5_N 0 4 5 1 4 5" in flat  # more than MAX_COLUMNS: two tables
    assert "deviation (mm) deviation_mm" in flat and "0.61" in flat  # the records table, unit in its header
    # the configuration comes after the results, flattened, each value with its unit
    assert flat.index("Configuration") > flat.index("Results: Depth")
    assert "configuration.protocol.depth config.protocol.depth_mm 30 mm" in flat and "configuration.threshold config.threshold_mm 0.5 mm" in flat
    assert "bounds.k, elastic coefficient config.bounds.k_N_per_mm [1.612, 3.164] N/mm" in flat
    # two short lists that merely share a length stay rows of the key table
    assert "coarse config.coarse_mm_s [2, 5, 10] mm/s configuration.surface depths config.surface_depths_mm [54, 55, 56] mm" in flat
    saved = json.loads((result_dir / "result.json").read_text())
    versions = saved["versions"]
    assert f"jax {versions['jax']}" in flat and f"mujoco {versions['mujoco']}" in flat
    assert f"run {saved['created']}" in flat and saved["created"].endswith(" UTC")
    assert versions["commit"] is None or f"commit {versions['commit'][:12]}" in flat
    assert "history.npz" in flat
    assert "a &lt;b&gt;bold&lt;/b&gt; note" in text and "<b>bold</b>" not in text


def test_report_is_reproducible_and_written_by_the_cli(result_dir, tmp_path, capsys):
    out = tmp_path / "shared" / "run.html"
    assert main(["report", str(result_dir), "--out", str(out)]) == 0
    assert out.read_text() == report.render(result_dir)
    assert str(out) in capsys.readouterr().out
    assert report.write(result_dir) == result_dir / "report.html"
    assert "report.html" not in report.render(result_dir)  # a report does not list itself


@pytest.mark.parametrize("case", ["missing_dir", "no_result", "bad_json", "not_object", "out_is_dir"])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(case, result_dir, tmp_path, capsys):
    target, out = tmp_path / "run", tmp_path / "out.html"
    if case != "missing_dir":
        target.mkdir()
    if case == "bad_json":
        (target / "result.json").write_text("{not json")
    if case == "not_object":
        (target / "result.json").write_text("[1, 2]")
    if case == "out_is_dir":
        target, out = result_dir, tmp_path
    assert main(["report", str(target), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("axial-jax: error: ") and err.count("\n") == 1
    assert not (tmp_path / "out.html").exists() and not list(tmp_path.glob(".*.tmp"))


def _written(tmp_path, name, result, figures=None):
    results.write(tmp_path / name, result, figures=figures)
    return _flat(report.render(tmp_path / name))


def test_the_report_leads_with_the_answer_of_each_command(tmp_path):
    identify = {"command": "identify", "parameters": {
        "k_N_per_mm": {"value": 2.1652, "free": True, "std": 0.002, "ci95": [2.1612, 2.1692], "identifiable": True},
        "c_Ns_per_mm": {"value": 0.7541, "free": True, "std": 0.4, "ci95": [0.1, 1.9], "identifiable": False,
                        "why": "95 % interval ±100 % of its value"},
        "friction_scale": {"value": 1.0, "free": False, "std": None, "ci95": None, "identifiable": None}},
        "fit": {"force_r2": 0.998, "force_rms_N": 0.02}, "stop_reasons": {"stall": 4}, "repeats": [{}] * 4,
        "wall_s": 12.5, "polish": {"wall_s": 3.25}}
    flat = _written(tmp_path, "identify", identify)
    answer = flat[flat.index("Answer"):flat.index("Results")]
    assert "k, elastic coefficient 2.1652 [2.1612, 2.1692] N/mm determined" in answer
    assert "c, damping coefficient 0.7541 [0.1, 1.9] N·s/mm not determined: 95 % interval" in answer
    assert "friction" not in answer and "fit: force R² 0.998" in answer and "fit: force RMS 0.02 N" in answer
    assert "swarms 4 stopped by 4 stall" in answer and "wall time 12.5 s + polish 3.25 s" in answer
    # the held parameter is in the parameters table, one row each, with its unit
    assert "friction scale friction_scale 1 no" in flat
    assert "k, elastic coefficient k_N_per_mm 2.1652 yes 0.002 [2.1612, 2.1692] yes — N/mm" in flat

    compensate = {"command": "compensate", "modes": ["direct", "nominal"],
                  "positioning": {"depth_mm": 30.0, "threshold_mm": 0.5, "direct_coincidence": 0.4,
                                  "compensated_coincidence": 1.0, "direct_mm": [0.2, 0.6, 1.9],
                                  "compensated_mm": [0.03, 0.1, 0.29]},
                  "depth": {"depth_mm": [50.0, 80.0], "direct_mean_mm": [1.333, 2.376],
                            "compensated_mean_mm": [0.206, 0.366]}, "wall_s": 53.0, "device": "cpu"}
    answer = _written(tmp_path, "compensate", compensate).split("Answer", 1)[1].split("Results", 1)[0]
    assert "coincidence (|deviation| < 0.5 mm) direct 40 % → nominal 100 %" in answer
    assert "positioning: |deviation|, direct, mean (min–max) 0.9 [0.2, 1.9] mm n=3" in answer
    assert "depth 50–80 mm: mean |deviation|, nominal 0.206 → 0.366 [0.206, 0.366] mm" in answer

    velocity = {"command": "velocity", "optimal_velocity_mm_s": 12.55, "optimal_velocity_std_mm_s": 0.004,
                "searches_velocity_mm_s": [12.546, 12.554],
                "optimal_deviation_mm": 1.733, "fit": {"degree": 3, "r2": 0.9946},
                "paper": {"optimal_velocity_mm_s": [12.2, 12.6], "r2": 0.9879}, "wall_s": 46.0}
    answer = _written(tmp_path, "velocity", velocity).split("Answer", 1)[1]
    assert "optimal velocity 12.55 mm/s SD 0.004 mm/s over 2 searches; paper [12.2, 12.6]" in answer
    assert "fit R² (degree 3) 0.9946 paper 0.9879" in answer

    landscape = {"command": "landscape", "min_k_N_per_mm": 2.16, "min_c_Ns_per_mm": 0.75, "min_fitness": 0.012,
                 "grid_k": 41, "grid_c": 41}
    assert "grid minimum: k 2.16 N/mm" in _written(tmp_path, "landscape", landscape)


def test_a_tissue_report_gives_its_summaries_their_units(tmp_path):
    tissue = {"command": "identify --tissue", "tissue": "phantom", "trials": 2, "k_N_per_mm": [2.0, 2.3],
              "c_Ns_per_mm": [0.5, 0.7], "k_summary_N_per_mm": {"mean": 2.15, "min": 2.0, "max": 2.3},
              "c_summary_Ns_per_mm": {"mean": 0.6, "min": 0.5, "max": 0.7}, "k_error_percent": [0.2, -0.4],
              "c_error_percent": [4.0, -2.0], "stop_reason": ["stall", "stall"], "wall_s": 9.0,
              "errors_percent": {"k_N_per_mm": 0.3}}
    flat = _written(tmp_path, "tissue", tissue)
    assert "tissue preset phantom 2 trials, each its own drawn truth" in flat
    assert "k, elastic coefficient, mean (min–max) 2.15 [2, 2.3] N/mm mean |error| against each trial" in flat
    assert "k summary.mean k_summary_N_per_mm.mean 2.15 N/mm" in flat
    assert "errors.k, elastic coefficient errors_percent.k_N_per_mm 0.3 %" in flat  # the outer unit


def test_readable_names():
    assert report.name("k_N_per_mm") == "k, elastic coefficient"
    assert report.name("k_std_N_per_mm") == "k standard deviation"
    assert report.name("wall_s") == "wall time" and report.name("rollout_steps_per_s") == "rollout-steps per second"
    assert report.name("force_rms_N") == "force RMS" and report.name("deformation_r2") == "deformation R²"
    assert report.title("positioning_config") == "Positioning configuration"


@pytest.mark.parametrize("layout", ["branch", "packed", "detached", "worktree", "none"])
def test_the_commit_is_read_from_the_checkout_without_git(tmp_path, layout):
    sha = "0123456789abcdef0123456789abcdef01234567"
    git = tmp_path / ("repo/.git" if layout != "worktree" else "main/.git")
    (git / "refs/heads").mkdir(parents=True)
    if layout == "branch":
        (git / "HEAD").write_text("ref: refs/heads/main\n")
        (git / "refs/heads/main").write_text(sha + "\n")
    elif layout == "packed":
        (git / "HEAD").write_text("ref: refs/heads/main\n")
        (git / "packed-refs").write_text(f"# pack-refs with: peeled\n{sha} refs/heads/main\n")
    elif layout == "detached":
        (git / "HEAD").write_text(sha + "\n")
    elif layout == "worktree":
        (git / "worktrees/wt").mkdir(parents=True)
        (git / "worktrees/wt/HEAD").write_text("ref: refs/heads/feature\n")
        (git / "worktrees/wt/commondir").write_text("../..\n")
        (git / "refs/heads/feature").write_text(sha + "\n")
        (tmp_path / "repo").mkdir()
        (tmp_path / "repo/.git").write_text(f"gitdir: {git / 'worktrees/wt'}\n")
    else:
        (git / "HEAD").unlink(missing_ok=True)
    assert results.commit(tmp_path / "repo") == (None if layout == "none" else sha)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed")
def test_report_renders_in_headless_chromium(result_dir, tmp_path):
    """The documented screenshot script: the page must show the tables and the figures."""
    from matplotlib.image import imread

    html_file = report.write(result_dir, tmp_path / "report.html")
    shot = tmp_path / "shot.png"
    script = ROOT / "scripts" / "screenshot_report.sh"
    run = subprocess.run([str(script), str(html_file), str(shot), "1200x1600"], check=False,
                         capture_output=True, text=True, timeout=120,
                         env={"CHROMIUM": CHROMIUM, "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr
    pixels = imread(shot)[..., :3]
    assert pixels.shape[:2] == (1600, 1200)
    ink = pixels.min(axis=-1) < 0.9  # anything not white
    assert ink.mean() > 0.02  # text, table borders and figures were drawn
    colour = pixels.max(axis=-1) - pixels.min(axis=-1) > 0.3  # matplotlib's blue/red: the PNGs displayed
    assert colour.sum() > 200


def test_a_joint_fit_report_leads_with_each_recordings_rig_and_the_prediction(tmp_path):
    contact = {"value": 9.201, "free": True, "std": 0.001, "ci95": [9.199, 9.203], "identifiable": True}
    joint = {"command": "identify", "parameters": {
        "k_N_per_mm": {"value": 2.306, "free": True, "std": 0.002, "ci95": [2.301, 2.31], "identifiable": True}},
        "recordings": [{"recording": "run1", "file": "/data/run1.csv", "parameters": {"contact_mm": contact},
                        "fit": {"force_r2": 0.9975}}],
        "validation": [{"file": "/data/held.csv", "force_r2": 0.9973, "force_rms_N": 0.0201}],
        "stop_reasons": {"stall": 4}, "repeats": [{}] * 4, "wall_s": 20.0}
    answer = _written(tmp_path, "joint", joint).split("Answer", 1)[1].split("Results", 1)[0]
    assert "run1: contact 9.201 [9.199, 9.203] mm" in answer and "run1: fit: force R² 0.9975" in answer
    assert "predicted held.csv: force R² 0.9973 RMS 0.0201 N, its offsets re-fitted" in answer


def test_an_identification_against_its_twin_reports_its_error_as_a_number(tmp_path):
    """The default identify writes k_error_percent as one number (a tissue study as a list): both are a report."""
    from axial_jax.errors import InputError

    for errors in (-0.0002, [0.1, -0.3]):
        out = tmp_path / ("one" if isinstance(errors, float) else "trials")
        results.write(out, {"command": "identify", "k_error_percent": errors, "c_error_percent": errors})
        assert "<html" in report.render(out)
    results.write(tmp_path / "bad", {"command": "identify", "k_error_percent": "large"})
    with pytest.raises(InputError, match="k_error_percent must be a number or a list"):
        report.render(tmp_path / "bad")
