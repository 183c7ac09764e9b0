"""Measured puncture signals: a rig's recording or a twin's, and their CSV form.

Columns (header required): ``t_s, x_mm, force_N`` and, optionally,
``deformation_mm`` (tissue deformation, e.g. from vision or laser ranging),
``theta_deg`` (needle rotation) and ``target_mm`` (target displacement).
"""

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from axial_jax import inputs, units
from axial_jax.data.signals import Signals
from axial_jax.errors import InputError

REQUIRED = ("t_s", "x_mm", "force_N")
OPTIONAL = ("deformation_mm", "theta_deg", "target_mm")

MAX_BYTES = 1024 * inputs.MIB
"""Largest recording read: 20 million rows of five columns (2 million read in about 20 s)."""


@dataclass(frozen=True)
class Reference:
    """A puncture recording in mm·s·N; optional channels are None when not measured. ``weights_s``: the time each
    sample stands for where that is not what its times say (the samples of a recording some were left out of,
    :meth:`subset`); None: from its times (:meth:`sample_weights_s`)."""

    t_s: np.ndarray
    x_mm: np.ndarray
    force_N: np.ndarray
    deformation_mm: Optional[np.ndarray] = None
    theta_deg: Optional[np.ndarray] = None
    target_mm: Optional[np.ndarray] = None
    weights_s: Optional[np.ndarray] = None

    def __post_init__(self):
        n = len(self.t_s)
        if n < 2:
            raise InputError(f"reference needs at least two samples, got {n}")
        if self.weights_s is not None and len(self.weights_s) != n:
            raise InputError(f"reference weights_s has {len(self.weights_s)} samples, t_s has {n}")
        for name in REQUIRED + OPTIONAL:
            a = getattr(self, name)
            if a is None:
                continue
            if len(a) != n:
                raise InputError(f"reference column {name} has {len(a)} samples, t_s has {n}")
            bad = ~np.isfinite(a)
            if bad.any():
                raise InputError(f"reference column {name} has a non-finite value at sample {int(np.argmax(bad)) + 1}")
        steps = np.diff(self.t_s)
        if (steps < 0).any():
            raise InputError(f"reference time t_s decreases at sample {int(np.argmax(steps < 0)) + 2}")
        if not (steps > 0).any():
            raise InputError(f"reference time t_s never advances: all {n} samples at {self.t_s[0]:g} s")

    @property
    def has_deformation(self) -> bool:
        return self.deformation_mm is not None

    @property
    def columns(self):
        return tuple(n for n in REQUIRED + OPTIONAL if getattr(self, n) is not None)

    @property
    def sample_interval_s(self) -> float:
        """The recording's median sample interval (between distinct times)."""
        steps = np.diff(self.t_s)
        return float(np.median(steps[steps > 0]))

    def sample_weights_s(self) -> np.ndarray:
        """The time each sample stands for: half the span to each neighbour (every sample of a regular
        recording its interval; the inner samples of a repeated time, as a digitised vertical drop has, none), or
        ``weights_s`` where given."""
        if self.weights_s is not None:
            return self.weights_s
        gaps = np.diff(self.t_s)
        return (np.r_[gaps[0], gaps] + np.r_[gaps, gaps[-1]]) / 2

    def _grid(self, dt):
        """Each sample's time since the first, the simulation grid on that clock, each sample's nearest step."""
        since = self.t_s - self.t_s[0]
        t = np.arange(int(math.floor(since[-1] / dt + 1e-9)) + 1) * dt
        return since, t, np.clip(np.rint(since / dt).astype(np.int64), 0, len(t) - 1)

    def samples_per_step(self, dt: float) -> np.ndarray:
        """Per step of the grid of :meth:`signals`, how many independent samples its weighted mean is worth,
        ``(Σw)²/Σw²`` (the count where the samples stand for equal times; 0 on a step with none)."""
        _, t, step = self._grid(dt)
        w = self.sample_weights_s()
        total, squares = (np.bincount(step, weights=a, minlength=len(t)) for a in (w, w * w))
        return np.where(squares > 0, total**2 / np.maximum(squares, 1e-300), 0.0)

    def signals(self, dt: float) -> Signals:
        """The recording on a simulation grid of step dt, in SI.

        The needle's motion (x, rotation) is interpolated linearly onto every step; the needle
        starts at rest where the recording starts. The measured force and deformation are
        compared where they were measured: each sample at its nearest step (several samples
        on one step are averaged, each by the time it stands for, :meth:`sample_weights_s`), and a
        step's objective weight is the time its samples stand for (zero on steps with none), so
        an irregular or digitised recording weighs each stretch of time alike however densely it
        was sampled there. On a recording sampled on the grid itself this is every step with
        weight dt. Time counts from the first sample.
        """
        since, t, step = self._grid(dt)
        at = lambda a: np.interp(t, since, a) if a is not None else np.zeros_like(t)
        w = self.sample_weights_s()
        weight = np.bincount(step, weights=w, minlength=len(t))
        mean = lambda a: (np.bincount(step, weights=w * a, minlength=len(t)) / np.where(weight > 0, weight, 1.0)
                          if a is not None else np.zeros_like(t))
        return Signals(t, units.mm_to_m(at(self.x_mm)), np.deg2rad(at(self.theta_deg)), mean(self.force_N),
                       units.mm_to_m(mean(self.deformation_mm)), weight)

    def subset(self, keep) -> "Reference":
        """The recording's samples ``keep`` (a slice, a boolean mask or indices in order), every channel, each
        standing for the time it stood for in the whole (the samples beside a stop left out do not stand for it)."""
        cut = {name: getattr(self, name) for name in REQUIRED + OPTIONAL}
        return Reference(**{name: None if a is None else a[keep] for name, a in cut.items()},
                         weights_s=self.sample_weights_s()[keep])

    def at_samples(self, values, dt: float) -> np.ndarray:
        """Per-step values of a simulation (…, T) at the recording's samples (…, N): each sample's nearest step's,
        where :meth:`signals` compares it (so a fit's residual is the one its objective saw; interpolated between
        steps, a sample just after a step where the simulated force drops would read part of the drop)."""
        _, _, step = self._grid(dt)
        return np.asarray(values)[..., step]

    def to_csv(self) -> str:
        """The recording as :func:`read_csv` reads it: a header, floats to 9 significant digits."""
        names, text = self.columns, io.StringIO()
        w = csv.writer(text, lineterminator="\n")
        w.writerow(names)
        for row in zip(*(getattr(self, n) for n in names)):
            w.writerow([f"{v:.9g}" for v in row])
        return text.getvalue()


def read_csv(path) -> Reference:
    """Read and validate a reference CSV; any problem is an :class:`InputError`."""
    path = Path(path)
    try:
        with inputs.open_file(path, "reference", MAX_BYTES, "r", newline="") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise InputError(f"reference file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"cannot read reference {path}: {e}") from None
    if not rows:
        raise InputError(f"reference {path} is empty")
    header = [h.strip() for h in rows[0]]
    for name in REQUIRED:
        if name not in header:
            raise InputError(f"reference {path} has no column {name!r} (header: {','.join(header)})")
    data = {}
    for name in REQUIRED + OPTIONAL:
        if name not in header:
            continue
        i = header.index(name)
        values = []
        for r, row in enumerate(rows[1:], start=2):
            try:
                values.append(float(row[i]))
            except (IndexError, ValueError):
                raise InputError(f"reference {path} line {r}: column {name} is not a number") from None
        data[name] = np.asarray(values)
    return Reference(**data)
