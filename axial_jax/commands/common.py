"""What the subcommands share: TOML configuration, the scene flag, overrides."""

import argparse
import dataclasses
import tomllib
from pathlib import Path

from axial_jax.errors import InputError
from axial_jax.scene import Scene


PAPER_TRUTH = {"k_N_per_mm": 2.165, "c_Ns_per_mm": 0.754}
"""The paper's identified tissue: the truth of the default twin reference."""

SECTIONS = frozenset({"pso", "objective", "bounds", "protocol", "tissue", "friction", "drive", "truth"})
"""The TOML sections of the identification-style commands."""


def check_sections(toml: dict, known=SECTIONS):
    """Unknown TOML sections are errors (a typo would otherwise be ignored)."""
    for key, value in toml.items():
        if isinstance(value, dict) and key not in known:
            raise InputError(f"unknown config section [{key}] (known: {', '.join(sorted(known))})")


def load_toml(path) -> dict:
    """A TOML configuration file as a dict (empty when no path)."""
    if path is None:
        return {}
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"config file not found: {path}") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"config file {path} is not valid TOML: {e}") from None
    except OSError as e:
        raise InputError(f"cannot read config file {path}: {e}") from None


def build(cls, base, values: dict, section: str):
    """``base`` (an instance of dataclass ``cls``) with ``values`` replaced; unknown keys are errors."""
    if not isinstance(values, dict):
        raise InputError(f"config [{section}] must be a table")
    names = {f.name: f for f in dataclasses.fields(cls)}
    for key in values:
        if key not in names:
            raise InputError(f"unknown config key {key!r} in [{section}] (known: {', '.join(names)})")
    try:
        return dataclasses.replace(base, **values)
    except TypeError as e:
        raise InputError(f"bad config in [{section}]: {e}") from None


def overrides(args, mapping: dict) -> dict:
    """{field: flag value} for the flags the user gave (argparse default None means not given)."""
    return {field: getattr(args, flag) for flag, field in mapping.items() if getattr(args, flag) is not None}


def add_scene(parser):
    parser.add_argument("--scene", metavar="PATH", default=None,
                        help="MJCF scene file (SI units inside); default: the bundled prostate phantom")
    parser.add_argument("--config", metavar="FILE.toml", default=None,
                        help="TOML configuration; flags override its values")


def add_devices(parser):
    parser.add_argument("--devices", type=positive_int, default=None, metavar="N",
                        help="lay the rollout batch over the first N devices (default: all visible devices)")


def scene_and_config(args, toml: dict):
    """The scene and its physical configuration, with [tissue], [friction], [drive] from TOML applied."""
    scene = Scene(args.scene)
    cfg = scene.default_config()
    tissue = build(type(cfg.tissue), cfg.tissue, toml.get("tissue", {}), "tissue")
    friction = build(type(cfg.friction), cfg.friction, toml.get("friction", {}), "friction")
    drive = build(type(cfg.drive), cfg.drive, toml.get("drive", {}), "drive")
    return scene, dataclasses.replace(cfg, tissue=tissue, friction=friction, drive=drive)


def positive_int(text):
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value
