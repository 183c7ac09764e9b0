"""CPU-sized smoke runs of the benchmark scripts: well-formed output (never timings)."""

import importlib
import json
import math
import sys
from pathlib import Path

import pytest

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
    assert 0 <= result["converged_fraction"] <= 1
    it = result["iterations"]
    assert 1 <= it["min"] <= it["median"] <= it["max"] <= 2 and sum(it["histogram"].values()) == 2
    assert result["iterations_run"] == it["max"]
    assert result["rollout_steps"] > 0 and result["rollout_steps_per_s"] > 0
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
    assert row["max_rel_fitness_diff"] < 1e-3  # the two engines agree
    assert "| 3 |" in (out / "summary.md").read_text()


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


def test_swarms_small(tmp_path):
    out = tmp_path / "sw"
    argv = ["--seeds", "1", "--particles", "4", "--iterations", "2", "--depth-mm", "8", "--out", str(out)]
    assert _load("swarms").main(argv) == 0
    result = json.loads((out / "result.json").read_text())
    assert [r["scheme"] for r in result["rows"]] == ["1 swarm", "4 swarms", "4 swarms + restarts"]
    assert all(1 <= r["agree_agreed"] <= r["agree_swarms"] and r["iterations"] == 2 for r in result["rows"])
    assert "| scheme |" in (out / "summary.md").read_text()
