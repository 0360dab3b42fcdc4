"""Test-wide settings.

Hypothesis runs derandomized by default, so a CI run is reproducible: the same
examples every time. ``HYPOTHESIS_PROFILE=explore make test`` draws fresh
random examples (and more of them) to hunt for new counterexamples.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
settings.register_profile("explore", max_examples=500, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
