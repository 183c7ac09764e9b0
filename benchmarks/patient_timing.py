"""Wall time of one patient's identification and plan between two needles (issue 13's goal: ≤ 10 s on
one GPU, ≤ 60 s on a 2-core CPU).

A one-patient cohort of a tissue preset: its first needle is punctured directly on the servo twin (the
exact servo engine) at each depth and recorded through the rig's sensors, then identified from that recording alone
(patient mode's swarm, stall stop, and the intervals that decide the fallback), and its correction
velocity planned on the identified twin, exactly as ``axial-jax compensate --mode patient`` does.
Prints and saves (result.json + summary.md) each depth's identification and plan wall times (first
call, compile included, and a second call), the identified k and c beside the patient's truth.

    python benchmarks/patient_timing.py --out results/patient_timing
"""

import sys
import time

import numpy as np
from arguments import Parser, finish, markdown_table, run_script

from axial_jax.control import compensation, experiments, patients, planning, punctures
from axial_jax.control import trials as trials_lib
from axial_jax.engines import choice, sharding
from axial_jax.errors import InputError
from axial_jax.inputs import positive_int
from axial_jax.model import drive
from axial_jax.model.scene import Scene


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tissue", choices=tuple(trials_lib.PRESETS), default="phantom",
                   help="tissue preset the patient is drawn from (default phantom)")
    p.add_argument("--depths", default="30,50,80", help="puncture depths, mm, comma-separated (default 30,50,80)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the patient (default 0)")
    p.add_argument("--repeats", type=positive_int, default=2, help="calls per depth (default 2: cold, warm)")
    p.add_argument("--out", metavar="DIR", default="results/patient_timing", help="result directory")
    return p


def run(args):
    try:
        depths = [float(v) for v in args.depths.split(",")]
    except ValueError:
        raise InputError(f"--depths must be comma-separated numbers (mm), got {args.depths!r}") from None
    scene = Scene()
    cfg = scene.default_config()
    engine = choice.servo_engine("auto", scene, cfg.drive)
    trial_config = trials_lib.TrialConfig(tissue=args.tissue, seed=args.seed)
    cohort = patients.Cohort(patients=1, needles=2)
    needles = patients.draw_cohort(trial_config, cohort)
    twin = punctures.Twin(engine, scene, cfg, compensation.Compensation(2.165, 0.754))
    rows = []
    for depth_mm in depths:
        experiment = experiments.Depth(depths_mm=(depth_mm,))
        protocol = drive.Protocol(depth_mm, experiment.velocity_mm_s, experiment.rotation,
                                  dwell_s=experiment.dwell_s)
        planned = punctures.schedule(scene, protocol, (depth_mm,))
        for call in range(args.repeats):
            start = time.perf_counter()
            _, _, records, batches = patients.identify_patients(twin, trial_config, cohort, needles, planned)
            _, plan = planning.plan_patients(twin, cohort, records, planned)
            wall = time.perf_counter() - start
            p, b = records[0], batches[0]
            row = {"depth_mm": depth_mm, "call": call, "identification_s": b["wall_s"],
                   "swarm_s": b["swarm_wall_s"], "compile_s": b["compile_s"], "plan_s": plan["wall_s"],
                   "between_needles_s": b["wall_s"] + plan["wall_s"], "with_recording_s": wall,
                   "iterations": int(np.max(b["iterations"])), "patient": p}
            print({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items() if k != "patient"},
                  flush=True)
            rows.append(row)
    out = {"device": sharding.device_name(), "tissue": args.tissue, "seed": args.seed, "rows": rows,
           "command": " ".join(sys.argv)}
    table = f"{out['device']}; {args.tissue}, seed {args.seed}\n\n" + markdown_table(
        ["depth (mm)", "call", "identification (s)", "swarm + compile (s)", "compile (s)", "iterations", "plan (s)",
         "between needles (s)", "planned velocity (mm/s)"],
        [[f"{r['depth_mm']:g}", str(r["call"]), f"{r['identification_s']:.2f}", f"{r['swarm_s']:.2f}",
          f"{r['compile_s']:.2f}", str(r["iterations"]), f"{r['plan_s']:.2f}", f"{r['between_needles_s']:.2f}",
          f"{r['patient']['correction_velocity_mm_s']:g}"] for r in rows])
    return finish(args, out, table)


def main(argv=None) -> int:
    return run_script("patient_timing", parser, run, argv, compile_cache=True)


if __name__ == "__main__":
    sys.exit(main())
