"""CPU-sized smoke runs of the benchmark scripts: well-formed output (never timings)."""

import importlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # end to end: CI runs it; the README's quick command leaves it out

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


def _load(name):
    """The script as a module importable by name (throughput's child process imports it too)."""
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))
    return importlib.import_module(name)


@pytest.fixture(scope="module")
def repeat_stats():
    return _load("repeat_stats")


@pytest.fixture(scope="module")
def throughput():
    return _load("throughput")


def test_repeat_stats_small(repeat_stats, tmp_path):
    out = tmp_path / "rs"
    argv = ["--repeats", "2", "--particles", "6", "--iterations", "2", "--depth-mm", "3", "--dwell-s", "0.1",
            "--quiet", "--out", str(out)]
    assert repeat_stats.main(argv) == 0
    result = json.loads((out / "result.json").read_text())
    for name in ("k_N_per_mm", "c_Ns_per_mm"):
        s = result[name]
        assert s["min"] <= s["mean"] <= s["max"] and s["std"] >= 0
        assert len(result["per_repeat"][name]) == 2
    assert 1.612 <= result["k_N_per_mm"]["min"] and result["k_N_per_mm"]["max"] <= 3.164
    per = {name: np.asarray(result["per_repeat"][name], float) for name in ("k_N_per_mm", "c_Ns_per_mm")}
    for name, truth in (("k_N_per_mm", 2.165), ("c_Ns_per_mm", 0.754)):  # the statistics are the repeats'
        s = result[name]
        assert (s["mean"], s["std"], s["min"], s["max"]) == pytest.approx(
            (per[name].mean(), per[name].std(), per[name].min(), per[name].max()), rel=1e-12)
        assert result[f"{name[0]}_error_percent"] == pytest.approx(100 * (per[name].mean() / truth - 1), rel=1e-9)
    assert result["converged_fraction"] == np.mean(result["per_repeat"]["converged"])
    fitness = np.asarray(result["per_repeat"]["fitness"], float)
    assert np.all(np.isfinite(fitness)) and np.all(fitness >= 0)
    it = result["iterations"]
    assert 1 <= it["min"] <= it["median"] <= it["max"] <= 2 and sum(it["histogram"].values()) == 2
    assert result["iterations_run"] == it["max"]
    assert result["rollout_steps"] > 0
    assert result["rollout_steps_per_s"] == pytest.approx(result["rollout_steps"] / result["run_s"], rel=1e-9)
    assert result["compile_ahead_s"] > 0 and result["compile_s"] == 0  # compiled while the reference ran
    assert result["run_s"] > 0 and result["total_s"] >= result["reference_s"] + result["run_s"]
    assert math.isfinite(result["k_error_percent"]) and math.isfinite(result["c_error_percent"])
    assert result["versions"]["mujoco"]
    for name in ("summary.md", "convergence.png", "scatter.png", "history.npz"):
        assert (out / name).stat().st_size > 0
    assert "| k mean ± std (N/mm) |" in (out / "summary.md").read_text()


def test_throughput_small(throughput, tmp_path):
    out = tmp_path / "tp"
    assert throughput.main(["--batches", "3", "--steps", "40", "--reps", "1", "--threads", "2",
                            "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["steps"] == 40 and result["native_threads"] == 2
    (row,) = result["rows"]
    assert row["batch"] == 3
    for key in ("mjx_steps_per_s", "native_steps_per_s", "ratio_mjx_over_native", "mjx_run_s", "native_run_s"):
        assert row[key] > 0
    assert row["ratio_mjx_over_native"] == pytest.approx(row["mjx_steps_per_s"] / row["native_steps_per_s"], rel=1e-9)
    assert row["max_rel_fitness_diff"] < 1e-3  # the two engines agree
    assert "| 3 |" in (out / "summary.md").read_text()


def test_recordings_small(tmp_path):
    """N synthetic recordings identified as rows of one batch: one job per N, figures consistent with each other."""
    out = tmp_path / "rec"
    argv = ["--recordings", "2", "--particles", "4", "--iterations", "2", "--depth-mm", "10", "--dwell-s", "0.2",
            "--quiet", "--out", str(out)]
    assert _load("recordings").main(argv) == 0
    result = json.loads((out / "result.json").read_text())
    (job,) = result["jobs"]
    assert job["recordings"] == 2 and job["iterations_run"] == 2 and sum(job["stop_reasons"].values()) == 2
    assert job["rollout_steps"] == 2 * 4 * 2 * job["steps_per_recording"]
    run_s = job["identify_s"] - job["compile_s"]
    assert job["rollout_steps_per_s"] == pytest.approx(job["rollout_steps"] / run_s, rel=1e-9)
    for key in ("k_N_per_mm_error_percent", "contact_mm_error_mm", "force_bias_N_error_N"):
        assert 0 <= job["accuracy"][key]["median"] <= job["accuracy"][key]["p90"] < math.inf
    assert result["engine"] == "reduced" and "| 2 |" in (out / "summary.md").read_text()


@pytest.mark.parametrize("script, argv", [
    ("repeat_stats", ["--repeats", "0"]),
    ("repeat_stats", ["--depth-mm", "-1"]),
    ("repeat_stats", ["--fit-target", "nan"]),
    ("throughput", ["--batches", "10,x"]),
    ("throughput", ["--engines", "gpu"]),
    ("throughput", ["--threads", "-2"]),
])
def test_bad_input_exits_2_and_writes_nothing(script, argv, tmp_path, capsys, repeat_stats, throughput):
    module = {"repeat_stats": repeat_stats, "throughput": throughput}[script]
    out = tmp_path / "out"
    assert module.main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"{script}: error:") and len(err.splitlines()) == 1
    assert not out.exists()


def test_a_gpu_sized_job_on_a_cpu_says_up_front_how_long_it_takes(repeat_stats):
    import arguments

    paper = arguments.cpu_estimate("repeat_stats", {"mjx": 150 * 100 * 8006 * 100}, "150 × 100 rollouts")
    assert paper.startswith("repeat_stats: running on the CPU a job sized for a GPU (150 × 100 rollouts)")
    assert "up to about 1177 min (20 h)" in paper  # 1.2e11 rollout-steps at 0.17 M/s
    assert arguments.cpu_estimate("repeat_stats", {"reduced": 5 * 20 * 3905 * 100}, "small") is None


def test_swarms_small(tmp_path):
    out = tmp_path / "sw"
    argv = ["--seeds", "1", "--particles", "4", "--iterations", "2", "--depth-mm", "8", "--out", str(out)]
    assert _load("swarms").main(argv) == 0
    result = json.loads((out / "result.json").read_text())
    assert [r["scheme"] for r in result["rows"]] == ["1 swarm", "4 swarms", "4 swarms + restarts"]
    assert all(1 <= r["agree_agreed"] <= r["agree_swarms"] and r["iterations"] == 2 for r in result["rows"])
    assert "| scheme |" in (out / "summary.md").read_text()


def test_published_curve_reads_a_curve_digitised_in_any_order_and_reports_its_fit(tmp_path):
    """The script reads a header-less curve in metres, its points shuffled, as --sort-x does, and reports the fit
    over time and per point with the ruptures it found (a generator curve digitised every 0.2 mm stands in)."""
    from dataclasses import replace

    generator, published = _load("generator"), _load("published_curve")
    ins = replace(generator.draw(0, 1), velocity_mm_s=3.0, digitise_mm=0.2)
    ref, truth = generator.record(ins, 0)
    order = np.random.default_rng(0).permutation(len(ref.x_mm))
    path = tmp_path / "curve.csv"
    np.savetxt(path, np.c_[ref.x_mm[order] / 1e3, ref.force_N[order]], delimiter=",", fmt="%.9g")
    out = tmp_path / "out"
    assert published.main(["--file", str(path), "--seeds", "0", "--swarms", "1", "--particles", "8",
                           "--iterations", "2", "--quiet", "--out", str(out)]) == 0
    fit = json.loads((out / "result.json").read_text())["fits"][0]
    assert fit["ruptures_detected_x_mm"] == pytest.approx([layer["x_mm"] for layer in truth["layers"]], abs=0.5)
    assert -1 < fit["force_r2_per_point"] <= 1 and -1 < fit["force_r2"] <= 1 and fit["force_rms_N"] > 0
    assert published.main(["--file", str(path), "--seeds", "2-1", "--out", str(out)]) == 2  # one line, no traceback


def test_real_tissue_small(tmp_path):
    """A whole curve and a joint fit, tiny swarms: each rupture's depth and x error, each recording's contact
    error split into what the first recording shares and what the detection alone gives."""
    out = tmp_path / "rt"
    argv = ["--seeds", "1", "--parts", "whole,joint", "--particles", "8", "--iterations", "2", "--swarms", "1",
            "--refine-rounds", "0", "--quiet", "--out", str(out)]
    assert _load("real_tissue").main(argv) == 0
    result = json.loads((out / "result.json").read_text())
    (whole,), (joint,) = result["whole"], result["joint"]
    assert len(whole["depth_errors_mm"]) == len(whole["x_errors_mm"]) == len(whole["true_depths_mm"]) == 3
    assert all(0 <= e < 0.3 for e in whole["x_errors_mm"])  # a rupture's x is read from the drop itself (0.08-0.12)
    first, *others = joint["recordings"]
    assert first["relative_contact_error_mm"] == 0 and len(others) == 2
    assert all(r["detected_contact_error_mm"] < 0.3 and -1 < r["force_r2"] <= 1  # detected 0.025-0.225 mm off
               for r in joint["recordings"])


def test_contact_detection_small(tmp_path):
    """The detected onset over noise draws: draw 0 is real_tissue.py's own recording of the insertion."""
    generator, events = _load("generator"), importlib.import_module("axial_jax.data.events")
    out = tmp_path / "cd"
    assert _load("contact_detection").main(["--seeds", "0,1", "--draws", "2", "--out", str(out)]) == 0
    rows = json.loads((out / "result.json").read_text())["seeds"]
    assert [r["seed"] for r in rows] == [0, 1] and all(len(r["errors_mm"]) == 2 for r in rows)
    ref, truth = generator.record(generator.draw(1, layers=3), 1)
    assert rows[1]["errors_mm"][0] == pytest.approx(events.contact_mm(ref) - truth["contact_mm"])
    assert rows[1]["std_mm"] == pytest.approx(np.std(rows[1]["errors_mm"]))
    assert "| seed |" in (out / "summary.md").read_text()


def test_generator_variants_fits_a_fast_insertion_as_a_user_would(tmp_path):
    """One variant through the README's layered command: what the table reports, measured R² 0.9994, RMS 1.07 × the
    noise, depths 0.11-0.15 mm off; an unknown variant is one line and exit 2."""
    variants = _load("generator_variants")
    out = tmp_path / "gv"
    assert variants.main(["--variants", "fast15", "--out", str(out)]) == 0
    (row,) = json.loads((out / "result.json").read_text())["variants"]
    assert row["variant"] == "fast15" and len(row["depth_errors_mm"]) == 3
    assert row["force_r2"] > 0.997 and row["rms_over_true_noise"] < 1.3 and max(row["depth_errors_mm"]) < 0.3
    assert 0.8 < row["noise_estimate_over_true"] < 1.2 and abs(row["contact_error_mm"]) < 0.4
    assert variants.main(["--variants", "bogus", "--out", str(tmp_path / "bad")]) == 2
