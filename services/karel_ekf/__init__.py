"""Karel's localization cores (docs/thesis.md §3–§5): pure numpy, no bus, no clock.

- :mod:`.odometry` — exact arc model of the wheel odometry, its Jacobians G, V and noise M.
- :mod:`.lines`    — floor-line measurement model (ρ, α) with Jacobian, Mahalanobis association.
- :mod:`.ekf`      — :class:`~services.karel_ekf.ekf.KarelEKF` (predict / update_lines, out-of-order).
- :mod:`.baselines`— :class:`OdometryOnly` and :class:`GeometricCorrection` (thesis §5 comparisons).
- :mod:`.config`   — :class:`KarelEKFConfig`.
- :mod:`shared.history`, :mod:`shared.stats` — rollback buffer and chi-square quantiles (shared with humanoid_kf).

State everywhere: μ = (x m, y m, θ rad) of Karel's centre in the world frame W, θ counter-clockwise
from +x, wrapped to [-π, π); Σ is its 3×3 covariance. Stamps are integer nanoseconds.
"""
