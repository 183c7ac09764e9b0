"""The Kelvin element as the scene integrates it, against the analytic creep solution."""

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from axial_jax.model import friction, tissue


def test_mjx_tissue_joint_follows_analytic_creep(scene, scene_config):
    """A force step on the tissue block: deformation = F/k·(1 − exp(−k t/c))."""
    force, seconds = 2.0, 1.5
    mx = mjx.put_model(scene.model)
    d = mjx.make_data(mx)
    d = d.replace(xfrc_applied=d.xfrc_applied.at[scene.body["tissue"], 0].set(force))
    steps = int(seconds / scene.dt)

    def step(d, _):
        d = mjx.step(mx, d)
        return d, d.qpos[scene.qpos["tissue"]]

    _, eps = jax.lax.scan(step, d, None, length=steps)
    t = np.arange(1, steps + 1) * scene.dt
    k = scene_config.tissue.k_N_per_mm * 1e3
    c = scene_config.tissue.c_Ns_per_mm * 1e3
    expected = tissue.creep(t, force, k, c)
    assert np.max(np.abs(np.asarray(eps) - expected)) < 2e-3 * force / k
    assert abs(float(eps[-1]) - force / k * (1 - np.exp(-k * seconds / c))) < 1e-3 * force / k


def test_creep_limits():
    assert float(tissue.creep(0.0, 1.0, 2.0, 0.5)) == 0.0
    assert np.isclose(float(tissue.creep(100.0, 1.0, 2.0, 0.5)), tissue.equilibrium_deformation(1.0, 2.0))
    assert np.isclose(tissue.Tissue().time_constant_s, 0.754 / 2.165)


def _held(vel, steps=30000, dt=1e-3):
    """LuGre force per length after sliding at a constant velocity for a while."""
    fc, fs, vs, s0, s1, s2 = friction.Friction().si()

    def body(_, zz):
        return friction.bristle_step(zz[0], vel, dt, fc, fs, vs, s0)

    z, zdot = jax.lax.fori_loop(0, steps, body, (jnp.zeros(2), jnp.zeros(2)))
    return float(friction.force_per_length(z, zdot, vel, s0, s1, s2)[0])


def test_lugre_bristles_reach_the_stribeck_steady_state():
    """Held at a constant sliding velocity, the LuGre force tends to g(v) + σ2·v."""
    fc, fs, vs, s0, s1, s2 = friction.Friction().si()
    for v in (0.002, 0.0123, 0.03):
        expected = float(friction.steady_state(v, fc, fs, vs, s2))
        assert np.isclose(_held(jnp.array([v, 0.0])), expected, rtol=1e-4)


def test_lugre_low_speed_limit_is_the_stiction_level_and_rotation_cuts_axial_force():
    fc, fs, vs, s0, s1, s2 = friction.Friction().si()
    assert np.isclose(float(friction.steady_state(1e-7, fc, fs, vs, s2)), fs, rtol=1e-4)
    assert _held(jnp.array([0.0123, 0.009])) < _held(jnp.array([0.0123, 0.0]))


def test_coulomb_level_formula():
    assert np.isclose(friction.coulomb_level(0.2, 10.0, 1.27), 0.2 * 10e-3 * np.pi * 1.27)
