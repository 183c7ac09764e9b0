"""Issue 25's goal on a real published curve: Okamura, Simone & O'Leary's bovine liver insertion, identified whole.

The curve is the force-displacement figure (IEEE TBME 51(10), 2004, Fig. 1: ex vivo bovine liver, 18 G bevel
needle, 3 mm/s) as digitised in public material: ``include/axial_force_dataset/share/Data0/depth_force.csv`` of
the GitHub repository amartsop/dataset_lib (371 points, x in m and force in N, no header, in the order they were
traced: two passes, vertical drops traced top to bottom). It is not redistributed here; give its path.

It is read as a user reads it (``--velocity 3 --sort-x --x-unit m``) and identified as the whole-curve goal
says (``--set tip_law=exponential --layers auto``, k, tip stiffness and stiffening, puncture and cutting forces,
friction scale, contact and tare free, no ``--bounds``, the command line's recording defaults), once per swarm
seed. Reported: the force R² and RMS over the recording's time (each point weighted by the time it stands for,
the result's), the same per point (the dozens of points traced along each vertical drop then count as many
samples), each detected rupture's x against the figure's (19.1, 29.9, 32.7 and 36.7 mm), how many swarms
agreed, wall time.

    python benchmarks/published_curve.py --file depth_force.csv --seeds 0,1,2 --out results/published_curve
"""

import sys
from dataclasses import replace

import numpy as np
from arguments import Parser, finish, run_script, seed_list
from real_tissue import _identify, add_presliding, add_refine

from axial_jax.data.recording import Format, read
from axial_jax.engines import sharding
from axial_jax.identification.config import RECORDING_OBJECTIVE
from axial_jax.inputs import positive_int
from axial_jax.model.scene import Scene

PUBLISHED_RUPTURES_MM = (19.1, 29.9, 32.7, 36.7)
"""The figure's ruptures (recorded x): the capsule's, then three internal structures'."""


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--file", required=True, help="the digitised curve (x in m, force in N, header-less)")
    p.add_argument("--seeds", type=seed_list, default="0-2", help="swarm seeds, one fit each: 0,2,5-7 (default 0-2)")
    p.add_argument("--swarms", type=positive_int, default=4, help="swarms per fit (default 4, the CLI's)")
    p.add_argument("--particles", type=positive_int, default=100, help="particles per swarm (default 100)")
    p.add_argument("--iterations", type=positive_int, default=100, help="iteration cap (default 100)")
    p.add_argument("--objective", choices=("itae", "iae", "ise"), default=RECORDING_OBJECTIVE,
                   help=f"the fitness (default {RECORDING_OBJECTIVE}, the command line's on recordings)")
    add_presliding(p)
    add_refine(p)
    p.add_argument("--out", metavar="DIR", default="results/published_curve", help="result directory")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def _plain_r2(recorded, fitted) -> float:
    return 1.0 - float(np.sum((recorded - fitted) ** 2) / np.sum((recorded - recorded.mean()) ** 2))


def fit(ref, scene, cfg, seed, args) -> dict:
    result, wall = _identify([ref], scene, cfg, args, layers="auto", seed=seed)
    one, used = result.fits[0], result.references[0]  # the points fitted: a digitiser's stray ones left out
    found = [r["x_mm"] for r in result.context["layers_detected"]]
    return {"seed": seed, "force_r2": one["force_r2"], "force_rms_N": one["force_rms_N"],
            "points_fitted": len(used.t_s),
            "force_r2_per_point": _plain_r2(used.force_N, one["force_fit_N"]),
            "force_rms_per_point_N": float(np.sqrt(np.mean((used.force_N - one["force_fit_N"]) ** 2))),
            "contact_detected_mm": result.context["contact_detected_mm"], "ruptures_detected_x_mm": found,
            "swarm_fitness": [float(f) for f in result.fitness], "agreement": result.agreement(0),
            "stop_reasons": result.stop_counts(), "wall_s": wall}


def summary_table(out) -> str:
    lines = [f"device: {out['device']}", f"published ruptures at x = {out['published_ruptures_mm']} mm", ""]
    for row in out["fits"]:
        lines.append(f"seed {row['seed']}: R² {row['force_r2']:.4f} (per point {row['force_r2_per_point']:.4f} over "
                     f"{row['points_fitted']} of {out['samples']}), "
                     f"RMS {row['force_rms_N']:.3f} N (per point {row['force_rms_per_point_N']:.3f}), ruptures "
                     f"at {', '.join(f'{x:.1f}' for x in row['ruptures_detected_x_mm'])} mm after the capsule, "
                     f"{row['agreement']['agreed']} of {row['agreement']['swarms']} swarms agree, {row['wall_s']:.1f} s")
    return "\n".join(lines) + "\n"


def run(args):
    ref = read(args.file, Format(header=False, columns={"x_mm": 0, "force_N": 1}, x_unit="m", velocity_mm_s=3.0,
                                 sort_x=True))
    scene = Scene()
    base = scene.default_config()
    cfg = replace(base, tissue=replace(base.tissue, tip_law="exponential"))
    out = {"device": sharding.device_name(), "config": vars(args), "command": " ".join(sys.argv),
           "published_ruptures_mm": PUBLISHED_RUPTURES_MM, "samples": len(ref.t_s)}
    out["fits"] = [fit(ref, scene, cfg, seed, args) for seed in args.seeds]
    return finish(args, out, summary_table(out))


def main(argv=None) -> int:
    return run_script("published_curve", parser, run, argv, compile_cache=True)


if __name__ == "__main__":
    sys.exit(main())
