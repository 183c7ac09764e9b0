"""The ``axial-jax`` command line: one module per command, what they share in ``common`` and ``formats``,
the parser and entry point in ``main``."""
