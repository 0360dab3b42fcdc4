"""The humanoid's localization cores (docs/thesis.md §6): pure numpy, no bus, no clock.

- :mod:`.model`     — the marker measurement model z = (h_I, u_I/h_I, l1/l_I), Jacobians H and J_R,
                      relative pose (d, e, ψ) ↔ world pose with covariance propagation.
- :mod:`.kf`        — :class:`~services.humanoid_kf.kf.HumanoidKF` (world-pose filter fed by image features).
- :mod:`.geometric` — the geometric-inversion baseline.
- :mod:`.config`    — :class:`HumanoidKFConfig`.

Features are (h_I, u_I, l1, l2) in pixels, u_I measured from the principal point (u − c_u),
l1 the half of the horizontal diagonal on the image's left. Stamps are integer nanoseconds.
"""
