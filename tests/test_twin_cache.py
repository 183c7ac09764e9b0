"""The twin's cache of noise-free references (:mod:`axial_jax.engines.twin`): a hit is the computed puncture bit
for bit, any input changed misses, a broken entry is computed afresh, ``AXIAL_JAX_CACHE=""`` turns it off."""

import dataclasses
import os

import numpy as np
import pytest

from axial_jax import cache
from axial_jax.engines import twin
from axial_jax.model.drive import Protocol

TINY = Protocol(depth_mm=5.0, velocity_mm_s=12.3, rotation=True, dwell_s=0.2)
"""A very short puncture: each computed one is a quick MJX compile and a few hundred steps."""

NOISE = dict(force_noise_N=0.02, deformation_noise_mm=0.01, seed=4)


def _entries(folder):
    return sorted(p for p in os.listdir(folder) if p.endswith(".npz")) if os.path.isdir(folder) else []


def _same(a, b):
    for name in ("t_s", "x_mm", "force_N", "deformation_mm", "theta_deg", "target_mm"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert x.tobytes() == y.tobytes(), name  # bit for bit


@pytest.fixture(scope="module")
def fresh(scene, scene_config):
    """The noisy reference computed with no cache at all."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("AXIAL_JAX_CACHE", "")
        assert cache.twin_directory() is None
        return twin.simulate(scene, scene_config, TINY, **NOISE)


@pytest.fixture(scope="module")
def filled(tmp_path_factory, scene, scene_config, fresh):
    """A cache directory holding the TINY puncture's entry, and the reference the filling run returned."""
    root = tmp_path_factory.mktemp("ajcache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("AXIAL_JAX_CACHE", str(root))
        ref = twin.simulate(scene, scene_config, TINY, **NOISE)
    return root, ref


def test_a_cached_reference_is_the_computed_one_bit_for_bit(monkeypatch, scene, scene_config, fresh, filled):
    root, first = filled
    folder = os.path.join(root, "twin")
    assert len(_entries(folder)) == 1
    _same(first, fresh)
    monkeypatch.setenv("AXIAL_JAX_CACHE", str(root))
    monkeypatch.setattr(twin, "_traces", lambda *a, **k: pytest.fail("a hit computes nothing"))
    _same(twin.simulate(scene, scene_config, TINY, **NOISE), fresh)
    # the noise is drawn after the cache: another seed, or none, hits the same entry
    other = twin.simulate(scene, scene_config, TINY, 0.02, 0.01, seed=5)
    np.testing.assert_array_equal(other.x_mm, fresh.x_mm)
    assert not np.array_equal(other.force_N, fresh.force_N)
    twin.simulate(scene, scene_config, TINY)
    assert len(_entries(folder)) == 1


def test_any_input_changed_misses(monkeypatch, scene, scene_config):
    base = twin.key(scene, scene_config, TINY)
    assert twin.key(scene, scene_config, TINY) == base
    softer = dataclasses.replace(scene_config, tissue=dataclasses.replace(scene_config.tissue, k_N_per_mm=2.0))
    biased = dataclasses.replace(scene_config, rig=dataclasses.replace(scene_config.rig, force_bias_N=0.1))
    changed = [twin.key(scene, scene_config, dataclasses.replace(TINY, velocity_mm_s=10.0)),
               twin.key(scene, scene_config, dataclasses.replace(TINY, rotation=False)),
               twin.key(scene, softer, TINY), twin.key(scene, biased, TINY)]
    monkeypatch.setattr(cache, "source_digest", lambda: "other code")
    changed.append(twin.key(scene, scene_config, TINY))
    assert len(set(changed + [base])) == len(changed) + 1


def test_another_tissue_is_computed_and_cached_beside(monkeypatch, tmp_path, scene, scene_config, filled):
    root, first = filled
    monkeypatch.setenv("AXIAL_JAX_CACHE", str(tmp_path))
    for name in _entries(os.path.join(root, "twin")):  # the filled entry, copied
        os.makedirs(tmp_path / "twin", exist_ok=True)
        (tmp_path / "twin" / name).write_bytes((root / "twin" / name).read_bytes())
    softer = dataclasses.replace(scene_config, tissue=dataclasses.replace(scene_config.tissue, k_N_per_mm=1.5))
    ref = twin.simulate(scene, softer, TINY, **NOISE)
    assert len(_entries(tmp_path / "twin")) == 2
    assert not np.array_equal(ref.force_N, first.force_N)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "short", "missing"])
def test_a_broken_entry_reads_as_none(tmp_path, fresh, filled, damage):
    root, _ = filled
    (name,) = _entries(os.path.join(root, "twin"))
    good = (root / "twin" / name).read_bytes()
    path = tmp_path / name
    if damage == "short":  # a well-formed entry of another length
        np.savez(path, **{f: np.zeros(3) for f in twin.FIELDS})
    elif damage != "missing":
        path.write_bytes({"garbage": b"not an npz at all", "truncated": good[: len(good) // 2], "empty": b""}[damage])
    assert twin._load(path, len(fresh.t_s)) is None
    path.write_bytes(good)
    assert twin._load(path, len(fresh.t_s)) is not None


def test_a_corrupt_entry_is_computed_afresh(monkeypatch, tmp_path, scene, scene_config, fresh, filled):
    root, _ = filled
    monkeypatch.setenv("AXIAL_JAX_CACHE", str(tmp_path))
    (name,) = _entries(os.path.join(root, "twin"))
    os.makedirs(tmp_path / "twin")
    (tmp_path / "twin" / name).write_bytes(b"PK\x03\x04 not really a zip")
    computed, real = [], twin._traces
    monkeypatch.setattr(twin, "_traces", lambda *a: computed.append(a) or real(*a))
    _same(twin.simulate(scene, scene_config, TINY, **NOISE), fresh)
    assert len(computed) == 1  # recomputed, not crashed
    assert (tmp_path / "twin" / name).read_bytes() == (root / "twin" / name).read_bytes()  # and written anew
    assert _entries(tmp_path / "twin") == [name]  # no temporary file left


def test_an_empty_cache_setting_turns_it_off(monkeypatch, tmp_path, scene, scene_config, fresh):
    monkeypatch.setenv("AXIAL_JAX_CACHE", "")
    assert cache.twin_directory() is None
    monkeypatch.delenv("AXIAL_JAX_CACHE")
    import jax

    before = jax.config.jax_compilation_cache_dir
    try:
        jax.config.update("jax_compilation_cache_dir", None)
        assert cache.twin_directory() is None  # no compile cache turned on: no twin cache either
        jax.config.update("jax_compilation_cache_dir", str(tmp_path))
        assert cache.twin_directory() == os.path.join(str(tmp_path), "twin")
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    monkeypatch.setenv("AXIAL_JAX_CACHE", str(tmp_path))
    assert cache.twin_directory() == os.path.join(str(tmp_path), "twin")


def test_the_mjx_data_size_is_cached_and_a_broken_entry_measured_afresh(monkeypatch, tmp_path, scene):
    from axial_jax.engines import sharding

    monkeypatch.setattr(sharding, "_DATA_BYTES", {})
    monkeypatch.setenv("AXIAL_JAX_CACHE", "")
    measured = sharding.data_bytes(scene.model)
    monkeypatch.setenv("AXIAL_JAX_CACHE", str(tmp_path))
    for damage in (None, b"{not json", b'{"bytes": -3}', b'{"bytes": true}'):
        monkeypatch.setattr(sharding, "_DATA_BYTES", {})
        if damage is not None:
            (entry,) = (tmp_path / "mjx_data").iterdir()
            entry.write_bytes(damage)
        assert sharding.data_bytes(scene.model) == measured
    monkeypatch.setattr(sharding, "_DATA_BYTES", {})
    monkeypatch.setattr(sharding.jax, "eval_shape", lambda *a: pytest.fail("a hit measures nothing"))
    assert sharding.data_bytes(scene.model) == measured


def test_the_command_line_imports_no_mjx_until_it_runs_it():
    import subprocess
    import sys

    code = ("import sys, axial_jax.cli.identify, axial_jax.engines.reduced, axial_jax.engines.twin; "
            "assert 'mujoco.mjx' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
