"""What an identification is asked: the free parameters' search boxes and the identification's configuration."""

import math
from dataclasses import dataclass, field

from axial_jax.errors import InputError
from axial_jax.identification import detected
from axial_jax.identification.defaults import (RECORDING_OBJECTIVE, RECORDING_PRESLIDING_MM, RECORDING_SWARMS,
                                               REFINE_ROUNDS, RESTART_FACTOR)
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import KINDS, Objective
from axial_jax.optim import pattern
from axial_jax.optim import pso as pso_lib


class Bounds:
    """Search boxes by parameter name, (low, high) in the name's units; unnamed ones keep their default."""

    def __init__(self, **boxes):
        self._boxes = tuple(sorted((name, params_lib.box_pair(name, box)) for name, box in boxes.items()))

    def __iter__(self):
        return iter(dict(self._boxes))

    def __getitem__(self, name):
        return dict(self._boxes)[name]

    def __len__(self):
        return len(self._boxes)

    def items(self):
        return self._boxes

    def __eq__(self, other):
        return isinstance(other, Bounds) and self._boxes == other._boxes

    def __hash__(self):
        return hash(self._boxes)

    def __repr__(self):
        return f"Bounds({', '.join(f'{n}={b}' for n, b in self._boxes)})"

    def to_dict(self):
        return {n: list(b) for n, b in self._boxes}


@dataclass(frozen=True)
class IdentifyConfig:
    """Everything an identification needs besides the references and the scene.

    Attributes:
      pso: swarm hyperparameters (paper: m = 100, Iter = 100, Fit = 0.1, ω 1.2 → 0.2, α0 = 0.01,
        β = 2), with the fit target 0 and the stall rule on (15 iterations below 0.1 % relative
        progress): the paper's J <= 0.1 is an absolute number of its own twin setup and stops short of
        the minimum, so the stall rule decides (the command line's defaults are these).
      objective: fitness definition (ITAE over force and deformation by default).
      force_only_objective: the objective's kind where the references have no deformation channel (the force
        alone); None: ``objective``'s.
      fit: names of the free parameters (:mod:`axial_jax.model.parameters`); default the paper's (k, c).
      bounds: boxes that replace the free parameters' default boxes.
      repeats: independent identifications per reference, run as one batch (paper: 150).
      seed: PRNG seed; every swarm's stream is split from it.
      noise_floor_factor: a swarm also stops once its fitness is within this factor of the
        expected fitness at the truth given the recording's own noise
        (:func:`axial_jax.identification.diagnostics.noise_floor`);
        None: the config's fit target only.
      diagnostics: each reference's fit (R², RMS, the fitted signals) and the Gauss–Newton intervals of
        every free parameter at its estimate (one recorded rollout with a tangent per parameter).
      joint: the references are recordings of one tissue, fitted together by ``repeats`` swarms: the
        free parameters shared but for the offsets (contact_mm, force_bias_N) and ``per_recording``,
        which each recording has its own.
      per_recording: further free parameters each recording of a joint fit has its own.
      restart_factor: a swarm stopped by the stall rule with its fitness above this factor of its
        noise floor starts afresh while at least the stall window of iterations is left; None: never.
      detect: read the start from the recordings themselves before the search
        (:func:`axial_jax.identification.detected.from_recordings`): ``contact_mm``'s value and box (unless the
        scene's rig sets it), the capsule's puncture force and tip stiffness boxes, and with ``layers`` one
        internal layer per rupture after the capsule; what was found goes into the result
        (``contact_detected_mm``, ``layers_detected``). The recordings are read as a rig records them first: a
        force sensor's glitches left out (:func:`~axial_jax.identification.detected.without_glitches`), a noisy
        position followed smoothed (:func:`~axial_jax.identification.detected.steady_motion`), each said.
      layers: with ``detect``: "auto" (every rupture after the capsule), N (the N largest) or None.
      held: with ``detect``: names whose configured values detection keeps (the command line's ``--set``).
      force_only_presliding_mm: with ``detect``, on recordings of the force alone: the friction's presliding
        travel (σ0 follows the stiction level, :class:`axial_jax.model.friction.Friction`) where the scene's
        friction sets none; None: the scene's σ0.
      refine: the least-squares finish: each reference's best swarm (a joint fit's best) refined by a pattern
        search (:mod:`axial_jax.optim.pattern`) on the objective's squared errors, the estimate's fits and
        intervals then at the refined values; None: the best swarm's estimate as it is.
      force_only_insertion: with ``detect``, on recordings of the force alone: each fitted where its forward
        insertion advances; what follows it (the needle held at its deepest point, or withdrawn) and the stops
        within it are left out, said in a warning (:func:`axial_jax.identification.detected.insertions`). False:
        the whole recording.
      anchor_contacts: with ``detect`` and ``refine``, in a joint fit whose every recording's contact is free and
        boxed by the recordings: the finish moves the contacts alike until the median of their distances to the
        detected onsets is zero, then holds them there (their differences stay the swarms') and refines the rest.
    """

    pso: pso_lib.PSOConfig = field(default_factory=lambda: pso_lib.PSOConfig(fit_target=0.0, stall_iterations=15))
    objective: Objective = field(default_factory=Objective)
    force_only_objective: str | None = None
    fit: tuple = params_lib.DEFAULT_FIT
    bounds: Bounds = field(default_factory=Bounds)
    repeats: int = 1
    seed: int = 0
    noise_floor_factor: float | None = None
    diagnostics: bool = True
    joint: bool = False
    per_recording: tuple = ()
    restart_factor: float | None = None
    detect: bool = False
    layers: str | int | None = None
    held: tuple = ()
    force_only_presliding_mm: float | None = None
    refine: pattern.PatternConfig | None = None
    force_only_insertion: bool = False
    anchor_contacts: bool = False

    @classmethod
    def recording(cls, **fields) -> "IdentifyConfig":
        """The defaults of an identification from recordings (the command line's with ``--reference``): the
        start read from the recordings (``detect``), :data:`RECORDING_SWARMS` swarms whose stalled members
        restart above :data:`RESTART_FACTOR` × the noise floor, the :data:`RECORDING_OBJECTIVE` on a force-only
        recording, fitted over its insertion (``force_only_insertion``) with a presliding travel of
        :data:`RECORDING_PRESLIDING_MM`, the best swarm refined by least squares (``refine``, :data:`REFINE_ROUNDS`
        rounds), a joint fit's contacts anchored to the recordings' onsets (``anchor_contacts``); ``fields`` as the
        constructor's."""
        return cls(**{"repeats": RECORDING_SWARMS, "restart_factor": RESTART_FACTOR, "detect": True,
                      "force_only_objective": RECORDING_OBJECTIVE, "force_only_presliding_mm": RECORDING_PRESLIDING_MM,
                      "refine": pattern.PatternConfig(rounds=REFINE_ROUNDS), "force_only_insertion": True,
                      "anchor_contacts": True, **fields})

    def __post_init__(self):
        if not isinstance(self.repeats, int) or isinstance(self.repeats, bool) or self.repeats < 1:
            raise InputError(f"repeats must be a positive integer, got {self.repeats!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or not 0 <= self.seed < 2**32:
            raise InputError(f"seed must be an integer in [0, 2**32), got {self.seed!r}")
        if isinstance(self.fit, str):
            object.__setattr__(self, "fit", tuple(n.strip() for n in self.fit.split(",") if n.strip()))
        object.__setattr__(self, "fit", tuple(self.fit))
        if isinstance(self.bounds, dict):
            object.__setattr__(self, "bounds", Bounds(**self.bounds))
        if isinstance(self.per_recording, str):
            object.__setattr__(self, "per_recording",
                               tuple(n.strip() for n in self.per_recording.split(",") if n.strip()))
        object.__setattr__(self, "per_recording", tuple(self.per_recording))
        if self.per_recording and not self.joint:
            raise InputError("per_recording names parameters of a joint fit: set joint=True (several recordings)")
        object.__setattr__(self, "layers", detected.layers_request(self.layers, "layers"))
        if self.layers is not None and not self.detect:
            raise InputError("layers are read from the recordings: set detect=True")
        object.__setattr__(self, "held", tuple(self.held))
        if self.force_only_objective is not None and self.force_only_objective not in KINDS:
            raise InputError(f"force_only_objective must be one of {', '.join(KINDS)} (or none), "
                             f"got {self.force_only_objective!r}")
        travel = self.force_only_presliding_mm
        if travel is not None and (isinstance(travel, bool) or not isinstance(travel, (int, float))
                                   or not 0 < travel < math.inf):
            raise InputError(f"force_only_presliding_mm must be a positive number of mm (or none), got {travel!r}")
        if travel is not None and not self.detect:
            raise InputError("force_only_presliding_mm is the friction's on recordings: set detect=True")
        for name in ("noise_floor_factor", "restart_factor"):
            f = getattr(self, name)
            if f is not None and (isinstance(f, bool) or not isinstance(f, (int, float)) or not 1 <= f < math.inf):
                raise InputError(f"{name} must be a number >= 1 (or none), got {f!r}")
        if self.refine is not None and not isinstance(self.refine, pattern.PatternConfig):
            raise InputError(f"refine must be a PatternConfig (or none), got {self.refine!r}")
        for name in ("force_only_insertion", "anchor_contacts"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if self.force_only_insertion and not self.detect:
            raise InputError("force_only_insertion cuts recordings at their insertion's end: set detect=True")
