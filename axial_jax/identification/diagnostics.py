"""What an identification's data say about its estimate: the noise floor of the fitness, the fit to each
recording (R², RMS, information criteria), the Gauss–Newton intervals and which parameters the recording
determines, and the warnings when it does not (a misfit, an undetermined parameter, an early stop).

The functions take an identification's :class:`~axial_jax.identification.result.Result` (which uses them for
its ``result.json`` and summary)."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import units
from axial_jax.data import events
from axial_jax.data.reference import Reference
from axial_jax.data.signals import Signals, stack_signals
from axial_jax.engines import rollout, sharding
from axial_jax.identification import joint as joint_lib
from axial_jax.model import parameters as params_lib
from axial_jax.model.fitness import Objective
from axial_jax.optim import uncertainty

IDENTIFIABLE_RELATIVE = 0.1
"""A magnitude is identifiable when its 95 % interval's half-width is below this fraction of its value."""

IDENTIFIABLE_BOX = 0.05
"""An offset (contact, tare) is identifiable when its 95 % half-width is below this fraction of its box."""

REMEDIES = ("friction_scale", "contact_mm", "force_bias_N", "cutting_force_N", "puncture_force_N")
"""The nuisance parameters a misfit warning suggests freeing (those not free already)."""

CORRELATED = 0.95
"""|correlation| above which two parameters are reported as traded against each other."""

MISFIT = 2.0
"""A fitted force deviating by more than this many times the recording's own noise (RMS against σ, and
above 1 % of the force's range) means the twin does not explain the recording."""


CONTACT_DEPARTURE_MM = 1.0
"""A fitted contact this far from the recording's detected onset, mm, is said: the tip law then draws the
capsule's rise from another place than the recording shows (on the benchmark's insertions the onset is within
0.3 mm of the truth on most, and within 0.7 mm on flat-starting capsules)."""


def noise_floor(reference: Reference, objective: Objective, signals: Signals) -> float:
    """The expected fitness at the truth: what the recording's own sensor noise alone contributes.

    Each channel's per-sample noise σ is the recording's own (:func:`axial_jax.data.events.noise_std`);
    a step averaging n samples then
    deviates by σ/√n, with E|·| = σ·√(2/π)/√n (ITAE, IAE) or E(·)² = σ²/n (ISE), n the samples the step's
    weighted mean is worth (:meth:`Reference.samples_per_step`). ``signals`` is the recording on the
    simulation grid (:meth:`Reference.signals`).
    """
    n = reference.samples_per_step(float(signals.t[1] - signals.t[0]))
    has = n > 0
    floor = np.zeros_like(n)
    channels = ((objective.use_force, "force_N", objective.force_scale_N),
                (objective.use_deformation and reference.has_deformation, "deformation_mm",
                 objective.deformation_scale_mm))
    for on, channel, scale in channels:
        if not on:
            continue
        sigma = events.noise_std(reference, channel) / scale
        if objective.kind == "ise":
            floor[has] += sigma**2 / n[has]
        else:
            floor[has] += sigma * math.sqrt(2 / math.pi) / np.sqrt(n[has])
    time_weight = signals.t if objective.kind == "itae" else 1.0
    return float(np.sum(time_weight * floor * signals.weight))


def recorded_noise(reference: Reference) -> dict:
    """The recording's own per-sample noise of each channel it has (``noise_std`` in result.json)."""
    channels = ("force_N", "deformation_mm") if reference.has_deformation else ("force_N",)
    return {channel: events.noise_std(reference, channel) for channel in channels}


def _r2(recorded, fitted, w):
    """R² with each sample weighted by ``w``, the time it stands for."""
    total = float(np.sum(w * np.square(recorded - np.average(recorded, weights=w))))
    return 1.0 - float(np.sum(w * np.square(recorded - fitted))) / total if total > 0 else float("nan")


def _rms(recorded, fitted, w):
    """The RMS misfit with each sample weighted by ``w``."""
    return float(np.sqrt(np.average(np.square(recorded - fitted), weights=w)))


@functools.lru_cache(maxsize=32)
def _recorded(engine, objective):
    """The jitted recorded rollout of a batch (one compile per engine and objective, reused across rows and
    identifications: one jit, so one trace per shape), compiled quickly: it runs once per estimate."""
    return jax.jit(lambda p, xs: engine.batch(p, xs, objective, prescribed=True, record=True),
                   compiler_options=rollout.quick_compile_options())


def rows_per_call(engine, n: int) -> int:
    """Recordings per batch of the fits and intervals of ``n`` (:func:`diagnose`): one on a CPU, where each is a
    chain of small steps that one core runs soonest and a row's program gives a recording's numbers as alone;
    all ``n`` on an accelerator, where every call is thousands of kernel launches whatever its rows."""
    return 1 if sharding.cpus(engine.mesh.devices.flat) else n


def compile_ahead(engine, references, pset, base, objective):
    """Compile the fit's and the intervals' programs of :func:`diagnose` for the first batch of ``references``
    (one recording each, :func:`rows_per_call` at a time) before the estimates exist, e.g. on another thread
    while the swarms search: tracing and compiling only, no rollout; :func:`diagnose` then reuses them."""
    refs = references[:rows_per_call(engine, len(references))]
    signals = stack_signals([ref.signals(engine.scene.dt) for ref in refs])
    xs = engine.inputs(signals)
    theta = np.tile([pset.value(name) for name in pset.free], (len(refs), 1))
    params = params_lib.apply(pset.free, pset.gap_mm, base, jnp.asarray(theta, xs[0].dtype))
    _recorded(engine, objective).lower(params, xs).compile()
    uncertainty.compile_ahead(engine, signals, theta, objective, base, pset)


def fit_quality(engine, references, pset, base, objective, thetas) -> list:
    """How well the fitted twin reproduces each of ``references`` at its estimate (``thetas``, one (S,) each),
    their rollouts one batch: R² and RMS per channel over the recording's time (each sample weighted by the time
    it stands for, :meth:`Reference.sample_weights_s`: a regular recording's plain R² and RMS; a digitised curve's
    points traced densely along a vertical drop count for the instant they are), and the fitted signals on the
    recording's own samples, each at its nearest step as the objective compares it (``force_fit_N``,
    ``deformation_fit_mm``)."""
    rows = [ref.signals(engine.scene.dt) for ref in references]
    xs = engine.inputs(stack_signals(rows))
    params = params_lib.apply(pset.free, pset.gap_mm, base, jnp.asarray(np.stack(thetas), xs[0].dtype))
    _, out = _recorded(engine, objective)(params, xs)
    forces, deformations = np.asarray(out[1], float), units.m_to_mm(np.asarray(out[2], float))
    fits = []
    for reference, signals, force, deformation in zip(references, rows, forces, deformations):
        w = reference.sample_weights_s()
        force = reference.at_samples(force[:len(signals.t)], engine.scene.dt)
        fit = {"force_r2": _r2(reference.force_N, force, w), "force_rms_N": _rms(reference.force_N, force, w),
               "force_fit_N": force}
        if reference.has_deformation:
            deformation = reference.at_samples(deformation[:len(signals.t)], engine.scene.dt)
            fit.update(deformation_r2=_r2(reference.deformation_mm, deformation, w),
                       deformation_rms_mm=_rms(reference.deformation_mm, deformation, w),
                       deformation_fit_mm=deformation)
        fits.append(fit)
    return fits


def information(references, fits, objective: Objective, n_free: int) -> dict:
    """Akaike's and Schwarz's criteria of a fit to ``references`` (their ``fits``) with ``n_free`` parameters.

    Each channel the objective uses is Gaussian with the recording's own noise σ
    (:func:`axial_jax.data.events.noise_std`): ``−2 ln L = Σ [ln(2πσ²) + e²/σ²]`` over the n
    samples used, AIC = 2p − 2 ln L, BIC = p ln n − 2 ln L (lower is better; None when a σ is 0).
    """
    n, minus_two_log_l = 0, 0.0
    for ref, fit in zip(references, fits):
        channels = [("force_N", fit["force_fit_N"])] if objective.use_force else []
        if objective.use_deformation and ref.has_deformation:
            channels.append(("deformation_mm", fit["deformation_fit_mm"]))
        for channel, fitted in channels:
            recorded, sigma = getattr(ref, channel), events.noise_std(ref, channel)
            n += len(recorded)
            minus_two_log_l += (len(recorded) * math.log(2 * math.pi * sigma**2)
                                + float(np.sum(np.square(recorded - fitted))) / sigma**2) if sigma > 0 else math.nan
    ok = math.isfinite(minus_two_log_l)
    return {"n_free": int(n_free), "n_samples": n,
            "aic": 2 * n_free + minus_two_log_l if ok else None,
            "bic": n_free * math.log(n) + minus_two_log_l if ok else None}


def diagnose(result, engine, pset, base, objective, stage):
    """A :class:`~axial_jax.identification.result.Result`'s fit to each recording, its information criteria, and the
    Gauss–Newton intervals at the best estimate (a joint fit's over every recording at once); the recordings in
    batches of :func:`rows_per_call`."""
    refs, lay = result.references, result.layout
    thetas = list(lay.split(result.row_best(0))) if lay else [result.row_best(r) for r in range(len(refs))]
    n = rows_per_call(engine, len(refs))
    calls = [slice(i, i + n) for i in range(0, len(refs), n)]
    result.fits = [fit for c in calls for fit in fit_quality(engine, refs[c], pset, base, objective, thetas[c])]
    if lay:
        result.information = information(refs, result.fits, objective, result.parameters.size)
    else:
        for ref, fit in zip(refs, result.fits):
            fit.update(information([ref], [fit], objective, pset.size))
    stage.update(1, "fit done")
    if lay:
        result.uncertainty = [joint_lib.intervals(engine, refs, pset, lay, base, objective, result.row_best(0))]
    else:
        result.uncertainty = [u for c in calls for u in uncertainty.at_rows(engine, refs[c], pset, base, objective,
                                                                            thetas[c])]
    stage.update(1)


def identifiability(result, row: int = 0) -> dict:
    """Per parameter: its value (the best swarm's estimate, for a free one), std, 95 % interval (widened to
    cover ``to_minimum``, the Gauss–Newton step to the least-squares minimum), and whether the recording
    determines it (and why not: a wide interval, a correlation, or a share of an ill-conditioned
    combination)."""
    pset, unc = result.parameters, (result.uncertainty or [None] * (row + 1))[row]
    estimate = result.row_best(row)
    out = {}
    for i, name in enumerate(pset.free):
        entry = {"value": float(estimate[i]), "free": True}
        if unc is None:
            out[name] = dict(entry, std=None, ci95=None, identifiable=None)
            continue
        std, (lo, hi) = float(unc["std"][i]), unc["ci95"][i]
        if not math.isfinite(std):
            out[name] = dict(entry, std=None, ci95=None, identifiable=False,
                             why="the recording does not depend on it (zero sensitivity)")
            continue
        half = (hi - lo) / 2
        if params_lib.base_name(name) in params_lib.OFFSETS:
            ok, width = half <= IDENTIFIABLE_BOX * (pset.upper[i] - pset.lower[i]), \
                f"±{half:.3g} ({100 * half / (pset.upper[i] - pset.lower[i]):.0f} % of its box)"
        else:
            ratio = float(hi) / float(lo) if lo > 0 else math.inf  # Python floats: a huge ratio is inf, no warning
            ok = half <= IDENTIFIABLE_RELATIVE * abs(estimate[i])
            width = (f"±{100 * half / max(abs(estimate[i]), 1e-300):.1f} % of its value" if ratio <= 10 else
                     f"spanning a factor {ratio:.3g}")
        why = []
        if not ok:
            why.append(f"95 % interval {width}")
        corr = unc["correlation"]
        for j, other in enumerate(pset.free):
            if j != i and abs(corr[i][j]) > CORRELATED:
                why.append(f"correlated {corr[i][j]:+.3f} with {other}")
        weak = unc.get("weak", ())
        if name in weak:
            ok = False
            others = ", ".join(n for n in weak if n != name)
            why.append(f"condition number {unc['condition_number']:.3g}: the data fix only "
                       + (f"its combination with {others}" if others else "it relative to the others, poorly"))
        entry.update(std=std, ci95=[float(lo), float(hi)], identifiable=bool(ok))
        if "to_minimum" in unc and math.isfinite(unc["to_minimum"][i]):
            entry["to_minimum"] = float(unc["to_minimum"][i])
        if why:
            entry["why"] = "; ".join(why)
        out[name] = entry
    for name, value in pset.values:
        if name not in out:
            out[name] = {"value": value, "free": False, "std": None, "ci95": None, "identifiable": None}
    return out


CHANNELS = (("force", "force_N", "force_rms_N", "N"), ("deformation", "deformation_mm", "deformation_rms_mm", "mm"))
"""(channel, recording column, fit RMS key, unit) of the signals a fit can use."""


def misfit_notes(result, objective: Objective = None) -> list:
    """One line when the fitted twin misses a recording, on a channel the fit used (``objective``; None: every
    recorded one), by more than its noise explains."""
    used = {"force": objective is None or objective.use_force,
            "deformation": objective is None or objective.use_deformation}
    missed = []
    for ref, fit in zip(result.references, result.fits):
        misses = []
        for channel, column, key, unit in CHANNELS:
            if not used[channel] or fit.get(key) is None:
                continue
            recorded = getattr(ref, column)
            sigma, rms = events.noise_std(ref, column), fit[key]
            if rms > MISFIT * sigma and rms > 0.01 * float(np.ptp(recorded)):
                misses.append(f"its {channel} misses by {rms:.3g} {unit} RMS where the sensor noise is "
                              f"{sigma:.3g} {unit}")
        if misses:
            missed.append(misses)
    if not missed:
        return []
    free = {params_lib.base_name(n) for n in result.names}
    untried = [n for n in REMEDIES if n not in free]
    layers = [n for n, _ in result.parameters.values if n.startswith("layer")]
    if not layers:
        untried.append("internal layers (--layers auto, or [[tissue.layers]])")
    elif not set(layers) & free:
        untried.append("layerI_depth_mm, layerI_rupture_mm, layerI_force_N")
    remedy = f"free more parameters ({', '.join(untried)}) or check the model" if untried else "check the model"
    return [f"the twin does not explain {len(missed)} of {len(result.fits)} recording(s): {'; '.join(missed[0])}; "
            f"{remedy}"]


def contact_notes(result) -> list:
    """One line per recording whose fitted contact lies more than :data:`CONTACT_DEPARTURE_MM` from its detected
    onset (``contact_detected_mm``): its rise is drawn from there, so the contact and the layers' depths below the
    surface are the law's, not the recording's."""
    detected = (result.context or {}).get("contact_detected_mm")
    if detected is None:
        return []
    detected, estimate = np.atleast_1d(np.asarray(detected, float)), result.row_best(0)
    names = ["contact_mm"] if detected.size == 1 else [params_lib.recording_name("contact_mm", r)
                                                        for r in range(detected.size)]
    law = result.context["scene"]["config"].tissue.tip_law
    other = "quadratic" if law != "quadratic" else "exponential"
    notes = []
    for name, onset in zip(names, detected):
        if name not in result.names:
            continue
        fitted = float(estimate[result.names.index(name)])
        if abs(fitted - onset) > CONTACT_DEPARTURE_MM:
            notes.append(f"{name} is fitted at x = {fitted:.2f} mm, {fitted - onset:+.2f} mm from the force's onset "
                         f"at {onset:.2f} mm: the {law} tip law draws the capsule's rise from there, and the layers' "
                         f"depths below the surface with it; --set tip_law={other} may draw it from the onset "
                         "(compare their fit.aic)")
    return notes


def identifiability_notes(result) -> list:
    """One line per undetermined parameter of the first reference."""
    table = identifiability(result, 0)
    return [f"{name} is not determined by this recording: {entry['why']}" for name, entry in table.items()
            if entry.get("identifiable") is False]


def early_stop_notes(result) -> list:
    """A line when the first reference's best swarm stopped at its fit target, above the fitness minimum:
    its intervals are widened to cover the estimate's distance from the minimum."""
    best = result.best_swarm(0)
    if result.stop_reason[best] != "fit_target":
        return []
    j, target = result.fitness[best], result.target[best]
    return [f"the best swarm stopped at its fit target (J = {j:.3g} <= {target:.3g}) before the fitness minimum: "
            "its 95 % intervals are widened to cover the Gauss–Newton step to the minimum ('to_minimum'); "
            "--polish goes on to the minimum"]
