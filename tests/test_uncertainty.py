"""Gauss–Newton intervals against linear least squares with a known covariance, and mujoco.sysid."""

import ast
from pathlib import Path

import numpy as np
import pytest
import scipy.special

from axial_jax.optim import uncertainty

TRUE = np.array([2.0, -0.5])


def _design(n=200):
    t = np.linspace(0.0, 1.0, n)
    return np.stack([np.ones(n), t], axis=1)


def _fit(a, y):
    """Least-squares estimates, residuals and Jacobians for a batch of responses y (R, n)."""
    est = np.linalg.lstsq(a, y.T, rcond=None)[0].T
    r = est @ a.T - y
    return est, r, np.broadcast_to(a, (y.shape[0],) + a.shape)


def test_single_group_is_the_textbook_covariance():
    a = _design()
    rng = np.random.default_rng(0)
    y = (a @ TRUE + rng.normal(0, 0.3, a.shape[0]))[None]
    est, r, jac = _fit(a, y)
    u = uncertainty.gauss_newton(r, jac, estimate=est)
    s2 = r[0] @ r[0] / (a.shape[0] - 2)
    np.testing.assert_allclose(u.covariance[0], s2 * np.linalg.inv(a.T @ a), rtol=1e-12)
    half = scipy.special.stdtrit(a.shape[0] - 2, 0.975) * np.sqrt(np.diag(u.covariance[0]))
    np.testing.assert_allclose(u.ci95[0], np.stack([est[0] - half, est[0] + half], axis=1), rtol=1e-12)
    np.testing.assert_allclose(u.noise[0, 0], np.sqrt(s2))


def test_intervals_cover_the_truth_95_percent_and_match_the_known_covariance():
    a = _design()
    rng = np.random.default_rng(1)
    sigma, trials = 0.3, 4000
    y = a @ TRUE + rng.normal(0, sigma, (trials, a.shape[0]))
    est, r, jac = _fit(a, y)
    u = uncertainty.gauss_newton(r, jac, estimate=est)
    known = sigma**2 * np.linalg.inv(a.T @ a)
    np.testing.assert_allclose(u.covariance.mean(axis=0), known, rtol=0.02)
    np.testing.assert_allclose(np.cov(est.T), known, rtol=0.1)
    cover = (u.ci95[:, :, 0] <= TRUE) & (TRUE <= u.ci95[:, :, 1])
    assert np.all(np.abs(cover.mean(axis=0) - 0.95) < 0.012)
    rho = known[0, 1] / np.sqrt(known[0, 0] * known[1, 1])
    np.testing.assert_allclose(u.correlation, rho, rtol=1e-9)


def test_per_sensor_noise_keeps_coverage_where_one_pooled_sigma_fails():
    n = 200
    t = np.linspace(0.0, 1.0, n)
    # sensor 0 (quiet) sees mostly the first parameter, sensor 1 (noisy) mostly the second
    a = np.concatenate([np.stack([np.ones(n), 0.1 * t], 1), np.stack([0.1 * np.ones(n), t], 1)])
    groups = np.repeat([0, 1], n)
    sigma = np.where(groups == 0, 0.05, 1.0)
    rng = np.random.default_rng(2)
    y = a @ TRUE + rng.normal(0, 1, (3000, 2 * n)) * sigma
    est, r, jac = _fit(a, y)
    cover = lambda u: ((u.ci95[:, :, 0] <= TRUE) & (TRUE <= u.ci95[:, :, 1])).mean(axis=0)
    split = cover(uncertainty.gauss_newton(r, jac, groups, est))
    pooled = cover(uncertainty.gauss_newton(r, jac, None, est))
    assert np.all(np.abs(split - 0.95) < 0.015), split
    assert pooled[0] > 0.99, pooled


def _sysid_calculate_intervals():
    """mujoco.sysid's calculate_intervals, taken from its source (its package imports need extras)."""
    import mujoco

    path = Path(mujoco.__file__).parent / "sysid" / "_src" / "optimize.py"
    if not path.is_file():
        pytest.skip("mujoco.sysid is not installed")
    tree = ast.parse(path.read_text())
    node = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "calculate_intervals")
    scope = {"np": np, "scipy": scipy}
    exec(compile(ast.Module([node], []), str(path), "exec"), scope)  # noqa: S102 (trusted installed source)
    return scope["calculate_intervals"]


def test_agrees_with_mujoco_sysid_on_the_same_residuals():
    calculate_intervals = _sysid_calculate_intervals()
    rng = np.random.default_rng(3)
    a = _design(300) * np.array([1.0, 40.0])
    y = (a @ TRUE + rng.normal(0, 0.2, 300))[None]
    est, r, jac = _fit(a, y)
    sigma, half = calculate_intervals([r[0]], jac[0])
    u = uncertainty.gauss_newton(r, jac, estimate=est)
    np.testing.assert_allclose(u.covariance[0], sigma, rtol=1e-9)
    np.testing.assert_allclose(u.ci95[0, :, 1] - est[0], half, rtol=1e-9)


def test_condition_number_warns_only_when_the_data_fix_a_combination():
    n = 100
    t = np.linspace(0.0, 1.0, n)
    rng = np.random.default_rng(4)
    est = np.array([[1.0, 1.0]])
    good = np.stack([np.ones(n), t], 1)[None]
    bad = np.stack([t, t * (1 + 1e-4 * rng.normal(size=n))], 1)[None]
    r = rng.normal(0, 0.1, (1, n))
    ok = uncertainty.gauss_newton(r, good, estimate=est)
    assert ok.condition_number[0] < 100 and uncertainty.warning(ok) is None
    poor = uncertainty.gauss_newton(r, bad, estimate=est)
    assert poor.condition_number[0] > uncertainty.CONDITION_WARNING
    assert "condition number" in uncertainty.warning(poor)
    assert abs(poor.correlation[0]) > 0.999


def test_a_poorly_determined_positive_parameter_gets_a_log_interval_that_stays_positive():
    a = _design()
    a = a * np.array([1.0, 0.02])  # the second parameter barely moves the response: its σ exceeds its value
    rng = np.random.default_rng(4)
    est_true = np.array([2.0, 0.5])
    y = (a @ est_true + rng.normal(0, 0.3, a.shape[0]))[None]
    est, r, jac = _fit(a, y)
    est[0, 1] = 0.5  # a positive estimate, as the box of a magnitude keeps it
    linear = uncertainty.gauss_newton(r, jac, estimate=est)
    log = uncertainty.gauss_newton(r, jac, estimate=est, log=[False, True])
    sd = np.sqrt(np.diagonal(linear.covariance[0]))
    assert sd[1] > est[0, 1] and linear.ci95[0, 1, 0] < 0  # the linear interval crosses zero
    lo, hi = log.ci95[0, 1]
    z = scipy.special.stdtrit(a.shape[0] - 2, 0.975)
    assert 0 < lo < est[0, 1] < hi
    np.testing.assert_allclose([np.log(lo), np.log(hi)], np.log(0.5) + np.array([-1, 1]) * z * sd[1] / 0.5)
    np.testing.assert_allclose(log.ci95[0, 0], linear.ci95[0, 0])  # the other stays linear
    np.testing.assert_allclose(log.covariance, linear.covariance)


@pytest.mark.parametrize("dof", [1, 2, 3, 5, 10, 30, 198, 1000, 10**5, 10**7])
def test_t_quantile_is_scipys(dof):
    for probability in (0.6, 0.9, 0.975, 0.995, 0.9995, 1 - 1e-9):
        assert uncertainty.t_quantile(dof, probability) == pytest.approx(
            scipy.special.stdtrit(dof, probability), rel=1e-8, abs=1e-12)


def test_t_quantile_of_no_degree_of_freedom_is_nan():
    assert np.isnan(uncertainty.t_quantile(0, 0.975)) and np.isnan(uncertainty.t_quantile(-4, 0.975))
