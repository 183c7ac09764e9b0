"""The result of a compensation study (``axial-jax compensate``) and the names of its modes."""

from dataclasses import dataclass

import numpy as np

from axial_jax.control import compensation
from axial_jax.control import trials as trials_lib
from axial_jax.control.patients import Cohort
from axial_jax.errors import InputError
from axial_jax.output.report import MODE_NAMES

MODES = ("direct", "nominal", "patient")
PREFIX = {mode: prefix for mode, (prefix, _) in MODE_NAMES.items()}
"""Result-key prefix of each mode (the output layer's :data:`~axial_jax.output.report.MODE_NAMES`)."""
ABS_KEY = {mode: key for mode, (_, key) in MODE_NAMES.items()}
"""Result key of each mode's |deviation| per puncture."""


def check_modes(modes) -> tuple:
    """The modes in canonical order."""
    modes = tuple(modes)
    if not modes or len(set(modes)) != len(modes) or any(m not in MODES for m in modes):
        raise InputError(f"modes must be distinct names among {', '.join(MODES)}, got {', '.join(modes) or 'none'}")
    return tuple(m for m in MODES if m in modes)


@dataclass
class Compensated:
    """A compensation study (``axial-jax compensate``): each experiment's record and what it ran with (mm·s·N).

    ``positioning`` and ``depth`` are the records of :func:`~axial_jax.control.experiments.positioning` and
    :func:`~axial_jax.control.experiments.depth` (None when not run), ``positioning_config`` and
    ``depth_config`` their :class:`~axial_jax.control.experiments.Positioning` and ``Depth``; ``nominal``
    the k and c the controller knows and where they came from.
    """

    modes: tuple
    nominal: dict
    controller: compensation.Compensation
    trial_config: trials_lib.TrialConfig
    cohort: Cohort
    positioning: dict
    positioning_config: object
    depth: dict
    depth_config: object
    scene: dict
    device: str
    wall_s: float

    @property
    def warnings(self) -> list:
        """Patients whose identification fell back to the nominal k, or whose plan found no velocity
        predicted to stay within the force limit, per experiment."""
        out = []
        for name in ("positioning", "depth"):
            patients = (getattr(self, name) or {}).get("patients", [])
            fallbacks = sum(p["fallback"] for p in patients)
            if fallbacks:
                out.append(f"{name}: {fallbacks} patient identification(s) fell back to the nominal k")
            unsafe = sum(p.get("plan") is not None and not p["plan"]["safe"] for p in patients)
            if unsafe:
                out.append(f"{name}: for {unsafe} patient(s) no correction velocity was predicted to stay within "
                           f"{100 * self.cohort.plan_force_fraction:g} % of the {self.controller.force_limit_N:g} N "
                           f"force limit")
        return out

    def to_dict(self) -> dict:
        """The result as ``result.json`` holds it."""
        out = {"command": "compensate", "modes": list(self.modes), "nominal": self.nominal,
               "controller": self.controller, "trial_config": self.trial_config, "cohort": self.cohort}
        for name in ("positioning", "depth"):
            if getattr(self, name) is not None:
                out[name], out[f"{name}_config"] = getattr(self, name), getattr(self, f"{name}_config")
        return dict(out, wall_s=self.wall_s, device=self.device, scene=self.scene, warnings=self.warnings)

    def save(self, out_dir):
        """The command's result directory: result.json and Figs. 16-17 (by the outputs layer)."""
        from axial_jax.output import plots, results

        results.write(out_dir, self.to_dict(), figures=plots.compensation(self))

    def summary(self) -> str:
        """One line: each experiment's coincidence and mean |deviation| per mode, and the time."""
        parts = []
        if self.positioning is not None:
            r, setup = self.positioning, self.positioning_config
            coincide = " → ".join(f"{m} {100 * r[f'{PREFIX[m]}_coincidence']:.0f} %" for m in self.modes)
            mean = ", ".join(f"{m} {np.mean(r[ABS_KEY[m]]):.3f} mm" for m in self.modes)
            parts.append(f"positioning ({len(r[ABS_KEY[self.modes[0]]])} punctures, {setup.depth_mm:g} mm): "
                         f"coincidence {coincide}; mean |deviation| {mean}")
        if self.depth is not None:
            r, d = self.depth, self.depth_config.depths_mm
            parts.append(f"depth {d[0]:g}-{d[-1]:g} mm: mean |deviation| " + ", ".join(
                f"{m} {np.min(r[f'{PREFIX[m]}_mean_mm']):.3f}-{np.max(r[f'{PREFIX[m]}_mean_mm']):.3f} mm"
                for m in self.modes))
        return "; ".join(parts) + f"; {self.wall_s:.1f} s"
