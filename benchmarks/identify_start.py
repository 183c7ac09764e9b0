"""Where the default ``axial-jax identify`` spends its wall time (issue 27: the whole process ≤ 5 s on a
2-core CPU with warm caches).

    python benchmarks/identify_start.py [--out DIR] [--process N [--trees A,B]]

In this process: the library's imports (JAX, MuJoCo), then the command as ``python -m axial_jax`` runs it, and
in it the twin reference (:func:`axial_jax.engines.twin.simulate`), the swarm's compile (overlapped with the
reference, on another thread), the identification (swarm, intervals) and the writes (result.json, history.npz,
fit.csv, figures), each timed by wrapping the function the command calls. With ``--process N``, also N whole
processes of ``python -m axial_jax identify --quiet`` timed from outside (interpreter start and teardown
included). Run it twice: the first run fills the caches (``AXIAL_JAX_CACHE``), the second shows the warm
start.
"""

import argparse
import os
import runpy
import statistics
import subprocess
import sys
import tempfile
import time

START = time.perf_counter()


def _timed(owner, name, phases, label):
    """``owner.name`` wrapped to add its wall time to ``phases[label]``."""
    inner = getattr(owner, name)

    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return inner(*a, **k)
        finally:
            phases[label] = phases.get(label, 0.0) + time.perf_counter() - t

    setattr(owner, name, wrapper)


def in_process(out) -> dict:
    """The default command run here once, its phases' wall times (s)."""
    phases = {}
    t = time.perf_counter()
    from axial_jax.engines import twin
    from axial_jax.identification import driver
    from axial_jax.identification.result import Result

    _timed(twin, "simulate", phases, "twin reference")
    _timed(driver, "compile_ahead", phases, "swarm compile (overlapped)")
    _timed(driver, "identify", phases, "swarm + intervals")
    _timed(Result, "save", phases, "writes + figures")
    phases["imports (the library's)"] = time.perf_counter() - t
    t = time.perf_counter()
    sys.argv = ["axial-jax", "identify", "--quiet", "--out", out]
    try:  # the command as ``python -m axial_jax`` runs it: its public entry, not the command line's modules
        runpy.run_module("axial_jax", run_name="__main__")
    except SystemExit as stop:
        assert not stop.code, stop.code
    phases["command"] = time.perf_counter() - t
    return phases


def whole_processes(n, out, trees=(None,)) -> dict:
    """{tree: wall times (s)} of ``n`` whole processes of the default command in each of ``trees`` (a source tree put
    first on ``PYTHONPATH``; None: the installed package), the trees interleaved (A, B, A, B, ...)."""
    times = {tree: [] for tree in trees}
    for _ in range(n):
        for tree in trees:
            env = dict(os.environ) if tree is None else {**os.environ, "PYTHONPATH": os.path.abspath(tree)}
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "axial_jax", "identify", "--quiet", "--out", out], check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
            times[tree].append(time.perf_counter() - t)
    return times


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=None, help="result directory (default: a temporary one)")
    p.add_argument("--process", type=int, default=0, help="also time N whole processes")
    p.add_argument("--trees", default=None,
                   help="comma-separated source trees (e.g. `git archive` copies) whose whole processes --process "
                        "times, interleaved (default: the installed package)")
    args = p.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="identify_start_")
    phases = in_process(out)
    print(f"cache: {os.environ.get('AXIAL_JAX_CACHE', '(default ~/.cache/axial_jax/jax)')!r}")
    for name, s in phases.items():
        print(f"  {name:28s} {s:6.2f} s")
    print(f"  {'in-process total':28s} {time.perf_counter() - START:6.2f} s")
    if args.process:
        trees = args.trees.split(",") if args.trees else [None]
        for tree, times in whole_processes(args.process, out, trees).items():
            print(f"whole processes{'' if tree is None else ' of ' + tree}: " + ", ".join(f"{s:.2f}" for s in times)
                  + f" s (median {statistics.median(times):.2f}, min {min(times):.2f})")


if __name__ == "__main__":
    main()
