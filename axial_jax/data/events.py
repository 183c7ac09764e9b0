"""What a recording itself says: its noise, where the tip met the tissue, where structures ruptured.

Pure NumPy, on the recording alone (no model):

* :func:`noise_std` — the per-sample noise of a channel: the larger of the robust, detrended
  scatter of the pre-contact window (where the recording has one) and the median scatter about
  local quadratic fits over segments long enough to hold correlated (filtered, interpolated)
  noise; never below the recording's quantisation (step/√12).
* :func:`contact_mm` — the onset of the sustained force rise: a hinge (constant, then linear plus
  quadratic) fitted to the rise up to 90 % of the first peak (the first drop that stands above the
  noise after a quarter of the recording's rise); the tare drops out as the constant.
* :func:`ruptures` — force drops along the forward insertion that stand well above the noise,
  the capsule's first, each with the onset of the rise that ends in it.
"""

import functools
import inspect
import math
import weakref
from dataclasses import dataclass

import numpy as np

from axial_jax.data.reference import Reference

MAD_TO_STD = 1.4826
"""A normal distribution's standard deviation over its median absolute deviation."""

BIN_MM = 0.05
"""Width of the displacement bins that contact and rupture detection average the force over, mm."""

MAX_BINS = 5000
"""Most bins of a recording (a 250 mm insertion at BIN_MM)."""

SMOOTH_MM = 0.2
"""Running mean of the binned force before drops are measured, mm."""

DROP_MM = 1.0
"""A drop is the fall of the force within this much travel after a peak, mm."""

DROP_NOISE_FACTOR = 8.0
"""A rupture's drop stands this many noise standard deviations above the noise."""

MERGE_MM = 1.0
"""Drops whose peaks lie closer than this, mm, are one rupture."""

RISE_FRACTION = 0.9
"""The contact's hinge is fitted to the rise up to this fraction of the first peak above the start."""

HINGES = 100
"""Bins tried as a hinge in the first, coarse pass of an onset fit."""

END_MM = 0.02
"""The insertion ends at the first sample within this of the deepest x recorded (:func:`insertion_end`)."""

PAUSE_MM = 0.1
"""A pause is read over ±this much of the insertion's travel (:func:`pauses`)."""

PAUSE_SPEED_FRACTION = 0.05
"""The needle stands where its mean speed over that travel's time is below this share of the insertion's."""

PRE_CONTACT_MARGIN_MM = 0.5
"""The pre-contact window ends this far before the detected contact, mm."""

MIN_WINDOW = 32
"""Samples a pre-contact window needs to estimate the noise from."""

MIN_SEGMENTS = 16
"""Segments the scatter's median is taken over, at the fewest (the longest segments)."""

MAX_SEGMENTS = 64
"""Segments, evenly spread over the recording, that one segment length is judged on, at the most."""

SHORTEST_SEGMENT = 16
"""Samples of the shortest segment of the local quadratic fits."""

CORRELATION_SEGMENT = 64
"""Samples of the segments whose residuals' autocorrelation measures how far the noise is correlated."""

STRIDE_PER_CORRELATION = 1.2
"""The scatter takes every s-th sample, s the power of two at or above this many half-correlation lengths ..."""

MIN_STRIDED = 128
"""... keeping at least this many samples ..."""

UNCORRELATED = 1.5
"""... and every sample where that is at most this many (white noise's autocorrelation halves within one)."""

GLITCH_NOISE_FACTOR = 8.0
"""A run of force samples further than this many noise standard deviations from both samples beside it is a
glitch (:func:`glitches`)."""

GLITCH_SAMPLES = 3
"""The longest run of samples a glitch may span (a sensor's spike, a dropped reading held for a few samples)."""

MOTION_SEGMENT = 32
"""Samples of each segment over which the recorded position's own noise is read (:func:`motion_noise`)."""


@dataclass(frozen=True)
class Rupture:
    """A force drop along the insertion (mm·N): the peak's x and depth below the surface, the peak
    force as recorded (tare included), how far it fell, and the x where the rise to it began."""

    x_mm: float
    depth_mm: float
    force_N: float
    drop_N: float
    onset_mm: float

    def to_dict(self) -> dict:
        return {"depth_mm": self.depth_mm, "x_mm": self.x_mm, "force_N": self.force_N, "drop_N": self.drop_N}


def quantum(values) -> float:
    """The recording's quantisation step: its smallest non-zero difference between values (0 for none)."""
    values = np.unique(np.asarray(values, float))
    steps = np.diff(values)
    steps = steps[steps > 1e-12 * max(float(np.max(np.abs(values))), 1e-300)] if steps.size else steps
    return float(steps.min()) if steps.size else 0.0


_MEMO = {}
"""{id(reference): {(function, args): value}} of the recordings alive: what :func:`_per_recording` computed."""


def _per_recording(fn):
    """``fn(reference, *args)`` computed once per recording and arguments while the recording lives: a
    recording (frozen) says the same each time, and an identification asks its noise and contact of
    each recording several times (the fit target, the information criteria, the misfit notes)."""

    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def once(reference, *args, **kwargs):
        bound = signature.bind(reference, *args, **kwargs)
        bound.apply_defaults()
        asked = (fn, bound.args[1:])
        key = id(reference)
        memo = _MEMO.get(key)
        if memo is None:
            try:
                weakref.finalize(reference, _MEMO.pop, key, None)
            except TypeError:  # not weakly referable: nothing tells when the id is reused
                return fn(reference, *args, **kwargs)
            memo = _MEMO[key] = {}
        if asked not in memo:
            memo[asked] = fn(*bound.args)
        return memo[asked]

    return once


@_per_recording
def noise_std(reference: Reference, channel: str = "force_N") -> float:
    """The per-sample noise standard deviation of a channel (``force_N`` or ``deformation_mm``).

    The larger of the segments' scatter (of every s-th sample, where the noise is correlated over s: :func:`_scatter`)
    and, where the recording has a pre-contact window, that window's robust detrended scatter: both underestimate
    noise correlated over longer than they see (a window of a few digitised points, a recording of few), neither
    overestimates it much.
    """
    values = np.asarray(getattr(reference, channel), float)
    window = pre_contact(reference)
    sigma = _channel_scatter(reference, channel)
    if window.sum() >= MIN_WINDOW:
        t, v = reference.t_s[window], values[window]
        trend = np.polyval(np.polyfit(t - t[0], v, 1), t - t[0])
        sigma = max(sigma, _robust_std(v - trend))
    return max(sigma, quantum(values) / math.sqrt(12.0))


@_per_recording
def glitches(reference: Reference) -> np.ndarray:
    """The force samples that leave the level of the samples beside them, alone or in a run of up to
    :data:`GLITCH_SAMPLES`, and in one direction: each further than :data:`GLITCH_NOISE_FACTOR` noise standard
    deviations from both samples beside the run, which lie closer to each other than half that. A sensor's spike is
    one (or a digitiser's stray point); no tissue makes it: a rupture's peak has its rise on one side and its drop on
    the other, the samples beside it a drop apart."""
    f = reference.force_N
    found = np.zeros(len(f), bool)
    threshold = GLITCH_NOISE_FACTOR * noise_std(reference) if len(f) >= 3 else math.inf
    for run in range(1, min(GLITCH_SAMPLES, len(f) - 2) + 1):
        left, right = f[: len(f) - run - 1], f[run + 1:]
        inside = np.stack([f[k: len(f) - run - 1 + k] for k in range(1, run + 1)])
        departure = np.maximum(inside.min(axis=0) - np.maximum(left, right),
                               np.minimum(left, right) - inside.max(axis=0))  # > 0: the whole run beyond both
        spike = (departure > threshold) & (np.abs(left - right) < departure / 2)
        for k in range(1, run + 1):
            found[k: len(f) - run - 1 + k] |= spike
    return np.flatnonzero(found)


@_per_recording
def motion_noise(reference: Reference) -> float:
    """The recorded needle position's own noise σ, mm: the median over consecutive segments of
    :data:`MOTION_SEGMENT` samples of its robust scatter about a quadratic in time (not in the sample index: the
    needle moves between irregular samples), never below its quantisation q/√12 where its values are counts of q
    (a smooth motion's smallest difference between values is no quantum)."""
    x = reference.x_mm
    q = quantum(x)
    counts = (x - x[0]) / q if q > 0 else x
    floor = q / math.sqrt(12.0) if q > 0 and np.all(np.abs(counts - np.round(counts)) < 0.01) else 0.0
    n = len(reference.t_s) // MOTION_SEGMENT * MOTION_SEGMENT
    if n < MOTION_SEGMENT:
        return floor
    t = (reference.t_s[:n] - reference.t_s[0]).reshape(-1, MOTION_SEGMENT)
    x = x[:n].reshape(-1, MOTION_SEGMENT)
    t = t - t.mean(axis=1, keepdims=True)
    t = t / np.maximum(np.abs(t).max(axis=1, keepdims=True), 1e-300)
    basis = np.stack([np.ones_like(t), t, t * t], axis=-1)
    residuals = x - (basis @ (np.linalg.pinv(basis) @ x[..., None]))[..., 0]
    spread = np.median(np.abs(residuals - np.median(residuals, axis=1, keepdims=True)), axis=1)
    return max(floor, float(MAD_TO_STD * np.median(spread) * math.sqrt(MOTION_SEGMENT / (MOTION_SEGMENT - 3))))


@_per_recording
def speed_mm_s(reference: Reference) -> float:
    """The insertion's speed: the forward travel from 10 % to 90 % of its reach over the time it took, less the time
    the needle stood still within it (:func:`pauses`) (mm/s; 0 for a recording that does not advance)."""
    start, end, speed = _travel(reference)
    t, stood = reference.t_s, pauses(reference)
    stood = stood[(stood > start) & (stood <= end)]
    if not stood.size:
        return speed
    took = float(t[end] - t[start])
    return speed * took / (took - float(np.sum(t[stood] - t[stood - 1])))


@_per_recording
def _travel(reference: Reference) -> tuple:
    """(the samples where the forward travel passes 10 % and 90 % of its reach, the speed between them: mm/s, 0 for
    a recording that does not advance, a stop within it counted as travel time)."""
    reach = np.maximum.accumulate(reference.x_mm)
    span = float(reach[-1] - reach[0])
    if not span > 0:
        return 0, 0, 0.0
    start, end = (int(np.argmax(reach >= reach[0] + q * span)) for q in (0.1, 0.9))
    took = float(reference.t_s[end] - reference.t_s[start])
    return start, end, 0.8 * span / took if took > 0 else math.inf


@_per_recording
def insertion_end(reference: Reference) -> int:
    """How many samples the forward insertion spans: up to the first within :data:`END_MM` of the deepest x, where
    the samples after it last longer than twice the time that travel takes at the insertion's speed (they are the
    needle held there or withdrawn: no rupture, no rise of the insertion's law); else all of them."""
    x, t = reference.x_mm, reference.t_s
    end = int(np.argmax(x >= x.max() - END_MM)) + 1
    speed = _travel(reference)[2]
    return end if speed > 0 and t[-1] - t[end - 1] > 2 * END_MM / speed else len(t)


@_per_recording
def pauses(reference: Reference) -> np.ndarray:
    """The samples of the forward insertion (:func:`insertion_end`) at which the needle stands: its mean speed over
    the time ±:data:`PAUSE_MM` takes at the insertion's speed is below :data:`PAUSE_SPEED_FRACTION` of it (a stop
    between two strokes; a slower stretch is none, nor the start from rest: the needle's first 2 × PAUSE_MM), each
    stop out to the samples within :data:`END_MM` of where the needle stood. Read on the running maximum of x, so a
    noisy position stands only where it truly does."""
    end, speed = insertion_end(reference), _travel(reference)[2]  # a stop slows it: only a longer window, a lower bar
    if not 0 < speed < math.inf:
        return np.zeros(0, int)
    t, reach = reference.t_s[:end], np.maximum.accumulate(reference.x_mm[:end])
    half = PAUSE_MM / speed
    ahead, behind = (np.interp(t + sign * half, t, reach) for sign in (1.0, -1.0))
    span = np.minimum(t + half, t[-1]) - np.maximum(t - half, t[0])  # shorter at the ends
    stands = (ahead - behind) < PAUSE_SPEED_FRACTION * speed * span
    going = ~stands & (reach >= reach[0] + 2 * PAUSE_MM)  # past the start from rest (and any noise at it)
    stands[: int(np.argmax(going)) if going.any() else end] = False
    edges = np.flatnonzero(np.diff(np.concatenate([[0], stands.astype(np.int8), [0]])))
    for first, last in zip(edges[::2], edges[1::2] - 1):  # each stop out to where the needle reached it and left
        stands[np.searchsorted(reach, reach[first] - END_MM):
               np.searchsorted(reach, reach[last] + END_MM, "right")] = True
    return np.flatnonzero(stands)


@_per_recording
def contact_mm(reference: Reference) -> float:
    """Recorded x at which the sustained force rise begins (the tip meets the tissue)."""
    x, f = _binned(reference)
    smooth = _running_mean(f, _bins(x, SMOOTH_MM))
    base = float(np.median(f[: max(3, len(f) // 50)]))
    rise = float(smooth.max()) - base
    drops = [p for p in _drops(x, smooth, DROP_NOISE_FACTOR * _channel_scatter(reference, "force_N"))
             if smooth[p] - base > rise / 4]
    peak = drops[0] if drops else int(np.argmax(smooth))
    end = int(np.argmax(f[: peak + 1] >= base + RISE_FRACTION * (smooth[peak] - base)))
    return _onset(x[: end + 1], f[: end + 1], trend=False)


def ruptures(reference: Reference, contact: float = None, noise: float = None) -> list:
    """The force drops of the forward insertion that stand above the noise, by increasing x (the first
    is the capsule's); peaks closer than :data:`MERGE_MM` are merged. ``contact`` and ``noise``
    default to :func:`contact_mm` and :func:`noise_std`."""
    contact = contact_mm(reference) if contact is None else contact
    noise = noise_std(reference) if noise is None else noise
    x, f = _binned(reference)
    width, span = _bins(x, SMOOTH_MM), _bins(x, DROP_MM)
    smooth = _running_mean(f, width)
    out, start = [], int(np.searchsorted(x, contact))
    for peak in _drops(x, smooth, DROP_NOISE_FACTOR * noise):
        if x[peak] < contact:
            continue
        bottom = peak + int(np.argmin(smooth[peak: peak + 1 + span]))
        top = float(f[max(0, peak - width): peak + width + 1].max())  # the smoothing rounds a sharp peak off
        start = min(start, peak)
        onset = contact if not out else _onset(x[start: peak + 1], smooth[start: peak + 1], trend=True)
        out.append(Rupture(float(x[peak]), float(x[peak] - contact), top, top - float(smooth[bottom]), float(onset)))
        start = bottom
    return out


def _bins(x, mm) -> int:
    """Bins of the binned force ``x`` that span ``mm`` (at least one)."""
    return max(1, int(round(mm / (x[1] - x[0])))) if len(x) > 1 else 1


def _drops(x, smooth, threshold) -> list:
    """The bins of peaks after which the smoothed force falls by more than ``threshold`` within
    :data:`DROP_MM`, one per run of such bins, peaks closer than :data:`MERGE_MM` merged."""
    span = _bins(x, DROP_MM)
    padded = np.concatenate([smooth[1:], np.full(span, smooth[-1])])
    ahead = np.lib.stride_tricks.sliding_window_view(padded, span).min(axis=1)
    falls = np.flatnonzero(smooth - ahead > threshold)
    peaks = []
    for run in np.split(falls, np.flatnonzero(np.diff(falls) > 1) + 1):
        if run.size:
            peak = int(run[np.argmax(smooth[run])])
            if peaks and x[peak] - x[peaks[-1]] < MERGE_MM:
                peak = peaks.pop() if smooth[peaks[-1]] >= smooth[peak] else peak
            peaks.append(peak)
    return peaks


def _robust_std(residuals) -> float:
    return float(MAD_TO_STD * np.median(np.abs(residuals - np.median(residuals))))


def pre_contact(reference: Reference, contact: float = None) -> np.ndarray:
    """Samples recorded before the tip came within :data:`PRE_CONTACT_MARGIN_MM` of the contact (``contact``:
    :func:`contact_mm` unless given)."""
    ahead = np.maximum.accumulate(reference.x_mm)
    return ahead <= (contact_mm(reference) if contact is None else contact) - PRE_CONTACT_MARGIN_MM


@_per_recording
def _channel_scatter(reference: Reference, channel: str) -> float:
    """:func:`_scatter` of a channel, once per recording: the noise and the contact's drop threshold both read it."""
    return _scatter(getattr(reference, channel))


def _scatter(values) -> float:
    """The noise's scatter (:func:`_segment_scatter`) where it is correlated too: the segments' quadratics follow
    noise correlated over many samples (an interpolated, filtered or digitised signal) and so read it low, but every
    s-th sample of it, s about its correlation length (:func:`_half_correlation`), is nearly independent: the median
    over four offsets of those samples' scatter."""
    values = np.asarray(values, float)
    wanted = STRIDE_PER_CORRELATION * _half_correlation(values)
    stride = 1 if wanted <= UNCORRELATED else 2 ** math.ceil(math.log2(wanted))
    while stride > 1 and len(values) // stride < MIN_STRIDED:
        stride //= 2
    if stride == 1:
        return _segment_scatter(values)
    offsets = sorted({int(o) for o in np.linspace(0, stride, 4, endpoint=False)})
    return float(np.median([_segment_scatter(values[o::stride]) for o in offsets]))


def _half_correlation(values) -> float:
    """Samples over which the noise's autocorrelation falls to ½: of the residuals of quadratic fits over
    :data:`CORRELATION_SEGMENT` samples (the median over segments), read at lags up to a quarter of that, and on every
    fourth sample, then sixteenth, ... where the correlation reaches further (the segments kept short, so that the
    signal's own curvature stays out of their residuals)."""
    stride = 1
    while True:
        strided = values[::stride]
        width = min(CORRELATION_SEGMENT, len(strided) // 8)
        if width < SHORTEST_SEGMENT:
            return float(stride)
        residuals = _residuals(strided, width, MAX_SEGMENTS)
        variance = float(np.median(np.mean(residuals**2, axis=1)))
        if not variance > 0:
            return 1.0
        before = 1.0
        for lag in range(1, width // 4):
            rho = float(np.median(np.mean(residuals[:, lag:] * residuals[:, :-lag], axis=1))) / variance
            if rho < 0.5:
                return stride * (lag - 1 + (before - 0.5) / (before - rho))
            before = rho
        stride *= 4


def _residuals(values, width, most) -> np.ndarray:
    """(segments, width) residuals of quadratic fits over at most ``most`` segments of ``width`` values, evenly
    spread."""
    starts = np.linspace(0, len(values) - width, min(len(values) // width, most)).astype(int)
    segments = values[starts[:, None] + np.arange(width)]
    design = np.vander(np.linspace(-1.0, 1.0, width), 3)
    return segments - segments @ np.linalg.pinv(design).T @ design.T


def _segment_scatter(values) -> float:
    """The median robust scatter about quadratic fits over segments (at most :data:`MAX_SEGMENTS`, evenly
    spread), at the segment length
    (doubling from :data:`SHORTEST_SEGMENT` while :data:`MIN_SEGMENTS` remain) where it is largest:
    long segments hold correlated noise, the median ignores those that hold a contact or a rupture."""
    best, width = 0.0, SHORTEST_SEGMENT
    while len(values) // width >= MIN_SEGMENTS or width == SHORTEST_SEGMENT:
        if len(values) < width:
            break
        residuals = _residuals(values, width, MAX_SEGMENTS)
        spread = np.median(np.abs(residuals - np.median(residuals, axis=1, keepdims=True)), axis=1)
        best = max(best, float(MAD_TO_STD * np.median(spread) * np.sqrt(width / (width - 3))))
        width *= 2
    return best


def _binned(reference: Reference) -> tuple:
    """The force of the forward insertion (:func:`insertion_end`, its :func:`pauses` left out) averaged in x bins of
    :data:`BIN_MM` (wider where more than :data:`MAX_BINS` would be needed; empty bins interpolated)."""
    end = insertion_end(reference)
    x, f = reference.x_mm[:end], reference.force_N[:end]
    forward = x >= np.maximum.accumulate(x)
    forward[pauses(reference)] = False  # the force of a needle that stands is no point of the insertion's curve
    x, f = x[forward], f[forward]
    width = max(BIN_MM, float(x.max() - x.min()) / MAX_BINS)
    edges = np.arange(x.min(), x.max() + width, width)
    index = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 1)
    count = np.bincount(index, minlength=len(edges))
    centres = edges + width / 2
    has = count > 0
    mean = np.bincount(index, weights=f, minlength=len(edges))[has] / count[has]
    return centres, np.interp(centres, centres[has], mean)


def _onset(x, f, trend: bool) -> float:
    """The x where a hinge fits best: constant (``trend``: linear) before it, plus a rise after it
    that is linear and quadratic in the distance from it with non-negative coefficients, by least
    squares with each of :data:`HINGES` bins as the hinge, then each bin around the best."""
    if len(x) < 6:
        return float(x[0])
    stride = max(1, math.ceil((len(x) - 3) / HINGES))
    best = _best_hinge(x, f, trend, range(0, len(x) - 3, stride))
    return float(x[_best_hinge(x, f, trend, range(max(0, best - stride), min(len(x) - 3, best + stride + 1)))])


def _best_hinge(x, f, trend, candidates) -> int:
    """The candidate bin whose hinge fits ``f`` with the least squared error."""
    best, where = math.inf, candidates[0]
    for i in candidates:
        s = np.maximum(x - x[i], 0.0)
        base = [np.ones_like(x)] + ([x - x[i]] if trend else [])
        for rise in ([s, s * s], [s * s], [s]):
            design = np.stack(base + rise, axis=1)
            coef, *_ = np.linalg.lstsq(design, f, rcond=None)
            if (coef[len(base):] >= 0).all():
                break
        else:
            continue
        sse = float(np.sum((design @ coef - f) ** 2))
        if sse < best:
            best, where = sse, i
    return where


def _running_mean(values, width) -> np.ndarray:
    """Centred running mean over ``width`` values (shorter at the ends)."""
    if width <= 1:
        return values
    kernel = np.ones(width)
    return np.convolve(values, kernel, "same") / np.convolve(np.ones_like(values), kernel, "same")
