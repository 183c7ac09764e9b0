"""What the benchmark scripts' command lines share: bad input is an InputError (one line, exit 2),
counts are positive."""

import argparse
import sys

from axial_jax.errors import InputError


class Parser(argparse.ArgumentParser):
    """An argument parser whose bad input raises :class:`InputError` (each script's ``main`` prints it)."""

    def error(self, message):
        raise InputError(message)


def positive_int(text):
    """argparse type: an integer >= 1 and below 2**31 (batch sizes, counts)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 1 <= value < 2**31:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def positive_ints(text):
    """argparse type: comma-separated integers >= 1 (batch sizes, unrolls)."""
    try:
        values = [int(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}")
    return values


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
