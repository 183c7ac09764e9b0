"""How many swarms a search that does not depend on luck needs (issue 25, item 5).

A force-only twin recording with known truth (exponential tip law, 3 mm/s to 15 mm, 0.02 N
white noise) identified with seven free parameters — k, the tip law's stiffness and
stiffening, the puncture and cutting forces, the friction scale and the contact — on
several seeds, each search scheme against the same recording: one swarm (the old
default), several swarms, several swarms with the restart of swarms stalled above
3 × the noise floor (the CLI's default with a recording). Prints and saves (result.json +
summary.md) per scheme and seed the force R², the best J over the noise floor, how many
swarms agreed, the restarts, the iterations and the wall time.

    python benchmarks/swarms.py --seeds 5 --out results/swarms
"""

import dataclasses
import sys
import time
import warnings

from arguments import Parser, finish, markdown_table, run_script

from axial_jax.data.reference import Reference
from axial_jax.engines import reduced, sharding, twin
from axial_jax.identification import driver
from axial_jax.identification.config import IdentifyConfig
from axial_jax.identification.result import AGREE
from axial_jax.inputs import positive_int
from axial_jax.model import parameters
from axial_jax.model.drive import Protocol
from axial_jax.model.scene import Scene
from axial_jax.optim import pso

TRUTH = {"k_N_per_mm": 2.0, "tip_stiffness_N_per_mm": 0.4, "tip_stiffening_per_mm": 0.15, "puncture_force_N": 1.4,
         "cutting_force_N": 0.5, "friction_scale": 1.2, "contact_mm": 10.0}
"""The recording's tissue and rig (ours: a soft capsule ramp, a 1.4 N puncture)."""

SCHEMES = {"1 swarm": {"repeats": 1}, "4 swarms": {"repeats": 4},
           "4 swarms + restarts": {"repeats": 4, "restart_factor": 3.0}}


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=positive_int, default=5, help="seeds per scheme, from 0 (default 5)")
    p.add_argument("--particles", type=positive_int, default=100, help="particles per swarm (default 100)")
    p.add_argument("--iterations", type=positive_int, default=100, help="iteration cap (default 100)")
    p.add_argument("--depth-mm", type=float, default=15.0, help="insertion depth, mm (default 15)")
    p.add_argument("--out", metavar="DIR", default="results/swarms", help="result directory")
    return p


def _recording(scene, config, depth_mm):
    protocol = Protocol(depth_mm=depth_mm, velocity_mm_s=3.0, rotation=False, dwell_s=0.2)
    ref = twin.simulate(scene, parameters.with_values(config, TRUTH), protocol, 0.02, 0.0, seed=7)
    return Reference(ref.t_s, ref.x_mm, ref.force_N)  # force only, as a published curve


def run(args):
    scene = Scene()
    base = scene.default_config()
    config = dataclasses.replace(base, tissue=dataclasses.replace(base.tissue, tip_law="exponential"))
    ref = _recording(scene, config, args.depth_mm)
    engine = reduced.ReducedEngine(scene, config.drive)
    search = IdentifyConfig(pso=pso.PSOConfig(n_particles=args.particles, max_iterations=args.iterations,
                                                     fit_target=0.0, stall_iterations=15),
                                   fit=tuple(TRUTH), bounds={"contact_mm": (3.0, 17.0)})
    rows = []
    for scheme, fields in SCHEMES.items():
        for seed in range(args.seeds):
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the cap's and the identifiability notes
                r = driver.identify(ref, scene, config, dataclasses.replace(search, seed=seed, **fields),
                                    engine=engine, progress=False)
            rows.append({"scheme": scheme, "seed": seed, "force_r2": r.fits[0]["force_r2"],
                         "fitness_over_noise_floor": float(r.fitness.min() / r.noise_floor[0]),
                         **{f"agree_{k}": v for k, v in r.agreement().items() if k != "fitness_tolerance"},
                         "restarts": int(r.restarts.sum()), "iterations": len(r.history_fitness),
                         "wall_s": time.perf_counter() - start, "compile_s": r.compile_s})
            print({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in rows[-1].items()}, flush=True)
    out = {"device": sharding.device_name(), "truth": TRUTH, "rows": rows, "command": " ".join(sys.argv),
           "agree_tolerance": AGREE}
    table = f"{out['device']}; {len(ref.t_s)} samples, {args.particles} particles, cap {args.iterations}\n\n" + \
        markdown_table(["scheme", "seed", "force R²", "J / noise floor", "agree", "restarts", "iterations", "wall (s)"],
                       [[str(r["scheme"]), str(r["seed"]), f"{r['force_r2']:.4f}", f"{r['fitness_over_noise_floor']:.2f}",
                         f"{r['agree_agreed']}/{r['agree_swarms']}", str(r["restarts"]), str(r["iterations"]),
                         f"{r['wall_s']:.1f}"] for r in rows])
    return finish(args, out, table)


def main(argv=None) -> int:
    return run_script("swarms", parser, run, argv, compile_cache=True)


if __name__ == "__main__":
    sys.exit(main())
