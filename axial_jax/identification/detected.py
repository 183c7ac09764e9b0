"""A recording's own contact and ruptures as an identification's starting values and boxes.

On a recording (not the twin's own reference) the scene's gap says nothing about where the tip
met the tissue, and a tissue's layers are not known beforehand. :func:`from_recording` reads both
from the recording (:mod:`axial_jax.data.events`): a free ``contact_mm`` (when the user neither set
it nor boxed it) takes the detected onset and a box of ±:data:`CONTACT_BOX_MM` clipped to the
recording (one that is not free keeps the scene's: a rotating needle's inertial force can rise
before contact); with ``layers`` ("auto", or N for the N largest drops) each force drop after the
capsule becomes one internal layer with narrow boxes around its depth, force and own loading
stiffness, freed. Where the recording shows the capsule's rupture, the puncture force's, tip stiffness's
and cutting force's boxes narrow around its peak, its rise's mean slope and the level after its drop
(without ``layers``, only those that are free: a swarm otherwise readily takes a capsule that ruptures
at contact). A free ``force_bias_N`` (the sensor's tare)
starts at the force before contact and searches within :data:`TARE_NOISE_FACTOR` noise standard deviations of
it, where the recording has a pre-contact window. A free ``friction_scale`` searches
:data:`RECORDING_FRICTION_BOX` unless boxed, and a free ``k_N_per_mm`` on a recording of force alone
:data:`FORCE_ONLY_K_BOX`. A recording's fit may step coarser than the scene where its needle moves slowly
(:func:`timestep_s`).
"""

import math
from dataclasses import dataclass, replace

import numpy as np

from axial_jax.data import events
from axial_jax.data.reference import Reference
from axial_jax.errors import InputError
from axial_jax.model import interaction
from axial_jax.model import parameters as params_lib
from axial_jax.model.scene import Config
from axial_jax.model.tissue import Layer

TRAVEL_PER_STEP_MM = 0.008
"""A recording's fit steps at most this far along the needle's travel (:func:`timestep_s`): an 8 mm/s insertion's
step at the scene's 1 ms, whose fits are as close to the noise as slower ones'; 1 mm/s at 4 ms fits as at 1 ms, and
2–4 mm/s at 2–3 ms as at 1 ms (benchmarks/RESULTS.md)."""

MAX_STEP_FACTOR = 4
"""… and at most this many of the scene's own timesteps at once."""

CONTACT_BOX_MM = 2.0
"""Half-width of contact_mm's box around the detected contact, mm."""

PUNCTURE_FACTOR = 1.25
"""The puncture force is searched within this factor of the capsule's peak above the tare."""

RECORDING_FRICTION_BOX = (0.01, 10.0)
"""``friction_scale``'s box on a recording: a real tissue's friction may lie far below the scene's phantom (its
default box reaches 0.1 of it)."""

FORCE_ONLY_K_BOX = (0.5, 200.0)
"""``k_N_per_mm``'s box on a recording without a deformation channel: force alone sees the Kelvin body only as
the lag and give of its depth (a deformation ε = F/k), so a body far stiffer than the prostate's range (a fixture,
a thin sample) must be reachable as well as a softer one."""

TARE_NOISE_FACTOR = 2.0
"""``force_bias_N``'s box: the pre-contact median ± this × the recording's noise std (the median of a window of
tens of samples or more, even of correlated noise, lies well within it)."""

CUTTING_BELOW, CUTTING_ABOVE = 20.0, 1.1
"""The cutting force is searched from the level after the capsule's drop (above the tare) ÷ the first to × the
second: that level is the cutting force plus the friction along the inserted length, so it bounds it from above."""

TIP_BELOW, TIP_ABOVE = 10.0, 4.0
"""The tip stiffness is searched from its capsule rise's mean slope ÷ the first to × the second (a convex
law starts below its mean slope; the tissue's yield lowers the slope)."""

QUADRATIC_TIP_BELOW = 100.0
"""… ÷ this under the quadratic law: a capsule that rises as u² starts nearly flat (its stiffening's box,
:data:`axial_jax.model.parameters.QUADRATIC_STIFFENING_BOX`, then gives the curvature)."""

LAYER_BEFORE_MM = 2.0
"""A layer's depth box reaches this far before the onset of its rise (the tissue yields ahead of the tip), mm."""

LAYER_AFTER_MM = 0.25
"""… and this far after it (never past its rupture), mm."""

RUPTURE_AFTER_MM = 0.5
"""A layer's rupture-depth box reaches this far after the drop's x (read up to 0.3 mm early: the smoothing), mm."""

LAYER_FORCE_MARGIN = 0.2
"""A layer's force box: from (1 − this) × its drop to its peak above the tare plus this × its drop."""

LAYER_NAMES = ("depth_mm", "rupture_mm", "force_N")
"""What each detected layer frees (``layerI_<name>``): its depth, the depth at which it ruptures and its
rupture force, which set its own loading stiffness (the exponential law's stiffening stays the tip's). A
rupture's depth, where the recording drops, is sharp; searched by stiffness, a layer's slope and start
trade against each other along a narrow valley that a swarm rarely follows."""


@dataclass(frozen=True)
class Setup:
    """The configuration, free names and boxes an identification of the recording starts from."""

    config: Config
    fit: tuple
    bounds: dict
    contact_mm: float
    layers: tuple  # the Rupture of each detected layer, by depth
    contacts_mm: tuple = ()  # with several recordings, each one's detected contact
    own_boxes: dict = None  # {name: each recording's own box}: where a joint fit's copies of an offset search
    start: dict = None  # {name: value} where a search starts that the configuration does not hold (friction_scale)


def as_recorded(references, insertion_only: bool) -> tuple:
    """The recordings as the twin is fitted to them, and a note of each change: a force sensor's glitches left out
    (:func:`without_glitches`); with ``insertion_only``, recordings of the force alone cut at their insertion's end
    (:func:`insertions`); a noisy position followed smoothed (:func:`steady_motion`)."""
    refs, notes = without_glitches(references)
    if insertion_only and not any(r.has_deformation for r in refs):
        refs, cut = insertions(refs)
        notes += cut
    refs, smoothed = steady_motion(refs)
    return refs, notes + smoothed


def _which(i: int, references) -> str:
    """A note's lead naming the recording, where there are several."""
    return f"recording {i + 1} of {len(references)}: " if len(references) > 1 else ""


def without_glitches(references) -> tuple:
    """Each recording without its force's glitches (:func:`axial_jax.data.events.glitches`: a sensor's spike, which
    a rupture's detection would take for one and the fit would miss by its height), and a note for each one that
    had some."""
    out, notes = [], []
    for i, ref in enumerate(references):
        spikes = events.glitches(ref)
        out.append(ref.subset(np.setdiff1d(np.arange(len(ref.t_s)), spikes)) if spikes.size else ref)
        if spikes.size:
            at = ", ".join(f"{x:.2f}" for x in ref.x_mm[spikes[:5]]) + (", ..." if spikes.size > 5 else "")
            notes.append(f"{_which(i, references)}{spikes.size} force sample(s) leave the level around them and come "
                         f"back (a sensor's glitch, beyond {events.GLITCH_NOISE_FACTOR:g} × the noise; at x = {at} mm): "
                         "left out")
    return out, notes


WITHDRAWN_MM = 0.2
"""A needle that ends this far or farther short of its deepest x was withdrawn after the insertion, not held."""


def insertions(references) -> tuple:
    """Each recording's forward insertion: up to its end (:func:`axial_jax.data.events.insertion_end`) and without
    the stops within it (:func:`axial_jax.data.events.pauses`), and a note for each recording with samples left out.

    Where the needle stands the twin's force is not a tissue's: stopped, its tip force vanishes and the relaxing
    tissue drags the shaft on (the force climbs back), where a tissue's stress relaxes (the force decays), and its
    friction reverses on a withdrawal. A recording of the force alone is fitted over what the twin draws; through a
    stop the twin still stands as long as the needle did (it follows x between the samples kept)."""
    out, notes = [], []
    for i, ref in enumerate(references):
        end, stood = events.insertion_end(ref), events.pauses(ref)
        keep = np.setdiff1d(np.arange(end), stood)
        out.append(ref if len(keep) == len(ref.t_s) else ref.subset(keep))
        which = _which(i, references)
        if stood.size:
            runs = np.split(stood, np.flatnonzero(np.diff(stood) > 1) + 1)
            took = sum(float(ref.t_s[run[-1]] - ref.t_s[run[0]]) for run in runs)
            at = ", ".join(f"{float(ref.x_mm[run[0]]):.2f}" for run in runs[:3]) + (", ..." if len(runs) > 3 else "")
            notes.append(f"{which}the {stood.size} sample(s) ({took:.3g} s) where the needle stands during the "
                         f"insertion (at x = {at} mm) are left out: a recording of the force alone is fitted where "
                         "the needle advances (force_only_insertion; the command line's --whole-recording keeps them)")
        if end == len(ref.t_s):
            continue
        deepest, back = float(ref.x_mm[end - 1]), float(ref.x_mm[end - 1] - ref.x_mm[-1])
        how = f"withdrawn by {back:.3g} mm" if back >= WITHDRAWN_MM else "held"
        notes.append(f"{which}the {len(ref.t_s) - end} sample(s) ({float(ref.t_s[-1] - ref.t_s[end - 1]):.3g} s) "
                     f"after the needle's deepest x = {deepest:.2f} mm, where it is {how}, are left out: a recording "
                     "of the force alone is fitted over its insertion (force_only_insertion; the command line's "
                     "--whole-recording keeps them)")
    return out, notes


SPEED_TOLERANCE = 0.003
"""Where a recording's position carries noise, the twin's needle follows it smoothed so that its speed errs by at
most about this share of the insertion's (:func:`steady_motion`)."""

SMOOTHED_SAMPLES = 5
"""A smoothing window shorter than this many sample intervals is none: the position is followed as recorded (its
speed's noise from one sample to the next is then below 1.4 %)."""


def steady_motion(references) -> tuple:
    """Each recording with its position smoothed where its noise would make the twin's needle speed err by more
    than :data:`SPEED_TOLERANCE`, and a note for each one smoothed.

    The twin's needle follows the recorded x from sample to sample, and the friction depends on its speed: 5 µm of
    noise on a 7.2 mm/s insertion sampled every 3 ms makes that speed err by a third, and the fit misses by ten
    times the force's noise (generator seed 9: R² 0.976 against 0.9995; smoothed, 0.9995). A moving mean over a
    window W averages the noise σ (:func:`axial_jax.data.events.motion_noise`) to a speed error of about
    σ·√(12·Δt)/W^(3/2) at the sample interval Δt, so W is the shortest that keeps it within the tolerance."""
    out, notes = [], []
    for i, ref in enumerate(references):
        sigma, speed, step = events.motion_noise(ref), events.speed_mm_s(ref), ref.sample_interval_s
        window = (sigma * math.sqrt(12.0 * step) / (SPEED_TOLERANCE * speed)) ** (2 / 3) if speed > 0 else 0.0
        half = int(round(window / step / 2))
        if window < SMOOTHED_SAMPLES * step or 2 * half + 2 > (ref.t_s[-1] - ref.t_s[0]) / step:
            out.append(ref)
            continue
        out.append(replace(ref, x_mm=_moving_mean(ref.t_s, ref.x_mm, half, step)))
        notes.append(f"{_which(i, references)}the needle's x carries {sigma * 1e3:.3g} µm of noise: the twin follows it smoothed over "
                     f"{(2 * half + 1) * step * 1e3:.3g} ms (a moving mean), so that its speed, on which the friction "
                     f"depends, errs by about {SPEED_TOLERANCE:.1%} at most")
    return out, notes


def _moving_mean(t, x, half: int, step: float):
    """``x`` at the times ``t`` averaged over ±``half`` samples of a uniform grid of ``step`` (irregular samples
    interpolated onto it), each end continued by its point reflection, so a straight motion stays straight."""
    since = t - t[0]
    grid = np.arange(int(since[-1] / step) + 2) * step
    on = np.interp(grid, since, x)
    padded = np.concatenate([2 * on[0] - on[half:0:-1], on, 2 * on[-1] - on[-2:-half - 2:-1]])
    return np.interp(since, grid, np.convolve(padded, np.full(2 * half + 1, 1.0 / (2 * half + 1)), mode="valid"))


SPEEDS_DIFFER = 1.2
"""Recordings whose speeds span this ratio or more see the friction's velocity dependence."""


def speeds_seen(references, config: Config, fit, bounds: dict, held=()) -> tuple:
    """The names a joint fit of ``references`` adds to ``fit``: the friction's velocity dependence
    (:data:`~axial_jax.model.parameters.FRICTION_SHAPE`) where the recordings' speeds span
    :data:`SPEEDS_DIFFER` or more, the friction's level is free and its law LuGre, and none of those names is
    given (free, boxed or held); else none. One speed cannot tell a viscous friction from a higher level, several
    can, and a fit without it draws each speed's friction with the others' (generated at 3, 5 and 8 mm/s with a
    viscous term: R² 0.86-0.97, against 0.994-0.996 with it)."""
    shape = params_lib.FRICTION_SHAPE
    if (len(references) < 2 or "friction_scale" not in fit or config.friction.model != "lugre"
            or any(n in fit or n in bounds or n in held for n in shape)):
        return ()
    speeds = [events.speed_mm_s(r) for r in references]
    return shape if min(speeds) > 0 and max(speeds) >= SPEEDS_DIFFER * min(speeds) else ()


def timestep_s(references, dt: float) -> float:
    """The simulation step of a fit of ``references``: the scene's ``dt`` times the largest whole factor, up to
    :data:`MAX_STEP_FACTOR`, at which the fastest recording's needle advances at most :data:`TRAVEL_PER_STEP_MM` a
    step. A fit's time is its steps', so a slow insertion fits in the time of a faster one."""
    speed = max(events.speed_mm_s(r) for r in references)
    if not 0 < speed < np.inf:
        return dt
    return dt * int(np.clip(np.floor(TRAVEL_PER_STEP_MM / (speed * dt) + 1e-9), 1, MAX_STEP_FACTOR))


def layers_request(value, source: str):
    """``"auto"``, a positive int N, or None; anything else is an :class:`InputError` naming ``source``."""
    if value is None or value == "auto":
        return value
    if isinstance(value, str) and value.strip().isdigit():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{source} must be 'auto' or a positive number of layers, got {value!r}")
    return value


def from_recording(reference: Reference, config: Config, fit, bounds: dict, held=(), layers=None) -> Setup:
    """The identification's start on ``reference``: contact (unless ``held`` or boxed) and, with
    ``layers``, one internal layer per detected rupture after the capsule."""
    contact = events.contact_mm(reference)
    fit, bounds = tuple(fit), dict(bounds)
    x = reference.x_mm
    if "contact_mm" not in held and "contact_mm" not in bounds and "contact_mm" in fit:
        config = params_lib.with_values(config, {"contact_mm": contact})
        bounds["contact_mm"] = (max(float(x.min()), contact - CONTACT_BOX_MM),
                                min(float(x.max()), contact + CONTACT_BOX_MM))
    if "friction_scale" in fit and "friction_scale" not in bounds:
        bounds["friction_scale"] = RECORDING_FRICTION_BOX
    if "k_N_per_mm" in fit and "k_N_per_mm" not in bounds and not reference.has_deformation:
        bounds["k_N_per_mm"] = FORCE_ONLY_K_BOX
        if "k_N_per_mm" not in held:  # the start below reads depths as if the tissue stood still
            config = params_lib.with_values(config, {"k_N_per_mm": FORCE_ONLY_K_BOX[1]})
    if layers is not None and config.tissue.layers:
        raise InputError(f"--layers detects the tissue's layers, but its [tissue] already lists "
                         f"{len(config.tissue.layers)}: give one or the other")
    tare_free = "force_bias_N" in fit and "force_bias_N" not in bounds and "force_bias_N" not in held
    capsule_read = layers is not None or any(n in fit for n in CAPSULE)
    noise = events.noise_std(reference) if tare_free or capsule_read else None  # once: it reads the whole file
    tare_box = _tare_box(reference, contact, noise) if tare_free else None
    if tare_box:
        config = params_lib.with_values(config, {"force_bias_N": float(np.mean(tare_box))})
        bounds["force_bias_N"] = tare_box
    found = events.ruptures(reference, contact, noise) if capsule_read else []
    tare = _tare(reference, contact)
    if layers is None:
        baseline = _baseline(reference, found, contact, tare) if found else None
        if found:  # the capsule's boxes for what is free; the scene's values stay where nothing is
            config, fit, bounds = _capsule(config, fit, bounds, held + tuple(n for n in CAPSULE if n not in fit),
                                           found[0], tare, reference, contact, baseline, held)
        return Setup(config, fit, bounds, contact, (), start=_friction(config, fit, bounds, held, reference, baseline))
    if not found:
        raise InputError("--layers: the recording's force never drops above its noise: no capsule rupture found")
    capsule, internal = found[0], found[1:]
    if layers != "auto":
        if layers > len(internal):
            raise InputError(f"--layers {layers}: the recording shows {len(internal)} rupture(s) after the "
                             f"capsule (force drops above its noise)")
        internal = sorted(sorted(internal, key=lambda r: -r.drop_N)[:layers], key=lambda r: r.x_mm)
    baseline = _baseline(reference, [capsule, *internal], contact, tare)
    config, fit, bounds = _capsule(config, fit, bounds, held, capsule, tare, reference, contact, baseline, held)
    config, fit, bounds = _layers(config, fit, bounds, capsule, internal, contact, tare, baseline)
    return Setup(config, fit, bounds, contact, tuple(internal),
                 start=_friction(config, fit, bounds, held, reference, baseline))


def from_recordings(references, config: Config, fit, bounds: dict, held=(), layers=None) -> Setup:
    """:func:`from_recording` of several recordings of one tissue: the layers from the first (they are the
    tissue's); a detected offset's box (``contact_mm``: the detected contact ± :data:`CONTACT_BOX_MM` within the
    recording; ``force_bias_N``: :func:`_tare_box`) holds every recording's, and each recording's own copy
    searches its own (``own_boxes``)."""
    setup = from_recording(references[0], config, fit, bounds, held, layers)
    if len(references) == 1:
        return setup
    contacts = tuple(events.contact_mm(r) for r in references)
    boxes = {"contact_mm": [(max(float(r.x_mm.min()), c - CONTACT_BOX_MM), min(float(r.x_mm.max()), c + CONTACT_BOX_MM))
                            for r, c in zip(references, contacts)],
             "force_bias_N": [_tare_box(r, c, events.noise_std(r)) for r, c in zip(references, contacts)]}
    out, own, config = dict(setup.bounds), {}, setup.config
    for name, each in boxes.items():
        if name in held or name in bounds or name not in setup.fit or None in each:
            continue
        out[name] = (min(lo for lo, _ in each), max(hi for _, hi in each))
        config = params_lib.with_values(config, {name: float(np.mean(out[name]))})
        own[name] = tuple(each)
    return replace(setup, config=config, bounds=out, contacts_mm=contacts, own_boxes=own)


def _tare_box(reference, contact, noise):
    """The tare's box (:data:`TARE_NOISE_FACTOR` × ``noise``), or None where the recording has no pre-contact
    window of at least :data:`axial_jax.data.events.MIN_WINDOW` samples."""
    before = reference.force_N[events.pre_contact(reference, contact)]
    if before.size < events.MIN_WINDOW:
        return None
    tare, half = float(np.median(before)), TARE_NOISE_FACTOR * noise
    lo, hi = params_lib.PHYSICAL["force_bias_N"]
    return (max(lo, tare - half), min(hi, tare + half))


def _tare(reference, contact):
    """The force before contact (the sensor's tare), or the first sample's without a pre-contact window."""
    before = reference.force_N[reference.x_mm <= contact]
    return float(np.median(before)) if before.size else float(reference.force_N[0])


CAPSULE = ("puncture_force_N", "tip_stiffness_N_per_mm", "cutting_force_N")
"""What the capsule's rupture boxes: its peak, its rise's mean slope, the level after its drop."""


def _capsule(config, fit, bounds, held, capsule, tare, reference, contact, baseline, given):
    """The puncture force's, tip stiffness's and cutting force's boxes from the capsule's rupture, the tip
    law's start fitted to its rise (:func:`_rise_law`) and the cutting force's at the ``baseline``'s level;
    ``given``: what of ``held`` the user holds."""
    config, fit, bounds = _puncture(config, fit, bounds, held, capsule.force_N - tare, given)
    config, fit, bounds = _tip(config, fit, bounds, held, (capsule.force_N - tare) / max(capsule.depth_mm, 1e-3))
    config = _rise_law(config, fit, bounds, held, reference, contact, capsule, tare)
    return _cutting(config, fit, bounds, held, capsule.force_N - capsule.drop_N - tare,
                    baseline[0] if baseline else None)


FRICTION_SPAN_MM = 3.0
"""The friction's slope is read where the levels it is read from span at least this much depth, mm."""


def _baseline(reference, found, contact, tare):
    """(cutting level at the surface, slope in N/mm) of the line through the levels the force falls to after
    each rupture and the level it ends at, against depth: between ruptures the force is the cutting force plus
    the friction along the inserted length, so these levels lie on one line; None where they span less than
    :data:`FRICTION_SPAN_MM`."""
    end = int(np.argmax(reference.x_mm))
    tail = reference.x_mm[: end + 1] > reference.x_mm[end] - events.MERGE_MM
    depth = [r.depth_mm for r in found]
    level = [r.force_N - r.drop_N - tare for r in found]
    if reference.x_mm[end] > found[-1].x_mm + events.MERGE_MM:
        depth.append(float(reference.x_mm[end] - contact))
        level.append(float(np.median(reference.force_N[: end + 1][tail])) - tare)
    if max(depth) - min(depth) < FRICTION_SPAN_MM:
        return None
    slope, intercept = np.polyfit(depth, level, 1)
    return float(intercept), float(slope)


def _friction(config, fit, bounds, held, reference, baseline) -> dict:
    """``{"friction_scale": value}``, a free friction scale's start: where the scene's friction per inserted length
    at the recording's speed draws the ``baseline``'s slope; ``{}`` where it is not free or there is none."""
    name = "friction_scale"
    if name not in fit or name in held or baseline is None:
        return {}
    moving = reference.x_mm > reference.x_mm[0] + events.MERGE_MM
    x, t = reference.x_mm[moving], reference.t_s[moving]
    speed = (x[-1] - x[0]) / (t[-1] - t[0]) if x.size > 1 and t[-1] > t[0] else 0.0
    per_mm = config.friction.per_length_N_per_mm(speed) if speed > 0 else 0.0
    if baseline[1] <= 0 or per_mm <= 0:
        return {}
    return {name: float(np.clip(baseline[1] / per_mm, *(bounds.get(name) or RECORDING_FRICTION_BOX)))}


RISE_STIFFENINGS = 48
"""Stiffenings tried (log-spaced over the free stiffening's box) when the tip law is fitted to the capsule's rise."""


def _rise_law(config, fit, bounds, held, reference, contact, capsule, tare):
    """A free tip stiffness (and stiffening) started at the tip law that fits the capsule's rise best, by least
    squares from the detected contact to the peak with the tissue taken as fixed (at a needle's speeds its damper
    holds it nearly still while the capsule loads): a start on the rise's curve, where its mean slope alone (under
    a law that stiffens) draws it far off."""
    law, values = config.tissue.tip_law, params_lib.values(config, 0.0)
    names = [n for n in ("tip_stiffness_N_per_mm", "tip_stiffening_per_mm")[:1 if law == "linear" else 2]
             if n in fit and n not in held]
    if "tip_stiffness_N_per_mm" not in names:
        return config
    box = lambda n: bounds.get(n) or params_lib.default_box(n, values[n], law)
    if law == "linear":
        stiffenings = np.zeros(1)
    elif "tip_stiffening_per_mm" in names:
        stiffenings = np.geomspace(*box("tip_stiffening_per_mm"), RISE_STIFFENINGS)
    else:
        stiffenings = np.array([values["tip_stiffening_per_mm"]])
    rise = (reference.x_mm > contact) & (reference.x_mm < capsule.x_mm)
    s, y = reference.x_mm[rise] - contact, reference.force_N[rise] - tare
    if s.size < 3:
        return config
    quadratic = float(law == "quadratic")
    shapes = [interaction.tip_force(s, 1.0, b, np, quadratic) for b in stiffenings]
    ks = [float(np.clip(g @ y / (g @ g), *box("tip_stiffness_N_per_mm"))) for g in shapes]
    best = int(np.argmin([np.sum((k * g - y) ** 2) for k, g in zip(ks, shapes)]))
    seed = {"tip_stiffness_N_per_mm": ks[best], "tip_stiffening_per_mm": float(stiffenings[best])}
    return params_lib.with_values(config, {n: seed[n] for n in names})


def _puncture(config, fit, bounds, held, peak, given):
    """The puncture force at the capsule's peak above the tare, boxed within :data:`PUNCTURE_FACTOR`; a cutting
    force the user did not give (not in ``given``) that would reach that peak (a weak capsule under the scene's
    cutting force) at the scene's ratio to it."""
    name = "puncture_force_N"
    if name in held or name in bounds or peak <= 0:
        return config, fit, bounds
    tissue, values = config.tissue, {name: peak}
    if "cutting_force_N" not in given and tissue.cutting_force_N >= peak:
        values["cutting_force_N"] = tissue.cutting_force_N * peak / tissue.puncture_force_N
    config = params_lib.with_values(config, values)
    if name in fit:
        bounds[name] = (peak / PUNCTURE_FACTOR, peak * PUNCTURE_FACTOR)
    return config, fit, bounds


def _tip(config, fit, bounds, held, slope):
    """The tip stiffness boxed around the capsule rise's mean slope (:data:`TIP_BELOW` or
    :data:`QUADRATIC_TIP_BELOW`, :data:`TIP_ABOVE`)."""
    name = "tip_stiffness_N_per_mm"
    if name in held or name in bounds or name not in fit or slope <= 0:
        return config, fit, bounds
    below = QUADRATIC_TIP_BELOW if config.tissue.tip_law == "quadratic" else TIP_BELOW
    bounds[name] = (max(slope / below, params_lib.PHYSICAL[name][0]), slope * TIP_ABOVE)
    return params_lib.with_values(config, {name: slope}), fit, bounds


def _cutting(config, fit, bounds, held, level, surface=None):
    """The cutting force boxed below the level after the capsule's drop (:data:`CUTTING_BELOW`,
    :data:`CUTTING_ABOVE`), starting at the ``surface`` level of the line the force's levels lie on (half the
    level without one)."""
    name = "cutting_force_N"
    if name in held or name in bounds or name not in fit or level <= 0:
        return config, fit, bounds
    bounds[name] = box = (level / CUTTING_BELOW, level * CUTTING_ABOVE)
    start = level / 2 if surface is None else float(np.clip(surface, *box))
    return params_lib.with_values(config, {name: start}), fit, bounds


def _layers(config, fit, bounds, capsule, internal, contact, tare, baseline):
    """One layer per rupture, its depth, rupture depth and force freed in narrow boxes (each depth's from
    :data:`LAYER_BEFORE_MM` before where the recording shows it to :data:`LAYER_AFTER_MM`, the rupture's
    :data:`RUPTURE_AFTER_MM`, after; the start's never past the rupture's), its force starting at its peak less
    the friction the ``baseline`` gives at its depth."""
    cutting, previous, layers = config.tissue.cutting_force_N, capsule.depth_mm, []
    tip = ((lambda r: r.force_N - tare - baseline[1] * r.depth_mm) if baseline else
           (lambda r: cutting + r.drop_N))  # the tip's force at its rupture
    for i, rupture in enumerate(internal, start=1):
        onset, depth = rupture.onset_mm - contact, rupture.depth_mm
        lo, hi = max(previous, onset - LAYER_BEFORE_MM), min(depth, onset + LAYER_AFTER_MM)
        if not lo < hi:
            lo, hi = previous, depth
        breaks = (max(hi, depth - LAYER_BEFORE_MM), depth + RUPTURE_AFTER_MM)
        force_box = ((1 - LAYER_FORCE_MARGIN) * rupture.drop_N,
                     rupture.force_N - tare + LAYER_FORCE_MARGIN * rupture.drop_N)
        layers.append(Layer(depth_mm=float(np.clip(onset, lo, hi)), rupture_mm=float(depth),
                            force_N=float(np.clip(tip(rupture), *force_box))))
        bounds[f"layer{i}_depth_mm"], bounds[f"layer{i}_rupture_mm"] = (lo, hi), breaks
        bounds[f"layer{i}_force_N"] = force_box
        fit += tuple(f"layer{i}_{name}" for name in LAYER_NAMES)
        previous = depth
    return replace(config, tissue=replace(config.tissue, layers=tuple(layers))), fit, bounds
