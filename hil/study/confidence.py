"""Binomial confidence bounds on a pass rate: pure functions of (passed, cases, confidence).

Two methods:

- ``clopper-pearson`` (the default): the exact bound, inverted from the binomial tail. It never
  claims more than the data show (coverage at least the nominal level for every true rate), which
  is what a sign-off needs. Computed with ``scipy.stats.beta`` when scipy is installed (it comes
  with the ``test`` extra, not with the bench) and otherwise by bisection on the exact binomial
  tail, so the figures do not depend on what is installed.
- ``wilson``: the score interval, closed form and less conservative (its coverage dips below
  nominal for some rates). Offered for comparison with tools that use it.

One-sided bounds decide ("is the pass rate at least 0.95, with 95 % confidence?"); the
two-sided interval, with ``(1 - confidence) / 2`` in each tail, is what a curve draws.
"""

from __future__ import annotations

import importlib.util
import math
from statistics import NormalDist

CLOPPER_PEARSON, WILSON = "clopper-pearson", "wilson"
METHODS = (CLOPPER_PEARSON, WILSON)


def _check(passed: int, cases: int, confidence: float, method: str) -> None:
    if not (isinstance(cases, int) and isinstance(passed, int) and 0 <= passed <= cases):
        raise ValueError(f"expected 0 <= passed <= cases as whole numbers, got {passed}/{cases}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"expected a confidence strictly between 0 and 1, got {confidence}")
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")


def _have_scipy() -> bool:
    return importlib.util.find_spec("scipy") is not None


def _log_binom_pmf(k: int, n: int, p: float) -> float:
    return (math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1)
            + k * math.log(p) + (n - k) * math.log1p(-p))


def _tail_at_least(k: int, n: int, p: float) -> float:
    """P(X >= k) for X ~ Binomial(n, p), summed in log space (no overflow for large n)."""
    if k <= 0:
        return 1.0
    if p <= 0.0:
        return 0.0
    if p >= 1.0:
        return 1.0
    logs = [_log_binom_pmf(j, n, p) for j in range(k, n + 1)]
    top = max(logs)
    return min(1.0, math.exp(top) * math.fsum(math.exp(v - top) for v in logs))


def _solve_increasing(f, target: float) -> float:
    """The p in [0, 1] where the increasing function ``f`` crosses ``target`` (bisection)."""
    lo, hi = 0.0, 1.0
    for _ in range(80):  # 2**-80: far below any figure printed
        mid = (lo + hi) / 2
        if f(mid) < target:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def _cp_lower(passed: int, cases: int, alpha: float) -> float:
    """The p where seeing ``passed`` or more passes has probability ``alpha``."""
    if passed == 0:
        return 0.0
    if passed == cases:
        return alpha ** (1.0 / cases)  # closed form: p**n = alpha
    if _have_scipy():
        from scipy.stats import beta

        return float(beta.ppf(alpha, passed, cases - passed + 1))
    return _solve_increasing(lambda p: _tail_at_least(passed, cases, p), alpha)


def _cp_upper(passed: int, cases: int, alpha: float) -> float:
    # By symmetry: an upper bound on the pass rate is one minus a lower bound on the fail rate.
    return 1.0 - _cp_lower(cases - passed, cases, alpha)


def _wilson(passed: int, cases: int, z: float, sign: int) -> float:
    if cases == 0 or (sign < 0 and passed == 0) or (sign > 0 and passed == cases):
        return 0.0 if sign < 0 else 1.0  # exact at the ends, where rounding would leave 1e-17
    p = passed / cases
    centre = p + z * z / (2 * cases)
    spread = z * math.sqrt(p * (1 - p) / cases + z * z / (4 * cases * cases))
    return min(1.0, max(0.0, (centre + sign * spread) / (1 + z * z / cases)))


def lower_bound(passed: int, cases: int, confidence: float,
                method: str = CLOPPER_PEARSON) -> float:
    """One-sided lower confidence bound on the pass rate: with probability ``confidence`` the
    true rate is at least this. No cases bound nothing: 0."""
    _check(passed, cases, confidence, method)
    if cases == 0:
        return 0.0
    alpha = 1.0 - confidence
    if method == WILSON:
        return _wilson(passed, cases, NormalDist().inv_cdf(confidence), -1)
    return _cp_lower(passed, cases, alpha)


def upper_bound(passed: int, cases: int, confidence: float,
                method: str = CLOPPER_PEARSON) -> float:
    """One-sided upper confidence bound on the pass rate. No cases: 1."""
    _check(passed, cases, confidence, method)
    if cases == 0:
        return 1.0
    alpha = 1.0 - confidence
    if method == WILSON:
        return _wilson(passed, cases, NormalDist().inv_cdf(confidence), +1)
    return _cp_upper(passed, cases, alpha)


def interval(passed: int, cases: int, confidence: float,
             method: str = CLOPPER_PEARSON) -> tuple[float, float]:
    """Two-sided confidence interval on the pass rate, ``(1 - confidence) / 2`` in each tail."""
    _check(passed, cases, confidence, method)
    two_sided = 1.0 - (1.0 - confidence) / 2
    return (lower_bound(passed, cases, two_sided, method),
            upper_bound(passed, cases, two_sided, method))


def cases_to_qualify(passed: int, cases: int, target: float, confidence: float,
                     method: str = CLOPPER_PEARSON, *, limit: int = 1_000_000) -> int | None:
    """How many more cases, all passing, would lift the lower bound to ``target``; None if not
    even ``limit`` more would (a rate that is already below the target stays below it)."""
    _check(passed, cases, confidence, method)
    if lower_bound(passed, cases, confidence, method) >= target:
        return 0
    if lower_bound(passed + limit, cases + limit, confidence, method) < target:
        return None
    lo, hi = 0, limit  # lower_bound(passed + m, cases + m) grows with m: bisect on m
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if lower_bound(passed + mid, cases + mid, confidence, method) >= target:
            hi = mid
        else:
            lo = mid
    return hi
