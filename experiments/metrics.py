"""Error metrics of an estimate against truth."""

from __future__ import annotations

import math

import numpy as np

from shared.geometry import wrap
from shared.stats import chi2_ppf


def errors(est: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and signed heading error (rad) per sample."""
    est, truth = np.asarray(est), np.asarray(truth)
    return np.hypot(*(est[:, :2] - truth[:, :2]).T), wrap(est[:, 2] - truth[:, 2])


def summary(est: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    pos, head = errors(est, truth)
    return {"position_rmse_m": float(np.sqrt(np.mean(pos ** 2))), "position_max_m": float(pos.max()),
            "position_final_m": float(pos[-1]), "heading_rmse_deg": math.degrees(float(np.sqrt(np.mean(head ** 2))))}


def nees(est: np.ndarray, covs: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Normalized estimation error squared per sample (3 dof)."""
    d = np.asarray(est) - np.asarray(truth)
    d[:, 2] = wrap(d[:, 2])
    return np.einsum("ni,nij,nj->n", d, np.linalg.inv(covs), d)


def nees_bounds(n_independent: int, dof: int = 3, prob: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds on the average NEES of ``n_independent`` samples."""
    lo = chi2_ppf((1 - prob) / 2, dof * n_independent) / n_independent
    hi = chi2_ppf(1 - (1 - prob) / 2, dof * n_independent) / n_independent
    return lo, hi
