"""The shared Joseph-form update."""

import numpy as np

from shared.kalman import joseph_update


def test_joseph_equals_the_standard_form_for_the_optimal_gain_and_stays_psd_for_any_gain():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 5))
    P = A @ A.T + 0.1 * np.eye(5)
    H = rng.normal(size=(3, 5))
    R = np.diag([0.2, 0.1, 0.3])
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    np.testing.assert_allclose(joseph_update(P, K, H, R), (np.eye(5) - K @ H) @ P, atol=1e-10)
    K_consider = K.copy()
    K_consider[3:] = 0.0                                   # a Schmidt gain: not optimal, still a valid update
    out = joseph_update(P, K_consider, H, R)
    assert np.allclose(out, out.T) and np.linalg.eigvalsh(out).min() > 0
    assert not np.allclose(out, (np.eye(5) - K_consider @ H) @ P)      # the short form would be wrong here
