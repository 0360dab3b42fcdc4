"""The Monte Carlo NEES test (experiments/consistency.py): its bounds hold for a consistent filter whose
errors are correlated within a run, and reject an overconfident one."""

import numpy as np
import pytest

from experiments import metrics
from experiments.consistency import FIGURES, summarize


def runs_nees(rng, shape, n_samples, rho, scale):
    """Runs' average NEES (3 dof): AR(1) errors of unit variance, judged with a σ ``scale`` × too small."""
    e = rng.standard_normal((*shape, 3))
    total = np.sum((e * scale) ** 2, axis=-1)
    for _ in range(1, n_samples):
        e = rho * e + np.sqrt(1 - rho ** 2) * rng.standard_normal((*shape, 3))
        total += np.sum((e * scale) ** 2, axis=-1)
    return total / n_samples


@pytest.mark.parametrize("scale, inside_at_least, inside_at_most", [(1.0, 0.95, 1.0), (1.6, 0.0, 0.2)])
def test_bounds_for_n_runs_hold_with_correlated_samples(scale, inside_at_least, inside_at_most):
    """300 samples per run correlated over ~100 (ρ = 0.99): one-sample-per-second bounds would reject a
    consistent filter most of the time; the N-run bounds accept it ≥ 95 % and reject σ 1.6× too small."""
    rng = np.random.default_rng(3)
    n_runs, trials = 5, 200
    lo, hi = metrics.nees_bounds(n_runs)
    assert (lo, hi) == pytest.approx((1.2524, 5.4975), abs=1e-3)      # χ²(15) 2.5 % and 97.5 %, / 5
    anees = runs_nees(rng, (trials, n_runs), 300, 0.99, scale).mean(axis=1)
    inside = np.mean((lo <= anees) & (anees <= hi))
    assert inside_at_least <= inside <= inside_at_most, inside
    if scale == 1.0:      # bounds that count every run's 300 samples as independent reject it most of the time
        lo_n, hi_n = metrics.nees_bounds(n_runs * 300)
        assert np.mean((lo_n <= anees) & (anees <= hi_n)) < 0.5


def test_summarize_averages_each_figure_over_the_seeds():
    def seed(nees):
        return {"localization": {"normal": {"ekf": {"nees_mean": nees}}},
                "humanoid": {r: {"kf": {"nees_mean": nees, "relative_nees_mean": nees / 2}} for r in ("still", "follow")}}
    out = summarize({1: seed(2.0), 2: seed(4.0), 3: seed(9.0)})
    lo, hi = metrics.nees_bounds(3)
    assert out["runs"] == 3 and out["bounds_95"] == [lo, hi]
    assert out["figures"]["ekf.nees_mean"] == pytest.approx(5.0)
    assert out["figures"]["humanoid.still.kf.relative_nees_mean"] == pytest.approx(2.5)
    assert out["figures"]["humanoid.follow.kf.nees_bound_high"] == hi
    assert {row[0] for row in out["rows"]} == set(FIGURES)
    verdict = {row[0]: row[-1] for row in out["rows"]}
    assert verdict["ekf.nees_mean"] == ("yes" if lo <= 5.0 <= hi else "no")
