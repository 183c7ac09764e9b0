"""The bundled virtual prototype loads in MuJoCo and MJX with the parts the paper names."""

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
    dx = mjx.step(mx, mjx.make_data(mx))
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
