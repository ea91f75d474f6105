"""Every shipped scene still does what its [expect] table says: one pytest test per scene.

    python3 -m pytest examples/test_scene_checks.py               # all shipped scenes, one run each (minutes)
    python3 -m pytest examples/test_scene_checks.py -k smoke      # just the tiny smoke scene (seconds)
    SANDBOX_CHECK_FULL=1 python3 -m pytest examples/test_scene_checks.py   # measured to each table's precision

Your own scenes work the same way: parametrize over their paths instead of sb.shipped_scenes().
"""

import os

import pytest

import sandbox as sb

QUICK = os.environ.get("SANDBOX_CHECK_FULL") != "1"  # CI: one run of each scene's seed; nightly: the full measure


@pytest.mark.parametrize("name", sorted(sb.shipped_scenes()))
def test_the_scene_meets_its_expectation(name):
    result = sb.check(name, quick=QUICK)  # an sb.CheckResult
    assert result.passed, result.line
