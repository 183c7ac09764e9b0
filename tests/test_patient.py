"""Patient-specific compensation (issue 13): the cohort, patient mode, the truth it never reads, fallback, CLI."""

import contextlib
import json
import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_compensation import CONTROLLER, LOOP

from axial_jax.cli import main as cli
from axial_jax.control import compensation, experiments, patients, planning, punctures, trials
from axial_jax.data.signals import Measurement
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.optim.pso import PSOConfig

pytestmark = pytest.mark.slow  # end to end: CI runs it; the README's quick command leaves it out

TRIALS = trials.TrialConfig(force_noise_N=CONTROLLER.force_noise_N)
COHORT = patients.Cohort(patients=2, needles=3, plan_velocities_mm_s=(12.3, 20.0),
                            pso=PSOConfig(n_particles=16, max_iterations=20, stall_iterations=5))
POSITIONING = experiments.Positioning(depth_mm=LOOP.depth_mm, dwell_s=LOOP.dwell_s)
MODES = ("direct", "nominal", "patient")


def test_cohort_draws_one_tissue_per_patient_and_its_own_needles():
    a, b = patients.draw_cohort(TRIALS, COHORT), patients.draw_cohort(TRIALS, COHORT)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    for name in ("k_N_per_mm", "c_Ns_per_mm", "friction_scale"):
        per = getattr(a, name).reshape(COHORT.patients, COHORT.needles)
        assert (per == per[:, :1]).all() and per[0, 0] != per[1, 0]
    assert len(set(a.lead_error)) == len(a.lead_error)
    assert len({tuple(k) for k in a.noise_key}) == len(a.noise_key)
    for bad in ({"identify_needles": 3, "needles": 3}, {"fit": ("c_Ns_per_mm",)}, {"patients": 0},
                {"deformation": "no"}, {"plan_velocities_mm_s": (10.0, 0.0)}, {"plan_velocities_mm_s": (10, 10)},
                {"plan_velocities_mm_s": ("fast",)}, {"plan_velocities_mm_s": 12.3}, {"plan_force_fraction": 0},
                {"plan_force_fraction": 1.5}, {"plan_deviation_mm": float("nan")}):
        with pytest.raises(InputError):
            patients.Cohort(**bad)


def test_a_rollouts_own_k_and_settle_time_replace_the_controllers():
    ctl = compensation.Compensation(settle_s=1.0)
    s = compensation.initial_state(jax.random.PRNGKey(0), True, k_N_per_mm=4.0, settle_s=0.0)
    x = jnp.float32(0.03)
    for t in (0.001, 0.002):
        s, _ = ctl.command(s, jnp.float32(t), x, Measurement(x, jnp.float32(2.0), jnp.float32(0.0)))
    assert float(s.offset) == pytest.approx(2.0 / 4e3, rel=1e-5)  # judged at once, with its own k


def test_a_rollouts_own_correction_velocity_replaces_the_controllers():
    ctl = compensation.Compensation(correction_velocity_mm_s=10.0)
    states = compensation.initial_states(np.zeros((2, 2), np.uint32), [True, True],
                                         correction_velocity_mm_s=np.array([0.0, 40.0]))
    np.testing.assert_allclose(states.velocity, [0.0, 0.04])
    applied = []
    for i in range(2):
        s = jax.tree_util.tree_map(lambda a: a[i], states)._replace(offset=jnp.float32(1e-3))
        s, _ = ctl.command(s, jnp.float32(0.01), jnp.float32(0.0), Measurement(*(jnp.float32(0.0),) * 3))
        applied.append(float(s.applied))
    np.testing.assert_allclose(applied, [1e-4, 4e-4], rtol=1e-5)  # 10 mm/s (the controller's), 40 mm/s


def test_the_plan_takes_the_lowest_force_among_the_accurate_safe_velocities():
    deviation = [[0.01, 0.05, 0.08, 0.3],   # three within 0.1 mm: the lowest peak of them (20 N)
                 [0.6, 0.3, 0.2, np.nan],   # none within: the safe one of least deviation
                 [0.0, 0.1, 0.2, 0.3],      # none safe: the lowest peak
                 [0.0, 0.02, 0.05, 0.09]]   # the lowest peak (index 3) stops: index 1
    peak = [[28.0, 24.0, 20.0, 15.0], [10.0, 27.0, 28.6, 1.0], [31.0, 29.0, 30.0, np.nan], [25.0, 22.0, 23.0, 5.0]]
    stopped = np.zeros((4, 4), bool)
    stopped[3, 3] = True
    choice, safe, close = planning.choose_velocity(deviation, peak, stopped, 30.0, 0.95, 0.1)
    assert choice.tolist() == [2, 1, 1, 1]
    assert safe.tolist() == [True, True, False, True] and close.tolist() == [True, False, False, True]


@pytest.fixture(scope="module")
def patient_run(engine, scene, scene_config, reduced):
    twin = punctures.Twin(engine, scene, scene_config, CONTROLLER)
    return experiments.positioning(twin, POSITIONING, TRIALS, MODES, COHORT, identifier=reduced)


def test_patient_mode_identifies_each_patient_and_compensates_its_needles(patient_run):
    r, n = patient_run, COHORT.patients * COHORT.compensated
    for key in ("direct_mm", "compensated_mm", "patient_deviation_mm", "patient_signed_mm"):
        assert r[key].shape == (n,)
    np.testing.assert_array_equal(r["patient_deviation_mm"], np.abs(r["patient_signed_mm"]))
    assert r["patient_coincidence"] == np.mean(r["patient_deviation_mm"] < r["threshold_mm"])
    np.testing.assert_array_equal(r["needle_patient"], [0, 0, 1, 1])
    assert not r["patient_stopped"].any() and r["patient_converged"].all()
    assert r["patient_deviation_mm"].mean() < r["direct_mm"].mean() / 3
    assert r["patient_deviation_mm"].mean() < r["compensated_mm"].mean()  # patient mode beats nominal mode
    assert len(r["patients"]) == COHORT.patients
    for p in r["patients"]:
        k = p["identified"]["k_N_per_mm"]
        assert not p["fallback"] and k["identifiable"] and k["ci95"][0] < k["value"] < k["ci95"][1]
        assert p["k_N_per_mm"] == k["value"] and abs(k["value"] / p["truth"]["k_N_per_mm"] - 1) < 2e-2
        assert p["identify_wall_s"] > 0
        plan = p["plan"]
        assert plan["candidates_mm_s"] == list(COHORT.plan_velocities_mm_s) and plan["safe"]
        assert p["correction_velocity_mm_s"] in COHORT.plan_velocities_mm_s
        assert len(plan["predicted_deviation_mm"]) == len(plan["predicted_peak_force_N"]) == 2
    assert r["identification"][0]["swarms"] == COHORT.patients
    assert r["plan"]["rollouts"] == COHORT.patients * len(COHORT.plan_velocities_mm_s) and r["plan"]["wall_s"] > 0


def test_the_controller_never_reads_the_truth(monkeypatch, patient_run, engine, scene, scene_config, reduced):
    """The drawn truth turned to garbage once the recordings exist changes nothing in patient mode."""
    drawn, original = [], patients.record

    def draw(*args):
        drawn.append(experiments.draw_cohort.__wrapped__(*args))
        return drawn[-1]

    def record(*args, **kwargs):
        refs = original(*args, **kwargs)
        for a in (drawn[0].k_N_per_mm, drawn[0].c_Ns_per_mm, drawn[0].friction_scale):
            a[:] = 1e3
        return refs

    draw.__wrapped__ = patients.draw_cohort
    monkeypatch.setattr(experiments, "draw_cohort", draw)
    monkeypatch.setattr(patients, "record", record)
    twin = punctures.Twin(engine, scene, scene_config, CONTROLLER)
    r = experiments.positioning(twin, POSITIONING, TRIALS, MODES, COHORT, identifier=reduced)
    assert all(p["truth"]["k_N_per_mm"] == 1e3 for p in r["patients"])  # the garbage did land
    np.testing.assert_array_equal(r["patient_signed_mm"], patient_run["patient_signed_mm"])
    assert [p["k_N_per_mm"] for p in r["patients"]] == [p["k_N_per_mm"] for p in patient_run["patients"]]


def test_the_patients_identification_runs_on_the_host_cores_of_a_cpu_and_on_an_accelerator(engine, scene,
                                                                                           scene_config):
    twin = punctures.Twin(engine, scene, scene_config, CONTROLLER)
    cpu, placed = patients.identification_engine(twin, "cpu")
    assert list(cpu.mesh.devices.flat) == jax.devices("cpu") and placed is sharding.on_host
    gpu, placed = patients.identification_engine(twin, "gpu")  # the default devices: one batch there
    assert list(gpu.mesh.devices.flat) == jax.devices() and placed is contextlib.nullcontext
    assert patients.identification_engine(twin)[1] is (sharding.on_host if jax.default_backend() == "cpu"
                                                        else contextlib.nullcontext)


def test_an_undetermined_patient_falls_back_to_the_nominal_k(monkeypatch, engine, scene, scene_config, reduced):
    original = patients.identify_lib.identify

    def failing(*args, **kwargs):
        result = original(*args, **kwargs)
        result.estimates[::len(result.estimates) // kwargs.get("groups", 1)] = np.nan  # patient 0's swarm, each depth
        return result

    monkeypatch.setattr(patients.identify_lib, "identify", failing)
    depth = experiments.Depth(depths_mm=(5.0, LOOP.depth_mm), trials_per_depth=1, dwell_s=LOOP.dwell_s)
    twin = punctures.Twin(engine, scene, scene_config, CONTROLLER)
    r = experiments.depth(twin, depth, TRIALS, MODES, COHORT, identifier=reduced)
    assert r["patient_deviation_mm"].shape == (2, COHORT.patients * COHORT.compensated)
    np.testing.assert_allclose(r["patient_max_mm"], r["patient_deviation_mm"].max(1))
    assert [(p["depth_mm"], p["patient"], p["fallback"]) for p in r["patients"]] == \
        [(5.0, 0, True), (5.0, 1, False), (10.0, 0, True), (10.0, 1, False)]
    fell = r["patients"][0]
    assert fell["k_N_per_mm"] == CONTROLLER.k_N_per_mm and fell["why"].startswith("k not determined")
    assert fell["plan"] is None and fell["correction_velocity_mm_s"] == CONTROLLER.correction_velocity_mm_s
    # patient 0's needles are compensated exactly as the nominal mode compensates them
    first = r["needle_patient"] == 0
    np.testing.assert_allclose(r["patient_deviation_mm"][:, first], r["compensated_mm"][:, first], atol=1e-6)


def test_compensate_patient_mode_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["compensate", "--mode", "direct,nominal,patient", "--experiment", "positioning",
                   "--patients", "2", "--needles", "3", "--depth", "10", "--dwell", "3", "--force-limit", "5",
                   "--out", str(out)])
    assert rc == 0
    r = json.loads((out / "result.json").read_text())
    assert r["modes"] == list(MODES) and r["cohort"]["patients"] == 2
    p = r["positioning"]
    assert {"direct_mm", "compensated_mm", "compensated_coincidence", "patient_coincidence",
            "patient_deviation_mm", "patients"} <= set(p)
    assert len(p["patient_deviation_mm"]) == 4 and len(p["patients"]) == 2
    assert {"identified", "truth", "fallback", "identify_wall_s"} <= set(p["patients"][0])
    assert (out / "positioning.png").stat().st_size > 0
    assert "patient" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["--mode", "patient,bogus"], ["--mode", ","], ["--patients", "2"],
                                  ["--no-deformation"], ["--mode", "patient", "--patients", "0"],
                                  ["--mode", "patient", "--needles", "2", "--identify-needles", "2"],
                                  ["--mode", "patient", "--trials", "5"], ["--plan-velocities", "20"],
                                  ["--mode", "patient", "--plan-velocities", "fast"],
                                  ["--mode", "patient", "--plan-velocities", "20,-5"]])
def test_compensate_patient_bad_input_exits_2_with_one_line(tmp_path, capsys, argv):
    out = tmp_path / "bad"
    assert cli.main(["compensate", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("axial-jax: error:") and "\n" not in err
    assert not out.exists()


def _without_timing(value):
    """``value`` with its wall and compile times dropped (all that two runs of the same work differ by) and NaN as
    None (NaN equals nothing)."""
    timing = {"wall_s", "identify_wall_s", "swarm_wall_s", "compile_s", "diagnostics_s"}
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if k not in timing}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_without_timing(v) for v in value]
    if isinstance(value, (float, np.floating)) and np.isnan(value):
        return None
    return value


def test_both_experiments_side_by_side_give_what_each_gives_alone(monkeypatch, engine, scene, scene_config):
    threads = []
    for name in ("positioning", "depth"):
        monkeypatch.setattr(experiments, name, lambda *a, run=getattr(experiments, name), **k: (
            threads.append(threading.current_thread().name), run(*a, **k))[1])
    setups = (POSITIONING, experiments.Depth(depths_mm=(LOOP.depth_mm,), dwell_s=LOOP.dwell_s))
    run = [experiments.compensate(engine, scene, scene_config, CONTROLLER, TRIALS, setups, modes=MODES,
                                  cohort=COHORT, side_by_side=side).to_dict() for side in (False, True)]
    assert threads[:2] == ["MainThread"] * 2 and all(t.startswith("experiment") for t in threads[2:])
    assert run[0]["positioning"]["patients"] and run[0]["depth"]["patients"]
    assert _without_timing(run[1]) == _without_timing(run[0])
