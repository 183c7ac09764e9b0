"""Issue 25's goals on recordings from a model that is not ours (benchmarks/generator.py), with their truth.

For each seed: an insertion with 2-3 internal layers (Okamura's quadratic capsule, cutting and Karnopp friction,
layers of their own stiffness, coloured noise, irregular sampling, quantisation, tare, unknown contact):

* ``whole``: the whole curve identified as a user would (``--set tip_law=exponential --layers auto``; ``--tip-law``
  quadratic for Okamura's law), the
  free set k, tip stiffness and stiffening, puncture and cutting forces, friction scale, contact and tare, no
  ``--bounds``, the command line's recording defaults): force R², RMS against the true noise, each detected
  rupture's depth below the surface against the truth (the detected contact's error is in it) and its recorded x,
  the noise estimate against the true noise, wall time;
* ``before``: the same recording cut before its first internal rupture, identified with no ``--layers``;
* ``joint``: three recordings of one tissue (different contact, tare and velocity) fitted jointly with the same free
  set (their speeds free the friction's velocity dependence as well under LuGre, as a user's would), each
  one's R² and contact error: the fitted contact's, the part of it not shared with the first recording's (a
  tissue law's shift moves every contact alike) and the detected onset's.

    python benchmarks/real_tissue.py --seeds 0,1,2,3,4 --out results/real_tissue
"""

import dataclasses
import sys
import time
import warnings

import generator
from arguments import Parser, finish, run_script, seed_list

from axial_jax.data import events
from axial_jax.data.reference import Reference
from axial_jax.engines import sharding
from axial_jax.errors import InputError
from axial_jax.identification import detected
from axial_jax.identification import driver as identify_lib
from axial_jax.identification.config import RECORDING_OBJECTIVE, RECORDING_PRESLIDING_MM, IdentifyConfig
from axial_jax.inputs import positive_int, positive_or
from axial_jax.model.scene import Scene
from axial_jax.optim import pattern, pso

FREE = ("k_N_per_mm", "tip_stiffness_N_per_mm", "tip_stiffening_per_mm", "puncture_force_N", "cutting_force_N",
        "friction_scale", "contact_mm", "force_bias_N")
"""The whole-curve free set (force-only recordings: c is not among them)."""


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=seed_list, default="0-4", help="seeds, one insertion each: 0,2,5-7 (default 0-4)")
    p.add_argument("--swarms", type=positive_int, default=4, help="swarms per fit (default 4, the CLI's)")
    p.add_argument("--particles", type=positive_int, default=100, help="particles per swarm (default 100)")
    p.add_argument("--iterations", type=positive_int, default=100, help="iteration cap (default 100)")
    p.add_argument("--tip-law", choices=("exponential", "quadratic"), default="exponential",
                   help="the capsule's and layers' loading law fitted (default exponential, the issue's)")
    p.add_argument("--friction", choices=("lugre", "coulomb"), default="lugre",
                   help="the friction law fitted (default lugre, the scene's: velocity-dependent; coulomb: Fs = Fc "
                        "= the scene's Fc, no viscous term, as the generator's)")
    p.add_argument("--objective", choices=("itae", "iae", "ise"), default=RECORDING_OBJECTIVE,
                   help=f"the fitness (default {RECORDING_OBJECTIVE}, the command line's on recordings)")
    add_presliding(p)
    add_refine(p)
    p.add_argument("--parts", default="whole,before,joint", help="which fits (default whole,before,joint)")
    p.add_argument("--out", metavar="DIR", default="results/real_tissue", help="result directory")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return p


def add_presliding(p):
    """The ``--presliding`` flag of the fits on recordings."""
    p.add_argument("--presliding", type=positive_or("scene", "a travel in mm > 0"), default=RECORDING_PRESLIDING_MM,
                   metavar="MM",
                   help=f"LuGre's presliding travel Fs/σ0 fitted with, mm (default {RECORDING_PRESLIDING_MM}, the "
                        f"command line's on recordings; 'scene': the scene's σ0, 2.3 mm at its friction)")


def add_refine(p):
    """The ``--refine-rounds`` flag of the fits on recordings."""
    rounds = pattern.PatternConfig().rounds
    p.add_argument("--refine-rounds", type=lambda text: 0 if text.strip() == "0" else positive_int(text),
                   default=rounds, metavar="N",
                   help=f"rounds of the least-squares finish after the swarms (default {rounds}, the command line's on "
                        f"recordings; 0: none)")


def _identify(refs, scene, cfg, args, layers=None, joint=False, fit=FREE, seed=0):
    """(result, wall s) of one fit as the command line makes it on recordings (:meth:`IdentifyConfig.recording`:
    the start read from the recordings, several swarms, restarts; a slow insertion in coarser steps, as
    ``--timestep-ms auto``), its swarms from ``seed``."""
    scene = scene.with_timestep(detected.timestep_s(refs, scene.dt))
    config = IdentifyConfig.recording(
        pso=pso.PSOConfig(n_particles=args.particles, max_iterations=args.iterations, fit_target=0.0,
                          stall_iterations=15),
        fit=fit, repeats=args.swarms, joint=joint, layers=layers, force_only_objective=args.objective, seed=seed,
        force_only_presliding_mm=args.presliding,
        refine=pattern.PatternConfig(rounds=args.refine_rounds) if args.refine_rounds > 0 else None)
    started = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # they are the result's
        result = identify_lib.identify(refs if joint else refs[0], scene, cfg, config, progress=not args.quiet)
    return result, time.perf_counter() - started


def _fit(result, row=0) -> dict:
    fit = result.fits[row]
    return {"force_r2": fit["force_r2"], "force_rms_N": fit["force_rms_N"]}


def fitted_contact_error(result, truth) -> float:
    """The fitted contact's error against the truth, signed (mm): where the twin's law draws the rise from."""
    return float(result.row_best(0)[result.names.index("contact_mm")]) - truth["contact_mm"]


def nearest(found, true) -> list:
    """Each true value's distance to the nearest found one (infinite where none was found)."""
    return [min((abs(f - t) for f in found), default=float("inf")) for t in true]


def whole(seed, scene, cfg, args) -> dict:
    ins = generator.draw(seed, layers=2 + seed % 2)
    ref, truth = generator.record(ins, seed)
    result, wall = _identify([ref], scene, cfg, args, layers="auto")
    true_depths = [layer["depth_mm"] for layer in truth["layers"]]
    found = [layer["depth_mm"] for layer in result.context["layers_detected"]]
    errors = nearest(found, true_depths)
    x_errors = nearest([layer["x_mm"] for layer in result.context["layers_detected"]],
                        [layer["x_mm"] for layer in truth["layers"]])
    fit = _fit(result)
    return {"seed": seed, **fit, "rms_over_true_noise": fit["force_rms_N"] / truth["noise_std_N"],
            "noise_estimate_over_true": events.noise_std(ref) / truth["noise_std_N"],
            "true_depths_mm": true_depths, "detected_depths_mm": found, "depth_errors_mm": errors,
            "x_errors_mm": x_errors,
            "contact_error_mm": abs(result.context["contact_detected_mm"] - truth["contact_mm"]),
            "fitted_contact_error_mm": fitted_contact_error(result, truth), "wall_s": wall,
            "stop_reasons": result.stop_counts(), "agreement": result.agreement(0), "warnings": result.warnings}


def before(seed, scene, cfg, args) -> dict:
    ins = generator.draw(seed, layers=2 + seed % 2)
    ref, truth = generator.record(ins, seed)
    first = min(layer.onset_mm for layer in ins.layers) + ins.contact_mm
    keep = ref.x_mm < first
    cut = Reference(ref.t_s[keep], ref.x_mm[keep], ref.force_N[keep])
    result, wall = _identify([cut], scene, cfg, args)
    return {"seed": seed, **_fit(result), "samples": int(keep.sum()), "cut_at_x_mm": first, "wall_s": wall,
            "contact_error_mm": abs(result.context["contact_detected_mm"] - truth["contact_mm"]),
            "stop_reasons": result.stop_counts()}


def joint(seed, scene, cfg, args) -> dict:
    base = generator.draw(seed, layers=0)
    rigs = ((6.0, 0.02, 3.0), (9.0, 0.08, 5.0), (12.0, -0.03, 8.0))  # contact mm, tare N, velocity mm/s
    pairs = [generator.record(dataclasses.replace(base, contact_mm=c, tare_N=tare, velocity_mm_s=v), seed + i)
             for i, (c, tare, v) in enumerate(rigs)]
    refs = [ref for ref, _ in pairs]
    result, wall = _identify(refs, scene, cfg, args, joint=True)  # their speeds free the friction's shape too
    best = result.row_best(0)
    contacts = [float(best[result.names.index(f"contact_mm[{i + 1}]")]) for i in range(len(refs))]
    shift = [c - truth["contact_mm"] for c, (_, truth) in zip(contacts, pairs)]  # fitted less true, signed
    detected = result.context["contact_detected_mm"]
    return {"seed": seed, "recordings": [dict(_fit(result, i), contact_error_mm=abs(shift[i]),
                                              relative_contact_error_mm=abs(shift[i] - shift[0]),
                                              detected_contact_error_mm=abs(detected[i] - truth["contact_mm"]))
                                         for i, (_, truth) in enumerate(pairs)], "wall_s": wall}


PARTS = {"whole": whole, "before": before, "joint": joint}


def summary_table(out) -> str:
    lines = [f"device: {out['device']}", ""]
    for row in out.get("whole", []):
        lines.append(f"whole seed {row['seed']}: R² {row['force_r2']:.4f}, RMS/noise {row['rms_over_true_noise']:.2f}, "
                     f"depth errors {', '.join(f'{e:.2f}' for e in row['depth_errors_mm'])} mm (x: "
                     f"{', '.join(f'{e:.2f}' for e in row['x_errors_mm'])} mm), noise estimate "
                     f"×{row['noise_estimate_over_true']:.2f}, fitted contact {row['fitted_contact_error_mm']:+.2f} mm, "
                     f"{row['wall_s']:.1f} s")
    for row in out.get("before", []):
        lines.append(f"before seed {row['seed']}: R² {row['force_r2']:.4f}, {row['wall_s']:.1f} s")
    for row in out.get("joint", []):
        lines.append(f"joint seed {row['seed']}: " + "; ".join(
            f"R² {r['force_r2']:.4f}, contact error {r['contact_error_mm']:.3f} mm (relative to the first "
            f"{r['relative_contact_error_mm']:.3f}, detected {r['detected_contact_error_mm']:.3f})"
            for r in row["recordings"])
            + f", {row['wall_s']:.1f} s")
    return "\n".join(lines) + "\n"


def run(args):
    parts = args.parts.split(",")
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise InputError(f"--parts: unknown {', '.join(unknown)} (known: {', '.join(PARTS)})")
    scene = Scene()
    base = scene.default_config()
    friction = base.friction if args.friction == "lugre" else dataclasses.replace(
        base.friction, model="coulomb", static_N_per_mm=base.friction.coulomb_N_per_mm)
    cfg = dataclasses.replace(base, tissue=dataclasses.replace(base.tissue, tip_law=args.tip_law), friction=friction)
    out = {"device": sharding.device_name(), "config": vars(args), "command": " ".join(sys.argv)}
    for part in parts:
        out[part] = [PARTS[part](seed, scene, cfg, args) for seed in args.seeds]
    return finish(args, out, summary_table(out))


def main(argv=None) -> int:
    return run_script("real_tissue", parser, run, argv, compile_cache=True)


if __name__ == "__main__":
    sys.exit(main())
