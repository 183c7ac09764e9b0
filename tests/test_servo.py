"""The servo engine against MJX on servo rollouts: traces without and with the compensation loop, in
float32 and float64, and the scenes it refuses."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SHORT, edited_scene

from axial_jax.control import compensation
from axial_jax.data.signals import signals_from_command
from axial_jax.engines.rollout import MjxEngine
from axial_jax.engines.servo import ServoEngine
from axial_jax.errors import InputError
from axial_jax.model import drive, interaction

K = (1612.0, 3164.0, 1612.0, 3164.0, 2165.0)  # N/m: the identification box's corners and the scene's k
C = (100.0, 100.0, 2000.0, 2000.0, 754.0)  # N·s/m
LOOP = drive.Protocol(depth_mm=30.0, velocity_mm_s=12.3, rotation=True, dwell_s=2.0)
CHANNELS = ("x_mm", "force_N", "deformation_mm", "target_mm", "theta_deg", "inserted_mm")


@pytest.fixture(scope="module")
def servo(scene, scene_config):
    return ServoEngine(scene, scene_config.drive)


def batch(scene_config, dtype=jnp.float32):
    """Params at the (k, c) corners, each with its own friction and lead error, and their controller states
    (one of them direct)."""
    base = interaction.make_params(scene_config.tissue, scene_config.friction, dtype=dtype)
    scale = jnp.asarray(np.linspace(0.3, 2.5, len(K)), dtype)
    params = interaction.broadcast(base, len(K))._replace(
        k=jnp.array(K, dtype), c=jnp.array(C, dtype), fc=base.fc * scale, fs=base.fs * scale,
        lead_error=jnp.asarray(np.linspace(-2e-3, 2e-3, len(K)), dtype))
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(0), len(K)))
    states = compensation.initial_states(keys, [True, True, True, False, True], dtype=dtype)
    return params, states


def test_servo_traces_match_mjx(engine, servo, scene, scene_config):
    params, _ = batch(scene_config)
    signals = signals_from_command(drive.command(SHORT, scene.gap_mm, scene.dt))
    want, got = engine.traces(params, signals), servo.traces(params, signals)
    np.testing.assert_array_equal(got.ruptured, want.ruptured)
    # float32 (the stiction's stick-slip turns rounding into a transient force spike); measured max
    # 6.1e-5 mm, 3.6e-3 N, 1.9e-6 mm, 1.6e-5 mm, 7.6e-6 deg, 6.2e-5 mm
    atol = {"x_mm": 2e-4, "force_N": 1e-2, "deformation_mm": 5e-6, "target_mm": 5e-5, "theta_deg": 2e-5,
            "inserted_mm": 2e-4}
    for channel in CHANNELS:
        np.testing.assert_allclose(getattr(got, channel), getattr(want, channel), rtol=0, atol=atol[channel],
                                   err_msg=channel)


@pytest.mark.slow
def test_float64_compensated_punctures_agree_with_mjx_to_round_off(scene, scene_config):
    """The controller's thresholds turn float32 rounding into a step earlier or later (MJX's own float32
    and float64 runs differ as much); in float64 both engines are the same loop to round-off."""
    controller = compensation.Compensation(2.165, 0.754, force_noise_N=0.02)
    signals = signals_from_command(drive.command(LOOP, scene.gap_mm, scene.dt))
    with jax.enable_x64():
        mjx64, servo64 = MjxEngine(scene, scene_config.drive), ServoEngine(scene, scene_config.drive)
        params, states = batch(scene_config, jnp.float64)
        want = mjx64.traces(params, signals, controller=controller, controller_state=states)
        got = servo64.traces(params, signals, controller=controller, controller_state=states)
    assert got.force_N.dtype == np.float64
    for channel in CHANNELS:
        a, b = getattr(got, channel), getattr(want, channel)
        assert np.abs(a - b).max() <= 1e-11 * np.abs(b).max(), channel  # measured <= 1.2e-13
    np.testing.assert_array_equal(got.controller.corrections, want.controller.corrections)
    assert (want.controller.corrections[:, -1] > 0).sum() == 4  # the compensated ones corrected
    np.testing.assert_allclose(got.controller.offset, want.controller.offset, rtol=0, atol=1e-14)


def test_prescribed_runs_are_the_reduced_engines(servo, reduced, scene, scene_config):
    params, _ = batch(scene_config)
    cmd = drive.command(SHORT, scene.gap_mm, scene.dt)
    signals = signals_from_command(cmd)._replace(force=np.zeros_like(cmd.t), deformation=np.zeros_like(cmd.t))
    a, b = servo.traces(params, signals, prescribed=True), reduced.traces(params, signals, prescribed=True)
    for channel in CHANNELS:
        np.testing.assert_array_equal(getattr(a, channel), getattr(b, channel))


@pytest.mark.parametrize("edit, premise", [
    (('<position name="feed_motor" joint="feed"', '<position name="feed_motor" joint="feed" ctrlrange="0 0.1"'),
     "the needle's forces are not affine"),
    (('<jointpos name="displacement" joint="feed"/>', '<framepos name="displacement" objtype="site" objname="tip"/>'),
     "sensor displacement is not the feed joint's position"),
    (('constraint="disable"', 'constraint="enable"'), "constraints are enabled"),
])
def test_the_servo_engine_refuses_a_scene_it_is_not_exact_for(tmp_path, scene_config, capsys, edit, premise):
    """A premise of the servo step, broken in a copy of the bundled scene, is refused in one line naming it;
    auto then takes MJX and says why."""
    from axial_jax.engines import choice

    other = edited_scene(tmp_path, edit)
    with pytest.raises(InputError, match=f"servo engine is not exact for this scene: {premise}"):
        ServoEngine(other, scene_config.drive)
    assert choice.servo_engine("auto", other, scene_config.drive).name == "mjx"
    assert premise in capsys.readouterr().err


def _last(out, index):
    """Each rollout's tip (m) at its index and its peak |force| (a summary)."""
    x, force = out[0], out[1]
    return x[jnp.arange(x.shape[0]), index], jnp.abs(force).max(1)


def test_summaries_are_the_traces_at_every_length(servo, scene, scene_config, monkeypatch):
    """One compiled summary serves batches of other sizes and step counts (here in chunks of 3, padded)."""
    from axial_jax.engines import rollout

    monkeypatch.setattr(rollout, "SUMMARY_CHUNK", 3)
    monkeypatch.setattr(rollout, "CPU_SUMMARY_BYTES", 1)
    params, _ = batch(scene_config)
    for protocol, n in ((SHORT, len(K)), (LOOP, 2 * len(K))):
        signals = signals_from_command(drive.command(protocol, scene.gap_mm, scene.dt))
        p = jax.tree_util.tree_map(lambda a: np.resize(np.asarray(a), n), params)
        index = np.arange(n) * 37 % len(signals.t)
        x, peak = servo.summaries(p, signals, _last, index)
        tr = servo.traces(p, signals)
        np.testing.assert_array_equal(x * 1e3, tr.x_mm[np.arange(n), index])
        np.testing.assert_array_equal(peak, np.abs(tr.force_N).max(1))


def test_summary_chunks_fill_the_platforms_budget_in_equal_parts():
    from types import SimpleNamespace

    from axial_jax.engines import rollout

    cpu, gpu = [SimpleNamespace(platform="cpu")] * 2, [SimpleNamespace(platform="gpu")]
    cap = rollout.CPU_SUMMARY_BYTES // (12_132 * 64)  # 172 rollouts of 12,132 steps in 128 MiB
    assert rollout.summary_chunk(cpu, 1890, 12_132) == 172  # 11 chunks, 2 rows of padding
    assert rollout.summary_chunk(cpu, 1890 + cap, 12_132) == 172  # 12 chunks
    assert rollout.summary_chunk(cpu, 270, 12_132) == 135  # two equal chunks, not 172 + 98
    assert rollout.summary_chunk(cpu, 10, 12_132) == 10
    assert rollout.summary_chunk(cpu, 1890, 10 ** 9) == rollout.SUMMARY_CHUNK  # never fewer
    assert rollout.summary_chunk(gpu, 1890, 12_132) == 1890  # all of them: 1.5 GB of steps
    fit, chunk = rollout.ACCELERATOR_SUMMARY_BYTES // (12_132 * 64), rollout.summary_chunk(gpu, 10 ** 6, 12_132)
    assert chunk <= fit and -(-10 ** 6 // chunk) == -(-10 ** 6 // fit)  # within 2 GiB, in the fewest chunks
    assert rollout.summary_chunk(gpu, 10 ** 6, 10 ** 9) == rollout.SUMMARY_CHUNK  # never fewer
