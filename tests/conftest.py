"""Shared fixtures: one scene and one engine per test process, so compiles are reused."""

import os

import jax
import mujoco
import pytest

from axial_jax.engines.rollout import MjxEngine
from axial_jax.model.drive import Protocol
from axial_jax.model.scene import Scene, bundled_path

if os.environ.get("AXIAL_JAX_CACHE"):
    jax.config.update("jax_compilation_cache_dir", os.environ["AXIAL_JAX_CACHE"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

# MuJoCo writes its warnings (the diverged rollouts some tests make on purpose) to MUJOCO_LOG.TXT in the
# working directory unless a handler takes them: taken here, so the suite leaves the checkout as it found it.
mujoco.set_mju_user_warning(lambda message: None)


SHORT = Protocol(depth_mm=10.0, velocity_mm_s=12.3, rotation=True, dwell_s=0.5)
"""A short puncture (about 2.9 s of simulated time) for tests."""


@pytest.fixture(scope="session")
def scene():
    return Scene()


@pytest.fixture(scope="session")
def scene_config(scene):
    return scene.default_config()


@pytest.fixture(scope="session")
def engine(scene, scene_config):
    return MjxEngine(scene, scene_config.drive)


@pytest.fixture(scope="session")
def reduced(scene, scene_config):
    from axial_jax.engines.reduced import ReducedEngine

    return ReducedEngine(scene, scene_config.drive)


def edited_scene(tmp_path, edit) -> Scene:
    """The bundled scene with one (old, new) text edit, from a copy in ``tmp_path``."""
    text = bundled_path().read_text()
    assert edit[0] in text
    path = tmp_path / "scene.xml"
    path.write_text(text.replace(edit[0], edit[1], 1))
    return Scene(path)
