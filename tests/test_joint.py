"""Several recordings of one tissue fitted jointly, a held-out recording predicted, restarts of stalled
swarms, and the information criteria (issue 25, items 5, 6, 8).

The recordings are the MJX twin's, of one tissue with known truth, each with its own contact,
tare and velocity; each lasts the same time (the dwell makes up the difference), so the twin,
the joint step and the diagnostics compile once for all of them.
"""

import dataclasses
import json
import math
import warnings

import numpy as np
import pytest

from axial_jax.cli import main as cli
from axial_jax.data.events import noise_std
from axial_jax.data.reference import Reference
from axial_jax.engines import twin
from axial_jax.identification import driver as identification
from axial_jax.identification import validation
from axial_jax.identification.config import IdentifyConfig
from axial_jax.identification.diagnostics import information
from axial_jax.model import parameters
from axial_jax.model.drive import Protocol
from axial_jax.model.fitness import Objective
from axial_jax.optim import pso

TISSUE = dict(k_N_per_mm=2.3, c_Ns_per_mm=0.65)
RIGS = [dict(contact_mm=9.2, force_bias_N=0.04, velocity_mm_s=10.0),
        dict(contact_mm=11.1, force_bias_N=-0.03, velocity_mm_s=12.3),
        dict(contact_mm=10.4, force_bias_N=0.0, velocity_mm_s=15.0),
        dict(contact_mm=10.0, force_bias_N=0.02, velocity_mm_s=12.3)]  # the last is held out
FIT = ("k_N_per_mm", "c_Ns_per_mm", "contact_mm", "force_bias_N")
JOINT = IdentifyConfig(pso=pso.PSOConfig(n_particles=30, max_iterations=50, fit_target=0.0,
                                                        stall_iterations=15),
                                      fit=FIT, bounds=dict(contact_mm=(4.0, 16.0)), repeats=2, seed=0, joint=True)


def _recording(scene, scene_config, rig, seed):
    travel_s = (scene.gap_mm + 10.0) / rig["velocity_mm_s"]
    protocol = Protocol(depth_mm=10.0, velocity_mm_s=rig["velocity_mm_s"], rotation=False, dwell_s=3.2005 - travel_s)
    truth = dict(TISSUE, contact_mm=rig["contact_mm"], force_bias_N=rig["force_bias_N"])
    return twin.simulate(scene, parameters.with_values(scene_config, truth), protocol, 0.02, 0.01, seed=seed)


@pytest.fixture(scope="module")
def recordings(scene, scene_config):
    return [_recording(scene, scene_config, rig, seed) for seed, rig in enumerate(RIGS)]


@pytest.fixture(scope="module")
def joint(scene, scene_config, reduced, recordings):
    with pytest.warns(UserWarning):  # the 50-iteration cap's
        return identification.identify(recordings[:3], scene, scene_config, JOINT, engine=reduced, progress=False)


@pytest.mark.slow
def test_three_recordings_of_one_tissue_are_fitted_jointly(joint, recordings):
    assert joint.names == ("k_N_per_mm", "c_Ns_per_mm", "contact_mm[1]", "force_bias_N[1]", "contact_mm[2]",
                           "force_bias_N[2]", "contact_mm[3]", "force_bias_N[3]")
    out = joint.to_dict()
    assert abs(out["parameters"]["k_N_per_mm"]["value"] / TISSUE["k_N_per_mm"] - 1) < 0.03
    assert "contact_mm" not in out["parameters"]  # each recording's own
    for rig, entry in zip(RIGS, out["recordings"]):
        assert entry["fit"]["force_r2"] >= 0.95
        assert abs(entry["parameters"]["contact_mm"]["value"] - rig["contact_mm"]) < 0.3
        assert abs(entry["parameters"]["force_bias_N"]["value"] - rig["force_bias_N"]) < 0.015
        lo, hi = entry["parameters"]["contact_mm"]["ci95"]
        assert lo < entry["parameters"]["contact_mm"]["value"] < hi
    assert out["fit"]["n_free"] == 8 and out["fit"]["n_samples"] == sum(2 * len(r.t_s) for r in recordings[:3])
    assert out["fit"]["aic"] < out["fit"]["bic"]  # ln n > 2
    assert out["agreement"]["swarms"] == 2 and 1 <= out["agreement"]["agreed"] <= 2
    lines = joint.fit_csv().splitlines()
    assert lines[0].startswith("recording,t_s,x_mm,force_N,force_fit_N")
    assert [line.split(",")[0] for line in lines[1:]] == [str(r) for r in (1, 2, 3) for _ in range(len(recordings[0].t_s))]


@pytest.mark.slow
def test_the_identified_tissue_predicts_a_held_out_recording(joint, recordings, scene, scene_config, reduced):
    held = validation.validate(joint, recordings[3], scene, scene_config, JOINT, reduced, "held_out")
    assert held["force_r2"] >= 0.95 and held["force_rms_N"] < 2 * 0.02
    assert abs(held["parameters"]["contact_mm"] - RIGS[3]["contact_mm"]) < 0.3
    assert held["tissue"] == {n: pytest.approx(v) for n, v in zip(FIT[:2], joint.row_best(0)[:2])}
    softer = joint.estimates.copy()
    softer[:, 0] = 1.7  # a tissue identified wrong predicts the held-out recording worse
    worse = validation.validate(dataclasses.replace(joint, estimates=softer), recordings[3], scene, scene_config,
                                JOINT, reduced, "held_out")
    assert worse["tissue"]["k_N_per_mm"] == pytest.approx(1.7) and worse["force_rms_N"] > 1.05 * held["force_rms_N"]


def test_a_swarm_stalled_far_above_the_noise_floor_is_restarted(scene, scene_config, reduced, recordings):
    config = IdentifyConfig(pso=pso.PSOConfig(n_particles=5, max_iterations=36, fit_target=0.0,
                                                             stall_iterations=4),
                                           fit=FIT, bounds=dict(contact_mm=(4.0, 16.0)), repeats=2, seed=2,
                                           diagnostics=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the iteration cap's
        plain = identification.identify(recordings[0], scene, scene_config, config, engine=reduced, progress=False)
        restarted = identification.identify(recordings[0], scene, scene_config,
                                            dataclasses.replace(config, restart_factor=1.5), engine=reduced,
                                            progress=False)
    assert plain.restarts.sum() == 0 and restarted.restarts.sum() > 0
    assert restarted.compile_s == 0.0  # the same step: a restart compiles nothing
    assert np.all(np.diff(restarted.history_fitness, axis=0) <= 0)  # a restart keeps its best so far
    assert restarted.fitness.min() <= plain.fitness.min()
    assert len(restarted.history_fitness) > len(plain.history_fitness)  # the stall rule did not end it


def test_information_criteria_are_the_gaussian_likelihood_of_the_residual():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 2, 4000)
    clean = np.sin(3 * t)
    ref = Reference(t, t, clean + rng.normal(0, 0.02, t.size))
    fit = {"force_fit_N": clean}
    out = information([ref], [fit], Objective(use_deformation=False), 3)
    sigma = noise_std(ref)
    assert sigma == pytest.approx(0.02, rel=0.1)
    minus_two_log_l = t.size * math.log(2 * math.pi * sigma**2) + np.sum((ref.force_N - clean) ** 2) / sigma**2
    assert out == {"n_free": 3, "n_samples": t.size, "aic": pytest.approx(6 + minus_two_log_l),
                   "bic": pytest.approx(3 * math.log(t.size) + minus_two_log_l)}
    worse = information([ref], [{"force_fit_N": 0.9 * clean}], Objective(use_deformation=False), 3)
    more = information([ref], [fit], Objective(use_deformation=False), 5)
    assert worse["aic"] > out["aic"] and more["aic"] - out["aic"] == pytest.approx(4)


def test_a_reference_pattern_that_matches_nothing_is_one_line(tmp_path, capsys):
    code = cli.main(["identify", "--reference", str(tmp_path / "none*.csv"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "matches no file" in err and not (tmp_path / "o").exists()
    (tmp_path / "one.csv").write_text("t_s,x_mm,force_N\n")  # refused before it is read
    code = cli.main(["identify", "--reference", str(tmp_path / "one.csv"), "--per-recording", "friction_scale",
                     "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "needs several recordings" in err


def test_per_recording_names_from_the_command_line_are_a_joint_fits_own(tmp_path, capsys):
    from axial_jax.cli import identify

    t = np.arange(0.0, 3.0, 0.002)
    for name, contact in (("a.csv", 5.0), ("b.csv", 6.0)):
        force = 0.05 * np.maximum(10 * t - contact, 0.0) ** 1.5 + np.random.default_rng(1).normal(0, 0.005, t.size)
        (tmp_path / name).write_text(Reference(t, 10 * t, force).to_csv())
    given = ["identify", "--reference", str(tmp_path / "*.csv"), "--fit", "k_N_per_mm,friction_scale,contact_mm"]
    config = identify.configure(cli.parser().parse_args(given + ["--per-recording", " friction_scale, "]), {})
    assert config.joint and config.per_recording == ("friction_scale",)
    code = cli.main(given[:-1] + ["k_N_per_mm", "--per-recording", "friction_scale", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "'friction_scale', which is not identified (add it to --fit)" in err


@pytest.mark.slow
def test_several_references_from_the_command_line(tmp_path, capsys, recordings):
    for i, ref in enumerate(recordings[:3]):
        (tmp_path / f"run{i + 1}.csv").write_text(ref.to_csv())
    (tmp_path / "held.csv").write_text(recordings[3].to_csv())
    out = tmp_path / "out"
    code = cli.main(["identify", "--reference", str(tmp_path / "run*.csv"), "--fit", ",".join(FIT),
                     "--bounds", "contact_mm=4:16", "--particles", "30", "--iterations", "50", "--repeats", "2",
                     "--stall", "15", "--validate", str(tmp_path / "held.csv"), "--quiet", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0 and "run1" in printed and "predicts held: force R²" in printed
    result = json.loads((out / "result.json").read_text())
    assert [r["recording"] for r in result["recordings"]] == ["run1", "run2", "run3"]
    assert result["recordings"][1]["file"] == str((tmp_path / "run2.csv").resolve())
    assert result["validation"][0]["force_r2"] >= 0.95 and result["config"]["joint"] is True
    assert (out / "fit.csv").read_text().startswith("recording,") and (out / "fit.png").stat().st_size > 1000


def test_the_joint_vector_holds_the_shared_parameters_once_and_each_recordings_own(scene, scene_config):
    from axial_jax.errors import InputError
    from axial_jax.identification import joint as joint_lib

    pset = parameters.choose(scene_config, scene.gap_mm, ("k_N_per_mm", "contact_mm", "friction_scale", "force_bias_N"))
    lay = joint_lib.layout(pset, ("friction_scale",), 2)
    assert lay.shared == ("k_N_per_mm",) and lay.own == ("contact_mm", "friction_scale", "force_bias_N")
    assert lay.names == ("k_N_per_mm", "contact_mm[1]", "friction_scale[1]", "force_bias_N[1]",
                         "contact_mm[2]", "friction_scale[2]", "force_bias_N[2]")
    theta = np.arange(7.0)
    np.testing.assert_array_equal(lay.split(theta), [[0, 1, 2, 3], [0, 4, 5, 6]])  # in the recording's own order
    joint_set = joint_lib.joint_set(pset, lay)
    assert joint_set.lower[4] == pset.lower[1] and joint_set.log[5] == pset.log[2]
    with pytest.raises(InputError, match="not identified"):
        joint_lib.layout(pset, ("c_Ns_per_mm",), 2)
    with pytest.raises(InputError, match="joint=True"):
        IdentifyConfig(per_recording=("friction_scale",))


def test_a_joint_search_also_starts_from_each_recording_fitted_alone(scene, scene_config, reduced, recordings):
    """Each start holds one recording's own fit of the tissue and every recording's own fitted offsets."""
    config = dataclasses.replace(JOINT, pso=pso.PSOConfig(n_particles=12, max_iterations=4, fit_target=0.0),
                                 repeats=1, detect=True)
    lay = identification.joint_lib.layout(parameters.choose(scene_config, scene.gap_mm, FIT, dict(config.bounds.items())),
                                          (), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        starts = identification._alone(recordings[:2], scene, scene_config, config, reduced, lay, progress=False)
        alone = [identification.identify(r, scene, scene_config, dataclasses.replace(config, joint=False, diagnostics=False),
                                         engine=reduced, progress=False).row_best(0) for r in recordings[:2]]
    assert lay.names == ("k_N_per_mm", "c_Ns_per_mm", "contact_mm[1]", "force_bias_N[1]", "contact_mm[2]",
                         "force_bias_N[2]")
    for start, own in zip(starts, alone):
        assert start[:2] == pytest.approx(own[:2])
        assert start[2:] == pytest.approx(np.r_[alone[0][2:], alone[1][2:]])


def test_the_finish_anchors_a_joint_fits_shared_contact_shift_to_the_recordings_onsets(scene, scene_config, reduced,
                                                                                       recordings):
    """The finish moves every recording's contact alike until their median distance to the detected onsets is zero
    and holds them there: their differences are the swarms', the shift is recorded and said."""
    from axial_jax.errors import InputError
    from axial_jax.optim.pattern import PatternConfig

    config = dataclasses.replace(JOINT, pso=pso.PSOConfig(n_particles=12, max_iterations=4, fit_target=0.0),
                                 repeats=1, detect=True, bounds={}, refine=PatternConfig(rounds=3),
                                 anchor_contacts=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        result = identification.identify(recordings[:2], scene, scene_config, config, engine=reduced, progress=False)
        free = identification.identify(recordings[:2], scene, scene_config,
                                       dataclasses.replace(config, anchor_contacts=False, diagnostics=False),
                                       engine=reduced, progress=False)
    names = [result.names.index(f"contact_mm[{i}]") for i in (1, 2)]
    refined, swarm = result.row_best(0)[names], result.estimates[result.best_swarm(0)][names]
    detected = np.asarray(result.context["contact_detected_mm"])
    shift = float(result.refine["contact_shift_mm"][0])
    np.testing.assert_allclose(refined - swarm, [shift, shift], atol=2e-4)  # moved alike, then held
    assert np.median(detected - refined) == pytest.approx(0.0, abs=2e-4)
    assert "the contacts moved" in result.summary() and "contact_shift_mm" in result.to_dict()["refine"]
    assert "contact_shift_mm" not in free.refine and "the contacts moved" not in free.summary()
    with pytest.raises(InputError, match="anchor_contacts must be true or false"):
        IdentifyConfig(anchor_contacts="yes")


def test_a_contact_fitted_far_from_the_recordings_onset_is_said(scene, scene_config, reduced, recordings):
    """A contact held 1.5-2 mm past the detected onset gets one line naming both and another tip law; one boxed
    around the onset gets none."""
    config = dataclasses.replace(JOINT, pso=pso.PSOConfig(n_particles=12, max_iterations=4, fit_target=0.0),
                                 repeats=1, detect=True, joint=False, diagnostics=False)
    onset = RIGS[0]["contact_mm"]
    said = lambda result: [w for w in result.warnings if w.startswith("contact_mm is fitted")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        late = identification.identify(recordings[0], scene, scene_config,
                                       dataclasses.replace(config, bounds=dict(contact_mm=(onset + 1.5, onset + 2.0))),
                                       engine=reduced, progress=False)
        near = identification.identify(recordings[0], scene, scene_config,
                                       dataclasses.replace(config, bounds=dict(contact_mm=(onset - 0.3, onset + 0.3))),
                                       engine=reduced, progress=False)
    detected = late.context["contact_detected_mm"]
    assert abs(detected - onset) < 0.3
    (line,) = said(late)
    assert f"from the force's onset at {detected:.2f} mm" in line and "--set tip_law=quadratic" in line
    assert said(near) == []


def test_recordings_at_several_speeds_free_the_frictions_velocity_dependence(scene_config, recordings, capsys):
    """10, 12.3 and 15 mm/s show how the friction grows with speed; one speed, a friction whose level is held, a
    law without that dependence, or a shape the caller already chose leave the fit as it is."""
    from axial_jax.identification import detected

    fit = ("k_N_per_mm", "friction_scale", "contact_mm")
    assert detected.speeds_seen(recordings[:3], scene_config, fit, {}) == parameters.FRICTION_SHAPE
    assert detected.speeds_seen([recordings[1], recordings[3]], scene_config, fit, {}) == ()  # both 12.3 mm/s
    assert detected.speeds_seen(recordings[:1], scene_config, fit, {}) == ()
    assert detected.speeds_seen(recordings[:3], scene_config, ("k_N_per_mm", "contact_mm"), {}) == ()
    assert detected.speeds_seen(recordings[:3], scene_config, fit, {"friction_viscous_Ns_per_mm2": (0, 1)}) == ()
    assert detected.speeds_seen(recordings[:3], scene_config, fit, {}, held=("friction_static_ratio",)) == ()
    coulomb = dataclasses.replace(scene_config, friction=dataclasses.replace(scene_config.friction, model="coulomb"))
    assert detected.speeds_seen(recordings[:3], coulomb, fit, {}) == ()
    config = IdentifyConfig.recording(fit=fit, joint=True)
    freed = identification._speeds_seen(recordings[:3], scene_config, config, say=True)
    assert freed.fit == fit + parameters.FRICTION_SHAPE and "the recordings' speeds differ" in capsys.readouterr().err
    alone = IdentifyConfig.recording(fit=fit)
    assert identification._speeds_seen(recordings[:3], scene_config, alone, say=True) is alone
