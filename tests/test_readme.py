"""What a newcomer reads runs as written: the Python quick start of the README and of ``axial_jax``'s
docstring; the library's defaults are the command line's; a run says what it replaces."""

import json
import re
import textwrap
from argparse import Namespace
from pathlib import Path

import axial_jax
from axial_jax.cli.identify import configure
from axial_jax.identification.config import RECORDING_SWARMS, RESTART_FACTOR, IdentifyConfig

README = Path(__file__).resolve().parents[1] / "README.md"


def _readme_quick_start() -> str:
    section = README.read_text().split("## From Python\n", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def _docstring_quick_start() -> str:
    block = axial_jax.__doc__.split("Quick start", 1)[1].split("::\n", 1)[1]
    return textwrap.dedent(block)


def test_the_quick_start_runs_as_written_and_saves_what_the_cli_writes(tmp_path, monkeypatch, capsys):
    code = _readme_quick_start()
    assert code.strip() == _docstring_quick_start().strip()  # one quick start: the README's is the docstring's
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out.splitlines()
    assert printed[0].startswith("k_N_per_mm = ") and "(95 % intervals)" in printed[0]
    saved = json.loads((tmp_path / "results/python/result.json").read_text())
    for key in ("config", "device", "engine", "scene", "reference", "parameters", "versions"):
        assert key in saved
    k = saved["parameters"]["k_N_per_mm"]
    assert k["ci95"][0] <= 2.0 <= k["ci95"][1] and k["identifiable"]  # the twin's truth is inside


def test_the_library_defaults_are_the_command_lines():
    flags = dict(particles=None, iterations=None, fit_target=None, levy_beta=None, levy_alpha0=None, stall=None,
                 objective=None, repeats=None, seed=None, noise_floor_factor=None, fit=None, bounds=None)
    assert configure(Namespace(reference=None, **flags), {}) == IdentifyConfig()
    recording = IdentifyConfig.recording()
    assert configure(Namespace(reference=["puncture.csv"], **flags), {}) == recording
    assert (recording.repeats, recording.restart_factor) == (RECORDING_SWARMS, RESTART_FACTOR)
    assert IdentifyConfig().pso.fit_target == recording.pso.fit_target == 0.0


def test_a_run_that_replaces_a_result_says_so_and_from_when(tmp_path, capsys):
    from axial_jax.output import results

    out = tmp_path / "identify"
    results.write(out, {"answer": 1})
    assert capsys.readouterr().err == ""  # a new directory replaces nothing
    created = json.loads((out / "result.json").read_text())["created"]
    results.write(out, {"answer": 2})
    assert capsys.readouterr().err == f"axial-jax: replacing {out} (written {created})\n"


def _readme_examples():
    import importlib.util

    path = README.parent / "scripts" / "readme_examples.py"
    spec = importlib.util.spec_from_file_location("readme_examples", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_examples_fails_a_miss_beyond_chance_not_one_calibrated_interval_in_twenty(tmp_path, monkeypatch):
    """The nuisance example's friction_scale (its least-squares minimum 2.83 σ from the truth on the README's
    noise draw, as one of 16 calibrated 95 % intervals is on about half of all draws) is a note; a truth
    beyond the simultaneous intervals of the README's 16 (a stop short of the minimum left unwidened, a bias)
    is a failure."""
    examples = _readme_examples()
    assert examples.MARGIN == examples.allowed_sigma(16)
    assert 0.98 < examples.allowed_sigma(16) < 1.0 and examples.allowed_sigma(1) == 0.0
    monkeypatch.setattr(examples, "ROOT", tmp_path)
    (tmp_path / "results" / "nuisance").mkdir(parents=True)

    def check(lo, hi, std):
        table = {n: {"value": t, "std": 1e-3, "ci95": [t - 2e-3, t + 2e-3], "free": True, "identifiable": True}
                 for n, t in examples.TRUTHS["results/nuisance"].items()}
        table["friction_scale"].update(value=1.001047, std=std, ci95=[lo, hi])
        (tmp_path / "results" / "nuisance" / "result.json").write_text(json.dumps({"parameters": table}))
        notes = []
        return examples.check("results/nuisance", "", notes), notes

    problems, notes = check(1.00024374, 1.00159419, 2.7913e-4)  # the README's run
    assert problems == [] and "misses the truth 1 by 0.87 σ" in notes[0]
    problems, notes = check(1.00040, 1.00159, 2.7913e-4)  # 1.43 σ beyond its end
    assert "by 1.43 σ" in problems[0] and notes == []
    assert check(0.9996, 1.0016, 2.7913e-4) == ([], [])
