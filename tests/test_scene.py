"""The bundled virtual prototype loads in MuJoCo and MJX with the parts the paper names."""

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from axial_jax.errors import InputError
from axial_jax.model.scene import Scene, bundled_path


def test_bundled_scene_loads_in_mujoco_and_mjx(scene):
    m = mujoco.MjModel.from_xml_path(str(bundled_path()))
    d = mujoco.MjData(m)
    mujoco.mj_step(m, d)
    mx = mjx.put_model(m)
    dx = jax.jit(mjx.step)(mx, mjx.make_data(mx))
    assert np.all(np.isfinite(np.asarray(dx.qpos)))
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    for name in ("hub_force", "hub_torque", "displacement", "deformation", "target"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name) >= 0
    for name in ("feed", "rotation", "inner", "tissue"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0


def test_scene_geometry_matches_design(scene):
    assert scene.gap_mm == pytest.approx(20.0)
    assert scene.needle_radius * 2e3 == pytest.approx(1.27)
    assert scene.dt == pytest.approx(1e-3)
    cfg = scene.default_config()
    assert cfg.tissue.k_N_per_mm == pytest.approx(2.165)
    assert cfg.tissue.c_Ns_per_mm == pytest.approx(0.754)
    assert cfg.tissue.puncture_force_N > cfg.tissue.cutting_force_N > 0


def test_tuned_servo_realises_the_drive_lag(scene, scene_config):
    m = scene.tuned_model(scene_config.drive)
    a = scene.actuator["feed_motor"]
    wn = 2 * np.pi * scene_config.drive.natural_frequency_hz
    mass = m.actuator_gainprm[a, 0] / wn**2
    assert -m.actuator_biasprm[a, 2] == pytest.approx(2 * scene_config.drive.damping_ratio * wn * mass)


def test_unknown_or_broken_scene_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="not found"):
        Scene(tmp_path / "missing.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><joint name='feed' type='slide'/><geom size='1'/></body>"
                   "</worldbody></mujoco>")
    with pytest.raises(InputError, match="no joint named 'rotation'"):
        Scene(bad)


def test_a_scene_stepped_coarser_draws_a_slow_insertion_as_its_own_step_does(scene, scene_config, reduced):
    """with_timestep: the copy steps at its dt (its tuned model too), the scene keeps its own; a 1 mm/s puncture through
    the capsule at 4 ms is the 1 ms one at the shared instants, to a few µN at the median and 2 mN at the 99th
    percentile (its rupture a step off at most)."""
    from axial_jax.data.reference import Reference
    from axial_jax.engines.reduced import ReducedEngine
    from axial_jax.model import interaction

    coarse = scene.with_timestep(4e-3)
    assert coarse.dt == coarse.model.opt.timestep == coarse.tuned_model(scene_config.drive).opt.timestep == 4e-3
    assert scene.dt == scene.model.opt.timestep == scene.tuned_model(scene_config.drive).opt.timestep == 1e-3
    assert scene.with_timestep(scene.dt) is scene
    for bad in (0.0, -1e-3, float("nan"), "1"):
        with pytest.raises(InputError, match="timestep must be a positive number"):
            scene.with_timestep(bad)
    t = np.arange(0.0, 32.0, 1e-3)
    ref = Reference(t, np.minimum(t, 30.0), np.zeros_like(t))  # 1 mm/s from 20 mm off the tissue to 10 mm deep
    params = interaction.make_params(scene_config.tissue, scene_config.friction)
    fine = reduced.traces(params, ref.signals(scene.dt), prescribed=True)
    step = ReducedEngine(coarse, scene_config.drive).traces(params, ref.signals(coarse.dt), prescribed=True)
    assert fine.ruptured[0].any() and step.ruptured[0].any()
    assert abs(fine.x_mm[0][np.argmax(fine.ruptured[0])] - step.x_mm[0][np.argmax(step.ruptured[0])]) <= 0.0041
    gap = np.abs(fine.force_N[0][::4][: step.force_N.shape[1]] - step.force_N[0])
    assert np.median(gap) < 2e-5 and np.percentile(gap, 99) < 2e-3 and np.mean(gap < 0.01) > 0.999, (
        np.median(gap), np.percentile(gap, 99), np.mean(gap < 0.01))
