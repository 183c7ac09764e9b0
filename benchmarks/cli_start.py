"""How long the command line takes to answer what needs no computation (issue 27: at once, without importing JAX):
``--help`` and ``--version``, each command's ``--help``, and bad command lines refused before any work.

    python benchmarks/cli_start.py [--runs N] [--trees A,B]

Each command line runs as N whole processes of ``python -m axial_jax`` (interpreter start and teardown included),
in each of the source trees (put first on ``PYTHONPATH``; default: the installed package), the trees interleaved
(A, B, A, B, ...); printed: each line's median wall time per tree and its exit status.
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

COMMAND_LINES = (
    ["--help"], ["--version"],
    ["identify", "--help"], ["compensate", "--help"], ["velocity", "--help"], ["simulate", "--help"],
    ["landscape", "--help"], ["report", "--help"],
    ["identify", "--particles", "0"],
    ["identify", "--reference", "missing.csv"],
    ["compensate", "--tissue", "liver"],
    ["simulate", "--noise", "-1", "--out", "x.csv"],
)
"""What is timed: the answers that need no computation, and refusals of an argument's kind or a missing input."""


def timed(argv, tree, cwd) -> tuple:
    """(wall time in s, exit status) of one whole process ``python -m axial_jax ARGV``."""
    env = dict(os.environ) if tree is None else {**os.environ, "PYTHONPATH": os.path.abspath(tree)}
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "axial_jax", *argv], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL, env=env, cwd=cwd)
    return time.perf_counter() - t, proc.returncode


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=5, help="whole processes per command line and tree (default 5)")
    p.add_argument("--trees", default=None, metavar="A,B",
                   help="source trees to compare, comma-separated (default: the installed package)")
    args = p.parse_args()
    trees = args.trees.split(",") if args.trees else [None]
    with tempfile.TemporaryDirectory() as cwd:  # no file of the user's is touched; missing.csv is missing
        for tree in trees:
            timed(["--version"], tree, cwd)  # the interpreter's and the tree's bytecode caches, filled
        names = [t or "installed" for t in trees]
        print("| command line | " + " | ".join(f"{n}: median s (status)" for n in names) + " |")
        print("|---|" + "---|" * len(trees))
        for argv in COMMAND_LINES:
            runs = {tree: [] for tree in trees}
            for _ in range(args.runs):
                for tree in trees:
                    runs[tree].append(timed(argv, tree, cwd))
            cells = [f"{statistics.median(w for w, _ in runs[t]):.2f} ({runs[t][0][1]})" for t in trees]
            print(f"| `axial-jax {' '.join(argv)}` | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
