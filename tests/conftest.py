"""Test-suite settings: hypothesis runs the same examples on every machine and has no deadline.

A busy 2-core CI machine made the default 200 ms deadline fail at random, and a random seed could
turn CI red or green by chance (issue 13); ``derandomize`` draws the examples from a seed fixed by
each test's source, so a failure reproduces everywhere. ``HYPOTHESIS_PROFILE=explore`` runs fresh
random examples locally.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
settings.register_profile("explore", deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
