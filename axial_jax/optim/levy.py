"""Symmetric alpha-stable (Levy) variates, and the Levy flight of the PSO and CS–PSO.

The paper draws Levy steps with stability index beta = 2. We sample them by the
Chambers-Mallows-Stuck (CMS) method rather than Mantegna's algorithm, because
Mantegna scales its numerator by

    sigma_u = [Γ(1+β) sin(πβ/2) / (Γ((1+β)/2) β 2^((β-1)/2))]^(1/β),

which is zero at β = 2 (sin π = 0): every Mantegna step would vanish. CMS is
exact on the whole range 0 < alpha <= 2 and needs only two uniform draws.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np

from axial_jax.errors import InputError


def stable(key, alpha, shape, dtype=jnp.float32):
    """Draw symmetric alpha-stable variates S(alpha, 0, 1, 0) by CMS.

    With V ~ U(-π/2, π/2) and W ~ Exp(1),

        X = sin(αV) / cos(V)^(1/α) · (cos((1-α)V) / W)^((1-α)/α).

    At alpha = 2 this is X = 2 sin(V) sqrt(W), a Gaussian with variance 2 (not
    1: the standard stable scale is 1/sqrt(2) of the standard deviation); at
    alpha = 1 it is X = tan(V), a standard Cauchy variate.

    ``alpha`` may be a traced scalar. V is drawn from a closed interval strictly
    inside (-π/2, π/2) and W is kept positive, so cos(V) > 0 and log(W) is
    finite; the formula is evaluated in log space and saturated at the largest
    finite value of ``dtype`` (reachable only for small alpha, whose true
    variates can exceed it), so the result is never inf or NaN.
    """
    if isinstance(alpha, (int, float)) and not 0 < alpha <= 2:
        raise InputError(f"alpha must be in (0, 2], got {alpha}")
    dtype = jnp.dtype(dtype)
    alpha = jnp.asarray(alpha, dtype)
    # The largest value of dtype below π/2 (float32(π/2) itself lies above it).
    half_pi = np.nextafter(np.asarray(math.pi / 2, dtype), np.asarray(0, dtype))
    tiny = jnp.finfo(dtype).tiny
    key_v, key_w = jax.random.split(key)
    v = jax.random.uniform(key_v, shape, dtype, -half_pi, half_pi)
    w = jnp.maximum(jax.random.exponential(key_w, shape, dtype), tiny)
    log_abs = (
        jnp.log(jnp.abs(jnp.sin(alpha * v)))
        - jnp.log(jnp.cos(v)) / alpha
        + (1 - alpha) / alpha * (jnp.log(jnp.cos((1 - alpha) * v)) - jnp.log(w))
    )
    # sin(αV) has the sign of V because |αV| < π.
    return jnp.sign(v) * jnp.minimum(jnp.exp(log_abs), jnp.finfo(dtype).max)


def flight(key, x, best, alpha, beta):
    """Levy-flight candidates around each particle, scaled by its distance to the best
    (Eqs. 11-13; Yang & Deb's cuckoo egg): ``x + α·(x − best)·L(β)``, L drawn by :func:`stable`."""
    return x + alpha * (x - best) * stable(key, beta, x.shape, x.dtype)
