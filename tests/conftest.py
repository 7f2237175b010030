"""Hypothesis profiles: ``ci`` (the default: fixed seed, bounded examples) and ``thorough``
(``pytest --hypothesis-profile thorough``: ten times the examples, fresh random ones)."""

from hypothesis import HealthCheck, settings

_COMMON = {"deadline": None, "database": None,
           "suppress_health_check": [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]}

settings.register_profile("ci", derandomize=True, max_examples=100, **_COMMON)
settings.register_profile("thorough", max_examples=1000, **_COMMON)
settings.load_profile("ci")


# A missing EGL must not pass as a green run with the renderer's tests skipped: the session
# stops at once, naming the apt line (RGBDE_TESTS_WITHOUT_EGL=1 runs on, the rendering
# tests then skip with the reason). Checked in a child process, so that this process's
# OpenGL state (and the tests that fake a missing libEGL) are left alone.
def pytest_sessionstart(session):
    import os
    import subprocess
    import sys

    import pytest

    if os.environ.get("RGBDE_TESTS_WITHOUT_EGL") == "1":
        return
    probe = subprocess.run([sys.executable, "-c", "from rgbde.render.context import get_context; get_context()"],
                           capture_output=True, text=True, timeout=120)
    if probe.returncode != 0:
        reason = (probe.stderr.strip().splitlines() or ["(no message)"])[-1]
        pytest.exit(f"EGL does not work here, so the renderer's tests cannot run: {reason}\n"
                    "Install the drivers (make setup), or set RGBDE_TESTS_WITHOUT_EGL=1 to run without them.",
                    returncode=3)
