"""What the subcommands share: TOML configuration, the scene flag, overrides, the twin reference."""

import dataclasses
import json
import math
import sys
import tomllib
import types
import typing
from pathlib import Path

from axial_jax import inputs, progress
from axial_jax.data.reference import read_csv
from axial_jax.engines import twin
from axial_jax.errors import InputError
from axial_jax.model import drive, parameters
from axial_jax.model.scene import Scene

SECTIONS = frozenset({"pso", "objective", "bounds", "protocol", "tissue", "friction", "drive", "truth"})
"""The TOML sections of the identification-style commands."""

MAX_CONFIG_BYTES = inputs.MIB
"""Largest TOML configuration read (a real one holds a few hundred bytes)."""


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
        return tomllib.loads(inputs.read_bytes(path, "config file", MAX_CONFIG_BYTES).decode("utf-8"))
    except FileNotFoundError:
        raise InputError(f"config file not found: {path}") from None
    except UnicodeDecodeError:
        raise InputError(f"config file {path} is not UTF-8 text") from None
    except IsADirectoryError:
        raise InputError(f"config file {path} is a directory") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"config file {path} is not valid TOML: {e}") from None
    except OSError as e:
        raise InputError(f"cannot read config file {path}: {e}") from None


KINDS = {bool: ("true or false", lambda v: isinstance(v, bool)),
         int: ("an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
         float: ("a number", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)),
         str: ("text", lambda v: isinstance(v, str)),
         tuple: ("a list", lambda v: isinstance(v, (list, tuple))),
         dict: ("a table", lambda v: isinstance(v, dict))}
"""What a value of each field type must be, in words, and the test: one rule for every table."""


def expected(hint, value):
    """What ``value`` should be, in words, when it does not fit a field typed ``hint``; None when it fits."""
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    options = [t for t in (typing.get_args(hint) if union else (hint,)) if t is not type(None)]
    if value is None and union:
        return None
    fits = lambda t: KINDS[t][1](value) if t in KINDS else not isinstance(t, type) or isinstance(value, t)
    if any(fits(typing.get_origin(t) or t) for t in options):
        return None
    words = lambda t: KINDS[t][0] if t in KINDS else "its own section"
    return " or ".join(words(typing.get_origin(t) or t) for t in options)


LISTS = {bool: "true or false", float: "numbers", str: "text"}
"""The element kinds a list field is checked for, by the kind of its default's first element."""


def _elements(default, value):
    """What a list's elements should be, in words, when they are not all of the kind of the default's (numbers
    for numbers, ``true`` is none); None when they are, or the default gives no kind."""
    if not (isinstance(default, tuple) and default and isinstance(value, (list, tuple))):
        return None
    witness = default[0]
    kind = bool if isinstance(witness, bool) else float if isinstance(witness, (int, float)) else type(witness)
    if kind not in LISTS or all(KINDS[kind][1](v) for v in value):
        return None
    return f"a list of {LISTS[kind]}"


def build(cls, base, values: dict, section: str):
    """``base`` (an instance of dataclass ``cls``) with ``values`` replaced; unknown keys and values of
    another type than the field's (:data:`KINDS`: ``"false"`` for a bool, ``"2"`` for a number) are errors."""
    if not isinstance(values, dict):
        raise InputError(f"config [{section}] must be a table")
    names = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    for key, value in values.items():
        if key not in names:
            raise InputError(f"unknown config key {key!r} in [{section}] (known: {', '.join(names)})")
        want = expected(hints.get(key, object), value) or _elements(getattr(base, key), value)
        if want:
            raise InputError(f"config [{section}] {key} must be {want}, got {json.dumps(value, default=str)}")
    try:
        return dataclasses.replace(base, **values)
    except TypeError as e:
        raise InputError(f"bad config in [{section}]: {e}") from None


def overrides(args, mapping: dict) -> dict:
    """{field: flag value} for the flags the user gave (argparse default None means not given)."""
    return {field: getattr(args, flag) for flag, field in mapping.items() if getattr(args, flag, None) is not None}


PROTOCOL_FLAGS = {"depth": "depth_mm", "velocity": "velocity_mm_s", "rotation": "rotation"}


def protocol(args, toml):
    """The twin's puncture protocol: [protocol] from TOML, then the flags."""
    base = build(drive.Protocol, drive.Protocol(), toml.get("protocol", {}), "protocol")
    return build(drive.Protocol, base, overrides(args, PROTOCOL_FLAGS), "protocol")


class TwinNoise(typing.NamedTuple):
    """A twin reference's sensor noise (standard deviations, N and mm) and its seed; none by default."""

    force_N: float = 0.0
    deformation_mm: float = 0.0
    seed: int = 0

    @classmethod
    def of(cls, args) -> "TwinNoise":
        """``--noise``, ``--deformation-noise`` and ``--seed`` (default 0)."""
        return cls(args.noise, args.deformation_noise, args.seed or 0)


NOISELESS = TwinNoise()


def twin_puncture(scene, cfg, prot, noise: TwinNoise, engine=None, quiet=False):
    """One twin puncture, with its compile and run shown on stderr unless ``quiet``."""
    with progress.Progress("twin", 1, "puncture", enabled=not quiet) as bar:
        bar.phase(f"compiling and simulating {prot.depth_mm:g} mm at {prot.velocity_mm_s:g} mm/s")
        ref = twin.simulate(scene, cfg, prot, *noise, engine=engine)
        bar.update(1)
        bar.close(f"{len(ref.t_s)} samples")
    return ref


def reference(args, toml, scene, scene_cfg, engine=None, noise: TwinNoise = NOISELESS):
    """``--reference FILE.csv``, or a twin reference with the [truth] tissue (default: the paper's) and ``noise``.

    Returns (reference, its source for result.json, the truth or None).
    """
    if args.reference is not None:
        return read_csv(args.reference), {"file": str(Path(args.reference).resolve())}, None
    truth = dict(parameters.PAPER_TRUTH, **settings_table(toml, "truth"))
    truth_cfg = with_settings(scene_cfg, truth, "truth")
    prot = protocol(args, toml)
    ref = twin_puncture(scene, truth_cfg, prot, noise, engine, args.quiet)
    source = {"twin": {"protocol": prot, "truth": truth, "force_noise_N": noise.force_N,
                       "deformation_noise_mm": noise.deformation_mm, "seed": noise.seed}}
    return ref, source, truth


def warn(notes):
    """Each distinct warning once, on stderr."""
    for note in dict.fromkeys(notes):
        print(f"axial-jax: warning: {note}", file=sys.stderr)


def scene_and_config(args, toml: dict):
    """The scene and its physical configuration, with [tissue], [friction], [drive] from TOML applied."""
    scene = Scene(args.scene)
    cfg = scene.default_config()
    tissue = build(type(cfg.tissue), cfg.tissue, toml.get("tissue", {}), "tissue")
    friction = build(type(cfg.friction), cfg.friction, toml.get("friction", {}), "friction")
    drive = build(type(cfg.drive), cfg.drive, toml.get("drive", {}), "drive")
    return scene, dataclasses.replace(cfg, tissue=tissue, friction=friction, drive=drive)


def build_config_tissue(cfg, values: dict, section: str):
    """The scene configuration with some Tissue fields replaced."""
    from axial_jax.model.tissue import Tissue

    return dataclasses.replace(cfg, tissue=build(Tissue, cfg.tissue, values, section))


def settings_table(toml: dict, section: str) -> dict:
    """A TOML table of named parameter values ([set], [truth]): numbers, and ``tip_law`` as text."""
    values = toml.get(section, {})
    if not isinstance(values, dict):
        raise InputError(f"config [{section}] must be a table")
    for name, value in values.items():
        want = expected(str if name == "tip_law" else float, value)
        if want:
            raise InputError(f"config [{section}] {name} must be {want}, got {json.dumps(value, default=str)}")
    return dict(values)


def toml_bounds(toml: dict) -> dict:
    """The TOML [bounds] table: {name: (low, high)}, each a list of two numbers as the flag's LO:HI are."""
    boxes = toml.get("bounds", {})
    if not isinstance(boxes, dict):
        raise InputError("config [bounds] must be a table")
    for name, box in boxes.items():
        if not (isinstance(box, list) and len(box) == 2 and not any(expected(float, v) for v in box)):
            raise InputError(f"config [bounds] {name} must be a list [low, high] of two numbers, got "
                             f"{json.dumps(box, default=str)}")
    return {name: tuple(box) for name, box in boxes.items()}


def with_settings(cfg, values: dict, source: str):
    """The configuration with named parameters (:mod:`axial_jax.model.parameters`) and ``tip_law`` set;
    values may be numbers or their text; ``source`` (a flag or section) names them in errors."""
    values = dict(values)
    if "tip_law" in values:
        cfg = build_config_tissue(cfg, {"tip_law": values.pop("tip_law")}, source)
    numbers = {n: v if isinstance(v, (int, float)) and not isinstance(v, bool) else number(source, n, str(v))
               for n, v in values.items()}
    return parameters.with_values(cfg, numbers) if numbers else cfg


def engine(args, scene, scene_cfg):
    """The rollout engine ``--engine`` names (MJX for a command without the flag), over ``--devices``."""
    from axial_jax.engines import choice

    return choice.engine(getattr(args, "engine", "mjx"), scene, scene_cfg.drive, getattr(args, "devices", None))


def servo_engine(args, scene, scene_cfg):
    """The servo rollouts' engine ``--engine`` names (:func:`add_servo_engine`), over ``--devices``."""
    from axial_jax.engines import choice

    return choice.servo_engine(args.engine, scene, scene_cfg.drive, getattr(args, "devices", None))


def pairs(items, flag, split_value=None):
    """NAME=VALUE items from repeated and comma-separated flag values."""
    out = {}
    for item in items or []:
        for part in (p.strip() for p in item.split(",")):
            if not part:
                continue
            name, eq, value = part.partition("=")
            if not eq or not name.strip() or not value.strip():
                raise InputError(f"{flag} expects NAME=VALUE, got {part!r}")
            out[name.strip()] = value.strip() if split_value is None else split_value(name.strip(), value.strip())
    return out


def number(flag, name, text):
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{flag} {name}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"{flag} {name}: {text!r} is not finite")
    return value
