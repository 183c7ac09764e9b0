"""``python -m axial_jax``: the ``axial-jax`` command line."""

from axial_jax.cli.main import console

console()
