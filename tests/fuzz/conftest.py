"""Hypothesis settings for the property-based tests of the file readers.

The ``ci`` profile (the default) is derandomized and keeps no example database, so every run
tries the same inputs and the whole folder stays within its time budget on a shared 2-core
machine (about a minute): 150 examples a reader, a twelfth of that a command.
``HYPOTHESIS_PROFILE=explore`` tries twenty times more, random inputs, for a search by hand;
what it finds becomes an ``@example`` in the test.
"""

import os

from hypothesis import HealthCheck, settings

# One example may take a few hundred ms on a loaded machine (the command-line ones run a
# whole command): a per-example deadline would only make the tests flaky.
settings.register_profile(
    "ci",
    max_examples=150,
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.register_profile(
    "explore",
    parent=settings.get_profile("ci"),
    derandomize=False,
    max_examples=3000,
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
