"""Tissue presets: the ranges a seeded trial's tissue is drawn from, as data (the command line lists their names
without importing the library; :mod:`axial_jax.control.trials` draws from them).

A trial's tissue draws ``k`` and ``c`` uniformly over a preset's range and scales
the scene's friction levels (Coulomb, stiction, viscous) by a log-uniform factor
(equal odds for halving and doubling; a gel's or an organ's lubrication varies by
factors, not by fixed amounts):

* ``phantom`` (the bionic prostate phantom): k ∈ [1.913, 2.418] N/mm and
  c ∈ [0.521, 1.001] N·s/mm, the spread of the paper's 20 phantom identifications
  (docs/model.md §8.1); friction scale ∈ [0.15, 2.6] (ours, calibrated with the scene's
  cutting force so the direct positioning and depth experiments land where the
  paper's Figs. 16-17 did, docs/model.md §7; it scales whatever friction the scene holds).
* ``pig_kidney``: k ∈ [1.645, 2.631] N/mm and c ∈ [0.296, 1.222] N·s/mm (the
  paper's pig-kidney spread); friction scale ∈ [0.15, 3.0] (ours, wider: a real
  organ's surface varies more than a gel's).
"""

from dataclasses import dataclass

from axial_jax.errors import InputError


def _range(name, value):
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a pair [low, high], got {value!r}") from None
    if not 0 < lo <= hi < float("inf"):
        raise InputError(f"{name} must satisfy 0 < low <= high, got [{lo}, {hi}]")
    return lo, hi


@dataclass(frozen=True)
class TissuePreset:
    """Ranges a trial's tissue is drawn from: k, c uniform (mm·s·N), the friction factor log-uniform."""

    k_N_per_mm: tuple
    c_Ns_per_mm: tuple
    friction_scale: tuple

    def __post_init__(self):
        for name in ("k_N_per_mm", "c_Ns_per_mm", "friction_scale"):
            object.__setattr__(self, name, _range(name, getattr(self, name)))


PRESETS = {
    "phantom": TissuePreset((1.913, 2.418), (0.521, 1.001), (0.15, 2.6)),
    "pig_kidney": TissuePreset((1.645, 2.631), (0.296, 1.222), (0.15, 3.0)),
}
