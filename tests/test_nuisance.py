"""Identification from recordings that differ from the scene: free nuisance parameters, force-only
recordings, layered tissue, the stall stop, and what a user sees (issue 11).

Each twin reference is made by the MJX twin with nuisance truths the scene does not hold; the
identification runs on the reduced engine (exact against MJX, tests/test_reduced.py), which makes
six-parameter swarms cheap enough for the CPU suite.
"""

import json
from dataclasses import replace

import numpy as np
import pytest

from axial_jax.cli import main as cli
from axial_jax.data.reference import Reference
from axial_jax.engines import twin
from axial_jax.errors import InputError
from axial_jax.identification import driver as identification
from axial_jax.identification.config import IdentifyConfig
from axial_jax.identification.diagnostics import identifiability
from axial_jax.identification.polish import polish_after_swarm
from axial_jax.model import parameters
from axial_jax.model.drive import Protocol
from axial_jax.model.tissue import Layer
from axial_jax.optim import polish, pso

pytestmark = pytest.mark.slow  # end to end: CI runs it; the README's quick command leaves it out

PUNCTURE = Protocol(depth_mm=20.0, velocity_mm_s=12.3, rotation=False, dwell_s=1.5)
NOISE = dict(force_noise_N=0.02, deformation_noise_mm=0.01)
SWARM = pso.PSOConfig(n_particles=40, max_iterations=120, stall_iterations=20)


def _reference(scene, config, engine, truth, seed=5, force_only=False):
    ref = twin.simulate(scene, parameters.with_values(config, truth), PUNCTURE, seed=seed, engine=engine, **NOISE)
    return Reference(ref.t_s, ref.x_mm, ref.force_N, theta_deg=ref.theta_deg) if force_only else ref


def _identify(scene, config, reduced, ref, fit, bounds=None, steps=20):
    """Swarm, then the gradient polish: the polished estimate of each free parameter."""
    settings = IdentifyConfig(pso=SWARM, fit=tuple(fit), bounds=bounds or {}, seed=1)
    swarm = identification.identify(ref, scene, config, settings, engine=reduced, progress=False)
    _, polished = polish_after_swarm(swarm, engine=reduced, reference=ref, scene_config=config,
                                                    objective=settings.objective,
                                                    polish_config=polish.PolishConfig(steps=steps))
    return dict(zip(swarm.names, polished.estimates[0])), swarm, polished


def _relative(estimate, truth, name):
    return abs(estimate[name] / truth[name] - 1)


@pytest.mark.parametrize("truth", [
    dict(k_N_per_mm=2.3, c_Ns_per_mm=0.65, friction_scale=1.35, contact_mm=21.8, force_bias_N=0.045,
         cutting_force_N=0.42),
    dict(k_N_per_mm=1.9, c_Ns_per_mm=0.95, friction_scale=0.72, contact_mm=18.2, force_bias_N=-0.05,
         cutting_force_N=0.16),
], ids=["high", "low"])
def test_six_parameters_recovered_jointly_with_a_deformation_channel(scene, scene_config, engine, reduced, truth):
    ref = _reference(scene, scene_config, engine, truth)
    est, swarm, polished = _identify(scene, scene_config, reduced, ref, truth)
    assert _relative(est, truth, "k_N_per_mm") < 0.03 and _relative(est, truth, "c_Ns_per_mm") < 0.10
    assert _relative(est, truth, "friction_scale") < 0.05 and _relative(est, truth, "cutting_force_N") < 0.05
    assert abs(est["contact_mm"] - truth["contact_mm"]) < 0.1 and abs(est["force_bias_N"] - truth["force_bias_N"]) < 0.01
    # against the scene's defaults the same recording biases c badly: the nuisances matter
    wrong = identification.identify(ref, scene, scene_config, IdentifyConfig(pso=SWARM, seed=1),
                              engine=reduced, progress=False)
    assert abs(wrong.c_mean / truth["c_Ns_per_mm"] - 1) > 0.10 or abs(wrong.k_mean / truth["k_N_per_mm"] - 1) > 0.03
    assert any("does not explain" in w for w in wrong.warnings)  # and it says so
    assert not any("does not explain" in w for w in polished.warnings + swarm.warnings)
    fit = polished.fits[0]
    assert fit["force_r2"] > 0.99 and fit["deformation_r2"] > 0.99


def test_force_only_determines_puncture_cutting_and_friction(scene, scene_config, engine, reduced):
    truth = dict(puncture_force_N=1.3, cutting_force_N=0.18, friction_scale=0.75, contact_mm=18.5, force_bias_N=-0.03)
    ref = _reference(scene, scene_config, engine, truth, force_only=True)
    est, swarm, _ = _identify(scene, scene_config, reduced, ref, truth)
    for name in ("puncture_force_N", "cutting_force_N", "friction_scale"):
        assert _relative(est, truth, name) < 0.05, name
    assert swarm.force_only


def test_force_only_says_per_parameter_what_it_cannot_determine(scene, scene_config, engine, reduced):
    """A constant-speed insertion with no stop (as published force-displacement curves are) fixes the
    friction from the force, but not the Kelvin k and c: they need the deformation channel."""
    fit = ("k_N_per_mm", "c_Ns_per_mm", "friction_scale")
    ref = twin.simulate(scene, scene_config, replace(PUNCTURE, dwell_s=0.0), seed=5, engine=engine, **NOISE)
    config = IdentifyConfig(pso=pso.PSOConfig(n_particles=30, max_iterations=80, stall_iterations=15),
                                     fit=fit, seed=2)
    with_def = identification.identify(ref, scene, scene_config, config, engine=reduced, progress=False)
    with pytest.warns(UserWarning, match="force alone"):
        alone = identification.identify(Reference(ref.t_s, ref.x_mm, ref.force_N), scene, scene_config, config,
                                  engine=reduced, progress=False)
    a, b = identifiability(with_def), identifiability(alone)
    assert all(a[n]["identifiable"] for n in fit)
    assert b["friction_scale"]["identifiable"]
    for name in ("k_N_per_mm", "c_Ns_per_mm"):
        assert b[name]["identifiable"] is False and "95 % interval" in b[name]["why"]
        assert b[name]["ci95"][1] - b[name]["ci95"][0] > 10 * (a[name]["ci95"][1] - a[name]["ci95"][0])
    assert sum("not determined" in w for w in alone.warnings) == 2


def test_two_layers_in_the_truth_leave_k_and_c_within_tolerance(scene, scene_config, engine, reduced):
    layered = replace(scene_config, tissue=replace(scene_config.tissue, tip_stiffness_N_per_mm=1.0,
                                                   layers=(Layer(7.0, 0.8), Layer(15.0, 1.5))))
    truth = dict(k_N_per_mm=2.0, c_Ns_per_mm=0.9, layer1_depth_mm=8.0, layer1_force_N=1.0, layer2_depth_mm=14.0,
                 layer2_force_N=1.3)
    ref = _reference(scene, layered, engine, truth)
    force = ref.force_N[(ref.x_mm > 33) & (ref.x_mm < 37)]
    assert force.max() - force.min() > 0.5  # the recording shows the second rupture
    est, _, _ = _identify(scene, layered, reduced, ref, truth,
                          bounds={"layer1_depth_mm": (5.0, 9.0), "layer2_depth_mm": (13.0, 17.0)})
    assert _relative(est, truth, "k_N_per_mm") < 0.03 and _relative(est, truth, "c_Ns_per_mm") < 0.10
    assert abs(est["layer2_depth_mm"] - 14.0) < 0.5 and _relative(est, truth, "layer2_force_N") < 0.1


def test_exponential_tip_law_stiffens_before_rupture(scene, scene_config, reduced, engine):
    def stiffening(tissue):
        """Late over early slope of force against needle x between contact and the capsule's rupture."""
        ref = twin.simulate(scene, replace(scene_config, tissue=tissue), PUNCTURE, engine=engine)
        rupture = int(np.argmax(ref.force_N >= 0.999 * tissue.puncture_force_N))
        x, f = ref.x_mm[:rupture - 5], ref.force_N[:rupture - 5]
        keep = x > scene.gap_mm + 0.02
        slope = np.gradient(f[keep], x[keep])
        return slope[-len(slope) // 4:].mean() / slope[: len(slope) // 4].mean()

    linear = scene_config.tissue
    exponential = replace(linear, tip_law="exponential", tip_stiffness_N_per_mm=0.3, tip_stiffening_per_mm=0.4)
    assert stiffening(exponential) > 1.5 and stiffening(linear) < 1.1  # convex, as real tissue is
    with pytest.raises(InputError, match="tip_law=exponential"):
        parameters.choose(scene_config, scene.gap_mm, ("tip_stiffening_per_mm",))
    pset = parameters.choose(replace(scene_config, tissue=exponential), scene.gap_mm,
                             ("tip_stiffness_N_per_mm", "tip_stiffening_per_mm"))
    assert pset.log == (True, True)


def test_stall_stops_a_noisy_run_well_before_the_cap_with_unchanged_accuracy(scene, scene_config, engine, reduced):
    ref = _reference(scene, scene_config, engine, dict(k_N_per_mm=2.165, c_Ns_per_mm=0.754), seed=1)
    runs = {}
    for stall in (15, None):
        config = IdentifyConfig(pso=pso.PSOConfig(n_particles=20, max_iterations=100, stall_iterations=stall),
                                         repeats=2, seed=3, diagnostics=False)
        runs[stall] = identification.identify(ref, scene, scene_config, config, engine=reduced, progress=False)
    stalled, capped = runs[15], runs[None]
    assert stalled.stop_reason == ["stall", "stall"] and capped.stop_reason == ["max_iterations"] * 2
    assert stalled.iterations.max() <= 50
    np.testing.assert_allclose(stalled.k_N_per_mm, capped.k_N_per_mm, rtol=1e-3)
    np.testing.assert_allclose(stalled.c_Ns_per_mm, capped.c_Ns_per_mm, rtol=1e-2)
    assert any("iteration cap" in w for w in capped.warnings)
    # the noise floor: the expected fitness at the truth from the recording's own noise
    assert 0.9 < stalled.fitness.min() / stalled.noise_floor[0] < 1.1


def test_parameter_names_boxes_and_values_are_checked(scene, scene_config):
    gap = scene.gap_mm
    for fit, bounds, message in [
        (("k_N_per_mm", "stiffness"), {}, "unknown parameter 'stiffness'"),
        (("k_N_per_mm",), {"c_Ns_per_mm": (0.2, 1.0)}, "not identified"),
        (("k_N_per_mm",), {"k_N_per_mm": (3.0, 2.0)}, "0 < low < high"),
        (("k_N_per_mm",), {"k_N_per_mm": (-1.0, 2.0)}, "0 < low < high"),
        (("k_N_per_mm",), {"k_N_per_mm": (2.5, 3.0), "held": ("k_N_per_mm",)}, "outside its box"),
        (("layer1_depth_mm",), {}, "layer 1"),
        (("k_N_per_mm", "k_N_per_mm"), {}, "twice"),
    ]:
        held = bounds.pop("held", ())
        with pytest.raises(InputError, match=message):
            parameters.choose(scene_config, gap, fit, bounds, held)
    pset = parameters.choose(scene_config, gap, ("contact_mm", "force_bias_N", "friction_scale"))
    assert pset.lower[0] == pytest.approx(gap - 10) and pset.log == (False, False, True)


def _headerless_metres(tmp_path, scene, scene_config, engine):
    """A rig-style file: no header, no time column, x in metres, compression read negative, 9 mm before contact."""
    truth = dict(contact_mm=9.0, force_bias_N=0.02)
    ref = twin.simulate(scene, parameters.with_values(scene_config, truth),
                        Protocol(depth_mm=12.0, velocity_mm_s=12.3, rotation=False, dwell_s=0.0), seed=2,
                        engine=engine, force_noise_N=0.01)
    moving = np.concatenate([[True], np.diff(ref.x_mm) > 1e-6])
    path = tmp_path / "rig.txt"
    np.savetxt(path, np.column_stack([ref.x_mm[moving] * 1e-3, -ref.force_N[moving]]), fmt="%.9g")
    return path


def test_real_format_end_to_end(tmp_path, scene, scene_config, engine):
    path = _headerless_metres(tmp_path, scene, scene_config, engine)
    out = tmp_path / "run"
    code = cli.main(["identify", "--reference", str(path), "--no-header", "--columns", "x_mm=0,force_N=1",
                     "--delimiter", "whitespace", "--x-unit", "m", "--force-sign", "-1", "--velocity", "12.3",
                     "--fit", "contact_mm,force_bias_N,cutting_force_N,friction_scale", "--engine", "reduced",
                     "--bounds", "contact_mm=4:14", "--particles", "30", "--iterations", "80", "--quiet",
                     "--out", str(out)])
    assert code == 0
    result = json.loads((out / "result.json").read_text())
    p = result["parameters"]
    assert abs(p["contact_mm"]["value"] - 9.0) < 0.2 and abs(p["force_bias_N"]["value"] - 0.02) < 0.01
    for name in ("contact_mm", "force_bias_N", "cutting_force_N", "friction_scale", "k_N_per_mm"):
        assert {"value", "std", "ci95", "free", "identifiable"} <= set(p[name])
    assert p["k_N_per_mm"]["free"] is False and p["contact_mm"]["free"] is True
    assert result["fit"]["force_r2"] > 0.95 and result["fit"]["force_rms_N"] < 0.05
    assert all(r["stop_reason"] in ("fit_target", "stall", "max_iterations") for r in result["repeats"])
    header = (out / "fit.csv").read_text().splitlines()[0]
    assert header == "t_s,x_mm,force_N,force_fit_N"
    assert (out / "fit.png").stat().st_size > 1000


@pytest.mark.parametrize("argv, message", [
    (["--fit", "k_N_per_mm,nonsense"], "unknown parameter 'nonsense'"),
    (["--set", "bogus=1"], "unknown parameter 'bogus'"),
    (["--bounds", "k_N_per_mm=3:2"], "0 < low < high"),
    (["--bounds", "k_N_per_mm=0:2"], "0 < low < high"),
    (["--set", "k_N_per_mm=2.0", "--bounds", "k_N_per_mm=2.5:3"], "both held (--set or [set]) and fitted"),
    (["--bounds", "k_N_per_mm"], "NAME=VALUE"),
    (["--fit", "k_N_per_mm", "--set", "c_Ns_per_mm=abc"], "not a number"),
    (["--fit", "contact_mm", "--bounds", "contact_mm=50:60"], "outside"),
    (["--columns", "force_N=fz"], "fz"),
    (["--depth", "30"], "--depth"),
])
def test_bad_identification_input_is_one_line_and_writes_nothing(tmp_path, capsys, argv, message):
    ref = tmp_path / "ref.csv"
    assert cli.main(["simulate", "--depth", "5", "--out", str(ref)]) == 0
    capsys.readouterr()
    out = tmp_path / "out"
    assert cli.main(["identify", "--reference", str(ref), *argv, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("axial-jax: error:") and message in err, err
    assert not out.exists()


def test_a_detected_contact_moves_only_a_free_contact(scene, scene_config):
    """The README's results/ref miss (c 0.9036 [0.9007, 0.9062], truth 0.9): its recording's force rose at a
    detected 19.975 mm, and the detection overwrote the held contact (the twin's truth, the scene's 20 mm),
    biasing the least-squares minimum itself by 2.8 σ. A held contact keeps the scene's; a free one starts at
    the detected onset with a box around it."""
    from axial_jax.identification import detected

    x = np.linspace(10.0, 40.0, 3001)
    rng = np.random.default_rng(0)
    force = np.where(x > 19.6, 2.0 * (x - 19.6), 0.0) + rng.normal(0.0, 0.01, x.size)
    ref = Reference(x / 12.3, x, force)
    gap = scene.contact_mm(scene_config.rig)
    held = detected.from_recording(ref, scene_config, ("k_N_per_mm", "c_Ns_per_mm"), {})
    assert abs(held.contact_mm - 19.6) < 0.1  # detected, and reported
    assert scene.contact_mm(held.config.rig) == gap and "contact_mm" not in held.bounds
    free = detected.from_recording(ref, scene_config, ("k_N_per_mm", "contact_mm"), {})
    assert scene.contact_mm(free.config.rig) == pytest.approx(held.contact_mm)
    lo, hi = free.bounds["contact_mm"]
    assert lo < held.contact_mm < hi


def test_the_frictions_velocity_dependence_is_named_parameters_that_several_speeds_recover(scene, scene_config,
                                                                                          engine, reduced):
    """Stiction ratio and viscous friction: values, boxes, the same levels from ``apply`` as from the configuration,
    refused under Coulomb friction; from twin recordings at 5 and 15 mm/s, fitted jointly, both recovered."""
    gap = scene.gap_mm
    fit = ("friction_scale", "friction_static_ratio", "friction_viscous_Ns_per_mm2")
    pset = parameters.choose(scene_config, gap, fit)
    f = scene_config.friction
    assert pset.nominal() == pytest.approx([1.0, f.static_N_per_mm / f.coulomb_N_per_mm, f.viscous_Ns_per_mm2])
    assert (pset.lower, pset.upper, pset.log) == ((0.1, 1.0, 1e-5), (10.0, 20.0, 0.1), (True, False, True))
    theta = np.array([0.5, 2.0, 0.002])
    applied = pset.apply(parameters.base_params(scene_config, gap), theta[None])
    configured = parameters.base_params(parameters.config_at(scene_config, pset, theta), gap)
    for name in ("fc", "fs", "sigma2"):
        assert float(getattr(applied, name)[0]) == pytest.approx(float(getattr(configured, name)), rel=1e-6), name
    coulomb = replace(scene_config, friction=replace(f, model="coulomb"))
    with pytest.raises(InputError, match="friction_static_ratio is LuGre friction's"):
        parameters.choose(coulomb, gap, ("friction_static_ratio",))
    truth = dict(friction_static_ratio=3.0, friction_viscous_Ns_per_mm2=0.002)
    refs = [twin.simulate(scene, parameters.with_values(scene_config, truth), replace(PUNCTURE, velocity_mm_s=v),
                          seed=3, engine=engine, force_noise_N=0.005) for v in (5.0, 15.0)]
    settings = IdentifyConfig(pso=pso.PSOConfig(n_particles=16, max_iterations=40, stall_iterations=15),
                              fit=tuple(truth), seed=1, joint=True)
    result = identification.identify(refs, scene, scene_config, settings, engine=reduced, progress=False)
    est = dict(zip(result.names, result.estimates[0]))
    assert _relative(est, truth, "friction_static_ratio") < 0.05
    assert _relative(est, truth, "friction_viscous_Ns_per_mm2") < 0.1
