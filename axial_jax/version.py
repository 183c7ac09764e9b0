"""The package's version: one place (the build reads it here too), importable without the library."""

__version__ = "0.1.0"
