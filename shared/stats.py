"""Chi-square quantiles without scipy (used for Mahalanobis gates and consistency tests).

``chi2_ppf(p, k)`` inverts the regularized lower incomplete gamma function
P(k/2, x/2) by bisection; P is evaluated by its series (x < a + 1) or its
continued fraction (Numerical Recipes §6.2). Accurate to ~1e-10 relative.
"""

from __future__ import annotations

import math
from functools import lru_cache


def _gammainc_lower_reg(a: float, x: float) -> float:
    """P(a, x) = γ(a, x) / Γ(a)."""
    if x <= 0.0:
        return 0.0
    log_pref = -x + a * math.log(x) - math.lgamma(a)
    if x < a + 1.0:
        term = 1.0 / a
        total = term
        n = a
        for _ in range(10_000):
            n += 1.0
            term *= x / n
            total += term
            if abs(term) < abs(total) * 1e-16:
                break
        return total * math.exp(log_pref)
    # Lentz continued fraction for Q(a, x)
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 10_000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return 1.0 - math.exp(log_pref) * h


def chi2_cdf(x: float, k: int) -> float:
    """CDF of the chi-square distribution with k degrees of freedom."""
    return _gammainc_lower_reg(0.5 * k, 0.5 * x)


@lru_cache(maxsize=256)
def chi2_ppf(p: float, k: int) -> float:
    """Quantile: the x with chi2_cdf(x, k) = p, for 0 < p < 1, k ≥ 1."""
    if not 0.0 < p < 1.0 or k < 1:
        raise ValueError("need 0 < p < 1 and k >= 1")
    lo, hi = 0.0, max(1.0, float(k))
    while chi2_cdf(hi, k) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_cdf(mid, k) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)
