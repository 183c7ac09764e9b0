"""Trials and the compensation experiments: shared trials, result files, bad input."""

import json

import numpy as np
import pytest
from conftest import SHORT
from test_compensation import CONTROLLER, LOOP

from axial_jax.cli import main as cli
from axial_jax.control import experiments, punctures, tissue_study, trials
from axial_jax.errors import InputError
from axial_jax.identification.config import IdentifyConfig
from axial_jax.model import drive, parameters
from axial_jax.optim.pso import PSOConfig

pytestmark = pytest.mark.slow  # end to end: CI runs it; the README's quick command leaves it out

TRIALS = trials.TrialConfig(force_noise_N=CONTROLLER.force_noise_N)


def test_trials_are_seeded_and_inside_their_preset():
    a, b = trials.draw(TRIALS, 50), trials.draw(TRIALS, 50)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    other = trials.draw(trials.TrialConfig(seed=1), 50)
    assert not np.allclose(a.k_N_per_mm, other.k_N_per_mm)
    for name in ("k_N_per_mm", "c_Ns_per_mm", "friction_scale"):
        lo, hi = getattr(trials.PRESETS["phantom"], name)
        values = getattr(a, name)
        assert values.min() >= lo and values.max() <= hi
    assert 0 < np.std(a.lead_error) < 3 * TRIALS.lead_error_std
    with pytest.raises(InputError):
        trials.TrialConfig(tissue="liver")


def test_direct_and_compensated_runs_share_their_trials(engine, scene, scene_config):
    n = 2
    drawn = trials.draw(TRIALS, n)
    cmd = drive.command(LOOP, scene.gap_mm, scene.dt)
    depths = np.full(n, LOOP.depth_mm)
    runs = punctures.punctures(punctures.Twin(engine, scene, scene_config, CONTROLLER), drawn,
                               punctures.Rows(cmd, depths, np.full(n, cmd.t[-1])))
    tr, st = runs["trace"], runs["trace"].controller
    for i in range(n):
        first = int(np.argmax(st.corrections[n + i] > 0))
        assert first > 0
        # the same tissue, lead error and noise key: identical, bit for bit, until the first correction
        np.testing.assert_array_equal(tr.x_mm[i, :first], tr.x_mm[n + i, :first])
        np.testing.assert_array_equal(st.force[i, :first], st.force[n + i, :first])
    direct, compensated = (np.abs(d) for d in runs["deviation_mm"])
    assert (compensated < direct).all()
    # the metrics reduced inside the program are the trace's, bit for bit
    traced = tr.x_mm[:, -1].astype(float) - scene.gap_mm - LOOP.depth_mm - tr.target_mm[:, -1].astype(float)
    np.testing.assert_array_equal(np.concatenate(runs["deviation_mm"]), traced)
    np.testing.assert_array_equal(np.concatenate(runs["peak_force_N"]), np.abs(tr.force_N).max(1))
    np.testing.assert_array_equal(np.concatenate(runs["corrections"]), st.corrections[:, -1])


def test_depth_experiment_rises_with_depth_and_compensation_helps(engine, scene, scene_config):
    r = experiments.depth(punctures.Twin(engine, scene, scene_config, CONTROLLER),
                          experiments.Depth(depths_mm=(5.0, 10.0), trials_per_depth=1, dwell_s=LOOP.dwell_s),
                          TRIALS)
    assert r["depth_mm"] == [5.0, 10.0]
    assert r["direct_mean_mm"][1] > r["direct_mean_mm"][0]
    assert (r["compensated_mean_mm"] < r["direct_mean_mm"]).all()
    assert not r["direct_stopped"].any() and not r["compensated_stopped"].any()


def test_compensate_writes_the_result_file_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["compensate", "--trials", "2", "--trials-per-depth", "1", "--depth", "10", "--depths", "5,10",
                   "--dwell", "3", "--force-limit", "5", "--k", "2.2", "--c", "0.7", "--out", str(out)])
    assert rc == 0
    r = json.loads((out / "result.json").read_text())
    p = r["positioning"]
    assert {"depth_mm", "threshold_mm", "direct_mm", "compensated_mm", "direct_coincidence",
            "compensated_coincidence"} <= set(p)
    assert len(p["direct_mm"]) == len(p["compensated_mm"]) == 2
    assert p["direct_coincidence"] == np.mean(np.array(p["direct_mm"]) < p["threshold_mm"])
    d = r["depth"]
    assert {"depth_mm", "direct_mean_mm", "compensated_mean_mm", "direct_std_mm", "compensated_std_mm"} <= set(d)
    assert d["depth_mm"] == [5.0, 10.0] and len(d["compensated_std_mm"]) == 2
    assert r["nominal"] == {"k_N_per_mm": 2.2, "c_Ns_per_mm": 0.7, "source": "flags"}
    assert r["controller"]["force_limit_N"] == 5.0
    assert (out / "positioning.png").stat().st_size > 0 and (out / "depth.png").stat().st_size > 0
    assert "coincidence" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["--k", "-1"], ["--depths", "50,x"], ["--depths", "150"], ["--threshold", "0"],
                                  ["--identified", "missing/result.json"], ["--tissue", "liver"]])
def test_compensate_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv):
    out = tmp_path / "bad"
    assert cli.main(["compensate", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("axial-jax: error:") and "\n" not in err
    assert not out.exists()


def test_identified_result_file_gives_the_nominal(tmp_path):
    from axial_jax.cli.compensate import nominal
    path = tmp_path / "result.json"
    path.write_text(json.dumps({"k_N_per_mm": 2.1, "c_Ns_per_mm": 0.8}))
    args = cli.parser().parse_args(["compensate", "--identified", str(path)])
    assert nominal(args) == {"k_N_per_mm": 2.1, "c_Ns_per_mm": 0.8, "source": str(path.resolve())}
    path.write_text("{}")
    with pytest.raises(InputError):
        nominal(args)


def test_identification_on_tissues_is_one_batch_of_per_trial_references(engine, scene, scene_config):
    config = IdentifyConfig(pso=PSOConfig(n_particles=8, max_iterations=3))
    r = tissue_study.identify_tissue(engine, scene, scene_config, SHORT,
                                     trials.TrialConfig(tissue="pig_kidney", vary_friction=False), 2, config)
    lo, hi = parameters.FIXED_BOXES["k_N_per_mm"]  # the default box
    assert r["k_N_per_mm"].shape == r["c_Ns_per_mm"].shape == (2,)
    assert ((r["k_N_per_mm"] >= lo) & (r["k_N_per_mm"] <= hi)).all()
    assert r["k_summary_N_per_mm"]["min"] <= r["k_summary_N_per_mm"]["mean"] <= r["k_summary_N_per_mm"]["max"]
    assert np.isfinite(r["fitness"]).all() and r["rollout_steps"] > 0
    # each swarm fits its own reference: the two truths differ, and so do the estimates
    truth = r["truth"]["k_N_per_mm"]
    assert abs(truth[0] - truth[1]) > 0.05
    assert np.sign(r["k_N_per_mm"][0] - r["k_N_per_mm"][1]) == np.sign(truth[0] - truth[1])
