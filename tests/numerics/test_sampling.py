"""Sampling of uncertain variation parameters against closed-form distribution facts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from app.numerics.sampling import Marginal, correlation_from_covariance, draw, exceedance, quantiles


@pytest.mark.parametrize("method", ["sobol", "random"])
def test_marginals_and_correlation_are_reproduced(method):
    """Moments and correlation of 2^15 samples against the closed forms (tolerances ~4 standard errors)."""
    m = [Marginal("normal", 470.0, 47.0), Marginal("lognormal", 2.0, 0.3), Marginal("uniform", -1.0, 3.0)]
    C = np.array([[1.0, 0.6, 0.0], [0.6, 1.0, -0.3], [0.0, -0.3, 1.0]])
    s = draw(m, C, 2**15, method=method, seed=7)
    x = s.values
    assert x.shape == (2**15, 3)
    n = x.shape[0]
    assert abs(x[:, 0].mean() - 470.0) < 4 * 47 / np.sqrt(n)
    assert abs(x[:, 0].std() / 47.0 - 1) < 0.02
    assert abs(np.median(x[:, 1]) / 2.0 - 1) < 0.01
    assert abs(np.log(x[:, 1]).std() / 0.3 - 1) < 0.02
    assert x[:, 2].min() >= -1.0 and x[:, 2].max() <= 3.0 and abs(x[:, 2].mean() - 1.0) < 0.02
    # Gaussian copula: the normal scores carry C.
    zs = np.column_stack([(x[:, 0] - 470) / 47, np.log(x[:, 1] / 2) / 0.3, stats.norm.ppf((x[:, 2] + 1) / 4)])
    assert np.allclose(np.corrcoef(zs.T), C, atol=0.03)
    again = draw(m, C, 2**15, method=method, seed=7)
    assert np.array_equal(again.values, x), "the same seed gives the same samples"


def test_truncated_normal_matches_its_closed_form():
    mg = Marginal("normal", 0.0, 1.0, lo=-0.5, hi=2.0)
    x = draw([mg], None, 2**14, method="sobol", seed=3).values[:, 0]
    ref = stats.truncnorm(-0.5, 2.0)
    assert x.min() >= -0.5 and x.max() <= 2.0
    assert abs(x.mean() - ref.mean()) < 0.01 and abs(x.std() - ref.std()) < 0.01
    grid = np.linspace(-0.5, 2.0, 7)
    assert np.allclose(mg.cdf(grid), ref.cdf(grid), atol=1e-12)
    assert np.allclose(mg.pdf(grid), ref.pdf(grid), atol=1e-12)


def test_exceedance_interval_covers_the_true_probability():
    """P(X < 0) for X ~ N(0.5, 1) is Phi(-0.5); the 95 % interval covers it (both methods)."""
    truth = stats.norm.cdf(-0.5)
    for method in ("random", "sobol"):
        s = draw([Marginal("normal", 0.5, 1.0)], None, 20000, method=method, seed=11)
        e = exceedance(s.values[:, 0] < 0, s.replicate, method)
        assert e["lower"] <= truth <= e["upper"], (method, e, truth)
        assert e["upper"] - e["lower"] < 0.02


@pytest.mark.parametrize("method", ["random", "sobol"])
def test_no_failure_is_not_a_certainty(method):
    """A rare event (P(X < -4) = 3.2e-5 for X ~ N(0, 1)) unseen in 4096 samples: the interval still bounds it.

    Every Sobol replicate then says 0, whose spread bounds nothing; the upper end must be the
    binomial bound Wilson gives for 0 of n (z^2 / (n + z^2), about 3.84 / n at 95 %), not 0.
    """
    n = 4096
    s = draw([Marginal("normal", 0.0, 1.0)], None, n, method=method, seed=2)
    failed = s.values[:, 0] < -4.0
    assert not failed.any()
    e = exceedance(failed, s.replicate, method)
    z2 = stats.norm.ppf(0.975) ** 2
    assert e["probability"] == 0.0 and e["lower"] == 0.0
    assert e["upper"] == pytest.approx(z2 / (n + z2), rel=1e-12)
    assert e["upper"] > stats.norm.cdf(-4.0)
    every = exceedance(~failed, s.replicate, method)
    assert every["probability"] == 1.0 and every["lower"] == pytest.approx(1 - z2 / (n + z2), rel=1e-12)


def test_covariance_becomes_correlation_and_spread():
    C, d = correlation_from_covariance([[4.0, 1.2], [1.2, 1.0]])
    assert np.allclose(d, [2.0, 1.0]) and np.allclose(C, [[1.0, 0.6], [0.6, 1.0]])
    with pytest.raises(ValueError, match="covariance"):
        correlation_from_covariance([[1.0, 2.0], [0.0, 1.0]])


@pytest.mark.parametrize("bad, field", [
    (dict(kind="beta", a=1.0, b=1.0), "kind"), (dict(kind="normal", a=1.0, b=0.0), "b"),
    (dict(kind="lognormal", a=-1.0, b=0.2), "a"), (dict(kind="uniform", a=2.0, b=1.0), "b"),
    (dict(kind="normal", a=0.0, b=1.0, lo=50.0, hi=60.0), "lo"),
])
def test_bad_marginals_name_the_field(bad, field):
    with pytest.raises(ValueError, match=f"^{field}"):
        Marginal(**bad)


def test_quantiles_ignore_nonfinite():
    q = quantiles(np.array([1.0, 2.0, 3.0, np.nan, np.inf]), (0.5,))
    assert q == {"p50": 2.0}
    assert quantiles(np.array([np.nan]), (0.5,)) == {"p50": None}
