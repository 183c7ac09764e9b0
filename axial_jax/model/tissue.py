"""The Kelvin tissue: a spring k in parallel with a damper c (paper Eqs. 1-2, 6-7).

The tissue's axial deformation ε obeys ``c·dε/dt = F(t) − k·ε``. In the scene the
element is the tissue's slide joint (stiffness k, damping c, damping integrated
implicitly), so its time constant c/k (~0.35 s) is resolved at any stable step.
"""

import math
import numbers
from dataclasses import dataclass

import jax.numpy as jnp

from axial_jax.errors import InputError

TIP_LAWS = ("linear", "exponential", "quadratic")
"""Pre-puncture force laws of the tissue ahead of the tip."""

PAPER_K_N_PER_MM, PAPER_C_NS_PER_MM = 2.165, 0.754
"""The paper's identified k and c: the default tissue's, the twin reference's truth and the compensation's."""


def _number(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise InputError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _positive(name, value):
    if _number(name, value) <= 0:
        raise InputError(f"{name} must be a positive finite number, got {value}")


@dataclass(frozen=True)
class Layer:
    """An internal structure the needle ruptures on its way in (a membrane, a capsule of an inner organ).

    The tip loads it from the cutting force along its own tip law (the tissue's ``tip_law``
    with this layer's stiffness and stiffening) up to its rupture force.

    Attributes:
      depth_mm: depth below the tissue surface (a material point of the tissue) at which the tip meets it.
      force_N: tip force at which it ruptures; the tip force then falls back to the cutting force.
      stiffness_N_per_mm: its own k_tip; None: the tissue's ``tip_stiffness_N_per_mm`` (or, with
        ``rupture_mm``, the one that ruptures it there).
      stiffening_per_mm: its own b of the exponential tip law (ignored by the linear one); None: the
        tissue's ``tip_stiffening_per_mm``.
      rupture_mm: depth below the surface at which it ruptures, instead of a stiffness: its stiffness is
        then the one whose curve from the cutting force reaches ``force_N`` there (a recording shows where
        a layer ruptures far more sharply than its slope).
    """

    depth_mm: float
    force_N: float
    stiffness_N_per_mm: float = None
    stiffening_per_mm: float = None
    rupture_mm: float = None

    def __post_init__(self):
        _positive("layer depth_mm", self.depth_mm)
        _positive("layer force_N", self.force_N)
        for name in ("stiffness_N_per_mm", "stiffening_per_mm", "rupture_mm"):
            if getattr(self, name) is not None:
                _positive(f"layer {name}", getattr(self, name))
        if self.rupture_mm is not None and self.stiffness_N_per_mm is not None:
            raise InputError(f"a tissue layer takes stiffness_N_per_mm or rupture_mm (which sets its stiffness), "
                             f"not both (layer at depth_mm {self.depth_mm:g})")
        if self.rupture_mm is not None and self.rupture_mm < self.depth_mm:
            raise InputError(f"a tissue layer's rupture_mm {self.rupture_mm:g} must not lie above its depth_mm "
                             f"{self.depth_mm:g}")


LAYER_KEYS = ("depth_mm", "force_N", "stiffness_N_per_mm", "stiffening_per_mm", "rupture_mm")
"""A ``[[tissue.layers]]`` table's keys; the first two are required."""


def _layers(value):
    """Layers from Layer objects or TOML tables ({depth_mm, force_N[, stiffness_N_per_mm | rupture_mm,
    stiffening_per_mm]}), by increasing depth."""
    table = "{depth_mm, force_N[, stiffness_N_per_mm | rupture_mm, stiffening_per_mm]}"
    if isinstance(value, (Layer, dict)):
        value = (value,)
    try:
        items = tuple(value)
    except TypeError:
        raise InputError(f"tissue layers must be a list of {table} tables, got {value!r}") from None
    layers = []
    for item in items:
        if isinstance(item, dict):
            if not set(item) <= set(LAYER_KEYS) or not {"depth_mm", "force_N"} <= set(item):
                raise InputError(f"a tissue layer needs depth_mm and force_N, and may have stiffness_N_per_mm "
                                 f"or rupture_mm, and stiffening_per_mm, got {sorted(item)}")
            item = Layer(**item)
        if not isinstance(item, Layer):
            raise InputError(f"a tissue layer must be a {table} table, got {item!r}")
        layers.append(item)
    depths = [layer.depth_mm for layer in layers]
    if depths != sorted(depths) or len(set(depths)) != len(depths):
        raise InputError(f"tissue layers must be listed by strictly increasing depth_mm, got {depths}")
    return tuple(layers)


@dataclass(frozen=True)
class Tissue:
    """A tissue's Kelvin coefficients and puncture forces (mm·s·N).

    Attributes:
      k_N_per_mm: elastic coefficient k of the Kelvin element.
      c_Ns_per_mm: damping coefficient c of the Kelvin element.
      puncture_force_N: tip force at which the surface ruptures (end of extrusion).
      cutting_force_N: tip force while the needle cuts through the tissue.
      tip_stiffness_N_per_mm: local stiffness k_tip of the tissue just ahead of the tip
        (ours): the tip force builds up over force/stiffness of travel.
      tip_law: the tip force against tip compression u: "linear" (F = k_tip·u) or
        "exponential" (F = k_tip/b·(e^(b·u) − 1), stiffening with indentation as real
        tissue does before it ruptures) or "quadratic" (F = k_tip·u + k_tip·b/2·u², the
        polynomial Okamura, Simone & O'Leary 2004 fit to liver: the exponential's first two
        terms, so the same k_tip and b give the same slope and curvature at contact).
      tip_stiffening_per_mm: b of the exponential or quadratic law (ignored by the linear one).
      layers: internal structures below the surface, each rupturing at its own depth and
        force (:class:`Layer`); empty for a homogeneous block.
    """

    k_N_per_mm: float = PAPER_K_N_PER_MM
    c_Ns_per_mm: float = PAPER_C_NS_PER_MM
    puncture_force_N: float = 1.5
    cutting_force_N: float = 0.5
    tip_stiffness_N_per_mm: float = 5.0
    tip_law: str = "linear"
    tip_stiffening_per_mm: float = 0.2
    layers: tuple = ()

    def __post_init__(self):
        for name in ("k_N_per_mm", "c_Ns_per_mm", "puncture_force_N", "tip_stiffness_N_per_mm",
                     "tip_stiffening_per_mm"):
            _positive(name, getattr(self, name))
        if not 0 <= _number("cutting_force_N", self.cutting_force_N) <= self.puncture_force_N:
            raise InputError(
                f"cutting_force_N must be in [0, puncture_force_N={self.puncture_force_N}], "
                f"got {self.cutting_force_N}"
            )
        if self.tip_law not in TIP_LAWS:
            raise InputError(f"tip_law must be one of {', '.join(TIP_LAWS)}, got {self.tip_law!r}")
        object.__setattr__(self, "layers", _layers(self.layers))
        for layer in self.layers:
            if layer.force_N <= self.cutting_force_N:
                raise InputError(f"a layer's force_N ({layer.force_N}) must exceed cutting_force_N "
                                 f"({self.cutting_force_N}), or it would never stop the tip")

    @property
    def stiffening_per_mm(self) -> float:
        """The tip law's b: 0 for the linear law."""
        return 0.0 if self.tip_law == "linear" else self.tip_stiffening_per_mm

    @property
    def time_constant_s(self) -> float:
        """Creep time constant c/k."""
        return self.c_Ns_per_mm / self.k_N_per_mm


def creep(t, force, k, c):
    """Deformation under a force step applied at t = 0 (analytic Kelvin creep).

    ``ε(t) = F/k·(1 − exp(−k·t/c))`` in the units of ``force/k``.
    """
    return force / k * -jnp.expm1(-k * t / c)


def equilibrium_deformation(force, k):
    """Steady-state deformation under a constant force (Eq. 7): Δx = F/k."""
    return force / k
