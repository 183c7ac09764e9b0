"""The digital twin as a source of references: a simulated puncture with sensor noise.

The noise-free puncture on MJX (``engine=None``) is cached on disk (:func:`axial_jax.cache.twin_directory`),
keyed by everything that makes it: the scene's compiled model and file, the configuration, the protocol, the
package's own source, the versions of JAX, jaxlib, MuJoCo and NumPy, the float width and the host. A cached
puncture is the computed one bit for bit; the noise is drawn after the cache, so a noisy reference hits too.
"""

import hashlib
import os
import platform

import numpy as np

from axial_jax import cache
from axial_jax.data.reference import Reference
from axial_jax.data.signals import signals_from_command
from axial_jax.engines import rollout, sharding
from axial_jax.model import drive, interaction
from axial_jax.model.scene import Config, Scene

FIELDS = ("t_s", "x_mm", "force_N", "deformation_mm", "theta_deg", "target_mm")
"""The trace's channels a reference is made of, as the cache holds them (the one rollout's row, raw)."""

KEY_VERSION = "axial_jax twin reference 1"


def simulate(scene: Scene, config: Config, protocol: drive.Protocol, force_noise_N=0.0,
             deformation_noise_mm=0.0, seed=0, engine=None) -> Reference:
    """One puncture of the twin as a rig would record it.

    Gaussian noise (standard deviations in N and mm, seeded) is added to the force
    and deformation channels; displacement, rotation and target are exact. The rig's
    offsets (``config.rig``) are how it records: x counts from where the tip meets the
    surface at ``contact_mm``, and the force carries the sensor's tare ``force_bias_N``.
    A protocol beyond the feed's reach, or too long to record, is refused before any work.
    Without an ``engine`` the puncture runs on MJX on the host CPU, compiled quickly
    (:data:`axial_jax.engines.rollout.QUICK_COMPILE`), and its noise-free channels are cached on disk
    (see the module's documentation; ``AXIAL_JAX_CACHE=""`` turns it off).
    """
    drive.check_reach(protocol, scene.gap_mm, scene.feed_range_mm)
    sharding.check_batch(1, sharding.rollout_bytes(scene.model, drive.steps(protocol, scene.gap_mm, scene.dt)))
    if engine is None:
        tr = _cached(scene, config, protocol)
    else:
        tr = _rows(_traces(scene, config, protocol, engine))
    rng = np.random.default_rng(seed)
    force = tr["force_N"] + config.rig.force_bias_N + rng.normal(0.0, force_noise_N, tr["force_N"].shape[0])
    deformation = tr["deformation_mm"] + rng.normal(0.0, deformation_noise_mm, tr["t_s"].shape[0])
    return Reference(
        t_s=tr["t_s"].astype(float),
        x_mm=tr["x_mm"].astype(float) + scene.contact_mm(config.rig) - scene.gap_mm,
        force_N=force,
        deformation_mm=deformation,
        theta_deg=tr["theta_deg"].astype(float),
        target_mm=tr["target_mm"].astype(float),
    )


def _traces(scene, config, protocol, engine=None):
    """The noise-free puncture's trace on ``engine``, or without one on MJX on the host CPU."""
    params = interaction.make_params(config.tissue, config.friction)
    signals = signals_from_command(drive.command(protocol, scene.gap_mm, scene.dt))
    if engine is not None:
        return engine.traces(params, signals)
    with sharding.on_host():  # one rollout, a chain of small steps: on the host CPU
        engine = rollout.MjxEngine(scene, config.drive, devices=sharding.host_devices(), quick_compile=True)
        return engine.traces(params, signals)


def _rows(tr) -> dict:
    """{channel: its one row} of a one-rollout trace."""
    return {name: np.asarray(getattr(tr, name)[0]) for name in FIELDS}


def key(scene: Scene, config: Config, protocol: drive.Protocol) -> str:
    """The cache key (SHA-256, hex) of the noise-free MJX puncture of ``protocol`` on ``scene`` with ``config``."""
    try:
        scene_file = hashlib.sha256(scene.path.read_bytes()).hexdigest()
    except OSError:
        scene_file = "unreadable"
    host = sharding.host()
    device = f"{host.platform} {host.device_kind}" if host else "None None"
    return cache.digest(KEY_VERSION, f"host {platform.machine()} {device}",
                        f"XLA_FLAGS {os.environ.get('XLA_FLAGS', '')}", "engine MjxEngine host quick_compile",
                        f"model {cache.model_digest(scene.model)}", f"file {scene_file}",
                        f"config {config!r}", f"protocol {protocol!r}")


def _load(path, steps):
    """The cached channels at ``path``, or None where there is none or it is unreadable, corrupt or of
    another shape than the ``steps`` the puncture has."""
    try:
        with np.load(path, allow_pickle=False) as f:
            rows = {name: np.array(f[name]) for name in FIELDS}
    except Exception:  # missing, truncated, not an npz, a field short: computed afresh
        return None
    if any(a.ndim != 1 or a.shape[0] != steps or a.dtype.kind != "f" for a in rows.values()):
        return None
    return rows


def _cached(scene, config, protocol) -> dict:
    """The noise-free MJX puncture's channels, from the cache where it holds them, else computed (and cached)."""
    folder = cache.twin_directory()
    if folder is None:
        return _rows(_traces(scene, config, protocol))
    path = os.path.join(folder, key(scene, config, protocol) + ".npz")
    rows = _load(path, drive.steps(protocol, scene.gap_mm, scene.dt))
    if rows is None:
        rows = _rows(_traces(scene, config, protocol))
        cache.store(folder, os.path.basename(path), lambda f: np.savez(f, **rows))
    return rows
