"""The guard that keeps a non-finite value from ever winning a minimisation.

It needs only the array namespace: the engines apply it to each rollout's objective
and the swarm core to every fitness it is told, so a NaN or diverged evaluation never
becomes a best.
"""

import jax.numpy as jnp


def sanitize(j, xp=jnp):
    """NaN and ±inf become +inf; ``xp`` is the array namespace (jax.numpy or numpy)."""
    return xp.where(xp.isfinite(j), j, xp.inf)
