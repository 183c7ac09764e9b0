"""The CLI's subcommands, one module each; every module has ``register(subparsers)``."""
