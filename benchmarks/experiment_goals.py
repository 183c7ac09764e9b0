"""Issue 27's CPU goals, timed as a user runs them, against a baseline tree in the same run: whole-process
wall time and peak RSS (``/usr/bin/time -v``) of ``compensate --experiment all --mode
direct,nominal,patient`` on each tissue preset and of the default ``velocity``.

Each job runs on each tree with its own compile cache (under ``--work``), interleaved (baseline, this tree), first cold
(filling the cache) and then warm, the pass that counts (``--passes warm``: warm alone, where the caches
under ``--work`` are warm from an earlier run: the jobs' programs have the same shapes). Prints and saves (result.json + summary.md)
every run's wall time, peak RSS and summary line, and the warm ratios.

    python benchmarks/experiment_goals.py --baseline /path/to/old/tree --out results/experiment_goals
"""

import os
import re
import subprocess
import sys
import time
from pathlib import Path

from arguments import Parser, run_script

from axial_jax.errors import InputError
from axial_jax.output import results

HERE = Path(__file__).resolve().parents[1]
COMPENSATE = ("compensate", "--experiment", "all", "--mode", "direct,nominal,patient")
JOBS = {"compensate_phantom": COMPENSATE + ("--tissue", "phantom"),
        "compensate_pig_kidney": COMPENSATE + ("--tissue", "pig_kidney"),
        "velocity": ("velocity",)}
GOALS = {"compensate_phantom": (60.0, 2.0), "compensate_pig_kidney": (60.0, 2.0), "velocity": (60.0, None)}
"""Each job's goal: (wall s, peak RSS GiB or None)."""


def parser():
    p = Parser(description=__doc__.split("\n\n")[0])
    p.add_argument("--baseline", required=True, metavar="DIR", help="the baseline tree (its axial_jax runs there)")
    p.add_argument("--tree", metavar="DIR", default=str(HERE), help="the tree measured (default this checkout)")
    p.add_argument("--jobs", default=",".join(JOBS), help=f"comma-separated jobs (default {','.join(JOBS)})")
    p.add_argument("--passes", default="cold,warm",
                   help="passes per job and tree (default cold,warm; warm alone where --work's caches are warm)")
    p.add_argument("--python", default=sys.executable, help="the interpreter of both trees (default this one)")
    p.add_argument("--work", metavar="DIR", default="results/experiment_goals.work",
                   help="the runs' compile caches and result directories (kept: a later run starts warm)")
    p.add_argument("--out", metavar="DIR", default="results/experiment_goals", help="result directory")
    return p


def timed(tree: Path, argv, cache: Path, out: Path, python: str) -> dict:
    """One whole process of ``python -m axial_jax ARGV --quiet --out OUT`` in ``tree``: wall s, peak RSS GiB."""
    env = dict(os.environ, PYTHONPATH=str(tree), AXIAL_JAX_CACHE=str(cache))
    command = ["/usr/bin/time", "-v", python, "-m", "axial_jax", *argv, "--quiet", "--out", str(out)]
    start = time.perf_counter()
    done = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", done.stderr)
    lines = [line for line in done.stdout.splitlines() if "->" in line]
    return {"exit": done.returncode, "wall_s": wall, "peak_rss_gib": int(rss.group(1)) / 2**20 if rss else None,
            "summary": lines[-1] if lines else done.stderr.strip().splitlines()[-1:]}


def run(args):
    baseline = Path(args.baseline).resolve()
    if not (baseline / "axial_jax").is_dir():
        raise InputError(f"--baseline {baseline} holds no axial_jax tree")
    jobs = [j.strip() for j in args.jobs.split(",") if j.strip()]
    passes = [p.strip() for p in args.passes.split(",") if p.strip()]
    if not passes or set(passes) - {"cold", "warm"} or "warm" not in passes:
        raise InputError(f"--passes must be cold,warm or warm, got {args.passes!r}")
    unknown = [j for j in jobs if j not in JOBS]
    if unknown or not jobs:
        raise InputError(f"--jobs must name some of {', '.join(JOBS)}, got {args.jobs!r}")
    work = Path(args.work).resolve()
    trees = {"baseline": baseline, "this": Path(args.tree).resolve()}
    rows = []
    for job in jobs:
        for passed in passes:
            for name, tree in trees.items():
                r = timed(tree, JOBS[job], work / "cache" / name, work / "runs" / f"{job}.{name}", args.python)
                rows.append(dict(r, job=job, tree=name, passed=passed))
                print(f"{job} {name} ({passed}): {r['wall_s']:.1f} s, {r['peak_rss_gib']:.2f} GiB, exit "
                      f"{r['exit']}; {r['summary']}", flush=True)
    warm = {(r["job"], r["tree"]): r for r in rows if r["passed"] == "warm"}
    table = ("| job | baseline wall (s) | this wall (s) | ratio | baseline peak RSS (GiB) | this peak RSS (GiB) | "
             "goal |\n|---|---|---|---|---|---|---|\n")
    for job in jobs:
        b, t = warm[job, "baseline"], warm[job, "this"]
        wall, rss = GOALS[job]
        goal = f"≤ {wall:g} s" + (f", ≤ {rss:g} GiB" if rss else "")
        table += (f"| {job} | {b['wall_s']:.1f} | {t['wall_s']:.1f} | {t['wall_s'] / b['wall_s']:.2f} | "
                  f"{b['peak_rss_gib']:.2f} | {t['peak_rss_gib']:.2f} | {goal} |\n")
    summary = {"baseline": str(baseline), "tree": str(trees["this"]), "cpus": os.cpu_count(), "rows": rows,
               "command": " ".join(sys.argv)}
    results.write(args.out, summary, texts={"summary.md": table})
    print(table, end="")
    return summary


def main(argv=None) -> int:
    return run_script("experiment_goals", parser, run, argv)


if __name__ == "__main__":
    sys.exit(main())
