"""Each command's arguments, built from plain data alone: the parser answers ``--help``, ``--version`` and bad
flags without importing JAX, MuJoCo or matplotlib, which a command's own module (``axial_jax.cli.NAME``) imports
only once its arguments hold."""
