"""How well the data pin (k, c) down: Gauss–Newton covariance at the least-squares optimum.

Residuals are the per-step deviations of the twin from the reference on the
simulation grid, scaled as in the objective: ``(F_sim − F)/F_s`` and
``(ε_sim − ε)/ε_s``, one group per sensor. Their Jacobian in (k N/mm, c N·s/mm)
comes from forward mode (two ``jax.jvp`` tangents of the recorded rollout).

With one group this is the textbook estimate (and mujoco.sysid's ``calculate_intervals``):
``σ² = rᵀr/(n − p)``, ``Cov = σ²·(JᵀJ)⁻¹``. Force and deformation sensors have their
own noise, so each group g gets its own ``σ_g² = r_gᵀr_g/(n_g − p)`` and the
covariance of the least-squares estimate is the sandwich
``(JᵀJ)⁻¹ (Σ_g σ_g² J_gᵀJ_g) (JᵀJ)⁻¹``, which reduces to the former for one group.
95 % intervals are ``θ ± t_(n−p)(0.975)·√Cov_ii``. The condition number is that of
``JᵀJ`` in relative parameters (∂r/∂ln k, ∂r/∂ln c), so it does not depend on units.
The formula holds at the least-squares optimum (the polish's), with independent
noise per sample; memory is O(rows × steps) for the recorded residuals.
"""

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from axial_jax import rollout

CONDITION_WARNING = 1e4
"""Condition numbers above this get a warning (ours): the best- and worst-determined relative
combinations of k and c differ by more than 100× in standard deviation."""


class Uncertainty(NamedTuple):
    """Per-row uncertainty of (k N/mm, c N·s/mm)."""

    estimate: np.ndarray  # (R, 2)
    covariance: np.ndarray  # (R, 2, 2), (N/mm, N·s/mm)²
    ci95: np.ndarray  # (R, 2, 2): [parameter][low, high]
    correlation: np.ndarray  # (R,) k-c correlation
    condition_number: np.ndarray  # (R,)
    noise: np.ndarray  # (R, G) estimated noise σ_g per group, in the residuals' scaled units
    dof: int  # n − p


def gauss_newton(r, jac, groups=None, estimate=None, level=0.95) -> Uncertainty:
    """Covariance, intervals, correlation and condition number from residuals at the optimum.

    Args:
      r: (R, n) residuals.
      jac: (R, n, p) their Jacobian in the parameters.
      groups: (n,) integer sensor label of each residual (one group when None).
      estimate: (R, p) the optimum (the intervals' centre; zeros when None).
      level: confidence level of the intervals.
    """
    r, jac = np.asarray(r, float), np.asarray(jac, float)
    n, p = jac.shape[1:]
    groups = np.zeros(n, int) if groups is None else np.asarray(groups)
    estimate = np.zeros((r.shape[0], p)) if estimate is None else np.asarray(estimate, float)
    hess = np.einsum("rni,rnj->rij", jac, jac)
    inv = np.linalg.inv(hess)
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
    half = stats.t.ppf(0.5 + level / 2, n - p) * sd
    ci = np.stack([estimate - half, estimate + half], axis=-1)
    corr = cov[:, 0, 1] / (sd[:, 0] * sd[:, 1]) if p == 2 else np.full(r.shape[0], np.nan)
    scale = np.where(estimate != 0, estimate, 1.0)
    relative = hess * scale[:, :, None] * scale[:, None, :]
    eig = np.linalg.eigvalsh(relative)
    return Uncertainty(estimate, cov, ci, corr, eig[:, -1] / eig[:, 0], noise, n - p)


@partial(jax.jit, static_argnums=(0, 1))
def _channels(engine, objective, xs, f_ref, e_ref, base, estimate):
    """Scaled residual channels (R, n) and their two tangents (2, R, n); compiled once per engine/shape."""
    rows = estimate.shape[0]

    def channels(kc):
        params = rollout.broadcast(base, rows)._replace(k=kc[:, 0] * 1e3, c=kc[:, 1] * 1e3)
        _, out = engine.batch(params, xs, objective, prescribed=True, record=True)
        force = (out[1] - f_ref) / objective.force_scale_N
        deformation = (out[2] - e_ref) * 1e3 / objective.deformation_scale_mm
        used = [a for a, on in ((force, objective.use_force), (deformation, objective.use_deformation)) if on]
        return jnp.concatenate(used, axis=1)

    directions = jnp.stack([jnp.zeros_like(estimate).at[:, i].set(1.0) for i in range(2)])
    return jax.vmap(lambda d: jax.jvp(channels, (estimate,), (d,)), out_axes=(None, 0))(directions)


def residuals(engine, signals: rollout.Signals, estimate, objective, base):
    """Scaled per-step residuals (R, n), their Jacobian (R, n, 2) and group labels (n,).

    ``estimate`` is (R, 2) in (k N/mm, c N·s/mm); the twin is driven by the
    reference's motion (prescribed). Groups: 0 force, 1 deformation (the terms the
    objective uses).
    """
    xs = engine.inputs(signals)
    dtype = xs[0].dtype
    f_ref, e_ref = (jnp.asarray(a, dtype) for a in (signals.force, signals.deformation))
    base = type(base)(*(jnp.asarray(v, dtype) for v in base))
    r, tangents = _channels(engine, objective, xs, f_ref, e_ref, base, jnp.asarray(estimate, dtype))
    steps = xs[0].shape[-1]
    used = (objective.use_force, objective.use_deformation)
    groups = np.concatenate([np.full(steps, g) for g, on in enumerate(used) if on])
    return np.asarray(r, float), np.moveaxis(np.asarray(tangents, float), 0, -1), groups


def warning(u: Uncertainty, row=0):
    """A one-line warning when the row's condition number is large, else None."""
    cond = float(u.condition_number[row])
    if cond > CONDITION_WARNING:
        return (f"condition number {cond:.3g} > {CONDITION_WARNING:.0e}: the data fix only a combination "
                f"of k and c (correlation {float(u.correlation[row]):+.3f}); their intervals are wide")
    return None
