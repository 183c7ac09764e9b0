"""``axial-jax velocity``: the puncture-velocity study (paper Figs. 10-12), on the twin or on measured data."""

import argparse
import time
from pathlib import Path

import numpy as np

from axial_jax import cspso, drive, plots, results, rollout, sharding
from axial_jax import velocity as velocity_lib
from axial_jax.commands import common
from axial_jax.errors import InputError

PAPER = {"optimal_velocity_mm_s": [12.2, 12.6], "chosen_velocity_mm_s": 12.3, "r2": 0.9879,
         "coarse": "deviation falls from 2 to 10 mm/s and rises from 10 to 30 mm/s"}

FLAGS = {"depth": "depth_mm", "degree": "degree", "seed": "seed", "groups": "groups", "runs": "runs",
         "searches": "searches"}

SECTIONS = {"study", "variability", "cspso", "tissue", "friction", "drive"}


def register(sub):
    p = sub.add_parser("velocity", help="optimal insertion velocity: sweeps, polynomial fit, CS-PSO, surface",
                       description="The puncture-velocity study: direct punctures at the coarse velocities "
                       "(2-30 mm/s) and the fine sweep (10-15 mm/s, groups x runs), a polynomial fit f(v) of "
                       "the axial deviation (mm) against velocity (mm/s) with its R², its minimum by CS-PSO, "
                       "and the depth-velocity surface over 54-60 mm. With --data, the fit and the minimum "
                       "of measured data instead.")
    p.add_argument("--depth", type=float, default=None, metavar="MM",
                   help="depth of the coarse and fine sweeps, mm (default 50)")
    p.add_argument("--data", metavar="FILE.csv", default=None,
                   help="measured data: header velocity_mm_s,deviation_mm, one row per run "
                        "(repeated velocities allowed); skips the twin")
    p.add_argument("--degree", type=common.positive_int, default=None,
                   help="degree of the fitted polynomial f(v) (default 3)")
    p.add_argument("--groups", type=common.positive_int, default=None,
                   help="fine-sweep velocities over 10-15 mm/s (default 50)")
    p.add_argument("--runs", type=common.positive_int, default=None,
                   help="runs per velocity, each its own seeded trial (default 5)")
    p.add_argument("--searches", type=common.positive_int, default=None,
                   help="independent CS-PSO minimisations of each f(v) (default 10)")
    p.add_argument("--surface", action=argparse.BooleanOptionalAction, default=True,
                   help="the depth-velocity surface over 54-60 mm (default on; --no-surface skips it)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the trials and the searches, 0 to 2**32 - 1 (default 0)")
    common.add_scene(p)
    p.add_argument("--out", metavar="DIR", default="results/velocity",
                   help="result directory (default results/velocity)")
    p.set_defaults(func=run)


def configure(args, toml) -> velocity_lib.Study:
    """The study from TOML ([study], [variability], [cspso]), then flags."""
    for key, value in toml.items():
        if not isinstance(value, dict):
            raise InputError(f"unexpected top-level config key {key!r} (known sections: {', '.join(sorted(SECTIONS))})")
        if key not in SECTIONS:
            raise InputError(f"unknown config section [{key}] (known: {', '.join(sorted(SECTIONS))})")
    base = velocity_lib.Study()
    variability = common.build(velocity_lib.Variability, base.variability, toml.get("variability", {}),
                               "variability")
    search = common.build(cspso.CSPSOConfig, base.cspso, toml.get("cspso", {}), "cspso")
    study = common.build(velocity_lib.Study, base, toml.get("study", {}), "study")
    values = common.overrides(args, FLAGS)
    if not args.surface:
        values["surface_depths_mm"] = ()
    study = common.build(velocity_lib.Study, study, dict(values, variability=variability, cspso=search), "study")
    if not 0 <= study.seed < 2**32:
        raise InputError(f"--seed must be in [0, 2**32), got {study.seed}")
    return study


def check_study(scene, study):
    """Refuse, before any work, sweeps beyond the feed's reach or the rig's velocity, or too large a batch."""
    deepest = max((study.depth_mm, *study.surface_depths_mm))
    for depth_mm, velocities, n in ((study.depth_mm, study.coarse_mm_s, len(study.coarse_mm_s)),
                                    (deepest, study.fine_range_mm_s, study.groups)):
        protocols = [drive.Protocol(depth_mm, v, rotation=False, dwell_s=study.dwell_s) for v in velocities]
        drive.check_reach(protocols[0], scene.gap_mm, tuple(v * 1e3 for v in scene.feed_range))
        steps = max(drive.steps(p, scene.gap_mm, scene.dt) for p in protocols)
        sharding.check_batch(n * study.runs, sharding.rollout_bytes(scene.model, steps))


def _sweep(s):
    return {"velocity_mm_s": s.velocity_mm_s, "deviation_mm": s.deviation_mm, "std_mm": s.std_mm,
            "runs_mm": s.runs_mm}


def _fit(f):
    return {"degree": f.degree, "coefficients": f.coefficients,
            "coefficients_order": "highest power first; f(v) in mm with v in mm/s",
            "r2": f.r2, "velocity_range_mm_s": f.domain}


def _optimum(o):
    return {"optimal_velocity_mm_s": o.velocity_mm_s, "optimal_deviation_mm": o.deviation_mm,
            "optimal_velocity_std_mm_s": o.velocity_std_mm_s, "searches_velocity_mm_s": o.searches_mm_s,
            "grid_optimal_velocity_mm_s": o.grid_velocity_mm_s}


def run(args):
    toml = common.load_toml(args.config)
    study = configure(args, toml)
    start = time.time()
    if args.data is not None:
        v, d = velocity_lib.read_csv(args.data)
        fine, fit, best = velocity_lib.analyse(v, d, study.degree, study.cspso, study.seed, study.searches)
        out = {"source": {"file": str(Path(args.data).resolve()), "rows": len(v)}, "coarse": None,
               "fine": _sweep(fine), "fit": _fit(fit), **_optimum(best), "surface": None}
        coarse = surface = None
    else:
        scene, scene_cfg = common.scene_and_config(args, toml)
        check_study(scene, study)
        engine = rollout.MjxEngine(scene, scene_cfg.drive)
        r = velocity_lib.run(engine, scene, scene_cfg, study)
        coarse, fine, fit, best = r.coarse, r.fine, r.fit, r.optimum
        surface = r if r.surface else None
        out = {"source": {"twin": {"depth_mm": study.depth_mm, "scene": str(scene.path), "config": scene_cfg}},
               "coarse": _sweep(coarse), "fine": _sweep(fine), "fit": _fit(fit), **_optimum(best),
               "surface": _surface(r) if surface else None, "device": results.device()}
    out.update(wall_s=time.time() - start, study=study, paper=PAPER)
    figures = {"velocity_fine.png": _figure_fine(fine, fit, best)}
    if coarse is not None:
        figures["velocity_coarse.png"] = _figure_coarse(coarse, study.depth_mm)
    if surface is not None:
        figures["velocity_surface.png"] = _figure_surface(surface)
    results.write(args.out, out, figures=figures)
    plots.close(figures)
    print(f"optimal velocity {best.velocity_mm_s:.3f} mm/s (std {best.velocity_std_mm_s:.3f} over "
          f"{len(best.searches_mm_s)} searches), deviation {best.deviation_mm:.4f} mm, fit degree {fit.degree} "
          f"R² {fit.r2:.4f}, {out['wall_s']:.1f} s -> {args.out}/result.json")
    return 0


def _surface(r):
    sweeps = [s for s, _, _ in r.surface]
    return {"depth_mm": r.surface_depths_mm, "velocity_mm_s": sweeps[0].velocity_mm_s,
            "deviation_mm": np.stack([s.deviation_mm for s in sweeps]),
            "optimal_velocity_mm_s": [o.velocity_mm_s for _, _, o in r.surface],
            "optimal_deviation_mm": [o.deviation_mm for _, _, o in r.surface],
            "r2": [f.r2 for _, f, _ in r.surface],
            "coefficients": [f.coefficients for _, f, _ in r.surface]}


def _figure_coarse(sweep, depth_mm):
    """Deviation against velocity, mean ± std of the runs (Fig. 10)."""
    fig, ax = plots.plt.subplots(figsize=(6, 4))
    ax.errorbar(sweep.velocity_mm_s, sweep.deviation_mm, yerr=sweep.std_mm, marker="o", capsize=3)
    ax.set_xlabel("puncture velocity (mm/s)")
    ax.set_ylabel("axial deviation (mm)")
    ax.set_title(f"Influence of puncture velocity, direct puncture to {depth_mm:g} mm")
    ax.grid(True, alpha=0.3)
    return fig


def _figure_fine(sweep, fit, best):
    """(a) the fine sweep's group means, (b) the fitted f(v) and its minimum (Fig. 11)."""
    fig, (a, b) = plots.plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    a.plot(sweep.velocity_mm_s, sweep.deviation_mm, "o-", ms=3, lw=0.8)
    a.set_title("(a) group means")
    v = np.linspace(*fit.domain, 400)
    b.plot(sweep.velocity_mm_s, sweep.deviation_mm, "o", ms=3, alpha=0.5, label="group means")
    b.plot(v, fit(v), lw=1.5, label=f"degree-{fit.degree} fit, R² = {fit.r2:.4f}")
    b.plot([best.velocity_mm_s], [best.deviation_mm], "r*", ms=12,
           label=f"CS-PSO minimum {best.velocity_mm_s:.2f} mm/s")
    b.set_title("(b) fitted f(v)")
    b.legend(loc="best")
    for ax in (a, b):
        ax.set_xlabel("puncture velocity (mm/s)")
        ax.grid(True, alpha=0.3)
    a.set_ylabel("axial deviation (mm)")
    return fig


def _figure_surface(r):
    """The fitted deviation over depth and velocity, with each depth's optimum (Fig. 12)."""
    fig = plots.plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    v = np.linspace(*r.surface[0][1].domain, 60)
    depth = np.asarray(r.surface_depths_mm)
    dev = np.stack([f(v) for _, f, _ in r.surface])
    V, D = np.meshgrid(v, depth)
    ax.plot_surface(V, D, dev, cmap="viridis", alpha=0.8)
    ax.plot([o.velocity_mm_s for _, _, o in r.surface], depth, [o.deviation_mm for _, _, o in r.surface],
            "r*-", ms=8, label="optimum per depth")
    ax.set_xlabel("velocity (mm/s)")
    ax.set_ylabel("depth (mm)")
    ax.set_zlabel("axial deviation (mm)")
    ax.set_title("Puncture depth-velocity surface")
    ax.legend(loc="upper left")
    return fig
