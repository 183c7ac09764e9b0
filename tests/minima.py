"""Test functions with known minima for the swarm tests: (N, S) -> (N,)."""

import jax.numpy as jnp

CENTRE = jnp.array([0.7, -1.3])


def sphere(x):
    return jnp.sum(x**2, axis=-1)


def rosenbrock(x):
    return (1 - x[:, 0]) ** 2 + 100 * (x[:, 1] - x[:, 0] ** 2) ** 2


def rastrigin(x):
    return 10 * x.shape[-1] + jnp.sum(x**2 - 10 * jnp.cos(2 * jnp.pi * x), axis=-1)


def shifted_quadratic(x):
    """An anisotropic bowl with its minimum 0 at CENTRE."""
    return jnp.sum(jnp.array([1.0, 4.0]) * (x - CENTRE) ** 2, axis=-1)


def outside_corner(x):
    """Lowest outside the box [-1, 1]^2, so the swarm presses on the bounds."""
    return jnp.sum((x - 10) ** 2, axis=-1)
