"""mission: a first mission source that drives Karel around a closed loop.

Keys out: ``karel/wheels/cmd/mission`` (its own source key) at ``rate_hz`` (a rounded square, open loop:
          straight legs and in-place quarter turns computed from the nominal
          wheel model), ``mission/status`` (leg, lap) at 1 Hz.
Used by deployments without a plan to execute (the skeleton, the
localization experiment); the executor takes its place in scenario runs.
"""
