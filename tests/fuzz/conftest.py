"""The hypothesis profile of the fuzz tests: few, fixed examples (deterministic in CI).

Each test applies it with ``@settings(FUZZ)`` (see :mod:`tests.fuzz.mutations`); it is not
loaded globally, so that the other hypothesis tests of the suite keep their own settings.
"""

from __future__ import annotations

from hypothesis import HealthCheck, settings

settings.register_profile(
    "locmap-fuzz",
    max_examples=40,
    deadline=None,
    derandomize=True,  # the same examples on every run: CI is deterministic
    database=None,  # nothing written under .hypothesis/
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
