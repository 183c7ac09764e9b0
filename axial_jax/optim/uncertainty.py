"""How well the data pin the free parameters down: Gauss–Newton covariance at the least-squares optimum.

Residuals are the deviations of the twin from the reference at the steps that carry
recorded samples, scaled as in the objective: ``(F_sim − F)/F_s`` and
``(ε_sim − ε)/ε_s``, one group per sensor, each weighted by ``√(w/w̃)`` for a step of
objective weight w (w̃ the median weight: 1 on a recording sampled at or below the grid's
rate; above it a step's residual is the mean of its samples, and so is the noise reported). Their Jacobian
in the free parameters (mm·s·N) comes from forward mode (one ``jax.jvp`` tangent per
parameter of the recorded rollout), but for the parameters that move where the capsule or a layer
ruptures (:func:`~axial_jax.model.parameters.moves_a_rupture`): a drop moves by whole steps, which
a derivative does not see, so theirs is a central difference over :data:`EVENT_STEP_MM` of depth or
:data:`EVENT_STEP_FRACTION` of force.

With one group this is the textbook estimate (and mujoco.sysid's ``calculate_intervals``):
``σ² = rᵀr/(n − p)``, ``Cov = σ²·(JᵀJ)⁻¹``. Force and deformation sensors have their
own noise, so each group g gets its own ``σ_g² = r_gᵀr_g/(n_g − p)`` and the
covariance of the least-squares estimate is the sandwich
``(JᵀJ)⁻¹ (Σ_g σ_g² J_gᵀJ_g) (JᵀJ)⁻¹``, which reduces to the former for one group.
95 % intervals are ``θ ± t_(n−p)(0.975)·√Cov_ii`` for an offset, and for a parameter positive by
physics (every one but :data:`~axial_jax.model.parameters.OFFSETS`) ``θ·exp(±t·σ_lnθ)`` with
``σ_lnθ = √Cov_ii/θ`` (the same covariance in ln θ): an interval that never crosses zero. The condition number is that of
``JᵀJ`` in relative parameters (∂r/∂ln k, ∂r/∂ln c), so it does not depend on units.
The formula holds at the least-squares optimum (the polish's), with independent
noise per sample; memory is O(rows × steps) for the recorded residuals.
"""

import functools
import math
from statistics import NormalDist
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax import units
from axial_jax.data.signals import stack_signals
from axial_jax.engines import rollout
from axial_jax.model import parameters as params_lib

CONDITION_WARNING = 1e4
"""Condition numbers above this get a warning (ours): the best- and worst-determined relative
combinations of k and c differ by more than 100× in standard deviation."""


EVENT_STEP_MM = 0.05
"""Central-difference step of a layer's depth or rupture depth, mm: tens of steps of travel at a needle's speeds."""

EVENT_STEP_FRACTION = 0.01
"""… and of a rupture force (the capsule's, a layer's), as a fraction of it."""


class Uncertainty(NamedTuple):
    """Per-row uncertainty of p parameters (for the paper's two: k N/mm, c N·s/mm)."""

    estimate: np.ndarray  # (R, p)
    covariance: np.ndarray  # (R, p, p), in the parameters' units squared
    ci95: np.ndarray  # (R, p, 2): [parameter][low, high]
    correlation: np.ndarray  # (R,) correlation of the first two parameters (k-c); NaN when p != 2
    condition_number: np.ndarray  # (R,)
    noise: np.ndarray  # (R, G) estimated noise σ_g per group, in the residuals' scaled units
    dof: int  # n − p
    correlation_matrix: np.ndarray  # (R, p, p)


def gauss_newton(r, jac, groups=None, estimate=None, level=0.95, log=None) -> Uncertainty:
    """Covariance, intervals, correlation and condition number from residuals at the optimum.

    Args:
      r: (R, n) residuals.
      jac: (R, n, p) their Jacobian in the parameters.
      groups: (n,) integer sensor label of each residual (one group when None).
      estimate: (R, p) the optimum (the intervals' centre; zeros when None).
      level: confidence level of the intervals.
      log: (p,) bool, the parameters positive by physics: their intervals are taken in ln θ
        (:func:`interval`); all linear when None.
    """
    r, jac = np.asarray(r, float), np.asarray(jac, float)
    n, p = jac.shape[1:]
    groups = np.zeros(n, int) if groups is None else np.asarray(groups)
    estimate = np.zeros((r.shape[0], p)) if estimate is None else np.asarray(estimate, float)
    hess = np.einsum("rni,rnj->rij", jac, jac)
    inv = np.linalg.pinv(hess, hermitian=True)  # a parameter the data do not touch leaves JᵀJ singular
    labels = np.unique(groups)
    noise = np.zeros((r.shape[0], len(labels)))
    meat = np.zeros_like(hess)
    for i, g in enumerate(labels):
        sel = groups == g
        var = np.sum(r[:, sel] ** 2, axis=1) / (sel.sum() - p)
        noise[:, i] = np.sqrt(var)
        meat += var[:, None, None] * np.einsum("rni,rnj->rij", jac[:, sel], jac[:, sel])
    cov = inv @ meat @ inv
    sd = np.sqrt(np.diagonal(cov, axis1=1, axis2=2))
    z = t_quantile(n - p, 0.5 + level / 2)
    ci = interval(estimate, sd, z, np.zeros(p, bool) if log is None else np.asarray(log, bool))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov[:, 0, 1] / (sd[:, 0] * sd[:, 1]) if p == 2 else np.full(r.shape[0], np.nan)
        corr_matrix = cov / (sd[:, :, None] * sd[:, None, :])
    scale = np.where(estimate != 0, estimate, 1.0)
    relative = hess * scale[:, :, None] * scale[:, None, :]
    eig = np.linalg.eigvalsh(relative)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(eig[:, 0] > 0, eig[:, -1] / eig[:, 0], np.inf)
    return Uncertainty(estimate, cov, ci, corr, cond, noise, n - p,
                       corr_matrix)


def t_quantile(dof: int, probability: float) -> float:
    """The quantile of Student's t distribution with ``dof`` degrees of freedom at ``probability`` in (0.5, 1); NaN
    for no degree of freedom. Newton's method on the upper tail from the Cornish–Fisher start, kept within a
    bracket (scipy.special, which has it, takes a fifth of a second to import)."""
    if not dof >= 1:
        return math.nan
    nu, tail = float(dof), 1.0 - probability
    z = NormalDist().inv_cdf(probability)
    t = z + (z**3 + z) / (4 * nu) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * nu**2)
    log_density = math.lgamma((nu + 1) / 2) - math.lgamma(nu / 2) - 0.5 * math.log(nu * math.pi)
    lo, hi = 0.0, math.inf
    for _ in range(200):
        beyond = 0.5 * _incomplete_beta(nu / 2, 0.5, nu / (nu + t * t), t * t / (nu + t * t))  # the tail beyond t
        excess = beyond - tail
        if excess > 0:
            lo = t
        else:
            hi = t
        density = math.exp(log_density - (nu + 1) / 2 * math.log1p(t * t / nu))
        step = t + excess / density
        if not lo < step < hi:
            step = 0.5 * (lo + hi) if hi < math.inf else 2 * max(t, 1.0)
        if abs(step - t) <= 1e-14 * max(1.0, abs(t)):
            return step
        t = step
    return t


def _incomplete_beta(a: float, b: float, x: float, y: float) -> float:
    """The regularised incomplete beta function I_x(a, b), by its continued fraction (Lentz); ``y`` = 1 − x,
    given apart so that an x near 1 keeps its precision."""
    if x <= 0.0 or y <= 0.0:
        return 0.0 if x <= 0.0 else 1.0
    if x > (a + 1) / (a + b + 2):
        return 1.0 - _incomplete_beta(b, a, y, x)
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log(y))
    tiny, c, d = 1e-300, 1.0, 1.0 - (a + b) * x / (a + 1)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 100000):
        for numerator in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                          -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):
            d = 1.0 + numerator * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + numerator / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return front * h / a


def interval(estimate, sd, z, log):
    """(…, p, 2) intervals ``θ ± z·σ``, or ``θ·exp(±z·σ/θ)`` where ``log`` (…, p) and θ > 0: the interval of
    ln θ, whose standard deviation is σ/θ to first order, mapped back, so it stays positive."""
    estimate, sd = np.asarray(estimate, float), np.asarray(sd, float)
    positive = np.broadcast_to(log, estimate.shape) & (estimate > 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        spread = np.exp(z * sd / np.where(positive, estimate, 1.0))
    lo = np.where(positive, estimate / spread, estimate - z * sd)
    hi = np.where(positive, estimate * spread, estimate + z * sd)
    return np.stack([lo, hi], axis=-1)


def positive(pset: params_lib.ParameterSet) -> np.ndarray:
    """(S,) which free parameters are positive by physics (all but the offsets): intervals in ln θ."""
    return np.array([params_lib.base_name(n) not in params_lib.OFFSETS for n in pset.free], bool)


def _channels(candidate: rollout.CandidateFitness, xs, recorded, base, estimate):
    """Scaled residual channels (R, n) and their tangents (p, R, n) of the rollouts ``candidate`` names
    (engine, objective, free parameters) against ``recorded`` (force, deformation, each step's scale)."""
    f_ref, e_ref, scale = recorded
    objective = candidate.objective

    def channels(theta):
        _, out = candidate.engine.batch(params_lib.apply(candidate.free, candidate.gap_mm, base, theta), xs,
                                        objective, prescribed=True, record=True)
        force = (out[1] - f_ref) * scale / objective.force_scale_N
        deformation = units.m_to_mm(out[2] - e_ref) * scale / objective.deformation_scale_mm
        used = [a for a, on in ((force, objective.use_force), (deformation, objective.use_deformation)) if on]
        return jnp.concatenate(used, axis=1)

    p = estimate.shape[1]
    directions = jnp.stack([jnp.zeros_like(estimate).at[:, i].set(1.0) for i in range(p)])
    r, tangents = jax.vmap(lambda d: jax.jvp(channels, (estimate,), (d,)), out_axes=(None, 0))(directions)
    for i, name in enumerate(candidate.free):
        if params_lib.moves_a_rupture(name):
            h = (jnp.full_like(estimate[:, i], EVENT_STEP_MM) if params_lib.base_name(name).endswith("_mm")
                 else EVENT_STEP_FRACTION * jnp.abs(estimate[:, i]))
            step = jnp.zeros_like(estimate).at[:, i].set(h)
            tangents = tangents.at[i].set((channels(estimate + step) - channels(estimate - step)) / (2 * h[:, None]))
    return r, tangents


@functools.cache
def _compiled_channels():
    """:func:`_channels` jitted (compiled once per engine and shape), compiled quickly: it runs once per
    estimate."""
    return jax.jit(_channels, static_argnums=0, compiler_options=rollout.quick_compile_options())


def _channel_args(engine, signals, estimate, objective, base, pset) -> tuple:
    """(the arguments of :func:`_compiled_channels`, the step weights ((1 or R), T)) of :func:`_scaled`."""
    free, gap = (pset.free, pset.gap_mm) if pset is not None else (params_lib.DEFAULT_FIT, engine.scene.gap_mm)
    xs = engine.inputs(signals)
    dtype = xs[0].dtype
    weight = xs[-1]
    f_ref, e_ref = (jnp.asarray(a, dtype) for a in (signals.force, signals.deformation))
    base = type(base)(*(jnp.asarray(v, dtype) for v in base))
    weights = np.atleast_2d(np.asarray(weight))
    median = [float(np.median(w[w > 0])) for w in weights]
    scale = jnp.sqrt(weight / (median[0] if weight.ndim == 1 else jnp.asarray(median, dtype)[:, None]))
    return (rollout.CandidateFitness(engine, objective, free, gap), xs, (f_ref, e_ref, scale), base,
            jnp.asarray(estimate, dtype)), weights


def _scaled(engine, signals, estimate, objective, base, pset):
    """Scaled residual channels (R, G·T) and their Jacobian (R, G·T, p) of the rows of ``estimate`` (R, p) over
    ``signals`` (T,), shared, or (R, T), one row each, and the step weights ((1 or R), T)."""
    args, weights = _channel_args(engine, signals, estimate, objective, base, pset)
    r, tangents = _compiled_channels()(*args)
    return np.asarray(r, float), np.moveaxis(np.asarray(tangents, float), 0, -1), weights


def compile_ahead(engine, signals, estimate, objective, base, pset: params_lib.ParameterSet):
    """Compile the program of :func:`_scaled` (so of :func:`at_rows`) for ``signals`` and an ``estimate`` of the
    shape the later call will have (tracing and compiling only, no rollout): that call then reuses it."""
    args, _ = _channel_args(engine, signals, estimate, objective, base, pset)
    _compiled_channels().lower(*args).compile()


def _sampled(r, jac, weight, objective) -> tuple:
    """Residuals (R, n), Jacobian (R, n, p) and group labels (n,) at the steps of ``weight`` (T,) that carry
    samples, from the channels (R, G·T) and their Jacobian."""
    keep = weight > 0
    used = [g for g, on in enumerate((objective.use_force, objective.use_deformation)) if on]
    mask = np.concatenate([keep] * len(used))
    groups = np.concatenate([np.full(int(keep.sum()), g) for g in used])
    return r[:, mask], jac[:, mask], groups


def residuals(engine, signals, estimate, objective, base, pset: params_lib.ParameterSet = None):
    """Scaled residuals (R, n), their Jacobian (R, n, p) and group labels (n,) at the sampled steps.

    ``estimate`` is (R, p) values of ``pset.free`` (default: k N/mm, c N·s/mm), each over the same ``signals``
    (T,); the twin is driven by the reference's motion (prescribed). Groups: 0 force, 1 deformation (the
    terms the objective uses).
    """
    r, jac, weights = _scaled(engine, signals, estimate, objective, base, pset)
    return _sampled(r, jac, weights[0], objective)


WEAK_SHARE = 0.25
"""A parameter whose share of the least-determined relative direction (the unit eigenvector of the
smallest eigenvalue) exceeds this is among those the data fix only in combination."""


def step_to_minimum(r, jac) -> np.ndarray:
    """(R, p) the Gauss–Newton step ``−(JᵀJ)⁺Jᵀr`` from the estimate to the least-squares minimum."""
    r, jac = np.asarray(r, float), np.asarray(jac, float)
    hess = np.einsum("rni,rnj->rij", jac, jac)
    grad = np.einsum("rni,rn->ri", jac, r)
    return -np.einsum("rij,rj->ri", np.linalg.pinv(hess, hermitian=True), grad)


def conditioning(jac, scale) -> tuple:
    """(condition number, (p,) whether each parameter takes part in the least-determined direction) of
    row 0's ``JᵀJ`` in parameters divided by ``scale`` (unit-free)."""
    jac, scale = np.asarray(jac, float)[0], np.asarray(scale, float)
    values, vectors = np.linalg.eigh((jac.T @ jac) * scale[:, None] * scale[None, :])
    cond = values[-1] / values[0] if values[0] > 0 else np.inf
    return float(cond), np.abs(vectors[:, 0]) > WEAK_SHARE


def _scales(pset: params_lib.ParameterSet, theta) -> np.ndarray:
    """Each parameter's own scale: its value for a magnitude, its box for an offset (contact, tare), whose
    value may sit at zero."""
    theta = np.asarray(theta, float)
    box = np.asarray(pset.upper, float) - np.asarray(pset.lower, float)
    offset = np.array([n in params_lib.OFFSETS for n in pset.free])
    return np.where(offset, box, np.where(theta != 0, theta, 1.0))


def at(engine, reference, pset: params_lib.ParameterSet, base, objective, theta) -> dict:
    """The free parameters' standard deviations, 95 % intervals, correlations and noise at ``theta`` (S,).

    An estimate short of the least-squares minimum (a swarm stopped at its fit target or by its stall
    rule) has an interval widened to cover the Gauss–Newton step to that minimum (``to_minimum``): the
    curvature's interval alone would be about an estimate that is not the minimum. The condition number
    is that of ``JᵀJ`` in parameters relative to their value, an offset's (contact, tare) to its box;
    ``weak`` lists the parameters the data fix only in combination when it exceeds
    :data:`CONDITION_WARNING`.
    """
    return at_rows(engine, [reference], pset, base, objective, [theta])[0]


def at_rows(engine, references, pset: params_lib.ParameterSet, base, objective, thetas) -> list:
    """:func:`at` of each of ``references`` at its estimate (``thetas``, one (S,) each), their rollouts one batch
    (:func:`~axial_jax.data.signals.stack_signals`), each recording's residuals at its own samples."""
    each = [ref.signals(engine.scene.dt) for ref in references]
    signals = stack_signals(each)
    r, jac, weights = _scaled(engine, signals, np.stack(thetas), objective, base, pset)
    return [summary(*_sampled(r[i:i + 1], jac[i:i + 1], weights[i], objective), theta, pset, objective,
                    step_mm=units.m_to_mm(float(np.max(np.abs(np.diff(s.x)), initial=0.0))))
            for i, (theta, s) in enumerate(zip(thetas, each))]


def summary(r, jac, groups, theta, pset: params_lib.ParameterSet, objective, step_mm: float = 0.0) -> dict:
    """:func:`at`'s entries from residuals (1, n) and their Jacobian (1, n, S) at ``theta`` (S,) of ``pset``; the
    interval of a depth at which a rupture happens at least ± ``step_mm``, the travel of one simulation step
    (a drop is placed only to within it, however sharply the data show it)."""
    u = gauss_newton(r, jac, groups, estimate=np.asarray(theta, float)[None], log=positive(pset))
    scales = {"force_N": objective.force_scale_N, "deformation_mm": objective.deformation_scale_mm}
    rows = {}  # group 2·i + sensor: recording i's force (0) or deformation (1)
    for label, sd in zip(np.unique(groups), u.noise[0]):
        channel = ("force_N", "deformation_mm")[int(label) % 2]
        rows.setdefault(int(label) // 2, {})[channel] = float(sd * scales[channel])
    std, ci95, value = np.sqrt(np.diagonal(u.covariance[0])), u.ci95[0].copy(), np.asarray(theta, float)
    step = step_to_minimum(r, jac)[0]
    ci95 = _widened(ci95, step, value, positive(pset))
    placed = np.array([params_lib.moves_a_rupture(n) and params_lib.base_name(n).endswith("_mm") for n in pset.free])
    ci95[placed] = np.stack([np.minimum(ci95[placed, 0], value[placed] - step_mm),
                             np.maximum(ci95[placed, 1], value[placed] + step_mm)], axis=-1)
    norms = np.linalg.norm(jac[0], axis=0)
    dead = norms <= 1e-9 * max(float(norms.max()), 1e-300)  # the residuals do not move with it at all
    std[dead], ci95[dead], step[dead] = np.inf, (-np.inf, np.inf), np.nan
    cond, weakest = conditioning(jac, _scales(pset, theta))
    u = u._replace(condition_number=np.array([cond]))
    weak = [n for n, w in zip(pset.free, weakest) if w] if cond > CONDITION_WARNING else []
    return {"std": std, "ci95": ci95, "to_minimum": step,
            "correlation": u.correlation_matrix[0], "condition_number": cond, "weak": weak,
            "noise_std": rows[min(rows)], "noise_std_rows": [rows[i] for i in sorted(rows)], "uncertainty": u}


def _widened(ci95, step, theta, log):
    """Intervals (S, 2) stretched to hold ``theta + step`` (the least-squares minimum): a positive parameter's
    (``log``) by the factor (θ + step)/θ, so it stays above zero (a step past zero by exp(step/θ)), an
    offset's by the step."""
    down, up = np.maximum(-step, 0.0), np.maximum(step, 0.0)
    scale = np.where(theta > 0, theta, 1.0)
    shrink = np.where(down < scale, 1.0 - down / scale, np.exp(-down / scale))
    return np.stack([np.where(log, ci95[:, 0] * shrink, ci95[:, 0] - down),
                     np.where(log, ci95[:, 1] * (1.0 + up / scale), ci95[:, 1] + up)], axis=-1)


def warning(u: Uncertainty, row=0, weak=()):
    """A one-line warning when the row's condition number is large (naming ``weak``, the parameters the
    data fix only in combination), else None."""
    cond = float(u.condition_number[row])
    if cond > CONDITION_WARNING:
        which = f"the combination of {', '.join(weak)}" if weak else "a combination of the parameters"
        return (f"condition number {cond:.3g} > {CONDITION_WARNING:.0e}: the data barely fix {which}; "
                f"{'its' if len(weak) == 1 else 'their'} intervals are wide")
    return None
