"""Hypothesis profiles: `ci` (default, 1,000 examples per property) and `fuzz` (10,000).

    HYPOTHESIS_PROFILE=fuzz .venv/bin/pytest tests/test_plan_properties.py
"""

import os

from hypothesis import HealthCheck, settings

_common = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile("ci", max_examples=1000, **_common)
settings.register_profile("fuzz", max_examples=10_000, **_common)
settings.register_profile("dev", max_examples=100, **_common)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
