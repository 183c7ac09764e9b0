"""Distribution checks of the CMS alpha-stable sampler."""

import math

import jax
import numpy as np
import pytest

from axial_jax.errors import InputError
from axial_jax.optim import levy

N = 1_000_000
# One compile for every alpha: the shape is static, alpha is traced.
_sample = jax.jit(levy.stable, static_argnums=(2,))


def draw(alpha, seed=0):
    return np.asarray(_sample(jax.random.key(seed), alpha, (N,)), np.float64)


def test_beta_2_is_gaussian_with_variance_2():
    x = draw(2.0)
    assert np.all(np.isfinite(x))
    assert abs(x.mean()) < 0.01  # standard error 0.0014
    assert x.var() == pytest.approx(2.0, rel=0.02)  # standard error 0.14 %
    kurtosis = np.mean((x - x.mean()) ** 4) / x.var() ** 2
    assert kurtosis == pytest.approx(3.0, abs=0.05)  # standard error 0.005


def test_beta_2_steps_do_not_degenerate():
    """Mantegna's sigma_u is 0 at beta = 2; CMS steps are a proper Gaussian."""
    x = draw(2.0, seed=1)
    assert np.count_nonzero(x == 0) == 0
    assert np.mean(np.abs(x) < 1e-3) < 1e-3  # Gaussian N(0, 2): 4.5e-4
    assert x.std() > 1.3


def test_beta_1_5_has_power_law_tails():
    x = np.abs(draw(1.5))
    assert np.all(np.isfinite(x))
    tail = {t: np.mean(x > t) for t in (20.0, 40.0)}
    # P(|X| > x) ~ C x^-α, C = (1-α) / (Γ(2-α) cos(πα/2)) (Samorodnitsky & Taqqu
    # 1994, Prop. 1.2.15), which is 1/sqrt(2π) at α = 1.5.
    c = (1 - 1.5) / (math.gamma(0.5) * math.cos(0.75 * math.pi))
    assert tail[20.0] == pytest.approx(c * 20.0**-1.5, rel=0.1)  # ~4600 samples
    assert tail[40.0] / tail[20.0] == pytest.approx(2.0**-1.5, rel=0.1)
    # A Gaussian of variance 2 has P(|X| > 20) ~ 1e-45.
    assert tail[20.0] > 1e-3


def test_beta_1_is_cauchy():
    x = np.sort(draw(1.0))
    cdf = 0.5 + np.arctan(x) / np.pi
    empirical = np.arange(1, N + 1) / N
    ks = np.max(np.abs(cdf - empirical))
    assert ks < 1.63 / math.sqrt(N)  # the 1 % critical value of Kolmogorov-Smirnov


def test_small_alpha_stays_finite():
    x = draw(0.05)
    assert np.all(np.isfinite(x))


def test_float64():
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    try:
        x = levy.stable(jax.random.key(3), 2.0, (1000,), np.float64)
        assert x.dtype == np.float64
        assert np.all(np.isfinite(x))
    finally:
        jax.config.update("jax_enable_x64", previous)


@pytest.mark.parametrize("alpha", [0.0, 2.5, -1.0])
def test_rejects_alpha_outside_range(alpha):
    with pytest.raises(InputError, match="alpha"):
        levy.stable(jax.random.key(0), alpha, (3,))
