"""Identification against a twin with known truth, noise-free and noisy."""

import dataclasses

import jax
import numpy as np
import pytest
from conftest import SHORT

from axial_jax.data.reference import Reference
from axial_jax.engines import sharding, twin
from axial_jax.errors import InputError
from axial_jax.identification import driver as identification
from axial_jax.identification.config import Bounds, IdentifyConfig
from axial_jax.identification import diagnostics
from axial_jax.identification.diagnostics import identifiability, misfit_notes
from axial_jax.model import drive, parameters
from axial_jax.model.fitness import Objective
from axial_jax.optim import pso, uncertainty

TRUTH = dict(k_N_per_mm=2.165, c_Ns_per_mm=0.754)
# One configuration for every identification here, so the swarm step compiles once.
CONFIG = IdentifyConfig(
    pso=pso.PSOConfig(n_particles=30, max_iterations=15, fit_target=1e-3), repeats=2, seed=3)


def _reference(scene, scene_config, engine, noise_N=0.0, noise_mm=0.0, seed=0, protocol=SHORT):
    cfg = dataclasses.replace(scene_config, tissue=dataclasses.replace(scene_config.tissue, **TRUTH))
    return twin.simulate(scene, cfg, protocol, noise_N, noise_mm, seed, engine=engine)


def _errors(result):
    return (abs(result.k_mean / TRUTH["k_N_per_mm"] - 1), abs(result.c_mean / TRUTH["c_Ns_per_mm"] - 1))


def test_noise_free_twin_recovers_the_truth(scene, scene_config, engine):
    ref = _reference(scene, scene_config, engine)
    result = identification.identify(ref, scene, scene_config, CONFIG, engine=engine, progress=False)
    k_err, c_err = _errors(result)
    assert k_err < 0.01 and c_err < 0.02
    assert result.converged.all() and (result.iterations <= CONFIG.pso.max_iterations).all()
    assert result.history_fitness.shape == (result.iterations.max(), CONFIG.repeats)
    assert np.all(np.diff(result.history_fitness, axis=0) <= 0)
    assert not result.force_only and result.rollout_steps > 0
    assert any(w.startswith("the best swarm stopped at its fit target") for w in result.warnings)
    table = identifiability(result)
    for name, truth in TRUTH.items():  # stopped short of the minimum, the intervals still reach the truth
        lo, hi = table[name]["ci95"]
        assert lo <= truth <= hi and table[name]["identifiable"]
        assert abs(table[name]["value"] + table[name]["to_minimum"] - truth) < 1e-3 * truth  # the step's end


def test_the_fit_and_intervals_compiled_ahead_are_the_programs_diagnose_runs(scene, scene_config, engine, reduced):
    """diagnostics.compile_ahead traces (and compiles) what diagnose then calls, so that the identification's
    diagnostics wait on no trace of their own (a free set in an order no other test uses: new programs here)."""
    ref = _reference(scene, scene_config, engine, noise_N=0.02, noise_mm=0.01)
    pset = parameters.choose(scene_config, scene.gap_mm, ("cutting_force_N", "c_Ns_per_mm", "k_N_per_mm"))
    base, objective = parameters.base_params(scene_config, scene.gap_mm), Objective()
    traced = []
    listen = lambda event, secs, **kw: traced.append(kw.get("fun_name")) if event.endswith("jaxpr_trace_duration") else None
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        diagnostics.compile_ahead(reduced, [ref], pset, base, objective)
        ahead = len(traced)
        theta = np.array([pset.value(n) for n in pset.free]) * 1.01
        fit = diagnostics.fit_quality(reduced, [ref], pset, base, objective, [theta])[0]
        interval = uncertainty.at_rows(reduced, [ref], pset, base, objective, [theta])[0]
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert "_channels" in traced[:ahead] and "<lambda>" in traced[:ahead]
    assert "_channels" not in traced[ahead:] and "<lambda>" not in traced[ahead:]
    assert 0.9 < fit["force_r2"] <= 1 and np.all(np.isfinite(interval["std"]))


def test_groups_in_one_batch_search_as_each_group_alone(scene, scene_config, engine, reduced):
    """identify's groups: each group's swarms as that group identified alone, bit for bit, also once the
    stopped swarms are no longer stepped (the stall rule stops them at different iterations)."""
    refs = [_reference(scene, scene_config, engine, noise_N=0.02, noise_mm=0.01, seed=s) for s in range(6)]
    config = IdentifyConfig(pso=pso.PSOConfig(n_particles=8, max_iterations=12, stall_iterations=2), seed=4)
    run = lambda refs, groups=1: identification.identify(refs, scene, scene_config, config, engine=reduced,
                                                         progress=False, groups=groups)
    both, alone = run(refs, 2), [run(refs[:3]), run(refs[3:])]
    for name in ("estimates", "fitness", "iterations", "stop_reason"):
        np.testing.assert_array_equal(getattr(both, name), np.concatenate([getattr(a, name) for a in alone]))
    assert len(set(both.iterations.tolist())) > 1  # some stopped before others: the loop stepped fewer
    for r in range(6):
        np.testing.assert_array_equal(both.uncertainty[r]["ci95"], alone[r // 3].uncertainty[r % 3]["ci95"])
    with pytest.raises(InputError, match="groups"):
        run(refs, 4)


def test_on_an_accelerator_the_swarms_step_as_one_batch_to_the_end_and_search_as_on_a_cpu(
        scene, scene_config, engine, reduced, monkeypatch):
    """Where the devices are not CPUs (here made so), the stopped swarms are stepped on in one batch (one
    compile, not one per size), and every swarm searches as on a CPU, bit for bit."""
    refs = [_reference(scene, scene_config, engine, noise_N=0.02, noise_mm=0.01, seed=s) for s in range(4)]
    config = IdentifyConfig(pso=pso.PSOConfig(n_particles=8, max_iterations=12, stall_iterations=2), seed=4)
    run = lambda: identification.identify(refs, scene, scene_config, config, engine=reduced, progress=False)
    cpu, steps, step = run(), [], identification._traceable_step
    monkeypatch.setattr(identification, "_traceable_step", lambda *a, **k: steps.append(a[2].x.shape) or step(*a, **k))
    monkeypatch.setattr(sharding, "cpus", lambda devices: False)
    accelerator = run()
    assert steps == [(4, 8, 2)] and len(set(cpu.iterations.tolist())) > 1
    for name in ("estimates", "fitness", "iterations", "stop_reason"):
        np.testing.assert_array_equal(getattr(accelerator, name), getattr(cpu, name))


def test_fits_and_intervals_of_several_recordings_in_one_batch_are_those_of_each_alone(
        scene, scene_config, engine, reduced, monkeypatch):
    """An accelerator's fits and intervals (every recording one batch, the shorter padded) are a CPU's (one
    recording at a time, a row's own program) up to float32 round-off: a batch's program rounds otherwise
    than a row's, by up to 1e-4 N or mm on a fitted sample here and 1e-4 relative on the intervals."""
    refs = [_reference(scene, scene_config, engine, 0.02, 0.01, seed=1),
            _reference(scene, scene_config, engine, 0.02, 0.01, seed=2, protocol=dataclasses.replace(SHORT, dwell_s=0.2))]
    config = IdentifyConfig(pso=pso.PSOConfig(n_particles=8, max_iterations=4), seed=4)
    run = lambda: identification.identify(refs, scene, scene_config, config, engine=reduced, progress=False)
    assert diagnostics.rows_per_call(reduced, len(refs)) == 1
    alone = run()
    monkeypatch.setattr(diagnostics, "rows_per_call", lambda engine, n: n)
    batched = run()
    np.testing.assert_array_equal(batched.estimates, alone.estimates)
    for a, b in zip(alone.fits, batched.fits):
        assert a.keys() == b.keys() and len(a["force_fit_N"]) == len(b["force_fit_N"])
        for key in a:
            fitted = key.endswith(("_fit_N", "_fit_mm"))
            np.testing.assert_allclose(b[key], a[key], rtol=0 if fitted else 1e-4, atol=2e-4 if fitted else 0,
                                       err_msg=key)
    for r, (a, b) in enumerate(zip(alone.uncertainty, batched.uncertainty)):
        for key in ("std", "ci95", "correlation"):
            np.testing.assert_allclose(b[key], a[key], rtol=1e-4, err_msg=key)
        minimum = alone.row_best(r) + a["to_minimum"]  # the least-squares minimum both point to
        np.testing.assert_allclose(alone.row_best(r) + b["to_minimum"], minimum, rtol=1e-4)


def test_rows_per_call_one_on_a_cpu_all_on_an_accelerator():
    from types import SimpleNamespace

    on = lambda platform: SimpleNamespace(mesh=SimpleNamespace(devices=np.array([SimpleNamespace(platform=platform)])))
    assert diagnostics.rows_per_call(on("cpu"), 80) == 1
    assert diagnostics.rows_per_call(on("gpu"), 80) == 80


def test_noisy_twin_recovers_the_truth_within_5_percent(scene, scene_config, engine, reduced):
    """The MJX twin's noisy recordings, searched on the reduced engine (MJX's step, exact; the noise-free test
    searches on MJX itself)."""
    ref = _reference(scene, scene_config, engine, noise_N=0.02, noise_mm=0.01, seed=1)
    result = identification.identify(ref, scene, scene_config, CONFIG, engine=reduced, progress=False)
    k_err, c_err = _errors(result)
    assert k_err < 0.05 and c_err < 0.05
    again = identification.identify(_reference(scene, scene_config, engine, noise_N=0.02, noise_mm=0.01, seed=2),
                                    scene, scene_config, CONFIG, engine=reduced, progress=False)
    assert again.compile_s == 0.0  # another recording of the same shape reuses the compiled step


def test_identify_recording_compiles_the_swarm_while_the_reference_is_recorded(scene, scene_config, engine, reduced):
    config = dataclasses.replace(CONFIG, repeats=3)  # shapes of its own, so a compile of its own
    steps = drive.steps(SHORT, scene.gap_mm, scene.dt)
    result = identification.identify_recording(lambda: _reference(scene, scene_config, engine), steps, scene,
                                               scene_config, config, engine=reduced, progress=False)
    assert result.compile_ahead_s > 0 and result.compile_s == 0.0
    alone = identification.identify(result.references[0], scene, scene_config, config, engine=reduced, progress=False)
    np.testing.assert_array_equal(result.estimates, alone.estimates)
    assert identification.compile_ahead(scene, scene_config, config, reduced, steps) == 0.0  # already compiled


@pytest.mark.slow
def test_force_only_reference_falls_back_and_says_so(scene, scene_config, engine):
    ref = _reference(scene, scene_config, engine)
    force_only = Reference(ref.t_s, ref.x_mm, ref.force_N, theta_deg=ref.theta_deg)
    config = dataclasses.replace(CONFIG, pso=dataclasses.replace(CONFIG.pso, max_iterations=2))
    with pytest.warns(UserWarning, match="poorly determined"):
        result = identification.identify(force_only, scene, scene_config, config, engine=engine, progress=False)
    assert result.force_only and "poorly determined" in result.warnings[0]


def test_reference_beyond_the_limit_switch_is_rejected(scene, scene_config, engine):
    ref = _reference(scene, scene_config, engine)
    far = Reference(ref.t_s, ref.x_mm + 500.0, ref.force_N, ref.deformation_mm)
    with pytest.raises(InputError, match="limit switch"):
        identification.identify(far, scene, scene_config, CONFIG, engine=engine, progress=False)


@pytest.mark.parametrize("bounds, message", [
    (dict(k_N_per_mm=(3.0, 2.0)), "0 < low < high"),
    (dict(c_Ns_per_mm=(-1.0, 2.0)), "0 < low < high"),
    (dict(k_N_per_mm=(1.0,)), "pair"),
])
def test_bad_bounds(bounds, message):
    with pytest.raises(InputError, match=message):
        Bounds(**bounds)


@pytest.mark.parametrize("value", [0.0, -1.0, True, "short", float("inf")])
def test_a_bad_presliding_travel_is_refused(value):
    with pytest.raises(InputError, match="force_only_presliding_mm must be a positive number of mm"):
        IdentifyConfig.recording(force_only_presliding_mm=value)


def test_presliding_travel_is_for_recordings():
    assert IdentifyConfig().force_only_presliding_mm is None
    with pytest.raises(InputError, match="force_only_presliding_mm is the friction.s on recordings"):
        IdentifyConfig(force_only_presliding_mm=0.1)


def test_recordings_of_the_force_alone_default_to_iae_and_a_bad_kind_is_refused():
    assert IdentifyConfig.recording().force_only_objective == "iae" and IdentifyConfig().force_only_objective is None
    with pytest.raises(InputError, match="force_only_objective must be one of itae, iae, ise"):
        IdentifyConfig(force_only_objective="l2")


def _fake(names, values=(), uncertainty=None, rms=1.0):
    """A one-reference result with what the identifiability and misfit notes read."""
    from types import SimpleNamespace

    pset = SimpleNamespace(free=tuple(names), lower=(0.0,) * len(names), upper=(10.0,) * len(names),
                           values=tuple((n, 1.0) for n in (*names, *values)))
    ref = Reference(np.arange(200) * 1e-3, np.linspace(0, 10, 200), np.sin(np.linspace(0, 3, 200)) * 5)
    assert parameters.OFFSETS  # offsets are judged against their box, magnitudes against their value
    return SimpleNamespace(parameters=pset, names=tuple(names), estimates=np.ones((1, len(names))),
                           fitness=np.zeros(1), row=np.zeros(1, int), uncertainty=[uncertainty],
                           references=[ref], fits=[{"force_rms_N": rms}], row_best=lambda row=0: np.ones(len(names)))


def test_a_misfit_names_only_remedies_not_yet_taken():
    taken = ("k_N_per_mm", "friction_scale", "contact_mm", "force_bias_N", "cutting_force_N")
    [note] = misfit_notes(_fake(taken))
    remedy = note.split("free more parameters (")[1]
    assert "puncture_force_N" in remedy and not any(n in remedy for n in taken[1:])
    [note] = misfit_notes(_fake(taken, values=("layer1_depth_mm", "layer1_force_N")))
    assert "layerI_depth_mm" in note
    [note] = misfit_notes(_fake((*taken, "puncture_force_N", "layer1_depth_mm"),
                                                values=("layer1_force_N",)))
    assert note.endswith("; check the model")


def test_a_parameter_of_an_ill_conditioned_combination_is_not_identifiable():
    names = ("k_N_per_mm", "c_Ns_per_mm", "force_bias_N")
    unc = {"std": np.full(3, 1e-4), "ci95": np.array([[0.9999, 1.0001]] * 3), "correlation": np.eye(3),
           "condition_number": 2.9e6, "weak": ["k_N_per_mm", "force_bias_N"], "to_minimum": np.zeros(3)}
    table = identifiability(_fake(names, uncertainty=unc))
    assert table["c_Ns_per_mm"]["identifiable"] is True  # a narrow interval outside the weak combination
    for name, other in (("k_N_per_mm", "force_bias_N"), ("force_bias_N", "k_N_per_mm")):
        assert table[name]["identifiable"] is False and "condition number 2.9e+06" in table[name]["why"]
        assert other in table[name]["why"]
    u = uncertainty.Uncertainty(*[None] * 4, np.array([2.9e6]), *[None] * 3)
    assert "k_N_per_mm, force_bias_N" in uncertainty.warning(u, weak=unc["weak"])


def test_the_least_squares_finish_refines_the_best_swarm_and_the_fit_sits_there(scene, scene_config, engine, reduced):
    """refine: the best swarm's estimate refined by the pattern search on the least squares, which never rise and
    here fall (a few iterations of 30 particles stop far from the minimum), in at most the swarms' rollouts; the fit,
    intervals and summary at the refined estimate; the swarms' own estimates as they were; the recorded least squares
    those of the refined estimate."""
    from axial_jax.engines import rollout
    from axial_jax.optim import pattern
    from axial_jax.optim.polish import least_squares

    ref = _reference(scene, scene_config, engine)
    short = IdentifyConfig(pso=pso.PSOConfig(n_particles=30, max_iterations=4), repeats=2, seed=5)
    run = lambda config: identification.identify(ref, scene, scene_config, config, engine=reduced, progress=False)
    plain, refined = run(short), run(dataclasses.replace(short, refine=pattern.PatternConfig(rounds=12)))
    np.testing.assert_array_equal(refined.estimates, plain.estimates)
    assert plain.refine is None and plain.refined is None and "refine" not in plain.to_dict()
    np.testing.assert_array_equal(plain.row_best(0), plain.estimates[plain.best_swarm(0)])
    r = refined.refine
    rounds, budget = int(r["rounds"][0]), len(plain.history_fitness) * 30 * 2 // 17  # the swarms' rollouts ÷ 17
    assert r["swarm"] == [refined.best_swarm(0)] and 1 <= rounds <= min(budget, 12)
    assert refined.rollout_steps == plain.rollout_steps + rounds * 17 * len(ref.signals(scene.dt).t)
    assert r["after"][0] < 0.5 * r["before"][0]
    np.testing.assert_array_equal(refined.row_best(0), refined.refined[0])
    pset = refined.parameters
    base, objective = parameters.base_params(scene_config, scene.gap_mm), least_squares(Objective())
    box = pset.box(np.float32)
    fitness = rollout.CandidateFitness(reduced, objective, pset.free, pset.gap_mm)
    units = box.to_unit(np.stack([refined.estimates[refined.best_swarm(0)], refined.refined[0]]).astype(np.float32))
    before, after = np.asarray(fitness(units, reduced.inputs(ref.signals(scene.dt)), base, box))
    np.testing.assert_allclose([before, after], [r["before"][0], r["after"][0]], rtol=1e-5)
    assert refined.fits[0]["force_rms_N"] < plain.fits[0]["force_rms_N"]
    assert identifiability(refined)["k_N_per_mm"]["value"] == pytest.approx(float(refined.refined[0][0]))
    saved = refined.to_dict()["refine"]
    assert saved["estimates"][0]["k_N_per_mm"] == pytest.approx(float(refined.refined[0][0]))


def test_the_finish_and_the_intervals_step_one_timestep_a_loop_iteration(scene, scene_config, engine, monkeypatch):
    """An engine's unrolled scan (an accelerator's default) serves its swarms; the programs that run a few times,
    the least-squares finish and the fits and intervals, run a clone of it that is not unrolled, whose compile is
    short (a layered tissue's took more than a minute unrolled on an H200)."""
    from axial_jax.engines.reduced import ReducedEngine
    from axial_jax.optim import pattern

    traced = []
    rollout = ReducedEngine._rollout
    monkeypatch.setattr(ReducedEngine, "_rollout", lambda self, p, xs, objective, record, cst: (
        traced.append((self.unroll, record, objective.kind == "ise")), rollout(self, p, xs, objective, record, cst))[1])
    unrolled = ReducedEngine(scene, scene_config.drive, unroll=2)
    config = IdentifyConfig(pso=pso.PSOConfig(n_particles=30, max_iterations=3), repeats=1, seed=5,
                            refine=pattern.PatternConfig(rounds=2))
    result = identification.identify(_reference(scene, scene_config, engine), scene, scene_config, config,
                                     engine=unrolled, progress=False)
    assert result.refine["rounds"][0] >= 1 and result.fits and result.uncertainty
    assert (2, False, False) in traced  # the swarms'
    assert {u for u, record, squared in traced if record or squared} == {1}  # the finish's and the fits'
    clone = identification._step_by_step(unrolled)
    assert clone.unroll == 1 and unrolled.unroll == 2 and identification._step_by_step(unrolled) is clone
    assert identification._step_by_step(engine) is engine


def test_a_bad_refine_is_refused():
    with pytest.raises(InputError, match="refine must be a PatternConfig"):
        IdentifyConfig(refine=40)
    assert IdentifyConfig().refine is None and IdentifyConfig.recording().refine is not None
