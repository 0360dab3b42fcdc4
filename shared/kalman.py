"""The Kalman update both filters share (docs/estimators.md)."""

from __future__ import annotations

import numpy as np


def joseph_update(P: np.ndarray, K: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The covariance after an update with gain K: Σ = (I − K H) P (I − K H)ᵀ + K R Kᵀ, symmetrized.

    The Joseph form stays positive semi-definite under rounding and is valid for
    any gain, not only the optimal one (e.g. a Schmidt "consider" gain whose
    calibration rows are zero).
    """
    A = np.eye(len(P)) - K @ H
    out = A @ P @ A.T + K @ R @ K.T
    return 0.5 * (out + out.T)
