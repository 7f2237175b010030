"""Hypothesis profiles: ``ci`` (the default: fixed seed, bounded examples) and ``thorough``
(``pytest --hypothesis-profile thorough``: ten times the examples, fresh random ones)."""

from hypothesis import HealthCheck, settings

_COMMON = {"deadline": None, "database": None,
           "suppress_health_check": [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]}

settings.register_profile("ci", derandomize=True, max_examples=100, **_COMMON)
settings.register_profile("thorough", max_examples=1000, **_COMMON)
settings.load_profile("ci")
