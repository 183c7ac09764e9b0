"""The compensation controller: M(x), Δx = Fj/k, the force loop and the safety stop."""

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from axial_jax.control import compensation
from axial_jax.control.compensation import FORCE_LIMIT, Compensation
from axial_jax.data.signals import Measurement, signals_from_command
from axial_jax.errors import InputError
from axial_jax.model import interaction
from axial_jax.model.drive import Protocol, command

PRESET = 0.03  # m
K = 2.165

LOOP = Protocol(depth_mm=10.0, velocity_mm_s=12.3, rotation=True, dwell_s=3.0)
"""A 10 mm puncture with time after the stop for the force loop (shared with test_experiments)."""

CONTROLLER = Compensation(force_limit_N=5.0, force_noise_N=0.02)
"""Shared with test_experiments, so the rollouts compile once."""


def drive_controller(ctl, steps, compensate=True):
    """Run ``command`` over (t, x0, x1, force) tuples; returns the states and the commands."""
    s = compensation.initial_state(jax.random.PRNGKey(0), compensate)
    states, commands = [], []
    for t, x0, x1, f in steps:
        m = Measurement(jnp.float32(x1), jnp.float32(f), jnp.float32(0.0))
        s, cmd = ctl.command(s, jnp.float32(t), jnp.float32(x0), m)
        states.append(s)
        commands.append(float(cmd))
    return states, commands


def test_judgement_is_zero_until_the_preset_position_then_fj_over_k():
    ctl = Compensation(k_N_per_mm=K, settle_s=0.0)
    tol = ctl.arrival_tolerance_mm * 1e-3
    steps = [(0.001, PRESET - 2e-3, PRESET - 2e-3, 2.0),  # still ramping, on the ramp
             (0.002, PRESET, PRESET - 1e-3, 2.0),  # plan at the preset, feed 1 mm short
             (0.003, PRESET, PRESET - 2 * tol, 2.0),  # just outside the arrival tolerance
             (0.004, PRESET, PRESET, 2.0)]  # x1 = x0
    states, commands = drive_controller(ctl, steps)
    offsets = [float(s.offset) for s in states]
    assert offsets[:3] == [0.0, 0.0, 0.0]
    assert commands[:3] == pytest.approx([PRESET - 2e-3, PRESET, PRESET], abs=1e-9)
    assert offsets[3] == pytest.approx(2.0 / (K * 1e3), rel=1e-5)
    assert int(states[3].corrections) == 1


def test_negative_force_compensates_backward_and_direct_mode_never_does():
    ctl = Compensation(settle_s=0.0)
    steps = [(0.001, PRESET, PRESET, 0.0), (0.002, PRESET, PRESET, -1.0)]
    states, _ = drive_controller(ctl, steps)
    assert float(states[-1].offset) < 0
    states, commands = drive_controller(ctl, steps, compensate=False)
    assert float(states[-1].offset) == 0.0 and commands[-1] == pytest.approx(PRESET)


def servo(ctl, forces):
    """The controller on a perfect servo holding the preset: x1 is always the last command."""
    s, x1 = compensation.initial_state(jax.random.PRNGKey(0)), PRESET
    for i, f in enumerate(forces):
        s, cmd = ctl.command(s, jnp.float32(0.001 * (i + 1)), jnp.float32(PRESET),
                             Measurement(jnp.float32(x1), jnp.float32(f), jnp.float32(0.0)))
        x1 = float(cmd)
    return s


def test_force_loop_stops_below_tolerance():
    ctl = Compensation(settle_s=0.0, tolerance_mm=0.02, correction_velocity_mm_s=1e6)
    s = servo(ctl, [2.0, 2.0, 2.0 + 0.02, 2.0 + 0.03, 5.0])  # 0.01 N is 5 µm of Δx: below tolerance
    assert int(s.corrections) == 1 and bool(s.done)
    assert float(s.offset) == pytest.approx(2.0 / (K * 1e3), rel=1e-5)


def test_force_loop_respects_max_corrections():
    ctl = Compensation(settle_s=0.0, max_corrections=2, correction_velocity_mm_s=1e6)
    s = servo(ctl, [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])  # every judgement finds 1 N more
    assert int(s.corrections) == 2 and bool(s.done)


@pytest.mark.parametrize("compensate", [True, False])
def test_force_threshold_freezes_the_feed_in_every_mode(compensate):
    ctl = Compensation(force_limit_N=3.0)
    steps = [(0.001, 0.010, 0.009, 1.0), (0.002, 0.011, 0.0095, 3.5), (0.003, 0.012, 0.0096, 1.0)]
    states, commands = drive_controller(ctl, steps, compensate)
    assert not bool(states[0].stopped)
    assert bool(states[-1].stopped) and int(states[-1].reason) == FORCE_LIMIT
    assert compensation.STOP_REASONS[int(states[-1].reason)] == "force_limit"
    assert float(states[-1].stop_time) == pytest.approx(0.002)
    assert float(states[-1].stop_force) == pytest.approx(3.5)
    assert commands[1:] == pytest.approx([0.0095, 0.0095])  # frozen where the feed read at the stop


def test_configuration_is_validated():
    with pytest.raises(InputError):
        Compensation(k_N_per_mm=0.0)
    with pytest.raises(InputError):
        Compensation(max_corrections=0)
    with pytest.raises(InputError):
        Compensation(settle_s=-1.0)


@pytest.fixture(scope="module")
def loop_runs(engine, scene_config):
    """Nominal and far-too-stiff tissue, each direct and compensated: one batch of 4."""
    nominal = interaction.make_params(scene_config.tissue, scene_config.friction)
    stiff = interaction.make_params(replace(scene_config.tissue, k_N_per_mm=100.0, puncture_force_N=200.0,
                                            cutting_force_N=0.2, tip_stiffness_N_per_mm=50.0),
                                    scene_config.friction)
    params = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, a, b, b]), nominal, stiff)
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    states = compensation.initial_states(keys, np.array([False, True, False, True]))
    cmd = command(LOOP, engine.scene.gap_mm, engine.scene.dt)
    per_rollout = lambda a: np.broadcast_to(a, (4, len(a)))  # the shapes test_experiments' batches have
    signals = signals_from_command(cmd)._replace(x=per_rollout(cmd.x), theta=per_rollout(cmd.theta))
    tr = engine.traces(params, signals, controller=CONTROLLER, controller_state=states)
    return tr, cmd


def test_compensation_applies_fj_over_k_and_reaches_equilibrium(loop_runs, scene):
    tr, _ = loop_runs
    st = tr.controller
    judged = np.flatnonzero(np.diff(st.corrections[1]) > 0) + 1
    assert len(judged) >= 1
    # each judgement sets M to the sensor reading over the nominal k
    np.testing.assert_allclose(st.offset[1, judged], st.force[1, judged] / (CONTROLLER.k_N_per_mm * 1e3),
                               rtol=1e-5)
    # the first one exactly when x1 reached the preset, after the settle time
    planned = (scene.gap_mm + LOOP.depth_mm) * 1e-3
    arrived = np.flatnonzero(np.abs(tr.x_mm[1] * 1e-3 - planned) <= CONTROLLER.arrival_tolerance_mm * 1e-3)
    assert st.offset[1, : judged[0]].max() == 0.0
    assert tr.t_s[1, judged[0]] >= tr.t_s[1, arrived[0]] + CONTROLLER.settle_s - 2 * scene.dt
    # at equilibrium the applied compensation is Fj/k within the loop's tolerance (plus sensor noise)
    assert bool(st.done[1, -1])
    final = tr.force_N[1, -1] / CONTROLLER.k_N_per_mm
    assert abs(st.offset[1, -1] * 1e3 - final) < CONTROLLER.tolerance_mm + 3 * CONTROLLER.force_noise_N / CONTROLLER.k_N_per_mm
    deviation = tr.x_mm[:2, -1] - (scene.gap_mm + LOOP.depth_mm) - tr.target_mm[:2, -1]
    assert abs(deviation[1]) < 0.1 < abs(deviation[0])


def test_far_stiffer_tissue_is_stopped_by_the_force_threshold(loop_runs, scene):
    tr, cmd = loop_runs
    st = tr.controller
    assert not st.stopped[:2, -1].any()
    for row in (2, 3):
        assert st.stopped[row, -1] and st.reason[row, -1] == FORCE_LIMIT
        i = int(np.argmax(st.stopped[row]))
        assert st.stop_force[row, -1] > CONTROLLER.force_limit_N
        hold_mm = st.hold[row, -1] * 1e3
        assert hold_mm == pytest.approx(tr.x_mm[row, i - 1], abs=1e-4)
        # the needle stays where it stopped while the plan goes on 10+ mm further
        assert np.abs(tr.x_mm[row, i + 200:] - hold_mm).max() < 0.05
        assert cmd.x[-1] * 1e3 - hold_mm > 5.0
