"""Binomial bounds against published values, and the pure Clopper-Pearson against scipy's."""

from __future__ import annotations

import itertools

import pytest

from hil.study import confidence
from hil.study.confidence import (
    CLOPPER_PEARSON,
    WILSON,
    cases_to_qualify,
    interval,
    lower_bound,
    upper_bound,
)


@pytest.fixture(params=["scipy", "pure"])
def exact(request, monkeypatch):
    """Run a Clopper-Pearson test on scipy's beta quantiles and on the bisection fallback."""
    if request.param == "scipy":
        pytest.importorskip("scipy")
    else:
        monkeypatch.setattr(confidence, "_have_scipy", lambda: False)
    return request.param


# Clopper & Pearson (1934) / the exact interval as tabulated (e.g. Newcombe 1998, table II) and
# as R's binom.test prints it: 95 % two-sided.
@pytest.mark.parametrize(("passed", "cases", "low", "high"), [
    (5, 10, 0.1871, 0.8129),
    (0, 10, 0.0, 0.3085),
    (10, 10, 0.6915, 1.0),
    (95, 100, 0.8872, 0.9836),
    (81, 263, 0.2527, 0.3676),  # Newcombe's example 81/263
])
def test_clopper_pearson_two_sided_matches_published_values(exact, passed, cases, low, high):
    lo, hi = interval(passed, cases, 0.95, CLOPPER_PEARSON)
    assert lo == pytest.approx(low, abs=1e-4)
    assert hi == pytest.approx(high, abs=1e-4)


def test_all_passing_one_sided_bound_is_the_closed_form(exact):
    # n cases, none failing: P(all pass | p) = p**n = alpha, the "rule of 59" for 95 %/95 %.
    assert lower_bound(59, 59, 0.95) == pytest.approx(0.05 ** (1 / 59))
    assert lower_bound(59, 59, 0.95) >= 0.95 > lower_bound(58, 58, 0.95)
    assert cases_to_qualify(0, 0, 0.95, 0.95) == 59
    # One failure costs about 34 more cases (93 with one failure is the classic figure).
    assert cases_to_qualify(0, 1, 0.95, 0.95) == 93 - 1
    assert lower_bound(92, 93, 0.95) >= 0.95 > lower_bound(91, 92, 0.95)


def test_pure_fallback_agrees_with_scipy(monkeypatch):
    pytest.importorskip("scipy")
    grid = [(k, n, c) for n in (1, 7, 30, 200) for k in range(0, n + 1, max(1, n // 6))
            for c in (0.8, 0.95, 0.99)]
    with_scipy = [(lower_bound(k, n, c), upper_bound(k, n, c)) for k, n, c in grid]
    monkeypatch.setattr(confidence, "_have_scipy", lambda: False)
    pure = [(lower_bound(k, n, c), upper_bound(k, n, c)) for k, n, c in grid]
    for (a_lo, a_hi), (b_lo, b_hi) in zip(with_scipy, pure, strict=True):
        assert a_lo == pytest.approx(b_lo, abs=1e-9)
        assert a_hi == pytest.approx(b_hi, abs=1e-9)


# Wilson (1927) score interval, 95 % two-sided (z = 1.95996), as in Newcombe 1998 table II.
@pytest.mark.parametrize(("passed", "cases", "low", "high"), [
    (5, 10, 0.2366, 0.7634),
    (0, 10, 0.0, 0.2775),
    (81, 263, 0.2553, 0.3662),
])
def test_wilson_matches_published_values(passed, cases, low, high):
    lo, hi = interval(passed, cases, 0.95, WILSON)
    assert lo == pytest.approx(low, abs=1e-4)
    assert hi == pytest.approx(high, abs=1e-4)


def test_wilson_one_sided_uses_the_one_sided_quantile():
    # 20/20 at 95 % one-sided: z = 1.6449, lower = n / (n + z**2).
    z2 = 1.6448536269514722 ** 2
    assert lower_bound(20, 20, 0.95, WILSON) == pytest.approx(20 / (20 + z2))


@pytest.mark.parametrize("method", [CLOPPER_PEARSON, WILSON])
def test_bounds_are_ordered_and_tighten_with_cases(method):
    for k, n in itertools.product(range(0, 21, 4), (20, 40)):
        lo, hi = interval(k, n, 0.95, method)
        assert 0.0 <= lower_bound(k, n, 0.95, method) <= k / n <= upper_bound(k, n, 0.95, method)
        assert lo <= lower_bound(k, n, 0.95, method)  # two-sided is wider than one-sided
        assert hi >= upper_bound(k, n, 0.95, method)
    assert lower_bound(190, 200, 0.95, method) > lower_bound(19, 20, 0.95, method)


def test_clopper_pearson_is_the_more_cautious_at_the_top():
    # For a sign-off, the exact bound must not claim more than Wilson at a high pass rate.
    assert lower_bound(60, 60, 0.95, CLOPPER_PEARSON) < lower_bound(60, 60, 0.95, WILSON)


def test_no_cases_bound_nothing():
    assert lower_bound(0, 0, 0.95) == 0.0
    assert upper_bound(0, 0, 0.95) == 1.0


@pytest.mark.parametrize(("args", "match"), [
    ((5, 4, 0.95), "passed <= cases"),
    ((-1, 4, 0.95), "passed <= cases"),
    ((1, 4, 1.0), "confidence"),
    ((1, 4, 0.0), "confidence"),
])
def test_bad_arguments_are_refused(args, match):
    with pytest.raises(ValueError, match=match):
        lower_bound(*args)
    with pytest.raises(ValueError, match="unknown method"):
        lower_bound(1, 4, 0.95, "agresti")


def test_a_rate_below_the_target_never_qualifies():
    assert cases_to_qualify(0, 1000, 0.95, 0.95, limit=10_000) is None
