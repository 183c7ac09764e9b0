"""Run in a subprocess with 4 host devices: sharded rollouts and identification vs one device."""

import json
import sys

import jax
import numpy as np

from axial_jax.data.signals import signals_from_command
from axial_jax.engines import rollout, twin
from axial_jax.engines.reduced import ReducedEngine
from axial_jax.identification import driver as identification
from axial_jax.identification.config import IdentifyConfig
from axial_jax.model import drive, fitness, interaction
from axial_jax.model.scene import Scene
from axial_jax.optim import pso


def main():
    scene = Scene()
    cfg = scene.default_config()
    protocol = drive.Protocol(depth_mm=5.0, dwell_s=0.2)
    one = rollout.MjxEngine(scene, cfg.drive, devices=1)
    four = rollout.MjxEngine(scene, cfg.drive, devices=4)
    ref = twin.simulate(scene, cfg, protocol, 0.01, 0.005, seed=2, engine=one)
    signals = ref.signals(scene.dt)
    base = interaction.make_params(cfg.tissue, cfg.friction)
    n = 7  # not a multiple of the device count
    params = interaction.broadcast(base, n)._replace(k=np.linspace(1.7e3, 2.9e3, n), c=np.linspace(200, 1800, n))
    j1 = np.asarray(one.fitness(params, signals, fitness.Objective()))
    j4 = np.asarray(four.fitness(params, signals, fitness.Objective()))
    cmd = drive.command(protocol, scene.gap_mm, scene.dt)
    t1 = one.traces(params, signals_from_command(cmd))
    t4 = four.traces(params, signals_from_command(cmd))
    config = IdentifyConfig(pso=pso.PSOConfig(n_particles=6, max_iterations=4, fit_target=0.0), repeats=3)
    r1 = identification.identify(ref, scene, cfg, config, engine=one, progress=False)
    r4 = identification.identify(ref, scene, cfg, config, engine=four, progress=False)
    # the patients' swarms: in parts over the devices (one program each), the stopped ones no longer stepped
    refs = [twin.simulate(scene, cfg, protocol, 0.01, 0.005, seed=s, engine=one) for s in range(12)]
    rc = IdentifyConfig(pso=pso.PSOConfig(n_particles=8, max_iterations=10, stall_iterations=2), repeats=1)
    p1, p4 = (identification.identify(refs, scene, cfg, rc, engine=ReducedEngine(scene, cfg.drive, devices=d),
                                      progress=False, groups=2) for d in (1, 4))
    parts_bitwise = all(np.array_equal(getattr(p1, a), getattr(p4, a))
                        for a in ("estimates", "fitness", "iterations", "history_fitness"))
    parts_bitwise &= all(np.array_equal(u1["ci95"], u4["ci95"]) for u1, u4 in zip(p1.uncertainty, p4.uncertainty))
    json.dump({
        "parts_bitwise": bool(parts_bitwise),
        "parts_iterations": p1.iterations.tolist(),
        "devices": len(jax.devices()),
        "fitness_max_rel_diff": float(np.max(np.abs(j1 - j4) / np.abs(j1))),
        "fitness_bitwise": bool(np.array_equal(j1, j4)),
        "force_max_abs_diff_N": float(np.max(np.abs(t1.force_N - t4.force_N))),
        "traces_bitwise": bool(np.array_equal(t1.force_N, t4.force_N)),
        "k_max_abs_diff": float(np.max(np.abs(r1.k_N_per_mm - r4.k_N_per_mm))),
        "c_max_abs_diff": float(np.max(np.abs(r1.c_Ns_per_mm - r4.c_Ns_per_mm))),
        "shapes": [list(j4.shape), list(t4.force_N.shape)],
    }, sys.stdout)


if __name__ == "__main__":
    main()
