"""What the benchmark scripts share: bad input is an InputError (one line, exit 2), counts are positive, a
job sized for a GPU says up front how long it takes on a CPU, and a run ends in one result directory with its
summary table."""

import argparse
import sys

from axial_jax.errors import InputError


class Parser(argparse.ArgumentParser):
    """An argument parser whose bad input raises :class:`InputError` (each script's ``main`` prints it)."""

    def error(self, message):
        raise InputError(message)


CPU_STEPS_PER_S = {"mjx": 0.17e6, "reduced": 25e6, "native": 0.25e6}
"""Rollout-steps/s of each engine on the 2-core development CPU (benchmarks/RESULTS.md, batch 100-1,500)."""


def cpu_estimate(name: str, steps_by_engine: dict, what: str) -> str | None:
    """On a CPU, a line saying how long ``what`` (``steps_by_engine``: rollout-steps per engine) is expected
    to take there; None on an accelerator or when it is expected to take under a minute."""
    import jax

    if jax.default_backend() != "cpu":
        return None
    seconds = sum(n / CPU_STEPS_PER_S[engine] for engine, n in steps_by_engine.items())
    if seconds < 60:
        return None
    hours = f" ({seconds / 3600:.0f} h)" if seconds >= 7200 else ""
    return (f"{name}: running on the CPU a job sized for a GPU ({what}): expect up to about {seconds / 60:.0f} "
            f"min{hours} at "
            f"the 2-core CPU's rollout-steps/s ({', '.join(f'{e} {CPU_STEPS_PER_S[e] / 1e6:g} M' for e in steps_by_engine)}), "
            f"plus the compiles")


def positive_ints(text):
    """argparse type: comma-separated integers >= 1 (batch sizes, unrolls)."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}")
    return values


def seed_list(text):
    """argparse type: seeds as comma-separated integers >= 0 or ranges A-B (``0,2,5-7``)."""
    seeds = []
    for item in text.split(","):
        lo, dash, hi = item.strip().partition("-")
        if not (lo.isdigit() and (not dash or hi.isdigit())) or (dash and int(hi) < int(lo)):
            raise argparse.ArgumentTypeError(f"expected seeds such as 0,2,5-7, got {text!r}")
        seeds.extend(range(int(lo), int(hi if dash else lo) + 1))
    return seeds


def run_script(name: str, parser, run, argv=None, compile_cache=False) -> int:
    """A script's ``main``: parse ``argv``, optionally turn on the shared compile cache, ``run``; bad
    input is one line ``NAME: error: ...`` on stderr and exit status 2."""
    try:
        args = parser().parse_args(argv)
        if compile_cache:
            from axial_jax.cache import compile_cache

            compile_cache()
        run(args)
        return 0
    except InputError as e:
        print(f"{name}: error: {e}", file=sys.stderr)
        return 2


def markdown_table(header, rows) -> str:
    """A Markdown table: ``header`` the column titles, ``rows`` each row's cells as text."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "".join(f"{line}\n" for line in lines + ["| " + " | ".join(cells) + " |" for cells in rows])


def finish(args, out: dict, table: str, arrays: dict | None = None, figures: dict | None = None) -> dict:
    """Write ``out`` with its ``table`` (summary.md) as one result in ``args.out``, print the table and where
    it went, and return ``out``."""
    from axial_jax.output import results

    results.write(args.out, out, arrays, figures, {"summary.md": table})
    print(table, end="")
    print(f"-> {args.out}/result.json")
    return out
