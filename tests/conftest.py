"""Hypothesis settings for every test: verdicts that cannot depend on the machine's speed.

The ``ci`` profile (loaded by default; ``--hypothesis-profile`` or HYPOTHESIS_PROFILE picks
another) keeps each test's example count but drops everything that measures time: no
deadline, and no health check that fails because generating or running examples was slow
on a loaded machine (``too_slow``, ``data_too_large``, ``large_base_example``). Tests that
pass their own ``suppress_health_check`` must extend :data:`SPEED_CHECKS`, since a test's
list replaces the profile's. It is derandomized: every run draws the same examples (seeded
from each test), so a verdict is the code's, not the draw's; ``explore`` draws anew.

The ``mutation`` profile is ``ci`` for ``bench/mutation.py``, which runs the matching tests
once per mutant: there :func:`examples` caps the large example counts (a mutant that only
the 10 001st example would catch is rare; the CI runs keep every example). Docs:
docs/testing.md.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

MUTATION_MAX_EXAMPLES = 50
SPEED_CHECKS = (HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.large_base_example)

settings.register_profile("ci", deadline=None, suppress_health_check=SPEED_CHECKS,
                          print_blob=True, derandomize=True)
# what ``ci`` draws anew each run: for hunting edge cases by hand, not for a verdict
settings.register_profile("explore", settings.get_profile("ci"), derandomize=False)
settings.register_profile("mutation", settings.get_profile("ci"),
                          max_examples=MUTATION_MAX_EXAMPLES)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
settings.load_profile(PROFILE)



def examples(n: int) -> int:
    """A test's example count: ``n``, capped under the ``mutation`` profile only."""
    return min(n, MUTATION_MAX_EXAMPLES) if PROFILE == "mutation" else n
