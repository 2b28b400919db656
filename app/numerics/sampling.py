"""Random structural variations for probabilistic (Monte-Carlo) flutter: marginals, correlation, sampling.

Each uncertain variation parameter has a marginal distribution (normal,
lognormal, uniform, each optionally truncated to ``[lo, hi]``); parameters
are correlated through a Gaussian copula with a given correlation matrix
``C`` of the underlying standard normals ``z`` (for normal marginals that is
exactly their correlation; a covariance of normal parameters is turned into
``C`` and the standard deviations by :func:`correlation_from_covariance`).
Samples are drawn by plain pseudo-random numbers or by a scrambled Sobol
sequence (quasi-Monte-Carlo), split into ``R`` independent replicates so
that a confidence interval comes from their spread (randomized QMC).

The failure probability ``P(min(q_F, q_D) < q_limit)`` is estimated with a
Wilson score interval for plain random sampling and from the replicate
spread (Student t) for Sobol.

Examples
--------
>>> m = [Marginal("normal", 470.0, 50.0)]
>>> s = draw(m, None, 1024, method="sobol", seed=1)
>>> round(float(s.values.mean()), 1), s.values.shape
(470.0, (1024, 1))
"""

from __future__ import annotations

from dataclasses import dataclass

import warnings

import numpy as np
from scipy import stats
from scipy.stats import qmc

__all__ = ["Marginal", "Samples", "correlation_from_covariance", "draw", "exceedance", "quantiles"]

_KINDS = ("normal", "lognormal", "uniform")
#: Independent scrambles of a Sobol draw, for its confidence interval.
SOBOL_REPLICATES = 8


@dataclass(frozen=True)
class Marginal:
    """One parameter's distribution.

    ``normal``: ``a`` = mean, ``b`` = standard deviation.  ``lognormal``:
    ``a`` = median, ``b`` = standard deviation of the natural logarithm.
    ``uniform``: ``a`` = low, ``b`` = high.  ``lo``/``hi`` truncate
    (``None`` = unbounded); the truncated distribution is the conditional one.
    """

    kind: str
    a: float
    b: float
    lo: float | None = None
    hi: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"kind: expected one of {_KINDS}, got {self.kind!r}")
        for name in ("a", "b"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: must be finite")
        if self.kind in ("normal", "lognormal") and not self.b > 0:
            raise ValueError("b: the spread must be positive")
        if self.kind == "lognormal" and not self.a > 0:
            raise ValueError("a: the median of a lognormal must be positive")
        if self.kind == "uniform" and not self.b > self.a:
            raise ValueError("b: the high end must exceed the low end")
        if self.lo is not None and self.hi is not None and not self.hi > self.lo:
            raise ValueError("hi: the truncation interval is empty")
        if self.lo is not None or self.hi is not None:
            p_lo, p_hi = self._base_cdf(self.lo, -np.inf), self._base_cdf(self.hi, np.inf)
            if not p_hi - p_lo > 1e-12:
                raise ValueError("lo: the truncation interval holds no probability")

    def _dist(self):  # noqa: ANN202
        if self.kind == "normal":
            return stats.norm(self.a, self.b)
        if self.kind == "lognormal":
            return stats.lognorm(s=self.b, scale=self.a)
        return stats.uniform(self.a, self.b - self.a)

    def _base_cdf(self, x: float | None, default: float) -> float:
        return float(self._dist().cdf(default if x is None else x))

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Quantile function of the (truncated) marginal at probabilities ``u`` in (0, 1)."""
        p_lo = self._base_cdf(self.lo, -np.inf)
        p_hi = self._base_cdf(self.hi, np.inf)
        return self._dist().ppf(p_lo + (p_hi - p_lo) * u)

    def cdf(self, x: np.ndarray) -> np.ndarray:
        """Distribution function of the (truncated) marginal."""
        p_lo = self._base_cdf(self.lo, -np.inf)
        p_hi = self._base_cdf(self.hi, np.inf)
        return np.clip((self._dist().cdf(x) - p_lo) / (p_hi - p_lo), 0.0, 1.0)

    def pdf(self, x: np.ndarray) -> np.ndarray:
        """Density of the (truncated) marginal."""
        p_lo = self._base_cdf(self.lo, -np.inf)
        p_hi = self._base_cdf(self.hi, np.inf)
        x = np.asarray(x, dtype=float)
        inside = np.ones(x.shape, bool)
        if self.lo is not None:
            inside &= x >= self.lo
        if self.hi is not None:
            inside &= x <= self.hi
        return np.where(inside, self._dist().pdf(x) / (p_hi - p_lo), 0.0)


@dataclass(frozen=True)
class Samples:
    """Drawn parameter values, shape (N, P), and the replicate index of each row."""

    values: np.ndarray
    replicate: np.ndarray
    method: str


def correlation_from_covariance(cov) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """``(C, std)`` of a covariance matrix (symmetric positive definite)."""
    S = np.asarray(cov, dtype=float)
    if S.ndim != 2 or S.shape[0] != S.shape[1] or not np.all(np.isfinite(S)):
        raise ValueError("covariance: expected a finite square matrix")
    if not np.allclose(S, S.T, rtol=1e-10, atol=0):
        raise ValueError("covariance: must be symmetric")
    d = np.sqrt(np.diag(S))
    if not np.all(d > 0):
        raise ValueError("covariance: variances must be positive")
    return S / np.outer(d, d), d


def _check_correlation(C, P: int) -> np.ndarray:  # noqa: ANN001
    if C is None:
        return np.eye(P)
    C = np.asarray(C, dtype=float)
    if C.shape != (P, P) or not np.all(np.isfinite(C)):
        raise ValueError(f"correlation: expected a finite {P}x{P} matrix")
    if not np.allclose(C, C.T, rtol=0, atol=1e-12) or not np.allclose(np.diag(C), 1.0, atol=1e-12):
        raise ValueError("correlation: must be symmetric with a unit diagonal")
    if np.linalg.eigvalsh(C).min() <= 1e-12:
        raise ValueError("correlation: must be positive definite")
    return C


def draw(marginals: list[Marginal], correlation, n: int, *, method: str = "sobol", seed: int = 0) -> Samples:  # noqa: ANN001
    """``n`` samples of the parameters (Gaussian copula of the marginals).

    Parameters
    ----------
    marginals : list of Marginal
        One per parameter, in column order.
    correlation : array_like, shape (P, P), or None
        Correlation of the underlying standard normals (None: independent).
    n : int
        Number of samples (for ``"sobol"`` split into ``SOBOL_REPLICATES``
        scrambled replicates of equal size; ``n`` is rounded up to a multiple).
    method : {"sobol", "random"}
    seed : int
        Seed of the generator (the same seed gives the same samples).

    Returns
    -------
    Samples
    """
    P = len(marginals)
    if P < 1:
        raise ValueError("marginals: at least one parameter is needed")
    if not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n: expected an integer >= 2, got {n!r}")
    if method not in ("sobol", "random"):
        raise ValueError(f"method: expected 'sobol' or 'random', got {method!r}")
    C = _check_correlation(correlation, P)
    L = np.linalg.cholesky(C)
    rng = np.random.default_rng(seed)
    if method == "random":
        z = rng.standard_normal((int(n), P))
        rep = np.arange(int(n)) % SOBOL_REPLICATES
    else:
        R = SOBOL_REPLICATES
        m = -(-int(n) // R)
        blocks = []
        for _r in range(R):
            eng = qmc.Sobol(d=P, scramble=True, seed=rng)
            # Sobol balance holds for powers of two; other sizes are still valid (scrambled) QMC points.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                u = eng.random(m)
            blocks.append(stats.norm.ppf(np.clip(u, 1e-16, 1 - 1e-16)))
        z = np.concatenate(blocks)
        rep = np.repeat(np.arange(R), m)
    u = stats.norm.cdf(z @ L.T)
    u = np.clip(u, 1e-16, 1 - 1e-16)
    vals = np.column_stack([mg.ppf(u[:, p]) for p, mg in enumerate(marginals)])
    return Samples(values=vals, replicate=rep, method=method)


def exceedance(failed: np.ndarray, replicate: np.ndarray, method: str, confidence: float = 0.95) -> dict[str, float]:
    """Probability of ``failed`` with a confidence interval.

    ``random``: Wilson score interval.  ``sobol``: mean over the scrambled
    replicates with a Student-t interval from their spread (randomized QMC),
    except where the replicates cannot spread: with no failure at all (or
    only failures) every replicate says 0 (or 1), which bounds nothing, and
    the interval is Wilson's for the ``n`` samples (about ``[0, 3.8 / n]``
    at 95 %), as for plain random sampling.

    Examples
    --------
    >>> e = exceedance(np.zeros(4096, bool), np.arange(4096) % 8, "sobol")
    >>> e["probability"], e["lower"], round(e["upper"] * 4096, 2)
    (0.0, 0.0, 3.84)
    """
    f = np.asarray(failed, dtype=bool)
    n = f.size
    if n == 0:
        raise ValueError("failed: no samples")
    p = float(f.mean())
    zq = float(stats.norm.ppf(0.5 + confidence / 2))
    k = int(f.sum())
    if method == "random" or k in (0, n):
        den = 1 + zq**2 / n
        centre = (p + zq**2 / (2 * n)) / den
        half = zq * np.sqrt(p * (1 - p) / n + zq**2 / (4 * n**2)) / den
        lo, hi = centre - half, centre + half
    else:
        reps = np.unique(replicate)
        per = np.array([f[replicate == r].mean() for r in reps])
        p = float(per.mean())
        t = float(stats.t.ppf(0.5 + confidence / 2, df=max(per.size - 1, 1)))
        half = t * float(per.std(ddof=1)) / np.sqrt(per.size) if per.size > 1 else 1.0
        lo, hi = p - half, p + half
    return {"probability": p, "lower": max(0.0, float(lo)), "upper": min(1.0, float(hi)), "confidence": confidence,
            "n_samples": int(n)}


def quantiles(x: np.ndarray, levels=(0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)) -> dict[str, float | None]:  # noqa: ANN001
    """Quantiles of the finite values of ``x`` (None when there are none)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return {f"p{round(100 * q, 3):g}": (float(np.quantile(x, q)) if x.size else None) for q in levels}
