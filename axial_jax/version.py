"""The installed package's version, read without importing the library (the command line's --version)."""

from importlib import metadata

try:
    __version__ = metadata.version("axial_jax")
except metadata.PackageNotFoundError:  # a source tree that was not installed
    __version__ = "0+unknown"
