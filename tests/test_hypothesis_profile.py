"""The hypothesis profile of tests/conftest.py is in force, also under per-test @settings."""

from __future__ import annotations

import os

import test_classify
import test_expr
from hypothesis import settings


def test_ci_profile_is_loaded_by_default() -> None:
    if os.environ.get("HYPOTHESIS_PROFILE", "ci") != "ci":
        return  # someone asked for the dev profile on purpose
    s = settings.default
    assert s.derandomize is True
    assert s.deadline is None
    assert s.database is None


def test_per_test_settings_inherit_derandomize() -> None:
    # Tests that set their own max_examples keep the profile's derandomize and deadline.
    if os.environ.get("HYPOTHESIS_PROFILE", "ci") != "ci":
        return
    for fn in (test_classify, test_expr):
        decorated = [
            getattr(f, "_hypothesis_internal_use_settings", None)
            for f in vars(fn).values()
            if callable(f) and hasattr(f, "hypothesis")
        ]
        assert decorated, fn.__name__
        for s in decorated:
            assert s is not None and s.derandomize is True and s.deadline is None
