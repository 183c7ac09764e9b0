"""What the benchmark scripts' command lines share: bad input is an InputError, counts are positive."""

import argparse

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
