"""Shared pytest configuration.

Hypothesis runs derandomized: each test draws from a fixed seed derived from its name, so
a CI run is reproducible and a failure seen once is seen again. The "ci" profile
(derandomize=True, 100 examples unless a test asks for its own number, no per-example
deadline since the 2-core CI machine is shared) is loaded when CI is set and by default.
Set HYPOTHESIS_PROFILE=dev for random exploration while hunting bugs locally.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, max_examples=100, deadline=None, database=None)
settings.register_profile("dev", derandomize=False, max_examples=100, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
