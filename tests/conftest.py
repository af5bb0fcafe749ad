"""Test configuration.

tests/ is on sys.path (pytest's default rootdir-relative import), so tests import the
naive references and scene builders as plain modules (``from naive import ...``).

Hypothesis: locally every run explores new random cases; under CI (``CI`` set, as
.ci/run is invoked) the examples are derandomized, so a submission's CI result does not
depend on luck, and a failure prints the example needed to reproduce it.
"""
import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")
