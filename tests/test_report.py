"""The HTML run report: content, units, self-containment, CLI errors, and a real browser."""

import base64
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from axial_jax import plots, report, results
from axial_jax.cli import main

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


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    """A small result directory in the shape the commands write (records, nested config, figures)."""
    out = tmp_path_factory.mktemp("run") / "compensate"
    history = np.geomspace(1.0, 0.05, 8)[:, None] * np.array([1.0, 1.3])
    figures = {"convergence.png": plots.convergence(history),
               "scatter.png": plots.scatter(np.array([2.1, 2.2]), np.array([0.7, 0.8]))}
    result = {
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

    flat = re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", text))
    assert "deviation_mm 0.54 mm" in flat
    assert "coincidence_percent 80 %" in flat
    assert "velocity_mm_s 12.3 mm/s" in flat
    assert "converged yes" in flat
    assert "velocities_mm_s [2, 5, 10, 15] mm/s" in flat
    # equal-length lists are columns of one table: per puncture (long), per depth (a nested section)
    assert ("# direct_mm (mm) compensated_mm (mm) extra0_N (N) extra1_N (N) extra2_N (N) extra3_N (N) "
            "0 0 0 0 1 2 3 1 0.1 0.01 0 1 2 3") in flat and "19 1.9 0.19 0 1 2 3" in flat
    assert ("depth_mm (mm) direct_mean_mm (mm) direct_runs_mm (mm) 0 50 1.58 [1.5, 1.6] 1 60 1.9 [1.8, 2] "
            "2 70 2.15 [2.1, 2.2]") in flat
    assert "trials 5" in flat
    assert "# extra4_N (N) extra5_N (N) 0 4 5 1 4 5" in flat  # more than MAX_COLUMNS: a second table
    assert "deviation_mm (mm)" in flat and "0.61" in flat  # the records table, unit in its header
    assert "protocol.depth_mm 30 mm" in flat and "threshold_mm 0.5 mm" in flat
    assert "bounds.k_N_per_mm [1.612, 3.164] N/mm" in flat
    # two short lists that merely share a length stay rows of the key table
    assert "coarse_mm_s [2, 5, 10] mm/s surface_depths_mm [54, 55, 56] mm" in flat
    versions = json.loads((result_dir / "result.json").read_text())["versions"]
    assert f"jax {versions['jax']}" in flat and f"mujoco {versions['mujoco']}" in flat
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
