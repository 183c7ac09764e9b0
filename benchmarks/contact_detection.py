"""How well a recording alone places the contact (``axial_jax.data.events.contact_mm``), over noise draws.

For each seed, one insertion of the generator (benchmarks/generator.py, as ``real_tissue.py`` draws it: 2-3
internal layers) recorded ``--draws`` times with the noise of other seeds: the detected onset's error against the
true contact, its mean (a bias) and its spread (what the noise leaves), and the insertion's capsule onset (slope
and curvature), whose flatness sets how sharply the data place it. No model is fitted.

    python benchmarks/contact_detection.py --seeds 0-21 --draws 12 --out results/contact_detection
"""

import sys

import generator
import numpy as np
from arguments import Parser, finish, markdown_table, run_script, seed_list

from axial_jax.data import events
from axial_jax.inputs import positive_int

NOISE_SEED_STRIDE = 1000
"""Draw d of seed s is recorded with the noise of seed s + d × this (draw 0 is real_tissue.py's recording)."""


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=seed_list, default="0-21", help="insertions: 0,2,5-7 (default 0-21)")
    p.add_argument("--draws", type=positive_int, default=12, help="noise draws per insertion (default 12)")
    p.add_argument("--out", metavar="DIR", default="results/contact_detection", help="result directory")
    return p


def one(seed, draws) -> dict:
    ins = generator.draw(seed, layers=2 + seed % 2)
    errors, noise = [], []
    for d in range(draws):
        ref, truth = generator.record(ins, seed + NOISE_SEED_STRIDE * d)
        errors.append(events.contact_mm(ref) - truth["contact_mm"])
        noise.append(truth["noise_std_N"])
    errors = np.asarray(errors)
    return {"seed": seed, "errors_mm": errors.tolist(), "mean_mm": float(errors.mean()), "std_mm": float(errors.std()),
            "within_0_3_mm": int(np.sum(np.abs(errors) <= 0.3)), "draws": draws,
            "capsule_slope_N_per_mm": ins.capsule_linear_N_per_mm, "capsule_curvature_N_per_mm2":
            ins.capsule_quadratic_N_per_mm2, "noise_std_N": float(np.mean(noise)), "band_hz": ins.band_hz,
            "velocity_mm_s": ins.velocity_mm_s}


def summary_table(out) -> str:
    rows = out["seeds"]
    table = markdown_table(
        ("seed", "error, draw 0 (mm)", "mean (mm)", "std (mm)", "within 0.3 mm", "onset slope (N/mm)", "noise (N)",
         "band (Hz)"),
        [(str(r["seed"]), f"{r['errors_mm'][0]:+.3f}", f"{r['mean_mm']:+.3f}", f"{r['std_mm']:.3f}",
          f"{r['within_0_3_mm']}/{r['draws']}", f"{r['capsule_slope_N_per_mm']:.4f}", f"{r['noise_std_N']:.4f}",
          f"{r['band_hz']:.0f}") for r in rows])
    every = np.concatenate([r["errors_mm"] for r in rows])
    return table + (f"\nall draws: RMS {np.sqrt(np.mean(every ** 2)):.3f} mm, mean {every.mean():+.3f} mm, "
                    f"{np.mean(np.abs(every) <= 0.3):.0%} within 0.3 mm, {np.mean(np.abs(every) <= 0.5):.0%} within "
                    "0.5 mm\n")


def run(args):
    out = {"config": vars(args), "command": " ".join(sys.argv), "seeds": [one(s, args.draws) for s in args.seeds]}
    return finish(args, out, summary_table(out))


def main(argv=None) -> int:
    return run_script("contact_detection", parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
