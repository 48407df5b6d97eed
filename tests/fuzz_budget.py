"""The fuzzers' budget: small and seeded in the suite (`make test`), raised for a longer run.

``SECNAV_FUZZ_EXAMPLES=N`` gives every fuzzer N examples instead of its suite budget; ``SECNAV_FUZZ_SEED=S``
draws another reproducible sequence instead of hypothesis' derandomized one (docs/design.md, "Hostile input").
No example database is kept, so a run depends on nothing but these two values and the code.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from hypothesis import HealthCheck, seed, settings

EXAMPLES_ENV = "SECNAV_FUZZ_EXAMPLES"
SEED_ENV = "SECNAV_FUZZ_SEED"


def fuzz(suite_examples: int) -> Callable:
    """Hypothesis settings for one fuzzer: ``suite_examples`` examples in the suite, seeded."""
    n = int(os.environ.get(EXAMPLES_ENV, suite_examples))
    common = settings(
        max_examples=n,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
        derandomize=SEED_ENV not in os.environ,
    )

    def decorate(test: Callable) -> Callable:
        test = common(test)
        return seed(int(os.environ[SEED_ENV]))(test) if SEED_ENV in os.environ else test

    return decorate
