"""Named physical parameters: which ones an identification frees, their values and their search boxes.

Every parameter has a name that carries its unit (mm·s·N), a value (the scene's, or
one the user sets) and a documented default box. An identification frees any subset;
the rest stay at their values. Names:

=============================  ==============================================  =====================
name                           what it is                                      default box
=============================  ==============================================  =====================
``k_N_per_mm``                 Kelvin elastic coefficient k                    [1.612, 3.164]
``c_Ns_per_mm``                Kelvin damping coefficient c                    [0.1, 2.0]
``puncture_force_N``           tip force at which the surface ruptures         [0.1, 10] (log)
``cutting_force_N``            tip force while cutting                         [0.01, 3] (log)
``tip_stiffness_N_per_mm``     k_tip of the tissue ahead of the tip            [0.05, 50] (log)
``tip_stiffening_per_mm``      b of the exponential (quadratic) tip law        [0.01, 2] ([0.01, 20]) (log)
``friction_scale``             factor on the friction levels (Fc, Fs, σ2)      [0.1, 10] (log)
``friction_static_ratio``      stiction over Coulomb level Fs/Fc (LuGre)       [1, 20]
``friction_viscous_Ns_per_mm2``  viscous friction σ2 per mm of needle (LuGre)  [1e-5, 0.1] (log)
``contact_mm``                 recorded x at which the tip meets the surface   value ± 10 mm
``force_bias_N``               force-sensor tare added to the simulated force  [−0.5, 0.5]
``layerI_depth_mm``            depth of internal layer I (1-based)             value ± 5 mm
``layerI_force_N``             rupture force of internal layer I               value ÷ 2 … value × 2
``layerI_stiffness_N_per_mm``  k_tip of layer I's own tip law                  [0.05, 50] (log)
``layerI_stiffening_per_mm``   b of layer I's own exponential (quadratic) law  as the tip's (log)
``layerI_rupture_mm``          depth at which layer I ruptures (sets its       value ± 5 mm
                               stiffness)
=============================  ==============================================  =====================

A layer's stiffness and stiffening are the tip's unless the layer has its own; a layer given by its
rupture depth has the stiffness that ruptures it there, so it frees that or its stiffness, not both.

The k box is E ∈ [53.73, 105.45] kPa with A/L = 30 mm (ours); the others are ours,
wide enough for soft tissues and phantoms. The swarm searches the unit cube: a
box whose ends differ by 100× or more is searched in log scale ("log" above), the
others linearly.
"""

import math
import re
from dataclasses import dataclass, replace
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import units
from axial_jax.errors import InputError
from axial_jax.model import interaction
from axial_jax.model.names import DEFAULT_FIT, FIXED_BOXES, LAYER_NAMES
from axial_jax.model.scene import Config
from axial_jax.model.tissue import PAPER_C_NS_PER_MM, PAPER_K_N_PER_MM

QUADRATIC_STIFFENING_BOX = (0.01, 20.0)
"""``tip_stiffening_per_mm``'s default box under the quadratic law: its force grows only as u², so a capsule that
starts nearly flat (slope k_tip, curvature k_tip·b) needs a larger b than the exponential's e^(b·u) allows."""

PHYSICAL = {
    "k_N_per_mm": (1e-3, 1e3),
    "c_Ns_per_mm": (1e-4, 1e3),
    "puncture_force_N": (1e-3, 100.0),
    "cutting_force_N": (0.0, 100.0),
    "tip_stiffness_N_per_mm": (1e-3, 1e4),
    "tip_stiffening_per_mm": (1e-4, 100.0),
    "friction_scale": (1e-3, 1e3),
    "friction_static_ratio": (1.0, 1e3),
    "friction_viscous_Ns_per_mm2": (0.0, 10.0),
    "force_bias_N": (-10.0, 10.0),
    "contact_mm": (-1000.0, 1000.0),
    "depth_mm": (0.0, 1000.0),
    "force_N": (0.0, 100.0),
    "stiffness_N_per_mm": (1e-3, 1e4),
    "stiffening_per_mm": (1e-4, 100.0),
    "rupture_mm": (0.0, 1000.0),
}
"""What a needle insertion into soft tissue can plausibly have (ours, wide): values and boxes beyond
these are slips (units, exponents), refused rather than searched. Layers use the last five."""

CONTACT_SPAN_MM = 10.0
"""Half-width of contact_mm's default box around its value."""

LAYER_DEPTH_SPAN_MM = 5.0
"""Half-width of a layer depth's default box around its value."""

LAYER_FORCE_FACTOR = 2.0
"""A layer's rupture force is searched within this factor of its listed value by default."""

LOG_RATIO = 100.0
"""Boxes whose ends differ by this factor or more are searched in log scale."""

OFFSETS = ("contact_mm", "force_bias_N")
"""Parameters that are locations, not magnitudes: judged against their box, not their value."""

PAPER_TRUTH = {"k_N_per_mm": PAPER_K_N_PER_MM, "c_Ns_per_mm": PAPER_C_NS_PER_MM}
"""The paper's identified tissue: the truth of the default twin reference and the compensation's default k, c."""

_LAYER = re.compile(rf"^layer([1-9][0-9]*)_({'|'.join(LAYER_NAMES)})$")

_LAYER_LAW = {"stiffness_N_per_mm": "tip_stiffness_N_per_mm", "stiffening_per_mm": "tip_stiffening_per_mm"}
"""A layer's own tip-law parameters and the tip's, whose value and box they take by default."""

FRICTION_SHAPE = ("friction_static_ratio", "friction_viscous_Ns_per_mm2")
"""LuGre's velocity dependence, freed apart from its level (``friction_scale``): recordings at several speeds see
it; the ratio keeps the stiction at or above the Coulomb level."""

_EITHER = {"stiffness_N_per_mm": "layerI_rupture_mm", "rupture_mm": "layerI_stiffness_N_per_mm"}
"""The two ways of giving a layer's stiffness: setting one clears the other."""


def names(config: Config) -> tuple:
    """Every parameter name this configuration has (its layers' included)."""
    layers = tuple(f"layer{i}_{what}" for i in range(1, len(config.tissue.layers) + 1) for what in LAYER_NAMES)
    return (*FIXED_BOXES.keys(), "contact_mm", *layers)


def _check_name(name, config: Config):
    known = names(config)
    if name not in known:
        m = _LAYER.match(name)
        if m:
            raise InputError(f"parameter {name!r} names layer {m.group(1)}, but the tissue has "
                             f"{len(config.tissue.layers)} layer(s) (add them as [[tissue.layers]])")
        fixed = ", ".join(n for n in known if not _LAYER.match(n))
        layer = ", ".join(f"layerI_{what}" for what in LAYER_NAMES)
        raise InputError(f"unknown parameter {name!r} (known: {fixed}, and {layer} for each internal layer "
                         f"I = 1, 2, ... of [[tissue.layers]])")


def values(config: Config, gap_mm: float) -> dict:
    """The value of every parameter in a configuration (friction_scale 1: the friction as configured)."""
    t = config.tissue
    out = {"k_N_per_mm": t.k_N_per_mm, "c_Ns_per_mm": t.c_Ns_per_mm, "puncture_force_N": t.puncture_force_N,
           "cutting_force_N": t.cutting_force_N, "tip_stiffness_N_per_mm": t.tip_stiffness_N_per_mm,
           "tip_stiffening_per_mm": t.tip_stiffening_per_mm, "friction_scale": 1.0,
           "friction_static_ratio": config.friction.static_N_per_mm / config.friction.coulomb_N_per_mm,
           "friction_viscous_Ns_per_mm2": config.friction.viscous_Ns_per_mm2,
           "force_bias_N": config.rig.force_bias_N,
           "contact_mm": gap_mm if config.rig.contact_mm is None else config.rig.contact_mm}
    for i, layer in enumerate(t.layers, start=1):
        for what in ("depth_mm", "force_N", *_LAYER_LAW):
            own = getattr(layer, what)
            out[f"layer{i}_{what}"] = out[_LAYER_LAW[what]] if own is None else own
        stiffness, rupture = _layer_law(t, out, i)
        out[f"layer{i}_stiffness_N_per_mm"], out[f"layer{i}_rupture_mm"] = stiffness, rupture
    return out


def _layer_law(tissue, vals: dict, i: int) -> tuple:
    """(stiffness N/mm, rupture depth mm) of layer ``i`` (1-based): the one it is given by, the other implied."""
    layer, quadratic = tissue.layers[i - 1], float(tissue.tip_law == "quadratic")
    b = units.per_mm_to_per_m_divided(vals[f"layer{i}_stiffening_per_mm"]) if tissue.tip_law != "linear" else 0.0
    force, cutting = layer.force_N, tissue.cutting_force_N
    if layer.rupture_mm is not None:
        span = units.mm_to_m(layer.rupture_mm - layer.depth_mm)
        k = interaction.layer_stiffness(span, force, cutting, b, np, quadratic)
        return units.per_m_to_per_mm(float(k)), layer.rupture_mm
    k = units.per_mm_to_per_m_divided(vals[f"layer{i}_stiffness_N_per_mm"])
    reach = lambda f: interaction.tip_compression(f, k, b, np, quadratic)
    return vals[f"layer{i}_stiffness_N_per_mm"], layer.depth_mm + units.m_to_mm(float(reach(force) - reach(cutting)))


LAYER_EVENTS = ("depth_mm", "rupture_mm", "force_N")
"""A layer's parameters that move where it ruptures (a drop moves by whole steps: a derivative sees none of it)."""


def moves_a_rupture(name: str) -> bool:
    """Whether a (possibly per-recording) parameter moves where the capsule (``puncture_force_N``) or an internal
    layer (:data:`LAYER_EVENTS`) ruptures."""
    m = _LAYER.match(base_name(name))
    return base_name(name) == "puncture_force_N" or (bool(m) and m.group(2) in LAYER_EVENTS)


def physical_range(name: str) -> tuple:
    """The plausible range of a parameter (:data:`PHYSICAL`)."""
    m = _LAYER.match(name)
    return PHYSICAL[m.group(2) if m else name]


def _plausible(name, value, what="value"):
    lo, hi = physical_range(name)
    if not lo <= value <= hi:
        raise InputError(f"{name} {what} {value:g} is outside the plausible range [{lo:g}, {hi:g}] of a needle "
                         f"insertion (check its units: the name gives them)")


def with_values(config: Config, new: dict) -> Config:
    """The configuration with some parameters set (friction_scale multiplies the friction levels)."""
    for name, value in new.items():
        _check_name(name, config)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{name} must be a finite number, got {value!r}")
        _plausible(name, value)
    t, f, rig = config.tissue, config.friction, config.rig
    tissue_fields = {n: v for n, v in new.items() if n in _TISSUE_FIELDS}
    layers = list(t.layers)
    for name, v in new.items():
        m = _LAYER.match(name)
        if m:
            i, what = int(m.group(1)) - 1, m.group(2)
            if what in _EITHER and _EITHER[what].replace("I", str(i + 1)) in new:
                raise InputError(f"{name} and {_EITHER[what].replace('I', str(i + 1))} both set layer {i + 1}'s "
                                 f"stiffness: give one")
            other = {_EITHER[what].split("_", 1)[1]: None} if what in _EITHER else {}
            layers[i] = replace(layers[i], **{what: float(v)}, **other)
    tissue = replace(t, **tissue_fields, layers=tuple(layers))
    if "friction_scale" in new:
        s = float(new["friction_scale"])  # positive: its plausible range is
        f = replace(f, coulomb_N_per_mm=f.coulomb_N_per_mm * s, static_N_per_mm=f.static_N_per_mm * s,
                    viscous_Ns_per_mm2=f.viscous_Ns_per_mm2 * s)
    if "friction_static_ratio" in new:
        f = replace(f, static_N_per_mm=f.coulomb_N_per_mm * float(new["friction_static_ratio"]))
    if "friction_viscous_Ns_per_mm2" in new:
        f = replace(f, viscous_Ns_per_mm2=float(new["friction_viscous_Ns_per_mm2"]))
    rig = replace(rig, **{n: float(new[n]) for n in OFFSETS if n in new})
    return replace(config, tissue=tissue, friction=f, rig=rig)


def default_box(name: str, value: float, tip_law: str = "linear") -> tuple:
    """The documented default box of a parameter at this value (a stiffening's depends on the tip law)."""
    law = _LAYER.match(name)
    if law and law.group(2) in _LAYER_LAW:
        name = _LAYER_LAW[law.group(2)]
    if name == "tip_stiffening_per_mm" and tip_law == "quadratic":
        return QUADRATIC_STIFFENING_BOX
    if name in FIXED_BOXES:
        return FIXED_BOXES[name]
    if name == "contact_mm":
        return (value - CONTACT_SPAN_MM, value + CONTACT_SPAN_MM)
    if name.endswith(("_depth_mm", "_rupture_mm")):
        return (max(0.1, value - LAYER_DEPTH_SPAN_MM), value + LAYER_DEPTH_SPAN_MM)
    return (value / LAYER_FORCE_FACTOR, value * LAYER_FORCE_FACTOR)


def box_pair(name, value):
    """A validated (low, high) box of a parameter."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"bounds of {name} must be a pair [low, high], got {value!r}") from None
    magnitude = name not in OFFSETS
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi and (lo > 0 or not magnitude)):
        rule = "0 < low < high" if magnitude else "low < high"
        raise InputError(f"bounds of {name} must satisfy {rule} (finite), got [{lo:g}, {hi:g}]")
    return lo, hi


class Box(NamedTuple):
    """The free parameters' box as arrays (traced, so a new box needs no new compile).

    A parameter with an ``anchor`` (the index of another free parameter, -1 for none) is searched in that
    one's frame: its value moves against the anchor's move from ``anchor_at``, so a layer's depth below the
    surface boxed in the recording's x stays where the recording has it while the contact is searched.
    """

    lower: jnp.ndarray  # (S,)
    upper: jnp.ndarray  # (S,)
    log: jnp.ndarray  # (S,) bool: searched in log scale
    anchor: jnp.ndarray  # (S,) int
    anchor_at: jnp.ndarray  # (S,)

    def to_physical(self, u, xp=jnp):
        """Unit-cube coordinates (…, S) to parameter values (``xp=np``: on the host, for a host box)."""
        lin = self.lower + (self.upper - self.lower) * u
        ratio = xp.where(self.log, self.upper / xp.where(self.log, self.lower, 1.0), 1.0)
        theta = xp.where(self.log, xp.where(self.log, self.lower, 1.0) * ratio ** u, lin)
        return theta - self._shift(theta, xp)

    def to_unit(self, theta):
        """Parameter values (…, S) to unit-cube coordinates."""
        theta = theta + self._shift(theta, jnp)  # an anchor has no anchor: its value is its own coordinate's
        lo = jnp.where(self.log, self.lower, 1.0)
        lin = (theta - self.lower) / (self.upper - self.lower)
        logu = jnp.log(jnp.where(self.log, theta / lo, 1.0)) / jnp.log(jnp.where(self.log, self.upper / lo, 2.0))
        return jnp.where(self.log, logu, lin)

    def _shift(self, theta, xp):
        """How far each anchored value moves against its anchor's move from ``anchor_at`` (0 where none)."""
        on = self.anchor >= 0
        return xp.where(on, theta[..., xp.where(on, self.anchor, 0)] - self.anchor_at, 0.0)


@dataclass(frozen=True)
class ParameterSet:
    """Which parameters are free, their boxes, and every parameter's value (mm·s·N).

    Build it with :func:`choose`. Hashable; only ``free`` and ``gap_mm`` shape the compiled
    rollout (the box and the values travel as arrays).

    Attributes:
      free: names of the free parameters, in search order.
      lower, upper: their boxes.
      log: whether each is searched in log scale.
      values: (name, value) of every parameter, the free ones at their nominal value.
      gap_mm: the scene's tip-to-surface gap (contact_mm's reference).
      anchors: (name, anchor name, anchor value) of each parameter searched in another's frame
        (:class:`Box`, :func:`anchored`).
    """

    free: tuple
    lower: tuple
    upper: tuple
    log: tuple
    values: tuple
    gap_mm: float
    anchors: tuple = ()

    @property
    def size(self) -> int:
        return len(self.free)

    def value(self, name: str) -> float:
        return dict(self.values)[name]

    def box(self, dtype=jnp.float32, xp=jnp) -> Box:
        """The box as device arrays of ``dtype`` (``xp=np``: host arrays)."""
        anchor, at = np.full(self.size, -1, np.int32), np.zeros(self.size, dtype)
        for name, to, value in self.anchors:
            anchor[self.free.index(name)], at[self.free.index(name)] = self.free.index(to), value
        box = Box(np.asarray(self.lower, dtype), np.asarray(self.upper, dtype), np.asarray(self.log, bool), anchor, at)
        return box if xp is np else jax.device_put(box)  # a transfer, where jnp.asarray compiles per shape

    def nominal(self) -> np.ndarray:
        """(S,) the free parameters' values before identification."""
        return np.array([self.value(n) for n in self.free], float)

    def apply(self, base: interaction.Params, theta) -> interaction.Params:
        """Rollout params (N,) from base params and the free parameters' values (N, S)."""
        return apply(self.free, self.gap_mm, base, theta)

    def to_dict(self) -> dict:
        return {"free": list(self.free), "bounds": {n: [lo, hi] for n, lo, hi in zip(self.free, self.lower, self.upper)},
                "log_scale": {n: bool(g) for n, g in zip(self.free, self.log)}, "values": dict(self.values),
                **({"anchors": {n: {"anchor": to, "at": at} for n, to, at in self.anchors}} if self.anchors else {})}


_TISSUE_FIELDS = {
    "k_N_per_mm": ("k", units.per_mm_to_per_m_divided),
    "c_Ns_per_mm": ("c", units.per_mm_to_per_m_divided),
    "puncture_force_N": ("puncture_force", lambda v: v),
    "cutting_force_N": ("cutting_force", lambda v: v),
    "tip_stiffness_N_per_mm": ("tip_stiffness", units.per_mm_to_per_m_divided),
    "tip_stiffening_per_mm": ("tip_stiffening", units.per_mm_to_per_m_divided),
}

_LAYER_FIELDS = {
    "depth_mm": ("layer_depth", units.mm_to_m),
    "force_N": ("layer_force", lambda v: v),
    "stiffness_N_per_mm": ("layer_stiffness", units.per_mm_to_per_m_divided),
    "stiffening_per_mm": ("layer_stiffening", units.per_mm_to_per_m_divided),
    "rupture_mm": ("layer_rupture", units.mm_to_m),
}


def apply(free: tuple, gap_mm: float, base: interaction.Params, theta) -> interaction.Params:
    """Rollout params (N,) from base params and the values (N, S) of the parameters ``free``."""
    p = interaction.broadcast(base, theta.shape[0])
    fields = {}
    for i, name in enumerate(free):
        v = theta[:, i]
        m = _LAYER.match(name)
        if m:
            field, to_si = _LAYER_FIELDS[m.group(2)]
            current = fields.get(field, getattr(p, field))
            fields[field] = current.at[:, int(m.group(1)) - 1].set(to_si(v))
            if m.group(2) == "stiffness_N_per_mm":  # a free stiffness, not a rupture depth, sets the layer's law
                fields["layer_rupture"] = fields.get("layer_rupture", p.layer_rupture).at[:, int(m.group(1)) - 1].set(0.0)
        elif name in FRICTION_SHAPE or name == "friction_scale":
            continue  # below, in a fixed order
        elif name == "contact_mm":
            fields["contact_shift"] = units.mm_to_m(gap_mm - v)
        elif name == "force_bias_N":
            fields["force_bias"] = v
        else:
            field, to_si = _TISSUE_FIELDS[name]
            fields[field] = to_si(v)
    fields.update(_friction_fields(free, p, theta))
    return p._replace(**{k: v.astype(getattr(p, k).dtype) for k, v in fields.items()})


def _friction_fields(free, p, theta) -> dict:
    """The friction levels of free friction parameters: Fc and Fs scaled by ``friction_scale``, then Fs set to
    ``friction_static_ratio`` × Fc and σ2 to ``friction_viscous_Ns_per_mm2`` where those are free (as
    :func:`with_values` sets them)."""
    given = {n: theta[:, free.index(n)] for n in ("friction_scale", *FRICTION_SHAPE) if n in free}
    if not given:
        return {}
    scale = given.get("friction_scale", 1.0)
    fc = p.fc * scale
    fs = fc * given["friction_static_ratio"] if "friction_static_ratio" in given else p.fs * scale
    viscous = given.get("friction_viscous_Ns_per_mm2")
    sigma2 = p.sigma2 * scale if viscous is None else units.per_mm2_to_per_m2(viscous)
    return {"fc": fc, "fs": fs, "sigma2": sigma2}



def base_params(config: Config, gap_mm: float, dtype=jnp.float32) -> interaction.Params:
    """The rollout params of a configuration with its rig offsets (prescribed runs)."""
    contact = gap_mm if config.rig.contact_mm is None else config.rig.contact_mm
    return interaction.make_params(config.tissue, config.friction, dtype=dtype, contact_shift_mm=gap_mm - contact,
                                   force_bias_N=config.rig.force_bias_N)


def choose(config: Config, gap_mm: float, fit=DEFAULT_FIT, bounds: dict = None, held=()) -> ParameterSet:
    """The free parameters ``fit`` of ``config`` (values set beforehand with :func:`with_values`),
    with default boxes narrowed or moved by ``bounds`` ({name: (low, high)}).

    A free parameter's value must lie in its box where the box is the default or the value was
    set by the user (``held``: those names); a box the user gives for a value nobody set replaces it.
    """
    fit = tuple(fit)
    if not fit:
        raise InputError("no parameter to identify: --fit needs at least one name")
    if len(set(fit)) != len(fit):
        raise InputError(f"--fit names a parameter twice: {', '.join(fit)}")
    for name in fit:
        _check_name(name, config)
    bounds = dict(bounds or {})
    for name in bounds:
        _check_name(name, config)
        if name not in fit:
            raise InputError(f"bounds given for {name!r}, which is not identified (add it to --fit)")
    for name in fit:
        m = _LAYER.match(name)
        if m and m.group(2) in _EITHER and _EITHER[m.group(2)].replace("I", m.group(1)) in fit:
            raise InputError(f"{name} and {_EITHER[m.group(2)].replace('I', m.group(1))} both set layer "
                             f"{m.group(1)}'s stiffness: free one")
        if name in FRICTION_SHAPE and config.friction.model != "lugre":
            raise InputError(f"{name} is LuGre friction's; the {config.friction.model} model has no stiction or "
                             f"viscous term")
        if name.endswith("stiffening_per_mm") and config.tissue.tip_law == "linear":
            raise InputError(f"{name} is the exponential and quadratic tip laws'; set tip_law=exponential "
                             f"or tip_law=quadratic to fit it")
    vals = values(config, gap_mm)
    lower, upper, log = [], [], []
    for name in fit:
        lo, hi = box_pair(name, bounds[name]) if name in bounds else default_box(name, vals[name],
                                                                                 config.tissue.tip_law)
        if name in bounds:
            _plausible(name, lo, "box low")
            _plausible(name, hi, "box high")
        if (name not in bounds or name in held) and not lo <= vals[name] <= hi:
            raise InputError(f"{name} = {vals[name]:g} lies outside its box [{lo:g}, {hi:g}]: set it inside "
                             f"(--set) or widen the box (--bounds {name}=LO:HI)")
        lower.append(lo)
        upper.append(hi)
        log.append(bool(lo > 0 and hi / lo >= LOG_RATIO))
    _ordered(config, fit, lower, upper, vals, bounds)
    for name, lo, hi in zip(fit, lower, upper):
        if not lo <= vals[name] <= hi:
            vals[name] = _inside(lo, hi)
    return ParameterSet(fit, tuple(lower), tuple(upper), tuple(log), tuple(sorted(vals.items())), float(gap_mm))


def _ordered(config, fit, lower, upper, vals, bounds):
    """Each layer's depth box kept above its rupture depth's (in place), since a layer ruptures below where
    it starts: default boxes that cross are split halfway between the two values, or cut at the edge of the
    user's box; user's boxes that cross are refused."""
    for i, layer in enumerate(config.tissue.layers, start=1):
        depth, rupture = f"layer{i}_depth_mm", f"layer{i}_rupture_mm"
        if rupture not in fit and layer.rupture_mm is None:
            continue
        deepest = upper[fit.index(depth)] if depth in fit else vals[depth]
        shallowest = lower[fit.index(rupture)] if rupture in fit else vals[rupture]
        if deepest <= shallowest:
            continue
        mine = [n in fit and n not in bounds for n in (depth, rupture)]
        split = (0.5 * (vals[depth] + vals[rupture]) if all(mine) else shallowest if mine[0] else deepest)
        if not any(mine) or (mine[0] and split <= lower[fit.index(depth)]) or (
                mine[1] and split >= upper[fit.index(rupture)]):
            raise InputError(f"{depth} may reach {deepest:g} mm, below {rupture}'s {shallowest:g} mm: a layer "
                             f"ruptures below where it starts; give boxes that do not overlap")
        if mine[0]:
            upper[fit.index(depth)] = split
        if mine[1]:
            lower[fit.index(rupture)] = split


def anchored(pset: ParameterSet, names, to: str, at: float) -> ParameterSet:
    """``pset`` with each of ``names`` searched in the frame of ``to`` at ``at`` (:class:`Box`): its box is
    its value's while ``to`` stays at ``at``."""
    if to not in pset.free or to in names:
        raise ValueError(f"the anchor {to!r} must be free and not anchored itself")
    return replace(pset, anchors=tuple((n, to, float(at)) for n in names if n in pset.free))


def _inside(lo, hi):
    """A nominal value moved into its box (its centre, geometric for a positive box)."""
    return math.sqrt(lo * hi) if lo > 0 else 0.5 * (lo + hi)


def config_at(config: Config, pset: ParameterSet, theta) -> Config:
    """The configuration with the free parameters at ``theta`` (S,): the fitted twin."""
    return with_values(config, {n: float(v) for n, v in zip(pset.free, theta)})


def recording_name(name: str, row: int) -> str:
    """The name of recording ``row``'s (0-based) own copy of a parameter in a joint fit: ``contact_mm[1]``."""
    return f"{name}[{row + 1}]"


def base_name(name: str) -> str:
    """The parameter a (possibly per-recording, :func:`recording_name`) name is a copy of."""
    return name.split("[", 1)[0]
