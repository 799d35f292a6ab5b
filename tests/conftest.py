"""Settings shared by the whole suite: the Hypothesis profiles every property test runs under.

``ci`` (the default) is fixed-seed (``derandomize``: the same examples on every run and machine) and
small, so the property tests stay within their share of the suite's time; ``long`` draws many more,
fresh examples each run, for hunting: ``SCANNER_HYPOTHESIS_PROFILE=long .venv/bin/python -m pytest
tests/drivers/serial_boards``. ``dev`` is in between. A test may scale its own ``max_examples``
from :data:`HYPOTHESIS_EXAMPLES` (the active profile's) when one example is much dearer than another.
"""

from __future__ import annotations

import os

try:
    from hypothesis import HealthCheck, settings
except ImportError:           # the test extra is not installed: the property tests skip themselves
    settings = None

PROFILE_VARIABLE = "SCANNER_HYPOTHESIS_PROFILE"

if settings is not None:
    _common = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
                   print_blob=True)
    settings.register_profile("ci", max_examples=30, derandomize=True, database=None, **_common)
    settings.register_profile("dev", max_examples=200, **_common)
    settings.register_profile("long", max_examples=3000, **_common)
    settings.load_profile(os.environ.get(PROFILE_VARIABLE, "ci"))
    HYPOTHESIS_EXAMPLES = settings().max_examples
