"""Settings for the whole suite: property tests that give the same verdict on every run.

Hypothesis by default draws new random examples on every run, replays earlier failures from a
local ``.hypothesis`` database, fails an example that takes over 200 ms (a loaded machine is
enough) and complains when generating data is slow. Here the default profile ``rover-hil``
derandomizes (each test draws the same examples every run, from a seed of its own), keeps no
database and has no timing checks, so a run's verdict depends only on the code.
``HYPOTHESIS_PROFILE=explore`` draws fresh random examples (500 where a test sets no number)
to hunt for new counterexamples; a failure prints the blob that reproduces it.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

_NO_TIMING = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow],
              "print_blob": True}

settings.register_profile("rover-hil", derandomize=True, database=None, **_NO_TIMING)
settings.register_profile("explore", max_examples=500, database=None, **_NO_TIMING)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "rover-hil"))
