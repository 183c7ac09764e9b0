"""The digital twin as a source of references: a simulated puncture with sensor noise."""

import numpy as np

from axial_jax.data.reference import Reference
from axial_jax.data.signals import signals_from_command
from axial_jax.engines import rollout, sharding
from axial_jax.model import drive, interaction
from axial_jax.model.scene import Config, Scene


def simulate(scene: Scene, config: Config, protocol: drive.Protocol, force_noise_N=0.0,
             deformation_noise_mm=0.0, seed=0, engine=None) -> Reference:
    """One puncture of the twin as a rig would record it.

    Gaussian noise (standard deviations in N and mm, seeded) is added to the force
    and deformation channels; displacement, rotation and target are exact. The rig's
    offsets (``config.rig``) are how it records: x counts from where the tip meets the
    surface at ``contact_mm``, and the force carries the sensor's tare ``force_bias_N``.
    A protocol beyond the feed's reach, or too long to record, is refused before any work.
    Without an ``engine`` the puncture runs on MJX on the host CPU, compiled quickly
    (:data:`axial_jax.engines.rollout.QUICK_COMPILE`).
    """
    drive.check_reach(protocol, scene.gap_mm, scene.feed_range_mm)
    sharding.check_batch(1, sharding.rollout_bytes(scene.model, drive.steps(protocol, scene.gap_mm, scene.dt)))
    params = interaction.make_params(config.tissue, config.friction)
    signals = signals_from_command(drive.command(protocol, scene.gap_mm, scene.dt))
    if engine is None:  # one rollout, a chain of small steps: on the host CPU
        with sharding.on_host():
            engine = rollout.MjxEngine(scene, config.drive, devices=sharding.host_devices(), quick_compile=True)
            tr = engine.traces(params, signals)
    else:
        tr = engine.traces(params, signals)
    rng = np.random.default_rng(seed)
    force = tr.force_N[0] + config.rig.force_bias_N + rng.normal(0.0, force_noise_N, tr.force_N.shape[1])
    deformation = tr.deformation_mm[0] + rng.normal(0.0, deformation_noise_mm, tr.t_s.shape[1])
    return Reference(
        t_s=tr.t_s[0].astype(float),
        x_mm=tr.x_mm[0].astype(float) + scene.contact_mm(config.rig) - scene.gap_mm,
        force_N=force,
        deformation_mm=deformation,
        theta_deg=tr.theta_deg[0].astype(float),
        target_mm=tr.target_mm[0].astype(float),
    )
