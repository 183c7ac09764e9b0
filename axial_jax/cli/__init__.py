"""The ``axial-jax`` command line: each command's arguments in ``flags`` (plain data: no JAX), the command itself
in a module of its name, what the commands share in ``common`` and ``formats``, the parser and entry point in
``main``."""
