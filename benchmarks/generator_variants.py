"""Recordings unlike real_tissue.py's draws, fitted as a user would: slow and fast insertions, more and less noise,
one layer, coarse and fine sampling (benchmarks/generator.py's model, one field overridden each), a stop during the
insertion and a force sensor's spikes.

Each variant's recording is written as a CSV and fitted by the README's layered command (``axial-jax identify
--set tip_law=exponential --layers auto`` and the issue's free set, ``--quiet``) in its own process: force R², RMS
against the true noise, the noise estimate against it, each rupture's depth error, the detected contact's error and
the command's wall time.

    python benchmarks/generator_variants.py --out results/generator_variants
    python benchmarks/generator_variants.py --variants fast15,rate100 --out results/variants
"""

import json
import subprocess
import sys
import time
from pathlib import Path

import generator
from arguments import Parser, finish, markdown_table, run_script
from real_tissue import FREE, nearest

from axial_jax.errors import InputError

VARIANTS = {
    "slow1": dict(seed=40, layers=2, velocity_mm_s=1.0),
    "fast15": dict(seed=41, layers=3, velocity_mm_s=15.0),
    "noisy": dict(seed=42, layers=2, coloured_noise_N=0.05, white_noise_N=0.02),
    "quiet": dict(seed=43, layers=3, coloured_noise_N=0.002, white_noise_N=0.001),
    "onelayer": dict(seed=44, layers=1),
    "rate100": dict(seed=45, layers=2, rate_hz=(100.0, 120.0)),
    "rate5k": dict(seed=46, layers=2, rate_hz=(4000.0, 6000.0)),
    "stop": dict(seed=9, layers=3, edit="stop"),
    "spikes": dict(seed=9, layers=3, edit="spikes"),
}
"""Each variant: the generator's seed and layers, the :class:`generator.Insertion` fields it overrides, and the
edit of its recording (:data:`EDITS`) where it has one."""

EDITS = {"stop": lambda ref: generator.stopped(ref)[0], "spikes": generator.spiked}
"""What a rig adds to a recording: the needle stopped 2 s during the insertion, a force sensor's spikes."""


def variant_list(text) -> list:
    """argparse type: comma-separated names of :data:`VARIANTS`."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in VARIANTS]
    if unknown or not names:
        raise InputError(f"variants must be among {', '.join(VARIANTS)}, got {text!r}")
    return names


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variants", type=variant_list, default=list(VARIANTS),
                   help=f"comma-separated variants (default all: {','.join(VARIANTS)})")
    p.add_argument("--out", metavar="DIR", default="results/generator_variants",
                   help="result directory (the recordings and each fit beside it, in DIR.work)")
    return p


def one(name, folder) -> dict:
    fields = dict(VARIANTS[name])
    seed, layers, edit = fields.pop("seed"), fields.pop("layers"), fields.pop("edit", None)
    ref, truth = generator.record(generator.draw(seed, layers, **fields), seed)
    ref = EDITS[edit](ref) if edit else ref
    csv = folder / f"{name}.csv"
    csv.write_text(ref.to_csv())
    started = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "axial_jax", "identify", "--reference", str(csv), "--set",
                           "tip_law=exponential", "--layers", "auto", "--fit", ",".join(FREE), "--quiet",
                           "--out", str(folder / name)], capture_output=True, text=True)
    wall = time.perf_counter() - started
    if proc.returncode:
        raise InputError(f"variant {name}: the command failed: {proc.stderr.strip().splitlines()[-1:]}")
    r = json.loads((folder / name / "result.json").read_text())
    found = [layer["depth_mm"] for layer in r["layers_detected"]]
    true = [layer["depth_mm"] for layer in truth["layers"]]
    return {"variant": name, "samples": len(ref.t_s), "force_r2": r["fit"]["force_r2"],
            "rms_over_true_noise": r["fit"]["force_rms_N"] / truth["noise_std_N"],
            "noise_estimate_over_true": r["noise_std"]["force_N"] / truth["noise_std_N"],
            "depth_errors_mm": nearest(found, true),
            "contact_error_mm": r["contact_detected_mm"] - truth["contact_mm"], "wall_s": wall}


def run(args):
    folder = Path(args.out + ".work")
    folder.mkdir(parents=True, exist_ok=True)
    rows = [one(name, folder) for name in args.variants]
    table = markdown_table(
        ("variant", "samples", "force R²", "RMS / true noise", "noise estimate / true", "depth errors (mm)",
         "contact error (mm)", "wall (s)"),
        [(r["variant"], str(r["samples"]), f"{r['force_r2']:.5f}", f"{r['rms_over_true_noise']:.2f}",
          f"{r['noise_estimate_over_true']:.2f}", ", ".join(f"{e:.2f}" for e in r["depth_errors_mm"]),
          f"{r['contact_error_mm']:+.3f}", f"{r['wall_s']:.1f}") for r in rows])
    out = {"config": {**vars(args), "variants": {n: VARIANTS[n] for n in args.variants}},
           "command": " ".join(sys.argv), "variants": rows}
    return finish(args, out, table)


def main(argv=None) -> int:
    return run_script("generator_variants", parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
