"""Velocity study: friction limits and calibration, padded sweeps on the twin, fit, measured-data path, CLI."""

from dataclasses import fields, replace

import jax.numpy as jnp
import numpy as np
import pytest

from axial_jax.cli import main as cli
from axial_jax.errors import InputError
from axial_jax.model import friction, interaction, parameters
from axial_jax.optim import cspso, polyfit
from axial_jax.velocity import study as velocity

FAST = cspso.CSPSOConfig(n_particles=20, max_iterations=40)


def test_lugre_steady_state_is_stribeck_plus_viscous(scene_config):
    """Integrating the bristle ODE at constant speed settles at g(v) + σ2·v."""
    fc, fs, vs, s0, s1, s2 = scene_config.friction.si()
    for v in (0.002, 0.0123, 0.03):
        z = jnp.zeros(2)
        vel = jnp.array([v, 0.0])
        for _ in range(200):
            z, zdot = friction.bristle_step(z, vel, 0.1, fc, fs, vs, s0)
        f = friction.force_per_length(z, zdot, vel, s0, s1, s2)[0]
        expected = friction.stribeck(v, fc, fs, vs) + s2 * v
        np.testing.assert_allclose(float(f), expected, rtol=1e-5)
        np.testing.assert_allclose(float(friction.steady_state(v, fc, fs, vs, s2)), expected, rtol=1e-6)


def test_coulomb_limit_at_low_speed(scene_config):
    """At low speed the LuGre level is the stiction level μ·p_n·π·D; the coulomb model is flat at Fc."""
    fric = scene_config.friction
    fc, fs, vs, _, _, s2 = fric.si()
    low = float(friction.steady_state(1e-6, fc, fs, vs, s2))  # 0.001 mm/s
    np.testing.assert_allclose(low, fs, rtol=1e-4)
    # the stiction level's derivation (friction.py): μ = 0.34 on p_n = 170 kPa around an 18G needle
    np.testing.assert_allclose(friction.coulomb_level(0.34, 170.0, 1.27), fric.static_N_per_mm, rtol=0.01)
    c = replace(fric, model="coulomb").si()
    for v in (1e-6, 0.0123, 0.03):
        np.testing.assert_allclose(float(friction.steady_state(v, c[0], c[1], c[2], c[5])), fc, rtol=1e-6)


def test_steady_state_dips_near_the_paper_optimum(scene_config):
    """g(v) + σ2·v falls then rises; its minimum (10.6 mm/s) lies below the deviation's optimum,
    which the tissue's lag behind the growing friction moves up (friction.Friction's derivation)."""
    fc, fs, vs, _, _, s2 = scene_config.friction.si()
    v = np.linspace(0.5, 30, 2951) * 1e-3
    h = np.asarray(friction.steady_state(v, fc, fs, vs, s2))
    assert 10.0 < v[np.argmin(h)] * 1e3 < 12.3
    assert h[0] > h.min() and h[-1] > h.min()


def test_scene_friction_equals_the_dataclass_defaults(scene_config):
    scene, default = scene_config.friction, friction.Friction()
    for f in fields(default):
        value = getattr(default, f.name)
        exact = f.name == "model" or value is None
        assert getattr(scene, f.name) == (value if exact else pytest.approx(value, rel=1e-9)), f.name


def test_bristle_terms_are_stable_at_80_mm_in_the_softest_tissue(scene_config):
    """Explicit bristle stiffness and damping at dt = 1 ms against c = 0.1 N·s/mm (the search box's low end)."""
    fric, length_mm, c = scene_config.friction, 80.0, 0.1
    assert length_mm * fric.bristle_stiffness_N_per_mm2 * 1e-3 / c < 0.1
    assert length_mm * fric.bristle_damping_Ns_per_mm2 / c < 0.1


@pytest.mark.parametrize("scale", [0.2, 1.0, 5.0])
def test_a_presliding_travel_holds_at_any_friction_level(scene, scene_config, scale):
    """With ``presliding_mm`` the bristles take the friction over that travel however the level is scaled, by
    :func:`parameters.with_values` or by :func:`parameters.apply` (the swarm's path): sliding slowly from rest,
    ``σ0·z = g·(1 − e^(−x·σ0/g))`` reaches 1 − 1/e of the level at x = the travel."""
    travel_mm, speed = 0.1, 0.5e-3  # m/s, far below vs: g = Fs
    config = replace(scene_config, friction=replace(scene_config.friction, presliding_mm=travel_mm))
    set_by_value = parameters.with_values(config, {"friction_scale": scale})
    by_value = interaction.make_params(set_by_value.tissue, set_by_value.friction)
    by_swarm = parameters.apply(("friction_scale",), scene.gap_mm, interaction.make_params(config.tissue,
                                config.friction), jnp.asarray([[scale]], jnp.float32))
    for p in (by_value, by_swarm):
        fc, fs, vs = (float(np.ravel(v)[0]) for v in (p.fc, p.fs, p.vs))
        sigma0 = float(np.ravel(friction.bristle_stiffness(p.sigma0, p.fs, p.presliding, np))[0])
        assert fs == pytest.approx(scale * 230.0, rel=1e-5) and sigma0 == pytest.approx(fs / 1e-4, rel=1e-5)
        z = np.zeros(2)
        for _ in range(200):
            z, _ = friction.bristle_step(z, np.array([speed, 0.0]), travel_mm * 1e-3 / speed / 200, fc, fs, vs,
                                         sigma0, np)
        assert sigma0 * z[0] / fs == pytest.approx(1 - np.exp(-1), rel=0.01)


def test_a_presliding_travel_is_validated():
    with pytest.raises(InputError, match="presliding_mm must be a positive finite number"):
        friction.Friction(presliding_mm=0.0)


def test_padded_sweep_is_the_unpadded_rollout_and_dips(engine, scene, scene_config):
    """One padded batch at 50 mm: each run read at its own end equals its own rollout; 12.4 mm/s beats 10 and 15."""
    still = velocity.Variability(0.0, 0.0, 0.0, 0.0, 0.0)
    rng = np.random.default_rng(0)
    d = velocity.sweep(engine, scene, scene_config, [10.0, 12.4, 15.0], depth_mm=50.0, variability=still,
                       rng=rng)
    assert d[1] < d[0] and d[1] < d[2]
    assert 1.5 < d[1] < 2.0  # the deviation magnitude at 50 mm direct stays in the positioning range
    signals, ends = velocity.commands(scene, [15.0], 50.0, 1.5)
    alone = engine.traces(velocity.trial_params(scene_config, still, rng, 1)[0], signals)
    np.testing.assert_allclose(d[2], alone.target_mm[0, ends[0]], atol=1e-5)
    assert ends[0] + 1 == signals.x.shape[1]


def test_seeded_trials_reproduce(scene_config):
    var = velocity.Variability()
    a = velocity.trial_params(scene_config, var, np.random.default_rng([0, 1]), 5)
    b = velocity.trial_params(scene_config, var, np.random.default_rng([0, 1]), 5)
    c = velocity.trial_params(scene_config, var, np.random.default_rng([0, 2]), 5)
    np.testing.assert_array_equal(np.asarray(a[0].k), np.asarray(b[0].k))
    np.testing.assert_array_equal(a[1], b[1])
    assert len(set(np.asarray(a[0].k).tolist())) == 5 and not np.array_equal(a[1], c[1])


def test_commands_hold_at_depth(scene):
    signals, ends = velocity.commands(scene, [30.0, 10.0], 20.0, 0.1, n_steps=6000, travel_scale=[1.0, 1.001])
    assert signals.x.shape == (2, 6000) and signals.t.shape == (6000,)
    travel = (scene.gap_mm + 20.0) * 1e-3
    np.testing.assert_allclose(signals.x[0, ends[0]:], travel)
    np.testing.assert_allclose(signals.x[1, ends[1]:], travel * 1.001)
    assert ends[0] < ends[1] < 6000


def test_polynomial_fit_recovers_a_cubic_and_its_r2():
    v = np.repeat(np.linspace(10, 15, 11), 3)
    coef = [0.002, -0.07, 0.8, -1.0]
    f = polyfit.fit(v, np.polyval(coef, v), 3)
    np.testing.assert_allclose(f.coefficients, coef, rtol=1e-6, atol=1e-9)
    assert f.r2 == pytest.approx(1.0) and f.domain == (10.0, 15.0)
    np.testing.assert_allclose(f(12.0), np.polyval(coef, 12.0))
    np.testing.assert_allclose(np.asarray(f.curve()(jnp.array([[12.0]]))), np.polyval(coef, 12.0), rtol=1e-5)
    noisy = polyfit.fit(v, np.polyval(coef, v) + np.tile([0.05, -0.05, 0.0], 11), 3)
    assert noisy.r2 == pytest.approx(1.0)  # the noise averages out within each group
    ux, mean, count = polyfit.group_means([1.0, 2.0, 1.0, 2.0], [1.0, 5.0, 3.0, np.nan])
    np.testing.assert_array_equal(ux, [1.0, 2.0])
    np.testing.assert_array_equal(mean, [2.0, 5.0])
    np.testing.assert_array_equal(count, [2, 1])


def write(path, text):
    path.write_text(text)
    return path


def synthetic(tmp_path, minimum=12.4, rows=None):
    """A measured CSV whose curve has its minimum at ``minimum`` mm/s (repeated velocities, noise)."""
    rng = np.random.default_rng(5)
    v = np.repeat(np.round(np.linspace(10, 15, 51), 1), 5)
    d = 1.6 + 0.01 * (v - minimum) ** 2 + 0.0008 * (v - minimum) ** 3 + rng.normal(0, 0.002, len(v))
    body = "".join(f"{a:.1f},{b:.6f}\n" for a, b in zip(v, d))
    return write(tmp_path / "measured.csv", "velocity_mm_s,deviation_mm\n" + (rows or body))


def test_measured_data_path_finds_the_known_minimum(tmp_path):
    v, d = velocity.read_csv(synthetic(tmp_path))
    assert len(v) == 255
    sweep, fit, best = velocity.analyse(v, d, 3, FAST, seed=0, searches=4)
    assert len(sweep.velocity_mm_s) == 51 and sweep.runs_mm.shape == (51, 5)
    assert fit.r2 > 0.99
    assert best.velocity_mm_s == pytest.approx(12.4, abs=0.05)
    assert best.velocity_mm_s == pytest.approx(best.grid_velocity_mm_s, abs=5e-3)
    assert best.deviation_mm == pytest.approx(1.6, abs=0.003)


BAD = {
    "missing_column": "velocity_mm_s,deviation\n10,1\n",
    "not_numeric": "velocity_mm_s,deviation_mm\n10,abc\n",
    "nan": "velocity_mm_s,deviation_mm\n10,nan\n",
    "zero_velocity": "velocity_mm_s,deviation_mm\n0,1.0\n",
    "negative_velocity": "velocity_mm_s,deviation_mm\n-5,1.0\n",
    "ragged": "velocity_mm_s,deviation_mm\n10,1.0,3\n",
    "header_only": "velocity_mm_s,deviation_mm\n",
    "empty": "",
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_csv_is_rejected(tmp_path, name):
    with pytest.raises(InputError):
        velocity.read_csv(write(tmp_path / f"{name}.csv", BAD[name]))


def test_too_few_velocities_for_the_degree(tmp_path):
    v, d = velocity.read_csv(write(tmp_path / "few.csv", "velocity_mm_s,deviation_mm\n10,1\n11,0.9\n12,1\n12,1.1\n"))
    with pytest.raises(InputError, match="distinct"):
        velocity.analyse(v, d, 3, FAST)


def test_cli_measured_data_writes_the_result(tmp_path):
    import json

    out = tmp_path / "out"
    assert cli.main(["velocity", "--data", str(synthetic(tmp_path)), "--searches", "2", "--out", str(out)]) == 0
    r = json.loads((out / "result.json").read_text())
    assert r["coarse"] is None and r["surface"] is None
    assert r["fit"]["degree"] == 3 and len(r["fit"]["coefficients"]) == 4 and r["fit"]["r2"] > 0.99
    assert r["optimal_velocity_mm_s"] == pytest.approx(12.4, abs=0.05)
    assert len(r["fine"]["velocity_mm_s"]) == 51 and (out / "velocity_fine.png").is_file()


@pytest.mark.parametrize("argv", [
    ["--data", "missing.csv"], ["--depth", "-1"], ["--degree", "0"], ["--seed", "-3"], ["--groups", "3"],
    ["--data", "BAD"],
])
def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, argv):
    argv = [str(write(tmp_path / "bad.csv", BAD["nan"])) if a == "BAD" else a for a in argv]
    out = tmp_path / "out"
    assert cli.main(["velocity", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("axial-jax: error:") and len(err.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize("kwargs", [
    {"depth_mm": 0.0}, {"degree": 0}, {"groups": 4}, {"runs": 0}, {"fine_range_mm_s": (15.0, 10.0)},
    {"coarse_mm_s": (2.0, -5.0)}, {"searches": 0}, {"seed": -1}, {"dwell_s": float("nan")},
])
def test_bad_study_is_an_input_error(kwargs):
    with pytest.raises(InputError):
        velocity.Study(**kwargs)


def test_bad_variability_is_an_input_error():
    with pytest.raises(InputError):
        velocity.Variability(k_spread=-0.1)
    with pytest.raises(InputError):
        velocity.Variability(deviation_noise_mm=float("inf"))
